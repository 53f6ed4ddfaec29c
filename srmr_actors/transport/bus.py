"""The asyncio side of Zenoh: one session per process, samples moved onto the event loop.

Zenoh calls back on its own threads; those callbacks only copy the sample and hand it to the loop,
so they never block zenoh (docs/DESIGN.md §5). They run on zenoh's network thread itself (not on
the extra Python thread zenoh would put between them by default). Waking a sleeping loop is the
expensive part of a message on a small machine (a thread wake each), so every inbox of a bus
shares one :class:`_Handoff`: samples that arrive while a wake is already on its way ride along
with it, and the loop takes the whole burst in one go instead of one ``call_soon_threadsafe`` per
sample. Everything opened through a
:class:`Bus` is closed when its ``async with`` block ends, whatever ends it. Actors see inboxes of
plain tuples and outboxes that take a body dict; only this module, config.py, pingpong.py and
skeleton.py import zenoh.
"""

from __future__ import annotations

import asyncio
import collections
import contextlib
import logging
import threading
import time
from collections.abc import Callable, Iterator, Mapping
from types import TracebackType
from typing import Any, Generic, NamedTuple, Protocol, Self, TypeVar

import zenoh

from .auth import forget_dictionary
from .codec import WORLD, Encoder
from .config import on_network_thread
from .keys import parse
from .shim import Link, Shim

__all__ = ["Bus", "Inbox", "Outbox", "Presence", "Received", "WatchedOutbox"]

_T = TypeVar("_T")
log = logging.getLogger("srmr.bus")


class Received(NamedTuple):
    """One sample as a subscriber saw it."""

    key: str
    payload: bytes
    recv_ns: int
    """Receiver's wall clock when zenoh handed the sample over, ns since the epoch."""


class Presence(NamedTuple):
    """A liveliness token appeared (alive) or went away, e.g. because its process died."""

    key: str
    alive: bool


class _Undeclarable(Protocol):
    def undeclare(self) -> None: ...


class _Handoff:
    """Moves items from zenoh's threads onto the loop: one ``call_soon_threadsafe`` per burst.

    A zenoh thread appends (inbox, item) and schedules a drain only if none is pending; the drain
    clears that flag *before* it takes items, so an item appended meanwhile is either taken by this
    drain or schedules the next one: nothing waits for a wake that never comes.
    """

    def __init__(self, loop: asyncio.AbstractEventLoop) -> None:
        self._loop = loop
        self._items: collections.deque[tuple[Inbox[Any], Any]] = collections.deque()
        self._scheduled = False
        self.wakes = 0
        """Drains scheduled so far (each one thread hand-off)."""

    def put(self, inbox: Inbox[Any], item: Any) -> None:
        """Runs on a zenoh thread: queue, and wake the loop unless a wake is already pending."""
        self._items.append((inbox, item))
        if self._scheduled:
            return
        self._scheduled = True
        self.wakes += 1
        try:
            self._loop.call_soon_threadsafe(self._drain)
        except RuntimeError:  # the loop is closed: nobody is left to read
            pass

    def _drain(self) -> None:
        self._scheduled = False
        items = self._items
        while items:
            inbox, item = items.popleft()
            inbox._push(item)


class Inbox(Generic[_T]):
    """A bounded queue fed by one zenoh subscriber; made by :meth:`Bus.subscribe`.

    When the queue holds ``maxsize`` items, new ones are counted in :attr:`overflows` and dropped,
    because blocking would stall zenoh's threads. Closing stops the subscriber; items already
    queued can still be read, after which :meth:`get` raises EOFError and iteration ends.
    """

    def __init__(
        self,
        key_expr: str,
        maxsize: int,
        handoff: _Handoff,
        declare: Callable[[Callable[[_T], None]], _Undeclarable],
        on_close: Callable[[Inbox[_T]], None],
        wake: asyncio.Event | None = None,
    ) -> None:
        """Internal: ``declare`` registers the thread-safe feed with zenoh and returns the entity;
        ``wake`` is set too on each item (for a reader of several inboxes that uses :meth:`pop`)."""
        if isinstance(maxsize, bool) or not isinstance(maxsize, int) or maxsize < 1:
            raise ValueError(f"maxsize={maxsize!r} is invalid; use an int >= 1")
        self._key_expr = key_expr
        self._maxsize = maxsize
        self._handoff = handoff
        self._items: collections.deque[_T] = collections.deque()
        self._ready = asyncio.Event()
        self._closed = False
        self._overflows = 0
        self._on_close = on_close
        self._wake = wake
        self._entity = declare(self._from_zenoh)

    @property
    def key_expr(self) -> str:
        """What this inbox subscribes to."""
        return self._key_expr

    @property
    def overflows(self) -> int:
        """Items dropped because the queue was full."""
        return self._overflows

    @property
    def closed(self) -> bool:
        """Whether the subscriber has been undeclared."""
        return self._closed

    def __len__(self) -> int:
        return len(self._items)

    def _from_zenoh(self, item: _T) -> None:
        """Runs on a zenoh thread: hand over, never block."""
        self._handoff.put(self, item)

    def _push(self, item: _T) -> None:
        if self._closed:
            return
        if len(self._items) >= self._maxsize:
            self._overflows += 1
            return
        self._items.append(item)
        self._ready.set()
        if self._wake is not None:
            self._wake.set()

    def pop(self) -> _T | None:
        """The next item if one is queued, else None: never waits."""
        return self._items.popleft() if self._items else None

    async def _next(self) -> _T:
        while not self._items:
            if self._closed:
                raise EOFError(f"inbox {self._key_expr!r} is closed and drained")
            self._ready.clear()
            await self._ready.wait()
        return self._items.popleft()

    async def get(self, timeout: float) -> _T:
        """The next item; TimeoutError after ``timeout`` seconds, EOFError once closed and drained."""
        async with asyncio.timeout(timeout):
            return await self._next()

    def __aiter__(self) -> Inbox[_T]:
        return self

    async def __anext__(self) -> _T:
        try:
            return await self._next()
        except EOFError:
            raise StopAsyncIteration from None

    def close(self) -> None:
        """Undeclare the subscriber and wake readers; idempotent."""
        if self._closed:
            return
        self._closed = True
        self._entity.undeclare()
        self._ready.set()
        self._on_close(self)


class _Together:
    """Sends the puts that outboxes made on the loop thread during one loop iteration back to back,
    at its end. Each put wakes zenoh's transmit thread unless it is still awake from the last one;
    a process's modules sending their round values one task switch apart pay a wake each, sent
    together they pay about one."""

    def __init__(self, loop: asyncio.AbstractEventLoop) -> None:
        self._loop = loop
        self._items: list[tuple[Outbox, bytes]] = []

    def add(self, outbox: Outbox, payload: bytes) -> None:
        if not self._items:
            self._loop.call_soon(self.flush)
        self._items.append((outbox, payload))

    def flush(self) -> None:
        items, self._items = self._items, []
        for outbox, payload in items:
            outbox._send_now(payload, counted=True)


class Outbox:
    """Publishes one key for one sender, filling the header; made by :meth:`Bus.publisher`.

    ``seq`` counts this sender's messages on the key from 0 without gaps *at the sender*. A message
    the shim drops has still consumed its seq (the loss happens "in the network"), so receivers
    see the gap, as the recorder's gap report expects. With random delays, messages may also
    arrive out of order. ``stamp`` is taken when :meth:`put` is called, before any shim delay.
    Delivery is reliable with congestion control BLOCK: zenoh itself never drops silently, and a
    full transmit queue makes :meth:`put` wait (back-pressure on the loop) rather than lose data.
    :meth:`put` may be called from a zenoh thread too (a turn answered in its callback): seq and
    send happen under a lock, and a shim delay is then scheduled on the loop thread-safely.
    An outbox made with ``together`` sends what it is given on the loop thread at the end of the
    loop's iteration, beside the other such outboxes' messages (see :class:`_Together`); its
    :attr:`sent` counts such a message when it is given, so a report built in the same iteration
    counts it (as a re-execution from a trace does).
    """

    def __init__(
        self,
        publisher: zenoh.Publisher,
        *,
        src: int,
        run: str,
        link: Link,
        shim: Shim | None,
        loop: asyncio.AbstractEventLoop,
        on_close: Callable[[Outbox], None],
        together: _Together | None = None,
    ) -> None:
        """Internal: use :meth:`Bus.publisher`."""
        self._together = together
        self._publisher = publisher
        self._key = str(publisher.key_expr)
        self._encoder = Encoder(run, src)
        self._link = link
        self._shim = shim
        self._loop = loop
        self._on_close = on_close
        self._seq = 0
        self.last_payload = b""
        """The bytes of the last message given to :meth:`put` (sent, waiting out a delay, or dropped)."""
        self._sent = 0
        self._dropped = 0
        self._pending: set[asyncio.TimerHandle] = set()
        self._closed = False
        self._lock = threading.RLock()  # zenoh delivers to local subscribers inside put: may re-enter
        self._loop_thread = threading.get_ident()

    @property
    def key(self) -> str:
        """The key published to."""
        return self._key

    @property
    def sent(self) -> int:
        """Messages handed to zenoh so far (with ``together``: or given to go out at this iteration's end)."""
        return self._sent

    @property
    def dropped(self) -> int:
        """Messages the shim dropped, or still delayed at close (their seqs are gaps at the receiver)."""
        return self._dropped

    @property
    def pending(self) -> int:
        """Messages waiting out a shim delay."""
        return len(self._pending)

    def put(self, body: Mapping[str, Any], *, ep: int, t: int) -> int:
        """Encode and send ``body`` (now, after the shim's delay, or never if dropped); return its seq."""
        with self._lock:
            if self._closed:
                raise RuntimeError(f"outbox {self._key!r} is closed")
            seq = self._seq
            payload = self.last_payload = self._encoder.encode(ep, t, seq, time.time_ns(), body)
            self._seq += 1
            delay = 0.0 if self._shim is None else self._shim.draw(self._link)
            if delay is None:
                self._dropped += 1
            elif delay <= 0.0:
                self._send(payload)
            elif threading.get_ident() == self._loop_thread:
                self._send_later(delay, payload)
            else:
                self._loop.call_soon_threadsafe(self._send_later, delay, payload)
        return seq

    def _send(self, payload: bytes) -> None:
        if self._together is not None and threading.get_ident() == self._loop_thread:
            self._sent += 1  # goes out at the end of this loop iteration
            self._together.add(self, payload)
        else:
            self._send_now(payload)

    def _send_now(self, payload: bytes, counted: bool = False) -> None:
        with self._lock:
            if self._closed:  # only a message still waiting to go out together can come late
                self._dropped += 1
                self._sent -= counted
                return
            self._publisher.put(payload)
            self._sent += not counted

    def _send_later(self, delay: float, payload: bytes) -> None:
        if self._closed:  # closed while the hand-off from a zenoh thread was on its way
            self._dropped += 1
            return

        def fire() -> None:
            self._pending.discard(handle)
            with self._lock:
                self._send(payload)

        handle = self._loop.call_later(delay, fire)
        self._pending.add(handle)

    def close(self) -> None:
        """Send what waits to go out together, cancel messages still in their shim delay (lost, as at
        a crash) and undeclare; idempotent."""
        if self._together is not None and not self._closed:
            self._together.flush()
        with self._lock:
            if self._closed:
                return
            self._closed = True
            for handle in self._pending:
                handle.cancel()
            self._dropped += len(self._pending)
            self._pending.clear()
            self._publisher.undeclare()
        self._on_close(self)


class WatchedOutbox:
    """Publishes raw bytes on one key, best effort, and knows whether anyone subscribes to it; made
    by :meth:`Bus.watched_publisher`, for data worth sending only while someone looks (live views).

    ``matching`` is kept by zenoh's matching listener (a bool stored from zenoh's thread), so
    checking it costs an attribute read: a caller builds nothing while nobody subscribes.
    Congestion control DROP: a slow subscriber never makes the publisher wait.
    """

    def __init__(self, publisher: zenoh.Publisher, on_close: Callable[[WatchedOutbox], None]) -> None:
        """Internal: use :meth:`Bus.watched_publisher`."""
        self._publisher = publisher
        self._on_close = on_close
        self.matching = False
        """Whether a subscriber matches the key now (as zenoh last told)."""
        self.sent = 0
        self._listener = publisher.declare_matching_listener(self._on_matching)

    def _on_matching(self, status: zenoh.MatchingStatus) -> None:
        self.matching = status.matching  # zenoh thread: a single store, nothing that could block

    def put(self, payload: bytes) -> None:
        self._publisher.put(payload)
        self.sent += 1

    def close(self) -> None:
        """Undeclare the listener and the publisher; idempotent."""
        if self._listener is None:
            return
        self._listener.undeclare()
        self._listener = None
        self._publisher.undeclare()
        self._on_close(self)


def _close_late_session(opening: asyncio.Future[zenoh.Session]) -> None:
    """A session that finished opening after its opener was cancelled must still be closed."""
    if not opening.cancelled() and opening.exception() is None:
        opening.result().close()


class Bus:
    """One zenoh session bound to the running asyncio loop; use as ``async with Bus(cfg) as bus``."""

    def __init__(self, config: zenoh.Config) -> None:
        """``config`` usually comes from :func:`config.zenoh_config`."""
        self._config = config
        self._stack = contextlib.AsyncExitStack()
        self._session: zenoh.Session | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._handoff: _Handoff | None = None
        self._together: _Together | None = None
        self._entities: set[Inbox[Any] | Outbox | WatchedOutbox] = set()
        self._used = False

    async def __aenter__(self) -> Self:
        if self._used:
            raise RuntimeError("a Bus is opened once; make a new one")
        self._used = True
        self._loop = asyncio.get_running_loop()
        self._handoff = _Handoff(self._loop)
        self._together = _Together(self._loop)
        opening = asyncio.ensure_future(asyncio.to_thread(zenoh.open, self._config))
        try:
            session = await asyncio.shield(opening)
        except asyncio.CancelledError:
            opening.add_done_callback(_close_late_session)
            raise
        except zenoh.ZError as exc:
            listen = self._config.get_json("listen/endpoints")
            connect = self._config.get_json("connect/endpoints")
            raise ConnectionError(
                f"cannot open a zenoh session (listen={listen}, connect={connect}): {exc}"
            ) from exc
        finally:
            forget_dictionary(self._config)  # zenoh has read the passwords; keep them off the disk
        self._session = self._stack.enter_context(session)  # closed last
        self._stack.callback(self._close_entities)
        return self

    async def __aexit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self._session = None
        await self._stack.aclose()

    def _close_entities(self) -> None:
        """Subscribers first: a sample that arrives while the bus closes must find no handler that
        would answer it on an outbox already closed."""
        for entity in sorted(self._entities, key=lambda e: not isinstance(e, Inbox)):
            entity.close()

    def _live(self) -> tuple[zenoh.Session, asyncio.AbstractEventLoop]:
        if self._session is None or self._loop is None:
            raise RuntimeError("the bus is not open; use it inside 'async with Bus(config) as bus'")
        return self._session, self._loop

    def _live_handoff(self) -> tuple[zenoh.Session, _Handoff]:
        session, _ = self._live()
        if self._handoff is None:
            raise RuntimeError("the bus is not open; use it inside 'async with Bus(config) as bus'")
        return session, self._handoff

    def flush(self) -> None:
        """Send now what outboxes made with ``together`` hold for the end of this loop iteration
        (before a message that must follow them, such as a report counting them)."""
        if self._together is not None:
            self._together.flush()

    @property
    def wakes(self) -> int:
        """Thread hand-offs onto the loop so far: at most one per sample, fewer when samples come in bursts."""
        return 0 if self._handoff is None else self._handoff.wakes

    def subscribe(
        self, key_expr: str, maxsize: int = 10000, *, on_thread: Callable[[Received], bool] | None = None,
        wake: asyncio.Event | None = None,
    ) -> Inbox[Received]:
        """Receive every sample on ``key_expr`` (wildcards allowed) as (key, payload, recv_ns).

        ``on_thread``, if given, sees each sample first, on the zenoh thread that delivers it: a
        protocol step that needs no waiting (answer a turn) is taken there, without a hand-off to
        the loop, and returns True; anything it returns False for goes to the inbox as usual. It
        must not block, and must guard (with a lock) whatever it shares with the loop. An exception
        it raises is logged and the sample dropped: zenoh's thread must survive it. ``wake``, if
        given, is set on the loop with each sample queued (one event for a reader of many inboxes).
        """
        session, handoff = self._live_handoff()

        def declare(feed: Callable[[Received], None]) -> zenoh.Subscriber[None]:
            def on_sample(sample: zenoh.Sample) -> None:
                rec = Received(str(sample.key_expr), sample.payload.to_bytes(), time.time_ns())
                if on_thread is None:
                    feed(rec)
                    return
                try:
                    if not on_thread(rec):
                        feed(rec)
                except Exception:
                    if self._session is not None:  # not a sample that met an outbox the closing bus shut
                        log.exception("handler of %r failed on a zenoh thread; the sample is dropped", rec.key)

            return session.declare_subscriber(key_expr, on_network_thread(on_sample))

        inbox: Inbox[Received] = Inbox(key_expr, maxsize, handoff, declare, self._entities.discard, wake)
        self._entities.add(inbox)
        return inbox

    def publisher(
        self, key: str, *, src: int, run: str, shim: Shim | None = None, together: bool = False
    ) -> Outbox:
        """An outbox for sender ``src`` on ``key``, a key of run ``run`` (see keys.py).

        The shim link is (src, the key's module id, or WORLD for world keys): each (sender, key)
        pair draws its own fate. On a key several neighbours subscribe to, they all share it.
        ``together``: messages put on the loop go out at the end of its iteration, back to back
        with the other such outboxes' (for traffic several actors of a process send at once).
        """
        session, loop = self._live()
        key_run, kind, mid = parse(key)
        if key_run != run or kind == "alive":
            raise ValueError(f"key {key!r} is not a data key of run {run!r}; build it with keys.py")
        if isinstance(src, bool) or not isinstance(src, int) or src < WORLD:
            raise ValueError(f"src={src!r} is invalid; use WORLD (-1) or a module id >= 0")
        publisher = session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK)
        link = (src, WORLD if mid is None else mid)
        outbox = Outbox(
            publisher, src=src, run=run, link=link, shim=shim, loop=loop, on_close=self._entities.discard,
            together=self._together if together else None,
        )
        self._entities.add(outbox)
        return outbox

    def watched_publisher(self, key: str) -> WatchedOutbox:
        """A best-effort raw publisher on ``key`` that knows whether anyone subscribes (see WatchedOutbox)."""
        session, _ = self._live()
        publisher = session.declare_publisher(key, congestion_control=zenoh.CongestionControl.DROP)
        outbox = WatchedOutbox(publisher, self._entities.discard)
        self._entities.add(outbox)
        return outbox

    def put_raw(self, key: str, payload: bytes) -> None:
        """Publish bytes as they are (tests, replay): reliable, congestion control BLOCK."""
        session, _ = self._live()
        session.put(key, payload, congestion_control=zenoh.CongestionControl.BLOCK)

    @contextlib.contextmanager
    def token(self, key: str) -> Iterator[None]:
        """Hold a liveliness token on ``key`` for the block; it vanishes too if the process dies."""
        session, _ = self._live()
        with session.liveliness().declare_token(key):
            yield

    def watch_liveliness(self, key_expr: str, maxsize: int = 10000) -> Inbox[Presence]:
        """Presence events for tokens on ``key_expr``, starting with those alive now (history)."""
        session, handoff = self._live_handoff()

        def declare(feed: Callable[[Presence], None]) -> zenoh.Subscriber[None]:
            def on_sample(sample: zenoh.Sample) -> None:
                feed(Presence(str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT))

            return session.liveliness().declare_subscriber(key_expr, on_network_thread(on_sample), history=True)

        inbox: Inbox[Presence] = Inbox(key_expr, maxsize, handoff, declare, self._entities.discard)
        self._entities.add(inbox)
        return inbox

    async def alive_now(self, key_expr: str, settle: float = 0.3) -> list[str]:
        """Keys of the tokens on ``key_expr`` that are alive, as seen within ``settle`` seconds."""
        watch = self.watch_liveliness(key_expr)
        alive: set[str] = set()
        try:
            async with asyncio.timeout(settle):
                while True:
                    p = await watch.get(settle)
                    (alive.add if p.alive else alive.discard)(p.key)
        except TimeoutError:
            return sorted(alive)
        finally:
            watch.close()

    async def wait_alive(self, key_expr: str, timeout: float) -> bool:
        """Whether a liveliness token on ``key_expr`` is (or becomes) alive within ``timeout`` seconds."""
        watch = self.watch_liveliness(key_expr)
        try:
            async with asyncio.timeout(timeout):
                while not (await watch.get(timeout)).alive:
                    pass
            return True
        except TimeoutError:
            return False
        finally:
            watch.close()
