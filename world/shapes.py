"""Initial robot shapes: ``WxH`` rectangles and ASCII art (docs/DESIGN.md §2)."""

from __future__ import annotations

import re
from dataclasses import dataclass

__all__ = ["Shape", "rectangle", "shape_from_ascii", "shape_from_spec", "check_connected"]

Cell = tuple[int, int]
_RECT = re.compile(r"^(\d+)x(\d+)$")


@dataclass(frozen=True)
class Shape:
    """An initial configuration; module id = index into ``cells``."""

    cells: tuple[Cell, ...]
    terrain: tuple[Cell, ...] = ()
    name: str = ""

    @property
    def n(self) -> int:
        return len(self.cells)


def rectangle(width: int, height: int) -> Shape:
    """A W-wide, H-tall block with its lower-left module at (0, 0), ids row by row from the bottom."""
    if width < 1 or height < 1:
        raise ValueError(f"rectangle {width}x{height}: both sides must be at least 1")
    cells = tuple((x, y) for y in range(height) for x in range(width))
    return Shape(cells, (), f"{width}x{height}")


def shape_from_ascii(text: str, name: str = "<ascii>") -> Shape:
    """Parse ``#`` module, ``.`` empty, ``X`` terrain; the bottom line is y = 0."""
    numbered = list(enumerate(text.splitlines(), start=1))
    while numbered and not numbered[-1][1].strip():
        numbered.pop()
    while numbered and not numbered[0][1].strip():
        numbered.pop(0)
    if not numbered:
        raise ValueError(f"{name}: shape has no lines")
    cells: list[Cell] = []
    terrain: list[Cell] = []
    for row, (lineno, line) in enumerate(reversed(numbered)):
        for x, ch in enumerate(line.rstrip()):
            if ch == "#":
                cells.append((x, row))
            elif ch == "X":
                terrain.append((x, row))
            elif ch != ".":
                raise ValueError(
                    f"{name}: line {lineno} column {x + 1} has {ch!r}; use '#' (module), '.' (empty) or 'X' (terrain)"
                )
    if not cells:
        raise ValueError(f"{name}: shape has no modules ('#')")
    shape = Shape(tuple(cells), tuple(terrain), name)
    check_connected(shape.cells, name)
    return shape


def shape_from_spec(spec: str) -> Shape:
    """``WxH`` names a rectangle; anything else must be ASCII-art text."""
    m = _RECT.match(spec.strip())
    if m:
        return rectangle(int(m.group(1)), int(m.group(2)))
    if "#" in spec:
        return shape_from_ascii(spec)
    raise ValueError(f"shape {spec!r}: use WxH (e.g. 5x3) or ASCII art with '#', '.', 'X'")


def check_connected(cells: tuple[Cell, ...] | list[Cell], name: str = "shape") -> None:
    """Raise ValueError unless the modules form one 4-connected (face-adjacent) group."""
    occupied = set(cells)
    if len(occupied) != len(cells):
        raise ValueError(f"{name}: two modules share a cell")
    start = cells[0]
    seen = {start}
    frontier = [start]
    while frontier:
        x, y = frontier.pop()
        for nb in ((x + 1, y), (x - 1, y), (x, y + 1), (x, y - 1)):
            if nb in occupied and nb not in seen:
                seen.add(nb)
                frontier.append(nb)
    if len(seen) != len(occupied):
        lost = sorted(occupied - seen)[0]
        raise ValueError(
            f"{name}: shape is not 4-connected: module at {lost} cannot reach module at {start} by face steps"
        )
