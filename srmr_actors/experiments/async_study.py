"""``async-study``: what delay, loss and staleness cost learning with agreement, ten seeds a condition.

5x3 (pre-screened) learning in process with asynchronous agreement in virtual time (``srmr learn
--mode async``: K = 10 rounds, each module on its own clock, per-link delays and losses, 1 ms of
compute per round). agree-all with theta mixing (M = 1, metropolis): delay none, exp 1, 5 and
20 ms mean × loss 0, 10 and 30 % at staleness 2, and staleness 0, 1 and 8 at exp 5 ms; agree-reward
(its default theta mixing): delay none and exp 5 ms × loss 0 and 30 %. Each learner's control is
the same learner with synchronous agreement on the same seeds; agree-all at delay none and no loss
runs once more with a jittered round time (0.9–1.1 ms), the negative control of the hypothesis that
ties at one virtual instant, not asynchrony, lower that condition. For every condition: its reward over
the last 1,000 episodes, the paired difference from its control by seed with the 95 % t-interval,
and the stuck test runs (at the training horizon, and at T = 500 once ``--retest 500`` has run). For
each factor on its own (asynchrony, delay, loss, staleness): the per-seed mean over the conditions
that have it minus the mean over those that do not, paired by seed.
"""

from __future__ import annotations

from collections.abc import Sequence

from ..config import RunConfig, parse_delay
from .base import Condition, Experiment, Figure, Records, Report, Scale, Table, fmt_mean_se
from .figures import LinePanel, lines_png
from .intervals import Paired, mean_interval, paired
from .summaries import stuck_stats

__all__ = ["CONTRASTS", "EXPERIMENT", "contrasts"]

DELAYS = (("none", "0"), ("exp1ms", "exp:1ms"), ("exp5ms", "exp:5ms"), ("exp20ms", "exp:20ms"))
LOSSES = (0.0, 0.1, 0.3)
STALENESS = (0, 1, 8)
JITTERED = "uniform:0.9ms:1.1ms"
"""The tie-order control's round time: with no delay and a constant round time, every event of a round
happens at one virtual instant (docs/DESIGN.md §4)."""
CONTROLS = {"agree-all": "sync-agree-all", "agree-reward": "sync-agree-reward"}
"""Each learner's synchronous control condition."""


def _key(learner: str, delay: str, loss: float, staleness: int) -> str:
    return f"{learner.removeprefix('agree-')}-{delay}-loss{round(loss * 100)}-s{staleness}"


def _label(learner: str, spec: str, loss: float, staleness: int) -> str:
    return f"{learner}, delay {spec if spec != '0' else 'none'}, loss {loss:.0%}, staleness {staleness}"


def conditions(scale: Scale, base: RunConfig) -> list[Condition]:
    cfg = base.replace(shape="5x3", prescreen=True, support="off", rounds=10, agreement="metropolis")
    sync = {"agree-all": cfg.replace(learner="agree-all", theta_rounds=1), "agree-reward": cfg.replace(learner="agree-reward")}
    conds = [Condition(CONTROLS[name], f"{name}, synchronous (control)", c, tags={"learner": name, "control": "1"})
             for name, c in sync.items()]
    grid = [("agree-all", d, loss, 2) for d in DELAYS for loss in LOSSES]
    grid += [("agree-all", DELAYS[2], 0.0, s) for s in STALENESS]
    grid += [("agree-reward", d, loss, 2) for d in (DELAYS[0], DELAYS[2]) for loss in (0.0, 0.3)]
    for learner, (name, spec), loss, stale in grid:
        c = sync[learner].replace(mode="async", agree_delay=spec, agree_loss=loss, staleness=stale)
        conds.append(Condition(_key(learner, name, loss, stale), _label(learner, spec, loss, stale), c,
                               tags={"learner": learner, "delay": spec, "loss": str(loss), "staleness": str(stale)}))
    jittered = sync["agree-all"].replace(mode="async", agree_delay="0", round_time=JITTERED)
    conds.append(Condition("all-none-jittered-loss0-s2", f"{_label('agree-all', '0', 0.0, 2)}, round time {JITTERED} "
                           "(tie-order control)", jittered,
                           tags={"learner": "agree-all", "delay": "0", "loss": "0.0", "staleness": "2",
                                 "round_time": JITTERED}))
    return conds


def _stuck_at(recs, steps: int) -> list[int]:
    return [r.n_stuck if steps == r.config["steps"] else r.horizons[steps].n_stuck for r in recs
            if steps == r.config["steps"] or steps in r.horizons]


def report(conds: Sequence[Condition], records: Records, scale: Scale, planned: int) -> Report:
    runs = scale.test_runs
    final = {c.key: {r.seed: r.last_1000_mean for r in records[c.key]} for c in conds}
    rows, summary = [], {"conditions": {}}
    for c in conds:
        recs = records[c.key]
        control = CONTROLS[c.tags["learner"]]
        diff = paired(final[c.key], final[control]) if c.key != control else None
        ratio = diff.ratio if diff and diff.n > 1 else None
        stuck500 = _stuck_at(recs, 500)
        rows.append((c.label, str(len(recs)), fmt_mean_se([r.last_1000_mean for r in recs], 2, planned),
                     diff.words() if diff else "(the control)",
                     f"{ratio[0]:.1%} ({ratio[1]:.1%} to {ratio[2]:.1%})" if ratio else "—",
                     fmt_mean_se([r.n_stuck for r in recs], 1), fmt_mean_se(stuck500, 1) if stuck500 else "—"))
        summary["conditions"][c.key] = {**stuck_stats(recs), "stuck_T500": stuck500, "tags": dict(c.tags),
                                        **({"minus_control": diff.__dict__} if diff else {})}
    table = Table("async-study", "What delay, loss and staleness cost: asynchronous agreement in virtual time "
                  "against synchronous agreement, 5x3 pre-screened",
                  ("condition", "n", "reward, last 1,000 episodes", "minus its control, paired by seed (95 % t)",
                   "ratio to control (95 %)", f"stuck / {runs} at T = {scale.steps}", f"stuck / {runs} at T = 500"),
                  tuple(rows), note="Mean ± s.e. over the finished trials; the difference is the mean over seeds of "
                  "(condition − control) with its Student-t 95 % interval; 'indistinguishable' when the interval "
                  "holds 0. The ratio's interval divides the difference's by the control's mean.")
    effects = contrasts(final)
    summary["contrasts"] = {label: d.__dict__ for label, d in effects.items()}
    effect_table = Table("async-study-contrasts", "Each factor on its own: one set of conditions minus another, "
                         "averaged per seed over the conditions named, paired by seed",
                         ("contrast", "n", "difference, paired by seed (95 % t)"),
                         tuple((label, str(d.n), d.words()) for label, d in effects.items()),
                         note="A seed counts when it has finished every condition of both sides. The delay and "
                         "loss contrasts leave out delay none, whose loss-0 condition measures the order of "
                         "simultaneous events (the tie-order control).")
    return Report((table, effect_table), _figure(conds, final, scale), summary)


def _all(delays, losses, stale: int = 2) -> list[str]:
    return [_key("agree-all", d, loss, stale) for d in delays for loss in losses]


def _reward(delays, losses) -> list[str]:
    return [_key("agree-reward", d, loss, 2) for d in delays for loss in losses]


_DELAYED = ("exp1ms", "exp5ms", "exp20ms")
CONTRASTS = (
    ("agree-all: asynchrony, the 9 delayed conditions at staleness 2 − synchronous", _all(_DELAYED, LOSSES),
     [CONTROLS["agree-all"]]),
    ("agree-all: delay exp:5ms − exp:1ms, over loss 0, 10, 30 %", _all(["exp5ms"], LOSSES), _all(["exp1ms"], LOSSES)),
    ("agree-all: delay exp:20ms − exp:1ms, over loss 0, 10, 30 %", _all(["exp20ms"], LOSSES), _all(["exp1ms"], LOSSES)),
    ("agree-all: loss 10 % − 0, over delay exp:1, 5, 20 ms", _all(_DELAYED, [0.1]), _all(_DELAYED, [0.0])),
    ("agree-all: loss 30 % − 0, over delay exp:1, 5, 20 ms", _all(_DELAYED, [0.3]), _all(_DELAYED, [0.0])),
    ("agree-all: staleness 1 − 0, at exp:5ms, loss 0", _all(["exp5ms"], [0.0], 1), _all(["exp5ms"], [0.0], 0)),
    ("agree-all: staleness 2 − 0, at exp:5ms, loss 0", _all(["exp5ms"], [0.0], 2), _all(["exp5ms"], [0.0], 0)),
    ("agree-all: staleness 8 − 0, at exp:5ms, loss 0", _all(["exp5ms"], [0.0], 8), _all(["exp5ms"], [0.0], 0)),
    ("agree-reward: asynchrony, its 4 conditions − synchronous", _reward(["none", "exp5ms"], [0.0, 0.3]),
     [CONTROLS["agree-reward"]]),
    ("agree-reward: delay exp:5ms − none, over loss 0, 30 %", _reward(["exp5ms"], [0.0, 0.3]),
     _reward(["none"], [0.0, 0.3])),
    ("agree-reward: loss 30 % − 0, over delay none, exp:5ms", _reward(["none", "exp5ms"], [0.3]),
     _reward(["none", "exp5ms"], [0.0])),
)
"""(label, conditions, conditions): each factor's cost, the first set's per-seed mean minus the second's."""


def _mean_by_seed(final: dict, keys: Sequence[str]) -> dict[int, float]:
    """Each seed that finished every condition in ``keys``: its mean final reward over them."""
    seeds = set.intersection(*(set(final.get(k, {})) for k in keys))
    return {s: sum(final[k][s] for k in keys) / len(keys) for s in seeds}


def contrasts(final: dict) -> dict[str, Paired]:
    """Each of :data:`CONTRASTS` as a paired difference by seed (``final``: condition -> seed -> reward)."""
    return {label: paired(_mean_by_seed(final, a), _mean_by_seed(final, b)) for label, a, b in CONTRASTS}


def _figure(conds: Sequence[Condition], final: dict, scale: Scale) -> tuple[Figure, ...]:
    """Final reward against mean delay, one line per loss, 95 % interval bands; the control as a band."""
    lines = {}
    for loss in LOSSES:
        pts = [(c, 1000 * parse_delay(c.tags["delay"]).mean_s) for c in conds if c.tags.get("learner") == "agree-all"
               and c.tags.get("loss") == str(loss) and c.tags.get("staleness") == "2" and "round_time" not in c.tags
               and final[c.key]]
        if pts:
            lines[f"loss {loss:.0%}"] = _series([final[c.key] for c, _ in pts], [x for _, x in pts])
    control = final[CONTROLS["agree-all"]]
    if not lines:
        return ()
    xs = sorted({x for s in lines.values() for x in s[0]})
    if control:
        m, h = mean_interval(list(control.values()))
        lines["synchronous control"] = (xs, [m] * len(xs), [h] * len(xs))
    png = lines_png([LinePanel("agree-all with theta mixing, staleness 2", "reward, last 1,000 episodes", lines,
                               xlabel="mean delay of an agreement message (ms, virtual time)", bands=True)],
                    title=f"async-study: {scale.episodes:,} episodes per trial, mean and 95 % interval over seeds")
    return (Figure("async-study", "Final reward against mean delay, one line per loss (staleness 2), with 95 % "
                   "t-interval bands over seeds; the synchronous control as a band", png),)


def _series(per_seed: list[dict], xs: list[float]):
    ms, hs = zip(*(mean_interval(list(v.values())) for v in per_seed))
    return list(xs), list(ms), list(hs)


EXPERIMENT = Experiment("async-study", "The asynchrony study: delay, loss and staleness in virtual time, ten seeds",
                        __doc__.split("\n\n", 1)[1].strip(), conditions, report)
