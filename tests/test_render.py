"""Tests for world.render: exact ASCII, decodable images of the right size and colours, a GIF with
one frame per state, and an HTML player that needs no network and embeds every frame."""

from __future__ import annotations

import io
import json
import pathlib
import re
import shutil
import subprocess
from collections.abc import Callable
from typing import Any

import matplotlib
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from PIL import Image, ImageSequence

from world.render import PALETTE, ascii_art, gif_bytes, html_animation, png_bytes

BLOCK_3X2 = np.array([[0, 0], [1, 0], [2, 0], [0, 1], [1, 1], [2, 1]])  # ids row by row from the bottom
TERRAIN = [(3, 0)]
EP_TERRAIN = [(-2, 0)]  # west of the drifting block in episode()


def parse_shape_ascii(text: str) -> tuple[list[tuple[int, int]], list[tuple[int, int]]]:
    """docs/DESIGN.md §2's shape format, read independently here: '#' module, 'X' terrain, bottom line y = 0."""
    lines = text.splitlines()
    cells, terrain = [], []
    for y, line in enumerate(reversed(lines)):
        for x, ch in enumerate(line):
            if ch == "#":
                cells.append((x, y))
            elif ch == "X":
                terrain.append((x, y))
            else:
                assert ch == ".", f"unexpected {ch!r}"
    return cells, terrain


def decode(png: bytes) -> Image.Image:
    img = Image.open(io.BytesIO(png))
    assert img.format == "PNG"
    return img.convert("RGB")


def n_frames(img: Image.Image) -> int:
    return sum(1 for _ in ImageSequence.Iterator(img))


def centre(bounds: tuple[int, int, int, int], cell_px: int, x: int, y: int, band: int = 0) -> tuple[int, int]:
    xmin, _, _, ymax = bounds
    return (x - xmin) * cell_px + cell_px // 2, band + (ymax - y) * cell_px + cell_px // 2


# ------------------------------------------------------------------------------------------ ASCII


def test_ascii_block_with_terrain_exact() -> None:
    assert ascii_art(BLOCK_3X2, TERRAIN) == ".###..\n.###X.\n======"


def test_ascii_ids_and_pad() -> None:
    assert ascii_art(BLOCK_3X2, TERRAIN, ids=True) == ".345..\n.012X.\n======"
    assert ascii_art(BLOCK_3X2, TERRAIN, ids=True, pad=0) == "345.\n012X\n===="
    row = np.array([[x, 0] for x in range(12)])
    assert ascii_art(row, ids=True, pad=0, ground=False) == "012345678901"


def test_ascii_no_ground_is_shape_format() -> None:
    text = ascii_art(BLOCK_3X2, TERRAIN, pad=0, ground=False)
    assert text == "###.\n###X"
    cells, terrain = parse_shape_ascii(text)
    assert cells == [tuple(p) for p in BLOCK_3X2.tolist()]  # ids come back row by row from the bottom
    assert terrain == TERRAIN


def test_ascii_rows_reach_highest_cell_and_y0() -> None:
    # a module floating at y = 2 over an empty row, terrain west of it: rows y = 2, 1, 0
    assert ascii_art([[1, 2]], [(-1, 0)], pad=0) == "..#\n...\nX..\n==="


@settings(max_examples=60, deadline=None)
@given(st.sets(st.tuples(st.integers(-6, 6), st.integers(0, 5)), min_size=1, max_size=25), st.data())
def test_ascii_round_trips_through_shape_format(cells: set[tuple[int, int]], data: st.DataObject) -> None:
    ordered = sorted(cells, key=lambda c: (c[1], c[0]))
    n_ter = data.draw(st.integers(0, len(ordered) - 1))
    terrain, modules = ordered[:n_ter], ordered[n_ter:]
    text = ascii_art(np.array(modules).reshape(-1, 2), terrain, pad=0, ground=False)
    got_cells, got_terrain = parse_shape_ascii(text)
    x0 = min(c[0] for c in ordered)
    assert got_cells == [(x - x0, y) for x, y in modules]
    assert sorted(got_terrain) == sorted((x - x0, y) for x, y in terrain)


@pytest.mark.parametrize(
    ("positions", "terrain", "match"),
    [
        (np.array([1, 2, 3]), (), r"shape \(N, 2\)"),
        (np.zeros((3, 3), dtype=int), (), r"shape \(N, 2\)"),
        (np.array([[0.5, 0.0]]), (), "integer"),
        (np.array([[np.inf, 0.0]]), (), "finite"),
        (np.array([[True, False]]), (), "integer"),
        (np.zeros((3, 0), dtype=int), (), r"shape \(N, 2\)"),
        ([[0, 0], [1]], (), r"\(N, 2\)"),
        (np.array([[0, -1]]), (), "in the ground"),
        (np.array([[0, 0], [0, 0]]), (), "share cell"),
        (np.array([[0, 0]]), [(0, 0)], "terrain"),
        (np.array([[0, 0]]), [(5, -2)], "in the ground"),
        (np.array([[0, 0]]), [(1, 2, 3)], r"terrain must have shape \(N, 2\)"),
    ],
)
def test_bad_cells_raise_value_error(positions: Any, terrain: Any, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        ascii_art(positions, terrain)
    with pytest.raises(ValueError, match=match):
        png_bytes(positions, terrain)
    with pytest.raises(ValueError, match=match):
        gif_bytes([positions], terrain)
    with pytest.raises(ValueError, match=match):
        html_animation([positions], terrain)


def test_ascii_bad_pad() -> None:
    with pytest.raises(ValueError, match="pad"):
        ascii_art(BLOCK_3X2, pad=-1)


def test_integral_floats_and_empty_inputs_accepted() -> None:
    assert ascii_art(BLOCK_3X2.astype(float), TERRAIN) == ascii_art(BLOCK_3X2, TERRAIN)
    assert ascii_art(np.zeros((0, 2), dtype=int), [(0, 1)], pad=0) == "X\n.\n="
    assert ascii_art([], pad=0, ground=False) == "."


# ------------------------------------------------------------------------------------------ PNG


def test_png_size_for_bounds_and_cell_px() -> None:
    img = decode(png_bytes(BLOCK_3X2, TERRAIN, bounds=(-2, 5, -1, 3), cell_px=10))
    assert img.size == (8 * 10, 5 * 10)
    # default view: x -1..4 (modules, terrain, one free column each side), y -1..2 (ground, one free row);
    # default cells: as large as makes a figure 480 px wide (80 px for 6 cells), 24 px at least
    assert decode(png_bytes(BLOCK_3X2, TERRAIN)).size == (6 * 80, 4 * 80)
    assert decode(png_bytes(BLOCK_3X2, TERRAIN, bounds=(-40, 40, -1, 2))).size == (81 * 24, 4 * 24)


def test_png_pixels_show_modules_terrain_ground() -> None:
    bounds, c = (-2, 5, -1, 3), 10
    img = decode(png_bytes(BLOCK_3X2, TERRAIN, bounds=bounds, cell_px=c))
    empty = img.getpixel(centre(bounds, c, 4, 2))
    m0 = img.getpixel(centre(bounds, c, 0, 0))
    m1 = img.getpixel(centre(bounds, c, 1, 0))
    ter = img.getpixel(centre(bounds, c, 3, 0))
    ground = img.getpixel(centre(bounds, c, 0, -1))
    assert m0 != empty
    assert m0 == PALETTE[0] and m1 == PALETTE[1]  # coloured by id
    assert len({empty, m0, ter, ground}) == 4
    assert img.getpixel(centre(bounds, c, -2, 3)) == empty  # far corner is open lattice


def test_png_title_adds_a_band_on_top() -> None:
    bounds, c = (-1, 4, -1, 2), 20
    plain = decode(png_bytes(BLOCK_3X2, bounds=bounds, cell_px=c))
    titled = decode(png_bytes(BLOCK_3X2, bounds=bounds, cell_px=c, title="episode 7: reward 1.25"))
    assert titled.width == plain.width and titled.height > plain.height
    band = titled.height - plain.height
    assert titled.crop((0, band, titled.width, titled.height)).tobytes() == plain.tobytes()
    top = np.asarray(titled.crop((0, 0, titled.width, band))).reshape(-1, 3)
    assert len(np.unique(top, axis=0)) > 1  # some text was drawn


def test_png_colors_follow_colormap() -> None:
    bounds, c = (-1, 3, -1, 2), 12
    values = np.array([0.0, 1.0, 2.0, 3.0, 4.0, 5.0])
    img = decode(png_bytes(BLOCK_3X2, bounds=bounds, cell_px=c, colors=values))
    cmap = matplotlib.colormaps["viridis"]
    lo = tuple(round(v * 255) for v in cmap(0.0)[:3])
    hi = tuple(round(v * 255) for v in cmap(1.0)[:3])
    assert img.getpixel(centre(bounds, c, 0, 0)) == lo  # module 0 holds the minimum
    assert img.getpixel(centre(bounds, c, 2, 1)) == hi  # module 5 holds the maximum
    fixed = decode(png_bytes(BLOCK_3X2, bounds=bounds, cell_px=c, colors=values, vlim=(0.0, 10.0)))
    assert fixed.getpixel(centre(bounds, c, 2, 1)) != hi  # 5 of 0..10 is mid-scale


def test_png_is_deterministic_and_clips_to_bounds() -> None:
    a = png_bytes(BLOCK_3X2, TERRAIN, title="t")
    assert a == png_bytes(BLOCK_3X2, TERRAIN, title="t")
    bounds = (-1, 4, -1, 2)
    far = np.vstack([BLOCK_3X2, [[40, 0]]])  # the last module lies outside the view
    assert (
        decode(png_bytes(far, TERRAIN, bounds=bounds)).tobytes()
        == decode(png_bytes(BLOCK_3X2, TERRAIN, bounds=bounds)).tobytes()
    )


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"cell_px": 1}, "cell_px"),
        ({"bounds": (3, 0, 0, 2)}, "empty"),
        ({"bounds": (0, 1, 2)}, "four ints"),
        ({"bounds": (0, 1.5, 0, 2)}, "four ints"),
        ({"bounds": (0, 100_000, 0, 100_000)}, "pixels"),
        ({"colors": np.arange(5.0)}, r"shape \(6,\)"),
        ({"colors": np.array([0, 1, 2, np.nan, 4, 5])}, "finite"),
        ({"colors": np.arange(6.0), "cmap": "no-such-map"}, "colormap"),
        ({"colors": np.arange(6.0), "vlim": (1.0, 1.0)}, "vlim"),
    ],
)
def test_png_bad_arguments(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        png_bytes(BLOCK_3X2, **kwargs)


# ------------------------------------------------------------------------------------------ GIF


def episode() -> list[np.ndarray]:
    """The block drifts east, rests one step (two identical states), then one module climbs."""
    frames = [BLOCK_3X2 + [k, 0] for k in range(4)]
    frames.append(frames[-1].copy())
    last = frames[-1].copy()
    last[5] = [last[5][0] + 1, 2]
    frames.append(last)
    return frames


def test_gif_has_one_frame_per_state_of_equal_size() -> None:
    frames = episode()
    gif = Image.open(io.BytesIO(gif_bytes(frames, EP_TERRAIN, fps=10)))
    assert gif.format == "GIF"
    assert n_frames(gif) == len(frames)  # the two identical states were not merged
    sizes = {f.size for f in ImageSequence.Iterator(gif)}
    # one view for all frames: x -3..7 (terrain at -2, block reaches x = 6), y -1..3 (climber at y = 2),
    # of cells large enough for a 480 px wide figure: 44 px
    assert sizes == {(11 * 44, 5 * 44)}
    assert gif.info["loop"] == 0
    assert gif.info["duration"] == 100


def test_gif_frames_show_the_motion() -> None:
    frames, c = episode(), 16
    bounds = (-3, 7, -1, 3)
    gif = Image.open(io.BytesIO(gif_bytes(frames, EP_TERRAIN, cell_px=c)))
    for k, frame in enumerate(ImageSequence.Iterator(gif)):
        rgb = frame.convert("RGB")
        x0, y0 = frames[k][0]
        assert rgb.getpixel(centre(bounds, c, x0, y0)) == PALETTE[0], k
        assert rgb.getpixel(centre(bounds, c, 7, 3)) == (255, 255, 255), k


def test_gif_titles_keep_frames_aligned() -> None:
    frames = episode()
    titles = [f"t = {k}" for k in range(len(frames) - 1)] + ["last step, with a title long enough to wrap"]
    untitled = Image.open(io.BytesIO(gif_bytes(frames, EP_TERRAIN)))
    gif = Image.open(io.BytesIO(gif_bytes(frames, EP_TERRAIN, titles=titles)))
    assert n_frames(gif) == len(frames)
    sizes = {f.size for f in ImageSequence.Iterator(gif)}
    assert len(sizes) == 1
    (size,) = sizes
    assert size[0] == untitled.width and size[1] > untitled.height


@pytest.mark.parametrize(
    ("args", "kwargs", "exc", "match"),
    [
        (([],), {}, ValueError, "empty"),
        ((BLOCK_3X2,), {}, ValueError, "sequence of"),
        (([BLOCK_3X2, BLOCK_3X2],), {"titles": ["only one"]}, ValueError, "1 entries for 2 frames"),
        (([BLOCK_3X2],), {"titles": "t"}, TypeError, "sequence of strings"),
        (([BLOCK_3X2],), {"fps": 0}, ValueError, "fps"),
        (([BLOCK_3X2],), {"fps": 1000}, ValueError, "fps"),
        (([BLOCK_3X2],), {"fps": float("nan")}, ValueError, "fps"),
    ],
)
@pytest.mark.parametrize("fn", [gif_bytes, html_animation])
def test_animation_bad_arguments(
    fn: Callable[..., object], args: tuple, kwargs: dict, exc: type, match: str
) -> None:
    with pytest.raises(exc, match=match):
        fn(*args, **kwargs)


def test_gif_bad_cell_px() -> None:
    with pytest.raises(ValueError, match="cell_px"):
        gif_bytes([BLOCK_3X2], cell_px=0)


# ------------------------------------------------------------------------------------------ HTML


def embedded(page: str) -> dict:
    m = re.search(r'<script type="application/json" id="srmr-data">(.*?)</script>', page, re.DOTALL)
    assert m, "no embedded data"
    return json.loads(m.group(1))


def test_html_is_self_contained_and_embeds_every_frame() -> None:
    frames = episode()
    titles = [f"t = {k} </script><b>&" for k in range(len(frames))]
    page = html_animation(frames, EP_TERRAIN, titles=titles, fps=4)
    assert not re.search(r"https?://", page, re.IGNORECASE)
    assert not re.search(r"<link|\bsrc\s*=|@import|url\((?!#)", page, re.IGNORECASE)  # nothing fetched
    assert page.count("</script>") == 2  # titles cannot close the script element
    data = embedded(page)
    assert data["frames"] == [f.tolist() for f in frames]
    assert data["titles"] == titles
    assert data["terrain"] == [list(t) for t in EP_TERRAIN]
    assert data["fps"] == 4.0
    assert data["bounds"] == [-3, 7, -1, 3]
    assert 'id="srmr-play"' in page
    assert re.search(r'<input id="srmr-slider" type="range" min="0" max="5"', page)
    assert page.count('<g id="srmr-m') == len(BLOCK_3X2)


_DOM_STUB = """
const els = {};
function el(id) {
  if (!els[id]) els[id] = {
    id, attrs: {}, listeners: {}, textContent: "", value: "",
    setAttribute(k, v) { this.attrs[k] = String(v); },
    removeAttribute(k) { delete this.attrs[k]; },
    addEventListener(t, f) { this.listeners[t] = f; },
    classList: { toggle() {} },
  };
  return els[id];
}
el("srmr-data").textContent = DATA_TEXT;
globalThis.document = { getElementById: el, addEventListener() {} };
let tick = null;
globalThis.setInterval = (f, ms) => { tick = f; return 1; };
globalThis.clearInterval = () => { tick = null; };
"""

_DOM_CHECK = """
const out = {};
out.start = els["srmr-m0"].attrs.transform;
out.playing = els["srmr-play"].textContent;
tick(); tick();
out.after_two_ticks = els["srmr-m0"].attrs.transform;
els["srmr-slider"].value = "5";
els["srmr-slider"].listeners.input();
out.slider5 = els["srmr-m5"].attrs.transform;
out.paused = els["srmr-play"].textContent;
out.label = els["srmr-label"].textContent;
out.title = els["srmr-title"].textContent;
console.log(JSON.stringify(out));
"""


@pytest.mark.procs
@pytest.mark.skipif(shutil.which("node") is None, reason="needs node to run the page's script")
def test_html_player_script_moves_modules(tmp_path: pathlib.Path) -> None:
    frames = episode()
    titles = [f"t = {k}" for k in range(len(frames))]
    page = html_animation(frames, EP_TERRAIN, titles=titles)
    data_text = re.search(r'id="srmr-data">(.*?)</script>', page, re.DOTALL).group(1)  # type: ignore[union-attr]
    script = re.search(r"<script>\n(.*?)</script>", page, re.DOTALL).group(1)  # type: ignore[union-attr]
    harness = tmp_path / "player.js"
    harness.write_text(f"const DATA_TEXT = {json.dumps(data_text)};\n{_DOM_STUB}\n{script}\n{_DOM_CHECK}")
    run = subprocess.run(["node", str(harness)], capture_output=True, text=True, timeout=60, check=True)
    out = json.loads(run.stdout)
    xmin, ymax = -3, 3

    def where(k: int, i: int) -> str:
        x, y = frames[k][i]
        return f"translate({x - xmin} {ymax - y})"

    assert out["start"] == where(0, 0)
    assert out["playing"] == "Pause"
    assert out["after_two_ticks"] == where(2, 0)
    assert out["slider5"] == where(5, 5)  # the climber, at y = 2
    assert out["paused"] == "Play"
    assert out["label"] == "frame 6 / 6"
    assert out["title"] == "t = 5"
