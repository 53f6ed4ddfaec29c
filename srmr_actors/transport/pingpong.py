"""The raw Zenoh round trip between two processes, as zenoh's z_ping/z_pong measure it.

No asyncio, no codec: the pong process echoes every ping from a plain zenoh callback; the ping
side times put -> echo, blocking in the subscriber channel's ``recv`` as z_ping does. With
``asyncio_sides`` both sides instead hand every sample to an asyncio loop with
``call_soon_threadsafe`` and answer from there: the floor of an exchange between two actors that
wait on their loops. ``srmr bench --actors`` reports both beside its skeleton references
(docs/DESIGN.md §8).
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import multiprocessing
import statistics
import threading
import time
from dataclasses import dataclass
from multiprocessing.connection import Connection
from multiprocessing.process import BaseProcess

import zenoh

from .config import Tls, free_port, zenoh_config

__all__ = ["RoundTrip", "measure_round_trip"]

_PING = "srmr-bench/ping"
_PONG = "srmr-bench/pong"
_STARTUP_TIMEOUT = 20.0
"""Seconds for the spawned pong process to import zenoh and declare its entities."""
_ECHO_TIMEOUT = 5.0
"""Seconds without an echo after which the pong side is taken for gone."""


@dataclass(frozen=True)
class RoundTrip:
    """Round-trip times of one measurement, in seconds."""

    n: int
    """Samples measured (after warmup)."""
    median: float
    p90: float
    mean: float


def _pong(port: int, parent: Connection, asyncio_sides: bool, tls: Tls | None = None) -> None:
    """Pong process: echo each ping (from the zenoh callback, or from an asyncio loop the callback
    hands it to) until the parent says stop or goes away."""
    with zenoh.open(zenoh_config(listen=[f"tcp/127.0.0.1:{port}"], tls=tls)) as session:
        pub = session.declare_publisher(_PONG, congestion_control=zenoh.CongestionControl.BLOCK)
        if not asyncio_sides:
            session.declare_subscriber(_PING, lambda sample: pub.put(sample.payload))
            parent.send("ready")
            with contextlib.suppress(EOFError):
                parent.recv()
            return

        async def serve() -> None:
            loop = asyncio.get_running_loop()

            def echo(payload: bytes) -> None:
                pub.put(payload)

            session.declare_subscriber(
                _PING, lambda sample: loop.call_soon_threadsafe(echo, sample.payload.to_bytes()))
            parent.send("ready")
            with contextlib.suppress(EOFError):
                await asyncio.to_thread(parent.recv)

        asyncio.run(serve())


def _watch(session: zenoh.Session, pong: BaseProcess, progress: list[float], done: threading.Event) -> None:
    """Close the session, which makes a blocked ``recv`` raise, once pong dies or stops echoing."""
    while not done.wait(0.2):
        if not pong.is_alive() or time.monotonic() - progress[0] > _ECHO_TIMEOUT:
            session.close()
            return


def _async_ping(pub: zenoh.Publisher, echoes: list, data: bytes, count: int, progress: list[float]) -> list[int]:
    """Ping side on an asyncio loop: the subscriber callback hands each echo over with
    call_soon_threadsafe (``echoes[0]`` is the callback's hook)."""

    async def pings() -> list[int]:
        loop = asyncio.get_running_loop()
        waiting: list[asyncio.Future[None]] = []

        def arrived() -> None:
            if waiting and not waiting[0].done():
                waiting[0].set_result(None)

        echoes[0] = lambda: loop.call_soon_threadsafe(arrived)
        out = []
        for _ in range(count):
            progress[0] = time.monotonic()
            waiting[:] = [loop.create_future()]
            start = time.perf_counter_ns()
            pub.put(data)
            await asyncio.wait_for(waiting[0], _ECHO_TIMEOUT)
            out.append(time.perf_counter_ns() - start)
        echoes[0] = lambda: None
        return out

    return asyncio.run(pings())


def _ping(port: int, n: int, warmup: int, size: int, pong: BaseProcess, asyncio_sides: bool,
          tls: Tls | None) -> list[int]:
    """Ping side, as z_ping: put, then block in the subscriber channel's recv for the echo (or, with
    ``asyncio_sides``, await it on an asyncio loop)."""
    matched = threading.Event()
    done = threading.Event()
    progress = [time.monotonic()]
    with zenoh.open(zenoh_config(connect=[f"tcp/127.0.0.1:{port}"], tls=tls)) as session:
        echoes: list = [lambda: None]
        sub = session.declare_subscriber(_PONG, lambda _sample: echoes[0]()) if asyncio_sides \
            else session.declare_subscriber(_PONG)
        pub = session.declare_publisher(_PING, congestion_control=zenoh.CongestionControl.BLOCK)
        pub.declare_matching_listener(lambda status: matched.set() if status.matching else None)
        if not matched.wait(_STARTUP_TIMEOUT):
            raise TimeoutError(f"no pong subscriber on tcp/127.0.0.1:{port} within {_STARTUP_TIMEOUT} s")
        watchdog = threading.Thread(target=_watch, args=(session, pong, progress, done), daemon=True)
        watchdog.start()
        data = bytes(i % 10 for i in range(size))
        if asyncio_sides:
            try:
                return _async_ping(pub, echoes, data, warmup + n, progress)[warmup:]
            finally:
                done.set()
                watchdog.join()
        samples = []
        try:
            for i in range(warmup + n):
                progress[0] = time.monotonic()
                start = time.perf_counter_ns()
                pub.put(data)
                sub.recv()
                elapsed = time.perf_counter_ns() - start
                if i >= warmup:
                    samples.append(elapsed)
        except zenoh.ZError as exc:
            raise RuntimeError(f"pong stopped echoing after {i} pings (alive: {pong.is_alive()})") from exc
        finally:
            done.set()
            watchdog.join()
        return samples


def measure_round_trip(
    n: int = 1000, port: int | None = None, *, warmup: int = 100, size: int = 64,
    asyncio_sides: bool = False, tls: Tls | None = None
) -> RoundTrip:
    """Time ``n`` ping-pongs of ``size`` bytes after ``warmup`` unmeasured ones (with
    ``asyncio_sides``, between two asyncio loops fed by call_soon_threadsafe; over mutual TLS with
    ``tls``, both sides showing the same certificate).

    Pong runs in a process started with the 'spawn' method, listening on tcp/127.0.0.1:``port``
    (a free port if None); it is always terminated before this returns or raises.
    """
    for name, value, least in (("n", n, 1), ("warmup", warmup, 0), ("size", size, 0)):
        if isinstance(value, bool) or not isinstance(value, int) or value < least:
            raise ValueError(f"{name}={value!r} is invalid; use an int >= {least}")
    port = free_port() if port is None else port
    ctx = multiprocessing.get_context("spawn")
    # A pipe, not multiprocessing.Event: Event.set() deadlocks once a waiting process was killed.
    here, there = ctx.Pipe()
    pong = ctx.Process(target=_pong, args=(port, there, asyncio_sides, tls), name="srmr-pong", daemon=True)
    pong.start()
    there.close()
    try:
        deadline = time.monotonic() + _STARTUP_TIMEOUT
        while not here.poll(0.05):
            if not pong.is_alive() or time.monotonic() > deadline:
                raise RuntimeError(f"pong process is not ready on port {port} (exit code {pong.exitcode})")
        here.recv()
        samples = _ping(port, n, warmup, size, pong, asyncio_sides, tls)
    finally:
        here.close()  # pong's recv() ends with EOFError: it closes its session and exits
        pong.join(2.0)
        if pong.is_alive():
            pong.kill()
            pong.join(2.0)
    seconds = sorted(ns / 1e9 for ns in samples)
    return RoundTrip(
        n=n,
        median=statistics.median(seconds),
        p90=seconds[math.ceil(0.9 * n) - 1],  # nearest rank
        mean=statistics.fmean(seconds),
    )
