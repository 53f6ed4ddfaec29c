"""Bus over real Zenoh sessions on loopback: in-process pairs, and separate processes (spawn).

Hermetic: explicit tcp/127.0.0.1 endpoints, a free port per test, multicast scouting off (the
config helper), every await bounded, sessions closed by fixtures and processes killed by them.
"""

from __future__ import annotations

import asyncio
import multiprocessing
import threading
import time
from collections.abc import AsyncIterator, Callable, Iterator
from multiprocessing.process import BaseProcess
from typing import Any

import numpy as np
import pytest

from srmr_actors.transport import keys
from srmr_actors.transport.bus import Bus, Inbox, Presence, Received
from srmr_actors.transport.codec import Reject, RejectCounter, decode
from srmr_actors.transport.config import free_port, zenoh_config
from srmr_actors.transport.messages import ACT, AGREE
from srmr_actors.transport.shim import Shim, parse_delay

pytestmark = [pytest.mark.timeout(60), pytest.mark.procs]  # every test here starts processes or sessions


RUN = "bus-test"
N_MODULES = 4
AGREE_BODY = {
    "deg": 1,
    "r": 0.5,
    "w": 1.0,
    "idx": np.array([1, 7], np.int32),
    "n_val": np.array([2.0, 1.0]),
    "e_val": np.array([0.5, 0.25]),
    "size": 8,
}


def _endpoint(port: int) -> str:
    return f"tcp/127.0.0.1:{port}"


async def _until(watch: Inbox[Presence], key: str, alive: bool, timeout: float) -> float:
    """Wait for ``key`` to turn alive/dead on ``watch``; return the wall time it took."""
    start = time.monotonic()
    async with asyncio.timeout(timeout):
        async for presence in watch:
            if presence == (key, alive):
                return time.monotonic() - start
    raise EOFError(f"watch on {watch.key_expr!r} closed before {key!r} turned alive={alive}")


async def _collect(inbox: Inbox[Received], n: int, timeout: float) -> list[Received]:
    return [await inbox.get(timeout) for _ in range(n)]


@pytest.fixture
def port() -> int:
    return free_port()


@pytest.fixture
async def world(port: int) -> AsyncIterator[Bus]:
    async with Bus(zenoh_config(listen=[_endpoint(port)])) as bus:
        yield bus


@pytest.fixture
async def module(world: Bus, port: int) -> AsyncIterator[Bus]:
    async with Bus(zenoh_config(connect=[_endpoint(port)])) as bus:
        yield bus


@pytest.fixture
def spawn() -> Iterator[Callable[..., BaseProcess]]:
    """Start processes with the 'spawn' method; whatever is still running at teardown is killed."""
    ctx = multiprocessing.get_context("spawn")
    started: list[BaseProcess] = []

    def start(target: Callable[..., Any], *args: Any) -> BaseProcess:
        process = ctx.Process(target=target, args=args, daemon=True)
        process.start()
        started.append(process)
        return process

    yield start
    for process in started:
        if process.is_alive():
            process.kill()
        process.join(5)


async def _ready_pair(world: Bus, module: Bus, key: str) -> Inbox[Received]:
    """World subscribes to ``key`` then shows its token; once the module sees it, it is routed."""
    inbox = world.subscribe(key)
    watch = module.watch_liveliness(keys.alive_world(RUN))
    with world.token(keys.alive_world(RUN)):
        await _until(watch, keys.alive_world(RUN), True, timeout=5)
    watch.close()
    return inbox


# --- in one process ------------------------------------------------------------------------------


async def test_outbox_fills_the_header_and_counts_seq(world: Bus, module: Bus) -> None:
    inbox = await _ready_pair(world, module, keys.act(RUN, 2))
    outbox = module.publisher(keys.act(RUN, 2), src=2, run=RUN)
    assert [outbox.put({"a": a}, ep=3, t=a) for a in range(5)] == [0, 1, 2, 3, 4]
    received = await _collect(inbox, 5, timeout=5)
    assert outbox.sent == 5
    for i, (key, payload, recv_ns) in enumerate(received):
        msg = decode(payload, ACT, run=RUN, senders={2}, min_ep=3)
        assert key == keys.act(RUN, 2)
        assert (msg.src, msg.ep, msg.t, msg.seq, msg.body) == (2, 3, i, i, {"a": i})
        assert 0 < msg.stamp <= recv_ns < msg.stamp + 5_000_000_000


async def test_a_burst_is_handed_to_the_loop_in_one_wake(world: Bus, module: Bus) -> None:
    """Samples for several inboxes that arrive while the loop is busy ride one hand-off, in order."""
    inboxes = [world.subscribe(keys.act(RUN, i)) for i in (0, 1)]
    await _ready_pair(world, module, keys.act(RUN, 3))
    outboxes = [module.publisher(keys.act(RUN, i), src=i, run=RUN) for i in (0, 1)]
    wakes = world.wakes
    for t in range(50):
        for out in outboxes:
            out.put({"a": t % 9}, ep=0, t=t)
    time.sleep(0.5)  # block the loop: everything arrives before it can drain
    got = [await _collect(inbox, 50, timeout=5) for inbox in inboxes]
    assert world.wakes - wakes < 10  # one per sample would be 100
    for i, received in enumerate(got):
        assert [decode(r.payload, ACT, run=RUN, senders={i}).t for r in received] == list(range(50))


async def test_one_event_wakes_a_reader_of_several_inboxes_that_pops_without_waiting(world: Bus, module: Bus) -> None:
    """Inboxes given one ``wake`` event set it with each sample; ``pop`` takes what is queued and
    gives None, never waiting, once an inbox is empty."""
    wake = asyncio.Event()
    inboxes = [world.subscribe(keys.act(RUN, i), wake=wake) for i in (0, 1)]
    await _ready_pair(world, module, keys.act(RUN, 3))
    assert [inbox.pop() for inbox in inboxes] == [None, None] and not wake.is_set()
    module.publisher(keys.act(RUN, 1), src=1, run=RUN).put({"a": 4}, ep=0, t=0)
    await asyncio.wait_for(wake.wait(), 5)
    assert inboxes[0].pop() is None
    rec = inboxes[1].pop()
    assert rec is not None and decode(rec.payload, ACT, run=RUN, senders={1}).body == {"a": 4}
    assert inboxes[1].pop() is None


async def test_a_handler_answers_on_the_zenoh_thread_and_passes_the_rest_on(
    world: Bus, module: Bus, caplog: pytest.LogCaptureFixture
) -> None:
    """on_thread answers even turns where they arrive (not on the loop), odd ones reach the inbox,
    and a handler that raises loses only its own sample."""
    answers = await _ready_pair(world, module, keys.act(RUN, 1))
    replies = module.publisher(keys.act(RUN, 1), src=1, run=RUN)
    threads: set[int] = set()

    def answer(rec: Received) -> bool:
        m = decode(rec.payload, ACT, run=RUN, senders={-1})
        if m.t == 7:
            raise RuntimeError("boom")
        if m.t % 2:
            return False
        threads.add(threading.get_ident())
        replies.put({"a": m.body["a"]}, ep=0, t=m.t)
        return True

    turns = module.subscribe(keys.act(RUN, 0), on_thread=answer)
    await _ready_pair(module, world, keys.act(RUN, 2))  # the module's subscriptions are routed too
    asks = world.publisher(keys.act(RUN, 0), src=-1, run=RUN)
    for t in range(10):
        asks.put({"a": t % 9}, ep=0, t=t)
    answered = [decode(r.payload, ACT, run=RUN, senders={1}).t for r in await _collect(answers, 5, timeout=5)]
    passed = [decode(r.payload, ACT, run=RUN, senders={-1}).t for r in await _collect(turns, 4, timeout=5)]
    assert (answered, passed) == ([0, 2, 4, 6, 8], [1, 3, 5, 9])
    assert threading.get_ident() not in threads
    assert "failed on a zenoh thread" in caplog.text and len(turns) == 0


async def test_a_turn_in_hand_when_its_bus_closes_is_dropped_without_an_error(
    world: Bus, port: int, caplog: pytest.LogCaptureFixture
) -> None:
    """A module process that stops during a turn: its answer has nowhere to go, and that is no failure."""
    in_hand = threading.Event()
    async with Bus(zenoh_config(connect=[_endpoint(port)])) as module:
        replies = module.publisher(keys.act(RUN, 1), src=1, run=RUN)

        def answer(rec: Received) -> bool:
            in_hand.set()
            time.sleep(0.3)  # the bus closes meanwhile
            replies.put({"a": 0}, ep=0, t=0)
            return True

        module.subscribe(keys.act(RUN, 0), on_thread=answer)
        await _ready_pair(module, world, keys.act(RUN, 2))
        world.publisher(keys.act(RUN, 0), src=-1, run=RUN).put({"a": 0}, ep=0, t=0)
        assert await asyncio.to_thread(in_hand.wait, 5)
    await asyncio.sleep(0.5)  # the handler has returned
    assert "failed on a zenoh thread" not in caplog.text


async def test_outboxes_sending_together_go_out_at_the_end_of_the_loop_iteration(world: Bus, module: Bus) -> None:
    inbox = await _ready_pair(world, module, keys.agree(RUN, 0))
    outs = [module.publisher(keys.agree(RUN, 0), src=i, run=RUN, together=True) for i in (0, 1)]
    for t in range(3):
        for out in outs:
            out.put(AGREE_BODY, ep=0, t=t)
    assert [out.sent for out in outs] == [3, 3]  # counted when given, sent at the end of this iteration
    await asyncio.sleep(0)
    outs[0].put(AGREE_BODY, ep=0, t=3)
    module.flush()  # before a message that must follow it
    assert outs[0].sent == 4
    got = [decode(r.payload, AGREE, run=RUN, senders={0, 1}, limits={"n_modules": N_MODULES})
           for r in await _collect(inbox, 7, timeout=5)]
    assert [(m.src, m.t) for m in got] == [(0, 0), (1, 0), (0, 1), (1, 1), (0, 2), (1, 2), (0, 3)]


async def test_get_times_out(world: Bus) -> None:
    inbox = world.subscribe(keys.act(RUN, 0))
    with pytest.raises(TimeoutError):
        await inbox.get(timeout=0.05)


async def test_full_inbox_counts_overflows_instead_of_blocking(world: Bus, module: Bus) -> None:
    inbox = world.subscribe(keys.act(RUN, 0), maxsize=3)
    await _ready_pair(world, module, keys.act(RUN, 1))  # the token shows world's subscriptions
    outbox = module.publisher(keys.act(RUN, 0), src=0, run=RUN)
    for _ in range(20):
        outbox.put({"a": 0}, ep=0, t=0)
    async with asyncio.timeout(5):
        while len(inbox) + inbox.overflows < 20:
            await asyncio.sleep(0.01)
    assert (len(inbox), inbox.overflows) == (3, 17)
    kept = [decode((await inbox.get(1)).payload, ACT, run=RUN, senders={0}).seq for _ in range(3)]
    assert kept == [0, 1, 2]


async def test_closed_inbox_drains_then_ends(world: Bus, module: Bus) -> None:
    inbox = await _ready_pair(world, module, keys.act(RUN, 1))
    outbox = module.publisher(keys.act(RUN, 1), src=1, run=RUN)
    for a in range(3):
        outbox.put({"a": a}, ep=0, t=0)
    async with asyncio.timeout(5):
        while len(inbox) < 3:
            await asyncio.sleep(0.01)
    inbox.close()
    inbox.close()  # idempotent
    outbox.put({"a": 8}, ep=0, t=0)  # not delivered any more
    async with asyncio.timeout(5):
        seqs = [decode(item.payload, ACT, run=RUN, senders={1}).seq async for item in inbox]
    assert seqs == [0, 1, 2]
    with pytest.raises(EOFError):
        await inbox.get(timeout=1)


async def test_closing_wakes_a_waiting_reader(world: Bus) -> None:
    inbox = world.subscribe(keys.act(RUN, 0))
    reader = asyncio.create_task(inbox.get(timeout=10))
    await asyncio.sleep(0.01)
    inbox.close()
    with pytest.raises(EOFError):
        await asyncio.wait_for(reader, 1)


async def test_shim_delay_holds_messages_back(world: Bus, module: Bus) -> None:
    inbox = await _ready_pair(world, module, keys.agree(RUN, 1))
    shim = Shim(parse_delay("80ms"), 0.0, np.random.default_rng(0), per_link=False)
    outbox = module.publisher(keys.agree(RUN, 1), src=1, run=RUN, shim=shim)
    outbox.put(AGREE_BODY, ep=0, t=0)
    assert (outbox.pending, outbox.sent) == (1, 0)
    _, payload, recv_ns = await inbox.get(timeout=5)
    msg = decode(payload, AGREE, run=RUN, senders={1}, limits={"n_modules": N_MODULES})
    assert recv_ns - msg.stamp >= 75_000_000
    assert (outbox.pending, outbox.sent) == (0, 1)


async def test_shim_drops_leave_seq_gaps(world: Bus, module: Bus) -> None:
    inbox = await _ready_pair(world, module, keys.agree(RUN, 1))

    def shim() -> Shim:
        rng = np.random.default_rng(np.random.SeedSequence(9))
        return Shim(parse_delay("0"), 0.5, rng, per_link=True)

    outbox = module.publisher(keys.agree(RUN, 1), src=1, run=RUN, shim=shim())
    twin = shim()
    expected = [seq for seq in range(40) if twin.draw((1, 1)) is not None]  # the outbox's link
    assert [outbox.put(AGREE_BODY, ep=0, t=seq) for seq in range(40)] == list(range(40))
    assert (outbox.sent, outbox.dropped) == (len(expected), 40 - len(expected))
    received = await _collect(inbox, len(expected), timeout=5)
    seqs = [
        decode(p, AGREE, run=RUN, senders={1}, limits={"n_modules": N_MODULES}).seq for _, p, _ in received
    ]
    assert seqs == expected and 5 < len(expected) < 35
    with pytest.raises(TimeoutError):
        await inbox.get(timeout=0.1)


async def test_raw_garbage_is_rejected_and_counted(world: Bus, module: Bus) -> None:
    inbox = await _ready_pair(world, module, keys.act(RUN, 0))
    counter = RejectCounter()
    for payload in (b"\xc1", b"\x80", b"not msgpack at all \xff"):
        module.put_raw(keys.act(RUN, 0), payload)
    for item in await _collect(inbox, 3, timeout=5):
        with pytest.raises(Reject) as info:
            decode(item.payload, ACT, run=RUN, senders={0})
        counter.add(info.value, item.key)
    assert counter.total == 3 and counter.as_dict()["msgpack"] >= 1


async def test_publisher_refuses_keys_of_other_runs_and_tokens(world: Bus) -> None:
    with pytest.raises(ValueError, match="not a data key"):
        world.publisher(keys.act("other", 0), src=0, run=RUN)
    with pytest.raises(ValueError, match="not a data key"):
        world.publisher(keys.alive_module(RUN, 0), src=0, run=RUN)
    with pytest.raises(ValueError, match="not a srmr key"):
        world.publisher("srmr/bus-test/elsewhere", src=0, run=RUN)
    with pytest.raises(ValueError, match="src"):
        world.publisher(keys.act(RUN, 0), src=-2, run=RUN)


async def test_liveliness_history_and_release(world: Bus, module: Bus) -> None:
    key = keys.alive_module(RUN, 3)
    with module.token(key):
        watch = world.watch_liveliness(keys.alive_modules(RUN))
        await _until(watch, key, True, timeout=5)  # from history: declared before the watch
    await _until(watch, key, False, timeout=5)


async def test_wait_alive_sees_a_token_and_gives_up_without_one(world: Bus, module: Bus) -> None:
    key = keys.alive_module(RUN, 4)
    assert await world.wait_alive(key, timeout=0.3) is False
    with module.token(key):
        assert await world.wait_alive(key, timeout=5) is True


async def test_exit_closes_everything_even_on_error(port: int) -> None:
    bus = Bus(zenoh_config(listen=[_endpoint(port)]))
    with pytest.raises(KeyError):
        async with bus:
            inbox = bus.subscribe(keys.act(RUN, 0))
            outbox = bus.publisher(keys.act(RUN, 0), src=0, run=RUN)
            raise KeyError("boom")
    assert inbox.closed
    with pytest.raises(RuntimeError, match="closed"):
        outbox.put({"a": 0}, ep=0, t=0)
    with pytest.raises(RuntimeError, match="not open"):
        bus.subscribe(keys.act(RUN, 0))
    with pytest.raises(RuntimeError, match="once"):
        async with bus:
            pass


async def test_cancellation_closes_the_bus(port: int) -> None:
    opened: asyncio.Future[Inbox[Received]] = asyncio.get_running_loop().create_future()

    async def actor() -> None:
        async with Bus(zenoh_config(listen=[_endpoint(port)])) as bus:
            inbox = bus.subscribe(keys.act(RUN, 0))
            opened.set_result(inbox)
            await inbox.get(timeout=30)

    task = asyncio.create_task(actor())
    inbox = await asyncio.wait_for(opened, 10)
    task.cancel()
    with pytest.raises(asyncio.CancelledError):
        await asyncio.wait_for(task, 5)
    assert inbox.closed
    async with Bus(zenoh_config(listen=[_endpoint(port)])):  # the port is free again
        pass


async def test_a_busy_port_is_a_connection_error(world: Bus, port: int) -> None:
    with pytest.raises(ConnectionError, match=str(port)):
        async with Bus(zenoh_config(listen=[_endpoint(port)])):
            pass


# --- across processes ----------------------------------------------------------------------------


def _publish_acts(port: int, n: int) -> None:
    """Module process: once the world is seen, send n actions, then stay until the world is done."""

    async def main() -> None:
        async with Bus(zenoh_config(connect=[_endpoint(port)])) as bus:
            watch = bus.watch_liveliness(keys.alive_world(RUN))
            await _until(watch, keys.alive_world(RUN), True, timeout=20)
            outbox = bus.publisher(keys.act(RUN, 0), src=0, run=RUN)
            for i in range(n):
                outbox.put({"a": i % 9}, ep=1, t=i)
            await _until(watch, keys.alive_world(RUN), False, timeout=20)

    asyncio.run(main())


async def test_two_processes_deliver_every_seq_in_order(
    world: Bus, spawn: Callable[..., BaseProcess], port: int
) -> None:
    n = 1000
    inbox = world.subscribe(keys.act(RUN, 0))
    with world.token(keys.alive_world(RUN)):
        process = spawn(_publish_acts, port, n)
        received = await _collect(inbox, n, timeout=20)
    messages = [decode(item.payload, ACT, run=RUN, senders={0}, min_ep=1) for item in received]
    assert [msg.seq for msg in messages] == list(range(n))
    assert [msg.body["a"] for msg in messages] == [i % 9 for i in range(n)]
    await asyncio.to_thread(process.join, 10)
    assert process.exitcode == 0


def _agree_sender(port: int, n: int) -> None:
    """Module 0: connect to the world only; publish agreement rounds once module 1 is seen."""

    async def main() -> None:
        async with Bus(zenoh_config(connect=[_endpoint(port)])) as bus:
            peer = keys.alive_module(RUN, 1)
            watch = bus.watch_liveliness(peer)
            await _until(watch, peer, True, timeout=20)
            outbox = bus.publisher(keys.agree(RUN, 0), src=0, run=RUN)
            for t in range(n):
                outbox.put(AGREE_BODY, ep=0, t=t)
            await _until(watch, peer, False, timeout=20)

    asyncio.run(main())


def _agree_receiver(port: int, n: int, results: Any) -> None:
    """Module 1: connect to the world only; subscribe, show the token, report the seqs it got."""

    async def main() -> None:
        async with Bus(zenoh_config(connect=[_endpoint(port)])) as bus:
            inbox = bus.subscribe(keys.agree(RUN, 0))
            with bus.token(keys.alive_module(RUN, 1)):
                got = await _collect(inbox, n, timeout=20)
            limits = {"n_modules": N_MODULES}
            results.put([decode(p, AGREE, run=RUN, senders={0}, limits=limits).seq for _, p, _ in got])

    asyncio.run(main())


async def test_modules_connected_only_to_the_world_reach_each_other(
    world: Bus, spawn: Callable[..., BaseProcess], port: int
) -> None:
    n = 500
    results = multiprocessing.get_context("spawn").Queue()
    receiver = spawn(_agree_receiver, port, n, results)
    sender = spawn(_agree_sender, port, n)
    seqs = await asyncio.to_thread(results.get, True, 30)
    assert seqs == list(range(n))
    for process in (receiver, sender):
        await asyncio.to_thread(process.join, 10)
        assert process.exitcode == 0


def _hold_token(port: int, mid: int) -> None:
    """Module process that holds its liveliness token until it is killed."""

    async def main() -> None:
        async with Bus(zenoh_config(connect=[_endpoint(port)])) as bus:
            with bus.token(keys.alive_module(RUN, mid)):
                await asyncio.sleep(60)

    asyncio.run(main())


async def test_a_killed_module_is_noticed_through_liveliness(
    world: Bus, spawn: Callable[..., BaseProcess], port: int
) -> None:
    key = keys.alive_module(RUN, 3)
    watch = world.watch_liveliness(keys.alive_modules(RUN))
    process = spawn(_hold_token, port, 3)
    await _until(watch, key, True, timeout=20)
    process.kill()
    noticed = await _until(watch, key, False, timeout=10)
    assert noticed < 2.0, f"death noticed after {noticed:.2f} s"
