"""How many observations there are (docs/DESIGN.md §2): the 8 Moore neighbour bits, and with support
signals one more bit, "I lack support"."""

from __future__ import annotations

__all__ = ["N_MOORE", "N_OBS_SUPPORT", "SUPPORT_BIT", "n_observations"]

N_MOORE = 1 << 8
"""Moore observations: one bit per neighbour cell, set when it is solid (also: every 8-bit ring pattern)."""

SUPPORT_BIT = N_MOORE
"""Added to the Moore index when support signals are on and the module lacks support."""

N_OBS_SUPPORT = 2 * N_MOORE
"""Observations with the support bit: the largest observation count of any run."""


def n_observations(support: str) -> int:
    """Observation count for a ``--support`` mode: 256 without support signals, else 512."""
    return N_MOORE if support == "off" else N_OBS_SUPPORT
