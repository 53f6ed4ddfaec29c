"""``compare-learners``: the thesis' comparison of centralized, local and agreement-based GAPS (ch. 5).

On 5x3 with pre-screened legal actions, in the in-process engine: centralized, local, agree-reward
and agree-all with synchronous metropolis agreement (K = 10 rounds, and K = 30 to show the gap
closing; with θ mixing, with the module count N given and agreed), then agree-all over Zenoh with asynchronous robust push-sum under exponential delays
(2 module processes, a shorter run: the actor engine is slower). Mean ± s.e. over the trials, and
each learner's paired difference to centralized by seed with its 95 % t-interval.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict

from ..config import AGREEING, RunConfig
from ..engine.evaluate import DETERMINISTIC
from .base import Condition, Experiment, Figure, Records, Report, Scale, Table, counted, fmt_mean_se, mean_se
from .figures import CurvePanel, curves_png
from .intervals import paired
from .summaries import curve_runs, gait_reference, horizon_columns, stuck_stats

__all__ = ["EXPERIMENT", "ZENOH_EPISODES", "ZENOH_DELAY", "NEIGHBORS_EPS", "NEIGHBORS_MAX_ROUNDS", "THETA_ROUNDS"]

#: episodes of the run over Zenoh, at most (the scale's episodes if fewer)
ZENOH_EPISODES = 150
#: the delay the shim puts on every agreement message of that run
ZENOH_DELAY = "exp:1ms"
#: nearest-neighbour averaging (which the thesis favours over pairwise exchanges; its weights and stopping
#: rule are our reading), run until a round moves the reward estimate by less than this ...
NEIGHBORS_EPS = 0.01
#: ... or for at most this many rounds
NEIGHBORS_MAX_ROUNDS = 100
#: theta rounds of the theta-mixing condition (the best of the short study in AGREEMENT.md)
THETA_ROUNDS = 1


def conditions(scale: Scale, base: RunConfig) -> list[Condition]:
    cfg = base.replace(shape="5x3", prescreen=True, support="off", agreement="metropolis", rounds=10)
    agree_all = cfg.replace(learner="agree-all", theta_rounds=0)
    conds = [Condition("centralized", "centralized", cfg.replace(learner="centralized")),
             Condition("local", "local", cfg.replace(learner="local")),
             Condition("agree-reward", "agree-reward (metropolis, K=10)",
                       cfg.replace(learner="agree-reward", theta_rounds=0)),
             Condition("agree-all", "agree-all (metropolis, K=10)", agree_all),
             Condition("agree-all-k30", "agree-all (metropolis, K=30)", agree_all.replace(rounds=30)),
             Condition("agree-all-neighbors-eps", f"agree-all (neighbors, stopped at ε={NEIGHBORS_EPS:g}, "
                                                  f"K≤{NEIGHBORS_MAX_ROUNDS})",
                       agree_all.replace(agreement="neighbors", agree_eps=NEIGHBORS_EPS, rounds=NEIGHBORS_MAX_ROUNDS)),
             Condition(f"agree-all-theta{THETA_ROUNDS}", f"agree-all (metropolis, K=10, θ mixing M={THETA_ROUNDS})",
                       agree_all.replace(theta_rounds=THETA_ROUNDS)),
             Condition(f"agree-all-theta{THETA_ROUNDS}-n-agreed",
                       f"agree-all (metropolis, K=10, θ mixing M={THETA_ROUNDS}, N agreed)",
                       agree_all.replace(theta_rounds=THETA_ROUNDS, module_count="agreed")),
             Condition("agree-all-alpha3", "agree-all (metropolis, K=10, α/3: step-size control)",
                       agree_all.replace(alpha=agree_all.alpha / 3))]
    zenoh = agree_all.replace(agreement="push-sum", mode="async", episodes=min(scale.episodes, ZENOH_EPISODES))
    conds.append(Condition("zenoh-async", f"agree-all over Zenoh (async push-sum, K=10, delay {ZENOH_DELAY})",
                           zenoh, tags={"engine": "actors", "delay": ZENOH_DELAY}))
    return conds


FIGURES = ("policy_tv", "final_lambda2", "deterministic", "theta_gap", "theta_spread")
"""The test figures of how far apart the modules' policies end, reported per learner."""


def _figure(values: list[float], digits: int | None, scale: float = 1.0) -> str:
    """A test figure's mean ± s.e. over the records that hold it ('—' if none does); ``digits`` None:
    three significant digits, for figures that span orders of magnitude."""
    values = [v * scale for v in values]
    if not values:
        return "—"
    if digits is None:
        mean, se = mean_se(values)
        return f"{mean:.3g} ± {se:.2g}"
    return fmt_mean_se(values, digits)


def report(conds: Sequence[Condition], records: Records, scale: Scale, planned: int) -> Report:
    runs = scale.test_runs
    gait, _ = gait_reference(conds[0].config, runs)
    horizons, head_h = horizon_columns(records, scale.steps, runs)
    central = mean_se([r.last_1000_mean for r in records[conds[0].key]])[0]
    final = {c.key: {r.seed: r.last_1000_mean for r in records[c.key]} for c in conds}
    rows, spread_rows, summary = [], [], {"conditions": {}, "reference_gait": gait, "centralized_reward": central}
    curves = {}
    for c in conds:
        recs = records[c.key]
        reward = [r.last_1000_mean for r in recs]
        rounds = [r.agree_rounds_mean if r.agree_rounds_mean is not None else c.config.rounds for r in recs]
        same_episodes = c.config.episodes == conds[0].config.episodes
        diff = paired(final[c.key], final[conds[0].key]) if c is not conds[0] and same_episodes else None
        ratio = diff.ratio if diff and diff.n > 1 else None
        share = f"{ratio[0]:.0%} ({ratio[1]:.0%} to {ratio[2]:.0%})" if ratio else \
            (f"{100 * mean_se(reward)[0] / central:.0f} %" if recs and central > 0 and same_episodes else "—")
        rows.append((c.label, f"{c.config.episodes:,}", fmt_mean_se(reward, 2, planned),
                     diff.words() if diff else ("(the reference)" if c is conds[0] else "—"), share,
                     fmt_mean_se([r.displacement_mean for r in recs], 2),
                     *(fmt_mean_se(h, 1) for h in horizons(recs)),
                     fmt_mean_se(rounds, 1) if c.config.learner in AGREEING and recs else "—"))
        kept = {f: [v for r in recs if (v := r.at_training_horizon(f)) is not None] for f in FIGURES}
        spread_rows.append((c.label, _figure(kept["policy_tv"], None), _figure(kept["deterministic"], 1, 100),
                            _figure(kept["theta_gap"], None), _figure(kept["theta_spread"], None),
                            _figure(kept["final_lambda2"], 3)))
        summary["conditions"][c.key] = {**stuck_stats(recs), "agree_rounds": rounds, **kept,
                                        "share_of_centralized": mean_se(reward)[0] / central if central else None,
                                        "paired_to_centralized": asdict(diff) if diff else None}
        if recs:
            curves[c.label] = curve_runs(recs)
    table = Table("compare-learners", "Learners on 5x3 (pre-screened): learning reward at the end, against "
                  f"centralized, test displacement and stuck test runs out of {runs}",
                  ("learner", "episodes", "reward, last 1,000 episodes",
                   "minus centralized, paired by seed (95 % t-interval)", "of centralized (95 % interval)",
                   "test displacement", *head_h, "agreement rounds per episode"),
                  tuple(rows), note=f"Mean ± s.e. over {counted(planned, 'planned trial')} per learner (seeds from the base "
                                    f"seed; n= when fewer finished); reference gait {gait:.2f}. The paired difference "
                                    "is over the seeds both learners finished, the share's interval is the "
                                    "difference's over centralized's mean (its own spread left out). The Zenoh "
                                    "run is shorter (the actor engine plays every turn as a message exchange), "
                                    "so it is not paired.")
    spread = Table("compare-learners-agreement", "How far apart the modules' policies end, in action "
                   "probabilities and in θ",
                   ("learner", "policy distance between modules (TV)",
                    f"deterministic test decisions (p ≥ {DETERMINISTIC:g}), %", "largest |θ_i − θ_j|",
                    "largest ‖θ_i − θ̄‖ / ‖θ̄‖", "|λ2| of W, final lattice"),
                   tuple(spread_rows),
                   note="Mean ± s.e. over the trials. Policy distance: at each test decision, the "
                        "total-variation distance between two modules' action distributions there, mean over "
                        "module pairs and decisions (0: one policy). Deterministic: the share of test decisions "
                        f"at which the deciding module put at least {DETERMINISTIC:g} on one action — where "
                        "policies are near-deterministic, tables far apart in θ still give a small TV. "
                        "|θ_i − θ_j|: over all module pairs (so over neighbours too) and entries of the final "
                        "tables; ‖θ_i − θ̄‖ / ‖θ̄‖: the largest relative distance of a module's table from the "
                        "mean table (Frobenius norms). |λ2|: second eigenvalue modulus of the agreement matrix "
                        "on the lattice the test runs end in (the rate at which a round shrinks disagreement "
                        "there).")
    fig = Figure("compare-learners", "Learning curves, mean ± s.e. over trials",
                 curves_png([CurvePanel("5x3, pre-screened", curves, reference=gait)],
                            title=f"compare-learners: {scale.episodes:,} episodes in-process, "
                                  f"{min(scale.episodes, ZENOH_EPISODES)} over Zenoh"))
    return Report((table, spread), (fig,), summary)


EXPERIMENT = Experiment("compare-learners", "Centralized, local and agreement-based GAPS",
                        __doc__.split("\n\n", 1)[1].strip(), conditions, report)
