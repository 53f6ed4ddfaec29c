"""The colours every drawing shares, so that a module looks the same in a PNG, a GIF and the HTML player."""

from __future__ import annotations

RGB = tuple[int, int, int]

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
