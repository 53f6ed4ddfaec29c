"""A partially pre-specified policy (docs/DESIGN.md §3): part of the reference gait written into theta.

The reference gait (``world.gait``) is a preference table, ``preference_order(obs)``. We run the gait
on the final shape, collect the observations it meets, draw a share of them, and give each drawn row
a Gibbs preference that follows the gait's order: theta[o, k-th choice] = s * (len - k). With
pre-screening the best legal choice then wins with probability about 1 - exp(-s), as the gait's
"first legal entry" rule does. The rows are optionally frozen, so GAPS learns only the others.
"""

from __future__ import annotations

import numpy as np

from world import Lattice, reference_action, rollout
from world.actions import N_ACTIONS
from world.gait import preference_order

from ..config import RunConfig
from ..streams import world_rng
from .base import Prespec

__all__ = ["gait_visits", "prespecified_policy"]

_PRESPEC_KEY = 7  # spawn key of the stream that draws which rows are given


def gait_visits(cfg: RunConfig, *, runs: int, seed: int) -> np.ndarray:
    """How often the reference gait decides at each observation, over ``runs`` episodes of the final shape."""
    shape = cfg.final_shape
    counts = np.zeros(cfg.n_obs, dtype=np.int64)

    def choose(i: int, obs: int, mask: np.ndarray) -> int:
        counts[obs] += 1
        return reference_action(obs, mask)

    wrng = world_rng(seed)
    for _ in range(runs):
        lattice = Lattice(shape.cells, shape.terrain, support=cfg.support, support_rule=cfg.support_rule)
        rollout(lattice, choose, cfg.steps, wrng)
    return counts


def prespecified_policy(cfg: RunConfig, spec: Prespec, *, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """(theta0 of shape (n_obs, 9), frozen rows mask): the gait's rows for a random share of its observations."""
    visits = gait_visits(cfg, runs=spec.gait_runs, seed=seed)
    seen = np.flatnonzero(visits)
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(_PRESPEC_KEY,)))
    k = max(1, round(spec.fraction * len(seen)))
    chosen = np.sort(rng.choice(seen, size=k, replace=False))
    theta = np.zeros((cfg.n_obs, N_ACTIONS))
    for o in chosen:
        order = preference_order(int(o)) or (0,)
        for rank, a in enumerate(order):
            theta[o, a] = spec.strength * (len(order) - rank)
    frozen = np.zeros(cfg.n_obs, dtype=np.bool_)
    if spec.frozen:
        frozen[chosen] = True
    return theta, frozen
