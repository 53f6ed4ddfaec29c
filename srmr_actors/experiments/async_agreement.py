"""``async-agreement``: what asynchrony, delay and loss do to distributed GAPS at the thesis' scale.

agree-all with theta mixing (the project's best fully distributed learner: K = 10 rounds on reward
and experience, then M = 1 round on theta) on 5x3 (pre-screened) learning over Zenoh with snapshot
activation and asynchronous robust push-sum agreement (2 module processes), under no shim, an
exponential delay of 1 ms mean on every agreement message, and 10 % loss of them, beside the
in-process synchronous learner (the same learner with metropolis agreement) with the same seeds,
on sequential turns and on the Zenoh runs' snapshot turns: the latter differs from the runs over
Zenoh in their asynchrony, their network and the agreement algorithm (metropolis against
push-sum), the former also in the turn model. Every
condition learns the scale's episodes (100,000 at full scale). Mean ± s.e. over the trials; each
trial's wall time (over every sitting, for a trial resumed from its checkpoint) is in its record.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..config import RunConfig
from .base import Condition, Experiment, Figure, Records, Report, Scale, Table, counted, fmt_mean_se
from .figures import CurvePanel, curves_png
from .summaries import (
    block_cell,
    block_edges,
    block_label,
    block_means,
    curve_runs,
    gait_reference,
    minus_twin,
    stuck_stats,
)

__all__ = ["EXPERIMENT", "SHIMS"]

SHIMS: tuple[tuple[str, str, str, float], ...] = (
    ("zenoh", "no shim", "0", 0.0),
    ("zenoh-delay", "exp:1ms delay", "exp:1ms", 0.0),
    ("zenoh-loss", "10 % loss", "0", 0.1),
)
"""(condition key, label, shim delay, shim loss) of the runs over Zenoh."""

TWIN = "in-process-snapshot"
"""The synchronous twin of the runs over Zenoh: their turns and learner, in process, without asynchrony."""


def conditions(scale: Scale, base: RunConfig) -> list[Condition]:
    cfg = base.replace(shape="5x3", prescreen=True, support="off", learner="agree-all", rounds=10, theta_rounds=1)
    in_process = cfg.replace(agreement="metropolis", mode="sync")
    conds = [Condition("in-process", "in process, sync metropolis, sequential", in_process),
             Condition(TWIN, "in process, sync metropolis, snapshot",
                       in_process.replace(activation="snapshot"))]
    zenoh = cfg.replace(agreement="push-sum", mode="async", activation="snapshot")
    for key, label, delay, loss in SHIMS:
        conds.append(Condition(key, f"Zenoh, async push-sum, snapshot, {label}", zenoh,
                               tags={"engine": "actors", "delay": delay, "loss": str(loss)}))
    return conds


def report(conds: Sequence[Condition], records: Records, scale: Scale, planned: int) -> Report:
    runs = scale.test_runs
    gait, _ = gait_reference(conds[0].config, runs)
    rows, summary, curves = [], {"conditions": {}, "reference_gait": gait}, {}
    for c in conds:
        recs = records[c.key]
        walls = [r.wall_time_s for r in recs]
        rows.append((c.label, f"{c.config.episodes:,}", fmt_mean_se([r.last_1000_mean for r in recs], 2, planned),
                     fmt_mean_se([r.displacement_mean for r in recs], 2), fmt_mean_se([r.n_stuck for r in recs], 1),
                     f"{np.mean(walls) / 60:.1f}" if walls else "—",
                     f"{c.config.episodes / np.mean(walls):.1f}" if walls else "—"))
        summary["conditions"][c.key] = {**stuck_stats(recs), "wall_time_s": walls}
        if recs:
            curves[c.label] = curve_runs(recs)
    table = Table("async-agreement", "agree-all with theta mixing on 5x3 over Zenoh (async push-sum, snapshot turns) under "
                  "delay and loss, beside the in-process synchronous learner",
                  ("condition", "episodes", "reward, last 1,000 episodes", "test displacement", f"stuck / {runs}",
                   "wall min / trial", "episodes / s"),
                  tuple(rows), note=f"Mean ± s.e. over {counted(planned, 'planned trial')} per condition (the same seeds in "
                                    f"every condition); reference gait {gait:.2f}.")
    fig = Figure("async-agreement", "Learning curves, mean ± s.e. over trials",
                 curves_png([CurvePanel("5x3, pre-screened", curves, reference=gait)],
                            title=f"async-agreement: {scale.episodes:,} episodes per trial"))
    return Report((table, _blocks_table(conds, records, scale)), (fig, *_versus_twin_figure(conds, records)), summary)


def _blocks_table(conds: Sequence[Condition], records: Records, scale: Scale) -> Table:
    """Mean reward per tenth of the episodes of each condition with finished trials, and each Zenoh
    condition minus the twin on the seeds both finished."""
    edges = block_edges(scale.episodes)
    per_seed = {c.key: {r.seed: block_means(r.curve_episode, r.curve_reward, edges) for r in records[c.key]}
                for c in conds if records[c.key]}
    shown = [c for c in conds if c.key in per_seed]
    twin = per_seed.get(TWIN, {})
    versus = [c for c in shown if c.tags.get("engine") == "actors" and c.key != TWIN]
    rows = []
    for i, (a, b) in enumerate(zip(edges[:-1], edges[1:])):
        means = [block_cell([m[i] for m in per_seed[c.key].values()]) for c in shown]
        gaps = [block_cell([per_seed[c.key][s][i] - twin[s][i] for s in sorted(per_seed[c.key].keys() & twin.keys())],
                           signed=True) for c in versus]
        rows.append((block_label(a, b), *means, *gaps))
    twin_label = next(c.label for c in conds if c.key == TWIN)
    return Table("async-agreement-blocks", f"Mean reward per block of {edges[1]:,} episodes",
                 ("episodes", *(c.label for c in shown), *(f"{c.label} − twin" for c in versus)), tuple(rows),
                 note=f"Mean (± s.e. where several seeds finished) over each condition's finished trials; "
                      f"\"− twin\": minus the synchronous twin ({twin_label}), over the seeds both finished.")


def _versus_twin_figure(conds: Sequence[Condition], records: Records) -> tuple[Figure, ...]:
    """Each finished Zenoh condition minus the twin per hundredth of the episodes, mean ± s.e. over the
    seeds both finished (no figure without such a pair)."""
    twin = {r.seed: r for r in records[TWIN]}
    curves = {}
    for c in conds:
        pairs = [(r, twin[r.seed]) for r in records[c.key] if c.tags.get("engine") == "actors" and r.seed in twin]
        if pairs:
            gaps = [minus_twin(r.curve_episode, r.curve_reward, t) for r, t in pairs]
            curves[f"{c.label} − twin"] = (gaps[0][0], np.array([g for _, g in gaps]))
    if not curves:
        return ()
    per = next(iter(curves.values()))[0][0]  # the first block's last episode: its length
    png = curves_png([CurvePanel(f"mean reward per block of {per:,} episodes, minus the twin's", curves,
                                 reference=0.0, reference_label="the twin", ylabel="reward − the twin's")],
                     title="async-agreement: against the synchronous twin")
    return (Figure("async-agreement-vs-twin", "Each Zenoh condition minus its synchronous twin (in process, "
                   "sync metropolis, snapshot), per block of episodes, mean ± s.e. over the seeds both finished",
                   png),)


EXPERIMENT = Experiment("async-agreement", "Asynchronous agreement over Zenoh at the thesis' scale",
                        __doc__.split("\n\n", 1)[1].strip(), conditions, report, twin=TWIN)
