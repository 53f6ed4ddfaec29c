"""Read a trace back, complete or not: a recorder killed mid-run leaves no summary section, and a
damaged file may hold a bad chunk; both are read up to the last complete, valid chunk (docs/DESIGN.md §9).

The file is read front to back with the ``mcap`` library's StreamReader (chunk CRCs checked), so
messages come in the order the recorder wrote them: its receive order.
"""

from __future__ import annotations

import json
import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple

from mcap.reader import make_reader
from mcap.records import Channel, Footer, Message, Metadata
from mcap.stream_reader import StreamReader
from mcap.writer import MCAP0_MAGIC

from srmr_actors.config import RunConfig
from srmr_actors.transport import keys

from .writer import CONFIG_METADATA, RECORDING_METADATA

__all__ = ["Trace", "TraceMessage", "read_trace", "recording_summary"]


class TraceMessage(NamedTuple):
    """One recorded message."""

    key: str
    """The zenoh key it arrived on (the MCAP topic)."""
    log_ns: int
    """Receive time at the recorder, ns since the epoch."""
    publish_ns: int
    """The sender's stamp, ns since the epoch."""
    payload: bytes
    """The msgpack bytes as they travelled."""


@dataclass
class Trace:
    """Everything read from one trace file."""

    path: Path
    messages: list[TraceMessage]
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    complete: bool = True
    """Whether the file ended with its footer; False for a truncated or damaged file."""
    problem: str = ""
    """Why reading stopped early, with the byte offset; empty when complete."""

    def run_id(self, purpose: str = "this") -> str:
        """The one run the trace's keys name; ValueError naming them when there are several or none
        (``purpose`` says what needs one, in the message)."""
        runs = set()
        for m in self.messages:
            try:
                runs.add(keys.parse(m.key)[0])
            except ValueError:
                continue
        if len(runs) != 1:
            raise ValueError(f"trace {self.path} holds runs {sorted(runs)}; {purpose} needs exactly one")
        return runs.pop()

    @property
    def config(self) -> RunConfig:
        """The recorded run's config; ValueError when the trace has none (e.g. ``srmr record``
        without ``--config``)."""
        meta = self.metadata.get(CONFIG_METADATA, {})
        if "config" not in meta:
            raise ValueError(f"trace {self.path} has no {CONFIG_METADATA!r} metadata with the run config; "
                             "record with srmr run --trace, or srmr record --config RESULTS/config.json")
        try:
            return RunConfig.from_dict(json.loads(meta["config"]))
        except (TypeError, ValueError, AttributeError) as exc:
            raise ValueError(f"trace {self.path}: its {CONFIG_METADATA!r} metadata is damaged "
                             f"({type(exc).__name__}: {exc})") from None

    @property
    def options(self) -> dict:
        """The recorded run's ActorOptions as a dict ({} when unknown or damaged)."""
        return _json_object(self.metadata.get(CONFIG_METADATA, {}).get("options"))

    @property
    def recording(self) -> dict:
        """The recorder's own summary (counts, gaps), written on close; {} for a killed recorder (or a
        damaged summary)."""
        return _json_object(self.metadata.get(RECORDING_METADATA, {}).get("summary"))


def _json_object(text: str | None) -> dict:
    """The JSON object in ``text``; {} when there is none (absent, or metadata bytes damaged)."""
    try:
        value = json.loads(text) if text else {}
    except ValueError:
        return {}
    return value if isinstance(value, dict) else {}


def _why(exc: BaseException) -> str:
    if isinstance(exc, struct.error) or not str(exc):  # the parser asked for bytes past the end
        return "the file ends in the middle of a record"
    return f"{type(exc).__name__}: {exc}"


def read_trace(path: str | Path) -> Trace:
    """Read a trace file.

    Raises FileNotFoundError for a missing file and ValueError for a file that is not MCAP at all
    (bad magic, no header). A truncated file, or one with a damaged record, is read up to the last
    complete valid chunk: ``complete`` is then False and ``problem`` says where and why.
    """
    path = Path(path)
    size = path.stat().st_size
    channels: dict[int, str] = {}
    messages: list[TraceMessage] = []
    metadata: dict[str, dict[str, str]] = {}
    complete = False
    problem = ""
    with path.open("rb") as f:
        records = StreamReader(f, validate_crcs=True, record_size_limit=size).records
        try:
            next(records)
        except StopIteration:
            raise ValueError(f"{path} is not an MCAP trace: it holds no header record") from None
        except Exception as exc:  # noqa: BLE001 - the parser fails on a cut header in struct's way too
            f.seek(0)
            head = f.read(len(MCAP0_MAGIC))
            if head and MCAP0_MAGIC.startswith(head):
                raise ValueError(f"{path}: not a complete MCAP trace (its header is cut or damaged: "
                                 f"{_why(exc)})") from None
            raise ValueError(f"{path} is not an MCAP trace: {_why(exc)}") from None
        try:
            for record in records:
                if isinstance(record, Channel):
                    channels[record.id] = record.topic
                elif isinstance(record, Message):
                    topic = channels.get(record.channel_id)
                    if topic is None:
                        raise ValueError(f"message on channel {record.channel_id}, which no record declared")
                    messages.append(TraceMessage(topic, record.log_time, record.publish_time, record.data))
                elif isinstance(record, Metadata):
                    metadata[record.name] = dict(record.metadata)
                elif isinstance(record, Footer):
                    complete = True
        except Exception as exc:  # noqa: BLE001 - damaged bytes fail in the parser (struct, zstd, CRC): stop here
            kind = "truncated" if f.tell() >= size else "damaged"
            problem = (f"{path} is {kind} near byte {f.tell()} of {size} ({_why(exc)}); "
                       f"read {len(messages)} messages up to the last complete chunk")
            complete = False
    if not complete and not problem:
        problem = f"{path} ends without its footer; read {len(messages)} messages"
    return Trace(path, messages, metadata, complete, problem)


def recording_summary(path: str | Path) -> dict:
    """The recorder's closing summary of a finished trace, read through the MCAP summary section
    (no scan of the messages); falls back to a full read for a file without one. {} if absent."""
    path = Path(path)
    try:
        with path.open("rb") as f:
            for record in make_reader(f).iter_metadata():
                if record.name == RECORDING_METADATA:
                    return _json_object(record.metadata.get("summary"))
        return {}
    except Exception:  # noqa: BLE001 - no summary section, or a damaged one (the parser fails in many ways)
        return read_trace(path).recording
