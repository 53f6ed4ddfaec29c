"""A hand-designed eastward gait, the yardstick for learned policies (docs/DESIGN.md §2).

A module decides from its own Moore observation (``obs & 255``; the support bit 256 is
ignored) and its legal mask only: no state, no position, no randomness. The rule is a
preference table: each entry is an action plus cells that must be solid (``#``) or free
(``.``); the module takes the first entry whose condition holds and whose action is legal,
else NOP. ``preference_order(obs)`` gives the table row of one observation, so the gait is
an ``obs -> preference order`` table that a policy table can copy.

The entries make a tread in the spirit of Butler et al.: modules climb the west face, roll
onto the top, cross it eastwards, roll over the east edge and slide down the east face.
Because every module runs it at once, in random order, the rule must also repair what
that does to the shape (overhangs, dangling arms, flat rows on the ground), which a bare
tread cannot do. The order was found by searching over preference lists and then removing
every condition that did not help. In order, with the share of moves each entry made over
5x3 and 3x5 episodes:

1. ``S`` always (11%): fall. Slide down a face whenever a rail lets you: descending the east
   face, and letting overhangs and climbers that cannot go on settle. This keeps the robot
   low and compact, so no long cantilevers or towers form.
2. ``E`` always (46%): the tread's top run. Slide east along the row below, or along a ceiling
   above, or into a gap in your row.
3. ``W`` if NW solid and SE free (rare): a module at the east end of a ledge slides back west
   under it, filling the cell under the ledge so that the ledge does not become an arm.
4. ``NE`` if N free (13%): roll over the east neighbour onto its top (the west-face corner,
   or a step up).
5. ``SE`` always (14%): roll over the east edge, down the east face.
6. ``N`` if E free and S solid (2%): at the east foot of a taller west neighbour, which can
   happen on the ground where a rail under you is missing, climb back up its face.
7. ``SW`` always (3%): a module dangling off its west neighbour's face with nothing below
   tucks under it (falling, like 1).
8. ``NE`` always (4%): with something above, roll up round the north neighbour's corner.
9. ``NW`` if E free (1%): the east tip of a flat row on the ground cannot slide
   (ground is no rail), so it climbs back onto its west neighbour and rides east again.
10. ``N`` if W free (5%): climb the west face along the east neighbours.

Measured over seeds 0..49 (T = 50, mean ± std of the eastward displacement): 5x3 15.3 ± 1.3,
3x5 14.2 ± 1.3, 5x4 15.0 ± 1.1, 4x5 14.3 ± 1.2, all without a stuck run.
"""

from __future__ import annotations

import numpy as np

from .actions import ACTIONS
from .observation import N_MOORE

__all__ = ["reference_action", "preference_order", "PREFERENCES"]

#: (action, cells that must be solid, cells that must be free), first legal entry wins.
PREFERENCES: tuple[tuple[str, str, str], ...] = (
    ("S", "", ""),
    ("E", "", ""),
    ("W", "NW", "SE"),
    ("NE", "", "N"),
    ("SE", "", ""),
    ("N", "S", "E"),
    ("SW", "", ""),
    ("NE", "", ""),
    ("NW", "", "E"),
    ("N", "", "W"),
)


def _bits(names: str) -> int:
    """Moore bits of direction names: bit k-1 for action k."""
    return sum(1 << (ACTIONS.index(d) - 1) for d in names.split())


_TABLE = tuple((ACTIONS.index(a), _bits(solid), _bits(free)) for a, solid, free in PREFERENCES)


def preference_order(obs: int) -> tuple[int, ...]:
    """The actions this observation's row tries, best first (NOP, 0, when none is legal)."""
    moore = obs & (N_MOORE - 1)
    order: list[int] = []
    for a, solid, free in _TABLE:
        if moore & solid == solid and not moore & free and a not in order:
            order.append(a)
    return tuple(order)


def reference_action(obs: int, mask: np.ndarray) -> int:
    """The first legal action of ``preference_order(obs)``, else NOP."""
    moore = obs & (N_MOORE - 1)
    for a, solid, free in _TABLE:
        if mask[a] and moore & solid == solid and not moore & free:
            return a
    return 0
