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
from ..engine.evaluate import MIDWAY_WINDOWS
from .base import Condition, Experiment, Figure, Records, Report, Scale, Table, counted, fmt_mean_se, mean_se
from .figures import CurvePanel, LinePanel, bars_png, curves_png, lines_png
from .summaries import curve_runs, gait_reference, horizon_columns, midway, short, stuck_stats

__all__ = ["EXPERIMENT", "ROWS", "SHAPES", "THESIS_TABLE_4_5", "THESIS_COLUMNS"]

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

#: Table 4.5 of Varshavskaya (2007): mean stuck test runs out of 10 (± s.e.), 10 trials of 100,000
#: episodes, by restriction (our row keys) and by the table's three columns as its text prints them
THESIS_TABLE_4_5: dict[str, tuple[str, str, str]] = {
    "none": ("1.2 ± 0.4", "10 ± 0.0", "9.9 ± 0.1"),
    "prescreen": ("3.8 ± 0.6", "8.8 ± 0.6", "9.5 ± 0.4"),
    "1hop-freeze": ("0.8 ± 0.2", "9.9 ± 0.1", "7.6 ± 0.7"),
    "multihop-freeze": ("0.3 ± 0.3", "4.7 ± 1.0", "1.3 ± 0.3"),
}
#: our guess at which of our shapes each column is: the table's header says only "15 modules" and
#: "20 modules" above three columns, so the two 20-module columns may be other configurations
THESIS_COLUMNS: tuple[str, str, str] = ("5x3", "5x4", "4x5")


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
    horizons, head_h = horizon_columns(records, scale.steps, runs)
    hrows = []
    for key, label, _ in ROWS:
        row = [label]
        for n, shape in SHAPES:
            row += [fmt_mean_se(h, 1) for h in horizons(records[by[(key, shape)].key])]
            thesis = THESIS_TABLE_4_5.get(key)
            row.append(thesis[THESIS_COLUMNS.index(shape)] if thesis else "")
        hrows.append(tuple(row))
    hhead = ["restriction"]
    for n, shape in SHAPES:
        hhead += [f"{shape}: {h.split(', ')[1]}" for h in head_h] + [f"{shape}: thesis Table 4.5"]
    tables = (
        Table("stuck-table-horizons", f"Stuck test runs out of {runs} at longer test horizons, beside the thesis' "
              "Table 4.5", tuple(hhead), tuple(hrows),
              note="The same stored policies tested again at each horizon T with their own test seeds (no "
                   "retraining). Thesis: Varshavskaya (2007), Table 4.5 (10 trials x 100,000 episodes, each policy "
                   "tested 10 times; its test horizon is not stated in the text we have). The column mapping is "
                   "uncertain: the table's header reads only '15 modules' and '20 modules' above three columns; "
                   "we place them under 5x3, 5x4 and 4x5. Its 1-hop and multi-hop rows are set beside our "
                   "'freeze' rule (a module lacking support only NOPs)."),
        Table("stuck-table", f"Stuck test runs out of {runs} (mean ± s.e. over trials) and mean displacement",
              tuple(head), tuple(stuck_rows),
              note=f"Centralized GAPS, {scale.episodes:,} episodes x {scale.steps} steps, {counted(planned, 'trial')} per "
                   f"condition; each learned policy tested {runs} times (sampled as learned, T = {scale.steps}). "
                   "Displacement: the centre of mass' eastward displacement per test run, mean over trials ± s.e."),
        Table("stuck-table-learning", "Learning reward at the end, and the reference gait under the same rules",
              tuple(lhead), tuple(learn_rows),
              note="Reference gait: the hand-designed gait of world/gait.py under each row's rules, "
                   f"{runs} runs: mean displacement (stuck runs)."),
    )
    tables += _midway_tables(conds, records, by, runs * planned)
    groups = [short(label) for _, label, _ in ROWS]
    stuck_series, disp_series = {}, {}
    for n, shape in SHAPES:
        s = [summary["conditions"][by[(key, shape)].key] for key, _, _ in ROWS]
        stuck_series[f"{n} modules ({shape})"] = ([v["stuck_mean"] for v in s], [v["stuck_se"] for v in s])
        disp_series[f"{n} modules ({shape})"] = ([v["displacement_mean"] for v in s],
                                                 [v["displacement_se"] for v in s])
    counts = sorted({len(records[c.key]) for c in conds})
    n_text = f"{counts[0]}" if len(counts) == 1 else f"{counts[0]}–{counts[-1]}"
    where = f"centralized GAPS, {scale.episodes:,} episodes, {n_text} of {counted(planned, 'trial')} per bar"
    panels = []
    for n, shape in SHAPES:
        curves = {label: curve_runs(records[by[(key, shape)].key]) for key, label, _ in ROWS}
        ref, _ = gait_reference(by[("prescreen", shape)].config, runs)
        panels.append(CurvePanel(f"{n} modules ({shape})", curves, reference=ref))
    steps_all = [int(h.rsplit("= ", 1)[1]) for h in head_h]
    hpanels = []
    for n, shape in SHAPES:
        lines = {}
        for key, label, _ in ROWS:
            stats = [mean_se(h) for h in horizons(records[by[(key, shape)].key])]
            lines[short(label, 40).replace("\n", " ")] = (steps_all, [m for m, _ in stats], [se for _, se in stats])
        hpanels.append(LinePanel(f"{n} modules ({shape})", f"stuck runs / {runs}", lines, "test horizon T (steps)"))
    figures = (
        Figure("stuck-table-horizons", f"Stuck test runs out of {runs} against the test horizon, the same stored "
               "policies (mean ± s.e. over trials)", lines_png(hpanels, title=f"Stuck runs against the test horizon "
                                                                      f"({where})")),
        Figure("stuck-table", f"Stuck test runs out of {runs} per learned policy ({where}); whiskers: s.e.",
               bars_png(groups, stuck_series, title=f"Stuck test runs out of {runs} ({where})",
                        ylabel=f"stuck runs / {runs}", ymax=runs)),
        Figure("stuck-table-displacement", f"Mean test displacement of the learned policies ({where})",
               bars_png(groups, disp_series, title=f"Test displacement ({where})", ylabel="displacement")),
        Figure("stuck-table-curves", "Learning curves (mean ± s.e. over trials; dashed: reference gait, "
               "pre-screened, no support)", curves_png(panels, title=f"Learning curves, centralized GAPS, {scale.episodes:,} episodes")),
    )
    return Report(tables, figures, summary)


def _midway_tables(conds, records, by, runs: int) -> tuple[Table, ...]:
    """Whether a run flagged stuck stays stuck: runs stuck at T / 2 of the longest re-test horizon T that
    holds the midway figures, and how many of them moved east again by T (per row; per window, over all)."""
    kept = [t for recs in records.values() for r in recs for t, a in r.horizons.items() if a.midway]
    if not kept:
        return ()
    horizon = max(kept)
    mid = horizon // 2

    def cell(recs, window: int) -> str:
        flagged, moved, far = midway(recs, horizon, window)
        return f"{flagged}: {moved} moved, {far} by ≥ 1 cell" if flagged else "0"

    rows = []
    for key, label, _ in ROWS:
        rows.append((label, *(cell(records[by[(key, shape)].key], MIDWAY_WINDOWS[0]) for _, shape in SHAPES)))
    every = [r for c in conds for r in records[c.key]]
    wrows = []
    for w in MIDWAY_WINDOWS:
        flagged, moved, far = midway(every, horizon, w)
        share = f"{moved / flagged:.0%}, {far / flagged:.0%}" if flagged else "—"
        wrows.append((str(w), str(flagged), str(moved), str(far), share))
    return (
        Table("stuck-table-midway", f"Runs stuck at T = {mid:,} (10-step window) and what they did by T = "
              f"{horizon:,}", ("restriction", *(f"{shape}: stuck at {mid:,}, of {runs} runs" for _, shape in SHAPES)),
              tuple(rows), note=f"The stored policies' re-tests at T = {horizon:,}: a run is stuck at {mid:,} if its "
              f"centre of mass made no eastward progress over steps {mid - MIDWAY_WINDOWS[0]:,}–{mid:,}; moved: "
              f"it was further east at {horizon:,} than at {mid:,}; by ≥ 1 cell: by at least one column of the "
              "lattice. The same run is followed, so no two test streams are compared."),
        Table("stuck-table-windows", f"How long a window makes stuck mean stuck: runs stuck at T = {mid:,} by each "
              f"window, over every condition, and how many moved again by T = {horizon:,}",
              ("window W (steps)", f"stuck at {mid:,}", f"moved by {horizon:,}", "moved ≥ 1 cell",
               "share moved, ≥ 1 cell"), tuple(wrows),
              note=f"Stuck at {mid:,} by window W: no eastward progress of the centre of mass over the W steps "
                   f"before step {mid:,}."),
    )


EXPERIMENT = Experiment(
    name="stuck-table",
    title="Stuck configurations under exploration restrictions (thesis Table 4.5)",
    description=__doc__.split("\n\n", 1)[1].strip(),
    conditions=conditions,
    report=report,
)
