"""The lattice as text: for logs, tests, the ``ansi`` render mode and the shape files (docs/DESIGN.md §2)."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from .checks import _cells, _check_world, _int_in

_MAX_CHARS = 10_000_000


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
