"""Every random stream of a run, derived from one seed (docs/DESIGN.md §1: both engines draw the same numbers)."""

from __future__ import annotations

import numpy as np

__all__ = ["world_rng", "module_rng", "shim_seed"]

_WORLD, _MODULE, _SHIM = 0, 1, 2


def world_rng(seed: int) -> np.random.Generator:
    """Turn order: one uniform per module per timestep, argsorted."""
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(_WORLD,)))


def module_rng(seed: int, module_id: int) -> np.random.Generator:
    """Action sampling of one module: one uniform per decision."""
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(_MODULE, int(module_id))))


def shim_seed(seed: int, host: int = 0) -> np.random.SeedSequence:
    """Delays and losses of the transport shim, one stream per sending process (keyed by its first id)."""
    return np.random.SeedSequence(seed, spawn_key=(_SHIM, int(host)))
