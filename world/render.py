"""Pictures of the lattice: ASCII, PNG, animated GIF and a self-contained HTML player (docs/DESIGN.md §2).

Rendering is kept apart from the physics and is pure like the rest of
``world``: every function takes plain numpy arrays and returns a ``str``, ``bytes`` or an array; the caller
decides where to write them. No file I/O, no clocks, and equal inputs give equal bytes.

Conventions: a frame is an ``(N, 2)`` integer array of cells ``(x, y)``, module id = row index;
x grows East, y grows North, cells with ``y < 0`` are ground. ``bounds = (xmin, xmax, ymin, ymax)``
are inclusive cell ranges; a default view covers every module and terrain cell with one empty cell
around them and one row of ground.
"""

from __future__ import annotations

import html
import io
import json
import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from PIL import Image, ImageDraw, ImageFont

__all__ = ["PALETTE", "ascii_art", "gif_bytes", "html_animation", "png_bytes", "rgb_array"]

Bounds = tuple[int, int, int, int]
"""Inclusive cell ranges ``(xmin, xmax, ymin, ymax)`` of a view."""
RGB = tuple[int, int, int]
Cells = NDArray[np.int64]
"""An ``(K, 2)`` int64 array of cells ``(x, y)``."""

PALETTE: tuple[RGB, ...] = (
    # matplotlib's tab10 then tab20's light tones, greys removed: grey is for terrain.
    (31, 119, 180),
    (255, 127, 14),
    (44, 160, 44),
    (214, 39, 40),
    (148, 103, 189),
    (140, 86, 75),
    (227, 119, 194),
    (188, 189, 34),
    (23, 190, 207),
    (174, 199, 232),
    (255, 187, 120),
    (152, 223, 138),
    (255, 152, 150),
    (197, 176, 213),
    (196, 156, 148),
    (247, 182, 210),
    (219, 219, 141),
    (158, 218, 229),
)
"""Module fill colours, indexed by module id modulo its length (18 distinct colours)."""

_SKY: RGB = (255, 255, 255)
_GRID: RGB = (232, 232, 232)
_OUTLINE: RGB = (30, 30, 30)
_GROUND: RGB = (96, 82, 66)
_GROUND_SURFACE: RGB = (40, 32, 24)
_TERRAIN: RGB = (170, 170, 170)
_TERRAIN_HATCH: RGB = (102, 102, 102)
_TERRAIN_OUTLINE: RGB = (85, 85, 85)
_TITLE_BG: RGB = (245, 245, 245)
_TEXT: RGB = (20, 20, 20)
_TICK: RGB = (253, 253, 253)
"""Colour of pixel (0, 0) on odd GIF frames: keeps Pillow from merging identical frames."""

_MAX_PIXELS = 40_000_000
"""Refuse images larger than this (a stray coordinate must not eat the machine's memory)."""
_MAX_CHARS = 10_000_000
_MAX_COORD = 2**31
_MAX_CELL_PX = 512
_MAX_FPS = 100.0
"""GIF delays are stored in hundredths of a second: 10 ms is the shortest frame."""
_TITLE_FONT_PX = 12
_TITLE_MARGIN = 4


def _hex(c: RGB) -> str:
    return "#{:02x}{:02x}{:02x}".format(*c)


# ---------------------------------------------------------------------------------------------
# input checks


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


# ---------------------------------------------------------------------------------------------
# ASCII


def ascii_art(
    positions: ArrayLike,
    terrain: ArrayLike = (),
    *,
    ids: bool = False,
    pad: int = 1,
    ground: bool = True,
) -> str:
    """The lattice as text, for logs, tests and shape files.

    Rows run from the highest occupied y down to y = 0: ``#`` module (its id mod 10 when
    ``ids``), ``X`` terrain, ``.`` empty; then, when ``ground``, one row of ``=`` for y = -1.
    Columns cover every module and terrain cell plus ``pad`` empty columns either side.
    With ``ids=False, ground=False, pad=0`` the text is the shape ASCII format of docs/DESIGN.md §2
    (read back, cells shift so that the leftmost column is x = 0; ids come back row by row from
    the bottom). Lines are joined by ``\\n``, with no trailing newline.

    Raises ValueError for arrays not of shape (N, 2), non-integer cells, modules in the ground,
    on terrain or sharing a cell, and negative ``pad``.
    """
    pos = _cells(positions, "positions")
    ter = _cells(terrain, "terrain")
    _check_world(pos, ter)
    pad = _int_in(pad, "pad", 0, 1_000_000)
    allc = np.concatenate([pos, ter], axis=0)
    if allc.shape[0]:
        x0, x1 = int(allc[:, 0].min()) - pad, int(allc[:, 0].max()) + pad
        top = max(int(allc[:, 1].max()), 0)
    else:
        x0, x1, top = -pad, pad, 0
    width, height = x1 - x0 + 1, top + 1 + (1 if ground else 0)
    if width * height > _MAX_CHARS:
        raise ValueError(
            f"ascii_art would be {width}x{height} characters (over {_MAX_CHARS}); cells too far apart"
        )
    grid = [["."] * width for _ in range(top + 1)]
    for x, y in ter.tolist():
        grid[top - y][x - x0] = "X"
    for i, (x, y) in enumerate(pos.tolist()):
        grid[top - y][x - x0] = str(i % 10) if ids else "#"
    lines = ["".join(row) for row in grid]
    if ground:
        lines.append("=" * width)
    return "\n".join(lines)


# ---------------------------------------------------------------------------------------------
# raster images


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


def _title_lines(title: str, bounds: Bounds, cell_px: int) -> list[str]:
    width = (bounds[1] - bounds[0] + 1) * cell_px - 2 * _TITLE_MARGIN
    return _wrap(title, _font(), max(width, 1))


def png_bytes(
    positions: ArrayLike,
    terrain: ArrayLike = (),
    *,
    title: str | None = None,
    cell_px: int = 24,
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
    title band on top when ``title`` is a non-empty string (wrapped to the width).

    Raises ValueError for bad arrays (see ``ascii_art``), bad ``bounds``, ``cell_px`` outside
    [2, 512], ``colors`` not of shape (N,) or not finite, or an image over 40 Mpixel.
    """
    img = _image(positions, terrain, title=title, cell_px=cell_px, bounds=bounds, colors=colors, cmap=cmap, vlim=vlim)
    buf = io.BytesIO()
    img.save(buf, format="PNG")
    return buf.getvalue()


def rgb_array(positions: ArrayLike, terrain: ArrayLike = (), *, cell_px: int = 24,
              bounds: Bounds | None = None) -> NDArray[np.uint8]:
    """One lattice state as an ``(H, W, 3)`` uint8 array, drawn as ``png_bytes`` draws it: what
    gymnasium-style ``render_mode="rgb_array"`` returns (video recorders, notebooks)."""
    return np.asarray(_image(positions, terrain, cell_px=cell_px, bounds=bounds), dtype=np.uint8)


def _image(positions: ArrayLike, terrain: ArrayLike, *, title: str | None = None, cell_px: int = 24,
           bounds: Bounds | None = None, colors: ArrayLike | None = None, cmap: str = "viridis",
           vlim: tuple[float, float] | None = None) -> Image.Image:
    pos = _cells(positions, "positions")
    ter = _cells(terrain, "terrain")
    _check_world(pos, ter)
    cell_px = _int_in(cell_px, "cell_px", 2, _MAX_CELL_PX)
    if title is not None and not isinstance(title, str):
        raise TypeError(f"title must be a str or None, got {type(title).__name__}")
    view = _auto_bounds([pos], ter) if bounds is None else _check_bounds(bounds)
    fills = _module_fills(pos.shape[0], colors, cmap, vlim)
    lines = _title_lines(title, view, cell_px) if title else []
    return _draw(pos, ter, view, cell_px, fills, lines, len(lines))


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
    cell_px: int = 16,
) -> bytes:
    """An episode as an animated GIF that loops forever: one frame per lattice state.

    All frames share one view (covering every frame) and one title band height, so they align.
    Module colours come from ``PALETTE`` by id. Each frame lasts ``1000 / fps`` ms rounded to 10 ms (GIF
    stores hundredths of a second, so ``fps`` may not exceed 100). Identical consecutive states stay
    separate frames (pixel (0, 0) alternates between two near-identical colours).

    Raises ValueError for an empty ``frames``, a bad frame (see ``ascii_art``), ``titles`` of the
    wrong length, ``fps`` outside (0, 100], ``cell_px`` outside [2, 512].
    """
    ter = _cells(terrain, "terrain")
    seq = _frames(frames, ter)
    names = _titles(titles, len(seq))
    fps = _check_fps(fps)
    cell_px = _int_in(cell_px, "cell_px", 2, _MAX_CELL_PX)
    view = _auto_bounds(seq, ter)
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


# ---------------------------------------------------------------------------------------------
# HTML


def _json_for_script(obj: Any) -> str:
    """JSON that is safe inside a <script> element (no '</script>', no '<!--')."""
    text = json.dumps(obj, separators=(",", ":"), ensure_ascii=True, allow_nan=False)
    return text.replace("<", "\\u003c").replace(">", "\\u003e").replace("&", "\\u0026")


_HTML = """<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>{page_title}</title>
<style>
body {{ font-family: system-ui, sans-serif; margin: 1em; color: #141414; }}
#srmr-title {{ min-height: 1.4em; margin: 0 0 .4em 0; font-size: 1.05em; white-space: pre-wrap; }}
#srmr-lattice {{ max-width: 100%; height: auto; border: 1px solid #ccc; display: block; }}
#srmr-lattice text {{ font-size: .45px; text-anchor: middle; dominant-baseline: central;
  fill: #111; pointer-events: none; }}
#srmr-lattice.noids text {{ display: none; }}
.srmr-controls {{ display: flex; gap: .8em; align-items: center; margin-top: .5em; }}
#srmr-slider {{ flex: 1; max-width: 40em; }}
</style>
</head>
<body>
<div id="srmr-title"></div>
<svg id="srmr-lattice" class="noids" viewBox="0 0 {w} {h}" width="{w_px}" height="{h_px}" role="img"
 aria-label="lattice animation">
<defs>
<pattern id="srmr-grid" width="1" height="1" patternUnits="userSpaceOnUse">
<path d="M 1 0 L 0 0 0 1" fill="none" stroke="{grid}" stroke-width="0.04"/>
</pattern>
<pattern id="srmr-hatch" width="0.25" height="0.25" patternUnits="userSpaceOnUse"
 patternTransform="rotate(45)">
<rect width="0.25" height="0.25" fill="{terrain}"/>
<line x1="0" y1="0" x2="0" y2="0.25" stroke="{hatch}" stroke-width="0.08"/>
</pattern>
</defs>
<rect x="0" y="0" width="{w}" height="{h}" fill="{sky}"/>
<rect x="0" y="0" width="{w}" height="{sky_h}" fill="url(#srmr-grid)"/>
{ground}
{terrain_cells}
{modules}
</svg>
<div class="srmr-controls">
<button id="srmr-play" type="button">Play</button>
<input id="srmr-slider" type="range" min="0" max="{last}" value="0" step="1" aria-label="frame">
<span id="srmr-label"></span>
<label><input id="srmr-ids" type="checkbox"> ids</label>
</div>
<script type="application/json" id="srmr-data">{data}</script>
<script>
(function () {{
  "use strict";
  var data = JSON.parse(document.getElementById("srmr-data").textContent);
  var xmin = data.bounds[0], ymax = data.bounds[3];
  var n = data.frames.length;
  var mods = [];
  for (var i = 0; i < data.n_modules; i++) mods.push(document.getElementById("srmr-m" + i));
  var svg = document.getElementById("srmr-lattice");
  var slider = document.getElementById("srmr-slider");
  var button = document.getElementById("srmr-play");
  var label = document.getElementById("srmr-label");
  var title = document.getElementById("srmr-title");
  var k = 0, timer = null;
  function show(j) {{
    k = j;
    var f = data.frames[j];
    for (var i = 0; i < mods.length; i++) {{
      if (i < f.length) {{
        mods[i].setAttribute("transform", "translate(" + (f[i][0] - xmin) + " " + (ymax - f[i][1]) + ")");
        mods[i].removeAttribute("visibility");
      }} else {{
        mods[i].setAttribute("visibility", "hidden");
      }}
    }}
    slider.value = String(j);
    label.textContent = "frame " + (j + 1) + " / " + n;
    title.textContent = data.titles ? data.titles[j] : "";
  }}
  function play() {{
    if (timer !== null || n < 2) return;
    timer = setInterval(function () {{ show((k + 1) % n); }}, 1000 / data.fps);
    button.textContent = "Pause";
  }}
  function pause() {{
    if (timer !== null) clearInterval(timer);
    timer = null;
    button.textContent = "Play";
  }}
  button.addEventListener("click", function () {{ if (timer === null) play(); else pause(); }});
  slider.addEventListener("input", function () {{ pause(); show(Number(slider.value)); }});
  document.getElementById("srmr-ids").addEventListener("change", function (e) {{
    svg.classList.toggle("noids", !e.target.checked);
  }});
  document.addEventListener("keydown", function (e) {{
    if (e.target && e.target.tagName === "INPUT" && e.target.type !== "checkbox") return;
    if (e.key === " ") {{ e.preventDefault(); if (timer === null) play(); else pause(); }}
    else if (e.key === "ArrowRight") {{ pause(); show(Math.min(k + 1, n - 1)); }}
    else if (e.key === "ArrowLeft") {{ pause(); show(Math.max(k - 1, 0)); }}
  }});
  show(0);
  play();
}})();
</script>
</body>
</html>
"""


def html_animation(
    frames: Sequence[ArrayLike],
    terrain: ArrayLike = (),
    *,
    titles: Sequence[str] | None = None,
    fps: float = 8.0,
) -> str:
    """An episode as one self-contained HTML page: inline SVG, the frames as embedded JSON, and a
    play/pause button, a frame slider and an ids toggle (keys: space, left, right).

    Needs no network and no other file, so it can be mailed or archived beside a run's results.
    The JSON (``<script id="srmr-data">``) holds ``frames`` (lists of ``[x, y]`` per module),
    ``terrain``, ``titles``, ``fps``, ``bounds`` and ``n_modules``.

    Raises ValueError for an empty ``frames``, a bad frame (see ``ascii_art``), ``titles`` of the
    wrong length, ``fps`` outside (0, 100].
    """
    ter = _cells(terrain, "terrain")
    seq = _frames(frames, ter)
    names = _titles(titles, len(seq))
    fps = _check_fps(fps)
    xmin, xmax, ymin, ymax = view = _auto_bounds(seq, ter)
    w, h = xmax - xmin + 1, ymax - ymin + 1
    cell_px = max(8, min(32, 720 // max(w, 1)))
    n_mod = max(f.shape[0] for f in seq)
    sky_h = ymax + 1 if ymin < 0 else h

    def sx(x: int) -> int:
        return x - xmin

    def sy(y: int) -> int:
        return ymax - y

    ground = ""
    if ymin < 0:
        ground = (
            f'<rect x="0" y="{sky_h}" width="{w}" height="{h - sky_h}" fill="{_hex(_GROUND)}"/>\n'
            f'<line x1="0" y1="{sky_h}" x2="{w}" y2="{sky_h}" stroke="{_hex(_GROUND_SURFACE)}" '
            'stroke-width="0.1"/>'
        )
    terrain_cells = "\n".join(
        f'<rect x="{sx(x)}" y="{sy(y)}" width="1" height="1" fill="url(#srmr-hatch)" '
        f'stroke="{_hex(_TERRAIN_OUTLINE)}" stroke-width="0.06"/>'
        for x, y in ter.tolist()
    )
    first = seq[0].tolist()
    mods = []
    for i in range(n_mod):
        if i < len(first):
            where = f'transform="translate({sx(first[i][0])} {sy(first[i][1])})"'
        else:
            where = 'visibility="hidden"'
        fill = _hex(PALETTE[i % len(PALETTE)])
        mods.append(
            f'<g id="srmr-m{i}" {where}><rect x="0.03" y="0.03" width="0.94" height="0.94" fill="{fill}" '
            f'stroke="{_hex(_OUTLINE)}" stroke-width="0.06"/><text x="0.5" y="0.5">{i}</text></g>'
        )
    data = {
        "frames": [f.tolist() for f in seq],
        "terrain": ter.tolist(),
        "titles": names,
        "fps": fps,
        "bounds": list(view),
        "n_modules": n_mod,
    }
    return _HTML.format(
        page_title=html.escape(f"srmr lattice, {len(seq)} frames"),
        w=w,
        h=h,
        w_px=w * cell_px,
        h_px=h * cell_px,
        sky_h=sky_h,
        grid=_hex(_GRID),
        terrain=_hex(_TERRAIN),
        hatch=_hex(_TERRAIN_HATCH),
        sky=_hex(_SKY),
        ground=ground,
        terrain_cells=terrain_cells,
        modules="\n".join(mods),
        last=len(seq) - 1,
        data=_json_for_script(data),
    )
