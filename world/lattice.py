"""The lattice as a Python object over the compiled rules: the interface of docs/DESIGN.md §10."""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np

from . import kernels as K
from .actions import N_ACTIONS, bits_mask
from .shapes import check_connected

__all__ = ["Lattice", "SUPPORT_MODES", "SUPPORT_RULES", "support_code", "rule_code"]

SUPPORT_MODES = {"off": K.SUPPORT_OFF, "1hop": K.SUPPORT_1HOP, "multihop": K.SUPPORT_MULTIHOP}
SUPPORT_RULES = {"freeze": K.RULE_FREEZE, "no-overhang": K.RULE_NO_OVERHANG}
_MARGIN = 16


def support_code(mode: str) -> int:
    if mode not in SUPPORT_MODES:
        raise ValueError(f"support {mode!r}: use one of {', '.join(SUPPORT_MODES)}")
    return SUPPORT_MODES[mode]


def rule_code(rule: str) -> int:
    if rule not in SUPPORT_RULES:
        raise ValueError(f"support rule {rule!r}: use one of {', '.join(SUPPORT_RULES)}")
    return SUPPORT_RULES[rule]


class Lattice:
    """Modules on a square lattice above solid ground (y < 0), with optional fixed terrain.

    Module id = index into ``cells``. With support signals on, observations carry the
    "I lack support" bit (index ``moore + 256``) and moves obey the chosen restriction rule.
    """

    n: int
    support: str
    support_rule: str

    def __init__(
        self,
        cells: Sequence[tuple[int, int]],
        terrain: Iterable[tuple[int, int]] = (),
        *,
        support: str = "off",
        support_rule: str = "freeze",
    ) -> None:
        cells = [(int(x), int(y)) for x, y in cells]
        if not cells:
            raise ValueError("a lattice needs at least one module")
        terrain_set = {(int(x), int(y)) for x, y in terrain}
        for c in cells:
            if c[1] < 0:
                raise ValueError(f"module at {c} is in the ground; modules need y >= 0")
            if c in terrain_set:
                raise ValueError(f"module at {c} overlaps terrain")
        check_connected(cells, "lattice")
        self._support = support_code(support)
        self._rule = rule_code(support_rule)
        self.support = support
        self.support_rule = support_rule
        self.n = len(cells)
        self._terrain = tuple(sorted(terrain_set))
        self._pos = np.array(cells, dtype=np.int64).reshape(-1, 2)
        self._search = K.new_search(self.n)
        self._build_grid()

    def _build_grid(self) -> None:
        pts = np.vstack([self._pos, np.array(self._terrain, dtype=np.int64).reshape(-1, 2)])
        xmin, ymin = pts.min(axis=0)
        xmax, ymax = pts.max(axis=0)
        self._ox = int(_MARGIN - xmin)
        self._oy = int(_MARGIN - min(ymin, -1))
        grid = np.zeros((int(xmax - xmin) + 2 * _MARGIN + 1, int(ymax) + self._oy + _MARGIN + 1), dtype=np.int32)
        grid[:, : self._oy] = -1  # ground: every y < 0
        for x, y in self._terrain:
            grid[x + self._ox, y + self._oy] = -1
        for i, (x, y) in enumerate(self._pos):
            grid[x + self._ox, y + self._oy] = i + 1
        self._grid = grid
        self._euler = K.new_euler(grid, self._ox, self._oy, self._pos)

    def _ensure_room(self, i: int) -> None:
        x = self._pos[i, 0] + self._ox
        y = self._pos[i, 1] + self._oy
        w, h = self._grid.shape
        if x < 2 or y > h - 3 or x > w - 3:
            self._build_grid()

    @property
    def positions(self) -> np.ndarray:
        """N×2 int array of module cells, read-only."""
        view = self._pos.view()
        view.flags.writeable = False
        return view

    @property
    def terrain(self) -> tuple[tuple[int, int], ...]:
        return self._terrain

    def _check_id(self, i: int) -> int:
        if not 0 <= i < self.n:
            raise IndexError(f"module id {i} out of range 0..{self.n - 1}")
        return int(i)

    def observe(self, i: int) -> int:
        """Observation index of module i (Moore bits, plus 256 if support is on and i lacks it)."""
        i = self._check_id(i)
        x, y = self._pos[i]
        return int(K.observation(self._grid, self._ox, self._oy, x, y, self._support))

    def legal_bits(self, i: int) -> int:
        """The legal mask as an int, bit a set when action a is legal (the wire form)."""
        return int(K.legal_bits(self._grid, self._ox, self._oy, self._pos, self._check_id(i), self._support,
                                self._rule, self._search, self._euler))

    def legal_mask(self, i: int) -> np.ndarray:
        """Boolean array of shape (9,): which actions module i may take now."""
        return bits_mask(self.legal_bits(i)).copy()

    def is_legal(self, i: int, a: int) -> bool:
        if not 0 <= a < N_ACTIONS:
            raise ValueError(f"action {a} out of range 0..{N_ACTIONS - 1}")
        return bool((self.legal_bits(i) >> int(a)) & 1)

    def step(self, i: int, a: int) -> bool:
        """Try action a for module i; an illegal action fails and the module stays. True if it moved."""
        if a == 0:
            self._check_id(i)
            return False
        if not 0 <= a < N_ACTIONS:
            raise ValueError(f"action {a} out of range 0..{N_ACTIONS - 1}")
        if not K.step(self._grid, self._ox, self._oy, self._pos, self._check_id(i), int(a), self._support,
                      self._rule, self._search, self._euler):
            return False
        self._ensure_room(int(i))
        return True

    def _check_ids(self, ids: Sequence[int]) -> np.ndarray:
        if len(ids) and (min(ids) < 0 or max(ids) >= self.n):  # numpy's reductions cost more on a handful
            raise IndexError(f"module ids {list(ids)} out of range 0..{self.n - 1}")
        return np.array(ids, dtype=np.int64)

    def turn_views(self, ids: Sequence[int], legal: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """(observations, legal bits) of the modules ``ids`` on the lattice as it is: what
        :meth:`observe` and :meth:`legal_bits` give each, in one compiled call. ``legal`` False sets
        every bit (no pre-screening)."""
        ids = self._check_ids(ids)
        obs, bits = np.empty(len(ids), np.int64), np.empty(len(ids), np.int64)
        K.turn_views(self._grid, self._ox, self._oy, self._pos, ids, self._support, self._rule, self._search,
                     self._euler, bool(legal), obs, bits)
        return obs, bits

    def step_many(self, ids: Sequence[int], actions: Sequence[int]) -> None:
        """:meth:`step` of each module of ``ids`` by its action, in order, in compiled calls."""
        ids = self._check_ids(ids)
        if len(actions) != len(ids):
            raise ValueError(f"{len(actions)} actions for {len(ids)} modules")
        if len(actions) and (min(actions) < 0 or max(actions) >= N_ACTIONS):
            raise ValueError(f"actions {list(actions)} out of range 0..{N_ACTIONS - 1}")
        actions = np.array(actions, dtype=np.int64)
        going_on = 0
        while going_on >= 0:
            going_on = K.step_many(self._grid, self._ox, self._oy, self._pos, ids, actions, going_on,
                                   self._support, self._rule, self._search, self._euler)
            if going_on >= 0:
                self._build_grid()  # the move before ids[going_on] came near the grid's edge

    def lacks_support(self, i: int, mode: str) -> bool:
        """Whether module i lacks support under ``"1hop"`` or ``"multihop"`` signalling."""
        i = self._check_id(i)
        if mode not in ("1hop", "multihop"):
            raise ValueError(f"support mode {mode!r}: use '1hop' or 'multihop'")
        x, y = self._pos[i]
        return bool(K.lacks_support(self._grid, self._ox, self._oy, x, y, SUPPORT_MODES[mode]))

    def neighbors(self, i: int) -> list[int]:
        """Face-adjacent module ids, ascending: the agreement graph of docs/DESIGN.md §4."""
        i = self._check_id(i)
        x, y = self._pos[i]
        out = []
        for dx, dy in ((0, 1), (1, 0), (0, -1), (-1, 0)):
            c = self._grid[x + dx + self._ox, y + dy + self._oy]
            if c > 0:
                out.append(int(c) - 1)
        return sorted(out)

    def is_connected(self) -> bool:
        try:
            check_connected([tuple(p) for p in self._pos.tolist()])
        except ValueError:
            return False
        return True

    def copy(self) -> "Lattice":
        return Lattice([tuple(p) for p in self._pos.tolist()], self._terrain,
                       support=self.support, support_rule=self.support_rule)

    def __repr__(self) -> str:
        return f"Lattice(n={self.n}, support={self.support!r}, rule={self.support_rule!r})"
