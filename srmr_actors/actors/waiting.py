"""Waiting on a condition that message handlers change, with a deadline and no lost wake-ups."""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import Callable

__all__ = ["wait_until"]


async def wait_until(changed: asyncio.Event, done: Callable[[], bool], timeout: float) -> bool:
    """Wait until ``done()`` holds; handlers set ``changed`` after each change. False on timeout.

    The event is cleared before each check, so a change between the check and the wait still wakes us.
    """
    loop = asyncio.get_running_loop()
    deadline = loop.time() + timeout
    while True:
        changed.clear()
        if done():
            return True
        remaining = deadline - loop.time()
        if remaining <= 0:
            return False
        with contextlib.suppress(TimeoutError):
            async with asyncio.timeout(remaining):
                await changed.wait()
