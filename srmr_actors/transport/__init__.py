"""Zenoh transport (docs/DESIGN.md §5): keys, msgpack codec and schemas, delay/loss shim, asyncio bus.

Submodules are imported explicitly (``from srmr_actors.transport.codec import decode``) so that
pure users such as the in-process engine and the actor protocol never load zenoh: only the
submodules that open sessions (bus, config, pingpong, router, skeleton) import it.
"""

__all__ = ["access", "auth", "bus", "certs", "codec", "config", "keys", "messages", "pingpong", "router", "shim",
           "skeleton"]
