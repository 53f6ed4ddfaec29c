"""The raw Zenoh round trip between two processes, as zenoh's z_ping/z_pong measure it.

No asyncio, no codec: the pong process echoes every ping from a plain zenoh callback; the ping
side times put -> echo, blocking in the subscriber channel's ``recv`` as z_ping does. docs/DESIGN.md §8
divides our episode and agreement-round times by this number, so the ratio shows what our own
layers add.
"""

from __future__ import annotations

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
    cpu: float
    """CPU seconds both processes spent per round trip (two messages), zenoh's threads included:
    what a busy machine's other jobs change least."""


def _pong(port: int, parent: Connection, tls: Tls | None = None) -> None:
    """Pong process: echo each ping from a zenoh callback until the parent says stop or goes away."""
    with zenoh.open(zenoh_config(listen=[f"tcp/127.0.0.1:{port}"], tls=tls)) as session:
        pub = session.declare_publisher(_PONG, congestion_control=zenoh.CongestionControl.BLOCK)
        session.declare_subscriber(_PING, lambda sample: pub.put(sample.payload))
        cpu = time.process_time()
        parent.send("ready")
        with contextlib.suppress(EOFError, BrokenPipeError):
            parent.recv()  # "cpu?" once the pings are done
            parent.send(time.process_time() - cpu)


def _watch(session: zenoh.Session, pong: BaseProcess, progress: list[float], done: threading.Event) -> None:
    """Close the session, which makes a blocked ``recv`` raise, once pong dies or stops echoing."""
    while not done.wait(0.2):
        if not pong.is_alive() or time.monotonic() - progress[0] > _ECHO_TIMEOUT:
            session.close()
            return


def _ping(port: int, n: int, warmup: int, size: int, pong: BaseProcess, tls: Tls | None) -> tuple[list[int], float]:
    """Ping side, as z_ping: put, then block in the subscriber channel's recv for the echo; also the
    CPU seconds this process spent on all the pings."""
    matched = threading.Event()
    done = threading.Event()
    progress = [time.monotonic()]
    with zenoh.open(zenoh_config(connect=[f"tcp/127.0.0.1:{port}"], tls=tls)) as session:
        sub = session.declare_subscriber(_PONG)
        pub = session.declare_publisher(_PING, congestion_control=zenoh.CongestionControl.BLOCK)
        pub.declare_matching_listener(lambda status: matched.set() if status.matching else None)
        if not matched.wait(_STARTUP_TIMEOUT):
            raise TimeoutError(f"no pong subscriber on tcp/127.0.0.1:{port} within {_STARTUP_TIMEOUT} s")
        watchdog = threading.Thread(target=_watch, args=(session, pong, progress, done), daemon=True)
        watchdog.start()
        data = bytes(i % 10 for i in range(size))
        samples = []
        cpu = time.process_time()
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
        return samples, time.process_time() - cpu


def measure_round_trip(
    n: int = 1000, port: int | None = None, *, warmup: int = 100, size: int = 64, tls: Tls | None = None
) -> RoundTrip:
    """Time ``n`` ping-pongs of ``size`` bytes after ``warmup`` unmeasured ones (over mutual TLS with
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
    pong = ctx.Process(target=_pong, args=(port, there, tls), name="srmr-pong", daemon=True)
    pong.start()
    there.close()
    try:
        deadline = time.monotonic() + _STARTUP_TIMEOUT
        while not here.poll(0.05):
            if not pong.is_alive() or time.monotonic() > deadline:
                raise RuntimeError(f"pong process is not ready on port {port} (exit code {pong.exitcode})")
        here.recv()
        samples, ping_cpu = _ping(port, n, warmup, size, pong, tls)
        here.send("cpu?")
        if not here.poll(_ECHO_TIMEOUT):
            raise RuntimeError("pong process did not report its CPU time")
        pong_cpu = float(here.recv())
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
        cpu=(ping_cpu + pong_cpu) / (warmup + n),
    )
