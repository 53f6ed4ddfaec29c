"""``srmr trace export --json``: the same trace with JSON-encoded messages (docs/DESIGN.md §6), for
generic MCAP viewers that decode JSON channels against their JSON Schema but know no msgpack.

Every channel keeps its topic and gets its kind's schema (old traces, whose channels named none,
gain one); times, sequence numbers and metadata are copied. Payloads that are no srmr message
(foreign or corrupt bytes, which the recorder keeps) cannot become JSON: they are left out and counted.

With ``lattice=True`` a channel ``/srmr/lattice`` is added: the lattice of every timestep as a PNG
in a ``foxglove.CompressedImage`` message, which generic viewers show in their image panel. The
lattice is rebuilt from the recorded actions (``render.episode_frames``), so it needs the run
config in the trace and sequential or snapshot activation; frame t of an episode is logged at the
world's first observation of timestep t, its last frame at the episode's first reward message.
"""

from __future__ import annotations

import base64
import json
from collections.abc import Iterator
from pathlib import Path

from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import CompressionType, Writer

from srmr_actors.transport import keys

from .decoder import decode_message
from .header import peek
from .reader import Trace, read_trace
from .schemas import channel_schema

__all__ = ["IMAGE_SCHEMA", "LATTICE_TOPIC", "export_json"]

LATTICE_TOPIC = "/srmr/lattice"

IMAGE_SCHEMA = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "foxglove.CompressedImage",
    "description": "A compressed image (here: the lattice at one timestep, PNG)",
    "type": "object",
    "properties": {
        "timestamp": {"type": "object", "properties": {"sec": {"type": "integer", "minimum": 0},
                                                       "nsec": {"type": "integer", "minimum": 0}},
                      "required": ["sec", "nsec"]},
        "frame_id": {"type": "string"},
        "data": {"type": "string", "contentEncoding": "base64"},
        "format": {"type": "string"},
    },
    "required": ["timestamp", "frame_id", "data", "format"],
}
"""The fields of Foxglove's well-known CompressedImage schema that these messages carry."""


def _lattice_images(trace: Trace) -> Iterator[tuple[int, bytes]]:
    """(log time, CompressedImage JSON) of every timestep of every episode, in episode order."""
    from world.render import png_bytes

    from .render import episode_frames, episodes

    starts: dict[tuple[int, int], int] = {}
    for m in trace.messages:
        kind = keys.parse(m.key)[1] if m.key.startswith("srmr/") else None
        head = peek(m.payload) if kind in ("obs", "turns", "reward") else None
        if head is not None:
            t = -1 if kind == "reward" else head.t
            starts.setdefault((head.ep, t), m.log_ns)
    terrain = trace.config.final_shape.terrain
    for ep in episodes(trace):
        frames, _ = episode_frames(trace, ep)
        for t, cells in enumerate(frames):
            log_ns = starts.get((ep, t)) if t < len(frames) - 1 else starts.get((ep, -1))
            if log_ns is None:
                continue
            doc = {"timestamp": {"sec": log_ns // 10**9, "nsec": log_ns % 10**9}, "frame_id": "lattice",
                   "data": base64.b64encode(png_bytes(cells, terrain, title=f"episode {ep + 1}, t = {t}",
                                                      cell_px=16)).decode(), "format": "png"}
            yield log_ns, json.dumps(doc).encode()


def export_json(src: str | Path, dst: str | Path, *, lattice: bool = False) -> dict[str, int]:
    """Write ``dst`` from the trace ``src``; returns counts of ``written`` and ``skipped`` messages
    (and of ``lattice`` images when asked for).

    ``dst`` is written beside itself and renamed when finished, so a failed export leaves no half file.
    """
    src, dst = Path(src), Path(dst)
    if src.resolve() == dst.resolve():
        raise ValueError(f"export {src}: write to another file than the trace itself")
    trace = read_trace(src)
    tmp = dst.with_name(dst.name + ".part")
    dst.parent.mkdir(parents=True, exist_ok=True)
    written = skipped = images = 0
    frames = list(_lattice_images(trace)) if lattice else []  # ValueError (no config, free activation) first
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
            if frames:
                image = writer.register_schema("foxglove.CompressedImage", SchemaEncoding.JSONSchema,
                                               json.dumps(IMAGE_SCHEMA).encode())
                channel = writer.register_channel(LATTICE_TOPIC, MessageEncoding.JSON, image)
                for k, (log_ns, data) in enumerate(frames):
                    writer.add_message(channel, log_time=log_ns, data=data, publish_time=log_ns, sequence=k)
                    images += 1
            for name, meta in trace.metadata.items():
                writer.add_metadata(name, meta)
            writer.finish()
        tmp.replace(dst)
    finally:
        tmp.unlink(missing_ok=True)
    return {"written": written, "skipped": skipped} | ({"lattice": images} if lattice else {})
