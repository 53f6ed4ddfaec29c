"""``srmr trace export --json``: the same trace with JSON-encoded messages (docs/DESIGN.md §6), for
generic MCAP viewers that decode JSON channels against their JSON Schema but know no msgpack.

Every channel keeps its topic and gets its kind's schema (old traces, whose channels named none,
gain one); times, sequence numbers and metadata are copied. Payloads that are no srmr message
(foreign or corrupt bytes, which the recorder keeps) cannot become JSON: they are left out and counted.
"""

from __future__ import annotations

import json
from pathlib import Path

from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import CompressionType, Writer

from .decoder import decode_message
from .reader import read_trace
from .schemas import channel_schema

__all__ = ["export_json"]


def export_json(src: str | Path, dst: str | Path) -> dict[str, int]:
    """Write ``dst`` from the trace ``src``; returns counts of ``written`` and ``skipped`` messages.

    ``dst`` is written beside itself and renamed when finished, so a failed export leaves no half file.
    """
    src, dst = Path(src), Path(dst)
    if src.resolve() == dst.resolve():
        raise ValueError(f"export {src}: write to another file than the trace itself")
    trace = read_trace(src)
    tmp = dst.with_name(dst.name + ".part")
    dst.parent.mkdir(parents=True, exist_ok=True)
    written = skipped = 0
    try:
        with tmp.open("wb") as f:
            writer = Writer(f, compression=CompressionType.ZSTD)
            writer.start(profile="srmr", library="srmr trace export")
            schemas: dict[str, int] = {}
            channels: dict[str, int] = {}
            for m in trace.messages:
                try:
                    doc = decode_message(m.payload)
                except ValueError:
                    skipped += 1
                    continue
                channel = channels.get(m.key)
                if channel is None:
                    named = channel_schema(m.key)
                    schema_id = 0
                    if named is not None:
                        if named[0] not in schemas:
                            schemas[named[0]] = writer.register_schema(named[0], SchemaEncoding.JSONSchema, named[1])
                        schema_id = schemas[named[0]]
                    channel = channels[m.key] = writer.register_channel(m.key, MessageEncoding.JSON, schema_id)
                data = json.dumps(doc, allow_nan=False, separators=(",", ":")).encode()
                seq = doc.get("seq", 0) if isinstance(doc.get("seq"), int) else 0
                writer.add_message(channel, log_time=m.log_ns, data=data, publish_time=m.publish_ns,
                                   sequence=seq & 0xFFFFFFFF)
                written += 1
            for name, meta in trace.metadata.items():
                writer.add_metadata(name, meta)
            writer.finish()
        tmp.replace(dst)
    finally:
        tmp.unlink(missing_ok=True)
    return {"written": written, "skipped": skipped}
