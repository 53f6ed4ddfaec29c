"""The MCAP side of a recording (docs/DESIGN.md §6): one channel per key, msgpack messages, run config as
metadata, gap counts at the end. Pure file I/O: the recorder feeds it what the bus delivered.

MCAP choices: message encoding ``msgpack`` (a well-known encoding of the MCAP registry); each
channel names a JSON Schema ``srmr.<kind>`` of its messages (``schemas.py``, made from the wire
schemas of ``transport/messages.py``), so MCAP tools can list what a channel carries and
``decoder.DecoderFactory`` decodes it. A key that carries no srmr message gets no schema (id 0).
Log time is the receive time, publish time the sender's ``stamp`` and the MCAP sequence the
sender's ``seq``. Chunks are zstd-compressed and small, so a killed recorder loses little.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path
from types import TracebackType
from typing import IO, Self

from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import CompressionType, Writer

from .gaps import SeqTracker
from .header import peek
from .schemas import channel_schema

__all__ = ["CHUNK_SIZE", "CONFIG_METADATA", "RECORDING_METADATA", "TraceWriter"]

CONFIG_METADATA = "srmr.config"
"""Metadata record with the run's ``config`` (RunConfig JSON) and ``options`` (ActorOptions JSON)."""

RECORDING_METADATA = "srmr.recording"
"""Metadata record written on close: per-key counts, gaps, undecodable payloads, drops, span."""

CHUNK_SIZE = 256 * 1024
"""Uncompressed bytes per chunk: what a recorder killed with SIGKILL can lose at most."""

_PROFILE = "srmr"


class TraceWriter:
    """Writes one trace file; use as a context manager so the file is finished on any exit."""

    def __init__(self, path: str | Path, config: dict[str, str] | None = None) -> None:
        """``config``: {"config": RunConfig JSON, "options": ActorOptions JSON}, when known."""
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file: IO[bytes] = self.path.open("wb")
        self._writer = Writer(self._file, chunk_size=CHUNK_SIZE, compression=CompressionType.ZSTD)
        self._writer.start(profile=_PROFILE, library="srmr trace recorder")
        if config:
            self._writer.add_metadata(CONFIG_METADATA, {k: str(v) for k, v in config.items()})
        self._channels: dict[str, int] = {}
        self._schemas: dict[str, int] = {}
        self._counts: dict[str, int] = {}
        self.gaps = SeqTracker()
        self.undecodable = 0
        self.messages = 0
        self._first_ns = 0
        self._last_ns = 0
        self._closed = False

    def add(self, key: str, payload: bytes, recv_ns: int) -> None:
        """Append one received message; a payload that is not a srmr message is kept and counted."""
        if self._closed:
            raise RuntimeError(f"trace {self.path} is closed")
        channel = self._channels.get(key)
        if channel is None:
            channel = self._channels[key] = self._writer.register_channel(key, MessageEncoding.MessagePack,
                                                                          self._schema_id(key))
        head = peek(payload)
        if head is None:
            self.undecodable += 1
            stamp, seq = recv_ns, 0
        else:
            stamp, seq = head.stamp, head.seq
            self.gaps.add(key, head.src, head.seq)
        self._writer.add_message(channel, log_time=recv_ns, data=payload, publish_time=stamp,
                                 sequence=seq & 0xFFFFFFFF)
        self._counts[key] = self._counts.get(key, 0) + 1
        self.messages += 1
        self._first_ns = self._first_ns or recv_ns
        self._last_ns = max(self._last_ns, recv_ns)

    def _schema_id(self, key: str) -> int:
        """The id of the key's schema, registered once per kind; 0 for a key of no srmr message."""
        named = channel_schema(key)
        if named is None:
            return 0
        name, data = named
        if name not in self._schemas:
            self._schemas[name] = self._writer.register_schema(name, SchemaEncoding.JSONSchema, data)
        return self._schemas[name]

    def flush(self) -> None:
        """Hand finished chunks to the OS, so that a killed process leaves them readable."""
        self._file.flush()

    def summary(self, dropped: int = 0) -> dict:
        """Counts per key, gaps per stream, undecodable payloads and receiver-side drops."""
        return {"messages": self.messages, "keys": dict(sorted(self._counts.items())),
                "missing": self.gaps.missing, "streams": self.gaps.report(), "undecodable": self.undecodable,
                "dropped_by_recorder": dropped, "first_ns": self._first_ns, "last_ns": self._last_ns}

    def close(self, dropped: int = 0, stop_reason: str = "closed") -> dict:
        """Write the recording summary and the MCAP summary section; idempotent. Returns the summary."""
        summary = self.summary(dropped)
        if self._closed:
            return summary
        self._closed = True
        try:
            self._writer.add_metadata(RECORDING_METADATA, {
                "summary": json.dumps(summary), "stop_reason": stop_reason, "closed_at_ns": str(time.time_ns())})
            self._writer.finish()
            self._file.flush()
            os.fsync(self._file.fileno())
        finally:
            self._file.close()
        return summary

    def __enter__(self) -> Self:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close(stop_reason="closed" if exc_type is None else f"closed after {exc_type.__name__}")
