"""``stuck-alpha``: does the stuck rate of Table 4.5's first two rows depend on the learning rate?

Centralized GAPS as in ``stuck-table`` (no extra restrictions; pre-screened legal actions) on 5x3 and
5x4, at the learning rates 0.01 and 0.02 (``stuck-table`` runs the default 0.002). Each learned policy
is tested 10 times at the training horizon; ``srmr experiment stuck-alpha --retest 500`` adds the
longer horizon from the stored policies (the thesis' local optima show there, not at T = 50).
"""

from __future__ import annotations

from collections.abc import Sequence

from ..config import RunConfig
from .base import Condition, Experiment, Figure, Records, Report, Scale, Table, counted, fmt_mean_se
from .figures import CurvePanel, curves_png
from .stuck_table import ROWS
from .summaries import curve_runs, horizon_columns, stuck_stats

__all__ = ["EXPERIMENT", "ALPHAS", "SHAPES"]

ALPHAS = (0.01, 0.02)
SHAPES = ("5x3", "5x4")
_ROWS = tuple(r for r in ROWS if r[0] in ("none", "prescreen"))


def conditions(scale: Scale, base: RunConfig) -> list[Condition]:
    return [Condition(f"{shape}-{key}-a{alpha:g}", f"{label}, {shape}, α = {alpha:g}",
                      base.replace(shape=shape, learner="centralized", alpha=alpha, **changes),
                      tags={"row": key, "shape": shape, "alpha": f"{alpha:g}"})
            for shape in SHAPES for key, label, changes in _ROWS for alpha in ALPHAS]


def report(conds: Sequence[Condition], records: Records, scale: Scale, planned: int) -> Report:
    runs = scale.test_runs
    horizons, head_h = horizon_columns(records, scale.steps, runs)
    rows, summary = [], {"conditions": {}}
    for c in conds:
        recs = records[c.key]
        rows.append((c.tags["row"], c.tags["shape"], c.tags["alpha"],
                     *(fmt_mean_se(h, 1, planned) for h in horizons(recs)),
                     fmt_mean_se([r.last_1000_mean for r in recs], 1, planned)))
        summary["conditions"][c.key] = stuck_stats(recs)
    table = Table("stuck-alpha", f"Stuck test runs out of {runs} against the learning rate",
                  ("restriction", "shape", "α", *head_h, "learning reward, last 1,000 episodes"), tuple(rows),
                  note=f"Centralized GAPS, {scale.episodes:,} episodes x {scale.steps} steps, {counted(planned, 'trial')} per "
                       f"condition; each learned policy tested {runs} times at each horizon T (no retraining). "
                       "Mean ± s.e. over trials.")
    panels = [CurvePanel(f"{shape}, {label}", {f"α = {c.tags['alpha']}": curve_runs(records[c.key])
                                               for c in conds if c.tags["shape"] == shape and c.tags["row"] == key})
              for shape in SHAPES for key, label, _ in _ROWS]
    fig = Figure("stuck-alpha-curves", "Learning curves against the learning rate (mean ± s.e. over trials)",
                 curves_png(panels, title=f"stuck-alpha: centralized GAPS, {scale.episodes:,} episodes"))
    return Report((table,), (fig,), summary)


EXPERIMENT = Experiment("stuck-alpha", "Stuck runs against the learning rate (Table 4.5, first two rows)",
                        __doc__.split("\n\n", 1)[1].strip(), conditions, report)
