"""Body schemas of the messages on each key kind (docs/DESIGN.md §5), checked by :func:`codec.decode`.

Bounds fixed by the world's rules are numbers here; bounds that depend on the run are names that
the receiver supplies: ``decode(..., limits={"n_modules": N})`` for REWARD and AGREE. AGREE's
``idx`` is bounded by the message's own ``size``; a receiver still compares ``size`` with its own
table before adding the values in.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType

import numpy as np

from world.actions import N_ACTIONS
from world.observation import N_OBS_SUPPORT

from .codec import F64_ARRAY, I32_ARRAY, Field, Reject, Schema, array_range
from .keys import Kind

__all__ = ["ACT", "ACTS", "AGREE", "CTL", "N_ACTIONS", "N_OBS", "OBS", "REWARD", "SCHEMAS", "STATS", "TURNS",
           "WireBounds"]

N_OBS = N_OBS_SUPPORT
"""Observation indices a message may carry: up to 512 with the support bit (docs/DESIGN.md §2)."""

CTL = Schema(
    {
        "cmd": Field(str, choices=frozenset({"start", "end", "stop"})),
        "reward": Field(float, optional=True),
        "n": Field(int, lo=1, optional=True),
        "rounds": Field(int, lo=0, optional=True),
        "reason": Field(str, optional=True, max_len=200),
    }
)
"""World control: episode start (with the module count and K, so that a viewer joining mid-run tells
reward rounds, t < K, from theta rounds), end (with the global reward), or stop (with a reason)."""

OBS = Schema(
    {
        "obs": Field(int, lo=0, hi=N_OBS),
        "mask": Field(int, lo=0, hi=1 << N_ACTIONS),
        "turn": Field(int, lo=0),
    }
)
"""The world asks a module to act: what it sees, which actions are legal, whose turn it is."""

ACT = Schema({"a": Field(int, lo=0, hi=N_ACTIONS)})
"""A module's chosen action."""

TURNS = Schema(
    {
        "mods": Field(I32_ARRAY, lo=0, hi="n_modules"),
        "views": Field(I32_ARRAY, lo=0, hi=N_OBS),
        "masks": Field(I32_ARRAY, lo=0, hi=1 << N_ACTIONS),
        "turns": Field(I32_ARRAY, lo=0, hi="n_modules"),
    },
    same_length=(("mods", "views", "masks", "turns"),),
)
"""A batch of turns in one message (snapshot and free activation): entry j asks module ``mods[j]``
what OBS would ask it, ``views[j]`` being its observation. Every module process reads it."""

ACTS = Schema(
    {
        "mods": Field(I32_ARRAY, lo=0, hi="n_modules"),
        "actions": Field(I32_ARRAY, lo=0, hi=N_ACTIONS),
    },
    same_length=(("mods", "actions"),),
)
"""A module process's answers to one TURNS batch: ``actions[j]`` is module ``mods[j]``'s, each one
of the process's own modules (the world knows which from their ready reports' ``host``)."""

REWARD = Schema(
    {
        "r": Field(float),
        "nbrs": Field(I32_ARRAY, lo=0, hi="n_modules"),
        "degs": Field(I32_ARRAY, lo=0, hi="n_modules"),
        "n": Field(int, lo=1),
        "pos": Field(I32_ARRAY, max_len=2),
        "npos": Field(I32_ARRAY, max_len=8),
    },
    same_length=(("nbrs", "degs"),),
)
"""End of episode, per module: local reward, neighbour ids with their degrees, live module count,
the module's final cell and its neighbours' (x, y pairs, flat): pairwise agreement pairs by position."""

AGREE = Schema(
    {
        "deg": Field(int, lo=0, hi="n_modules"),
        "r": Field(float),
        "w": Field(float),
        "idx": Field(I32_ARRAY, lo=0, hi="size"),
        "n_val": Field(F64_ARRAY),
        "e_val": Field(F64_ARRAY),
        "size": Field(int, lo=0),
        "c": Field(float, optional=True),
    },
    same_length=(("idx", "n_val", "e_val"),),
)
"""One agreement round: sender degree, reward estimate, push-sum weight, the sparse counter tables
(flat indices of the non-zero entries of a table of ``size`` entries, with their values) and, when
the modules agree on their count, the sender's count share ``c``."""

STATS = Schema({"r_used": Field(float), "rejects": Field(int, lo=0), "host": Field(int, lo=0, optional=True)},
               extra=Field(float))
"""A module's episode summary: the reward its update used, its reject count, any extra floats. A
ready report names its process's ``host`` id, the key its batched answers come on (``m/<host>/acts``)."""

SCHEMAS: Mapping[Kind, Schema] = MappingProxyType(
    {
        "ctl": CTL,
        "obs": OBS,
        "act": ACT,
        "turns": TURNS,
        "acts": ACTS,
        "reward": REWARD,
        "agree": AGREE,
        "stats": STATS,
    }
)
"""Schema per key kind of :func:`keys.parse`, for tools that decode any key (recorder, replay)."""


@dataclass(frozen=True)
class WireBounds:
    """The ranges a run's floats can take, which the schemas above cannot know (docs/DESIGN.md §9).

    A module moves at most one cell per timestep, so a local reward lies in [-T, T] (or, for
    ``srmr agree``, within the largest initial value); agreement values are convex combinations of
    rewards and of counts that a module adds at most T of per episode — except push-sum, whose
    running sums may grow to (K + 1) N times that, with weights in (0, (K + 1) N]. Rounds from K
    on carry theta (theta mixing), which GAPS moves by at most alpha * T * (N T) per episode, so
    ``theta_bound`` is that times the episodes of the run.
    """

    n_modules: int
    steps: int
    rounds: int
    reward_bound: float
    push_sum: bool
    theta_bound: float = 0.0

    @property
    def _growth(self) -> float:
        return (self.rounds + 1) * self.n_modules if self.push_sum else 1.0

    @staticmethod
    def _within(name: str, values, lo: float, hi: float) -> None:
        slack = 1e-9 * max(1.0, abs(lo), abs(hi))  # rounding of convex combinations
        if isinstance(values, (int, float)):  # a header-like scalar: no array to build
            if values < lo - slack or values > hi + slack:
                raise Reject("range", f"{name}={float(values)!r} is outside [{lo:g}, {hi:g}]")
            return
        values = np.asarray(values, dtype=np.float64)
        if not len(values):
            return
        least, most, _ = array_range(values)
        if least < lo - slack or most > hi + slack:
            worst = values[np.argmax(np.maximum(lo - values, values - hi))]
            raise Reject("range", f"{name}={worst!r} is outside [{lo:g}, {hi:g}]")

    def reward(self, body: Mapping) -> None:
        self._within("r", body["r"], -self.reward_bound, self.reward_bound)
        if body["n"] > self.n_modules:
            raise Reject("range", f"n={body['n']} > {self.n_modules} modules")

    def agree(self, body: Mapping, k: int = 0) -> None:
        """Round k's body. Rounds from K on are theta mixing's: ``n_val`` carries theta (either sign,
        within ``theta_bound``), ``r`` and ``e_val`` are zero."""
        g = self._growth
        mixing_theta = k >= self.rounds
        if self.push_sum:
            self._within("w", body["w"], 0.0, math.inf if mixing_theta else g)
        elif body["w"] != 1.0:
            raise Reject("range", f"w={body['w']!r}; only push-sum carries a weight")
        if mixing_theta:
            self._within("r", body["r"], 0.0, 0.0)
            self._within("e_val", body["e_val"], 0.0, 0.0)
            self._within("n_val", body["n_val"], -self.theta_bound * g, self.theta_bound * g)
            return
        self._within("r", body["r"], -self.reward_bound * g, self.reward_bound * g)
        if "c" in body:  # a convex combination of one-hot shares (Metropolis, pairwise)
            self._within("c", body["c"], 0.0, 1.0)
        self._within("n_val", body["n_val"], 0.0, self.steps * g)
        self._within("e_val", body["e_val"], 0.0, self.steps * g)

    def stats(self, body: Mapping) -> None:
        self._within("r_used", body["r_used"], -self.reward_bound * self.n_modules,
                     self.reward_bound * self.n_modules)

    def ctl(self, body: Mapping) -> None:
        if "reward" in body:
            self._within("reward", body["reward"], -self.reward_bound, self.reward_bound)
        if "n" in body and body["n"] > self.n_modules:
            raise Reject("range", f"n={body['n']} > {self.n_modules} modules")

    def obs(self, msg) -> None:
        if msg.t > self.steps:  # free activation asks again at tick T
            raise Reject("range", f"timestep {msg.t} > T={self.steps}")
        if msg.body["turn"] >= self.n_modules:
            raise Reject("range", f"turn {msg.body['turn']} >= {self.n_modules} modules")

    def turns(self, msg) -> None:
        """The schema bounds the turns by the module count already; a batch names each module once."""
        if msg.t > self.steps:
            raise Reject("range", f"timestep {msg.t} > T={self.steps}")
        mods = msg.body["mods"]
        if len(np.unique(mods)) != len(mods):
            raise Reject("schema", "a batch of turns names a module twice")
