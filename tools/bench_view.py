"""What the live view costs a run (``srmr bench --actors``): the world's per-timestep frame hook
with nobody watching, and with a viewer subscribed, measured on real Zenoh sessions."""

from __future__ import annotations

import asyncio
import time

import numpy as np

from srmr_actors.transport import keys
from srmr_actors.transport.bus import Bus
from srmr_actors.transport.config import free_port, zenoh_config
from srmr_actors.view.feed import FrameFeed
from world import Lattice, rectangle

__all__ = ["bench_view", "frame_cost"]


async def _measure(unwatched: int, watched: int) -> dict[str, float]:
    endpoint, run = f"tcp/127.0.0.1:{free_port()}", "benchview"
    lat = Lattice(rectangle(5, 3).cells)
    async with Bus(zenoh_config(listen=[endpoint])) as world, Bus(zenoh_config(connect=[endpoint])) as viewer:
        feed = FrameFeed(world, run, np.zeros((0, 2)))
        t0 = time.perf_counter_ns()
        for t in range(unwatched):
            feed.show(0, t, lat)
        idle_ns = (time.perf_counter_ns() - t0) / unwatched
        sent_idle = feed.sent
        inbox = viewer.subscribe(keys.view_frames(run), maxsize=watched + 1)
        async with asyncio.timeout(10):
            while not feed.watched:
                await asyncio.sleep(0.01)
        t0 = time.perf_counter_ns()
        for t in range(watched):
            feed.show(0, t, lat)
        watched_ns = (time.perf_counter_ns() - t0) / watched
        inbox.close()
    return {"unwatched_ns": idle_ns, "unwatched_sent": sent_idle, "watched_us": watched_ns / 1e3}


def frame_cost(unwatched: int = 200_000, watched: int = 5_000) -> dict[str, float]:
    """Per-timestep cost of the world's frame hook (5x3), unwatched (ns) and watched (us)."""
    return asyncio.run(_measure(unwatched, watched))


def bench_view() -> None:
    c = frame_cost()
    print(f"live-view frame hook per timestep (5x3): {c['unwatched_ns']:.0f} ns with no viewer "
          f"({c['unwatched_sent']:.0f} frames sent), {c['watched_us']:.1f} us with one subscribed")
