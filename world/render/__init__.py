"""Pictures of the lattice: ASCII, PNG, animated GIF and a self-contained HTML player (docs/DESIGN.md §2).

Rendering is kept apart from the physics and is pure like the rest of
``world``: every function takes plain numpy arrays and returns a ``str``, ``bytes`` or an array; the caller
decides where to write them. No file I/O, no clocks, and equal inputs give equal bytes.

Conventions: a frame is an ``(N, 2)`` integer array of cells ``(x, y)``, module id = row index;
x grows East, y grows North, cells with ``y < 0`` are ground. ``bounds = (xmin, xmax, ymin, ymax)``
are inclusive cell ranges; a default view covers every module and terrain cell with one empty cell
around them and one row of ground.

One module per kind of drawing: ``ascii`` (text), ``image`` (PNG and RGB arrays of one state),
``animation`` (GIF of an episode), ``html_player`` (HTML page of an episode); ``palette`` holds the
colours they share and ``checks`` the argument checks and the default view.
"""

from .animation import gif_bytes
from .ascii import ascii_art
from .html_player import html_animation
from .image import png_bytes, rgb_array
from .palette import PALETTE

__all__ = ["PALETTE", "ascii_art", "gif_bytes", "html_animation", "png_bytes", "rgb_array"]
