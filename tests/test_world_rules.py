"""World rules of docs/DESIGN.md §2 on hand-drawn cases.

Pictures: ``#`` module, ``m`` the module under test (a module too), ``X`` terrain, ``.`` empty.
The bottom line of a picture is y = 0; an optional last line of ``=`` draws the ground (y < 0) and is
only decoration. Leading indentation is ignored. Module ids go row by row from the bottom.
Expected legal sets were worked out by hand from docs/DESIGN.md §2, not from the code.
"""

from __future__ import annotations

from collections import deque

import numpy as np
import pytest

from world import (
    ACTIONS,
    Lattice,
    global_reward,
    is_stuck,
    local_rewards,
    reference_action,
    rollout,
    shape_from_ascii,
)

DIR = {
    "NOP": (0, 0), "N": (0, 1), "NE": (1, 1), "E": (1, 0), "SE": (1, -1),
    "S": (0, -1), "SW": (-1, -1), "W": (-1, 0), "NW": (-1, 1),
}
A = {name: k for k, name in enumerate(ACTIONS)}
DIAGONALS = ("NE", "SE", "SW", "NW")


# ----------------------------------------------------------------------------------------- helpers


def picture(text: str) -> tuple[list[tuple[int, int]], list[tuple[int, int]], int | None]:
    """Cells, terrain and the mover's id from a picture (see the module docstring)."""
    lines = [ln.strip() for ln in text.strip("\n").splitlines()]
    lines = [ln for ln in lines if ln]
    if lines and set(lines[-1]) == {"="}:
        lines.pop()
    cells: list[tuple[int, int]] = []
    terrain: list[tuple[int, int]] = []
    mover = None
    for y, line in enumerate(reversed(lines)):
        for x, ch in enumerate(line):
            if ch in "#m":
                if ch == "m":
                    assert mover is None, "two movers in the picture"
                    mover = len(cells)
                cells.append((x, y))
            elif ch == "X":
                terrain.append((x, y))
            else:
                assert ch == ".", f"bad picture character {ch!r}"
    return cells, terrain, mover


def world(text: str, **kw) -> tuple[Lattice, int]:
    cells, terrain, mover = picture(text)
    return Lattice(cells, terrain, **kw), mover


def legal(lat: Lattice, i: int) -> set[str]:
    mask = lat.legal_mask(i)
    assert mask.shape == (9,) and mask.dtype == np.bool_
    return {ACTIONS[a] for a in range(9) if mask[a]}


def connected(cells) -> bool:
    cells = [tuple(int(v) for v in c) for c in cells]
    occ = set(cells)
    seen = {cells[0]}
    todo = deque([cells[0]])
    while todo:
        x, y = todo.popleft()
        for nb in ((x + 1, y), (x - 1, y), (x, y + 1), (x, y - 1)):
            if nb in occ and nb not in seen:
                seen.add(nb)
                todo.append(nb)
    return len(seen) == len(occ)


def moore(cells, terrain, p) -> int:
    """Reference observation: bit k-1 set when the cell in direction k is solid."""
    solid = set(map(tuple, cells)) | set(map(tuple, terrain))
    o = 0
    for k in range(1, 9):
        dx, dy = DIR[ACTIONS[k]]
        c = (p[0] + dx, p[1] + dy)
        if c in solid or c[1] < 0:
            o |= 1 << (k - 1)
    return o


def test_picture_helper() -> None:
    cells, terrain, mover = picture(
        """
        ..#
        .X#
        m##
        ===
        """
    )
    assert cells == [(0, 0), (1, 0), (2, 0), (2, 1), (2, 2)]
    assert terrain == [(1, 1)]
    assert mover == 0


# ------------------------------------------------------------------------- each of the 8 directions

# (name, picture, the action under test, expected legal set of the mover)
DIRECTION_CASES = [
    # N
    ("N-legal-west-rail", "#.\n#m\n==", "N", {"NOP", "N"}),
    ("N-illegal-one-rail-module", "..\n#m\n==", "N", {"NOP", "NW"}),
    # NE
    ("NE-legal-pivot-h", "..\nm#\n==", "NE", {"NOP", "NE"}),
    ("NE-illegal-h-and-v-both-modules", "###\n#.#\nm##\n===", "NE", {"NOP", "NW"}),
    # E
    ("E-legal-rail-below", "m.\n##\n==", "E", {"NOP", "E", "SW"}),
    ("E-illegal-ground-is-no-rail", "#m.\n===", "E", {"NOP", "NW"}),
    # SE
    ("SE-legal-pivot-v", "m.\n#.\n==", "SE", {"NOP", "SE", "SW"}),
    ("SE-illegal-terrain-only-pivot", "#m.\n.X.\n===", "SE", {"NOP", "NW"}),
    # S
    ("S-legal-west-rail", "#m\n#.\n==", "S", {"NOP", "S", "NW"}),
    ("S-illegal-one-rail-module", "#m\n..\n==", "S", {"NOP", "SW", "NW"}),
    # SW
    ("SW-legal-pivot-v", ".m.\n.#.\n===", "SW", {"NOP", "SE", "SW"}),
    ("SW-illegal-swept-cell-is-terrain", "#m.\n.X.\n===", "SW", {"NOP", "NW"}),
    # W
    ("W-legal-rail-below", ".m\n##\n==", "W", {"NOP", "W", "SE"}),
    ("W-illegal-target-occupied", "#m\n##\n==", "W", {"NOP", "SE", "NW"}),
    # NW
    ("NW-legal-pivot-v", ".#\n.m\n==", "NW", {"NOP", "NE", "NW"}),
    ("NW-illegal-terrain-only-pivot", "...\nXm#\n===", "NW", {"NOP", "NE"}),
]


@pytest.mark.parametrize("name,pic,action,expected", DIRECTION_CASES, ids=[c[0] for c in DIRECTION_CASES])
def test_direction_cases(name: str, pic: str, action: str, expected: set[str]) -> None:
    lat, m = world(pic)
    assert legal(lat, m) == expected
    assert lat.is_legal(m, A[action]) == (action in expected)
    before = lat.positions.copy()
    moved = lat.step(m, A[action])
    assert moved == (action in expected)
    if moved:
        dx, dy = DIR[action]
        assert tuple(lat.positions[m]) == (before[m, 0] + dx, before[m, 1] + dy)
    else:
        assert np.array_equal(lat.positions, before)


def test_every_direction_has_a_legal_and_an_illegal_case() -> None:
    legal_dirs = {a for _, _, a, exp in DIRECTION_CASES if a in exp}
    illegal_dirs = {a for _, _, a, exp in DIRECTION_CASES if a not in exp}
    assert legal_dirs == illegal_dirs == set(ACTIONS[1:])


# ------------------------------------------------------------------------------ straight (sliding)


@pytest.mark.parametrize(
    "pic,action,expected",
    [
        ("#.\n#m\n==", "N", {"NOP", "N"}),  # rail on the W side
        (".#\nm#\n==", "N", {"NOP", "N"}),  # rail on the E side
        ("m.\n##\n==", "E", {"NOP", "E", "SW"}),  # rail below
        ("##\nm.\n==", "E", {"NOP", "E", "NW"}),  # rail above (sliding along a ceiling)
        ("#m\n#.\n==", "S", {"NOP", "S", "NW"}),  # rail on the W side
        ("m#\n.#\n==", "S", {"NOP", "S", "NE"}),  # rail on the E side
        (".m\n##\n==", "W", {"NOP", "W", "SE"}),  # rail below
        ("##\n.m\n==", "W", {"NOP", "W", "NE"}),  # rail above
    ],
)
def test_slide_with_a_rail_on_either_side(pic: str, action: str, expected: set[str]) -> None:
    lat, m = world(pic)
    assert legal(lat, m) == expected


def test_slide_single_rail_module_is_not_enough() -> None:
    # p+S holds a module but t+S is free: no E slide (SE around the corner instead).
    lat, m = world(
        """
        #m.
        ##.
        ===
        """
    )
    assert not lat.legal_mask(m)[A["E"]]
    assert lat.legal_mask(m)[A["SE"]]


def test_slide_half_rails_on_opposite_sides_are_not_a_rail() -> None:
    # Moving E from (1,1): p+S=(1,0) is a module and t+N=(2,2) is a module, but no single side has both.
    lat, m = world(
        """
        ###
        #.#
        #m.
        ##.
        ===
        """
    )
    assert legal(lat, m) == {"NOP", "N", "SE"}


def test_slide_target_occupied() -> None:
    lat, m = world(
        """
        .#.
        .m#
        ###
        ===
        """
    )
    # E rail below exists ((1,0),(2,0)) but the target (2,1) holds a module; N target (1,2) too.
    mask = lat.legal_mask(m)
    assert not mask[A["E"]] and not mask[A["N"]]


def test_slide_target_terrain_refused() -> None:
    lat, m = world(
        """
        mX
        ##
        ==
        """
    )
    assert not lat.legal_mask(m)[A["E"]]


def test_ground_is_never_a_rail() -> None:
    # A module on the ground with nothing above cannot slide E (or W) along the ground.
    lat, m = world("#m.\n===")
    assert not lat.legal_mask(m)[A["E"]]
    lat, m = world(".m#\n===")
    assert not lat.legal_mask(m)[A["W"]]
    # a whole row on the ground: the end modules cannot slide outwards
    lat, m = world("##m.\n====")
    assert not lat.legal_mask(m)[A["E"]]


def test_terrain_is_never_a_rail() -> None:
    on_terrain, m = world(
        """
        #m.
        XXX
        ===
        """
    )
    assert not on_terrain.legal_mask(m)[A["E"]]
    on_modules, m2 = world(
        """
        #m.
        ###
        ===
        """
    )
    assert on_modules.legal_mask(m2)[A["E"]]  # same geometry with module rails: legal
    beside_terrain, m3 = world(
        """
        .X
        mX
        #.
        ==
        """
    )
    assert not beside_terrain.legal_mask(m3)[A["N"]]  # terrain wall on the E side is no rail


# ------------------------------------------------------------------------ diagonal (convex corner)


def _high(cells):
    """Lift a configuration well clear of the ground."""
    return [(x + 5, y + 5) for x, y in cells]


@pytest.mark.parametrize("d", DIAGONALS)
def test_diagonal_pivot_h_with_swept_v_free(d: str) -> None:
    dx, dy = DIR[d]
    lat = Lattice(_high([(0, 0), (dx, 0)]))  # mover, pivot h = p + (dx, 0)
    assert lat.legal_mask(0)[A[d]]
    assert lat.step(0, A[d])
    assert tuple(lat.positions[0]) == (5 + dx, 5 + dy)


@pytest.mark.parametrize("d", DIAGONALS)
def test_diagonal_pivot_v_with_swept_h_free(d: str) -> None:
    dx, dy = DIR[d]
    lat = Lattice(_high([(0, 0), (0, dy)]))  # mover, pivot v = p + (0, dy)
    assert lat.legal_mask(0)[A[d]]
    assert lat.step(0, A[d])
    assert tuple(lat.positions[0]) == (5 + dx, 5 + dy)


def _ring_around(t):
    tx, ty = t
    return [(tx + ax, ty + ay) for ay in (-1, 0, 1) for ax in (-1, 0, 1) if (ax, ay) != (0, 0)]


@pytest.mark.parametrize("d", DIAGONALS)
def test_diagonal_with_both_h_and_v_modules_is_illegal(d: str) -> None:
    # The mover p is one corner of the full Moore ring around the free target t: h and v both
    # hold modules; without p the ring is still one path, so connectivity is not the reason.
    dx, dy = DIR[d]
    p = (5, 5)
    t = (5 + dx, 5 + dy)
    ring = _ring_around(t)
    cells = [p] + [c for c in ring if c != p]
    lat = Lattice(cells)
    assert not lat.legal_mask(0)[A[d]]
    assert not lat.step(0, A[d])
    # control: the same ring with v removed makes h the only pivot -> legal
    v = (5, 5 + dy)
    lat2 = Lattice([c for c in cells if c != v])
    assert lat2.legal_mask(0)[A[d]]


@pytest.mark.parametrize("d", DIAGONALS)
def test_diagonal_with_neither_h_nor_v_is_illegal(d: str) -> None:
    dx, dy = DIR[d]
    lat = Lattice(_high([(0, 0), (-dx, 0)]))  # the only neighbour is on the far side
    assert not lat.legal_mask(0)[A[d]]
    lat = Lattice(_high([(0, 0), (0, -dy)]))
    assert not lat.legal_mask(0)[A[d]]


@pytest.mark.parametrize("d", DIAGONALS)
@pytest.mark.parametrize("which", ["h", "v"])
def test_diagonal_terrain_is_never_a_pivot(d: str, which: str) -> None:
    dx, dy = DIR[d]
    p = (5, 5)
    pivot = (5 + dx, 5) if which == "h" else (5, 5 + dy)
    for cells in ([p], [p, (5 - dx, 5)]):
        lat = Lattice(cells, terrain=[pivot])
        assert not lat.legal_mask(0)[A[d]]
    # control: the same cell holding a module is a pivot
    assert Lattice([p, pivot]).legal_mask(0)[A[d]]


@pytest.mark.parametrize("d", ["SE", "SW"])
def test_diagonal_ground_is_never_a_pivot(d: str) -> None:
    # A module on the ground cannot roll down around the ground (its target is ground as well).
    lat, m = world("#m\n==") if d == "SE" else world("m#\n==")  # h free, v = ground
    assert not lat.legal_mask(m)[A[d]]
    lat, m = world("m#\n==") if d == "SE" else world("#m\n==")  # h a module, v = ground
    assert not lat.legal_mask(m)[A[d]]


def test_diagonal_swept_cell_must_be_free_not_just_module_free() -> None:
    # NE from (0,0) with pivot h=(1,0) but v=(0,1) is terrain: the module cannot sweep through it
    lat, m = world(
        """
        X.
        m#
        ==
        """
    )
    assert not lat.legal_mask(m)[A["NE"]]
    lat2, m2 = world("..\nm#\n==")
    assert lat2.legal_mask(m2)[A["NE"]]


def test_diagonal_target_occupied() -> None:
    lat, m = world(".#\nm#\n==")
    assert not lat.legal_mask(m)[A["NE"]]
    lat2, m2 = world(".X\nm#\n==")
    assert not lat2.legal_mask(m2)[A["NE"]]


# --------------------------------------------------------------------------------- connectivity


def test_cut_vertex_that_would_reconnect_at_target_is_refused() -> None:
    # Without the mover, the top group and the bottom pair are apart. Sliding E to (2,1) would touch
    # both again (rails on both sides), but the robot must stay connected at all times.
    pic = """
        ###.
        #m..
        .##.
        ====
        """
    lat, m = world(pic)
    assert legal(lat, m) == {"NOP"}
    before = lat.positions.copy()
    assert not lat.step(m, A["E"])
    assert np.array_equal(lat.positions, before)
    # control: one more module at (0,0) closes the loop, and the slide becomes legal
    closed, m2 = world(
        """
        ###.
        #m..
        ###.
        ====
        """
    )
    assert "E" in legal(closed, m2)


def test_cut_vertex_of_a_line_cannot_move() -> None:
    lat, m = world(
        """
        #..
        m..
        #..
        ===
        """
    )
    # geometrically NE (pivot v above) and SE (pivot v below) exist, but the mover holds the line together
    assert legal(lat, m) == {"NOP"}


def test_module_in_a_loop_may_move() -> None:
    # The mover's W and E neighbours are only joined through the top of the loop: split locally,
    # connected globally.
    lat, m = world(
        """
        ###
        #.#
        #m#
        ===
        """
    )
    assert legal(lat, m) == {"NOP", "N"}
    assert lat.step(m, A["N"])
    assert tuple(lat.positions[m]) == (1, 1)
    assert lat.is_connected() and connected(lat.positions)
    # control: open the loop at the top and the same module becomes a cut vertex
    opened, m2 = world(
        """
        #.#
        #.#
        #m#
        ===
        """
    )
    assert legal(opened, m2) == {"NOP"}


def test_leaf_of_a_big_loop_far_from_the_split() -> None:
    # a 5x5 hollow square: every ring module is locally split at its corners, globally fine
    cells = [(x, y) for y in range(5) for x in range(5) if x in (0, 4) or y in (0, 4)]
    lat = Lattice(cells)
    i = cells.index((2, 0))
    assert legal(lat, i) == {"NOP", "NE", "NW"}  # around the corners of (1,0) and (3,0), into the hole
    assert lat.step(i, A["NE"])
    assert connected(lat.positions)


ALL_PICTURES = [c[1] for c in DIRECTION_CASES] + [
    "###\n#.#\n#m#\n===",
    "###.\n#m..\n###.\n====",
    "..#\n..#\n###\nm..\n===",
    "#####\n#...#\n#.m.#\n#####",
]


@pytest.mark.parametrize("pic", ALL_PICTURES)
def test_every_legal_move_keeps_robot_connected(pic: str) -> None:
    lat, _ = world(pic)
    for i in range(lat.n):
        mask = lat.legal_mask(i)
        for a in range(1, 9):
            c = lat.copy()
            assert c.step(i, a) == bool(mask[a])
            if mask[a]:
                assert connected(c.positions)
                assert c.is_connected()


# ------------------------------------------------------------------------------ step behaviour


@pytest.mark.parametrize("pic", ALL_PICTURES)
def test_nop_always_legal_and_changes_nothing(pic: str) -> None:
    for kw in ({}, {"support": "1hop"}, {"support": "multihop"}, {"support": "1hop", "support_rule": "no-overhang"}):
        lat, _ = world(pic, **kw)
        before = lat.positions.copy()
        for i in range(lat.n):
            assert lat.legal_mask(i)[0]
            assert lat.is_legal(i, 0)
            assert lat.step(i, 0) is False
        assert np.array_equal(lat.positions, before)


def test_single_module_only_nop() -> None:
    for y in (0, 3):
        lat = Lattice([(0, y)])
        assert legal(lat, 0) == {"NOP"}
        for a in range(9):
            assert not lat.step(0, a)
        assert lat.positions.tolist() == [[0, y]]


@pytest.mark.parametrize("pic", ALL_PICTURES)
def test_step_moves_by_exactly_the_direction_or_not_at_all(pic: str) -> None:
    lat, _ = world(pic)
    for i in range(lat.n):
        mask = lat.legal_mask(i)
        for a in range(9):
            c = lat.copy()
            before = c.positions.copy()
            moved = c.step(i, a)
            assert isinstance(moved, bool)
            after = c.positions
            others = [j for j in range(c.n) if j != i]
            assert np.array_equal(after[others], before[others])
            if moved:
                dx, dy = DIR[ACTIONS[a]]
                assert tuple(after[i]) == (before[i, 0] + dx, before[i, 1] + dy)
            else:
                assert np.array_equal(after, before)
            # legal_mask(i)[a] == (step on a copy moves), for every a but NOP (which never moves)
            if a:
                assert moved == bool(mask[a])


def test_illegal_step_returns_false_and_leaves_positions() -> None:
    lat, m = world("#m.\n===")
    before = lat.positions.copy()
    for a in ("N", "NE", "E", "SE", "S", "SW", "W"):
        assert lat.step(m, A[a]) is False
    assert np.array_equal(lat.positions, before)
    assert lat.step(m, A["NW"]) is True
    assert tuple(lat.positions[m]) == (0, 1)


def test_observation_after_a_move_sees_the_new_lattice() -> None:
    lat, m = world("m.\n##\n==")
    cells, terrain, _ = picture("m.\n##\n==")
    assert lat.step(m, A["E"])
    for i in range(lat.n):
        assert lat.observe(i) == moore(lat.positions.tolist(), terrain, lat.positions[i])
    assert lat.copy().legal_mask(0).tolist() == lat.legal_mask(0).tolist()


def test_positions_are_read_only() -> None:
    lat, _ = world("##\n==")
    with pytest.raises(ValueError):
        lat.positions[0, 0] = 7
    assert lat.positions.shape == (2, 2)


def test_out_of_range_module_or_action() -> None:
    lat, _ = world("##\n==")
    with pytest.raises(IndexError):
        lat.legal_mask(2)
    with pytest.raises(IndexError):
        lat.observe(-1)
    with pytest.raises(ValueError):
        lat.step(0, 9)


def test_lattice_rejects_bad_configurations() -> None:
    with pytest.raises(ValueError):
        Lattice([])
    with pytest.raises(ValueError):
        Lattice([(0, -1)])
    with pytest.raises(ValueError):
        Lattice([(0, 0), (0, 0)])
    with pytest.raises(ValueError):
        Lattice([(0, 0), (2, 0)])  # not 4-connected
    with pytest.raises(ValueError):
        Lattice([(0, 0), (1, 1)])  # diagonal contact is not connection
    with pytest.raises(ValueError):
        Lattice([(0, 0)], terrain=[(0, 0)])
    with pytest.raises(ValueError):
        Lattice([(0, 0)], support="2hop")
    with pytest.raises(ValueError):
        Lattice([(0, 0)], support="1hop", support_rule="gravity")


# ---------------------------------------------------------------------------- long walks (regrid)

MIRROR = [0, 1, 8, 7, 6, 5, 4, 3, 2]  # action under x -> -x


def _mirror_obs(o: int) -> int:
    out = o & 256
    for k in range(1, 9):
        if o >> (k - 1) & 1:
            out |= 1 << (MIRROR[k] - 1)
    return out


@pytest.mark.parametrize("westward", [False, True])
def test_long_walk_beyond_the_initial_grid(westward: bool) -> None:
    """The reference gait walks far past the initial grid margin; the lattice stays consistent."""
    cells = [(x, y) for y in range(2) for x in range(2)]  # a 2x2 block tumbles along steadily
    lat = Lattice(cells)

    def east(i, o, mask):
        return reference_action(o, mask)

    def west(i, o, mask):
        return MIRROR[reference_action(_mirror_obs(o), mask[MIRROR])]

    r = rollout(lat, west if westward else east, 120, np.random.default_rng(1))
    disp = r.reward
    assert (disp < -30) if westward else (disp > 30)  # the initial grid has a margin of 16 cells
    assert connected(lat.positions)
    pos = lat.positions.tolist()
    assert len(set(map(tuple, pos))) == len(pos)
    fresh = lat.copy()
    for i in range(lat.n):
        assert lat.observe(i) == moore(pos, [], pos[i])
        assert lat.legal_mask(i).tolist() == fresh.legal_mask(i).tolist()
    for f0, f1 in zip(r.frames, r.frames[1:]):
        assert connected(f1)


# ---------------------------------------------------------------------------------- observation


@pytest.mark.parametrize("k", range(1, 9))
def test_observation_bit_for_terrain_in_direction_k(k: int) -> None:
    dx, dy = DIR[ACTIONS[k]]
    lat = Lattice([(5, 5)], terrain=[(5 + dx, 5 + dy)])
    assert lat.observe(0) == 1 << (k - 1)


@pytest.mark.parametrize("k", [1, 3, 5, 7])
def test_observation_bit_for_module_in_face_direction_k(k: int) -> None:
    dx, dy = DIR[ACTIONS[k]]
    lat = Lattice([(5, 5), (5 + dx, 5 + dy)])
    assert lat.observe(0) == 1 << (k - 1)
    back = {1: 5, 3: 7, 5: 1, 7: 3}[k]
    assert lat.observe(1) == 1 << (back - 1)


@pytest.mark.parametrize("k", [2, 4, 6, 8])
def test_observation_bit_for_module_in_diagonal_direction_k(k: int) -> None:
    dx, dy = DIR[ACTIONS[k]]
    lat = Lattice([(5, 5), (5 + dx, 5), (5 + dx, 5 + dy)])
    assert lat.observe(0) == (1 << (k - 1)) | (1 << 2 if dx > 0 else 1 << 6)


def test_observation_ground_is_solid() -> None:
    lat = Lattice([(0, 0)])
    assert lat.observe(0) == (1 << 3) | (1 << 4) | (1 << 5)  # SE, S, SW
    lat = Lattice([(0, 1)])
    assert lat.observe(0) == 0


def test_observation_picture() -> None:
    lat, m = world(
        """
        #..
        m#.
        ===
        """
    )
    assert lat.observe(m) == 1 + 4 + 8 + 16 + 32  # N, E, SE, S, SW
    lat, m = world(
        """
        X#X
        #m#
        ###
        ===
        """
    )
    assert lat.observe(m) == 255
    assert not lat.lacks_support(m, "1hop")


def test_observation_with_support_bit() -> None:
    pic = """
        ###
        #..
        ===
        """
    cells, terrain, _ = picture(pic)
    off = Lattice(cells, terrain)
    on = Lattice(cells, terrain, support="1hop")
    multi = Lattice(cells, terrain, support="multihop")
    for i, c in enumerate(cells):
        base = moore(cells, terrain, c)
        assert off.observe(i) == base < 256
        lacking = c == (2, 1)
        assert on.observe(i) == base + 256 * lacking
        assert multi.observe(i) == base + 256 * lacking
    i = cells.index((2, 1))
    assert on.observe(i) == 64 + 256  # only W is solid, plus the support bit


# --------------------------------------------------------------------------------------- support

FLOATING_COLUMN = """
    ..#
    ..#
    ###
    #..
    ===
    """
# (x, y) -> (lacks under 1hop, lacks under multihop)
FLOATING_COLUMN_EXPECTED = {
    (0, 0): (False, False),
    (0, 1): (False, False),
    (1, 1): (False, False),  # one-cell cantilever through its W neighbour (0,1)
    (2, 1): (True, True),  # two cells out: W neighbour (1,1) is not vertically supported
    (2, 2): (False, True),  # a module right below, but the column floats over (2,0)
    (2, 3): (False, True),
}

CANTILEVER_ON_1HOP_ONLY = """
    .##
    ##.
    #..
    ===
    """
CANTILEVER_ON_1HOP_ONLY_EXPECTED = {
    (0, 0): (False, False),
    (0, 1): (False, False),
    (1, 1): (False, False),  # cantilever through W
    (1, 2): (False, True),  # sits on (1,1), whose column floats; E neighbour (2,2) floats too
    (2, 2): (False, True),  # cantilever through W (1,2): 1hop-supported but not multihop
}

EAST_CANTILEVER = """
    ###
    ..#
    ===
    """
EAST_CANTILEVER_EXPECTED = {
    (2, 0): (False, False),
    (2, 1): (False, False),
    (1, 1): (False, False),  # cantilever through its E neighbour
    (0, 1): (True, True),
}

TOWER_ON_TERRAIN = """
    #
    #
    #
    X
    .
    ===
    """
TOWER_ON_TERRAIN_EXPECTED = {(0, 2): (False, False), (0, 3): (False, False), (0, 4): (False, False)}

TOWER_ON_GROUND = """
    #
    #
    #
    =
    """
TOWER_ON_GROUND_EXPECTED = {(0, 0): (False, False), (0, 1): (False, False), (0, 2): (False, False)}

FLOATING_PAIR = """
    ##
    ..
    ==
    """
FLOATING_PAIR_EXPECTED = {(0, 1): (True, True), (1, 1): (True, True)}


@pytest.mark.parametrize(
    "pic,expected",
    [
        (FLOATING_COLUMN, FLOATING_COLUMN_EXPECTED),
        (CANTILEVER_ON_1HOP_ONLY, CANTILEVER_ON_1HOP_ONLY_EXPECTED),
        (EAST_CANTILEVER, EAST_CANTILEVER_EXPECTED),
        (TOWER_ON_TERRAIN, TOWER_ON_TERRAIN_EXPECTED),
        (TOWER_ON_GROUND, TOWER_ON_GROUND_EXPECTED),
        (FLOATING_PAIR, FLOATING_PAIR_EXPECTED),
    ],
    ids=["floating-column", "cantilever-on-1hop-only", "east-cantilever", "tower-on-terrain", "tower-on-ground",
         "floating-pair"],
)
def test_lacks_support(pic: str, expected: dict) -> None:
    cells, terrain, _ = picture(pic)
    assert set(cells) == set(expected)
    for support in ("off", "1hop", "multihop"):
        lat = Lattice(cells, terrain, support=support)
        for i, c in enumerate(cells):
            one, multi = expected[c]
            assert lat.lacks_support(i, "1hop") == one, (c, "1hop")
            assert lat.lacks_support(i, "multihop") == multi, (c, "multihop")


def test_lacks_support_bad_mode() -> None:
    lat, _ = world("#\n=")
    with pytest.raises(ValueError):
        lat.lacks_support(0, "off")


FREEZE_PIC = """
    ###
    #..
    ===
    """


def test_freeze_rule_only_nop_when_lacking_support() -> None:
    cells, terrain, _ = picture(FREEZE_PIC)
    i = cells.index((2, 1))  # lacks support: two cells out over the gap
    off = Lattice(cells, terrain)
    assert legal(off, i) == {"NOP", "SW", "NW"}
    frozen = Lattice(cells, terrain, support="1hop", support_rule="freeze")
    assert frozen.lacks_support(i, "1hop")
    assert legal(frozen, i) == {"NOP"}
    before = frozen.positions.copy()
    for a in range(1, 9):
        assert not frozen.is_legal(i, a)
        assert not frozen.step(i, a)
    assert np.array_equal(frozen.positions, before)
    # the default rule is freeze
    assert legal(Lattice(cells, terrain, support="1hop"), i) == {"NOP"}
    # modules that have support keep their moves
    j = cells.index((0, 0))
    assert legal(off, j) == legal(frozen, j) == {"NOP", "E", "NW"}


def test_freeze_rule_multihop_freezes_a_floating_column() -> None:
    cells, terrain, _ = picture(FLOATING_COLUMN)
    top = cells.index((2, 3))
    assert legal(Lattice(cells, terrain), top) == {"NOP", "SE", "SW"}
    assert legal(Lattice(cells, terrain, support="1hop", support_rule="freeze"), top) == {"NOP", "SE", "SW"}
    assert legal(Lattice(cells, terrain, support="multihop", support_rule="freeze"), top) == {"NOP"}


NO_OVERHANG_PIC = """
    .m..
    ##..
    #...
    ====
    """


def test_no_overhang_rule_refuses_a_move_into_lacking_support() -> None:
    # SE from (1,2) to (2,1): below (2,0) is free, W neighbour (1,1) is not vertically supported.
    off, m = world(NO_OVERHANG_PIC)
    assert legal(off, m) == {"NOP", "W", "SE"}
    no_overhang, m = world(NO_OVERHANG_PIC, support="1hop", support_rule="no-overhang")
    assert not no_overhang.lacks_support(m, "1hop")
    assert legal(no_overhang, m) == {"NOP", "W"}  # W lands on (0,2), on top of (0,1): fine
    assert not no_overhang.step(m, A["SE"])
    assert tuple(no_overhang.positions[m]) == (1, 2)
    # freeze only looks at the module now, and it has support: SE allowed
    freeze, m = world(NO_OVERHANG_PIC, support="1hop", support_rule="freeze")
    assert legal(freeze, m) == {"NOP", "W", "SE"}
    # after the (unrestricted) move the mover does lack support: the rule looked at the right thing
    assert off.step(m, A["SE"])
    assert off.lacks_support(m, "1hop")


def test_no_overhang_multihop_stricter_than_1hop() -> None:
    # The top of the floating column may step SW onto (1,2), which sits on (1,1) (1hop support) whose
    # column floats (no multihop support), or SE to (3,2), a cantilever beside (2,2) (likewise).
    cells, terrain, _ = picture(FLOATING_COLUMN)
    top = cells.index((2, 3))
    one = Lattice(cells, terrain, support="1hop", support_rule="no-overhang")
    multi = Lattice(cells, terrain, support="multihop", support_rule="no-overhang")
    assert legal(one, top) == {"NOP", "SE", "SW"}  # SE to (3,2): W neighbour (2,2) rests on (2,1)
    assert legal(multi, top) == {"NOP"}


def test_no_overhang_lets_a_lacking_module_move_to_support() -> None:
    # (2,1) lacks support; no-overhang (unlike freeze) lets it go SW to (1,0) on the ground
    cells, terrain, _ = picture(FREEZE_PIC)
    i = cells.index((2, 1))
    lat = Lattice(cells, terrain, support="1hop", support_rule="no-overhang")
    assert lat.lacks_support(i, "1hop")
    assert legal(lat, i) == {"NOP", "SW", "NW"}  # NW lands on (1,2), right on top of (1,1)
    multi = Lattice(cells, terrain, support="multihop", support_rule="no-overhang")
    assert legal(multi, i) == {"NOP", "SW"}  # ... but (1,1) floats: no multihop support there
    assert lat.step(i, A["SW"])
    assert tuple(lat.positions[i]) == (1, 0)


# --------------------------------------------------------------------------------------- rewards


def test_local_and_global_rewards() -> None:
    start = np.array([[0, 0], [1, 0], [2, 0], [0, 1]])
    end = np.array([[3, 0], [1, 2], [0, 5], [2, 1]])
    loc = local_rewards(start, end)
    assert loc.tolist() == [3.0, 0.0, -2.0, 2.0]  # eastward displacement only; y ignored
    assert loc.dtype == np.float64
    assert global_reward(start, end) == pytest.approx(0.75)
    assert global_reward(start, start) == 0.0
    # the global reward is the centre of mass' displacement
    assert global_reward(start, end) == pytest.approx(end[:, 0].mean() - start[:, 0].mean())


def test_rollout_rewards_match_frames() -> None:
    lat = Lattice([(x, y) for y in range(3) for x in range(5)])
    r = rollout(lat, lambda i, o, mask: reference_action(o, mask), 20, np.random.default_rng(3))
    assert len(r.frames) == 21
    assert np.array_equal(r.rewards, r.frames[-1][:, 0] - r.frames[0][:, 0])
    assert r.reward == pytest.approx(r.rewards.mean())
    assert r.reward > 0  # the reference gait goes east
    assert np.array_equal(r.frames[-1], lat.positions)


def test_rollout_nop_policy() -> None:
    lat = Lattice([(x, y) for y in range(3) for x in range(5)])
    r = rollout(lat, lambda i, o, mask: 0, 12, np.random.default_rng(0))
    assert r.moves == 0 and r.reward == 0.0 and r.stuck


def test_is_stuck_last_ten_timesteps() -> None:
    flat = [0.0] * 11
    assert is_stuck(flat)  # no progress at all
    assert not is_stuck([0.0] * 10 + [0.1])  # progress in the very last timestep
    # progress in the first timestep of the 10-step window counts ...
    assert not is_stuck([0.0] * 5 + [0.0, 1.0] + [1.0] * 9)
    # ... progress just before the window does not
    assert is_stuck([0.0] * 5 + [0.0, 1.0] + [1.0] * 10)
    # strong progress long ago, then nothing
    assert is_stuck(list(np.linspace(0, 10, 30)) + [10.0] * 10)
    # going east and coming back within the window is no net progress
    assert is_stuck([0.0] * 5 + [0, 1, 2, 3, 2, 1, 0, 0, 0, 0, 0])
    # westward drift
    assert is_stuck(list(np.linspace(0, -5, 20)))
    # steady eastward drift
    assert not is_stuck(list(np.linspace(0, 5, 20)))


def test_is_stuck_needs_ten_timesteps() -> None:
    with pytest.raises(ValueError):
        is_stuck([0.0] * 10)  # only 9 timesteps
    assert is_stuck([0.0] * 11)  # exactly 10 timesteps is enough


@pytest.mark.parametrize("art, holes", [
    ("###\n#.#\n###", 1),
    ("#####\n#.#.#\n#####", 2),
    ("###\n#.#\n#.#", 0),   # an arch on the ground: the ground is no module, so no hole
    ("##\n.#", 0),
])
def test_euler_sum_counts_holes(art, holes):
    lat = Lattice(shape_from_ascii(art).cells)
    assert lat._euler[0] == 4 * (1 - holes)


def test_euler_sum_stays_exact_through_random_moves():
    """The incremental update after each move equals a fresh count (holes open and close on the way)."""
    from world import kernels as K
    rng = np.random.default_rng(3)
    lat = Lattice(shape_from_ascii("####\n#..#\n####").cells)
    for _ in range(400):
        i = int(rng.integers(lat.n))
        legal = np.flatnonzero(lat.legal_mask(i))
        lat.step(i, int(rng.choice(legal)))
        fresh = K.euler_sum(lat._grid, lat._ox, lat._oy, lat._pos)
        assert lat._euler[0] == fresh
