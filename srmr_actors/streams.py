"""Every random stream of a run, derived from one seed (docs/DESIGN.md §1: both engines draw the same numbers)."""

from __future__ import annotations

import numpy as np

from .config import RunConfig

__all__ = ["world_rng", "module_rng", "shim_seed", "lost_messages"]

_WORLD, _MODULE, _SHIM, _LOSS = 0, 1, 2, 3


def world_rng(seed: int) -> np.random.Generator:
    """Turn order: one uniform per module per timestep, argsorted."""
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(_WORLD,)))


def module_rng(seed: int, module_id: int) -> np.random.Generator:
    """Action sampling of one module: one uniform per decision."""
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(_MODULE, int(module_id))))


def shim_seed(seed: int, host: int = 0) -> np.random.SeedSequence:
    """Delays and losses of the transport shim, one stream per sending process (keyed by its first id)."""
    return np.random.SeedSequence(seed, spawn_key=(_SHIM, int(host)))


def lost_messages(cfg: RunConfig, episode: int, n: int) -> np.ndarray:
    """The in-process engine's lost agreement messages of one episode (``agree_loss``): (K + M, n),
    True where module i's message of that round reaches none of its neighbours; (0, n) without loss.

    A stream of its own per episode, so a resumed trial draws the same losses with no state to save."""
    if not cfg.agree_loss:
        return np.zeros((0, n), dtype=np.bool_)
    rng = np.random.default_rng(np.random.SeedSequence(cfg.seed, spawn_key=(_LOSS, int(episode))))
    return rng.random((cfg.rounds + cfg.theta_rounds, n)) < cfg.agree_loss
