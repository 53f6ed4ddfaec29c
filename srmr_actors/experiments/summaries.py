"""Helpers the experiments' reports share: curves over trials and per block, the reference gait, stuck statistics."""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from ..config import RunConfig
from ..engine.evaluate import evaluate_gait
from .base import TEST_SEED_OFFSET, Records, TrialRecord, mean_se

__all__ = ["block_cell", "block_edges", "block_label", "block_means", "curve_runs", "gait_reference", "horizon_columns",
           "midway", "minus_twin", "short", "stuck_stats"]


def curve_runs(records: Sequence[TrialRecord]) -> tuple[np.ndarray, np.ndarray]:
    """(episode per point, (trials, points) learning rewards) of a condition's finished trials."""
    if not records:
        return np.zeros(0), np.zeros((0, 0))
    return np.asarray(records[0].curve_episode), np.array([r.curve_reward for r in records])


def block_edges(episodes: int, blocks: int = 10) -> list[int]:
    """Episode boundaries of ``blocks`` equal blocks: block i is episodes edges[i]+1 .. edges[i+1]."""
    return [round(episodes * i / blocks) for i in range(blocks + 1)]


def block_label(start: int, end: int) -> str:
    """Episodes start+1 .. end as a table's row label: "1–10,000", or "25" for one episode."""
    return f"{end:,}" if end == start + 1 else f"{start + 1:,}–{end:,}"


def block_means(ends: Sequence[int], values: np.ndarray, edges: Sequence[int]) -> np.ndarray:
    """Mean reward per block of episodes (edges[i], edges[i+1]], from a curve of block means.

    ``ends`` is the last episode of each curve point, ``values`` (..., points) the mean reward of each
    point (a per-episode curve is ends 1, 2, ...). Points weigh by the episodes they cover, so the
    figure is the episodes' own mean wherever the edges fall on points' ends. NaN for a block the
    curve does not reach to its end."""
    ends = np.asarray(ends, dtype=np.int64)
    values = np.asarray(values, dtype=np.float64)
    widths = np.diff(ends, prepend=0)
    out = np.full((*values.shape[:-1], len(edges) - 1), np.nan)
    for i, (a, b) in enumerate(zip(edges[:-1], edges[1:])):
        inside = (ends > a) & (ends <= b)
        if ends.size and ends[-1] >= b and inside.any():
            out[..., i] = values[..., inside] @ widths[inside] / widths[inside].sum()
    return out


def block_cell(values: Sequence[float], signed: bool = False) -> str:
    """A table cell: the mean of ``values`` to 2 decimals (``signed``: a difference, +0.71 or −1.21),
    ± its standard error over several values (seeds spread more than one value shows), or a dash
    if there are none or one is missing (NaN)."""
    if not len(values) or np.isnan(values).any():
        return "—"
    m, se = mean_se(values)
    text = f"{m:+.2f}".replace("-", "−") if signed else f"{m:.2f}"
    return f"{text} ± {se:.2f}" if len(values) > 1 else text


def minus_twin(ends: Sequence[int], rewards: np.ndarray, twin: TrialRecord, blocks: int = 100) -> tuple[np.ndarray, np.ndarray]:
    """(last episode of each block, mean reward per block minus the twin's) over ``blocks`` equal blocks
    of the twin's episodes (at most one per point of its curve), cut where the curve stops."""
    edges = block_edges(twin.curve_episode[-1], min(blocks, len(twin.curve_episode)))
    gaps = block_means(ends, rewards, edges) - block_means(twin.curve_episode, twin.curve_reward, edges)
    reached = int(np.sum(~np.isnan(gaps)))
    return np.array(edges[1:reached + 1]), gaps[:reached]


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


def midway(records: Sequence[TrialRecord], horizon: int, window: int) -> tuple[int, int, int]:
    """Over the records' re-tests at ``horizon``: (runs stuck at horizon // 2 by ``window``, those of them
    that moved east at all by ``horizon``, those that moved at least one cell)."""
    flagged = moved = far = 0
    for r in records:
        again = r.horizons.get(horizon)
        if again is None or not again.midway or str(window) not in again.midway:
            continue
        for stuck, after in zip(again.midway[str(window)], again.after_midway):
            if stuck:
                flagged += 1
                moved += after > 0
                far += after >= 1
    return flagged, moved, far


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
