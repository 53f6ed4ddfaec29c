"""Compiled lattice rules shared by every engine (docs/DESIGN.md §1: one semantics, two engines).

The lattice lives in an int32 occupancy grid indexed ``grid[x + ox, y + oy]``:
``0`` free, ``-1`` fixed solid (ground or terrain), ``k > 0`` module ``k - 1``.
``pos`` holds module positions in world coordinates. ``euler`` (one int) is the robot's Euler sum,
kept current by every move, which tells whether the robot has holes; a :class:`Search` holds the
scratch arrays of the cut-vertex search, allocated once per lattice, so no test allocates.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from .actions import DX, DY, N_ACTIONS
from .observation import N_MOORE, SUPPORT_BIT

__all__ = [
    "SUPPORT_OFF", "SUPPORT_1HOP", "SUPPORT_MULTIHOP", "RULE_FREEZE", "RULE_NO_OVERHANG", "NO_HOLES",
    "Search", "new_search", "new_euler", "euler_sum", "observe", "observation", "lacks_support", "local_legality",
    "splits_robot", "legal_bits", "move", "step", "is_cut_vertex", "turn_views", "step_many", "ALL_BITS",
]

SUPPORT_OFF, SUPPORT_1HOP, SUPPORT_MULTIHOP = 0, 1, 2
RULE_FREEZE, RULE_NO_OVERHANG = 0, 1
NO_HOLES = 4
"""The Euler sum 4 (components - holes) of a robot in one piece without a hole."""
ALL_BITS = (1 << N_ACTIONS) - 1
"""Legal bits with every action set: a mask without pre-screening."""


class Search(NamedTuple):
    """Scratch of :func:`splits_robot`: up to four searches grown at once, one per face neighbour."""

    queue: np.ndarray
    """4 N module ids: search l's queue is ``queue[l * N:(l + 1) * N]``."""
    mark: np.ndarray
    """N: the visit number at which each module was reached."""
    label: np.ndarray
    """N: which search reached each module."""
    visit: np.ndarray
    """(1,): this search's visit number (one more per search, so ``mark`` never needs clearing)."""
    heads: np.ndarray
    """(4,): next queue slot to expand, per search."""
    tails: np.ndarray
    """(4,): next free queue slot, per search."""
    parents: np.ndarray
    """(4,): union-find of searches that met."""


def new_search(n: int) -> Search:
    """The search scratch for a robot of n modules."""
    return Search(np.zeros(4 * n, np.int64), np.zeros(n, np.int64), np.zeros(n, np.int64), np.zeros(1, np.int64),
                  np.zeros(4, np.int64), np.zeros(4, np.int64), np.zeros(4, np.int64))


def new_euler(grid: np.ndarray, ox: int, oy: int, pos: np.ndarray) -> np.ndarray:
    """The robot's Euler sum as a one-element array that :func:`move` keeps current."""
    return np.array([euler_sum(grid, ox, oy, pos)], dtype=np.int64)

_DX = DX
_DY = DY


@njit(cache=True)
def observe(grid, ox, oy, x, y) -> int:
    """Moore bits: bit k-1 set when the cell in direction k is solid (module, ground, terrain)."""
    return ring(grid, ox, oy, x, y)[0]


@njit(cache=True)
def _vertically_supported(grid, ox, oy, x, y, mode) -> bool:
    """1-hop: the cell below is solid. Multi-hop: a module column reaches fixed solid below."""
    below = grid[x + ox, y - 1 + oy]
    if mode == SUPPORT_1HOP:
        return below != 0
    yy = y - 1
    while grid[x + ox, yy + oy] > 0:
        yy -= 1
    return grid[x + ox, yy + oy] < 0


@njit(cache=True)
def lacks_support(grid, ox, oy, x, y, mode) -> bool:
    """Not vertically supported, and neither W nor E face neighbour module is (docs/DESIGN.md §2)."""
    if _vertically_supported(grid, ox, oy, x, y, mode):
        return False
    for dx in (-1, 1):
        if grid[x + dx + ox, y + oy] > 0 and _vertically_supported(grid, ox, oy, x + dx, y, mode):
            return False
    return True


@njit(cache=True)
def observation(grid, ox, oy, x, y, support) -> int:
    """Observation index: Moore bits, plus 256 when support signals are on and the module lacks support."""
    o = observe(grid, ox, oy, x, y)
    if support != SUPPORT_OFF and lacks_support(grid, ox, oy, x, y, support):
        o += SUPPORT_BIT
    return o


@njit(cache=True)
def _geometric(grid, ox, oy, x, y, d) -> bool:
    """Target free, and a rail (straight) or a pivot with a free swept cell (diagonal)."""
    dx = _DX[d]
    dy = _DY[d]
    if grid[x + dx + ox, y + dy + oy] != 0:
        return False
    if dx == 0 or dy == 0:
        # perpendicular sides s = (dy, dx) and (-dy, -dx): both p+s and t+s must hold modules
        for sgn in (-1, 1):
            sx = dy * sgn
            sy = dx * sgn
            if grid[x + sx + ox, y + sy + oy] > 0 and grid[x + dx + sx + ox, y + dy + sy + oy] > 0:
                return True
        return False
    h = grid[x + dx + ox, y + oy]
    v = grid[x + ox, y + dy + oy]
    return (h > 0 and v == 0) or (v > 0 and h == 0)


@njit(cache=True)
def ring(grid, ox, oy, x, y):
    """(solid bits, module bits) of the Moore ring, bit k-1 for direction k."""
    solid = 0
    module = 0
    for k in range(1, 9):
        c = grid[x + _DX[k] + ox, y + _DY[k] + oy]
        if c != 0:
            solid |= 1 << (k - 1)
            if c > 0:
                module |= 1 << (k - 1)
    return solid, module


@njit(cache=True)
def _ring_runs_ok(module) -> bool:
    """The face neighbours that hold modules lie in one cyclic run of ring modules (or are at most one)."""
    n_face = 0
    for k in (1, 3, 5, 7):
        if module >> (k - 1) & 1:
            n_face += 1
    if n_face <= 1 or module == 255:
        return True
    start = 0
    while module >> start & 1:
        start += 1  # a free ring cell: runs cannot wrap past it
    runs_with_face = 0
    in_run = False
    has_face = False
    for j in range(1, 9):
        b = (start + j) % 8
        if module >> b & 1:
            if not in_run:
                in_run = True
                has_face = False
            if b % 2 == 0:  # bits 0, 2, 4, 6 are N, E, S, W
                has_face = True
        elif in_run:
            in_run = False
            runs_with_face += has_face
    if in_run:
        runs_with_face += has_face
    return runs_with_face <= 1


@njit(cache=True)
def _build_tables(geo, local):
    """Every move rule reads only the Moore ring, so legality is a table over (solid, module) patterns."""
    grid = np.zeros((3, 3), dtype=np.int32)
    for solid in range(N_MOORE):
        for module in range(N_MOORE):
            if module & ~solid:
                continue
            for k in range(1, 9):
                bit = 1 << (k - 1)
                grid[1 + _DX[k], 1 + _DY[k]] = (2 if module & bit else -1) if solid & bit else 0
            g = 0
            for d in range(1, 9):
                if _geometric(grid, 1, 1, 0, 0, d):
                    g |= 1 << d
            geo[solid * N_MOORE + module] = g
    for module in range(N_MOORE):
        local[module] = _ring_runs_ok(module)


GEO = np.zeros(N_MOORE * N_MOORE, dtype=np.int64)
"""GEO[solid * N_MOORE + module]: bit d set when direction d passes the rail / pivot rule."""
LOCALLY_CONNECTED = np.zeros(N_MOORE, dtype=np.bool_)
"""Removing the module cannot split the robot, judged from its ring alone."""
_build_tables(GEO, LOCALLY_CONNECTED)


@njit(cache=True)
def _quad(grid, ox, oy, qx, qy) -> int:
    """Gray's bit-quad weight of the 2x2 block with lower-left cell (qx, qy), for 4-connected modules:
    one module +1, three -1, two diagonal +2, else 0. Their sum over the plane is 4 (components - holes)."""
    a = grid[qx + ox, qy + oy] > 0
    b = grid[qx + 1 + ox, qy + oy] > 0
    c = grid[qx + ox, qy + 1 + oy] > 0
    d = grid[qx + 1 + ox, qy + 1 + oy] > 0
    k = a + b + c + d
    if k == 1:
        return 1
    if k == 3:
        return -1
    if k == 2 and a == d:
        return 2
    return 0


@njit(cache=True)
def euler_sum(grid, ox, oy, pos) -> int:
    """4 (components - holes) of the modules, summed over every block that touches one."""
    xmin, xmax, ymin, ymax = pos[0, 0], pos[0, 0], pos[0, 1], pos[0, 1]
    for i in range(1, pos.shape[0]):
        xmin = min(xmin, pos[i, 0])
        xmax = max(xmax, pos[i, 0])
        ymin = min(ymin, pos[i, 1])
        ymax = max(ymax, pos[i, 1])
    xmin -= 1
    ymin -= 1
    total = 0
    for qx in range(xmin, xmax + 1):
        for qy in range(ymin, ymax + 1):
            total += _quad(grid, ox, oy, qx, qy)
    return total


@njit(cache=True)
def _quads_around(grid, ox, oy, x0, y0, x1, y1) -> int:
    """Weights of the blocks holding cell (x0, y0) or (x1, y1), each block once."""
    total = 0
    for qx in range(min(x0, x1) - 1, max(x0, x1) + 1):
        for qy in range(min(y0, y1) - 1, max(y0, y1) + 1):
            near0 = qx <= x0 <= qx + 1 and qy <= y0 <= qy + 1
            near1 = qx <= x1 <= qx + 1 and qy <= y1 <= qy + 1
            if near0 or near1:
                total += _quad(grid, ox, oy, qx, qy)
    return total


@njit(cache=True, inline="always")
def local_legality(grid, ox, oy, pos, i, support, rule, euler):
    """(bits, search): module i's legal actions as bits (bit a = action a) by every rule that reads
    its neighbourhood, and whether the robot itself must still be searched (``splits_robot``).

    Kept apart from the search so that hot loops inline this part: a call passing the search's
    arrays would cost reference counting on every decision.
    """
    x = pos[i, 0]
    y = pos[i, 1]
    if support != SUPPORT_OFF and rule == RULE_FREEZE and lacks_support(grid, ox, oy, x, y, support):
        return 1, False
    solid, module = ring(grid, ox, oy, x, y)
    geo = GEO[solid * N_MOORE + module]
    if geo == 0:
        return 1, False
    search = False
    if not LOCALLY_CONNECTED[module]:
        if euler[0] == NO_HOLES:
            # No holes: a path joining two ring runs would close a loop of modules around a ring gap,
            # i.e. a hole (4-connected modules enclose 8-connected free space). So i is a cut vertex.
            return 1, False
        search = True
    if support != SUPPORT_OFF and rule == RULE_NO_OVERHANG:
        for d in range(1, 9):
            if (geo >> d) & 1 and _overhangs_at(grid, ox, oy, pos, i, d, support):
                geo &= ~(1 << d)
    return geo | 1, search


@njit(cache=True)
def splits_robot(grid, ox, oy, pos, i, search) -> bool:
    """Whether the other modules fall apart without module i, by searching the robot."""
    x = pos[i, 0]
    y = pos[i, 1]
    # Grow one search per face neighbour, round robin. Searches that meet merge; if all
    # merge, i is not a cut vertex. If a search runs dry first, its side is cut off: cost ~ the smaller side.
    queue, mark, label, heads, tails, parents = (search.queue, search.mark, search.label, search.heads,
                                                 search.tails, search.parents)
    n = pos.shape[0]
    search.visit[0] += 1
    s = search.visit[0]
    k_src = 0
    for l in range(4):
        heads[l] = 0
        tails[l] = 0
        parents[l] = l
    for k in (1, 3, 5, 7):
        c = grid[x + _DX[k] + ox, y + _DY[k] + oy]
        if c > 0:
            queue[k_src * n] = c - 1
            tails[k_src] = 1
            mark[c - 1] = s
            label[c - 1] = k_src
            k_src += 1
    groups = k_src
    while True:
        for l in range(k_src):
            if heads[l] == tails[l]:
                continue
            j = queue[l * n + heads[l]]
            heads[l] += 1
            jx = pos[j, 0]
            jy = pos[j, 1]
            for k in (1, 3, 5, 7):
                c = grid[jx + _DX[k] + ox, jy + _DY[k] + oy]
                if c <= 0 or c - 1 == i:
                    continue
                c -= 1
                if mark[c] != s:
                    mark[c] = s
                    label[c] = l
                    queue[l * n + tails[l]] = c
                    tails[l] += 1
                else:
                    a = l
                    while parents[a] != a:
                        a = parents[a]
                    b = label[c]
                    while parents[b] != b:
                        b = parents[b]
                    if a != b:
                        parents[b] = a
                        groups -= 1
                        if groups == 1:
                            return False
        # a group whose searches have all run dry has closed its side without meeting the others
        for r in range(k_src):
            if parents[r] != r:
                continue
            dry = True
            for l in range(k_src):
                root = l
                while parents[root] != root:
                    root = parents[root]
                if root == r and heads[l] != tails[l]:
                    dry = False
            if dry:
                return True


@njit(cache=True)
def _overhangs_at(grid, ox, oy, pos, i, d, mode) -> bool:
    """Would module i lack support after moving in direction d? (the no-overhang rule)"""
    x = pos[i, 0]
    y = pos[i, 1]
    tx = x + _DX[d]
    ty = y + _DY[d]
    v = grid[x + ox, y + oy]
    grid[x + ox, y + oy] = 0
    grid[tx + ox, ty + oy] = v
    lacking = lacks_support(grid, ox, oy, tx, ty, mode)
    grid[tx + ox, ty + oy] = 0
    grid[x + ox, y + oy] = v
    return lacking


@njit(cache=True)
def legal_bits(grid, ox, oy, pos, i, support, rule, search, euler) -> int:
    """Every rule of docs/DESIGN.md §2: bit a set when module i may take action a (NOP always)."""
    bits, must_search = local_legality(grid, ox, oy, pos, i, support, rule, euler)
    if must_search and splits_robot(grid, ox, oy, pos, i, search):
        return 1
    return bits


@njit(cache=True)
def is_cut_vertex(grid, ox, oy, pos, i, search, euler) -> bool:
    """True when the other modules would split into several 4-connected groups without module i."""
    _, module = ring(grid, ox, oy, pos[i, 0], pos[i, 1])
    if LOCALLY_CONNECTED[module]:
        return False
    return euler[0] == NO_HOLES or splits_robot(grid, ox, oy, pos, i, search)


@njit(cache=True, inline="always")
def move(grid, ox, oy, pos, i, a, euler) -> None:
    """Apply a move already known to be legal, keeping the Euler sum ``euler[0]`` current."""
    x = pos[i, 0]
    y = pos[i, 1]
    tx = x + _DX[a]
    ty = y + _DY[a]
    before = _quads_around(grid, ox, oy, x, y, tx, ty)
    v = grid[x + ox, y + oy]
    grid[x + ox, y + oy] = 0
    pos[i, 0] = tx
    pos[i, 1] = ty
    grid[tx + ox, ty + oy] = v
    euler[0] += _quads_around(grid, ox, oy, x, y, tx, ty) - before


@njit(cache=True)
def step(grid, ox, oy, pos, i, a, support, rule, search, euler) -> bool:
    """Move module i by action a if every rule allows it (one call from Python); True if it moved."""
    if a == 0 or not (legal_bits(grid, ox, oy, pos, i, support, rule, search, euler) >> a) & 1:
        return False
    move(grid, ox, oy, pos, i, a, euler)
    return True


@njit(cache=True)
def turn_views(grid, ox, oy, pos, ids, support, rule, search, euler, legal, obs, masks) -> None:
    """Observation and legal bits of each module in ``ids`` on the lattice as it is, in one call (a
    timestep's batch from Python pays one dispatch, not two per module); ``legal`` False: every bit set."""
    for k in range(ids.shape[0]):
        i = ids[k]
        obs[k] = observation(grid, ox, oy, pos[i, 0], pos[i, 1], support)
        masks[k] = legal_bits(grid, ox, oy, pos, i, support, rule, search, euler) if legal else ALL_BITS


@njit(cache=True)
def step_many(grid, ox, oy, pos, ids, actions, start, support, rule, search, euler) -> int:
    """:func:`step` for ``ids[start:]`` in order, by ``actions``. Stops after a move that takes its
    module within two cells of the grid's edge and returns the index after it, so that the caller can
    grow the grid before the next move reads past it; -1 once every move is applied."""
    w, h = grid.shape
    for k in range(start, ids.shape[0]):
        i = ids[k]
        if step(grid, ox, oy, pos, i, actions[k], support, rule, search, euler):
            x = pos[i, 0] + ox
            y = pos[i, 1] + oy
            if x < 2 or y > h - 3 or x > w - 3:
                return k + 1
    return -1
