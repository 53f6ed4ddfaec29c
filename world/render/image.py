"""Raster pictures of one lattice state (PNG bytes, RGB arrays), and the painter the GIF frames share."""

from __future__ import annotations

import io
import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray
from PIL import Image, ImageDraw, ImageFont

from .checks import Bounds, Cells, _auto_bounds, _cells, _check_bounds, _check_world, _int_in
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

_MAX_PIXELS = 40_000_000
"""Refuse images larger than this (a stray coordinate must not eat the machine's memory)."""
_MAX_CELL_PX = 512
FIGURE_PX = 480
"""The least width of a figure drawn at the default cell size: what a paper's column can print."""
_TITLE_FONT_PX = 12
_TITLE_MARGIN = 4


def _font() -> ImageFont.FreeTypeFont | ImageFont.ImageFont:
    try:
        return ImageFont.load_default(size=_TITLE_FONT_PX)
    except (ImportError, OSError):  # Pillow built without FreeType: the bitmap font
        return ImageFont.load_default()


def _line_height(font: ImageFont.FreeTypeFont | ImageFont.ImageFont) -> int:
    box = font.getbbox("Ag|")
    return int(box[3]) + 2


def _wrap(title: str, font: ImageFont.FreeTypeFont | ImageFont.ImageFont, width: int) -> list[str]:
    """Greedy word wrap to ``width`` pixels (a word longer than the line is left to be clipped)."""
    lines: list[str] = []
    for para in title.splitlines():
        words = para.split()
        if not words:
            lines.append("")
            continue
        cur = words[0]
        for w in words[1:]:
            if font.getlength(cur + " " + w) <= width:
                cur += " " + w
            else:
                lines.append(cur)
                cur = w
        lines.append(cur)
    while lines and not lines[-1]:
        lines.pop()
    return lines


def _module_fills(n: int, colors: ArrayLike | None, cmap: str, vlim: tuple[float, float] | None) -> list[RGB]:
    if colors is None:
        return [PALETTE[i % len(PALETTE)] for i in range(n)]
    try:
        vals = np.asarray(colors, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"colors must be one number per module, shape ({n},), got {colors!r}") from None
    if vals.shape != (n,):
        raise ValueError(f"colors must be one number per module, shape ({n},), got shape {vals.shape}")
    if not np.all(np.isfinite(vals)):
        raise ValueError(f"colors must be finite; module {int(np.flatnonzero(~np.isfinite(vals))[0])} is not")
    if vlim is None:
        lo, hi = (float(vals.min()), float(vals.max())) if n else (0.0, 1.0)
    else:
        lo, hi = (float(v) for v in vlim)
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
            raise ValueError(f"vlim must be two finite numbers (vmin, vmax) with vmin < vmax, got {vlim!r}")
    t = np.full(n, 0.5) if hi == lo else np.clip((vals - lo) / (hi - lo), 0.0, 1.0)
    import matplotlib  # lazily: only the colormap, and only when asked for

    try:
        cm = matplotlib.colormaps[cmap]
    except KeyError:
        raise ValueError(f"unknown colormap {cmap!r}; use a matplotlib name such as 'viridis'") from None
    rgb = np.rint(np.asarray(cm(t))[:, :3] * 255).astype(int).tolist()
    return [(r, g, b) for r, g, b in rgb]


def _draw(
    pos: Cells,
    terrain: Cells,
    bounds: Bounds,
    cell_px: int,
    fills: Sequence[RGB],
    title_lines: Sequence[str],
    title_rows: int,
) -> Image.Image:
    """Paint one frame; ``title_rows`` fixes the title band's height so animation frames align."""
    xmin, xmax, ymin, ymax = bounds
    w_cells, h_cells = xmax - xmin + 1, ymax - ymin + 1
    font = _font()
    line_h = _line_height(font)
    band = title_rows * line_h + 2 * _TITLE_MARGIN if title_rows else 0
    width, height = w_cells * cell_px, h_cells * cell_px + band
    if width * height > _MAX_PIXELS:
        raise ValueError(
            f"image would be {width}x{height} pixels (over {_MAX_PIXELS}); narrow bounds or lower cell_px"
        )
    img = Image.new("RGB", (width, height), _SKY)
    d = ImageDraw.Draw(img)
    c = cell_px

    def box(x: int, y: int) -> tuple[int, int, int, int]:
        left, top = (x - xmin) * c, band + (ymax - y) * c
        return left, top, left + c - 1, top + c - 1

    # grid over the open lattice, ground band below y = 0
    sky_rows = ymax - max(ymin, 0) + 1 if ymax >= 0 else 0
    for i in range(w_cells + 1):
        d.line([(i * c, band), (i * c, band + sky_rows * c)], fill=_GRID)
    for j in range(sky_rows + 1):
        d.line([(0, band + j * c), (width, band + j * c)], fill=_GRID)
    if ymin < 0:
        g_top = band + (ymax + 1) * c if ymax >= 0 else band
        d.rectangle([0, g_top, width - 1, height - 1], fill=_GROUND)
        if ymax >= 0:
            d.line([(0, g_top), (width, g_top)], fill=_GROUND_SURFACE, width=max(1, c // 10))

    def inside(x: int, y: int) -> bool:
        return xmin <= x <= xmax and ymin <= y <= ymax

    outline_w = max(1, c // 16)
    step = max(3, c // 4)
    for x, y in terrain.tolist():
        if not inside(x, y):
            continue
        x0, y0, x1, y1 = box(x, y)
        d.rectangle([x0, y0, x1, y1], fill=_TERRAIN)
        for k in range(step, 2 * c, step):  # 45° hatch, clipped to the cell
            a = (x0 + max(0, k - c + 1), y0 + min(k, c - 1))
            b = (x0 + min(k, c - 1), y0 + max(0, k - c + 1))
            d.line([a, b], fill=_TERRAIN_HATCH)
        d.rectangle([x0, y0, x1, y1], outline=_TERRAIN_OUTLINE, width=outline_w)
    for i, (x, y) in enumerate(pos.tolist()):
        if inside(x, y):
            d.rectangle(box(x, y), fill=fills[i], outline=_OUTLINE, width=outline_w)

    if band:
        d.rectangle([0, 0, width - 1, band - 1], fill=_TITLE_BG)
        for k, line in enumerate(title_lines):
            d.text((_TITLE_MARGIN, _TITLE_MARGIN + k * line_h), line, fill=_TEXT, font=font)
    return img


def _figure_cell_px(cell_px: int | None, view: Bounds, least: int) -> int:
    """``cell_px`` if given, else cells of at least ``least`` pixels that make the view FIGURE_PX wide."""
    if cell_px is None:
        return min(_MAX_CELL_PX, max(least, math.ceil(FIGURE_PX / (view[1] - view[0] + 1))))
    return _int_in(cell_px, "cell_px", 2, _MAX_CELL_PX)


def _title_lines(title: str, bounds: Bounds, cell_px: int) -> list[str]:
    width = (bounds[1] - bounds[0] + 1) * cell_px - 2 * _TITLE_MARGIN
    return _wrap(title, _font(), max(width, 1))


def png_bytes(
    positions: ArrayLike,
    terrain: ArrayLike = (),
    *,
    title: str | None = None,
    cell_px: int | None = None,
    bounds: Bounds | None = None,
    colors: ArrayLike | None = None,
    cmap: str = "viridis",
    vlim: tuple[float, float] | None = None,
) -> bytes:
    """One lattice state as a PNG: figures for reports, and the frame the GIF is made of.

    Modules are filled squares with a thin outline, coloured by id from ``PALETTE`` or, when
    ``colors`` gives one value per module (a local reward, say), through the matplotlib
    colormap ``cmap`` over ``vlim`` (default: the values' min..max). Terrain is hatched grey,
    the ground (y < 0) a dark band. ``bounds`` fixes the view (cells outside are not drawn);
    the image is ``(xmax-xmin+1)*cell_px`` wide and ``(ymax-ymin+1)*cell_px`` tall, plus a
    title band on top when ``title`` is a non-empty string (wrapped to the width). The default
    ``cell_px``: 24 pixels, or more to make the image at least FIGURE_PX (480) wide.

    Raises ValueError for bad arrays (see ``ascii_art``), bad ``bounds``, ``cell_px`` outside
    [2, 512], ``colors`` not of shape (N,) or not finite, or an image over 40 Mpixel.
    """
    img = _image(positions, terrain, title=title, cell_px=cell_px, bounds=bounds, colors=colors, cmap=cmap,
                 vlim=vlim)
    buf = io.BytesIO()
    img.save(buf, format="PNG")
    return buf.getvalue()


def rgb_array(positions: ArrayLike, terrain: ArrayLike = (), *, cell_px: int = 24,
              bounds: Bounds | None = None) -> NDArray[np.uint8]:
    """One lattice state as an ``(H, W, 3)`` uint8 array, drawn as ``png_bytes`` draws it: what
    gymnasium-style ``render_mode="rgb_array"`` returns (video recorders, notebooks)."""
    return np.asarray(_image(positions, terrain, cell_px=cell_px, bounds=bounds), dtype=np.uint8)


def _image(positions: ArrayLike, terrain: ArrayLike, *, title: str | None = None, cell_px: int | None = None,
           bounds: Bounds | None = None, colors: ArrayLike | None = None, cmap: str = "viridis",
           vlim: tuple[float, float] | None = None) -> Image.Image:
    pos = _cells(positions, "positions")
    ter = _cells(terrain, "terrain")
    _check_world(pos, ter)
    if title is not None and not isinstance(title, str):
        raise TypeError(f"title must be a str or None, got {type(title).__name__}")
    view = _auto_bounds([pos], ter) if bounds is None else _check_bounds(bounds)
    cell_px = _figure_cell_px(cell_px, view, 24)
    fills = _module_fills(pos.shape[0], colors, cmap, vlim)
    lines = _title_lines(title, view, cell_px) if title else []
    return _draw(pos, ter, view, cell_px, fills, lines, len(lines))
