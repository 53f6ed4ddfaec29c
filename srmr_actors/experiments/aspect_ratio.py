"""``aspect-ratio``: how often learning ends stuck, against the height of the initial shape.

Centralized GAPS with pre-screened legal actions and no support signals (RunConfig's defaults) on
rectangles of the same module count, from a flat row to a tower: 15 modules (15x1, 5x3, 3x5, 1x15)
and 20 modules (20x1, 10x2, 5x4, 4x5, 2x10, 1x20). Each learned policy is tested 10 times; a trial
"ends stuck" when at least half of its test runs are stuck.
"""

from __future__ import annotations

from collections.abc import Sequence

from ..config import RunConfig
from .base import Condition, Experiment, Figure, Records, Report, Scale, Table, counted, fmt_mean_se, mean_se
from .figures import LinePanel, lines_png
from .summaries import gait_reference, stuck_stats

__all__ = ["EXPERIMENT", "SHAPES"]

#: module count -> rectangles from wide to tall
SHAPES: dict[int, tuple[str, ...]] = {
    15: ("15x1", "5x3", "3x5", "1x15"),
    20: ("20x1", "10x2", "5x4", "4x5", "2x10", "1x20"),
}


def conditions(scale: Scale, base: RunConfig) -> list[Condition]:
    return [Condition(shape, f"{n} modules, {shape}",
                      base.replace(shape=shape, learner="centralized", prescreen=True, support="off"),
                      tags={"modules": str(n), "shape": shape, "height": shape.split("x")[1]})
            for n, shapes in SHAPES.items() for shape in shapes]


def ends_stuck(n_stuck: int, runs: int) -> bool:
    return 2 * n_stuck >= runs


def report(conds: Sequence[Condition], records: Records, scale: Scale, planned: int) -> Report:
    runs = scale.test_runs
    rows = []
    summary: dict = {"conditions": {}}
    lines_stuck, lines_ends, lines_disp = {}, {}, {}
    for n in SHAPES:
        xs, sm, sse, em, ese, dm, dse = [], [], [], [], [], [], []
        gx, gs, gd = [], [], []
        for c in (c for c in conds if c.tags["modules"] == str(n)):
            recs = records[c.key]
            ends = [float(ends_stuck(r.n_stuck, runs)) for r in recs]
            g_disp, g_stuck = gait_reference(c.config, runs)
            rows.append((str(n), c.tags["shape"], c.tags["height"],
                         fmt_mean_se([r.n_stuck for r in recs], 1, planned),
                         f"{int(sum(ends))}/{len(recs)}" if recs else "—",
                         fmt_mean_se([r.displacement_mean for r in recs], 1),
                         fmt_mean_se([r.last_1000_mean for r in recs], 1),
                         f"{g_disp:.1f} ({g_stuck}/{runs})"))
            summary["conditions"][c.key] = {**stuck_stats(recs), "ends_stuck": int(sum(ends)),
                                            "gait_displacement": g_disp, "gait_stuck": g_stuck}
            gx.append(int(c.tags["height"]))
            gs.append(g_stuck)
            gd.append(g_disp)
            if recs:
                xs.append(int(c.tags["height"]))
                for (m, se), vals in ((mean_se([r.n_stuck for r in recs]), (sm, sse)),
                                      (mean_se(ends), (em, ese)),
                                      (mean_se([r.displacement_mean for r in recs]), (dm, dse))):
                    vals[0].append(m)
                    vals[1].append(se)
        lines_stuck[f"{n} modules"] = (xs, sm, sse)
        lines_ends[f"{n} modules"] = (xs, em, ese)
        lines_disp[f"{n} modules"] = (xs, dm, dse)
        lines_stuck[f"{n} modules, reference gait"] = (gx, gs, [0.0] * len(gx))
        lines_disp[f"{n} modules, reference gait"] = (gx, gd, [0.0] * len(gx))
    table = Table("aspect-ratio", f"Stuck test runs out of {runs}, trials that end stuck, and displacement, "
                  "against the initial shape", ("modules", "shape", "height", f"stuck / {runs}",
                                                "trials ending stuck", "test displacement", "learning reward",
                                                "reference gait (stuck)"), tuple(rows),
                  note=f"Centralized GAPS, pre-screened legal actions, no support signals, {scale.episodes:,} "
                       f"episodes x {scale.steps} steps, {counted(planned, 'trial')} per shape. A trial ends stuck when at "
                       f"least half of its {runs} test runs are stuck. Mean ± s.e. over trials.")
    fig = Figure("aspect-ratio", "Stuck test runs, share of trials ending stuck, and test displacement against "
                 "the initial height (mean ± s.e. over trials; the reference gait under the same rules for comparison)",
                 lines_png([LinePanel("stuck test runs", f"stuck / {runs}", lines_stuck, "initial height", True),
                            LinePanel("trials ending stuck", "share of trials", lines_ends, "initial height", True),
                            LinePanel("test displacement", "displacement", lines_disp, "initial height", True)],
                           title=f"Aspect ratio: centralized GAPS, {scale.episodes:,} episodes"))
    return Report((table,), (fig,), summary)


EXPERIMENT = Experiment(
    name="aspect-ratio",
    title="Stuck learning against the initial shape's height",
    description=__doc__.split("\n\n", 1)[1].strip(),
    conditions=conditions,
    report=report,
)
