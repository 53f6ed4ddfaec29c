"""The nine actions and their lattice directions (docs/DESIGN.md §2), in index order."""

from __future__ import annotations

import numpy as np

__all__ = ["ACTIONS", "NOP", "N_ACTIONS", "DX", "DY", "STRAIGHT", "DIAGONAL", "bits_mask"]

ACTIONS: tuple[str, ...] = ("NOP", "N", "NE", "E", "SE", "S", "SW", "W", "NW")
N_ACTIONS = len(ACTIONS)
NOP = 0

#: x and y steps of each action; the Moore observation uses bit k-1 for direction k.
DX = np.array([0, 0, 1, 1, 1, 0, -1, -1, -1], dtype=np.int64)
DY = np.array([0, 1, 1, 0, -1, -1, -1, 0, 1], dtype=np.int64)

STRAIGHT = (1, 3, 5, 7)
DIAGONAL = (2, 4, 6, 8)

_MASKS = ((np.arange(1 << N_ACTIONS)[:, None] >> np.arange(N_ACTIONS)) & 1).astype(np.bool_)
_MASKS.flags.writeable = False


def bits_mask(bits: int) -> np.ndarray:
    """The legal mask of its wire form (bit a set when action a is legal): a shared read-only row."""
    return _MASKS[bits]
