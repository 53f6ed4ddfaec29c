"""Msgpack wire format of every srmr message, and the receiver-side checks of docs/DESIGN.md §5 and §9.

A message is one msgpack map: the header fields ``v run ep t src seq stamp`` beside the body's
fields. Numeric arrays travel as msgpack ``bin`` holding little-endian float64 or int32 values, so
they cost no per-element framing. :func:`decode` checks a payload against a declarative
:class:`Schema` and raises :class:`Reject` with one of :data:`REJECT_KINDS`; receivers count rejects
with :class:`RejectCounter` and otherwise ignore the message, so bad input changes nothing.
"""

from __future__ import annotations

import logging
import math
import threading
from collections.abc import Container, Mapping
from dataclasses import dataclass
from dataclasses import field as dataclass_field
from typing import Any

import msgpack
import numpy as np
from numba import njit

from ..protocol.reject import REJECT_KINDS, Reject, RejectKind
from .keys import check_run

__all__ = [
    "F64_ARRAY",
    "HEADER_FIELDS",
    "I32_ARRAY",
    "REJECT_KINDS",
    "SCHEMA_VERSION",
    "WORLD",
    "ArrayType",
    "Encoder",
    "Field",
    "Header",
    "Message",
    "Reject",
    "RejectCounter",
    "RejectKind",
    "Schema",
    "SeqGuard",
    "array_range",
    "decode",
    "encode",
]

SCHEMA_VERSION = 1
"""Wire schema version, the header's ``v``; receivers refuse any other."""

WORLD = -1
"""The ``src`` of messages sent by the world service; modules send their id (>= 0)."""

HEADER_FIELDS = ("v", "run", "ep", "t", "src", "seq", "stamp")
"""Top-level map keys that belong to the header; body fields may not reuse them."""

_INT_HEADER = ("ep", "t", "src", "seq", "stamp")
_HEADER_SET = frozenset(HEADER_FIELDS)

Bound = int | float | str | None
"""A range bound: a number, the name of another int field of the message, or of a decode limit."""


@dataclass(frozen=True)
class ArrayType:
    """A 1-D numeric array carried as msgpack bin, little-endian."""

    dtype: np.dtype[Any]
    """Element type on the wire and after decoding."""


F64_ARRAY = ArrayType(np.dtype("<f8"))
"""float64 array field type."""

I32_ARRAY = ArrayType(np.dtype("<i4"))
"""int32 array field type."""

FieldType = type[int] | type[float] | type[str] | ArrayType


@dataclass(frozen=True)
class Field:
    """One body field: its type and the values a receiver accepts.

    Numbers (and array elements) must satisfy ``lo <= x < hi`` (as ``range``) and floats must be
    finite; ``choices`` lists the accepted values of an int or str; ``max_len`` bounds the length
    of a str or array. A str bound names another required int field of the same message, else a
    limit given to :func:`decode` (values that depend on the run, like the module count).
    """

    type: FieldType
    """int, float, str, F64_ARRAY or I32_ARRAY; bools are never ints here."""
    lo: Bound = None
    """Inclusive lower bound."""
    hi: Bound = None
    """Exclusive upper bound."""
    optional: bool = False
    """Whether the field may be absent."""
    choices: frozenset[int | str] | None = None
    """Accepted values (int or str fields)."""
    max_len: int | str | None = None
    """Maximum length (str or array fields)."""

    def __post_init__(self) -> None:
        is_array = isinstance(self.type, ArrayType)
        if not is_array and self.type not in (int, float, str):
            raise TypeError(
                f"field type {self.type!r} is unsupported; use int, float, str, F64_ARRAY or I32_ARRAY"
            )
        if (self.lo is not None or self.hi is not None) and self.type is str:
            raise ValueError("lo/hi bound numbers; use max_len or choices for a str field")
        if self.choices is not None:
            if self.type not in (int, str):
                raise ValueError(f"choices apply to int or str fields, not {self.type!r}")
            object.__setattr__(self, "choices", frozenset(self.choices))
        if self.max_len is not None and not (is_array or self.type is str):
            raise ValueError(f"max_len applies to str or array fields, not {self.type!r}")


@dataclass(frozen=True)
class Schema:
    """The body of one message kind."""

    fields: Mapping[str, Field]
    """Declared body fields, checked in this order."""
    same_length: tuple[tuple[str, ...], ...] = ()
    """Groups of array fields that must have equal lengths (parallel arrays)."""
    extra: Field | None = None
    """Type of undeclared fields, which are accepted when set and rejected otherwise."""

    def __post_init__(self) -> None:
        for name, field in self.fields.items():
            if name in HEADER_FIELDS:
                raise ValueError(f"body field {name!r} clashes with a header field {HEADER_FIELDS}")
            for bound in (field.lo, field.hi, field.max_len):
                ref = self.fields.get(bound) if isinstance(bound, str) else None
                if ref is not None and (ref.type is not int or ref.optional):
                    raise ValueError(
                        f"field {name!r} is bounded by {bound!r}, which is not a required int field"
                    )
        for group in self.same_length:
            for name in group:
                member = self.fields.get(name)
                if member is None or not isinstance(member.type, ArrayType):
                    raise ValueError(f"same_length group {group} names {name!r}, which is not an array field")
        if self.extra is not None and isinstance(self.extra.type, ArrayType):
            raise ValueError("extra fields must be scalars; declare array fields explicitly")
        object.__setattr__(self, "required", frozenset(n for n, f in self.fields.items() if not f.optional))

    required: frozenset[str] = dataclass_field(init=False, repr=False, compare=False, default=frozenset())
    """The names of the fields that may not be absent (derived from ``fields``)."""


@dataclass(frozen=True)
class Header:
    """What every message carries besides its body (docs/DESIGN.md §5); ``v`` is added by :func:`encode`."""

    run: str
    """Run id."""
    ep: int
    """Episode, >= 0."""
    t: int
    """Timestep or agreement round, >= 0."""
    src: int
    """Sender: WORLD (-1) or a module id."""
    seq: int
    """The sender's count of its messages on this key, from 0."""
    stamp: int
    """Sender's wall clock at send, ns since the epoch."""

    def __post_init__(self) -> None:
        check_run(self.run)
        for name in _INT_HEADER:
            value = getattr(self, name)
            least = WORLD if name == "src" else 0
            if isinstance(value, bool) or not isinstance(value, int) or value < least:
                raise ValueError(f"header {name}={value!r} is invalid; use an int >= {least}")


@dataclass(frozen=True)
class Message(Header):
    """A decoded, validated message: the header's fields, then its body."""

    body: dict[str, Any]
    """Body fields; arrays are read-only numpy arrays."""

    def __post_init__(self) -> None:
        """Nothing to check: :func:`decode` has applied the receiver's rules, which are stricter."""

    @property
    def header(self) -> Header:
        """The header alone, e.g. to re-encode the message under another run id on replay."""
        return Header(**{name: getattr(self, name) for name in HEADER_FIELDS[1:]})


def _wire_value(name: str, value: Any) -> Any:
    if isinstance(value, np.ndarray):
        if value.ndim != 1 or value.dtype.kind + str(value.dtype.itemsize) not in ("f8", "i4"):
            raise TypeError(
                f"body field {name!r} is a {value.ndim}-D {value.dtype} array; "
                "use a 1-D float64 or int32 array"
            )
        return value.astype(value.dtype.newbyteorder("<"), copy=False).tobytes()
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, (int, float, str)):  # bool is an int: it encodes, and decode refuses it
        return value
    raise TypeError(
        f"body field {name!r} has type {type(value).__name__}; use int, float, str or a numpy array "
        "(omit an optional field rather than sending None)"
    )


class Encoder:
    """Encodes one sender's messages on one run; the header's constant part (v, run, src) is packed
    once, the rest per message, giving the bytes :func:`encode` gives."""

    def __init__(self, run: str, src: int) -> None:
        Header(run, 0, 0, src, 0, 0)  # the same checks as a header's
        self._packer = msgpack.Packer(use_bin_type=True)
        self._pack = pack = self._packer.pack
        self._v_run = pack("v") + pack(SCHEMA_VERSION) + pack("run") + pack(run)
        self._src = pack("src") + pack(src)
        self._keys = {name: pack(name) for name in HEADER_FIELDS}

    def encode(self, ep: int, t: int, seq: int, stamp: int, body: Mapping[str, Any]) -> bytes:
        """Serialize one message; numpy scalars become Python numbers, arrays become little-endian bin."""
        for name, value in (("ep", ep), ("t", t), ("seq", seq), ("stamp", stamp)):
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise ValueError(f"header {name}={value!r} is invalid; use an int >= 0")
        pack, k = self._pack, self._keys
        parts = [self._packer.pack_map_header(len(HEADER_FIELDS) + len(body)), self._v_run,
                 k["ep"], pack(ep), k["t"], pack(t), self._src, k["seq"], pack(seq), k["stamp"], pack(stamp)]
        for name, value in body.items():
            if not isinstance(name, str) or name in HEADER_FIELDS:
                raise ValueError(
                    f"body field name {name!r} is invalid; use a str that is not a header field {HEADER_FIELDS}"
                )
            parts.append(pack(name))
            parts.append(pack(_wire_value(name, value)))
        return b"".join(parts)


def encode(header: Header, body: Mapping[str, Any]) -> bytes:
    """Serialize one message; numpy scalars become Python numbers, arrays become little-endian bin."""
    return Encoder(header.run, header.src).encode(header.ep, header.t, header.seq, header.stamp, body)


def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


@njit(cache=True)
def array_range(values):
    """(least, most, finite) of a non-empty 1-D numeric array in one pass: what ``min``, ``max``
    and ``isfinite(...).all()`` give, for a tenth of their cost on a message's arrays."""
    least = most = values[0]
    spoiled = 0.0
    for x in values:
        least = min(least, x)
        most = max(most, x)
        spoiled += x * 0.0  # NaN once an element is NaN or infinite
    return least, most, spoiled == 0.0


def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _typed(name: str, field: Field, value: Any) -> Any:
    """Check one body value's type; return it as the receiver will see it (arrays decoded)."""
    kind = field.type
    if kind is int:
        ok = type(value) is int  # msgpack gives plain ints; a bool is not one
    elif kind is float or kind is str:
        ok = isinstance(value, kind)
    else:
        if not isinstance(value, bytes):
            raise Reject(
                "schema", f"field {name!r} must be bin ({kind.dtype} array), got {type(value).__name__}"
            )
        if len(value) % kind.dtype.itemsize:
            raise Reject(
                "schema", f"field {name!r} has {len(value)} bytes, not a multiple of {kind.dtype.itemsize}"
            )
        return np.frombuffer(value, dtype=kind.dtype)
    if not ok:
        raise Reject("schema", f"field {name!r} must be {kind.__name__}, got {type(value).__name__}")
    return value


def _resolve(bound: Bound, body: Mapping[str, Any], schema: Schema, limits: Mapping[str, float]) -> Any:
    if not isinstance(bound, str):
        return bound
    if bound in schema.fields:
        return body[bound]
    if bound not in limits:
        raise ValueError(f"schema bound {bound!r} needs decode(limits={{{bound!r}: ...}})")
    return limits[bound]


def _check_range(
    name: str, field: Field, value: Any, body: Mapping[str, Any], schema: Schema, limits: Mapping[str, float]
) -> None:
    lo, hi, max_len = field.lo, field.hi, field.max_len
    if isinstance(lo, str):
        lo = _resolve(lo, body, schema, limits)
    if isinstance(hi, str):
        hi = _resolve(hi, body, schema, limits)
    if isinstance(max_len, str):
        max_len = _resolve(max_len, body, schema, limits)
    if isinstance(value, np.ndarray):
        if max_len is not None and len(value) > max_len:
            raise Reject("range", f"field {name!r} has {len(value)} elements; at most {max_len} allowed")
        if not len(value):
            return
        least, most, finite = array_range(value)
        if not finite:
            raise Reject("range", f"field {name!r} holds a non-finite value")
    elif isinstance(value, str):
        if max_len is not None and len(value) > max_len:
            raise Reject("range", f"field {name!r} has {len(value)} characters; at most {max_len} allowed")
        least = most = value
    else:
        if isinstance(value, float) and not math.isfinite(value):
            raise Reject("range", f"field {name!r}={value!r} is not finite")
        least = most = value
    if field.choices is not None and value not in field.choices:
        raise Reject("range", f"field {name!r}={_short(value)} is not one of {sorted(field.choices)}")
    if lo is not None and least < lo:
        raise Reject("range", f"field {name!r} holds {least!r}, below its lower bound {lo!r}")
    if hi is not None and most >= hi:
        raise Reject("range", f"field {name!r} holds {most!r}; values must be < {hi!r}")


def decode(
    payload: bytes,
    schema: Schema,
    *,
    run: str,
    senders: Container[int],
    min_ep: int = 0,
    max_ep: int | None = None,
    max_bytes: int = 1 << 20,
    limits: Mapping[str, float] | None = None,
) -> Message:
    """Validate and decode one payload, or raise Reject (docs/DESIGN.md §9: every receiver checks first).

    Checks, in order: size, msgpack, map shape, version, header types, run, sender (``src`` in
    ``senders``), episode (``min_ep <= ep``, and ``ep <= max_ep`` when given: the current episode or
    the next, never an arbitrary future), then the body: unknown,
    missing and mistyped fields are "schema", values out of bounds are "range". ``limits`` gives the
    run-dependent bounds the schema names. Raises ValueError (not Reject) for a schema bound
    missing from ``limits``, which is a bug of the receiver, not of the message.
    """
    if not _is_int(min_ep) or min_ep < 0:
        raise ValueError(f"min_ep={min_ep!r} is invalid; use an int >= 0")
    if len(payload) > max_bytes:
        raise Reject("oversized", f"{len(payload)} bytes; at most {max_bytes} allowed")
    try:
        doc = msgpack.unpackb(payload, raw=False, strict_map_key=True)
    except (msgpack.UnpackException, ValueError, TypeError) as exc:
        raise Reject("msgpack", f"{type(exc).__name__}: {_short(str(exc))}") from None
    if not isinstance(doc, dict):
        raise Reject("schema", f"top level is {type(doc).__name__}, not a map")
    version = doc.get("v")
    if not _is_int(version) or version != SCHEMA_VERSION:
        raise Reject("version", f"v={_short(version)}; this receiver speaks v={SCHEMA_VERSION}")
    if not isinstance(doc.get("run"), str):
        raise Reject("schema", f"header 'run' must be str, got {type(doc.get('run')).__name__}")
    for name in _INT_HEADER:
        if type(doc.get(name)) is not int:  # msgpack gives plain ints; a bool is not one
            raise Reject("schema", f"header {name!r} must be int, got {type(doc.get(name)).__name__}")
    if doc["run"] != run:
        raise Reject("run", f"run {_short(doc['run'])}, expected {run!r}")
    if doc["src"] not in senders:
        raise Reject("sender", f"src={doc['src']} is not an expected sender")
    if doc["ep"] < min_ep:
        raise Reject("episode", f"ep={doc['ep']} is older than episode {min_ep}")
    if max_ep is not None and doc["ep"] > max_ep:
        raise Reject("episode", f"ep={_short(doc['ep'])} is beyond episode {max_ep}")
    for name in ("t", "seq", "stamp"):
        if doc[name] < 0:
            raise Reject("range", f"header {name}={doc[name]} is negative")

    fields, extra = schema.fields, schema.extra
    body: dict[str, Any] = {}
    matched: list[tuple[str, Field]] = []
    for name, value in doc.items():
        if name in _HEADER_SET:
            continue
        field = fields.get(name, extra) if isinstance(name, str) else None
        if field is None:
            raise Reject("schema", f"unknown field {_short(name)}")
        body[name] = _typed(name, field, value)
        matched.append((name, field))
    if not schema.required <= body.keys():
        missing = next(name for name in fields if name in schema.required and name not in body)
        raise Reject("schema", f"missing field {missing!r}")
    for group in schema.same_length:
        lengths = {name: len(body[name]) for name in group if name in body}
        if len(set(lengths.values())) > 1:
            raise Reject("schema", f"parallel arrays differ in length: {lengths}")
    limits = limits or {}
    for name, field in matched:
        _check_range(name, field, body[name], body, schema, limits)
    return Message(doc["run"], doc["ep"], doc["t"], doc["src"], doc["seq"], doc["stamp"], body)


class SeqGuard:
    """Per (key, sender), ``seq`` must be new: a replayed message is refused (docs/DESIGN.md §5).

    ``window=0`` demands strictly growing seqs, for keys delivered in order (reliable, no shim);
    with a window, a seq may arrive late by up to ``window`` behind the highest seen (the delay
    shim reorders agreement messages) but never twice. A seq more than ``ahead`` past the highest
    is refused too ("range"), so one forged seq cannot make every later real message a replay.
    Check last, once every other rule has passed.
    """

    def __init__(self, window: int = 0, ahead: int = 64) -> None:
        self._window = window
        self._ahead = max(ahead, window)
        self._top: dict[tuple[str, int], int] = {}
        self._seen: dict[tuple[str, int], set[int]] = {}

    def check(self, key: str, msg: Header) -> None:
        """Record ``msg``'s seq, or raise Reject("replay") for one seen before or too old."""
        link = (key, msg.src)
        top = self._top.get(link, -1)
        if msg.seq > top + self._ahead:
            raise Reject("range", f"seq {_short(msg.seq)} from {msg.src} on {key} jumps past {top} by more "
                                  f"than {self._ahead}")
        if msg.seq > top:
            self._top[link] = msg.seq
            if self._window:
                seen = self._seen.setdefault(link, set())
                seen.add(msg.seq)
                if len(seen) > 2 * self._window:
                    self._seen[link] = {q for q in seen if q > msg.seq - self._window}
            return
        if self._window and msg.seq > top - self._window and msg.seq not in self._seen.get(link, ()):
            self._seen[link].add(msg.seq)
            return
        raise Reject("replay", f"seq {msg.seq} from {msg.src} on {key} was seen before (highest {top})")


class RejectCounter:
    """Counts rejected messages per kind and logs the first of each kind only (docs/DESIGN.md §9).

    Thread-safe: receivers that validate on zenoh's threads and on the loop share one counter."""

    def __init__(self, logger: logging.Logger | None = None) -> None:
        self._counts: dict[RejectKind, int] = dict.fromkeys(REJECT_KINDS, 0)
        self._log = logger or logging.getLogger(__name__)
        self._lock = threading.Lock()

    def add(self, reject: Reject, key: str = "") -> None:
        """Count one reject; the first of its kind is logged as a warning, later ones silently."""
        with self._lock:
            self._counts[reject.kind] += 1
            first = self._counts[reject.kind] == 1
        if first:
            self._log.warning(
                "rejected a message on %r (%s); further %r rejects are only counted", key, reject, reject.kind
            )

    @property
    def total(self) -> int:
        """All rejects so far."""
        return sum(self._counts.values())

    def as_dict(self) -> dict[str, int]:
        """Counts per kind, every kind present (zeros included), in REJECT_KINDS order."""
        return {kind: count for kind, count in self._counts.items()}
