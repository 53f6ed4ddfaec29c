"""Every random stream of a run, derived from one seed (docs/DESIGN.md §1: both engines draw the same numbers)."""

from __future__ import annotations

import numpy as np
from numba import njit

from .config import DELAY_EXP, DELAY_QUANTILES, DELAY_UNIFORM, RunConfig

__all__ = ["world_rng", "module_rng", "shim_seed", "lost_messages", "LINK_LOSS", "LINK_DELAY", "ROUND_TIME",
           "counter_uniform", "sample_delay"]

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


# -- virtual time (srmr learn --mode async): counter-based streams ------------------------------------
# Each link and each module draws by what it is and when: u = hash(seed, purpose, episode, who, whom,
# wire round). Such a stream needs no state, so the compiled engine and the protocol's virtual-time
# driver draw the same numbers whatever order they visit events in, and a resumed trial has nothing
# to restore. splitmix64's finaliser mixes the words (Steele, Lea and Flood, OOPSLA 2014).

LINK_LOSS, LINK_DELAY, ROUND_TIME = 1, 2, 3
"""Purposes of a counter-based draw: a message's loss and its delay on link (who -> whom), and a
module's compute time for one round (whom = -1)."""

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)


@njit(cache=True)
def _mix64(z):
    z = (z ^ (z >> np.uint64(30))) * _M1
    z = (z ^ (z >> np.uint64(27))) * _M2
    return z ^ (z >> np.uint64(31))


@njit(cache=True)
def counter_uniform(seed, purpose, episode, who, whom, wire_round) -> float:
    """A uniform in [0, 1) that depends only on its six arguments (ints; ``whom`` may be -1)."""
    h = _mix64(np.uint64(seed) + _GOLDEN)
    for v in (purpose, episode, who, whom + 1, wire_round):
        h = _mix64(h ^ (np.uint64(v) + _GOLDEN))
    return float(h >> np.uint64(11)) * (1.0 / 9007199254740992.0)


@njit(cache=True)
def sample_delay(kind, a, b, table, u) -> float:
    """A delay in seconds from uniform ``u``, for a distribution's ``code`` (kind, a, b) and ``table``
    of config (a measured one: between two neighbouring quantiles, as ``QuantileDelay.sample``)."""
    if kind == DELAY_UNIFORM:
        return a + (b - a) * u
    if kind == DELAY_EXP:
        return -a * np.log1p(-u)
    if kind == DELAY_QUANTILES:
        m = len(table) - 1
        x = u * m
        i = min(int(x), m - 1)
        return table[i] + (table[i + 1] - table[i]) * (x - i)
    return a
