"""``scaffolding``: basic GAPS against incremental growth and against a partially pre-specified policy.

Centralized GAPS with pre-screened legal actions and no support signals (RunConfig's defaults), for
6 (3x2), 15 (5x3) and 20 (5x4, 4x5) modules, all with the same total number of episodes:
- basic: learns on the final shape from the start;
- growth: starts as a 2x2 square and grows one row or column at a time, through rectangles, to the
  final shape (docs/DESIGN.md §3); each earlier stage gets a tenth of the episodes, the final shape the rest;
  the shared policy simply continues from stage to stage;
- pre-specified: the reference gait's rows for a random half of the observations the gait meets on
  the final shape are written into theta (strong preferences in the gait's order), either frozen
  (GAPS learns only the other rows) or free (they are only the starting point).
"""

from __future__ import annotations

from collections.abc import Sequence

from ..config import RunConfig
from .base import Condition, Experiment, Figure, Prespec, Records, Report, Scale, Table, counted, fmt_mean_se
from .figures import CurvePanel, curves_png
from .summaries import curve_runs, gait_reference, stuck_stats

__all__ = ["EXPERIMENT", "GROWTH", "METHODS", "STAGE_SHARE"]

#: final shape -> the rectangles it grows through, from a 2x2 square, one row or column at a time
GROWTH: dict[str, tuple[str, ...]] = {
    "3x2": ("2x2",),
    "5x3": ("2x2", "3x2", "3x3", "4x3"),
    "5x4": ("2x2", "3x2", "3x3", "4x3", "4x4"),
    "4x5": ("2x2", "2x3", "3x3", "3x4", "4x4"),
}
#: share of the episodes each growth stage before the final shape gets
STAGE_SHARE = 0.1
#: (key, label) of the methods compared
METHODS: tuple[tuple[str, str], ...] = (
    ("basic", "basic GAPS"),
    ("growth", "incremental growth from 2x2"),
    ("prespec-frozen", "pre-specified half of the gait, frozen"),
    ("prespec-free", "pre-specified half of the gait, free"),
)


def growth_spec(final: str, episodes: int) -> str:
    """The RunConfig.growth string: every stage before ``final`` gets STAGE_SHARE of the episodes."""
    per = max(1, int(episodes * STAGE_SHARE))
    return ",".join(f"{s}:{per}" for s in GROWTH[final])


def conditions(scale: Scale, base: RunConfig) -> list[Condition]:
    out = []
    for shape in GROWTH:
        n = base.replace(shape=shape).n_modules
        cfg = base.replace(shape=shape, learner="centralized", prescreen=True, support="off")
        for key, label in METHODS:
            c, spec = cfg, None
            if key == "growth":
                c = cfg.replace(growth=growth_spec(shape, cfg.episodes))
            elif key.startswith("prespec"):
                spec = Prespec(frozen=key == "prespec-frozen")
            out.append(Condition(f"{shape}-{key}", f"{label}, {n} modules ({shape})", c, spec,
                                 tags={"method": key, "shape": shape, "modules": str(n)}))
    return out


def report(conds: Sequence[Condition], records: Records, scale: Scale, planned: int) -> Report:
    by = {(c.tags["method"], c.tags["shape"]): c for c in conds}
    runs = scale.test_runs
    head = ["method"]
    for shape in GROWTH:
        n = by[("basic", shape)].tags["modules"]
        head += [f"{n} modules ({shape}): stuck / {runs}", f"{shape}: displacement", f"{shape}: learning reward"]
    rows = []
    summary: dict = {"conditions": {}}
    for key, label in METHODS:
        row = [label]
        for shape in GROWTH:
            c = by[(key, shape)]
            recs = records[c.key]
            row += [fmt_mean_se([r.n_stuck for r in recs], 1, planned),
                    fmt_mean_se([r.displacement_mean for r in recs], 1),
                    fmt_mean_se([r.last_1000_mean for r in recs], 1)]
            summary["conditions"][c.key] = stuck_stats(recs)
        rows.append(tuple(row))
    table = Table("scaffolding", f"Stuck test runs out of {runs}, test displacement and final learning reward "
                  "(mean ± s.e. over trials)", tuple(head), tuple(rows),
                  note=f"Centralized GAPS, pre-screened legal actions, no support signals, {scale.episodes:,} "
                       f"episodes x {scale.steps} steps in all (growth stages included), {counted(planned, 'trial')} per "
                       f"condition. Learning reward: mean over the last 1000 episodes (on the final shape).")
    panels = []
    for shape in GROWTH:
        basic = by[("basic", shape)]
        stage_ends, total = [], 0
        for _, eps in by[("growth", shape)].config.stages[:-1]:
            total += eps
            stage_ends.append(total)
        ref, _ = gait_reference(basic.config, runs)
        panels.append(CurvePanel(f"{basic.tags['modules']} modules ({shape}); dotted: growth stages",
                                 {label: curve_runs(records[by[(key, shape)].key]) for key, label in METHODS},
                                 reference=ref, marks=stage_ends))
    fig = Figure("scaffolding-curves", "Learning curves, mean ± s.e. over trials (dashed: reference gait; dotted: "
                 "ends of the growth stages, whose rewards are those of the smaller robot)",
                 curves_png(panels, title=f"Scaffolding: centralized GAPS, {scale.episodes:,} episodes"))
    return Report((table,), (fig,), summary)


EXPERIMENT = Experiment(
    name="scaffolding",
    title="Scaffolding: incremental growth and partially pre-specified policies",
    description=__doc__.split("\n\n", 1)[1].strip(),
    conditions=conditions,
    report=report,
)
