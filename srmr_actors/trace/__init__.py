"""Message traces (docs/DESIGN.md §6): record a run to MCAP, read it back, replay, verify and render it.

``DecoderFactory`` (from ``decoder``) lets the standard ``mcap`` reader decode our messages:
``mcap.reader.make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages()``.

Pure parts (no networking): ``schemas`` (the channels' JSON Schemas), ``export`` (JSON channels),
``gaps`` (sequence gap counting), ``header`` (a message's header without schema checks), ``writer`` and ``reader`` (the MCAP file), ``keyexpr`` (key filters),
``info`` (what a trace holds), ``verify`` (re-execution of one actor against its recorded inputs)
and ``render`` (the lattice and agreement from a trace alone). Networking: ``recorder`` (subscribe
and write) and ``replay`` (republish with the original timing), both through
:class:`srmr_actors.transport.bus.Bus`. Submodules are imported explicitly.
"""

from .decoder import DecoderFactory

__all__ = ["DecoderFactory", "decoder", "export", "gaps", "header", "info", "keyexpr", "reader", "recorder",
           "render", "replay", "schemas", "verify", "writer"]
