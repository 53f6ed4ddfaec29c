"""``async-agreement``: what asynchrony, delay and loss do to distributed GAPS at the thesis' scale.

agree-all with theta mixing (the project's best fully distributed learner: K = 10 rounds on reward
and experience, then M = 1 round on theta) on 5x3 (pre-screened) learning over Zenoh with snapshot
activation and asynchronous robust push-sum agreement (2 module processes), under no shim, an
exponential delay of 1 ms mean on every agreement message, and 10 % loss of them, beside the
in-process synchronous learner (the same learner with metropolis agreement) with the same seeds,
on sequential turns and on the Zenoh runs' snapshot turns: the latter differs from the runs over
Zenoh only in their asynchrony and their network, the former also in the turn model. Every
condition learns the scale's episodes (100,000 at full scale). Mean ± s.e. over the trials; each
trial's wall time (over every sitting, for a trial resumed from its checkpoint) is in its record.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..config import RunConfig
from .base import Condition, Experiment, Figure, Records, Report, Scale, Table, counted, fmt_mean_se
from .figures import CurvePanel, curves_png
from .summaries import curve_runs, gait_reference, stuck_stats

__all__ = ["EXPERIMENT", "SHIMS"]

SHIMS: tuple[tuple[str, str, str, float], ...] = (
    ("zenoh", "no shim", "0", 0.0),
    ("zenoh-delay", "exp:1ms delay", "exp:1ms", 0.0),
    ("zenoh-loss", "10 % loss", "0", 0.1),
)
"""(condition key, label, shim delay, shim loss) of the runs over Zenoh."""


def conditions(scale: Scale, base: RunConfig) -> list[Condition]:
    cfg = base.replace(shape="5x3", prescreen=True, support="off", learner="agree-all", rounds=10, theta_rounds=1)
    in_process = cfg.replace(agreement="metropolis", mode="sync")
    conds = [Condition("in-process", "in process, sync metropolis, sequential", in_process),
             Condition("in-process-snapshot", "in process, sync metropolis, snapshot",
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
                     f"{np.mean(walls) / 60:.1f}" if walls else "-",
                     f"{c.config.episodes / np.mean(walls):.1f}" if walls else "-"))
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
    return Report((table,), (fig,), summary)


EXPERIMENT = Experiment("async-agreement", "Asynchronous agreement over Zenoh at the thesis' scale",
                        __doc__.split("\n\n", 1)[1].strip(), conditions, report)
