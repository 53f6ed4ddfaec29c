"""``srmr experiment NAME``: the thesis' experiments, resumable, over the cores, with a report."""

from __future__ import annotations

import argparse
import contextlib
import sys
import time

from srmr_actors.experiments.base import SCALES
from srmr_actors.experiments.registry import experiment_names
from srmr_actors.files import holding

from .flags import add_cluster_flag, add_flags

__all__ = ["experiment", "register"]


def experiment(name: str, *, scale: str = "quick", trials: int | None = None, out: str | None = None,
               procs: int | None = None, seed: int = 0, alpha: float | None = None, report_only: bool = False,
               retest_steps: list[int] | None = None, quiet: bool = False, actor_trials: int = 1,
               cluster: str | None = None) -> int:
    """Plan, run what is not finished yet (unless ``report_only``), and write the report; return 0.

    With ``retest_steps`` nothing learns: the finished trials' stored policies are tested again at
    those horizons and the report gains their columns."""
    from tqdm import tqdm

    from srmr_actors.experiments import plan_experiment, retest, run_experiment, write_report
    from srmr_actors.experiments.base import counted

    if actor_trials < 1:
        raise ValueError(f"--actor-trials {actor_trials}: need at least 1")
    if cluster is not None:
        from srmr_actors.cluster import check_cluster

        if procs is not None or actor_trials != 1:
            raise ValueError("--procs and --actor-trials share out this machine's cores; with --cluster the "
                             "workers' threads decide how many trials run at once")
        check_cluster(cluster)
    out = out or f"results/experiments/{name}-{scale}"
    plan = plan_experiment(name, out=out, scale=scale, trials=trials, seed=seed, alpha=alpha)
    # a report alone only reads what a running sitting writes; anything else holds the directory
    with holding(plan.out) if retest_steps or not report_only else contextlib.nullcontext():
        if retest_steps:
            todo = len(plan.done) * len(retest_steps)
            with tqdm(total=todo, unit="test", desc=f"{name} retest", disable=quiet) as bar:
                ran = retest(plan, retest_steps, procs=procs, progress=bar.update)
            if not quiet:
                print(f"re-tested {ran} stored policies x horizons ({', '.join(map(str, retest_steps))} steps) "
                      f"in {plan.out}/")
            report_only = True
        pending = plan.pending
        if not quiet:
            print(f"{plan.experiment.name} at scale {plan.scale.name}: {counted(len(plan.conditions), 'condition')} x "
                  f"{counted(plan.trials_per_condition, 'trial')}, {len(plan.done)} finished, "
                  f"{0 if report_only else len(pending)} to run; results in {plan.out}/")
        if pending and not report_only:
            # episodes that trials cut short learned in earlier sittings count as done, not as speed
            bar = tqdm(total=plan.pending_episodes, initial=plan.resumed_episodes, unit="ep", unit_scale=True,
                       desc=name, disable=quiet, smoothing=0.02)
            start = time.perf_counter()
            kept = [len(plan.done)]

            def finished(record) -> None:
                kept[0] += 1
                if not quiet:
                    bar.write(f"{record.condition} trial {record.index}: stuck {record.n_stuck}/{record.test_runs}, "
                              f"displacement {record.displacement_mean:.2f}, {record.wall_time_s:.0f} s")

            try:
                with bar:
                    run_experiment(plan, procs=procs, progress=bar.update, on_trial=finished,
                                   actor_trials=actor_trials, cluster=cluster)
            except KeyboardInterrupt:
                print(f"{counted(kept[0], 'trial is', 'trials are')} finished and kept in {plan.out}/; "
                      "the same command resumes", file=sys.stderr)
                raise
            if not quiet:
                print(f"ran {counted(len(pending), 'trial')} in {time.perf_counter() - start:.0f} s")
        write_report(plan)
        if not quiet:
            print(f"report in {plan.out}/report.md")
        return 0


def _experiment(args: argparse.Namespace) -> int:
    return experiment(args.name, scale=args.scale, trials=args.trials, out=args.out, procs=args.procs,
                      seed=args.seed, alpha=args.alpha, report_only=args.report_only, retest_steps=args.retest,
                      quiet=args.quiet, actor_trials=args.actor_trials, cluster=args.cluster)


def _horizons(text: str) -> list[int]:
    try:
        steps = [int(t) for t in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: give step counts, e.g. 200,500") from None
    if not steps or min(steps) < 1:
        raise argparse.ArgumentTypeError(f"{text!r}: step counts must be positive")
    return steps


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``srmr experiment`` to the subcommands."""
    scales = ", ".join(f"{s.name} ({s.trials} x {s.episodes:,} episodes)" for s in SCALES.values())
    p = sub.add_parser("experiment", help="the thesis' experiments: resumable trials over the cores, tables, figures",
                       description="Run an experiment's trials (a finished trial is not run again) and write its "
                                   "report: report.md, tables as CSV, figures as PNG, trials.csv. Trial k of every "
                                   "condition learns with seed SEED+k and is tested with seed 1000000+SEED+k.")
    p.add_argument("name", choices=experiment_names(), help="the experiment")
    p.add_argument("--scale", choices=list(SCALES), default="quick",
                   help=f"trials x episodes per condition: {scales} (default: quick)")
    p.add_argument("--trials", type=int, default=None, help="trials per condition (default: the scale's)")
    p.add_argument("--out", default=None, help="results directory (default: results/experiments/NAME-SCALE)")
    p.add_argument("--procs", type=int, default=None, help="processes (default: one per core)")
    p.add_argument("--actor-trials", type=int, default=1, metavar="N",
                   help="trials over Zenoh run at once, each with a world and module processes of its own "
                        "(default: 1)")
    add_cluster_flag(p)
    add_flags(p, ("alpha", "seed"))
    p.add_argument("--report-only", action="store_true", help="run nothing; report the finished trials")
    p.add_argument("--retest", type=_horizons, default=None, metavar="T[,T...]",
                   help="learn nothing: test the finished trials' stored policies again for T timesteps each "
                        "(same test seeds) and report those horizons too")
    p.add_argument("--quiet", action="store_true", help="no progress bar or messages")
    p.set_defaults(func=_experiment)
