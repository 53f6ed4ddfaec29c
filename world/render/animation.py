"""An episode as an animated GIF: the raster frames of ``image`` on one fixed palette, so frames align and
colours do not flicker."""

from __future__ import annotations

import io
import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray
from PIL import Image

from .checks import _auto_bounds, _cells, _check_fps, _frames, _titles
from .image import _draw, _figure_cell_px, _title_lines
from .palette import (
    _GRID,
    _GROUND,
    _GROUND_SURFACE,
    _OUTLINE,
    _SKY,
    _TERRAIN,
    _TERRAIN_HATCH,
    _TERRAIN_OUTLINE,
    _TEXT,
    _TITLE_BG,
    PALETTE,
    RGB,
)

_TICK: RGB = (253, 253, 253)
"""Colour of pixel (0, 0) on odd GIF frames: keeps Pillow from merging identical frames."""


def _gif_palette() -> NDArray[np.int64]:
    """A fixed palette: every colour the painter uses, plus greys for anti-aliased title text."""
    colors: list[RGB] = [
        _SKY,
        _GRID,
        _OUTLINE,
        _GROUND,
        _GROUND_SURFACE,
        _TERRAIN,
        _TERRAIN_HATCH,
        _TERRAIN_OUTLINE,
        _TITLE_BG,
        _TEXT,
        _TICK,
        *PALETTE,
    ]
    colors += [(v, v, v) for v in range(0, 256, 17) if (v, v, v) not in colors]
    return np.array(colors, dtype=np.int64)


def _to_palette(img: Image.Image, palette: NDArray[np.int64]) -> Image.Image:
    """Map an RGB image onto ``palette``: exact colours exactly, others (text edges) to the nearest.

    Done here rather than with ``Image.quantize``, whose colour cache may send a colour to a
    near neighbour (white to the tick colour), which would flicker and undo the frame tick.
    """
    rgb = np.asarray(img, dtype=np.int64)
    keys = (rgb[..., 0] << 16) | (rgb[..., 1] << 8) | rgb[..., 2]
    uniq, inverse = np.unique(keys.ravel(), return_inverse=True)
    ucol = np.stack([uniq >> 16, (uniq >> 8) & 255, uniq & 255], axis=1)
    dist = ((ucol[:, None, :] - palette[None, :, :]) ** 2).sum(axis=2)
    index = dist.argmin(axis=1).astype(np.uint8)[inverse].reshape(keys.shape)
    out = Image.frombytes("P", img.size, np.ascontiguousarray(index).tobytes())
    flat = palette.ravel().tolist()
    out.putpalette(flat + flat[:3] * (256 - len(palette)))
    return out


def gif_bytes(
    frames: Sequence[ArrayLike],
    terrain: ArrayLike = (),
    *,
    titles: Sequence[str] | None = None,
    fps: float = 8.0,
    cell_px: int | None = None,
) -> bytes:
    """An episode as an animated GIF that loops forever: one frame per lattice state.

    All frames share one view (covering every frame) and one title band height, so they align.
    Module colours come from ``PALETTE`` by id. Each frame lasts ``1000 / fps`` ms rounded to 10 ms (GIF
    stores hundredths of a second, so ``fps`` may not exceed 100). Identical consecutive states stay
    separate frames (pixel (0, 0) alternates between two near-identical colours).

    Raises ValueError for an empty ``frames``, a bad frame (see ``ascii_art``), ``titles`` of the
    wrong length, ``fps`` outside (0, 100], ``cell_px`` outside [2, 512]. The default ``cell_px``: 16
    pixels, or more to make the animation at least FIGURE_PX (480) wide.
    """
    ter = _cells(terrain, "terrain")
    seq = _frames(frames, ter)
    names = _titles(titles, len(seq))
    fps = _check_fps(fps)
    view = _auto_bounds(seq, ter)
    cell_px = _figure_cell_px(cell_px, view, 16)
    wrapped = [_title_lines(t, view, cell_px) for t in names] if names else [[] for _ in seq]
    rows = max(len(w) for w in wrapped)
    palette = _gif_palette()
    images = []
    for k, pos in enumerate(seq):
        fills = [PALETTE[i % len(PALETTE)] for i in range(pos.shape[0])]
        img = _draw(pos, ter, view, cell_px, fills, wrapped[k], rows)
        if k % 2:
            img.putpixel((0, 0), _TICK)
        images.append(_to_palette(img, palette))
    buf = io.BytesIO()
    images[0].save(
        buf,
        format="GIF",
        save_all=True,
        append_images=images[1:],
        duration=10 * max(1, math.floor(100.0 / fps + 0.5)),  # whole hundredths of a second
        loop=0,
        disposal=1,
    )
    return buf.getvalue()
