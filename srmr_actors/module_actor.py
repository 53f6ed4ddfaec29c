"""Module actors over Zenoh: one asyncio task per module, several hosted by one process (DESIGN §5).

A module answers the world's observations with sampled actions, and after each episode agrees with
its lattice neighbours in synchronous rounds (a barrier per round with a deadline; on timeout the
latest value it has) before its GAPS update. The maths is ModuleLearner / AgreementState; this file
only moves messages.
"""

from __future__ import annotations

import asyncio
import contextlib
import io
import json
import logging
import time
from pathlib import Path

import numpy as np

from world.actions import N_ACTIONS, bits_mask

from .agreement import algorithm_code
from .config import RunConfig
from .files import write_atomic
from .learner import AgreementState, ModuleLearner, RobustPushSum, warm_up
from .options import ActorOptions
from .private import config_digest
from .resume import restore_modules, save_modules_checkpoint
from .streams import shim_seed
from .transport import keys
from .transport.auth import Security
from .transport.bus import Bus, Received
from .transport.codec import WORLD, Reject, RejectCounter, SeqGuard, decode
from .transport.config import zenoh_config
from .transport.messages import AGREE, CTL, OBS, REWARD
from .transport.shim import Shim, parse_delay
from .waiting import wait_until

__all__ = ["ModuleActor", "ModuleHost", "JoinRefused", "host_modules", "vector_to_body", "body_to_vector"]

log = logging.getLogger("srmr.modules")


def vector_to_body(x: np.ndarray, deg: int, size: int, push_sum: bool) -> dict:
    """Sparse wire form of an agreement vector [r, n_oa, e_oa, (w)]: only non-zero table entries."""
    n_part = x[1:1 + size]
    e_part = x[1 + size:1 + 2 * size]
    idx = np.nonzero((n_part != 0) | (e_part != 0))[0].astype(np.int32)
    return {"deg": deg, "r": float(x[0]), "w": float(x[-1]) if push_sum else 1.0, "idx": idx,
            "n_val": n_part[idx], "e_val": e_part[idx], "size": size}


def body_to_vector(body: dict, size: int, push_sum: bool) -> np.ndarray:
    x = np.zeros(1 + 2 * size + (1 if push_sum else 0))
    x[0] = body["r"]
    idx = np.asarray(body["idx"], dtype=np.int64)
    x[1 + idx] = body["n_val"]
    x[1 + size + idx] = body["e_val"]
    if push_sum:
        x[-1] = body["w"]
    return x


class ModuleActor:
    """One module: its learner, its keys, and the episode it is in."""

    def __init__(self, mid: int, host: "ModuleHost") -> None:
        self.mid = mid
        self.host = host
        cfg, run, bus = host.cfg, host.opts.run, host.bus
        self.learner = ModuleLearner(mid, cfg)
        self.ep = 0
        self.agree_s = 0.0
        self.history: list[tuple[float, float]] = []
        self._answered = (-1, -1)
        self.agree_event = asyncio.Event()
        self.act_out = bus.publisher(keys.act(run, mid), src=mid, run=run)
        self.agree_out = bus.publisher(keys.agree(run, mid), src=mid, run=run, shim=host.shim)
        self.stats_out = bus.publisher(keys.stats(run, mid), src=mid, run=run)
        self.obs_in = bus.subscribe(keys.obs(run, mid))
        self.reward_in = bus.subscribe(keys.reward(run, mid))

    def on_obs(self, rec: Received) -> None:
        """Answer one turn: decide with one draw from this module's stream, publish the action."""
        host = self.host
        try:
            m = decode(rec.payload, OBS, run=host.opts.run, senders={WORLD}, min_ep=self.ep, max_ep=self.ep + 1)
            host.bounds.obs(m)
            if m.body["obs"] >= host.cfg.n_obs:
                raise Reject("range", f"obs {m.body['obs']} >= {host.cfg.n_obs}")
            if (m.ep, m.t) <= self._answered:
                raise Reject("episode", f"turn (ep {m.ep}, t {m.t}) is already answered")
            host.seqs.check(rec.key, m)
        except Reject as exc:
            host.rejects.add(exc, rec.key)
            return
        self._answered = (m.ep, m.t)
        self.ep = m.ep
        a = self.learner.decide(m.body["obs"], bits_mask(m.body["mask"]))
        self.act_out.put({"a": a}, ep=m.ep, t=m.t)

    async def serve_obs(self) -> None:
        async for rec in self.obs_in:
            self.on_obs(rec)

    async def serve_rewards(self) -> None:
        host = self.host
        async for rec in self.reward_in:
            try:
                m = decode(rec.payload, REWARD, run=host.opts.run, senders={WORLD}, min_ep=self.ep,
                           max_ep=self.ep + 1, limits={"n_modules": host.n_modules})
                if len(m.body["pos"]) != 2 or len(m.body["npos"]) != 2 * len(m.body["nbrs"]):
                    raise Reject("schema", "pos needs 2 entries and npos 2 per neighbour")
                host.bounds.reward(m.body)
                host.seqs.check(rec.key, m)
            except Reject as exc:
                host.rejects.add(exc, rec.key)
                continue
            await self.finish_episode(m.ep, m.body)

    async def finish_episode(self, ep: int, body: dict) -> None:
        """Agree (unless local), update, report to the world's barrier."""
        host, cfg = self.host, self.host.cfg
        alpha = cfg.alpha_at(ep)
        if cfg.learner == "local":
            r_used = float(body["r"])
            self.learner.update(alpha * r_used)
        else:
            t_agree = time.perf_counter()
            agree = self._agree_sync if cfg.mode == "sync" else self._agree_async
            state = await agree(ep, body)
            self.agree_s = time.perf_counter() - t_agree
            r_used = state.agreed_update(self.learner, alpha, int(body["n"]), cfg.n_obs)
        self.ep = ep + 1
        if self.ep % host.opts.checkpoint_every == 0 and all(a.ep == self.ep for a in host.actors.values()):
            host.checkpoint(episode=self.ep)  # the last of this process's modules to finish the episode
        sent = self.act_out.sent + self.agree_out.sent + self.stats_out.sent + 1
        self.stats_out.put({"r_used": r_used, "rejects": host.rejects.total, "agree_s": self.agree_s,
                            "sent": float(sent), "agree_sent": float(self.agree_out.sent),
                            "decisions": float(self.learner.decisions)}, ep=ep, t=0)

    def _start_state(self, body: dict, robust: bool) -> tuple[AgreementState, list[int], np.ndarray, tuple, np.ndarray]:
        tables = self.host.cfg.learner == "agree-all"
        lr = self.learner
        nbrs = [int(j) for j in body["nbrs"]]
        n_oa, e_oa = (lr.n_oa, lr.e_oa) if tables else (None, None)
        state = RobustPushSum(float(body["r"]), n_oa, e_oa, len(nbrs)) if robust \
            else AgreementState(self.host.alg, float(body["r"]), n_oa, e_oa)
        degs = np.asarray(body["degs"], dtype=np.int64)
        pos = (int(body["pos"][0]), int(body["pos"][1]))
        npos = np.asarray(body["npos"], dtype=np.int64).reshape(-1, 2)
        self.history = [(time.time(), float(state.estimate()[0]))]
        return state, nbrs, degs, pos, npos

    def _send(self, x: np.ndarray, deg: int, ep: int, k: int) -> None:
        host = self.host
        tables = host.cfg.learner == "agree-all"
        self.agree_out.put(vector_to_body(x, deg, host.size if tables else 0, host.push_sum), ep=ep, t=k)

    def _done_early(self, t0: float) -> bool:
        """Time budget spent, or the last round moved the reward estimate by less than epsilon."""
        cfg = self.host.cfg
        if cfg.agree_time and time.perf_counter() - t0 >= cfg.agree_time:
            return True
        h = self.history
        return bool(cfg.agree_eps) and len(h) > 1 and abs(h[-1][1] - h[-2][1]) < cfg.agree_eps

    async def _agree_sync(self, ep: int, body: dict) -> AgreementState:
        """K rounds with a barrier each: round k+1 from the neighbours' round-k values (DESIGN §4)."""
        host = self.host
        state, nbrs, degs, pos, npos = self._start_state(body, robust=False)
        t0 = time.perf_counter()
        for k in range(host.cfg.rounds):
            self._send(state.x, len(nbrs), ep, k)
            xs = await host.collect(self, ep, k, nbrs, state.x)
            state.step(k, len(nbrs), degs, xs, pos, npos)
            self.history.append((time.time(), float(state.estimate()[0])))
            if self._done_early(t0):
                break
        return state

    async def _agree_async(self, ep: int, body: dict) -> AgreementState:
        """Partially asynchronous rounds: each module updates with the freshest neighbour values it has,
        waiting only while some neighbour lags more than ``staleness`` rounds behind (or the deadline)."""
        host, cfg = self.host, self.host.cfg
        robust = cfg.agreement == "push-sum"
        state, nbrs, degs, pos, npos = self._start_state(body, robust=robust)
        t0 = time.perf_counter()
        for k in range(cfg.rounds):
            self._send(state.emit() if robust else state.x, len(nbrs), ep, k)
            await host.wait_fresh(self, ep, nbrs, k - cfg.staleness)
            latest = [host.latest(ep, j) for j in nbrs]
            if robust:
                for j, got in zip(nbrs, latest):
                    if got is not None:
                        state.absorb(j, *got)
            else:
                xs = [got[1] if got is not None else state.x for got in latest]
                state.step(k, len(nbrs), degs, xs, pos, npos)
            self.history.append((time.time(), float(state.estimate()[0])))
            if self._done_early(t0):
                break
        return state

    def ready(self) -> None:
        """Tell the world this module is subscribed and meshed."""
        self.stats_out.put({"r_used": 0.0, "rejects": 0, "ready": 1.0}, ep=self.ep, t=0)


class ModuleHost:
    """A process's module actors on one Zenoh session, sharing the agreement inbox."""

    def __init__(self, cfg: RunConfig, opts: ActorOptions, ids: list[int], bus: Bus, out: Path) -> None:
        self.cfg, self.opts, self.ids, self.bus = cfg, opts, ids, bus
        self.parts_path = out / "parts" / f"modules-{ids[0]:05d}.npz"
        self.n_modules = cfg.n_modules
        self.alg = algorithm_code(cfg.agreement)
        self.push_sum = cfg.agreement == "push-sum"
        self.size = cfg.n_obs * N_ACTIONS
        self.rejects = RejectCounter(log)
        self.bounds = opts.wire_bounds(cfg)
        self.seqs = SeqGuard()
        """obs, reward and ctl arrive in order (reliable, no shim): their seqs must grow."""
        self.agree_seqs = SeqGuard(window=1 << 12)
        """agreement messages may be reordered by the delay shim, never repeated."""
        rng = np.random.default_rng(shim_seed(cfg.seed, min(ids)))
        self.shim_rng = rng
        self.shim = Shim(parse_delay(opts.delay), opts.loss, rng, opts.per_link) \
            if (opts.delay != "0" or opts.loss > 0) else None
        self.out = out
        self.actors = {mid: ModuleActor(mid, self) for mid in ids}
        self._store: dict[tuple[int, int], dict[int, np.ndarray]] = {}
        self.agree_in = bus.subscribe(keys.module_wildcard(opts.run, "agree"))
        self.ctl_in = bus.subscribe(keys.world_ctl(opts.run))
        self.stopped = asyncio.Event()
        self.stop_reason = ""

    @property
    def min_ep(self) -> int:
        return min(a.ep for a in self.actors.values())

    async def serve_agree(self) -> None:
        """Decode each neighbour value once; keep it by (episode, sender, round) and wake the actors."""
        run = self.opts.run
        for_tables = self.cfg.learner == "agree-all"
        async for rec in self.agree_in:
            try:
                _, _, src = keys.parse(rec.key)
                if src is None or src >= self.n_modules:
                    raise Reject("sender", f"key {rec.key} names no module of this run")
                floor = self.min_ep
                m = decode(rec.payload, AGREE, run=run, senders={src}, min_ep=max(0, floor - 1),
                           max_ep=floor + 1, limits={"n_modules": self.n_modules})
                self.bounds.agree(m.body)
                if m.ep < floor:
                    continue  # the last round of the previous episode, for another process's modules
                want = self.size if for_tables else 0
                if m.body["size"] != want:
                    raise Reject("range", f"table size {m.body['size']}, this run uses {want}")
                if m.t >= self.cfg.rounds:
                    raise Reject("range", f"round {m.t} >= {self.cfg.rounds}")
                self.agree_seqs.check(rec.key, m)
            except (Reject, ValueError) as exc:
                self.rejects.add(exc if isinstance(exc, Reject) else Reject("sender", str(exc)), rec.key)
                continue
            self._store.setdefault((m.ep, src), {})[m.t] = body_to_vector(m.body, want, self.push_sum)
            for actor in self.actors.values():
                actor.agree_event.set()

    async def collect(self, actor: ModuleActor, ep: int, k: int, nbrs: list[int], own: np.ndarray) -> list[np.ndarray]:
        """Neighbours' round-k values; past the deadline, the latest each has sent (or our own)."""
        await wait_until(actor.agree_event, lambda: all(k in self._store.get((ep, j), ()) for j in nbrs),
                         self.opts.round_deadline)
        out = []
        for j in nbrs:
            got = self._store.get((ep, j), {})
            if k in got:
                out.append(got[k])
            else:
                older = [r for r in got if r < k]
                out.append(got[max(older)] if older else own)
        self._prune(ep)
        return out

    def latest(self, ep: int, j: int) -> tuple[int, np.ndarray] | None:
        """(round, vector) of the freshest value neighbour j has sent in episode ep."""
        got = self._store.get((ep, j))
        if not got:
            return None
        k = max(got)
        return k, got[k]

    async def wait_fresh(self, actor: ModuleActor, ep: int, nbrs: list[int], min_round: int) -> None:
        """Until every neighbour has sent a value of round >= min_round (bounded staleness), or the deadline."""
        if min_round < 0:
            return
        await wait_until(actor.agree_event,
                         lambda: all((got := self.latest(ep, j)) is not None and got[0] >= min_round for j in nbrs),
                         self.opts.round_deadline)
        self._prune(ep)

    def _prune(self, ep: int) -> None:
        for key in [key for key in self._store if key[0] < ep - 1]:
            del self._store[key]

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
        """The world's token going away ends this process too."""
        seen = False
        async for p in self.bus.watch_liveliness(keys.alive_world(self.opts.run)):
            if p.alive:
                seen = True
            elif seen:
                self.stop_reason = "the world service went away"
                self.stopped.set()
                return

    async def wait_for_world(self) -> None:
        """The world of this run computing this config, or JoinRefused saying what is there instead."""
        run, digest = self.opts.run, config_digest(self.cfg)
        if await self.bus.wait_alive(keys.world_config(run, digest), self.opts.startup_timeout):
            return
        where = f"at {self.opts.endpoint}"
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
        save_parts(self.parts_path, self)
        if episode is not None:
            save_modules_checkpoint(self.out, self, episode)


def save_parts(path: Path, host: ModuleHost) -> None:
    """This process's policies, by module id, written atomically for the launcher to merge."""
    ids = np.array(sorted(host.actors))
    buf = io.BytesIO()
    np.savez(buf, ids=ids, theta=np.array([host.actors[i].learner.theta for i in ids]),
             rejects=np.array(json.dumps(host.rejects.as_dict())),
             episodes=np.array([host.actors[i].ep for i in ids]),
             history=np.array([(i, k, t, v) for i in ids for k, (t, v) in enumerate(host.actors[i].history)],
                              dtype=np.float64).reshape(-1, 4),
             decisions=np.array([host.actors[i].learner.decisions for i in ids]))
    write_atomic(path, buf.getvalue())


class JoinRefused(RuntimeError):
    """No world of this run and config to join; the message says what was found instead."""


async def host_modules(cfg: RunConfig, opts: ActorOptions, ids: list[int], out: Path,
                       security: Security | None = None, resume: tuple[Path, int] | None = None) -> str:
    """Run the module actors ``ids`` until the world stops; their policies go to out/parts/.
    ``resume=(checkpoint file, episode)`` starts them where a checkpoint left them (resume.py)."""
    async with Bus(zenoh_config(connect=[opts.endpoint], security=security)) as bus:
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
                tasks = [asyncio.create_task(c) for c in (host.serve_agree(), host.serve_ctl(), host.watch_world())]
                for actor in host.actors.values():
                    tasks += [asyncio.create_task(actor.serve_obs()), asyncio.create_task(actor.serve_rewards())]
                host.checkpoint()  # a process killed before its first checkpoint still leaves its policies
                for actor in host.actors.values():
                    actor.ready()
                await host.stopped.wait()
            finally:
                for t in tasks:
                    t.cancel()
                await asyncio.gather(*tasks, return_exceptions=True)
                if tasks:  # joined: what it learned is saved; a refused process writes nothing
                    host.checkpoint()
            return host.stop_reason
