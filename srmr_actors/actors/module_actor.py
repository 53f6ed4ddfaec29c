"""Module actors over Zenoh, several hosted by one process (docs/DESIGN.md §5).

A module answers the world's observations with sampled actions, and after each episode agrees with
its lattice neighbours before its GAPS update. Its end of an episode is a generator that yields
what it waits for; one task per process steps every hosted module's (an asyncio task per module,
woken per round, cost more than the rounds' maths). Turns are answered on the zenoh thread that delivers
the observation (no hand-off to the loop: a turn costs what the wire costs plus the protocol
step); the host's lock keeps a decision from overlapping an update or a checkpoint. What it answers and how a round mixes are the
protocol's (:class:`~.protocol.ModuleCore`, :class:`~.protocol.Agreement`); this file only moves
messages and waits.
"""

from __future__ import annotations

import asyncio
import collections
import contextlib
import io
import json
import logging
import threading
import time
from collections.abc import Callable, Generator
from pathlib import Path

import numpy as np

from ..config import RunConfig
from ..files import module_part, write_atomic
from ..learning.learner import warm_up
from ..protocol import READY_BODY, Agreement, AgreementInbox, ModuleCore, ThetaMixing, answer_turns
from ..streams import shim_seed
from ..transport import keys
from ..transport.bus import Bus, Received
from ..transport.codec import WORLD, Message, Reject, RejectCounter, SeqGuard, decode
from ..transport.messages import AGREE, CTL, OBS, REWARD, TURNS
from ..transport.network import session_config
from ..transport.options import ActorOptions
from ..transport.private import config_digest
from ..transport.shim import Shim, parse_delay
from .resume import restore_modules, save_modules_checkpoint

__all__ = ["HeldValues", "ModuleActor", "ModuleHost", "JoinRefused", "host_modules"]

log = logging.getLogger("srmr.modules")

Wait = Callable[[], bool]
"""What a module's end of episode waits for: a check of the agreement inbox."""


class ModuleActor:
    """One module: its protocol core (learner included), its keys, its agreement's wall clock."""

    def __init__(self, mid: int, host: "ModuleHost") -> None:
        self.mid = mid
        self.host = host
        cfg, run, bus = host.cfg, host.opts.run, host.bus
        self.core = ModuleCore(mid, cfg)
        self.agree_s = 0.0
        self.history: list[tuple[float, float]] = []
        """(wall time, reward estimate) before the last episode's first agreement round and after each."""
        self.job: Generator[Wait, None, None] | None = None
        """This module's end of episode under way (:meth:`finish_episode`), stepped by its host."""
        self.until: Wait | None = None
        """What the job waits for now (None: nothing); the host resumes it once this holds."""
        self.deadline = 0.0
        """When the job goes on without it (the loop's clock): the round deadline."""
        self.nbrs: frozenset[int] = frozenset()
        """The modules whose agreement values this module mixes (its last reward's neighbours)."""
        self.act_out = bus.publisher(keys.act(run, mid), src=mid, run=run)
        self.agree_out = bus.publisher(keys.agree(run, mid), src=mid, run=run, shim=host.shim, together=True)
        self.stats_out = bus.publisher(keys.stats(run, mid), src=mid, run=run)
        self.obs_in = bus.subscribe(keys.obs(run, mid), on_thread=self._answer)
        self.reward_in = bus.subscribe(keys.reward(run, mid), wake=host.changed)

    @property
    def ep(self) -> int:
        return self.core.episode

    def on_obs(self, rec: Received) -> None:
        """Answer one turn at once: a plain call, so it may also run straight from a transport callback."""
        host = self.host
        try:
            m = decode(rec.payload, OBS, run=host.opts.run, senders={WORLD}, min_ep=self.ep, max_ep=self.ep + 1)
            host.bounds.obs(m)
            host.seqs.check(rec.key, m)
            act = self.core.act(m.ep, m.t, m.body)
        except Reject as exc:
            host.rejects.add(exc, rec.key)
            return
        self.act_out.put(act, ep=m.ep, t=m.t)

    def _answer(self, rec: Received) -> bool:
        """On zenoh's thread: the turn is answered here, never queued for the loop."""
        with self.host.lock:
            self.on_obs(rec)
        return True

    def take_reward(self, rec: Received) -> None:
        """Start the end of the episode this reward closes (a bad one is counted and dropped)."""
        host = self.host
        try:
            m = decode(rec.payload, REWARD, run=host.opts.run, senders={WORLD}, min_ep=self.ep,
                       max_ep=self.ep + 1, limits={"n_modules": host.n_modules})
            host.bounds.reward(m.body)
            host.seqs.check(rec.key, m)
            with host.lock:
                agreement = self.core.agreement(m.ep, m.body)
        except Reject as exc:
            host.rejects.add(exc, rec.key)
            return
        host.mixes(self, m.body["nbrs"])
        self.job = self.finish_episode(m.ep, m.body, agreement)

    def finish_episode(self, ep: int, reward: dict, agreement: Agreement | None) -> Generator[Wait, None, None]:
        """Agree (unless local), update, report to the world's barrier; yields what it waits for."""
        host = self.host
        t_agree = time.perf_counter()
        if agreement is not None:
            times = yield from self._rounds(agreement)
            self.history = list(zip(times, agreement.estimates))
        with host.lock:
            r_used = self.core.update(ep, reward, agreement)
        mixing = self.core.theta_mixing(ep, reward)
        if mixing is not None:
            yield from self._rounds(mixing)
            with host.lock:
                self.core.mix(mixing)
        self.agree_s = time.perf_counter() - t_agree
        if self.ep % host.opts.checkpoint_every == 0 and all(a.ep == self.ep for a in host.actors.values()):
            host.checkpoint(episode=self.ep)  # the last of this process's modules to finish the episode
        host.bus.flush()  # the last round's value goes out before the report that counts it
        sent = self.act_out.sent + self.agree_out.sent + self.stats_out.sent + 1
        report = self.core.report(r_used, rejects=host.rejects.total, agree_s=self.agree_s, sent=sent,
                                  agree_sent=self.agree_out.sent)
        if self.mid == host.host_id:  # the process's batched answers count as its host module's messages
            report["acts_sent"] = float(host.acts_out.sent)
        self.stats_out.put(report, ep=ep, t=0)

    def _rounds(self, ag: Agreement | ThetaMixing) -> Generator[Wait, None, list[float]]:
        """The rounds: sync waits for every neighbour's round-k value (deadline: the latest it has);
        async only while some neighbour lags more than ``staleness`` rounds behind (docs/DESIGN.md §4).
        Returns the wall time before the first round and after each."""
        host, cfg = self.host, self.host.cfg
        times = [time.time()]
        t0 = time.perf_counter()
        while not ag.done(time.perf_counter() - t0):
            k = ag.wire_round
            body = ag.outgoing()
            seq = self.agree_out.put(body, ep=ag.episode, t=k)
            host.own_values.keep(self.agree_out.last_payload, ag.episode, k, self.mid, seq, body)
            if cfg.mode == "sync":
                yield lambda: host.inbox.has_round(ag.episode, k, ag.nbrs)
                ag.take_round(host.inbox)
            else:
                if k - cfg.staleness >= 0:
                    yield lambda: host.inbox.fresh(ag.episode, ag.nbrs, k - cfg.staleness)
                ag.take_latest(host.inbox)
            host.inbox.prune(ag.episode)
            times.append(time.time())
        host.own_values.prune(ag.episode)
        return times

    def ready(self) -> None:
        """Tell the world this module is subscribed and meshed."""
        # a resumed module is ready for its episode; the host id names the key of its batched answers
        self.stats_out.put({**READY_BODY, "host": self.host.host_id}, ep=self.ep, t=0)


class OwnValues:
    """This process's own agreement values, by their bytes: zenoh hands each back to the process's
    own wildcard subscriber, and filing it needs no decoding of what was just encoded here (a second
    copy of the same bytes, a replay, finds nothing and is decoded and refused as before)."""

    def __init__(self, run: str) -> None:
        self._run = run
        self._sent: dict[bytes, Message] = {}

    def keep(self, payload: bytes, ep: int, k: int, mid: int, seq: int, body: dict) -> None:
        self._sent[payload] = Message(self._run, ep, k, mid, seq, 0, body)

    def take(self, payload: bytes) -> Message | None:
        """The message these bytes encode, if this process sent them and they have not come back yet."""
        return self._sent.pop(payload, None)

    def prune(self, ep: int) -> None:
        """Forget values of episodes before ep - 1: the shim dropped them, they will not come back."""
        for payload in [p for p, m in self._sent.items() if m.ep < ep - 1]:
            del self._sent[payload]


class HeldValues:
    """Agreement values from senders that no hosted module mixes, kept undecoded (decoding and
    checking a value costs ten times its unpacking) until a sender becomes a hosted module's
    neighbour, or until the value's episode is surely over."""

    def __init__(self) -> None:
        self._held: collections.deque[tuple[int, int, Received]] = collections.deque()
        """(sender, the process's oldest episode when it arrived, value), in arrival order."""

    def hold(self, src: int, floor: int, rec: Received) -> None:
        """Keep a value heard while the process's oldest episode is ``floor``. One heard at floor f
        belongs to episode f + 1 at most (the receive window), so it is over once floor > f + 1."""
        while self._held and self._held[0][1] < floor - 1:
            self._held.popleft()
        self._held.append((src, floor, rec))

    def release(self, senders: set[int]) -> list[tuple[int, int, Received]]:
        """The held values of these senders, in arrival order; they are held no longer."""
        out = [h for h in self._held if h[0] in senders]
        if out:
            self._held = collections.deque(h for h in self._held if h[0] not in senders)
        return out

    def __len__(self) -> int:
        return len(self._held)


_BEAT_S = 0.5
_STALL_S = 3.0
"""A gap between heartbeats this long means the process stood still (a compile or a GC pause is shorter)."""
_STALL_RECENT_S = 5.0
"""How soon after a stall the world's token must vanish for the stall to be the cause."""


class ModuleHost:
    """A process's module actors on one Zenoh session, sharing the agreement inbox."""

    def __init__(self, cfg: RunConfig, opts: ActorOptions, ids: list[int], bus: Bus, out: Path) -> None:
        self.cfg, self.opts, self.ids, self.bus = cfg, opts, ids, bus
        self.parts_path = out / "parts" / f"{module_part(ids)}.npz"
        self.n_modules = cfg.n_modules
        self.rejects = RejectCounter(log)
        self.lock = threading.Lock()
        """Held while a module's learner is used: a turn answered on a zenoh thread, an update, a checkpoint."""
        self.bounds = opts.wire_bounds(cfg)
        self.seqs = SeqGuard()
        """obs, reward and ctl arrive in order (reliable, no shim): their seqs must grow."""
        self.agree_seqs = SeqGuard(window=1 << 12)
        """agreement messages may be reordered by the delay shim, never repeated."""
        self.out = out
        rng = np.random.default_rng(shim_seed(cfg.seed, min(ids)))
        self.shim_rng = rng
        self.shim = Shim(parse_delay(opts.delay), opts.loss, rng, opts.per_link) \
            if (opts.delay != "0" or opts.loss > 0) else None
        self.changed = asyncio.Event()
        """Set by each reward and agreement value queued: :meth:`serve_modules` looks again."""
        self.actors = {mid: ModuleActor(mid, self) for mid in ids}
        self.cores = {mid: actor.core for mid, actor in self.actors.items()}
        self.host_id = min(ids)
        """The process's answers to a batch of turns go as one message on ``m/<host_id>/acts``."""
        self.acts_out = bus.publisher(keys.acts(opts.run, self.host_id), src=self.host_id, run=opts.run)
        self.turns_in = bus.subscribe(keys.world_turns(opts.run), on_thread=self._answer_turns)
        self.inbox = AgreementInbox(cfg)
        self.own_values = OwnValues(opts.run)
        self.mixed: set[int] = set()
        """Senders whose agreement values some hosted module mixes: only theirs are decoded."""
        self.held = HeldValues()
        self.agree_in = bus.subscribe(keys.module_wildcard(opts.run, "agree"), wake=self.changed)
        self.ctl_in = bus.subscribe(keys.world_ctl(opts.run))
        self.stopped = asyncio.Event()
        self.stop_reason = ""

    @property
    def min_ep(self) -> int:
        return min(a.ep for a in self.actors.values())

    def on_turns(self, rec: Received) -> None:
        """Answer the hosted modules' turns of one batch at once, in one message."""
        floor = self.min_ep
        try:
            m = decode(rec.payload, TURNS, run=self.opts.run, senders={WORLD}, min_ep=floor, max_ep=floor + 1,
                       limits={"n_modules": self.n_modules})
            self.bounds.turns(m)
            self.seqs.check(rec.key, m)
        except Reject as exc:
            self.rejects.add(exc, rec.key)
            return
        body, refused = answer_turns(self.cores, m.ep, m.t, m.body)
        for exc in refused:
            self.rejects.add(exc, rec.key)
        if body is not None:
            self.acts_out.put(body, ep=m.ep, t=m.t)

    def _answer_turns(self, rec: Received) -> bool:
        """On zenoh's thread, like a single turn (:meth:`ModuleActor._answer`)."""
        with self.lock:
            self.on_turns(rec)
        return True

    async def serve_modules(self) -> None:
        """Every hosted module's end of episode, in one task: file the values heard, start the jobs
        of the rewards heard, resume each job whose wait is over, then sleep until the next value,
        reward or round deadline. A job that fails stops the process, saying why."""
        clock = asyncio.get_running_loop().time
        while True:
            self.changed.clear()
            self._take_values()
            while self._step(clock):
                pass
            deadlines = [a.deadline for a in self.actors.values() if a.job is not None]
            with contextlib.suppress(TimeoutError):
                async with asyncio.timeout(max(0.0, min(deadlines) - clock()) if deadlines else None):
                    await self.changed.wait()

    def _step(self, clock: Callable[[], float]) -> bool:
        """Move every module on as far as it can go now; True if one moved (a reward taken may file
        held values another module waits for, so the caller looks again)."""
        moved = False
        for actor in self.actors.values():
            while True:
                if actor.job is None:
                    rec = actor.reward_in.pop()
                    if rec is None:
                        break
                    actor.take_reward(rec)
                elif actor.until is not None and not actor.until() and clock() < actor.deadline:
                    break
                else:
                    try:
                        actor.until = actor.job.send(None)
                        actor.deadline = clock() + self.opts.round_deadline
                    except StopIteration:
                        actor.job = actor.until = None
                    except Exception as exc:  # said once, by the process's error line: no traceback
                        self.stop_reason = f"module {actor.mid} failed at the end of episode {actor.ep}: {exc}"
                        self.stopped.set()
                        raise
                moved = True
        return moved

    def _take_values(self) -> None:
        """File each value heard, decoded once and only if a hosted module mixes its sender's values
        (:meth:`mixes`)."""
        while (rec := self.agree_in.pop()) is not None:
            try:
                _, _, src = keys.parse(rec.key)
                if src is None or src >= self.n_modules:
                    raise Reject("sender", f"key {rec.key} names no module of this run")
            except (Reject, ValueError) as exc:
                self.rejects.add(exc if isinstance(exc, Reject) else Reject("sender", str(exc)), rec.key)
                continue
            floor = self.min_ep
            if src in self.actors or src in self.mixed:
                self._file(src, floor, rec)
            else:
                self.held.hold(src, floor, rec)

    def mixes(self, actor: ModuleActor, nbrs) -> None:
        """``actor`` mixes these senders' values from now on: the held ones among them are filed."""
        actor.nbrs = frozenset(int(j) for j in nbrs)
        self.mixed = set().union(*(a.nbrs for a in self.actors.values()))
        for src, floor, rec in self.held.release(self.mixed):
            self._file(src, floor, rec)

    def _file(self, src: int, floor: int, rec: Received) -> None:
        """Check one value heard when this process's oldest episode was ``floor`` and add it to the
        inbox (unless its episode is over); a bad one is counted and dropped."""
        try:
            m = self.own_values.take(rec.payload) if src in self.actors else None
            if m is None:
                m = decode(rec.payload, AGREE, run=self.opts.run, senders={src}, min_ep=max(0, floor - 1),
                           max_ep=floor + 1, limits={"n_modules": self.n_modules})
                self.bounds.agree(m.body, m.t)
            if m.ep < self.min_ep:
                return  # the last round of the previous episode, for another process's modules
            self.agree_seqs.check(rec.key, m)
            self.inbox.add(m.ep, src, m.t, m.body)
        except (Reject, ValueError) as exc:
            self.rejects.add(exc if isinstance(exc, Reject) else Reject("sender", str(exc)), rec.key)

    async def serve_ctl(self) -> None:
        async for rec in self.ctl_in:
            floor = self.min_ep
            try:
                m = decode(rec.payload, CTL, run=self.opts.run, senders={WORLD}, min_ep=max(0, floor - 1),
                           max_ep=floor + 1)
                self.bounds.ctl(m.body)
                self.seqs.check(rec.key, m)
            except Reject as exc:
                self.rejects.add(exc, rec.key)
                continue
            if m.ep < floor:
                continue  # the end of the episode these modules have just left
            if m.body["cmd"] == "stop":
                self.stop_reason = m.body.get("reason", "the world stopped the run")
                self.stopped.set()
                return

    async def watch_world(self) -> None:
        """The world's token going away ends this process too. A token lost right after this process
        itself stood still (stopped, SIGSTOP, or starved) is this process's stall, not the world's
        end: its session lapsed while it ran nothing, so the stall is what the reason names."""
        seen = False
        self._stall = (0.0, 0.0)  # (longest recent gap between heartbeats, when it ended)
        beat = asyncio.create_task(self._heartbeat())
        try:
            async for p in self.bus.watch_liveliness(keys.alive_world(self.opts.run)):
                if p.alive:
                    seen = True
                elif seen:
                    # a world that finished sent its stop just before it left: give that the last word
                    with contextlib.suppress(TimeoutError):
                        await asyncio.wait_for(self.stopped.wait(), 2.0)
                    if not self.stopped.is_set():
                        stalled, ended = self._stall
                        recent = time.monotonic() - ended < _STALL_RECENT_S
                        self.stop_reason = (f"stalled: no heartbeat for {stalled:.1f} s (the process was "
                                            "stopped or starved), and the world dropped it meanwhile"
                                            if stalled >= _STALL_S and recent else "the world service went away")
                        self.stopped.set()
                    return
        finally:
            beat.cancel()

    async def _heartbeat(self) -> None:
        """Tick every _BEAT_S; the longest recent gap between ticks (and when it ended) is ``_stall``."""
        last = time.monotonic()
        while True:
            await asyncio.sleep(_BEAT_S)
            now = time.monotonic()  # CLOCK_MONOTONIC runs on while the process is stopped
            if now - last - _BEAT_S > self._stall[0] or now - self._stall[1] > _STALL_RECENT_S:
                self._stall = (now - last - _BEAT_S, now)
            last = now

    async def wait_for_world(self) -> None:
        """The world of this run computing this config, or JoinRefused saying what is there instead."""
        run, digest = self.opts.run, config_digest(self.cfg)
        if await self.bus.wait_alive(keys.world_config(run, digest), self.opts.startup_timeout):
            return
        where = f"at {self.opts.router or self.opts.endpoint}"
        if await self.bus.alive_now(keys.alive_world(run)):
            theirs = [k.rsplit("/", 1)[-1] for k in await self.bus.alive_now(keys.world_configs(run))]
            raise JoinRefused(f"the world of run {run!r} {where} computes another config (digest "
                              f"{', '.join(theirs) or '?'}, ours {digest}): start both with the same flags")
        others = sorted(k.split("/")[1] for k in await self.bus.alive_now(keys.any_world()))
        if others:
            raise JoinRefused(f"the world {where} serves run {', '.join(map(repr, others))}, not {run!r}: "
                              f"give the world's --run-id")
        raise JoinRefused(f"no world service of run {run!r} {where} within {self.opts.startup_timeout}s "
                          f"(is it running, with the same secret?)")

    async def wait_for_mesh(self) -> None:
        """Seeing every module's token means a direct session to every module process exists."""
        seen: set[str] = set()
        presence = self.bus.watch_liveliness(keys.alive_modules(self.opts.run))
        world = self.bus.watch_liveliness(keys.alive_world(self.opts.run))
        try:
            async with asyncio.timeout(self.opts.startup_timeout):
                while len(seen) < self.n_modules:
                    p = await presence.get(self.opts.startup_timeout)
                    (seen.add if p.alive else seen.discard)(p.key)
                while not (await world.get(self.opts.startup_timeout)).alive:
                    pass
        except TimeoutError:
            raise TimeoutError(f"modules {self.ids[0]}..{self.ids[-1]}: saw {len(seen)} of {self.n_modules} "
                               f"module tokens (and maybe no world) within {self.opts.startup_timeout}s") from None
        finally:
            presence.close()
            world.close()

    def checkpoint(self, episode: int | None = None) -> None:
        """The policies for the launcher to merge; at an episode checkpoint also the state to resume from."""
        with self.lock:
            save_parts(self.parts_path, self)
            if episode is not None:
                save_modules_checkpoint(self.out, self, episode)


def save_parts(path: Path, host: ModuleHost) -> None:
    """This process's policies, by module id, written atomically for the launcher to merge."""
    ids = np.array(sorted(host.actors))
    buf = io.BytesIO()
    np.savez(buf, ids=ids, theta=np.array([host.actors[i].core.learner.theta for i in ids]),
             rejects=np.array(json.dumps(host.rejects.as_dict())),
             episodes=np.array([host.actors[i].ep for i in ids]),
             history=np.array([(i, k, t, v) for i in ids for k, (t, v) in enumerate(host.actors[i].history)],
                              dtype=np.float64).reshape(-1, 4),
             decisions=np.array([host.actors[i].core.learner.decisions for i in ids]))
    write_atomic(path, buf.getvalue())


class JoinRefused(RuntimeError):
    """No world of this run and config to join; the message says what was found instead."""


async def host_modules(cfg: RunConfig, opts: ActorOptions, ids: list[int], out: Path, secret: str | None = None,
                       resume: tuple[Path, int] | None = None, on_joined: Callable[[], None] | None = None) -> str:
    """Run the module actors ``ids`` until the world stops; their policies go to out/parts/.
    ``secret``: the run's (user/password authentication); ``resume=(checkpoint file, episode)``
    starts them where a checkpoint left them (resume.py); ``on_joined`` is called once every one of
    them is ready (the launcher then stops waiting for the process to fail at startup)."""
    async with Bus(session_config(opts, ids, secret=secret)) as bus:
        with contextlib.ExitStack() as tokens:
            warm_up(cfg)
            host = ModuleHost(cfg, opts, ids, bus, out)
            if resume is not None:
                restore_modules(host, *resume)
            for mid in ids:
                tokens.enter_context(bus.token(keys.alive_module(opts.run, mid)))
            tasks: list[asyncio.Task] = []
            try:
                await host.wait_for_world()
                await host.wait_for_mesh()
                tasks = [asyncio.create_task(c) for c in (host.serve_modules(), host.serve_ctl(), host.watch_world())]
                host.checkpoint()  # a process killed before its first checkpoint still leaves its policies
                for actor in host.actors.values():
                    actor.ready()
                if on_joined is not None:
                    on_joined()
                await host.stopped.wait()
            finally:
                for t in tasks:
                    t.cancel()
                await asyncio.gather(*tasks, return_exceptions=True)
                if tasks:  # joined: what it learned is saved; a refused process writes nothing
                    host.checkpoint()
            return host.stop_reason
