"""Speed of the in-process engine against the bare decision loop measured in the same run (docs/DESIGN.md §8)."""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from numba import njit

from world.actions import N_ACTIONS
from world.observation import N_MOORE

from ..config import RunConfig
from ..learning.gaps import decide, exp_table
from .blocks import train

__all__ = ["EngineSpeed", "floor_rate", "engine_speed"]


@njit(cache=True)
def _floor_loop(theta, expt, obs, u, counts) -> None:
    """The floor: one cached-softmax decision per uniform, no world, no learning."""
    mask = np.ones(N_ACTIONS, dtype=np.bool_)
    probs = np.empty(N_ACTIONS)
    for k in range(u.shape[0]):
        o = obs[k]
        counts[o, decide(theta, expt, 0, o, mask, u[k], probs)] += 1


def floor_rate(decisions: int = 5_000_000, seed: int = 0) -> float:
    """Decisions per second of the bare sampling loop."""
    rng = np.random.default_rng(seed)
    theta = rng.normal(size=(1, N_MOORE, N_ACTIONS))
    expt = exp_table(theta)
    obs = rng.integers(0, N_MOORE, size=decisions)
    u = rng.random(decisions)
    counts = np.zeros((N_MOORE, N_ACTIONS), dtype=np.int64)
    _floor_loop(theta, expt, obs[:10], u[:10], counts)  # compile outside the clock
    t0 = time.perf_counter()
    _floor_loop(theta, expt, obs, u, counts)
    return decisions / (time.perf_counter() - t0)


@dataclass(frozen=True)
class EngineSpeed:
    shape: str
    modules: int
    episodes: int
    steps: int
    seconds: float
    warmup_seconds: float

    @property
    def decisions_per_second(self) -> float:
        return self.modules * self.episodes * self.steps / self.seconds


def engine_speed(shape: str = "5x3", episodes: int = 2000, **changes: object) -> EngineSpeed:
    """Module decisions per second of learning (centralized, pre-screened, T = 50 unless changed)."""
    cfg = RunConfig(shape=shape, episodes=episodes, learner="centralized", prescreen=True).replace(**changes)
    t0 = time.perf_counter()
    train(cfg.replace(episodes=2))
    warm = time.perf_counter() - t0
    t0 = time.perf_counter()
    train(cfg)
    return EngineSpeed(shape, cfg.n_modules, episodes, cfg.steps, time.perf_counter() - t0, warm)


TWIN_SETUP = dict(learner="agree-all", theta_rounds=1, rounds=10, agreement="metropolis", agree_delay="exp:1ms",
                  agree_loss=0.1, staleness=2)
"""The asynchrony study's learner under one of its conditions: what the virtual-time target is measured on."""


def async_cost(episodes: int = 10_000, shape: str = "5x3") -> tuple[EngineSpeed, EngineSpeed]:
    """The same trial with synchronous and with asynchronous agreement in virtual time, one after the
    other in one process (docs/DESIGN.md §8: async at most 3x sync)."""
    sync = engine_speed(shape, episodes, **{**TWIN_SETUP, "agree_delay": "0", "agree_loss": 0.0})
    return sync, engine_speed(shape, episodes, mode="async", **TWIN_SETUP)
