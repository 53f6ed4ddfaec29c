"""Body schemas of the messages on each key kind (docs/DESIGN.md §5), checked by :func:`codec.decode`.

Bounds fixed by the world's rules are numbers here; bounds that depend on the run are names that
the receiver supplies: ``decode(..., limits={"n_modules": N})`` for REWARD and AGREE. AGREE's
``idx`` is bounded by the message's own ``size``; a receiver still compares ``size`` with its own
table before adding the values in.
"""

from __future__ import annotations

from collections.abc import Mapping
from types import MappingProxyType

from world.actions import N_ACTIONS
from world.observation import N_OBS_SUPPORT

from .codec import F64_ARRAY, I32_ARRAY, Field, Schema
from .keys import Kind

__all__ = ["ACT", "AGREE", "CTL", "N_ACTIONS", "N_OBS", "OBS", "REWARD", "SCHEMAS", "STATS"]

N_OBS = N_OBS_SUPPORT
"""Observation indices a message may carry: up to 512 with the support bit (docs/DESIGN.md §2)."""

CTL = Schema(
    {
        "cmd": Field(str, choices=frozenset({"start", "end", "stop"})),
        "reward": Field(float, optional=True),
        "n": Field(int, lo=1, optional=True),
        "reason": Field(str, optional=True, max_len=200),
    }
)
"""World control: episode start and end (with the global reward), or stop (with a reason)."""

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
    },
    same_length=(("idx", "n_val", "e_val"),),
)
"""One agreement round: sender degree, reward estimate, push-sum weight, and the sparse counter
tables (flat indices of the non-zero entries of a table of ``size`` entries, with their values)."""

STATS = Schema({"r_used": Field(float), "rejects": Field(int, lo=0)}, extra=Field(float))
"""A module's episode summary: the reward its update used, its reject count, any extra floats."""

SCHEMAS: Mapping[Kind, Schema] = MappingProxyType(
    {
        "ctl": CTL,
        "obs": OBS,
        "act": ACT,
        "reward": REWARD,
        "agree": AGREE,
        "stats": STATS,
    }
)
"""Schema per key kind of :func:`keys.parse`, for tools that decode any key (recorder, replay)."""
