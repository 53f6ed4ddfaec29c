"""Republish a trace onto Zenoh with its original timing, like ``ros2 bag play`` (docs/DESIGN.md §6).

Messages go out in recorded receive-time order, message i at ``start + (log_i - log_0) / rate``.
The wait is an asyncio sleep to within a millisecond of the target and a spin after it; every
message's lateness (send time minus target) is measured and returned, so a report can show how
close to the recorded timing a replay came.
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple

import msgpack
import numpy as np

from srmr_actors.transport import keys
from srmr_actors.transport.bus import Bus
from srmr_actors.transport.network import session_config
from srmr_actors.transport.options import ActorOptions

from .header import unpack
from .keyexpr import key_filter
from .reader import Trace

__all__ = ["Planned", "ReplayReport", "plan", "replay", "retarget"]

_SPIN_NS = 1_000_000
"""Below this distance to the target, spin instead of sleeping (sleeps wake up late)."""


class Planned(NamedTuple):
    """One message to send: its offset from the first (ns, at rate 1), key and payload."""

    offset_ns: int
    key: str
    payload: bytes


def retarget(key: str, payload: bytes, run: str) -> tuple[str, bytes]:
    """The key and payload under run id ``run``: the key's run chunk and the header's ``run`` field.

    Other fields keep their recorded values (stamp and seq included); a payload that is not a
    srmr message is passed on unchanged.
    """
    keys.check_run(run)
    parts = key.split("/")
    if len(parts) < 3 or parts[0] != "srmr":
        raise ValueError(f"key {key!r} is not under 'srmr/<run>/'; it cannot move to run {run!r}")
    parts[1] = run
    doc = unpack(payload)
    if doc is not None and "run" in doc:
        doc["run"] = run
        payload = msgpack.packb(doc, use_bin_type=True)
    return "/".join(parts), payload


def plan(trace: Trace, *, key_pattern: str | None = None, run: str | None = None) -> list[Planned]:
    """The messages to send, in receive-time order (stable), filtered by key, moved to ``run``."""
    keep = key_filter(key_pattern)
    chosen = sorted((m for m in trace.messages if keep(m.key)), key=lambda m: m.log_ns)
    if not chosen:
        raise ValueError(f"no message of {trace.path} matches the keys {key_pattern!r}")
    first = chosen[0].log_ns
    out = []
    for m in chosen:
        key, payload = (m.key, m.payload) if run is None else retarget(m.key, m.payload, run)
        out.append(Planned(m.log_ns - first, key, payload))
    return out


@dataclass(frozen=True)
class ReplayReport:
    """What a replay sent and how close to the recorded timing."""

    sent: int
    loops: int
    lateness_ns: np.ndarray
    """Per message sent: actual send time minus its target, ns (>= 0 but for clock granularity)."""

    def lateness_us(self) -> dict[str, float]:
        """Median, 90th and 99th percentile and maximum lateness, microseconds."""
        if not len(self.lateness_ns):
            return {}
        q = np.percentile(self.lateness_ns, [50, 90, 99]) / 1e3
        return {"p50": float(q[0]), "p90": float(q[1]), "p99": float(q[2]),
                "max": float(self.lateness_ns.max() / 1e3)}


async def _wait_until(target_ns: int) -> None:
    """An asyncio sleep to within ``_SPIN_NS`` of the target, then a spin.

    Not a blocking sleep for the last stretch: on a busy machine ``time.sleep(50e-6)`` was measured
    to return after ~300 us, while a spin is only late when the process is preempted.
    """
    left = target_ns - time.perf_counter_ns()
    if left > 2 * _SPIN_NS:
        await asyncio.sleep((left - _SPIN_NS) / 1e9)
    while time.perf_counter_ns() < target_ns:
        pass


async def replay(messages: list[Planned], endpoint: str, *, connect: bool = False, rate: float = 1.0,
                 loop: bool = False, wait_for: str | None = None, wait_timeout: float = 30.0,
                 delay: float = 0.0, stop: Callable[[], bool] = lambda: False,
                 network: ActorOptions | None = None) -> ReplayReport:
    """Publish ``messages`` (from :func:`plan`) at ``rate`` times the recorded speed.

    The session listens on ``endpoint`` (subscribers connect to the replay, as to a world), or
    connects to it with ``connect``. With ``wait_for`` (a liveliness key expression) the first
    message waits until a token on it is alive: a subscriber that declares its token after its
    subscription is then known to hear everything. ``loop`` repeats until cancelled or ``stop()``.
    ``network``: a router to connect to instead, certificates (the replay's role), a Zenoh config file.
    """
    if not rate > 0:
        raise ValueError(f"rate {rate}: must be positive (1 = recorded speed)")
    if delay < 0:
        raise ValueError(f"delay {delay}: must be 0 or more seconds")
    config = session_config((network or ActorOptions()).replace(endpoint=endpoint), "replay", serve=not connect)
    lateness: list[int] = []
    loops = 0
    async with Bus(config) as bus:
        if wait_for:
            if not await bus.wait_alive(wait_for, wait_timeout):
                raise TimeoutError(f"replay: no liveliness token on {wait_for!r} within {wait_timeout}s")
        await asyncio.sleep(delay)
        while True:
            start = time.perf_counter_ns()
            for m in messages:
                target = start + int(m.offset_ns / rate)
                await _wait_until(target)
                lateness.append(time.perf_counter_ns() - target)
                bus.put_raw(m.key, m.payload)
                if stop():
                    break
            loops += 1
            if not loop or stop():
                break
        await asyncio.sleep(0.2)  # let the last messages leave before the session closes
    return ReplayReport(len(lateness), loops, np.array(lateness, dtype=np.int64))
