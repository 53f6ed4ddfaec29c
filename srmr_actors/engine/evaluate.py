"""Testing a learned policy or the reference gait: displacement, stuck runs, frames (docs/DESIGN.md §2)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from world import Lattice, Shape, reference_action, rollout
from world.actions import N_ACTIONS
from world.episode import STUCK_WINDOW, Rollout, is_stuck

from ..config import AGREEING, RunConfig
from ..learning.agreement import second_eigenvalue
from ..learning.convergence import theta_agreement
from ..learning.gaps import decide, exp_table
from ..streams import module_rng, world_rng

__all__ = ["Evaluation", "evaluate_policy", "evaluate_gait", "policy_chooser", "DETERMINISTIC", "MIDWAY_WINDOWS"]

DETERMINISTIC = 0.99
"""The probability of its likeliest action above which a decision counts as deterministic."""
MIDWAY_WINDOWS = (10, 50, 100, 200)
"""Windows of the stuck test checked at half the horizon, against what the run did after it."""


@dataclass(frozen=True)
class Evaluation:
    """Per-run displacement and stuck flags of a batch of test runs."""

    displacement: np.ndarray
    stuck: np.ndarray
    last: Rollout
    policy_tv: float = float("nan")
    """Between-module policy distance: at each test decision, the total-variation distance between two
    modules' action distributions there, mean over module pairs and decisions (nan for one shared table)."""
    final_lambda2: float = float("nan")
    """|lambda_2| of the agreement matrix on the lattice each run ends in, mean over the runs (the
    matrix an agreeing learner mixes with after such an episode; nan for learners that do not agree)."""
    deterministic: float = float("nan")
    """Share of the test decisions at which the deciding module put at least DETERMINISTIC on one action:
    where it does, two policies far apart in theta can still be close in TV."""
    theta_gap: float = float("nan")
    """Agreement measured on theta itself: the largest |theta_i - theta_j| over module pairs and entries
    (nan for one shared table)."""
    theta_spread: float = float("nan")
    """... and the largest relative distance of a module's table from the mean table,
    ||theta_i - mean theta|| / ||mean theta|| (Frobenius norms; nan for one shared table)."""
    midway: dict[int, np.ndarray] | None = None
    """Whether "stuck" means stuck: per window W of MIDWAY_WINDOWS that fits, which runs were stuck at
    T // 2 by that window (no eastward progress over the W steps before it) ..."""
    after_midway: np.ndarray | None = None
    """... and how far each run's centre of mass moved east from T // 2 to T."""

    @property
    def mean(self) -> float:
        return float(self.displacement.mean())

    @property
    def stderr(self) -> float:
        n = len(self.displacement)
        return float(self.displacement.std(ddof=1) / np.sqrt(n)) if n > 1 else 0.0

    @property
    def n_stuck(self) -> int:
        return int(self.stuck.sum())

    def summary(self) -> str:
        return (f"displacement {self.mean:.3f} ± {self.stderr:.3f} (s.e., {len(self.displacement)} runs), "
                f"stuck {self.n_stuck}/{len(self.stuck)}")


def policy_chooser(theta: np.ndarray, prescreen: bool, rngs: list[np.random.Generator],
                   spread: list[float] | None = None, top: list[float] | None = None) -> Callable:
    """Sample as learned: module i uses its own row table (or the shared one) and its own stream.

    With ``spread``, every decision also appends the mean pairwise total-variation distance between
    the modules' action distributions at that observation and mask (per-module tables only); with
    ``top``, the deciding module's probability of its likeliest action."""
    expt = exp_table(theta)
    probs = np.empty(N_ACTIONS)
    all_legal = np.ones(N_ACTIONS, dtype=np.bool_)
    pairs = np.triu_indices(theta.shape[0], 1)

    def choose(i: int, obs: int, mask: np.ndarray) -> int:
        g = 0 if theta.shape[0] == 1 else i
        used = mask if prescreen else all_legal
        if spread is not None and theta.shape[0] > 1:
            logits = np.where(used, theta[:, obs], -np.inf)
            p = np.exp(logits - logits.max(axis=1, keepdims=True))
            p /= p.sum(axis=1, keepdims=True)
            spread.append(float(0.5 * np.abs(p[pairs[0]] - p[pairs[1]]).sum(axis=1).mean()))
        a = int(decide(theta, expt, g, obs, used, rngs[i].random(), probs))
        if top is not None:
            top.append(float(probs.max()))
        return a

    return choose


def _runs(shape: Shape, cfg: RunConfig, make_chooser: Callable, runs: int, steps: int, seed: int,
          spread: list[float] | None = None, top: list[float] | None = None,
          theta: np.ndarray | None = None) -> Evaluation:
    disp, stuck, lam, coms = [], [], [], []
    last = None
    wrng = world_rng(seed)
    rngs = [module_rng(seed, i) for i in range(shape.n)]
    choose = make_chooser(rngs)
    for _ in range(runs):
        lattice = Lattice(shape.cells, shape.terrain, support=cfg.support, support_rule=cfg.support_rule)
        last = rollout(lattice, choose, steps, wrng)
        disp.append(last.reward)
        stuck.append(steps > STUCK_WINDOW and last.stuck)  # shorter runs have no last-10-steps window
        coms.append(last.com_x)
        if cfg.learner in AGREEING:
            lam.append(second_eigenvalue(cfg.agreement, last.frames[-1]))
    gap, _, rel = theta_agreement(theta) if theta is not None else (float("nan"),) * 3
    mid = steps // 2
    midway = {w: np.array([is_stuck(c[:mid + 1], w) for c in coms]) for w in MIDWAY_WINDOWS if mid > w}
    moved = np.array([c[-1] - c[mid] for c in coms]) if midway else None
    return Evaluation(np.array(disp), np.array(stuck), last, float(np.mean(spread)) if spread else float("nan"),
                      float(np.mean(lam)) if lam else float("nan"),
                      float(np.mean(np.array(top) >= DETERMINISTIC)) if top else float("nan"), gap, rel,
                      midway or None, moved)


def evaluate_policy(theta: np.ndarray, cfg: RunConfig, *, runs: int = 10, steps: int | None = None,
                seed: int = 0, shape: Shape | None = None) -> Evaluation:
    """``runs`` test episodes of a learned policy (T steps, or ``steps`` when asked)."""
    shape = shape or cfg.final_shape
    if theta.shape[0] not in (1, shape.n):
        raise ValueError(f"policy has {theta.shape[0]} tables; shape {shape.name} has {shape.n} modules")
    spread: list[float] = []
    top: list[float] = []
    return _runs(shape, cfg, lambda rngs: policy_chooser(theta, cfg.prescreen, rngs, spread, top), runs,
                 steps or cfg.steps, seed, spread, top, theta)


def evaluate_gait(cfg: RunConfig, *, runs: int = 10, steps: int | None = None, seed: int = 0,
              shape: Shape | None = None) -> Evaluation:
    """The reference gait under the same world rules."""
    return _runs(shape or cfg.final_shape, cfg, lambda rngs: (lambda i, o, m: reference_action(o, m)), runs,
                 steps or cfg.steps, seed)

