"""Helpers the experiments' reports share: curves over trials, the reference gait, stuck statistics."""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from ..config import RunConfig
from ..evaluate import evaluate_gait
from .base import TEST_SEED_OFFSET, Records, TrialRecord, mean_se

__all__ = ["curve_runs", "gait_reference", "horizon_columns", "short", "stuck_stats"]


def curve_runs(records: Sequence[TrialRecord]) -> tuple[np.ndarray, np.ndarray]:
    """(episode per point, (trials, points) learning rewards) of a condition's finished trials."""
    if not records:
        return np.zeros(0), np.zeros((0, 0))
    return np.asarray(records[0].curve_episode), np.array([r.curve_reward for r in records])


def gait_reference(cfg: RunConfig, runs: int = 10) -> tuple[float, int]:
    """The reference gait's mean displacement and stuck runs under ``cfg``'s rules (seeded like the tests)."""
    ev = evaluate_gait(cfg, runs=runs, steps=cfg.steps, seed=TEST_SEED_OFFSET)
    return ev.mean, ev.n_stuck


def stuck_stats(records: Sequence[TrialRecord]) -> dict:
    """Numbers for summary.json: stuck runs and displacement, mean and s.e. over the trials."""
    stuck = [r.n_stuck for r in records]
    disp = [r.displacement_mean for r in records]
    learn = [r.last_1000_mean for r in records]
    m, se = mean_se(stuck)
    dm, dse = mean_se(disp)
    lm, lse = mean_se(learn)
    return {"trials": len(records), "stuck_mean": m, "stuck_se": se, "stuck_per_trial": stuck,
            "displacement_mean": dm, "displacement_se": dse, "last_1000_mean": lm, "last_1000_se": lse}


def short(label: str, width: int = 18) -> str:
    """A label broken into lines of about ``width`` characters, for axis ticks."""
    words, lines, line = label.split(), [], ""
    for w in words:
        if line and len(line) + 1 + len(w) > width:
            lines.append(line)
            line = w
        else:
            line = f"{line} {w}".strip()
    return "\n".join([*lines, line])


def horizon_columns(records: Records, steps: int, runs: int) -> tuple[Callable[[Sequence[TrialRecord]], list[list[int]]],
                                                                      tuple[str, ...]]:
    """Stuck counts per test horizon: the training horizon, then every longer one a retest has stored.

    Returns (records -> one list of stuck counts per horizon, column headers); a record not yet
    retested at a horizon is left out of that horizon's list."""
    longer = sorted({t for recs in records.values() for r in recs for t in r.horizons if t != steps})

    def counts(recs: Sequence[TrialRecord]) -> list[list[int]]:
        return [[r.n_stuck for r in recs]] + [[r.horizons[t].n_stuck for r in recs if t in r.horizons]
                                               for t in longer]

    return counts, tuple(f"stuck / {runs}, T = {t}" for t in (steps, *longer))
