"""Initial shapes (docs/DESIGN.md §2): WxH rectangles and ASCII art."""

from __future__ import annotations

import re

import pytest

from world import Lattice, Shape, rectangle, shape_from_ascii, shape_from_spec

# ------------------------------------------------------------------------------------ rectangles


@pytest.mark.parametrize("w,h", [(5, 3), (3, 5), (5, 4), (4, 5), (1, 1), (1, 4), (6, 1)])
def test_rectangle_ids_row_by_row_from_the_bottom(w: int, h: int) -> None:
    s = rectangle(w, h)
    assert isinstance(s, Shape)
    assert s.n == w * h == len(s.cells)
    assert s.cells[0] == (0, 0)  # lower-left module at the origin
    for i, c in enumerate(s.cells):
        assert c == (i % w, i // w)
    assert s.terrain == ()


def test_rectangle_sizes_of_the_thesis() -> None:
    assert rectangle(5, 3).n == rectangle(3, 5).n == 15
    assert rectangle(5, 4).n == rectangle(4, 5).n == 20
    assert set(rectangle(5, 3).cells) == {(x, y) for x in range(5) for y in range(3)}
    assert max(y for _, y in rectangle(3, 5).cells) == 4


@pytest.mark.parametrize("w,h", [(0, 3), (3, 0), (-1, 2)])
def test_rectangle_rejects_empty_sides(w: int, h: int) -> None:
    with pytest.raises(ValueError):
        rectangle(w, h)


def test_shape_from_spec_rectangle() -> None:
    assert shape_from_spec("5x3").cells == rectangle(5, 3).cells
    assert shape_from_spec("4x5").cells == rectangle(4, 5).cells
    assert shape_from_spec(" 3x5 ").cells == rectangle(3, 5).cells


@pytest.mark.parametrize("spec", ["5by3", "x3", "", "5x", "hello"])
def test_shape_from_spec_bad(spec: str) -> None:
    with pytest.raises(ValueError):
        shape_from_spec(spec)


def test_rectangles_make_lattices() -> None:
    for w, h in [(5, 3), (3, 5), (5, 4), (4, 5)]:
        lat = Lattice(rectangle(w, h).cells)
        assert lat.n == w * h
        assert lat.positions.tolist() == [list(c) for c in rectangle(w, h).cells]


# ----------------------------------------------------------------------------------------- ASCII


def test_ascii_bottom_line_is_y0() -> None:
    s = shape_from_ascii("..#\n.##\n###")
    assert set(s.cells) == {(2, 2), (1, 1), (2, 1), (0, 0), (1, 0), (2, 0)}
    assert s.terrain == ()
    assert s.n == 6


def test_ascii_rectangle_equals_wxh() -> None:
    s = shape_from_ascii("#####\n#####\n#####")
    assert set(s.cells) == set(rectangle(5, 3).cells)


def test_ascii_terrain() -> None:
    s = shape_from_ascii("#X\n##\nX.")
    assert set(s.cells) == {(0, 2), (0, 1), (1, 1)}
    assert set(s.terrain) == {(1, 2), (0, 0)}
    assert not set(s.cells) & set(s.terrain)


def test_ascii_empty_bottom_rows_lift_the_shape() -> None:
    s = shape_from_ascii("#\n.\n.")
    assert s.cells == ((0, 2),)
    s = shape_from_ascii("##\nXX\n..")
    assert set(s.cells) == {(0, 2), (1, 2)}
    assert set(s.terrain) == {(0, 1), (1, 1)}


def test_ascii_leading_dots_shift_east() -> None:
    s = shape_from_ascii("..##")
    assert set(s.cells) == {(2, 0), (3, 0)}


def test_ascii_surrounding_blank_lines_and_trailing_newline() -> None:
    plain = shape_from_ascii("#.\n##")
    for text in ("#.\n##\n", "\n#.\n##\n\n", "#.\r\n##\r\n"):
        assert set(shape_from_ascii(text).cells) == set(plain.cells)


@pytest.mark.parametrize(
    "text,cells",
    [
        ("#\n###", {(0, 1), (0, 0), (1, 0), (2, 0)}),
        ("###\n#", {(0, 1), (1, 1), (2, 1), (0, 0)}),
        ("#\n##\n#\n###", {(0, 3), (0, 2), (1, 2), (0, 1), (0, 0), (1, 0), (2, 0)}),
        ("##.\n.##", {(0, 1), (1, 1), (1, 0), (2, 0)}),
        ("#..   \n###", {(0, 1), (0, 0), (1, 0), (2, 0)}),  # trailing blanks are padding
    ],
)
def test_ascii_ragged_lines(text: str, cells: set) -> None:
    assert set(shape_from_ascii(text).cells) == cells


@pytest.mark.parametrize(
    "text,line,col",
    [
        ("#.\n#?", 2, 2),
        ("a#\n##", 1, 1),
        ("##\n#o\n##", 2, 2),
        ("###\n#.#\n##*", 3, 3),
        ("# #", 1, 2),  # a blank inside a line is not '.'
        ("#x", 1, 2),  # terrain is an upper-case X
    ],
)
def test_ascii_bad_character_names_line_and_column(text: str, line: int, col: int) -> None:
    with pytest.raises(ValueError) as e:
        shape_from_ascii(text)
    msg = str(e.value)
    assert re.search(rf"\bline {line}\b", msg), msg
    assert re.search(rf"\bcolumn {col}\b", msg), msg


@pytest.mark.parametrize("text", ["#.#", "#\n.\n#", "#.\n.#", ".#\n#.", "#X#", "##.\n...\n.##"])
def test_ascii_disconnected_shape(text: str) -> None:
    with pytest.raises(ValueError, match="connected"):
        shape_from_ascii(text)


@pytest.mark.parametrize("text", ["", "\n", "\n\n  \n", "...", "..\n..", "X", "XX\n.."])
def test_ascii_empty_shape(text: str) -> None:
    with pytest.raises(ValueError):
        shape_from_ascii(text)


def test_ascii_name_in_errors() -> None:
    with pytest.raises(ValueError, match="myshape"):
        shape_from_ascii("#.#", name="myshape")


def test_shape_from_spec_ascii() -> None:
    s = shape_from_spec(".#\n##")
    assert set(s.cells) == {(1, 1), (0, 0), (1, 0)}
    s = shape_from_spec("##\nX.")
    assert set(s.cells) == {(0, 1), (1, 1)} and s.terrain == ((0, 0),)


def test_ascii_shape_makes_a_lattice() -> None:
    s = shape_from_ascii(".##\n.#.\nX#X")
    lat = Lattice(s.cells, s.terrain)
    assert lat.n == 4
    assert set(map(tuple, lat.positions.tolist())) == set(s.cells)
    assert set(lat.terrain) == set(s.terrain)


def test_error_line_numbers_count_leading_blank_lines():
    with pytest.raises(ValueError, match="line 3 column 2"):
        shape_from_ascii("\n#.\n#?")
