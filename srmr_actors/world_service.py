"""The world service actor: keeps the lattice, runs the turns, hands out local rewards (DESIGN §2, §5).

Activation models: ``sequential`` (one module at a time, in the drawn order: the in-process engine's
semantics), ``snapshot`` (everyone observes the start-of-step lattice, answers are applied in the
drawn order with legality re-checked) and ``free`` (answers applied in arrival order on a wall-clock
tick). A missing answer past the deadline is a NOP; a dead module's turns are NOPs at once.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import time
from dataclasses import dataclass, field

import numpy as np

from world import Lattice, turn_order

from .config import RunConfig
from .options import ActorOptions
from .private import config_digest
from .resume import ResumePoint, restore_world
from .streams import world_rng
from .transport import keys
from .transport.auth import Security
from .transport.bus import Bus, Outbox
from .transport.codec import WORLD, Reject, RejectCounter, SeqGuard, decode
from .transport.config import zenoh_config
from .transport.messages import ACT, STATS
from .waiting import wait_until

__all__ = ["WorldService", "EpisodeRecord", "serve_world"]

log = logging.getLogger("srmr.world")
_ALL = (1 << 9) - 1


@dataclass
class EpisodeRecord:
    """One row of metrics.csv."""

    episode: int
    reward: float
    agreed_reward: float
    wall_s: float
    play_s: float
    agree_s: float
    module_msgs: int
    agree_msgs: int
    turns: int
    missed: int
    alive: int


@dataclass
class WorldState:
    """What the service knows about the modules right now."""

    alive: set[int] = field(default_factory=set)
    ever_alive: set[int] = field(default_factory=set)
    expect: dict[int, int] = field(default_factory=dict)
    """module -> timestep whose answer is awaited."""
    answers: dict[int, int] = field(default_factory=dict)
    arrived: list[int] = field(default_factory=list)
    reports: dict[int, dict] = field(default_factory=dict)


class WorldService:
    """One run's world over a Bus; ``run()`` plays every episode and returns the records."""

    def __init__(self, cfg: RunConfig, opts: ActorOptions, bus: Bus, agree_values: np.ndarray | None = None) -> None:
        self.cfg, self.opts, self.bus = cfg, opts, bus
        self.agree_values = agree_values
        """With values, episodes skip the turns: modules agree on these instead of rewards (srmr agree)."""
        self.shape = cfg.final_shape
        self.n = self.shape.n
        self.rng = world_rng(cfg.seed)
        self.ep = 0
        self.s = WorldState()
        self.changed = asyncio.Event()
        self.rejects = RejectCounter(log)
        self.seqs = SeqGuard()
        self.bounds = opts.wire_bounds(cfg)
        self.records: list[EpisodeRecord] = []
        self.stop_reason = ""
        self.stopping = False
        self.deaths: dict[int, dict] = {}
        self.module_sent: dict[int, int] = {}
        self.module_rejects: dict[int, int] = {}
        run = opts.run
        self.ctl = bus.publisher(keys.world_ctl(run), src=WORLD, run=run)
        self.obs_out: list[Outbox] = [bus.publisher(keys.obs(run, i), src=WORLD, run=run) for i in range(self.n)]
        self.reward_out: list[Outbox] = [bus.publisher(keys.reward(run, i), src=WORLD, run=run) for i in range(self.n)]
        self.acts = bus.subscribe(keys.module_wildcard(run, "act"))
        self.stats = bus.subscribe(keys.module_wildcard(run, "stats"))
        self.presence = bus.watch_liveliness(keys.alive_modules(run))

    # -- inputs ---------------------------------------------------------------------------------
    def _sender(self, key: str) -> int:
        _, _, mid = keys.parse(key)
        if mid is None or mid >= self.n:
            raise Reject("sender", f"key {key} names no module of this run")
        return mid

    async def serve_acts(self) -> None:
        s = self.s
        async for rec in self.acts:
            try:
                mid = self._sender(rec.key)
                m = decode(rec.payload, ACT, run=self.opts.run, senders={mid}, min_ep=self.ep, max_ep=self.ep + 1)
                if m.ep != self.ep or s.expect.get(mid) != m.t:
                    raise Reject("episode", f"answer for (ep {m.ep}, t {m.t}) is not awaited")
                self.seqs.check(rec.key, m)
            except (Reject, ValueError) as exc:
                self.rejects.add(exc if isinstance(exc, Reject) else Reject("sender", str(exc)), rec.key)
                continue
            del s.expect[mid]
            s.answers[mid] = m.body["a"]
            s.arrived.append(mid)
            self.changed.set()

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
            if m.ep == self.ep:
                self.s.reports[mid] = m.body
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
                self.s.alive.add(mid)
                self.s.ever_alive.add(mid)
            elif mid in self.s.alive and not self.stopping:
                self.s.alive.discard(mid)
                self.s.expect.pop(mid, None)
                self.deaths[mid] = {"episode": self.ep, "noticed_at": time.time()}
                log.warning("module %d went away during episode %d", mid, self.ep)
                if self.opts.on_death == "stop":
                    self.stop_reason = f"module {mid} died during episode {self.ep}; stopping (--on-death stop)"
            self.changed.set()

    async def _until(self, done, timeout: float) -> bool:
        return await wait_until(self.changed, done, timeout)

    # -- turns ----------------------------------------------------------------------------------
    def _ask(self, lat: Lattice, i: int, t: int, turn: int) -> None:
        mask = lat.legal_bits(i) if self.cfg.prescreen else _ALL
        self.s.expect[i] = t
        self.obs_out[i].put({"obs": lat.observe(i), "mask": mask, "turn": turn}, ep=self.ep, t=t)

    def _take(self, i: int) -> int:
        """The answer of module i, or NOP when it missed its deadline or is dead."""
        self.s.expect.pop(i, None)
        return self.s.answers.pop(i, 0)

    async def _sequential(self, lat: Lattice) -> int:
        missed = 0
        for t in range(self.cfg.steps):
            for turn, i in enumerate(turn_order(self.rng.random(self.n))):
                i = int(i)
                if i not in self.s.alive:
                    continue
                self._ask(lat, i, t, turn)
                if not await self._until(lambda: i in self.s.answers or i not in self.s.alive,
                                         self.opts.turn_deadline):
                    missed += 1
                lat.step(i, self._take(i))
        return missed

    async def _snapshot(self, lat: Lattice) -> int:
        missed = 0
        for t in range(self.cfg.steps):
            order = [int(i) for i in turn_order(self.rng.random(self.n))]
            asked = [i for i in order if i in self.s.alive]
            for turn, i in enumerate(asked):
                self._ask(lat, i, t, turn)
            await self._until(lambda: not any(i in self.s.expect for i in asked), self.opts.turn_deadline)
            for i in asked:
                missed += i not in self.s.answers
                lat.step(i, self._take(i))
        return missed

    async def _free(self, lat: Lattice) -> int:
        """T ticks of wall clock; each tick applies the answers that arrived, in arrival order."""
        loop = asyncio.get_running_loop()
        for i in sorted(self.s.alive):
            self._ask(lat, i, 0, 0)
        start = loop.time()
        for tick in range(1, self.cfg.steps + 1):
            await asyncio.sleep(max(0.0, start + tick * self.opts.free_tick - loop.time()))
            arrived, self.s.arrived = self.s.arrived, []
            for turn, i in enumerate(arrived):
                lat.step(i, self.s.answers.pop(i, 0))
            for turn, i in enumerate(arrived):
                if i in self.s.alive:
                    self._ask(lat, i, tick, turn)
        self.s.expect.clear()
        self.s.answers.clear()
        return 0

    def warm_up(self) -> None:
        """Compile the lattice kernels on a throwaway lattice before any turn has a deadline."""
        lat = Lattice(self.shape.cells, self.shape.terrain, support=self.cfg.support,
                      support_rule=self.cfg.support_rule)
        for i in range(self.n):
            lat.observe(i)
            lat.step(i, int(np.flatnonzero(lat.legal_mask(i))[-1]))
        lat.neighbors(0)

    # -- episodes -------------------------------------------------------------------------------
    async def wait_ready(self) -> None:
        """Every module token seen and every module's ready report in (it is subscribed and meshed)."""
        ok = await self._until(lambda: len(self.s.reports) == self.n and len(self.s.alive) == self.n,
                               self.opts.startup_timeout)
        if not ok:
            missing = sorted(set(range(self.n)) - set(self.s.reports))
            raise TimeoutError(f"world: modules {missing} did not report ready within {self.opts.startup_timeout}s")

    def _end_of_episode(self, lat: Lattice, start: np.ndarray) -> float:
        pos = lat.positions
        r = (pos[:, 0] - start[:, 0]).astype(np.float64) if self.agree_values is None else self.agree_values
        alive = sorted(self.s.alive)
        live = set(alive)
        for i in alive:
            nbrs = [j for j in lat.neighbors(i) if j in live]
            degs = [len([k for k in lat.neighbors(j) if k in live]) for j in nbrs]
            self.reward_out[i].put({
                "r": float(r[i]), "nbrs": np.array(nbrs, np.int32), "degs": np.array(degs, np.int32),
                "n": len(alive), "pos": pos[i].astype(np.int32), "npos": pos[nbrs].astype(np.int32).ravel(),
            }, ep=self.ep, t=self.cfg.steps)
        return float(r.mean())

    async def run_episode(self) -> EpisodeRecord:
        t0 = time.perf_counter()
        cfg = self.cfg
        lat = Lattice(self.shape.cells, self.shape.terrain, support=cfg.support, support_rule=cfg.support_rule)
        start = lat.positions.copy()
        self.s.reports.clear()
        self.ctl.put({"cmd": "start", "n": self.n}, ep=self.ep, t=0)
        play = {"sequential": self._sequential, "snapshot": self._snapshot, "free": self._free}[cfg.activation]
        missed = 0 if self.agree_values is not None else await play(lat)
        play_s = time.perf_counter() - t0
        reward = self._end_of_episode(lat, start)
        waiting = set(self.s.alive)
        if not await self._until(lambda: set(self.s.reports) >= (waiting & self.s.alive), self.opts.barrier_deadline):
            late = sorted((waiting & self.s.alive) - set(self.s.reports))
            raise TimeoutError(f"world: modules {late} sent no end-of-episode report for episode {self.ep} "
                               f"within {self.opts.barrier_deadline}s")
        used = [rep["r_used"] for rep in self.s.reports.values()]
        self.ctl.put({"cmd": "end", "reward": reward}, ep=self.ep, t=cfg.steps)
        reports = list(self.s.reports.values())
        for mid, rep in self.s.reports.items():
            self.module_sent[mid] = int(rep.get("sent", 0))
        rec = EpisodeRecord(self.ep + 1, reward, float(np.mean(used)) if used else 0.0,
                            time.perf_counter() - t0, play_s,
                            float(np.mean([r.get("agree_s", 0.0) for r in reports])) if reports else 0.0,
                            sum(self.module_sent.values()), int(sum(r.get("agree_sent", 0.0) for r in reports)),
                            cfg.steps * self.n, missed, len(self.s.alive))
        self.records.append(rec)
        self.ep += 1
        return rec

    def stop(self, reason: str) -> None:
        self.stopping = True
        self.ctl.put({"cmd": "stop", "reason": reason[:200]}, ep=self.ep, t=0)

    @property
    def messages_sent(self) -> int:
        return self.ctl.sent + sum(o.sent for o in self.obs_out) + sum(o.sent for o in self.reward_out)


async def serve_world(cfg: RunConfig, opts: ActorOptions, on_episode=None,
                      agree_values: np.ndarray | None = None, security: Security | None = None,
                      resume: ResumePoint | None = None) -> WorldService:
    """Listen on opts.endpoint, wait for every module, play cfg.episodes episodes, then stop them.

    Beside its token the world holds one naming its config digest: modules join only a world that
    computes what they compute."""
    async with Bus(zenoh_config(listen=[opts.endpoint], security=security)) as bus:
        with bus.token(keys.alive_world(opts.run)), bus.token(keys.world_config(opts.run, config_digest(cfg))):
            world = WorldService(cfg, opts, bus, agree_values)
            if resume is not None:
                restore_world(world, resume)
            tasks = [asyncio.create_task(c) for c in (world.serve_acts(), world.serve_stats(), world.watch_modules())]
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
                    if not world.s.alive:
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
