"""A bare Zenoh router, for runs whose processes sit on several hosts (``srmr router``)."""

from __future__ import annotations

import asyncio

import zenoh

__all__ = ["serve_router"]


async def serve_router(config: zenoh.Config) -> None:
    """Hold a router session open until cancelled (Ctrl-C); ``config`` from network.router_session_config."""
    try:
        session = await asyncio.to_thread(zenoh.open, config)
    except zenoh.ZError as exc:
        raise ConnectionError(f"cannot start the router (listen={config.get_json('listen/endpoints')}): "
                              f"{exc}") from None
    with session:
        await asyncio.Event().wait()
