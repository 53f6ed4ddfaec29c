"""The world service actor: the world's protocol (:mod:`.protocol`) connected to Zenoh (docs/DESIGN.md §2, §5).

Which module is asked what, how answers move the lattice under each activation model and what a
reward message holds are the protocol's; this shell sends, receives, validates and waits. A
missing answer past the deadline is a NOP; a dead module's turns are NOPs at once.

Turns are played where the answers arrive: the zenoh thread that delivers the answer completing a
batch asks the next batch itself, so a sequential turn costs no hand-off to the loop (the loop only
watches the deadline and learns when the episode is played). ``lock`` keeps the episode's state
consistent between that thread and the loop (deaths, deadlines). The free activation model runs
on its wall-clock tick from the loop.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import threading
import time

import numpy as np

from world import Lattice

from ..config import BARRIER_PER_MODULE_S, RunConfig
from ..protocol import Ask, WorldEpisode, end_body, start_body, stop_body, turns_body
from ..streams import world_rng
from ..transport import keys
from ..transport.bus import Bus, Outbox, Received
from ..transport.codec import WORLD, Reject, RejectCounter, SeqGuard, decode
from ..transport.messages import ACT, ACTS, STATS
from ..transport.network import session_config
from ..transport.options import ActorOptions
from ..transport.private import config_digest
from ..view.feed import FrameFeed
from .metrics import EpisodeRecord
from .resume import ResumePoint, restore_world
from .waiting import wait_until

__all__ = ["BARRIER_SLACK", "WorldService", "module_ranges", "serve_world"]

log = logging.getLogger("srmr.world")

BARRIER_SLACK = 3.0
"""The end-of-episode barrier waits at least this many times the longest any earlier episode of the
run needed (and never less than ``--barrier-deadline``): its deadline follows the run's size."""


def module_ranges(ids) -> str:
    """Module ids as runs and a count, short however many there are: "modules 3-17, 40 (16 modules)"
    (past eight runs, the rest is "...")."""
    ids = sorted(set(ids))
    runs: list[list[int]] = []
    for i in ids:
        if runs and i == runs[-1][1] + 1:
            runs[-1][1] = i
        else:
            runs.append([i, i])
    spans = ", ".join(str(a) if a == b else f"{a}-{b}" for a, b in runs[:8]) + (", ..." if len(runs) > 8 else "")
    return f"module {spans}" if len(ids) == 1 else f"modules {spans} ({len(ids)} modules)"


class WorldService:
    """One run's world over a Bus: :meth:`run_episode` plays one episode of the protocol's
    :class:`~.protocol.WorldEpisode`, sending what it asks and feeding it what comes back."""

    def __init__(self, cfg: RunConfig, opts: ActorOptions, bus: Bus, agree_values: np.ndarray | None = None) -> None:
        self.cfg, self.opts, self.bus = cfg, opts, bus
        self.agree_values = agree_values
        """With values, episodes skip the turns: modules agree on these instead of rewards (srmr agree)."""
        self.shape = cfg.final_shape
        self.n = self.shape.n
        self.rng = world_rng(cfg.seed)
        self.ep = 0
        self.playing: WorldEpisode | None = None
        """The episode whose turns are being played (None between episodes)."""
        self.lock = threading.Lock()
        """Held while the episode in play changes: an answer on a zenoh thread, a death, a deadline."""
        self._batch = 0
        """Batches asked so far in the episode in play (the deadline watch sees whether it moved)."""
        self._batch_sent = 0.0
        self._played: asyncio.Event | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self.alive: set[int] = set()
        self.ever_alive: set[int] = set()
        self.reports: dict[int, dict] = {}
        """This episode's stats messages, by module."""
        self.changed = asyncio.Event()
        self.rejects = RejectCounter(log)
        self.seqs = SeqGuard()
        self.bounds = opts.wire_bounds(cfg)
        self.records: list[EpisodeRecord] = []
        self.longest_barrier = 0.0
        """The longest wait at the end-of-episode barrier so far, seconds."""
        self.stop_reason = ""
        self.stopping = False
        self.deaths: dict[int, dict] = {}
        self.module_sent: dict[int, int] = {}
        """Messages each module has sent since its process started (the ready report first), as it last
        reported; with ``agree_sent``, what makes metrics.csv's counts per episode."""
        self.agree_sent: dict[int, int] = {}
        self.module_rejects: dict[int, int] = {}
        self.acts_sent: dict[int, int] = {}
        """ACTS messages each module process has sent, by its host id, as it last reported."""
        self.host_of: dict[int, int] = {}
        """module -> the host id its ready report named: the only ``m/<host>/acts`` key its answers come on."""
        run = opts.run
        self.ctl = bus.publisher(keys.world_ctl(run), src=WORLD, run=run)
        self.obs_out: list[Outbox] = [bus.publisher(keys.obs(run, i), src=WORLD, run=run) for i in range(self.n)]
        self.turns_out = bus.publisher(keys.world_turns(run), src=WORLD, run=run)
        self.reward_out: list[Outbox] = [bus.publisher(keys.reward(run, i), src=WORLD, run=run) for i in range(self.n)]
        self.acts = bus.subscribe(keys.module_wildcard(run, "act"), on_thread=self._on_act_thread)
        self.batch_acts = bus.subscribe(keys.module_wildcard(run, "acts"), on_thread=self._on_acts_thread)
        self.stats = bus.subscribe(keys.module_wildcard(run, "stats"))
        self.presence = bus.watch_liveliness(keys.alive_modules(run))
        self.frames = FrameFeed(bus, run, self.shape.terrain)
        """Live-view frames: built and sent only while a viewer subscribes."""

    # -- inputs ---------------------------------------------------------------------------------
    def _sender(self, key: str) -> int:
        _, _, mid = keys.parse(key)
        if mid is None or mid >= self.n:
            raise Reject("sender", f"key {key} names no module of this run")
        return mid

    def on_act(self, key: str, payload: bytes) -> bool:
        """One answer: validated, then handed to the episode in play; whether it was taken."""
        try:
            mid = self._sender(key)
            m = decode(payload, ACT, run=self.opts.run, senders={mid}, min_ep=self.ep, max_ep=self.ep + 1)
            if m.ep != self.ep or self.playing is None:
                raise Reject("episode", f"answer for (ep {m.ep}, t {m.t}) is not awaited")
            self.seqs.check(key, m)
            self.playing.answer(mid, m.t, m.body["a"])
        except (Reject, ValueError) as exc:
            self.rejects.add(exc if isinstance(exc, Reject) else Reject("sender", str(exc)), key)
            return False
        return True

    def on_acts(self, key: str, payload: bytes) -> bool:
        """A module process's answers to a batch: all taken, or (one not its own, or not awaited) none."""
        try:
            host = self._sender(key)
            m = decode(payload, ACTS, run=self.opts.run, senders={host}, min_ep=self.ep, max_ep=self.ep + 1,
                       limits={"n_modules": self.n})
            mods = m.body["mods"].tolist()
            strangers = [i for i in mods if self.host_of.get(i) != host]
            if strangers:
                raise Reject("sender", f"{module_ranges(strangers)} not hosted by the process of module {host}")
            if m.ep != self.ep or self.playing is None:
                raise Reject("episode", f"answers for (ep {m.ep}, t {m.t}) are not awaited")
            self.seqs.check(key, m)
            self.playing.answer_many(mods, m.t, m.body["actions"].tolist())
        except (Reject, ValueError) as exc:
            self.rejects.add(exc if isinstance(exc, Reject) else Reject("sender", str(exc)), key)
            return False
        return True

    def _on_act_thread(self, rec: Received) -> bool:
        """On zenoh's thread: take the answer and, when it completes the batch, ask the next one."""
        with self.lock:
            if self.on_act(rec.key, rec.payload) and not self.playing.timed and self.playing.answered:
                self._advance()
        return True

    def _on_acts_thread(self, rec: Received) -> bool:
        with self.lock:
            if self.on_acts(rec.key, rec.payload) and not self.playing.timed and self.playing.answered:
                self._advance()
        return True

    def _send(self, asks: list[Ask]) -> None:
        """A batch on the wire: one TURNS message, or a batch of one as its module's OBS."""
        body = turns_body(asks)
        if body is not None:
            self.turns_out.put(body, ep=self.ep, t=asks[0].t)
            return
        for ask in asks:
            self.obs_out[ask.module].put(ask.body, ep=self.ep, t=ask.t)

    def _advance(self) -> None:
        """With the lock held: apply the batch's answers and send the next batch, or say the episode is played."""
        episode = self.playing
        asks = episode.next_asks()
        if asks is None:
            self._loop.call_soon_threadsafe(self._played.set)
            return
        self._batch += 1
        self._batch_sent = time.monotonic()
        self._send(asks)

    async def serve_stats(self) -> None:
        async for rec in self.stats:
            try:
                mid = self._sender(rec.key)
                m = decode(rec.payload, STATS, run=self.opts.run, senders={mid}, min_ep=self.ep,
                           max_ep=self.ep + 1)
                self.bounds.stats(m.body)
                self.seqs.check(rec.key, m)
            except (Reject, ValueError) as exc:
                self.rejects.add(exc if isinstance(exc, Reject) else Reject("sender", str(exc)), rec.key)
                continue
            if "host" in m.body:
                with self.lock:
                    self.host_of[mid] = m.body["host"]
            if m.ep == self.ep:
                self.reports[mid] = m.body
                self.module_rejects[mid] = m.body["rejects"]
                self.changed.set()

    async def watch_modules(self) -> None:
        async for p in self.presence:
            try:
                _, _, mid = keys.parse(p.key)
            except ValueError:
                continue
            if mid is None or mid >= self.n:
                continue
            if p.alive:
                with self.lock:
                    self.alive.add(mid)
                self.ever_alive.add(mid)
            elif mid in self.alive and not self.stopping:
                with self.lock:
                    self.alive.discard(mid)
                    if self.playing is not None:
                        self.playing.drop(mid)
                        if not self.playing.timed and self.playing.answered:
                            self._advance()
                self.deaths[mid] = {"episode": self.ep, "noticed_at": time.time()}
                log.warning("module %d went away during episode %d", mid, self.ep)
                if self.opts.on_death == "stop":
                    self.stop_reason = f"module {mid} died during episode {self.ep}; stopping (--on-death stop)"
            self.changed.set()

    async def _until(self, done, timeout: float) -> bool:
        return await wait_until(self.changed, done, timeout)

    # -- turns ----------------------------------------------------------------------------------
    async def _play(self, episode: WorldEpisode) -> None:
        """Send the first batch; answers then drive the turns (see the module docstring) while this
        watches the deadline: a batch unanswered past it is applied as it is (missing answers are
        NOPs). The free model instead sends and applies batches on its wall-clock tick."""
        loop = asyncio.get_running_loop()
        if episode.timed:
            start, tick = loop.time(), 0
            while True:
                with self.lock:
                    asks = episode.next_asks()
                if asks is None:
                    return
                self._send(asks)
                tick += 1
                await asyncio.sleep(max(0.0, start + tick * self.opts.free_tick - loop.time()))
        self._loop, self._played = loop, asyncio.Event()
        with self.lock:
            self._advance()
        while not self._played.is_set():
            with self.lock:
                batch, due = self._batch, self._batch_sent + self.opts.turn_deadline
            with contextlib.suppress(TimeoutError):
                async with asyncio.timeout(max(0.0, due - time.monotonic())):
                    await self._played.wait()
            with self.lock:
                if not self._played.is_set() and self._batch == batch:
                    self._advance()  # the deadline passed with answers missing

    def warm_up(self) -> None:
        """Compile the lattice kernels on a throwaway lattice before any turn has a deadline."""
        lat = Lattice(self.shape.cells, self.shape.terrain, support=self.cfg.support,
                      support_rule=self.cfg.support_rule)
        for i in range(self.n):
            lat.observe(i)
            lat.step(i, int(np.flatnonzero(lat.legal_mask(i))[-1]))
        lat.step_many([0, 0], [0, 0])  # the batch calls of snapshot and free turns
        lat.turn_views([0, 0])
        lat.neighbors(0)

    # -- episodes -------------------------------------------------------------------------------
    async def wait_ready(self) -> None:
        """Every module token seen and every module's ready report in (it is subscribed and meshed)."""
        ok = await self._until(lambda: len(self.reports) == self.n and len(self.alive) == self.n,
                               self.opts.startup_timeout)
        if not ok:
            missing = sorted(set(range(self.n)) - set(self.reports))
            raise TimeoutError(f"world: {module_ranges(missing)} did not report ready within "
                               f"{self.opts.startup_timeout}s")

    async def run_episode(self) -> EpisodeRecord:
        """Play one episode, send the rewards, wait for every live module's report; returns its record."""
        t0 = time.perf_counter()
        cfg = self.cfg
        episode = WorldEpisode(cfg, self.ep, self.rng, self.alive,
                               on_timestep=lambda e: self.frames.show(e.episode, e.steps_done, e.lattice))
        self.frames.show(self.ep, 0, episode.lattice)
        self.reports.clear()
        self.ctl.put(start_body(self.n, cfg.rounds), ep=self.ep, t=0)
        if self.agree_values is None:
            with self.lock:
                self.playing = episode
            try:
                await self._play(episode)
            finally:
                with self.lock:
                    self.playing = None
        play_s = time.perf_counter() - t0
        rewards, reward = episode.rewards(self.agree_values)
        for rw in rewards:
            self.reward_out[rw.module].put(rw.body, ep=self.ep, t=cfg.steps)
        waiting = set(self.alive)
        deadline = self.barrier_deadline
        t_barrier = time.perf_counter()
        if not await self._until(lambda: set(self.reports) >= (waiting & self.alive), deadline):
            late = sorted((waiting & self.alive) - set(self.reports))
            raise TimeoutError(f"world: {module_ranges(late)} sent no end-of-episode report for episode {self.ep} "
                               f"within {deadline:g}s")
        self.longest_barrier = max(self.longest_barrier, time.perf_counter() - t_barrier)
        self.ctl.put(end_body(reward), ep=self.ep, t=cfg.steps)
        reports = list(self.reports.values())
        sent = {mid: int(rep.get("sent", 0)) for mid, rep in self.reports.items()}
        agree_sent = {mid: int(rep.get("agree_sent", 0)) for mid, rep in self.reports.items()}
        acts_sent = {mid: int(rep["acts_sent"]) for mid, rep in self.reports.items() if "acts_sent" in rep}
        module_msgs = sum(k - self.module_sent.get(mid, 1) for mid, k in sent.items())  # 1: its ready report
        module_msgs += sum(k - self.acts_sent.get(mid, 0) for mid, k in acts_sent.items())
        self.acts_sent.update(acts_sent)
        agree_msgs = sum(k - self.agree_sent.get(mid, 0) for mid, k in agree_sent.items())
        self.module_sent.update(sent)
        self.agree_sent.update(agree_sent)
        rec = EpisodeRecord(
            episode=self.ep + 1, reward=reward,
            agreed_reward=float(np.mean([rep["r_used"] for rep in reports])) if reports else 0.0,
            wall_s=time.perf_counter() - t0, play_s=play_s,
            agree_s=float(np.mean([rep.get("agree_s", 0.0) for rep in reports])) if reports else 0.0,
            module_msgs=module_msgs, agree_msgs=agree_msgs,
            turns=cfg.steps * self.n, missed=episode.missed, alive=len(self.alive))
        self.records.append(rec)
        self.ep += 1
        return rec

    @property
    def barrier_deadline(self) -> float:
        """Seconds this episode's barrier waits: ``--barrier-deadline``, or more for a large robot:
        BARRIER_SLACK times the longest barrier so far, or (before one is measured) BARRIER_PER_MODULE_S
        per module."""
        measured = BARRIER_SLACK * self.longest_barrier if self.longest_barrier else BARRIER_PER_MODULE_S * self.n
        return max(self.opts.barrier_deadline, round(measured, 1))

    def stop(self, reason: str) -> None:
        self.stopping = True
        self.ctl.put(stop_body(reason), ep=self.ep, t=0)

    @property
    def messages_sent(self) -> int:
        return (self.ctl.sent + self.turns_out.sent + sum(o.sent for o in self.obs_out)
                + sum(o.sent for o in self.reward_out))


async def serve_world(cfg: RunConfig, opts: ActorOptions, on_episode=None,
                      agree_values: np.ndarray | None = None, secret: str | None = None,
                      resume: ResumePoint | None = None) -> WorldService:
    """Join the run (listening on opts.endpoint, or through opts.router), wait for every module, play
    cfg.episodes episodes (from a checkpoint's, with ``resume``), then stop them.

    Beside its token the world holds one naming its config digest: modules join only a world that
    computes what they compute. ``secret``: the run's, for user/password authentication."""
    async with Bus(session_config(opts, "world", secret=secret)) as bus:
        world = WorldService(cfg, opts, bus, agree_values)
        if resume is not None:
            restore_world(world, resume)
        # the token after the subscribers: through a router, whoever sees it knows them (in order)
        with bus.token(keys.alive_world(opts.run)), bus.token(keys.world_config(opts.run, config_digest(cfg))):
            tasks = [asyncio.create_task(c) for c in (world.serve_stats(), world.watch_modules())]
            reason = "finished"
            try:
                world.warm_up()
                await world.wait_ready()
                for _ in range(cfg.episodes - world.ep):
                    rec = await world.run_episode()
                    if on_episode is not None:
                        on_episode(world, rec)
                    if world.stop_reason:
                        reason = world.stop_reason
                        break
                    if not world.alive:
                        reason = "every module has died"
                        break
            except asyncio.CancelledError:
                reason = "interrupted"
                raise
            except TimeoutError as exc:
                reason = str(exc)
                raise
            finally:
                world.stop_reason = reason
                with contextlib.suppress(Exception):
                    world.stop(reason)
                    await asyncio.sleep(0.2)  # let the stop reach the modules before the session closes
                for t in tasks:
                    t.cancel()
                await asyncio.gather(*tasks, return_exceptions=True)
            return world
