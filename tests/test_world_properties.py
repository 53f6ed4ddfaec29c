"""Property tests of the world rules (docs/DESIGN.md §2) on random connected configurations.

Configurations: a random polyomino grown from (0, 0) by face-adjacent cells with y >= 0, optionally
lifted off the ground, with a few terrain cells around it; ids shuffled. Then random action
sequences, half of them drawn from the legal actions so that the robot really travels.
A plain-Python model written from docs/DESIGN.md §2 (independent of world.kernels) is the oracle.
"""

from __future__ import annotations

from collections import deque

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from world import ACTIONS, Lattice, rectangle, reference_action
from world.actions import bits_mask

DIRS = [(0, 0), (0, 1), (1, 1), (1, 0), (1, -1), (0, -1), (-1, -1), (-1, 0), (-1, 1)]
FACES = ((1, 0), (-1, 0), (0, 1), (0, -1))
SETTINGS = settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])


# ------------------------------------------------------------------------------- reference model


def connected(cells) -> bool:
    occ = {tuple(c) for c in cells}
    if not occ:
        return True
    start = next(iter(occ))
    seen = {start}
    todo = deque([start])
    while todo:
        x, y = todo.popleft()
        for dx, dy in FACES:
            nb = (x + dx, y + dy)
            if nb in occ and nb not in seen:
                seen.add(nb)
                todo.append(nb)
    return len(seen) == len(occ)


class Model:
    def __init__(self, cells, terrain) -> None:
        self.mods = {tuple(c) for c in cells}
        self.terrain = {tuple(c) for c in terrain}

    def solid(self, c) -> bool:
        return c[1] < 0 or c in self.mods or c in self.terrain

    def moore(self, p) -> int:
        return sum(1 << (k - 1) for k in range(1, 9) if self.solid((p[0] + DIRS[k][0], p[1] + DIRS[k][1])))

    def vert(self, c, mode) -> bool:
        below = (c[0], c[1] - 1)
        if mode == "1hop":
            return self.solid(below)
        while below in self.mods:
            below = (below[0], below[1] - 1)
        return below[1] < 0 or below in self.terrain

    def lacks(self, c, mode) -> bool:
        if self.vert(c, mode):
            return False
        return not any((c[0] + dx, c[1]) in self.mods and self.vert((c[0] + dx, c[1]), mode) for dx in (-1, 1))

    def legal(self, p, a, support, rule) -> bool:
        if a == 0:
            return True
        if support != "off" and rule == "freeze" and self.lacks(p, support):
            return False
        dx, dy = DIRS[a]
        t = (p[0] + dx, p[1] + dy)
        if self.solid(t):
            return False
        if dx == 0 or dy == 0:
            ok = any((p[0] + sx, p[1] + sy) in self.mods and (t[0] + sx, t[1] + sy) in self.mods
                     for sx, sy in ((dy, dx), (-dy, -dx)))
        else:
            h, v = (p[0] + dx, p[1]), (p[0], p[1] + dy)
            ok = (h in self.mods and not self.solid(v)) or (v in self.mods and not self.solid(h))
        if not ok:
            return False
        if not connected(self.mods - {p}):
            return False
        if support != "off" and rule == "no-overhang":
            after = Model(self.mods - {p} | {t}, self.terrain)
            if after.lacks(t, support):
                return False
        return True


# ------------------------------------------------------------------------------------ strategies


@st.composite
def configurations(draw, max_modules: int = 12):
    n = draw(st.integers(1, max_modules))
    cells = [(0, 0)]
    occ = {(0, 0)}
    while len(cells) < n:
        frontier = sorted({(x + dx, y + dy) for x, y in cells for dx, dy in FACES if y + dy >= 0} - occ)
        c = draw(st.sampled_from(frontier))
        cells.append(c)
        occ.add(c)
    lift = draw(st.sampled_from([0, 0, 0, 1, 2]))
    cells = [(x, y + lift) for x, y in cells]
    order = draw(st.permutations(range(n)))
    cells = [cells[k] for k in order]
    xs = [x for x, _ in cells]
    ys = [y for _, y in cells]
    spots = st.tuples(st.integers(min(xs) - 2, max(xs) + 2), st.integers(0, max(ys) + 2))
    terrain = draw(st.lists(spots, max_size=5, unique=True))
    terrain = [c for c in terrain if c not in set(cells)]
    return cells, terrain


supports = st.sampled_from(["off", "1hop", "multihop"])
rules = st.sampled_from(["freeze", "no-overhang"])
# (module pick, action, pick among legal actions instead)
plans = st.lists(st.tuples(st.integers(0, 10**6), st.integers(0, 8), st.booleans()), min_size=1, max_size=40)


def choose(lat: Lattice, pick: int, a: int, from_legal: bool) -> tuple[int, int]:
    i = pick % lat.n
    if from_legal:
        options = np.flatnonzero(lat.legal_mask(i))
        a = int(options[pick % len(options)])
    return i, a


# ---------------------------------------------------------------------------------------- tests


@SETTINGS
@given(configurations(), supports, rules, plans)
def test_random_walks_keep_the_world_invariants(config, support, rule, plan) -> None:
    cells, terrain = config
    lat = Lattice(cells, terrain, support=support, support_rule=rule)
    terrain_set = set(terrain)
    assert set(lat.terrain) == terrain_set
    for pick, a, from_legal in plan:
        i, a = choose(lat, pick, a, from_legal)
        before = lat.positions.copy()
        was_legal = bool(lat.legal_mask(i)[a])
        moved = lat.step(i, a)
        after = lat.positions.copy()
        assert moved == (was_legal and a != 0)
        if moved:
            assert tuple(after[i] - before[i]) == DIRS[a]
        others = [j for j in range(lat.n) if j != i]
        assert np.array_equal(after[others], before[others])
        if not moved:
            assert np.array_equal(after, before)
        # invariants
        assert after.shape == (len(cells), 2)
        pts = [tuple(p) for p in after.tolist()]
        assert len(set(pts)) == len(pts), "two modules share a cell"
        assert all(y >= 0 for _, y in pts), "a module entered the ground"
        assert not set(pts) & terrain_set, "a module entered terrain"
        assert set(lat.terrain) == terrain_set
        assert connected(pts), f"robot split after {ACTIONS[a]} of module {i}"
        assert lat.is_connected()


@SETTINGS
@given(configurations(), supports, rules, plans)
def test_legal_mask_agrees_with_step_on_a_copy(config, support, rule, plan) -> None:
    cells, terrain = config
    lat = Lattice(cells, terrain, support=support, support_rule=rule)
    for pick, a, from_legal in plan[:15]:
        i, a = choose(lat, pick, a, from_legal)
        mask = lat.legal_mask(i)
        assert mask[0]
        for b in range(9):
            assert lat.is_legal(i, b) == bool(mask[b])
            c = lat.copy()
            moved = c.step(i, b)
            assert moved == (bool(mask[b]) and b != 0), (ACTIONS[b], mask)
        lat.step(i, a)


@SETTINGS
@given(configurations(), supports, rules, plans)
def test_rules_match_the_reference_model(config, support, rule, plan) -> None:
    cells, terrain = config
    lat = Lattice(cells, terrain, support=support, support_rule=rule)
    for pick, a, from_legal in plan[:20]:
        pos = [tuple(p) for p in lat.positions.tolist()]
        model = Model(pos, terrain)
        for j, p in enumerate(pos):
            want_mask = [model.legal(p, b, support, rule) for b in range(9)]
            assert lat.legal_mask(j).tolist() == want_mask, (j, p, pos, terrain)
            want_obs = model.moore(p) + (256 * model.lacks(p, support) if support != "off" else 0)
            assert lat.observe(j) == want_obs
            assert lat.lacks_support(j, "1hop") == model.lacks(p, "1hop")
            assert lat.lacks_support(j, "multihop") == model.lacks(p, "multihop")
        i, a = choose(lat, pick, a, from_legal)
        lat.step(i, a)


@settings(max_examples=60, deadline=None)
@given(configurations(max_modules=8), st.integers(0, 2**32 - 1))
def test_long_random_legal_walks(config, seed) -> None:
    """Many legal moves in a row (the robot may wander far): still connected, consistent grid."""
    cells, terrain = config
    lat = Lattice(cells, terrain)
    rng = np.random.default_rng(seed)
    for _ in range(300):
        i = int(rng.integers(lat.n))
        options = np.flatnonzero(lat.legal_mask(i))
        lat.step(i, int(rng.choice(options)))
    pts = [tuple(p) for p in lat.positions.tolist()]
    assert connected(pts) and len(set(pts)) == len(pts) and all(y >= 0 for _, y in pts)
    assert not set(pts) & set(terrain)
    fresh = lat.copy()
    for j in range(lat.n):
        assert lat.legal_mask(j).tolist() == fresh.legal_mask(j).tolist()
        assert lat.observe(j) == fresh.observe(j)


def play_twins(batched: Lattice, steps: int, draw_ids, draw_action) -> int:
    """Batches played by ``turn_views`` and ``step_many`` on one lattice and module by module on its
    twin: asserts the two see and move alike; returns how often the batched lattice's grid grew."""
    single, grew = batched.copy(), 0
    for _ in range(steps):
        ids = draw_ids()
        obs, bits = batched.turn_views(ids)
        assert obs.tolist() == [single.observe(i) for i in ids]
        assert bits.tolist() == [single.legal_bits(i) for i in ids]
        assert batched.turn_views(ids, legal=False)[1].tolist() == [511] * len(ids)
        actions = [draw_action(o, b) for o, b in zip(obs, bits)]
        width = batched._grid.shape[0]
        batched.step_many(ids, actions)
        grew += batched._grid.shape[0] != width
        for i, a in zip(ids, actions):
            single.step(i, a)
        assert np.array_equal(batched.positions, single.positions)
    return grew


@settings(max_examples=60, deadline=None)
@given(configurations(max_modules=8), supports, rules, st.integers(0, 2**32 - 1))
def test_batched_turns_match_one_at_a_time(config, support, rule, seed) -> None:
    """One compiled call per batch sees and moves exactly as ``observe``, ``legal_bits`` and ``step``."""
    lat = Lattice(*config, support=support, support_rule=rule)
    rng = np.random.default_rng(seed)
    play_twins(lat, 60, lambda: [int(i) for i in rng.permutation(lat.n)[: rng.integers(1, lat.n + 1)]],
               lambda o, b: int(rng.integers(9)))


def test_batched_turns_grow_the_grid_mid_batch_like_single_steps() -> None:
    """The reference gait walks a 5x3 robot past the grid's margin, three modules per batch."""
    lat = Lattice(rectangle(5, 3).cells)
    order = np.random.default_rng(0).permutation(np.tile(np.arange(lat.n), 300)).reshape(-1, 3).tolist()
    batches = iter(order)
    grew = play_twins(lat, len(order), lambda: next(batches), lambda o, b: reference_action(o, bits_mask(b)))
    assert grew > 0
