"""What the wire alone costs for one run's message pattern: the reference of ``srmr bench --actors``.

A skeleton run has the same processes (a world and P module processes over one TCP endpoint), the
same keys, the same message sizes and the same order as an actor run of a config (a snapshot
timestep: one TURNS message, one ACTS answer from each module process), but no asyncio,
no decoding and no learning: module processes answer from the zenoh callback that delivers a
message (on zenoh's network thread), with constant payloads, and the world blocks on a threading
event between its turns, as zenoh's z_ping does. Dividing an actor run's episode time by its
skeleton's says what our own layers add, under whatever load the machine has at that moment
(docs/DESIGN.md §8).

Payload sizes are the real encoded messages with representative bodies. Agreement vectors are
sparse and fill up as rounds mix the neighbours' counters in: round k of module m carries
``AGREE_FILL * T`` table entries per module within k hops of m (at most the whole table), which
comes close to the agreement messages of a traced 5x3 run (mean 3.6 kB, here 3.5 kB).
"""

from __future__ import annotations

import contextlib
import multiprocessing
import statistics
import threading
import time
from dataclasses import dataclass
from multiprocessing.connection import Connection

import numpy as np
import zenoh

from world import Lattice

from ..config import BARRIER_PER_MODULE_S, RunConfig
from . import keys
from .codec import WORLD, Header, encode
from .config import on_network_thread, zenoh_config

__all__ = ["AGREE_FILL", "SkeletonTimes", "Pattern", "run_skeleton"]

AGREE_FILL = 0.3
"""Distinct (observation, action) entries a module's episode adds to an agreement vector, per step."""
_TIMEOUT = 20.0
"""Seconds any wait of a skeleton run may take before it is declared broken (more for a large robot:
``Pattern.timeout``)."""


@dataclass(frozen=True)
class Pattern:
    """The message pattern of one actor run: who sends what to whom, in which order, how big."""

    run: str
    endpoint: str
    n: int
    steps: int
    rounds: int
    snapshot: bool
    episodes: int
    groups: tuple[tuple[int, ...], ...]
    """Module ids per module process."""
    nbrs: tuple[tuple[int, ...], ...]
    """Agreement neighbours of each module (the initial lattice's)."""
    table: int
    """Entries of one counter table (observations x actions); 0 when only rewards are agreed."""

    @classmethod
    def of(cls, cfg: RunConfig, groups: list[list[int]], run: str, endpoint: str) -> Pattern:
        shape = cfg.final_shape
        lat = Lattice(shape.cells, shape.terrain)
        return cls(run, endpoint, shape.n, cfg.steps, cfg.rounds, cfg.activation == "snapshot", cfg.episodes,
                   tuple(tuple(g) for g in groups), tuple(tuple(lat.neighbors(i)) for i in range(shape.n)),
                   cfg.n_obs * 9 if cfg.learner == "agree-all" else 0)

    @property
    def timeout(self) -> float:
        """Seconds a wait may take: _TIMEOUT, or the world's first barrier deadline if longer."""
        return max(_TIMEOUT, BARRIER_PER_MODULE_S * self.n)

    def _header(self, src: int) -> Header:
        return Header(self.run, 123, 49, src, 12345, time.time_ns())

    def obs(self) -> bytes:
        return encode(self._header(WORLD), {"obs": 200, "mask": 511, "turn": 7})

    def act(self, mid: int) -> bytes:
        return encode(self._header(mid), {"a": 4})

    def turns(self) -> bytes:
        """A snapshot timestep's one TURNS message, asking every module."""
        every = np.arange(self.n, dtype=np.int32)
        return encode(self._header(WORLD), {"mods": every, "views": np.full(self.n, 200, np.int32),
                                            "masks": np.full(self.n, 511, np.int32), "turns": every})

    def acts(self, ids: tuple[int, ...]) -> bytes:
        """A module process's one ACTS answer for its modules ``ids``."""
        return encode(self._header(ids[0]), {"mods": np.array(ids, np.int32), "actions": np.full(len(ids), 4, np.int32)})

    def ctl(self) -> bytes:
        return encode(self._header(WORLD), {"cmd": "start", "n": self.n, "rounds": self.rounds})

    def reward(self, mid: int) -> bytes:
        k = len(self.nbrs[mid])
        return encode(self._header(WORLD), {
            "r": 1.5, "nbrs": np.array(self.nbrs[mid], np.int32), "degs": np.full(k, 3, np.int32), "n": self.n,
            "pos": np.zeros(2, np.int32), "npos": np.zeros(2 * k, np.int32)})

    def stats(self, mid: int) -> bytes:
        return encode(self._header(mid), {"r_used": 1.5, "rejects": 0, "agree_s": 0.01, "sent": 1000.0,
                                          "agree_sent": 100.0, "decisions": 1000.0})

    def agree(self, mid: int, k: int) -> bytes:
        """Round k's values of module mid, sized by how far its neighbours' counters have spread."""
        ball, frontier = {mid}, {mid}
        for _ in range(k):
            frontier = {j for i in frontier for j in self.nbrs[i]} - ball
            ball |= frontier
        nnz = min(self.table, round(AGREE_FILL * self.steps * len(ball)))
        return encode(self._header(mid), {
            "deg": len(self.nbrs[mid]), "r": 1.5, "w": 1.0, "idx": np.arange(nnz, dtype=np.int32),
            "n_val": np.ones(nnz), "e_val": np.ones(nnz), "size": self.table})


@dataclass(frozen=True)
class SkeletonTimes:
    """Medians over the timed episodes (the first, which meets cold caches, is left out), seconds."""

    episode: float
    round: float
    messages_per_episode: int


class _Agreement:
    """One module process's agreement rounds, driven from zenoh callbacks: a module sends round
    k + 1 once every neighbour's round-k message is in (arrivals counted per sender, in order).

    Messages are published after the lock is released: zenoh delivers a put to this process's own
    subscribers synchronously, on the publishing thread, which re-enters :meth:`arrive`."""

    def __init__(self, p: Pattern, ids: tuple[int, ...], pubs: dict, stats: dict) -> None:
        self.p, self.ids, self.pubs, self.stats = p, ids, pubs, stats
        self.payloads = {(m, k): p.agree(m, k) for m in ids for k in range(p.rounds)}
        self.stat_payloads = {m: p.stats(m) for m in ids}
        self.arrived = [0] * p.n
        self.round = dict.fromkeys(ids, -1)
        self.base = dict.fromkeys(ids, 0)
        self.started: dict[int, float] = {}
        self.durations: list[tuple[int, float]] = []
        self.episode = dict.fromkeys(ids, 0)
        self.lock = threading.Lock()
        self.outgoing: list[tuple[zenoh.Publisher, bytes]] = []

    def start(self, m: int) -> None:
        with self.lock:
            self.started[m] = time.perf_counter()
            self.round[m] = 0
            self.base[m] = self.episode[m] * self.p.rounds
            if self.p.rounds:
                self.outgoing.append((self.pubs[m], self.payloads[(m, 0)]))
            self._advance(m)
        self._flush()

    def arrive(self, src: int) -> None:
        with self.lock:
            self.arrived[src] += 1
            for m in self.p.nbrs[src]:
                if m in self.round:
                    self._advance(m)
        self._flush()

    def _flush(self) -> None:
        with self.lock:
            out, self.outgoing = self.outgoing, []
        for pub, payload in out:
            pub.put(payload)

    def _advance(self, m: int) -> None:
        p = self.p
        while self.round[m] >= 0:
            k = self.round[m]
            if k < p.rounds and any(self.arrived[j] <= self.base[m] + k for j in p.nbrs[m]):
                return
            if k + 1 < p.rounds:
                self.round[m] = k + 1
                self.outgoing.append((self.pubs[m], self.payloads[(m, k + 1)]))
                continue
            self.round[m] = -1
            self.durations.append((self.episode[m], time.perf_counter() - self.started[m]))
            self.episode[m] += 1
            self.outgoing.append((self.stats[m], self.stat_payloads[m]))


def _modules(p: Pattern, ids: tuple[int, ...], parent: Connection) -> None:
    """A module process of the skeleton: subscribe, hold tokens, answer from callbacks until told to stop."""
    block = zenoh.CongestionControl.BLOCK
    with zenoh.open(zenoh_config(connect=[p.endpoint])) as s:
        def pub(key: str) -> zenoh.Publisher:
            return s.declare_publisher(key, congestion_control=block)

        acts = {m: pub(keys.act(p.run, m)) for m in ids}
        agree = _Agreement(p, ids, {m: pub(keys.agree(p.run, m)) for m in ids},
                           {m: pub(keys.stats(p.run, m)) for m in ids})
        act_payloads = {m: p.act(m) for m in ids}
        batch_out, batch_payload = pub(keys.acts(p.run, ids[0])), p.acts(ids)
        s.declare_subscriber(keys.world_turns(p.run), on_network_thread(lambda _s: batch_out.put(batch_payload)))
        for m in ids:
            answer = on_network_thread(lambda _s, m=m: acts[m].put(act_payloads[m]))
            s.declare_subscriber(keys.obs(p.run, m), answer)
            s.declare_subscriber(keys.reward(p.run, m), on_network_thread(lambda _s, m=m: agree.start(m)))
        s.declare_subscriber(keys.module_wildcard(p.run, "agree"),
                             on_network_thread(lambda smp: agree.arrive(keys.parse(str(smp.key_expr))[2])))
        s.declare_subscriber(keys.world_ctl(p.run), on_network_thread(lambda _s: None))
        seen: set[str] = set()
        meshed = threading.Event()

        def presence(smp: zenoh.Sample) -> None:
            (seen.add if smp.kind == zenoh.SampleKind.PUT else seen.discard)(str(smp.key_expr))
            if len(seen) == p.n + 1:
                meshed.set()

        tokens = [s.liveliness().declare_token(keys.alive_module(p.run, m)) for m in ids]
        s.liveliness().declare_subscriber(f"srmr/{p.run}/alive/**", presence, history=True)
        if not meshed.wait(p.timeout):
            parent.send(("error", f"saw {len(seen)} of {p.n + 1} tokens"))
            return
        for m in ids:
            agree.stats[m].put(agree.stat_payloads[m])  # ready
        with contextlib.suppress(EOFError):
            parent.recv()
        with agree.lock:
            parent.send(("durations", agree.durations))
        del tokens


class _Counter:
    """Counts samples from a zenoh callback and wakes the waiting thread when ``want`` are in."""

    def __init__(self, timeout: float) -> None:
        self.timeout = timeout
        self.got = 0
        self.want = 0
        self.event = threading.Event()
        self.lock = threading.Lock()

    def expect(self, want: int) -> None:
        with self.lock:
            self.got, self.want = 0, want
            self.event.clear()

    def __call__(self, _sample: zenoh.Sample) -> None:
        with self.lock:
            self.got += 1
            if self.got >= self.want:
                self.event.set()

    def wait(self, what: str) -> None:
        if not self.event.wait(self.timeout):
            raise TimeoutError(f"skeleton: {what} did not arrive within {self.timeout:g} s ({self.got}/{self.want})")


def _world(p: Pattern) -> tuple[list[float], int]:
    """The world side, on this thread: every episode's turns, rewards and end-of-episode barrier."""
    block = zenoh.CongestionControl.BLOCK
    rng = np.random.default_rng(0)
    with zenoh.open(zenoh_config(listen=[p.endpoint])) as s:
        ctl = s.declare_publisher(keys.world_ctl(p.run), congestion_control=block)
        obs = [s.declare_publisher(keys.obs(p.run, i), congestion_control=block) for i in range(p.n)]
        rew = [s.declare_publisher(keys.reward(p.run, i), congestion_control=block) for i in range(p.n)]
        acts, stats = _Counter(p.timeout), _Counter(p.timeout)
        stats.expect(p.n)
        s.declare_subscriber(keys.module_wildcard(p.run, "act"), on_network_thread(acts))
        s.declare_subscriber(keys.module_wildcard(p.run, "acts"), on_network_thread(acts))
        turns = s.declare_publisher(keys.world_turns(p.run), congestion_control=block)
        s.declare_subscriber(keys.module_wildcard(p.run, "stats"), on_network_thread(stats))
        with s.liveliness().declare_token(keys.alive_world(p.run)):
            stats.wait("the modules' ready reports")
            obs_payload, ctl_payload, turns_payload = p.obs(), p.ctl(), p.turns()
            rew_payloads = [p.reward(i) for i in range(p.n)]
            walls = []
            for _ in range(p.episodes):
                t0 = time.perf_counter()
                ctl.put(ctl_payload)
                for _t in range(p.steps):
                    order = rng.permutation(p.n)
                    if p.snapshot:  # one TURNS message, one ACTS answer per module process
                        acts.expect(len(p.groups))
                        turns.put(turns_payload)
                        acts.wait("the step's actions")
                    else:
                        for i in order:
                            acts.expect(1)
                            obs[i].put(obs_payload)
                            acts.wait(f"module {i}'s action")
                stats.expect(p.n)
                for i in range(p.n):
                    rew[i].put(rew_payloads[i])
                stats.wait("the end-of-episode reports")
                ctl.put(ctl_payload)
                walls.append(time.perf_counter() - t0)
    turns = p.steps * (1 + len(p.groups)) if p.snapshot else p.steps * p.n * 2
    sent = 2 + turns + p.n * (2 + p.rounds)
    return walls, sent


def run_skeleton(p: Pattern) -> SkeletonTimes:
    """Run the skeleton of pattern ``p``: module processes spawned, the world on this thread."""
    ctx = multiprocessing.get_context("spawn")
    pipes, procs = [], []
    try:
        for ids in p.groups:
            here, there = ctx.Pipe()
            proc = ctx.Process(target=_modules, args=(p, ids, there), name="srmr-skeleton", daemon=True)
            proc.start()
            there.close()
            pipes.append(here)
            procs.append(proc)
        walls, sent = _world(p)
        durations: list[tuple[int, float]] = []
        for pipe in pipes:
            pipe.send("stop")
            if not pipe.poll(p.timeout):
                raise TimeoutError("skeleton: a module process did not report its agreement times")
            kind, value = pipe.recv()
            if kind != "durations":
                raise RuntimeError(f"skeleton module process: {value}")
            durations += value
    finally:
        for pipe in pipes:
            pipe.close()
        for proc in procs:
            proc.join(5.0)
            if proc.is_alive():
                proc.kill()
                proc.join(2.0)
    timed = walls[1:] or walls
    per_round = [d / max(p.rounds, 1) for ep, d in durations if ep > 0 or p.episodes == 1]
    return SkeletonTimes(statistics.median(timed), statistics.median(per_round) if per_round else 0.0, sent)
