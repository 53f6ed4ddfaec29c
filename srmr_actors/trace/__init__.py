"""Message traces (docs/DESIGN.md §6): record a run to MCAP, read it back, replay, verify and render it.

Pure parts (no networking): ``gaps`` (sequence gap counting), ``header`` (a message's header
without schema checks), ``writer`` and ``reader`` (the MCAP file), ``keyexpr`` (key filters),
``info`` (what a trace holds), ``verify`` (re-execution of one actor against its recorded inputs)
and ``render`` (the lattice and agreement from a trace alone). Networking: ``recorder`` (subscribe
and write) and ``replay`` (republish with the original timing), both through
:class:`srmr_actors.transport.bus.Bus`. Submodules are imported explicitly.
"""

__all__ = ["gaps", "header", "info", "keyexpr", "reader", "recorder", "render", "replay", "verify", "writer"]
