"""An ``mcap`` decoder factory for srmr traces, so the standard reader decodes our messages::

    from mcap.reader import make_reader
    from srmr_actors.trace import DecoderFactory

    with open("run.mcap", "rb") as f:
        for schema, channel, message, doc in make_reader(
                f, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
            print(channel.topic, doc)

A decoded message is a plain dict, JSON-ready: the header fields, the body fields, and numeric
arrays as lists. Traces written before channels named a schema decode the same way (array fields
are known by name). Bytes that are not a msgpack map raise ValueError.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

import mcap.decoder
import msgpack
import numpy as np
from mcap.records import Schema as McapSchema
from mcap.well_known import MessageEncoding

from srmr_actors.transport.codec import ArrayType
from srmr_actors.transport.messages import SCHEMAS

from .schemas import ARRAY_FIELDS, kind_of_schema

__all__ = ["DecoderFactory", "decode_message"]


def decode_message(payload: bytes, arrays: Mapping[str, ArrayType] = ARRAY_FIELDS) -> dict[str, Any]:
    """One msgpack payload as a JSON-ready dict; ``arrays`` names the fields carried as bin."""
    try:
        doc = msgpack.unpackb(payload, raw=False, strict_map_key=True)
    except (msgpack.UnpackException, ValueError, TypeError) as exc:
        raise ValueError(f"not a msgpack message: {type(exc).__name__}: {exc}") from None
    if not isinstance(doc, dict):
        raise ValueError(f"not a srmr message: the top level is a {type(doc).__name__}, not a map")
    for name, value in doc.items():
        kind = arrays.get(name)
        if kind is not None and isinstance(value, bytes) and len(value) % kind.dtype.itemsize == 0:
            doc[name] = np.frombuffer(value, dtype=kind.dtype).tolist()
    return doc


def _arrays_of(kind: str) -> dict[str, ArrayType]:
    return {name: f.type for name, f in SCHEMAS[kind].fields.items() if isinstance(f.type, ArrayType)}


class DecoderFactory(mcap.decoder.DecoderFactory):
    """Decodes ``msgpack`` channels: by their ``srmr.<kind>`` schema, or by field name without one."""

    def decoder_for(self, message_encoding: str, schema: McapSchema | None) -> Callable[[bytes], Any] | None:
        if message_encoding != MessageEncoding.MessagePack:
            return None
        kind = kind_of_schema(schema.name) if schema is not None else None
        arrays = _arrays_of(kind) if kind is not None else ARRAY_FIELDS
        return lambda data: decode_message(data, arrays)
