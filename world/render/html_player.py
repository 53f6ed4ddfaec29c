"""An episode as one self-contained HTML page (inline SVG, frames as JSON, controls) to mail or archive."""

from __future__ import annotations

import html
import json
from collections.abc import Sequence
from typing import Any

from numpy.typing import ArrayLike

from .checks import _auto_bounds, _cells, _check_fps, _frames, _titles
from .palette import (
    _GRID,
    _GROUND,
    _GROUND_SURFACE,
    _OUTLINE,
    _SKY,
    _TERRAIN,
    _TERRAIN_HATCH,
    _TERRAIN_OUTLINE,
    PALETTE,
    RGB,
)


def _hex(c: RGB) -> str:
    return "#{:02x}{:02x}{:02x}".format(*c)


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
