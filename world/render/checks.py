"""Argument checks shared by every drawing, and the default view: one wording for one mistake."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

Bounds = tuple[int, int, int, int]
"""Inclusive cell ranges ``(xmin, xmax, ymin, ymax)`` of a view."""
Cells = NDArray[np.int64]
"""An ``(K, 2)`` int64 array of cells ``(x, y)``."""

_MAX_COORD = 2**31
_MAX_FPS = 100.0
"""GIF delays are stored in hundredths of a second: 10 ms is the shortest frame."""


def _cells(a: ArrayLike, name: str) -> Cells:
    """``a`` as a ``(K, 2)`` int64 array; an empty sequence gives ``(0, 2)``."""
    try:
        arr = np.asarray(a)
    except ValueError as exc:  # ragged nested lists
        raise ValueError(f"{name} must be an (N, 2) array of integer cells (x, y); {exc}") from None
    if arr.shape in ((0,), (0, 2)):
        return np.zeros((0, 2), dtype=np.int64)
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise ValueError(f"{name} must have shape (N, 2) (one row (x, y) per cell), got shape {arr.shape}")
    if arr.dtype.kind not in "iuf" or (arr.dtype.kind == "f" and not np.all(arr == np.round(arr))):
        raise ValueError(f"{name} must hold integer cell coordinates, got dtype {arr.dtype}")
    if not np.all(np.abs(arr.astype(np.float64)) <= _MAX_COORD):  # also catches NaN and inf
        raise ValueError(f"{name} has a coordinate beyond ±{_MAX_COORD} (or not finite)")
    return arr.astype(np.int64)


def _check_world(pos: Cells, terrain: Cells, name: str = "positions") -> None:
    """Refuse states the physics cannot produce: a module in the ground, two in one cell, one in terrain."""
    below = np.flatnonzero(pos[:, 1] < 0)
    if below.size:
        i = int(below[0])
        raise ValueError(
            f"{name}: module {i} at {tuple(map(int, pos[i]))} is in the ground (cells with y < 0)"
        )
    below = np.flatnonzero(terrain[:, 1] < 0)
    if below.size:
        j = int(below[0])
        raise ValueError(f"terrain cell {tuple(map(int, terrain[j]))} is in the ground (cells with y < 0)")
    seen: dict[tuple[int, int], int] = {}
    for i, (x, y) in enumerate(pos.tolist()):
        if (x, y) in seen:
            raise ValueError(f"{name}: modules {seen[(x, y)]} and {i} share cell {(x, y)}")
        seen[(x, y)] = i
    for x, y in terrain.tolist():
        if (x, y) in seen:
            raise ValueError(f"{name}: module {seen[(x, y)]} sits on terrain cell {(x, y)}")


def _int_in(value: Any, name: str, low: int, high: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise TypeError(f"{name} must be an int, got {type(value).__name__}")
    if not low <= value <= high:
        raise ValueError(f"{name} must be in [{low}, {high}], got {value}")
    return int(value)


def _check_fps(fps: Any) -> float:
    if isinstance(fps, bool) or not isinstance(fps, (int, float, np.integer, np.floating)):
        raise TypeError(f"fps must be a number, got {type(fps).__name__}")
    if not (math.isfinite(fps) and 0 < fps <= _MAX_FPS):
        raise ValueError(f"fps must be in (0, {_MAX_FPS:g}], got {fps}")
    return float(fps)


def _check_bounds(bounds: Any) -> Bounds:
    try:
        b = tuple(bounds)
    except TypeError:
        raise ValueError(f"bounds must be (xmin, xmax, ymin, ymax), got {bounds!r}") from None
    if len(b) != 4 or any(isinstance(v, bool) or not isinstance(v, (int, np.integer)) for v in b):
        raise ValueError(f"bounds must be four ints (xmin, xmax, ymin, ymax), got {bounds!r}")
    xmin, xmax, ymin, ymax = (int(v) for v in b)
    if xmin > xmax or ymin > ymax:
        raise ValueError(f"bounds {b} are empty: need xmin <= xmax and ymin <= ymax")
    return xmin, xmax, ymin, ymax


def _frames(frames: Any, terrain: Cells) -> list[Cells]:
    if isinstance(frames, np.ndarray) and frames.ndim == 2:
        raise ValueError("frames must be a sequence of (N, 2) arrays; wrap a single frame in a list")
    try:
        seq = list(frames)
    except TypeError:
        raise ValueError(f"frames must be a sequence of (N, 2) arrays, got {type(frames).__name__}") from None
    if not seq:
        raise ValueError("frames is empty: an animation needs at least one frame")
    out = []
    for k, f in enumerate(seq):
        pos = _cells(f, f"frame {k}")
        _check_world(pos, terrain, f"frame {k}")
        out.append(pos)
    return out


def _titles(titles: Any, n: int) -> list[str] | None:
    if titles is None:
        return None
    if isinstance(titles, str):
        raise TypeError("titles must be a sequence of strings, one per frame, not a single string")
    out = list(titles)
    if len(out) != n:
        raise ValueError(f"titles has {len(out)} entries for {n} frames; give one title per frame")
    for k, t in enumerate(out):
        if not isinstance(t, str):
            raise TypeError(f"titles[{k}] must be a str, got {type(t).__name__}")
    return out


def _auto_bounds(frames: Sequence[Cells], terrain: Cells) -> Bounds:
    """Every module and terrain cell with one free cell around them, and one row of ground."""
    allc = np.concatenate([*frames, terrain], axis=0)
    if allc.shape[0] == 0:
        return -1, 1, -1, 1
    return (
        int(allc[:, 0].min()) - 1,
        int(allc[:, 0].max()) + 1,
        -1,
        max(int(allc[:, 1].max()), 0) + 1,
    )
