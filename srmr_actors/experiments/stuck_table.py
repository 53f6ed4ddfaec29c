"""``stuck-table``: thesis Table 4.5 — stuck test runs of learned policies under exploration restrictions.

Centralized (basic) GAPS learns for the scale's episodes (100,000 at full scale); each learned policy
is tested ``test_runs`` times (10) and we count the runs that end stuck (docs/DESIGN.md §2). Rows: no extra
restrictions; pre-screened legal actions; pre-screened + 1-hop support; pre-screened + multi-hop
support, the support rows once per support rule (freeze, no-overhang). Columns: 15 modules (5x3) and
20 modules (5x4 and 4x5). One learning rate for every condition: nothing is tuned per condition.
"""

from __future__ import annotations

from collections.abc import Sequence

from ..config import RunConfig
from .base import Condition, Experiment, Figure, Records, Report, Scale, Table, fmt_mean_se
from .figures import CurvePanel, bars_png, curves_png
from .summaries import curve_runs, gait_reference, short, stuck_stats

__all__ = ["EXPERIMENT", "ROWS", "SHAPES"]

#: (module count, shape) columns of the table
SHAPES: tuple[tuple[int, str], ...] = ((15, "5x3"), (20, "5x4"), (20, "4x5"))
#: (key, label, config changes) rows of the table
ROWS: tuple[tuple[str, str, dict], ...] = (
    ("none", "no extra restrictions", {"prescreen": False, "support": "off"}),
    ("prescreen", "pre-screened legal actions", {"prescreen": True, "support": "off"}),
    ("1hop-freeze", "pre-screened + 1-hop support (freeze)",
     {"prescreen": True, "support": "1hop", "support_rule": "freeze"}),
    ("1hop-no-overhang", "pre-screened + 1-hop support (no-overhang)",
     {"prescreen": True, "support": "1hop", "support_rule": "no-overhang"}),
    ("multihop-freeze", "pre-screened + multi-hop support (freeze)",
     {"prescreen": True, "support": "multihop", "support_rule": "freeze"}),
    ("multihop-no-overhang", "pre-screened + multi-hop support (no-overhang)",
     {"prescreen": True, "support": "multihop", "support_rule": "no-overhang"}),
)


def conditions(scale: Scale, base: RunConfig) -> list[Condition]:
    return [Condition(f"{shape}-{key}", f"{label}, {n} modules ({shape})",
                      base.replace(shape=shape, learner="centralized", **changes),
                      tags={"row": key, "shape": shape, "modules": str(n)})
            for n, shape in SHAPES for key, label, changes in ROWS]


def report(conds: Sequence[Condition], records: Records, scale: Scale, planned: int) -> Report:
    by = {(c.tags["row"], c.tags["shape"]): c for c in conds}
    runs = scale.test_runs
    head = ["restriction"]
    for n, shape in SHAPES:
        head += [f"{n} modules ({shape}): stuck / {runs}", f"{shape}: displacement"]
    stuck_rows, learn_rows = [], []
    summary: dict = {"conditions": {}}
    for key, label, _ in ROWS:
        row, lrow = [label], [label]
        for _, shape in SHAPES:
            c = by[(key, shape)]
            recs = records[c.key]
            row += [fmt_mean_se([r.n_stuck for r in recs], 1, planned),
                    fmt_mean_se([r.displacement_mean for r in recs], 1)]
            g_disp, g_stuck = gait_reference(c.config, runs)
            lrow += [fmt_mean_se([r.last_1000_mean for r in recs], 1, planned), f"{g_disp:.1f} ({g_stuck}/{runs})"]
            summary["conditions"][c.key] = {**stuck_stats(recs), "gait_displacement": g_disp, "gait_stuck": g_stuck}
        stuck_rows.append(tuple(row))
        learn_rows.append(tuple(lrow))
    lhead = ["restriction"]
    for _, shape in SHAPES:
        lhead += [f"{shape}: learning reward, last 1000 episodes", f"{shape}: reference gait (stuck)"]
    tables = (
        Table("stuck-table", f"Stuck test runs out of {runs} (mean ± s.e. over trials) and mean displacement",
              tuple(head), tuple(stuck_rows),
              note=f"Centralized GAPS, {scale.episodes:,} episodes x {scale.steps} steps, {planned} trials per "
                   f"condition; each learned policy tested {runs} times (sampled as learned, T = {scale.steps}). "
                   "Displacement: the centre of mass' eastward displacement per test run, mean over trials ± s.e."),
        Table("stuck-table-learning", "Learning reward at the end, and the reference gait under the same rules",
              tuple(lhead), tuple(learn_rows),
              note="Reference gait: the hand-designed gait of world/gait.py under each row's rules, "
                   f"{runs} runs: mean displacement (stuck runs)."),
    )
    groups = [short(label) for _, label, _ in ROWS]
    stuck_series, disp_series = {}, {}
    for n, shape in SHAPES:
        s = [summary["conditions"][by[(key, shape)].key] for key, _, _ in ROWS]
        stuck_series[f"{n} modules ({shape})"] = ([v["stuck_mean"] for v in s], [v["stuck_se"] for v in s])
        disp_series[f"{n} modules ({shape})"] = ([v["displacement_mean"] for v in s],
                                                 [v["displacement_se"] for v in s])
    counts = sorted({len(records[c.key]) for c in conds})
    n_text = f"{counts[0]}" if len(counts) == 1 else f"{counts[0]}–{counts[-1]}"
    where = f"centralized GAPS, {scale.episodes:,} episodes, {n_text} of {planned} trials per bar"
    panels = []
    for n, shape in SHAPES:
        curves = {label: curve_runs(records[by[(key, shape)].key]) for key, label, _ in ROWS}
        ref, _ = gait_reference(by[("prescreen", shape)].config, runs)
        panels.append(CurvePanel(f"{n} modules ({shape})", curves, reference=ref))
    figures = (
        Figure("stuck-table", f"Stuck test runs out of {runs} per learned policy ({where}); whiskers: s.e.",
               bars_png(groups, stuck_series, title=f"Stuck test runs out of {runs} ({where})",
                        ylabel=f"stuck runs / {runs}", ymax=runs)),
        Figure("stuck-table-displacement", f"Mean test displacement of the learned policies ({where})",
               bars_png(groups, disp_series, title=f"Test displacement ({where})", ylabel="displacement")),
        Figure("stuck-table-curves", "Learning curves (mean ± s.e. over trials; dashed: reference gait, "
               "pre-screened, no support)", curves_png(panels, title=f"Learning curves, centralized GAPS, {scale.episodes:,} episodes")),
    )
    return Report(tables, figures, summary)


EXPERIMENT = Experiment(
    name="stuck-table",
    title="Stuck configurations under exploration restrictions (thesis Table 4.5)",
    description=__doc__.split("\n\n", 1)[1].strip(),
    conditions=conditions,
    report=report,
)
