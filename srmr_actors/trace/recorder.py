"""The recorder: one Zenoh session subscribed to ``srmr/<run>/**``, writing what arrives (docs/DESIGN.md §6).

It runs in its own process (the launcher's, or ``srmr record``), so that writing never competes
with the world's or the modules' event loops, and it stops on request, on the world's ``stop``
message, after a duration, or on SIGTERM/Ctrl-C: in every case the MCAP file is finished properly.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import signal
import time
from collections.abc import Callable
from multiprocessing.context import BaseContext
from pathlib import Path

from srmr_actors.parent_watch import stop_with_parent
from srmr_actors.transport import keys
from srmr_actors.transport.auth import ObserverKey
from srmr_actors.transport.bus import Bus, Inbox, Received
from srmr_actors.transport.network import nothing_heard, session_config
from srmr_actors.transport.options import ActorOptions

from .header import unpack
from .writer import TraceWriter

__all__ = ["INBOX_SIZE", "RecorderProcess", "record", "recorder_process"]

log = logging.getLogger("srmr.trace")

INBOX_SIZE = 1_000_000
"""Messages the recorder may fall behind by before it drops (and counts) them."""

_FLUSH_S = 0.5
_POLL_S = 0.05
_DRAIN_S = 0.3
"""Quiet time after a stop request or the world's stop before the file is closed."""


def _is_world_stop(rec: Received) -> bool:
    doc = unpack(rec.payload)
    return doc is not None and doc.get("cmd") == "stop"


async def record(path: str | Path, run: str, endpoint: str, *, listen: str | None = None,
                 config: dict[str, str] | None = None, stop: Callable[[], bool] = lambda: False,
                 on_ready: Callable[[], None] = lambda: None, wait_for_world: float | None = None,
                 on_subscribed: Callable[[], None] = lambda: None,
                 until_world_stops: bool = False, duration: float | None = None,
                 network: ActorOptions | None = None, secret: str | None = None,
                 observer: ObserverKey | None = None) -> dict:
    """Record run ``run`` (reached by connecting to ``endpoint``) into ``path``; return the summary.

    ``listen`` is an endpoint of this session that module processes may connect to instead of the
    world's: a process that bootstraps through the recorder has its session to it before it sends
    anything, so nothing it sends is missed (this is how ``run_actors(trace=...)`` wires a run).
    ``on_subscribed`` is called once the subscriber is declared, ``on_ready`` then too or, with
    ``wait_for_world`` seconds, once the world's liveliness token or a message of the run has been
    seen (the session to the world exists).
    Ends when ``stop()`` turns true, when the world publishes ``stop`` (if ``until_world_stops``),
    after ``duration`` seconds, or when cancelled; then it drains for a moment and closes the file.
    ``network``: the run's router, certificates (the recorder's role) and Zenoh config file;
    ``secret``: the run's, for user/password authentication (as an observer); ``observer``: only the
    observer's credential. A recorder that waits for the world and hears nothing of the run (or,
    with ``observer``, cannot reach it) within ``wait_for_world`` seconds raises TimeoutError in one line.
    """
    if duration is not None and duration <= 0:
        raise ValueError(f"duration {duration}: must be positive (or None for no limit)")
    reason = "cancelled"
    opts = (network or ActorOptions()).replace(run=run, endpoint=endpoint)
    if wait_for_world is not None:
        opts = opts.replace(startup_timeout=wait_for_world)
    session = session_config(opts, "recorder", listen=listen or "", secret=secret, observer=observer)
    unheard = nothing_heard(run, endpoint, wait_for_world or 0, [keys.alive_world(run), keys.all_keys(run)])
    with TraceWriter(path, config) as writer:
        inbox: Inbox[Received] | None = None
        try:
            async with Bus(session) as bus:
                inbox = bus.subscribe(keys.all_keys(run), maxsize=INBOX_SIZE)
                pump: asyncio.Task | None = None
                try:
                    on_subscribed()
                    if wait_for_world is not None and not await _first_word(bus, inbox, run, wait_for_world):
                        raise TimeoutError(unheard)
                    on_ready()
                    ended = asyncio.Event()
                    pump = asyncio.create_task(_pump(inbox, writer, keys.world_ctl(run) if until_world_stops else "",
                                                     ended))
                    reason = await _watch(inbox, writer, stop, duration, ended)
                    await pump
                finally:
                    if pump is not None:
                        pump.cancel()
                    inbox.close()
                    async for rec in inbox:  # what had arrived already, also when cancelled (no await inside)
                        writer.add(rec.key, rec.payload, rec.recv_ns)
        except ConnectionError:  # an observer's client session found no world to connect to
            if observer is None:
                raise
            raise TimeoutError(unheard) from None
        finally:
            summary = writer.close(dropped=inbox.overflows if inbox else 0, stop_reason=reason)
    return summary


async def _first_word(bus: Bus, inbox: Inbox[Received], run: str, timeout: float) -> bool:
    """Whether the world's liveliness token or any message of the run arrives within ``timeout`` seconds."""
    loop = asyncio.get_running_loop()
    deadline = loop.time() + timeout
    watch = bus.watch_liveliness(keys.alive_world(run))
    try:
        while not len(inbox):
            left = deadline - loop.time()
            if left <= 0:
                return False
            with contextlib.suppress(TimeoutError):
                if (await watch.get(min(left, _POLL_S))).alive:
                    return True
        return True
    finally:
        watch.close()


async def _pump(inbox: Inbox[Received], writer: TraceWriter, ctl_key: str, ended: asyncio.Event) -> None:
    """Write every message; a backlog is written without yielding, so no timer runs per message."""
    async for rec in inbox:
        writer.add(rec.key, rec.payload, rec.recv_ns)
        if rec.key == ctl_key and not ended.is_set() and _is_world_stop(rec):
            ended.set()


async def _watch(inbox: Inbox[Received], writer: TraceWriter, stop: Callable[[], bool], duration: float | None,
                 ended: asyncio.Event) -> str:
    """Flush now and then; on a stop condition wait until the bus is quiet (not after ``duration``: a
    run that goes on is never quiet), then close the inbox; what it holds still gets written."""
    loop = asyncio.get_running_loop()
    deadline = None if duration is None else loop.time() + duration
    next_flush = loop.time() + _FLUSH_S
    while True:
        await asyncio.sleep(_POLL_S)
        now = loop.time()
        if now >= next_flush:
            writer.flush()
            next_flush = now + _FLUSH_S
        if ended.is_set():
            reason = "the world stopped the run"
            break
        if stop():
            reason = "stop requested"
            break
        if deadline is not None and now >= deadline:
            reason = "duration elapsed"
            break
    seen = -1 if reason != "duration elapsed" else writer.messages
    while writer.messages != seen:  # this task only runs while the pump waits: the backlog is written
        seen = writer.messages
        await asyncio.sleep(_DRAIN_S)
    inbox.close()
    return reason


def recorder_process(path: str, opts_json: str, listen: str, config_json: str, timeout: float,
                     ready, stop, secret: str | None = None) -> None:
    """Process entry for the launcher: ``ready`` and ``stop`` are multiprocessing Events.

    SIGINT is ignored (the launcher decides when to stop, as for its other children); SIGTERM
    cancels the recording, which still closes the file properly.
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    stop_with_parent()

    async def main() -> None:
        asyncio.get_running_loop().add_signal_handler(signal.SIGTERM, asyncio.current_task().cancel)  # type: ignore[union-attr]
        opts = ActorOptions(**json.loads(opts_json))
        summary = await record(path, opts.run, opts.endpoint, listen=listen, config=json.loads(config_json),
                               stop=stop.is_set, on_ready=ready.set, wait_for_world=timeout, network=opts,
                               secret=secret)
        if summary["missing"] or summary["dropped_by_recorder"]:
            log.warning("trace %s: %d missing seqs, %d dropped", path, summary["missing"],
                        summary["dropped_by_recorder"])

    try:
        asyncio.run(main())
    except asyncio.CancelledError:
        pass


class RecorderProcess:
    """``record`` in a spawned process, connected to the world before this constructor returns.

    The launcher starts the world, then builds one of these, then starts the module processes
    with ``listen`` as their endpoint: they bootstrap through the recorder's listener and reach the
    world (and each other) by gossip as before, but their session to the recorder exists before
    they send their first message, so the trace has no gap at the start. :meth:`stop` is called
    once the others have exited, so the trace ends with the world's ``stop``.
    """

    def __init__(self, ctx: BaseContext, path: str | Path, opts: ActorOptions, listen: str,
                 config: dict[str, str], timeout: float, secret: str | None = None) -> None:
        """``opts``: the run's (the world's endpoint); ``listen``: the recorder's own endpoint, the one
        to give the module processes; ``secret``: the run's, handed over as a spawn argument."""
        self.path = Path(path)
        self._ready = ctx.Event()
        self._stop = ctx.Event()
        self._proc = ctx.Process(target=recorder_process, name="srmr-recorder",
                                 args=(str(path), opts.to_json(), listen, json.dumps(config), timeout,
                                       self._ready, self._stop, secret))
        self._proc.start()
        try:
            deadline = time.monotonic() + timeout
            while not self._ready.wait(0.05):
                if not self._proc.is_alive():
                    raise RuntimeError(f"the trace recorder exited with code {self._proc.exitcode} "
                                       f"before it was ready (trace {path})")
                if time.monotonic() > deadline:
                    raise TimeoutError(f"the trace recorder did not reach the world within {timeout}s "
                                       f"(trace {path})")
        except BaseException:
            self.stop()
            raise

    def stop(self, timeout: float = 60.0) -> None:
        """Let the recorder drain and finish the file; SIGTERM (still a proper close), then SIGKILL."""
        self._stop.set()
        self._proc.join(timeout)
        if self._proc.is_alive():
            self._proc.terminate()
            self._proc.join(5)
        if self._proc.is_alive():
            self._proc.kill()
            self._proc.join(5)
