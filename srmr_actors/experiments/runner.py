"""Running an experiment: plan its trials, skip the finished ones, run the rest over the cores, report.

Layout of an experiment's directory::

    experiment.json           what was asked: experiment, scale, trials, base config, conditions
    sessions.json             one entry per invocation that ran trials: start, wall time, procs or cluster, trials run
    <condition>/trial-007.npz the learned policy (written first)
    <condition>/trial-007.json the trial's record (written last, atomically: its presence means finished)
    <condition>/trial-007.T500.json   a re-test of the stored policy at another horizon (``retest``)
    trials.csv, curves.csv    every finished trial, and its downsampled learning curve
    <table>.csv, <figure>.png, summary.json, report.md   the report over the finished trials
    <condition>/trial-007-run/ an actor trial's run directory (checkpoints, metrics.csv): a trial
                              cut short goes on from it, and the report shows it as under way

A trial whose record is present, readable and of the same config is not run again; a record of a
different config is refused (use another directory), never silently overwritten.
"""

from __future__ import annotations

import json
import os
import platform
import time
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, replace
from datetime import UTC, datetime, timedelta
from pathlib import Path

import numpy as np

from ..actors.launcher import learn_over_zenoh, resumable_episodes
from ..actors.metrics import read_metrics
from ..cluster.bundle import unpack
from ..config import RunConfig, same_setup
from ..engine.blocks import train
from ..engine.evaluate import Evaluation, evaluate_policy
from ..engine.trials import pool_map, spawn_map
from ..files import write_atomic, write_csv, write_json
from ..policy import load_policy, save_policy
from ..provenance import code_version
from .base import (
    FIGURES,
    RECORD_VERSION,
    SCALES,
    TEST_SEED_OFFSET,
    Condition,
    Experiment,
    Figure,
    Report,
    Retest,
    Scale,
    Table,
    Trial,
    TrialRecord,
    counted,
)
from .prespecified import prespecified_policy
from .registry import get_experiment
from .summaries import block_cell, block_edges, block_label, block_means, minus_twin

__all__ = ["Plan", "downsample", "plan_experiment", "retest", "run_experiment", "run_trial", "wall_time",
           "write_report"]


@dataclass(frozen=True)
class Plan:
    """An experiment's trials at a scale, and which of them have already finished in ``out``."""

    experiment: Experiment
    scale: Scale
    out: Path
    trials_per_condition: int
    base: RunConfig
    conditions: tuple[Condition, ...]
    trials: tuple[Trial, ...]
    """In run order: trial 0 of every condition, then trial 1, ... so partial results stay balanced."""
    done: Mapping[tuple[str, int], TrialRecord]

    @property
    def pending(self) -> list[Trial]:
        return [t for t in self.trials if (t.condition.key, t.index) not in self.done]

    @property
    def pending_episodes(self) -> int:
        return sum(t.config.episodes for t in self.pending)

    @property
    def resumed_episodes(self) -> int:
        """Of ``pending_episodes``, those that actor trials cut short will not learn again."""
        return sum(resumable_episodes(_run_dir(self.out, t)) for t in self.pending if _on_actors(t))

    def records(self) -> dict[str, list[TrialRecord]]:
        """Finished records per condition key, in trial order."""
        return {c.key: [self.done[(c.key, i)] for i in range(self.trials_per_condition) if (c.key, i) in self.done]
                for c in self.conditions}

    def command(self) -> str:
        """The command that plans (and resumes) this experiment."""
        extra = ""
        if self.base.alpha != RunConfig().alpha:
            extra += f" --alpha {self.base.alpha:g}"
        if self.base.seed:
            extra += f" --seed {self.base.seed}"
        return (f"srmr experiment {self.experiment.name} --scale {self.scale.name} "
                f"--trials {self.trials_per_condition}{extra} --out {self.out}")


def plan_experiment(name: str, *, out: str | Path, scale: str | Scale = "quick", trials: int | None = None,
                    seed: int = 0, alpha: float | None = None) -> Plan:
    """The trials of experiment ``name`` at ``scale``; reads ``out`` to find those already finished."""
    experiment = get_experiment(name)
    if isinstance(scale, str):
        if scale not in SCALES:
            raise ValueError(f"scale {scale!r}: use one of {', '.join(SCALES)}")
        scale = SCALES[scale]
    n = scale.trials if trials is None else trials
    if n < 1:
        raise ValueError(f"trials {n}: need at least 1")
    if seed < 0 or seed + n > TEST_SEED_OFFSET:
        raise ValueError(f"seed {seed} with {n} trials: learning seeds must stay in 0..{TEST_SEED_OFFSET - 1}, "
                         f"below the test seeds")
    base = RunConfig(episodes=scale.episodes, steps=scale.steps, seed=seed,
                     **({} if alpha is None else {"alpha": alpha}))
    conditions = tuple(experiment.conditions(scale, base))
    keys = [c.key for c in conditions]
    if len(set(keys)) != len(keys):
        raise ValueError(f"experiment {name} has repeated condition keys: {sorted(k for k in keys if keys.count(k) > 1)}")
    trial_list = []
    for index in range(n):
        for c in conditions:
            cfg = c.config.replace(seed=seed + index)
            trial_list.append(Trial(experiment.name, c, index, cfg, TEST_SEED_OFFSET + cfg.seed, scale.test_runs,
                                    min(scale.curve_points, cfg.episodes)))
    out = Path(out)
    done = {}
    for t in trial_list:
        record = _load_record(out, t)
        if record is not None:
            done[(t.condition.key, t.index)] = record
    return Plan(experiment, scale, out, n, base, conditions, tuple(trial_list), done)


def _record_path(out: Path, trial: Trial) -> Path:
    return out / trial.condition.key / f"{trial.stem}.json"


def _load_record(out: Path, trial: Trial) -> TrialRecord | None:
    """The trial's finished record, None when absent or unreadable (it then runs again)."""
    path = _record_path(out, trial)
    if not path.is_file() or not path.with_suffix(".npz").is_file():
        return None
    try:
        record = TrialRecord.from_dict(json.loads(path.read_text()))
    except (ValueError, TypeError, json.JSONDecodeError):
        return None
    if record.version != RECORD_VERSION:
        return None
    wanted = json.loads(json.dumps(trial.identity()))
    if not same_setup(record.identity(), wanted):
        changed = sorted(k for k in wanted if record.identity().get(k) != wanted[k])
        raise ValueError(f"{path} holds a trial of another setup (differs in {', '.join(changed)}); "
                         f"give another --out, or remove that directory to start over")
    return replace(record, horizons=_load_retests(out, trial))


def _retest_path(out: Path, trial: Trial, steps: int) -> Path:
    return out / trial.condition.key / f"{trial.stem}.T{steps}.json"


def _load_retests(out: Path, trial: Trial) -> dict[int, Retest]:
    """The trial's stored re-tests by horizon; one of another test seed or count is ignored."""
    found = {}
    for path in sorted((out / trial.condition.key).glob(f"{trial.stem}.T*.json")):
        try:
            r = Retest.from_dict(json.loads(path.read_text()))
        except (KeyError, TypeError, ValueError):
            continue
        if (r.test_seed, r.test_runs) == (trial.test_seed, trial.test_runs) and path == _retest_path(out, trial, r.steps):
            found[r.steps] = r
    return found


def downsample(rewards: np.ndarray, points: int) -> tuple[np.ndarray, np.ndarray]:
    """(last episode of each block, mean reward per block) over ``points`` equal blocks of episodes."""
    rewards = np.asarray(rewards, dtype=np.float64)
    points = max(1, min(points, len(rewards)))
    edges = np.linspace(0, len(rewards), points + 1).round().astype(np.int64)
    sums = np.add.reduceat(rewards, edges[:-1])
    return edges[1:], sums / np.diff(edges)


def run_trial(trial: Trial, out: str | Path, progress: Callable[[int], None] | None = None) -> TrialRecord:
    """Learn, test the learned policy, write the policy and then the record (atomically)."""
    start = time.perf_counter()
    cfg = trial.config
    theta0 = frozen = None
    earlier = 0.0  # an actor trial resumed from its checkpoint: the earlier sittings' time
    if trial.condition.prespec is not None:
        theta0, frozen = prespecified_policy(cfg, trial.condition.prespec, seed=cfg.seed)
    if _on_actors(trial):
        if theta0 is not None:
            raise ValueError(f"condition {trial.condition.key}: the actor engine starts from zero policies")
        result = learn_over_zenoh(cfg, _run_dir(Path(out), trial),
                                  delay=trial.condition.tags.get("delay", "0"),
                                  loss=float(trial.condition.tags.get("loss", 0.0)), progress=progress)
        earlier = float(result.world.get("resumed_s", 0.0))
    else:
        result = train(cfg, theta0=theta0, frozen=frozen, progress=progress)
    test = evaluate_policy(result.theta, cfg, runs=trial.test_runs, steps=cfg.steps, seed=trial.test_seed)
    episodes, rewards = downsample(result.rewards, trial.curve_points)
    record = TrialRecord(
        **trial.identity(), **_test_fields(test),
        last_1000_mean=float(result.rewards[-min(1000, len(result.rewards)):].mean()),
        curve_episode=[int(e) for e in episodes], curve_reward=[float(r) for r in rewards],
        wall_time_s=earlier + time.perf_counter() - start, finished=datetime.now(UTC).isoformat(timespec="seconds"),
        code=code_version(),
        agree_rounds_mean=float(result.agree_rounds.mean()) if hasattr(result, "agree_rounds") else None)
    path = _record_path(Path(out), trial)
    save_policy(path.with_suffix(".npz"), result.theta, cfg)
    write_json(path, record.to_dict())
    return record


def _test_fields(test: Evaluation) -> dict:
    """What a trial record and a re-test keep of a test (nan figures, for one shared table or no
    agreement, as None)."""
    return {"n_stuck": test.n_stuck, "stuck": [bool(s) for s in test.stuck],
            "displacement": [float(d) for d in test.displacement], "displacement_mean": test.mean,
            "policy_tv": _finite_or_none(test.policy_tv), "final_lambda2": _finite_or_none(test.final_lambda2),
            "deterministic": _finite_or_none(test.deterministic), "theta_gap": _finite_or_none(test.theta_gap),
            "theta_spread": _finite_or_none(test.theta_spread),
            "midway": None if test.midway is None else {str(w): [bool(s) for s in v] for w, v in test.midway.items()},
            "after_midway": None if test.after_midway is None else
            [float(m) for m in test.after_midway], "figures": FIGURES}


def _finite_or_none(value: float) -> float | None:
    return None if np.isnan(value) else float(value)


def _run_dir(out: Path, trial: Trial) -> Path:
    """An actor trial's run directory (checkpoints, metrics.csv): kept when it is cut short."""
    return out / trial.condition.key / f"{trial.stem}-run"


def _retest_one(trial: Trial, out: str, steps: int, progress: Callable[[int], None]) -> Retest:
    """Test the trial's stored policy for ``steps`` timesteps with its own test seed; write the result."""
    path = _retest_path(Path(out), trial, steps)
    theta, cfg = load_policy(path.parent / f"{trial.stem}.npz")
    test = evaluate_policy(theta, cfg, runs=trial.test_runs, steps=steps, seed=trial.test_seed)
    result = Retest(steps=steps, test_seed=trial.test_seed, test_runs=trial.test_runs, **_test_fields(test),
                    code=code_version(), finished=datetime.now(UTC).isoformat(timespec="seconds"))
    write_json(path, result.to_dict())
    progress(1)
    return result


def retest(plan: Plan, horizons: list[int], *, procs: int | None = None,
           progress: Callable[[int], None] | None = None) -> int:
    """Test every finished trial's stored policy again at each horizon T (same test seed, no retraining).

    A re-test already stored is not run again; returns how many ran. At the training horizon the
    re-test repeats the record's own test (the same seed and policy): a check, and the between-module
    policy distance for records written before it was kept."""
    if any(t < 1 for t in horizons):
        raise ValueError(f"retest horizons {horizons}: need positive step counts")
    todo = [(t, str(plan.out), steps) for t in plan.trials if (t.condition.key, t.index) in plan.done
            for steps in horizons if _needs_test(plan.done[(t.condition.key, t.index)], steps)]
    notify = progress or (lambda n: None)
    procs = max(1, min(procs or os.cpu_count() or 1, len(todo) or 1))
    if procs == 1:
        for args in todo:
            _retest_one(*args, notify)
    elif todo:
        pool_map(_retest_one, todo, procs=procs, progress=notify, on_result=lambda r: None)
    return len(todo)


def _needs_test(record: TrialRecord, steps: int) -> bool:
    """No re-test at this horizon yet, or one kept before the test figures it would give now."""
    again = record.horizons.get(steps)
    return again is None or again.figures < FIGURES


def _on_actors(trial: Trial) -> bool:
    """Conditions tagged engine=actors learn over Zenoh (world and module processes of their own)."""
    return trial.condition.tags.get("engine") == "actors"


def _worker(trial: Trial, out: str, progress: Callable[[int], None]) -> TrialRecord:
    return run_trial(trial, out, progress=progress)


def _describe(plan: Plan) -> dict:
    return {"experiment": plan.experiment.name, "title": plan.experiment.title, "scale": asdict(plan.scale),
            "trials": plan.trials_per_condition, "base": plan.base.to_dict(), "command": plan.command(),
            "code": code_version(),
            "conditions": [{"key": c.key, "label": c.label, "config": c.config.to_dict(),
                            "prespec": asdict(c.prespec) if c.prespec else None, "tags": dict(c.tags)}
                           for c in plan.conditions]}


def _sessions(out: Path) -> list[dict]:
    try:
        return list(json.loads((out / "sessions.json").read_text()))
    except (OSError, ValueError):
        return []


def wall_time(out: str | Path) -> float:
    """Seconds of wall time spent running trials in ``out``, over every session."""
    return float(sum(s.get("elapsed_s", 0.0) for s in _sessions(Path(out))))


def run_experiment(plan: Plan, *, procs: int | None = None, progress: Callable[[int], None] | None = None,
                   on_trial: Callable[[TrialRecord], None] | None = None, actor_trials: int = 1,
                   cluster: str | None = None) -> list[TrialRecord]:
    """Run the plan's pending trials, ``procs`` processes at a time (default: one per core), then its
    actor trials, ``actor_trials`` at a time (each a world and module processes of its own). With
    ``cluster`` (a Dask scheduler's address) every pending trial is instead one task there, and the
    records land here as the trials end.

    Every trial writes its own files as it finishes, so an interrupted run loses only the trials
    under way; the session (its wall time) is recorded in ``sessions.json`` even then."""
    if actor_trials < 1:
        raise ValueError(f"actor trials {actor_trials}: need at least 1")
    pending = [t for t in plan.pending if not _on_actors(t)]
    on_actors = [t for t in plan.pending if _on_actors(t)]  # they start processes: not inside a pool worker
    out = plan.out
    write_json(out / "experiment.json", _describe(plan))
    procs = max(1, min(procs or os.cpu_count() or 1, len(pending) or 1))
    notify = progress or (lambda n: None)
    finished: list[TrialRecord] = []

    started, clock = datetime.now(UTC), time.perf_counter()
    n_pending = len(pending) + len(on_actors)
    slot = len(_sessions(out))

    def session(running: bool) -> None:
        """This invocation's entry in sessions.json, kept current as trials finish (readable mid-run)."""
        if not n_pending:
            return
        sessions = _sessions(out)[:slot]
        sessions.append({"started": started.isoformat(timespec="seconds"),
                         "elapsed_s": round(time.perf_counter() - clock, 1), "procs": None if cluster else procs, "cluster": cluster,
                         "actor_trials": actor_trials, "trials_run": len(finished),
                         "trials_pending_at_start": n_pending, "running": running,
                         "cpu_count": os.cpu_count(), "machine": platform.platform(), "processor": _processor()})
        write_json(out / "sessions.json", sessions)

    def done(record: TrialRecord) -> None:
        finished.append(record)
        session(running=True)
        if on_trial is not None:
            on_trial(record)

    try:
        session(running=True)
        if cluster is not None:
            _on_cluster(cluster, plan.pending, out, progress=notify, on_result=done)
            return finished
        if procs == 1:
            for t in pending:
                done(run_trial(t, out, progress=notify))
        elif pending:
            pool_map(_worker, [(t, str(out)) for t in pending], procs=procs, progress=notify, on_result=done)
        if actor_trials > 1 and len(on_actors) > 1:
            spawn_map(_worker, [(t, str(out)) for t in on_actors], procs=actor_trials, progress=notify, on_result=done)
        else:
            for t in on_actors:
                done(run_trial(t, out, progress=notify))
    finally:
        session(running=False)
    return finished


def _on_cluster(address: str, trials: list[Trial], out: Path, *, progress: Callable[[int], None],
                on_result: Callable[[TrialRecord], None]) -> None:
    """Each trial as one task at ``address``, run in a directory of the worker's as it would be here
    (an actor trial from the run directory it left here, if cut short); its files come back here,
    the record last, as at home."""
    from ..cluster import Task, cluster_map

    def landed(k: int, record: TrialRecord, files: dict) -> None:
        path = _record_path(out, trials[k]).relative_to(out).as_posix()
        unpack({name: data for name, data in files.items() if name != path}, out)
        write_atomic(out / path, files[path])
        on_result(record)

    tasks = [Task.resumable(_worker, (t, "."), out, _run_dir(Path(""), t).as_posix()) if _on_actors(t)
             else Task(_worker, (t, ".")) for t in trials]
    cluster_map(address, tasks, progress=progress, on_result=landed)


def _processor() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor()


def _trial_columns(plan: Plan) -> dict[str, list]:
    conds = {c.key: c for c in plan.conditions}
    rows = [r for recs in plan.records().values() for r in recs]
    tag_names = sorted({k for c in plan.conditions for k in c.tags})
    cols: dict[str, list] = {name: [] for name in (
        "condition", "label", *tag_names, "trial", "seed", "test_seed", "n_stuck", "test_runs",
        "displacement_mean", "last_1000_mean", "wall_time_s", "shape", "learner", "episodes", "steps", "alpha",
        "prescreen", "support", "support_rule", "growth", "prespec_fraction", "prespec_frozen", "finished")}
    for r in rows:
        c, cfg = conds[r.condition], r.config
        values = {"condition": r.condition, "label": c.label, "trial": r.index, "seed": r.seed,
                  "test_seed": r.test_seed, "n_stuck": r.n_stuck, "test_runs": r.test_runs,
                  "displacement_mean": r.displacement_mean, "last_1000_mean": r.last_1000_mean,
                  "wall_time_s": round(r.wall_time_s, 1), "finished": r.finished,
                  "prespec_fraction": r.prespec["fraction"] if r.prespec else "",
                  "prespec_frozen": r.prespec["frozen"] if r.prespec else "",
                  **{k: c.tags.get(k, "") for k in tag_names},
                  **{k: cfg[k] for k in ("shape", "learner", "episodes", "steps", "alpha", "prescreen", "support",
                                         "support_rule", "growth")}}
        for k, column in cols.items():
            column.append(values[k])
    return cols


def _curve_columns(plan: Plan) -> dict[str, list]:
    cols: dict[str, list] = {"condition": [], "trial": [], "episode": [], "reward": []}
    for key, recs in plan.records().items():
        for r in recs:
            cols["condition"] += [key] * len(r.curve_episode)
            cols["trial"] += [r.index] * len(r.curve_episode)
            cols["episode"] += r.curve_episode
            cols["reward"] += r.curve_reward
    return cols


def _hms(seconds: float) -> str:
    m, s = divmod(round(seconds), 60)
    h, m = divmod(m, 60)
    return f"{h} h {m:02d} min {s:02d} s" if h else f"{m} min {s:02d} s"


def _timing(sessions: list[dict], records: Mapping[str, list[TrialRecord]]) -> str:
    """Wall time of the recorded sessions, the span of the finished trials, and their summed time."""
    recs = [r for v in records.values() for r in v]
    if not recs:
        return "No trial has finished yet."
    wall = sum(x.get("elapsed_s", 0.0) for x in sessions)
    ends = [datetime.fromisoformat(r.finished) for r in recs]
    starts = [e - timedelta(seconds=r.wall_time_s) for e, r in zip(ends, recs)]
    first, last = min(starts), max(ends)
    # the machines the sessions ran on (a run may span several); none recorded: not this one's
    local = [x for x in sessions if not x.get("cluster")]
    clusters = sorted({x["cluster"] for x in sessions if x.get("cluster")})
    machines = sorted({f"{x.get('cpu_count', '?')} cores, {x.get('processor') or 'unknown processor'}"
                       for x in local}) + [f"the Dask cluster at {c}" for c in clusters]
    where = f"on {'; '.join(machines)}" if machines else "(machine not recorded)"
    procs = ", ".join(str(p) for p in sorted({x.get("procs") for x in local if x.get("procs")})) or "?"
    notes = []
    killed = sum(bool(x.get("running")) for x in sessions[:-1])  # a later session started: these were killed
    if killed:
        notes.append(f"{killed} ended by a kill, timed to the last trial it finished")
    if sessions and sessions[-1].get("running"):
        notes.append("the last is still running")
    running = f" ({'; '.join(notes)})" if notes else ""
    workers = f"{procs} process{'' if procs == '1' else 'es'}"  # "1", or the counts of several sessions: "1, 2"
    if clusters:
        workers = f"{workers} and the cluster's workers" if local else "the cluster's workers"
    at_once = sorted({x.get("actor_trials", 1) for x in sessions})
    if max(at_once, default=1) > 1:  # a trial's wall time is its own, under what ran beside it
        workers += f", Zenoh trials {' or '.join(map(str, at_once))} at once"
    recorded = (f"{_hms(wall)} over {len(sessions)} recorded session(s){running}, {workers}" if sessions
                else "no session recorded (one is under way, or ran with an older runner)")
    return (f"Wall time {where}: {recorded}; the finished "
            f"trials ran from "
            f"{first:%Y-%m-%d %H:%M} to {last:%H:%M} UTC ({_hms((last - first).total_seconds())} wall clock, "
            f"gaps between sessions included) and took {_hms(sum(r.wall_time_s for r in recs))} of trial "
            f"time in all.")


@dataclass(frozen=True)
class UnderWay:
    """An actor trial cut short or still running: what its run directory holds so far."""

    trial: Trial
    rewards: np.ndarray
    """Learning reward per episode so far (its metrics.csv)."""
    wall_s: float
    """The episodes' wall time so far, over every sitting."""


def _under_way(plan: Plan) -> list[UnderWay]:
    found = []
    for t in plan.pending:
        metrics = read_metrics(_run_dir(plan.out, t)) if _on_actors(t) else None
        if metrics and metrics.episodes:
            found.append(UnderWay(t, metrics.rewards, metrics.wall_s))
    return found


def _under_way_lines(plan: Plan, records: Mapping[str, list[TrialRecord]], under_way: list[UnderWay]) -> list[str]:
    lines = ["## Under way", "",
             "Actor trials cut short or still running (the same command goes on from their checkpoints):", "",
             "| condition | trial | episodes so far | reward, last 1,000 episodes so far | wall time so far | episodes / s "
             "| left at that rate |",
             "|---|---|---|---|---|---|---|"]
    for u in under_way:
        tail = u.rewards[-min(1000, len(u.rewards)):].mean()
        rate = len(u.rewards) / u.wall_s
        left = (u.trial.config.episodes - len(u.rewards)) / rate
        lines.append(f"| {u.trial.condition.label} | {u.trial.index} | {len(u.rewards):,} of "
                     f"{u.trial.config.episodes:,} | {tail:.2f} | {_hms(u.wall_s)} | {rate:.1f} | {_hms(left)} |")
    return [*lines, "", *_under_way_blocks(plan, records, under_way), "Their curves so far are in the last figure below.", ""]


def _twins(plan: Plan, records: Mapping[str, list[TrialRecord]]) -> dict[int, TrialRecord]:
    """The experiment's twin condition's finished trials by seed; empty without a twin."""
    return {r.seed: r for r in records.get(plan.experiment.twin or "", [])}


def _under_way_blocks(plan: Plan, records: Mapping[str, list[TrialRecord]], under_way: list[UnderWay]) -> list[str]:
    """Per seed, mean reward per tenth of the episodes so far: the trials under way beside the
    finished trials of the same seed and, where the twin of that seed has finished, each trial under
    way minus the twin; the last block cut where every column has its episodes."""
    twins = _twins(plan, records)
    lines = []
    for seed in sorted({u.trial.config.seed for u in under_way}):
        mine = [u for u in under_way if u.trial.config.seed == seed]
        finished = [(c.label, r) for c in plan.conditions for r in records[c.key] if r.seed == seed]
        reach = max(len(u.rewards) for u in mine)
        edges = [e for e in block_edges(plan.scale.episodes) if e < reach]
        last = min((max((e for e in r.curve_episode if e <= reach), default=0) for _, r in finished), default=reach)
        if last > edges[-1]:
            edges.append(last)
        if len(edges) < 2:
            continue
        columns = [block_means(r.curve_episode, r.curve_reward, edges) for _, r in finished]
        so_far = [block_means(np.arange(1, len(u.rewards) + 1), u.rewards, edges) for u in mine]
        heads = [f"{label}, finished" for label, _ in finished] + [f"{u.trial.condition.label}, so far" for u in mine]
        gaps = []
        if seed in twins:
            twin = block_means(twins[seed].curve_episode, twins[seed].curve_reward, edges)
            gaps = [col - twin for col in so_far]
            heads += [f"{u.trial.condition.label} − twin" for u in mine]
        cells = [(col, False) for col in columns + so_far] + [(gap, True) for gap in gaps]
        table = Table(f"under-way-blocks-seed-{seed}",
                      f"Mean reward per block of episodes, seed {seed}: the trials under way beside the finished "
                      f"trials of the same seed" + (", and each trial under way minus the twin's." if gaps else "."),
                      ("episodes", *heads),
                      tuple((block_label(a, b), *(block_cell([col[i]], signed) for col, signed in cells))
                            for i, (a, b) in enumerate(zip(edges[:-1], edges[1:]))))
        lines += [table.title, "", table.markdown(), ""]
    return lines


def _under_way_figure(plan: Plan, records: Mapping[str, list[TrialRecord]], under_way: list[UnderWay]) -> Figure:
    from .figures import CurvePanel, curves_png

    seeds = {u.trial.config.seed for u in under_way}
    curves = {}
    for c in plan.conditions:
        same = [r for r in records[c.key] if r.seed in seeds]
        if same:
            curves[f"{c.label}, finished"] = (np.asarray(same[0].curve_episode), np.array([r.curve_reward for r in same]))
    for u in under_way:
        episodes, rewards = downsample(u.rewards, max(1, u.trial.curve_points * len(u.rewards)
                                                       // u.trial.config.episodes))
        curves[f"{u.trial.condition.label}, {len(u.rewards):,} episodes so far"] = (episodes, rewards[None, :])
    reach = max(len(u.rewards) for u in under_way)
    near = {label: (x[x <= reach], runs[:, x <= reach]) for label, (x, runs) in curves.items()}
    seed = f"seed {', '.join(map(str, sorted(seeds)))}"
    panels = [CurvePanel(seed, curves), CurvePanel(f"{seed}: the first {reach:,} episodes", near)]
    gaps = _minus_twin_curves(plan, records, under_way)
    if gaps:
        per = next(iter(gaps.values()))[0][0]
        panels.append(CurvePanel(f"{seed}: minus the twin, per block of {per:,} episodes", gaps,
                                 ylabel="reward − the twin's"))
    png = curves_png(panels, title=f"{plan.experiment.name}: learning so far")
    return Figure(f"{plan.experiment.name}-under-way",
                  "Learning so far: the trials under way beside the finished trials of the same seed"
                  + (", and each minus the twin's finished trial" if gaps else ""), png)


def _minus_twin_curves(plan: Plan, records: Mapping[str, list[TrialRecord]],
                       under_way: list[UnderWay]) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Every curve of the under-way figure minus the experiment's twin (its own at 0, so each line
    keeps its colour), for the seeds whose twin has finished; empty without a twin."""
    twins = _twins(plan, records)
    seeds = {u.trial.config.seed for u in under_way} & twins.keys()
    gaps = {}
    for c in plan.conditions:
        runs = [minus_twin(r.curve_episode, r.curve_reward, twins[r.seed]) for r in records[c.key] if r.seed in seeds]
        if runs:
            gaps[f"{c.label}, finished"] = (runs[0][0], np.array([g for _, g in runs]))
    for u in under_way:
        if u.trial.config.seed in seeds:
            x, g = minus_twin(np.arange(1, len(u.rewards) + 1), u.rewards, twins[u.trial.config.seed])
            gaps[f"{u.trial.condition.label}, {len(u.rewards):,} episodes so far"] = (x, g[None, :])
    return gaps


def write_report(plan: Plan) -> Report:
    """Re-read the finished trials and write the report's tables, figures, CSVs and report.md."""
    plan = plan_experiment(plan.experiment.name, out=plan.out, scale=plan.scale, trials=plan.trials_per_condition,
                           seed=plan.base.seed, alpha=plan.base.alpha)
    out = plan.out
    records = plan.records()
    report = plan.experiment.report(plan.conditions, records, plan.scale, plan.trials_per_condition)
    under_way = _under_way(plan)
    if under_way:
        report = replace(report, figures=(*report.figures, _under_way_figure(plan, records, under_way)))
    n_done, n_all = len(plan.done), len(plan.trials)
    complete = sum(len(v) == plan.trials_per_condition for v in records.values())
    sessions = _sessions(out)
    wall = wall_time(out)
    cpu = sum(r.wall_time_s for recs in records.values() for r in recs)
    for table in report.tables:
        write_csv(out / f"{table.name}.csv", {col: [row[k] for row in table.rows] for k, col in enumerate(table.columns)})
    for fig in report.figures:
        write_atomic(out / f"{fig.name}.png", fig.png)
    write_csv(out / "trials.csv", _trial_columns(plan))
    write_csv(out / "curves.csv", _curve_columns(plan))
    status = {"trials_finished": n_done, "trials_planned": n_all, "conditions_complete": complete,
              "conditions": len(plan.conditions), "wall_time_s": round(wall, 1), "sessions": len(sessions),
              "trial_time_s": round(cpu, 1), "procs": sorted({s.get("procs") for s in sessions if s.get("procs")}),
              "clusters": sorted({s["cluster"] for s in sessions if s.get("cluster")}),
              "processor": sessions[-1].get("processor", "") if sessions else "",
              "cpu_count": sessions[-1].get("cpu_count") if sessions else None}
    write_json(out / "summary.json", {"experiment": plan.experiment.name, "scale": plan.scale.name,
                                      "command": plan.command(), "status": status, **report.summary})
    lines = [f"# {plan.experiment.title}", "", plan.experiment.description, "",
             f"Command: `{plan.command()}`", "",
             (f"Finished: {n_done} of {n_all} trials ({complete} of {len(plan.conditions)} conditions complete, "
             f"{counted(plan.trials_per_condition, 'trial')} each, {plan.scale.episodes:,} episodes x {plan.scale.steps} steps). "
             f"{_timing(sessions, records)}"), ""]
    if under_way:
        lines += _under_way_lines(plan, records, under_way)
    for table in report.tables:
        lines += [f"## {table.title}", "", table.markdown(), ""]
        if table.note:
            lines += [table.note, ""]
    for fig in report.figures:
        lines += [f"![{fig.caption}]({fig.name}.png)", "", f"*{fig.caption}*", ""]
    if n_done < n_all:
        lines += ["## Unfinished", "", "| condition | finished |", "|---|---|"]
        lines += [f"| {c.key} | {len(records[c.key])}/{plan.trials_per_condition} |" for c in plan.conditions
                  if len(records[c.key]) < plan.trials_per_condition]
        lines.append("")
    write_atomic(out / "report.md", "\n".join(lines))
    return report

