"""JSON Schemas of the trace channels (docs/DESIGN.md §6), made from the wire schemas of
``transport/messages.py`` so that the two can never disagree.

A schema describes a message as :class:`~srmr_actors.trace.decoder.DecoderFactory` decodes it: the
msgpack map with its header fields, and numeric arrays (msgpack ``bin`` on the wire) as JSON arrays
of numbers. That is also the JSON that ``srmr trace export --json`` writes. Bounds that depend on
the run (the module count, a table's size) are checked by receivers, not by the JSON Schema.
"""

from __future__ import annotations

import json
from functools import cache
from typing import Any

from srmr_actors.transport import keys
from srmr_actors.transport.codec import HEADER_FIELDS, SCHEMA_VERSION, WORLD, ArrayType, Field, Schema
from srmr_actors.transport.messages import SCHEMAS

__all__ = ["ARRAY_FIELDS", "SCHEMA_PREFIX", "channel_schema", "json_schema", "kind_of_schema"]

SCHEMA_PREFIX = "srmr."
"""MCAP schema names are ``srmr.<kind>``, e.g. ``srmr.obs``."""

_ABOUT = {
    "ctl": "World control: episode start and end (with the global reward), or stop (with a reason).",
    "obs": "The world asks a module to act: its observation index, legal-action bit mask and turn.",
    "act": "A module's chosen action, 0..8 in world.ACTIONS order.",
    "turns": "A batch of turns of one timestep (snapshot, free activation): the asked modules with their "
             "observation indices, legal-action bit masks and turns, read by every module process.",
    "acts": "A module process's answers to one batch of turns: its asked modules and their actions.",
    "reward": "End of episode, per module: local reward (cells eastward), neighbours and their degrees, "
              "live module count, final cell and the neighbours' cells (flat x, y pairs).",
    "agree": "One agreement round: sender degree, reward estimate, push-sum weight, and the sparse "
             "counter tables (flat indices into a table of `size` entries, with their values).",
    "stats": "A module's episode summary: the reward its update used, its reject count, extra floats.",
}

_HEADER: dict[str, dict[str, Any]] = {
    "v": {"const": SCHEMA_VERSION, "description": "wire schema version"},
    "run": {"type": "string", "pattern": "^[A-Za-z0-9_-]{1,64}$", "description": "run id"},
    "ep": {"type": "integer", "minimum": 0, "description": "episode, from 0"},
    "t": {"type": "integer", "minimum": 0, "description": "timestep or agreement round"},
    "src": {"type": "integer", "minimum": WORLD, "description": "sender: -1 the world, else a module id"},
    "seq": {"type": "integer", "minimum": 0, "description": "the sender's count of its messages on this key"},
    "stamp": {"type": "integer", "minimum": 0, "description": "sender's wall clock at send, ns since the epoch"},
}

ARRAY_FIELDS: dict[str, ArrayType] = {
    name: f.type for schema in SCHEMAS.values() for name, f in schema.fields.items()
    if isinstance(f.type, ArrayType)
}
"""Every array field of every kind by name (names are not reused with another type): how traces
whose channels name no schema are decoded."""


def _number(kind: type, lo: Any, hi: Any) -> dict[str, Any]:
    out: dict[str, Any] = {"type": "integer" if kind is int else "number"}
    if isinstance(lo, (int, float)):
        out["minimum"] = lo
    if isinstance(hi, (int, float)):
        out["exclusiveMaximum"] = hi
    return out


def _field(f: Field) -> dict[str, Any]:
    if isinstance(f.type, ArrayType):
        item = _number(int if f.type.dtype.kind == "i" else float, f.lo, f.hi)
        out: dict[str, Any] = {"type": "array", "items": item}
        if isinstance(f.max_len, int):
            out["maxItems"] = f.max_len
        return out
    if f.type is str:
        out = {"type": "string"}
        if isinstance(f.max_len, int):
            out["maxLength"] = f.max_len
    else:
        out = _number(f.type, f.lo, f.hi)
    if f.choices is not None:
        out["enum"] = sorted(f.choices)
    return out


@cache
def json_schema(kind: str) -> dict[str, Any]:
    """The JSON Schema (draft 2020-12) of one message kind (a key kind of ``transport.keys``)."""
    if kind not in SCHEMAS:
        raise ValueError(f"message kind {kind!r} is unknown; use one of {', '.join(SCHEMAS)}")
    schema: Schema = SCHEMAS[kind]
    props = {**_HEADER, **{name: _field(f) for name, f in schema.fields.items()}}
    required = [*HEADER_FIELDS, *(name for name, f in schema.fields.items() if not f.optional)]
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": f"{SCHEMA_PREFIX}{kind}",
        "description": _ABOUT[kind],
        "type": "object",
        "properties": props,
        "required": required,
        "additionalProperties": _field(schema.extra) if schema.extra is not None else False,
    }


def channel_schema(key: str) -> tuple[str, bytes] | None:
    """(schema name, JSON Schema bytes) for the channel of ``key``; None for a key that carries no
    srmr message (a foreign key under the run's prefix, a liveliness key)."""
    try:
        kind = keys.parse(key)[1]
    except ValueError:
        return None
    if kind not in SCHEMAS:
        return None
    return f"{SCHEMA_PREFIX}{kind}", json.dumps(json_schema(kind), sort_keys=True).encode()


def kind_of_schema(name: str) -> str | None:
    """The message kind a schema name stands for, or None for a name that is not ours."""
    kind = name.removeprefix(SCHEMA_PREFIX)
    return kind if name.startswith(SCHEMA_PREFIX) and kind in SCHEMAS else None
