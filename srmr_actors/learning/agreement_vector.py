"""The vector a module agrees on (docs/DESIGN.md §4), laid out here once for every user::

    [ r | N on the rows | E on the rows | c | w ]

``r`` the reward (estimate); the counter tables N and E on a list of observation rows, 9 entries a
row, row after row; ``c``, with ``--module-count agreed`` only, the module's share of the count
(one-hot at module 0 in the first episode, carried on between episodes, so it tends to 1/N);
``w``, the push-sum weight, last when push-sum runs. The in-process engine
packs only the rows some module visited this episode, an actor every row; the wire form
(``protocol.inbox``) sends the non-zero table entries. Columns mix independently, so which rows
are packed does not change the numbers of the others.
"""

from __future__ import annotations

from numba import njit

from world.actions import N_ACTIONS

__all__ = ["REWARD", "SETTLED", "WEIGHT", "count_index", "module_count", "pack", "table_blocks", "unpack",
           "vector_length"]

REWARD = 0
"""Index of the reward estimate."""

WEIGHT = -1
"""Index of the push-sum weight (when push-sum runs)."""


@njit(cache=True)
def vector_length(entries: int, push_sum: bool, counted: bool = False) -> int:
    """Length of a vector whose tables hold ``entries`` entries each (rows x 9, or 0 for the reward
    alone), with the count share if ``counted``."""
    return 1 + 2 * entries + (1 if counted else 0) + (1 if push_sum else 0)


@njit(cache=True)
def count_index(entries: int) -> int:
    """Index of the count share ``c`` in a vector whose tables hold ``entries`` entries each."""
    return 1 + 2 * entries


SETTLED = 0.01
"""A count share has settled once an episode's rounds move it by at most this fraction of itself."""


@njit(cache=True)
def module_count(before: float, share: float) -> float:
    """The N of agree-all's step that a module infers from its count share before and after this
    episode's rounds: 1 / share once the share has settled, else 0, so no step is taken while the
    estimate still moves (a share far below 1/N gives 1/share far above N, and one such step would
    set theta for good)."""
    if share > 0.0 and abs(share - before) <= SETTLED * share:
        return 1.0 / share
    return 0.0


@njit(cache=True)
def table_blocks(x, entries):
    """Views of the N and E blocks of ``x``, ``entries`` long each."""
    return x[1:1 + entries], x[1 + entries:1 + 2 * entries]


@njit(cache=True)
def pack(x, r, n_oa, e_oa, rows, n_rows) -> None:
    """Write reward ``r`` and the rows ``rows[:n_rows]`` of the (O, 9) tables n_oa, e_oa into ``x``."""
    x[REWARD] = r
    n_block, e_block = table_blocks(x, n_rows * N_ACTIONS)
    for u in range(n_rows):
        o = rows[u]
        for a in range(N_ACTIONS):
            n_block[u * N_ACTIONS + a] = n_oa[o, a]
            e_block[u * N_ACTIONS + a] = e_oa[o, a]


@njit(cache=True)
def unpack(x, rows, n_rows, n_hat, e_hat) -> None:
    """The table rows of ``x`` (packed on ``rows[:n_rows]``) back into the (O, 9) tables n_hat, e_hat."""
    n_block, e_block = table_blocks(x, n_rows * N_ACTIONS)
    for u in range(n_rows):
        o = rows[u]
        for a in range(N_ACTIONS):
            n_hat[o, a] = n_block[u * N_ACTIONS + a]
            e_hat[o, a] = e_block[u * N_ACTIONS + a]
