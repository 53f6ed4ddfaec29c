"""The thesis' experiments at a tiny scale: what they write, resuming, the registry, the command line."""

import contextlib
import csv
import json
import os
import signal
import subprocess
import sys
import time
import types
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from processes import in_group, wait_gone

from srmr_actors.config import RunConfig
from srmr_actors.experiments import (
    EXPERIMENT_MODULES,
    SCALES,
    Condition,
    Experiment,
    Prespec,
    Report,
    Table,
    experiment_names,
    plan_experiment,
    retest,
    run_experiment,
    write_report,
)
from srmr_actors.experiments.base import TEST_SEED_OFFSET, fmt_mean_se, mean_se
from srmr_actors.experiments.prespecified import gait_visits, prespecified_policy
from srmr_actors.experiments.runner import downsample, run_trial
from srmr_actors.experiments.scaffolding import GROWTH, growth_spec
from srmr_actors.experiments.summaries import block_cell, block_edges, block_means, minus_twin
from srmr_actors.policy import load_policy
from srmr_actors.provenance import code_version
from world.gait import preference_order

ROOT = Path(__file__).resolve().parents[1]
CONDITIONS = {"stuck-table": 18, "scaffolding": 16, "aspect-ratio": 10}
RECORD_KEYS = {"n_stuck", "stuck", "displacement", "displacement_mean", "last_1000_mean", "curve_episode",
               "curve_reward", "wall_time_s", "config", "test_seed", "index", "condition"}


def _rows(path: Path) -> list[dict]:
    with path.open() as f:
        return list(csv.DictReader(f))


def test_the_registry_holds_the_stuck_table_scaffolding_and_aspect_ratio_experiments():
    assert set(CONDITIONS) <= set(experiment_names())


@pytest.mark.parametrize("name", sorted(CONDITIONS))
def test_each_experiment_at_tiny_scale_writes_trials_tables_figures_and_a_report(tmp_path, name):
    plan = plan_experiment(name, out=tmp_path, scale="tiny")
    assert len(plan.conditions) == CONDITIONS[name] and len(plan.pending) == CONDITIONS[name]
    ran = run_experiment(plan, procs=1)
    assert len(ran) == CONDITIONS[name]
    report = write_report(plan)
    for c in plan.conditions:
        record = json.loads((tmp_path / c.key / "trial-000.json").read_text())
        assert RECORD_KEYS <= set(record)
        assert 0 <= record["n_stuck"] <= record["test_runs"] == SCALES["tiny"].test_runs
        assert len(record["displacement"]) == len(record["stuck"]) == record["test_runs"]
        assert record["curve_episode"][-1] == SCALES["tiny"].episodes
        theta, cfg = load_policy(tmp_path / c.key / "trial-000.npz")
        assert cfg == c.config.replace(seed=0) and theta.shape == (1, cfg.n_obs, 9)
    trials = _rows(tmp_path / "trials.csv")
    assert len(trials) == CONDITIONS[name]
    assert {r["condition"] for r in trials} == {c.key for c in plan.conditions}
    assert len(_rows(tmp_path / "curves.csv")) == CONDITIONS[name] * SCALES["tiny"].curve_points
    md = (tmp_path / "report.md").read_text()
    assert f"Finished: {CONDITIONS[name]} of {CONDITIONS[name]} trials" in md and "Wall time" in md
    assert plan.command() in md
    for table in report.tables:
        rows = _rows(tmp_path / f"{table.name}.csv")
        assert list(rows[0]) == list(table.columns) and len(rows) == len(table.rows)
        assert table.markdown().splitlines()[0] in md
    for fig in report.figures:
        assert (tmp_path / f"{fig.name}.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert f"]({fig.name}.png)" in md
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["status"]["trials_finished"] == CONDITIONS[name]
    assert set(summary["conditions"]) == {c.key for c in plan.conditions}
    sessions = json.loads((tmp_path / "sessions.json").read_text())
    assert len(sessions) == 1 and sessions[0]["trials_run"] == CONDITIONS[name]


def test_a_resumed_experiment_runs_only_the_trials_not_finished(tmp_path):
    plan = plan_experiment("aspect-ratio", out=tmp_path, scale="tiny", trials=2)
    run_experiment(plan, procs=1)
    records = sorted(tmp_path.glob("*/trial-*.json"))
    assert len(records) == 20
    stamps = {p: p.stat().st_mtime_ns for p in records}
    victim, corrupt = tmp_path / "5x3" / "trial-001.json", tmp_path / "4x5" / "trial-000.json"
    victim.unlink()
    corrupt.write_text("{ half a record")  # unreadable: runs again
    again = plan_experiment("aspect-ratio", out=tmp_path, scale="tiny", trials=2)
    assert {(t.condition.key, t.index) for t in again.pending} == {("5x3", 1), ("4x5", 0)}
    ran = run_experiment(again, procs=1)
    assert {(r.condition, r.index) for r in ran} == {("5x3", 1), ("4x5", 0)}
    for p, stamp in stamps.items():
        if p not in (victim, corrupt):
            assert p.stat().st_mtime_ns == stamp, f"{p} was run again"
    assert plan_experiment("aspect-ratio", out=tmp_path, scale="tiny", trials=2).pending == []
    more = plan_experiment("aspect-ratio", out=tmp_path, scale="tiny", trials=3)
    assert {t.index for t in more.pending} == {2} and len(more.pending) == 10
    assert len(json.loads((tmp_path / "sessions.json").read_text())) == 2


def test_a_record_names_the_code_that_ran_it_and_older_records_without_it_still_count(tmp_path):
    run_experiment(plan_experiment("aspect-ratio", out=tmp_path, scale="tiny"), procs=1)
    path = tmp_path / "5x3" / "trial-000.json"
    data = json.loads(path.read_text())
    assert data["code"] == code_version() and data["code"].startswith("srmr ")
    assert json.loads((tmp_path / "experiment.json").read_text())["code"] == code_version()
    del data["code"]  # as the records written before the field existed
    path.write_text(json.dumps(data))
    plan = plan_experiment("aspect-ratio", out=tmp_path, scale="tiny")
    assert plan.pending == [] and plan.done[("5x3", 0)].code == ""
    del data["n_stuck"]  # a field every record must have
    path.write_text(json.dumps(data))
    assert ("5x3", 0) in {(t.condition.key, t.index) for t in plan_experiment("aspect-ratio", out=tmp_path,
                                                                              scale="tiny").pending}


def test_the_stored_full_scale_trials_written_before_theta_mixing_still_count_as_done():
    """Their configs lack theta_rounds: they ran without theta mixing, and the runner must see them as done."""
    stuck = plan_experiment("stuck-table", out=ROOT / "data" / "stuck-table-full", scale="full", trials=10)
    assert len(stuck.done) == 180 and stuck.pending == []
    compare = plan_experiment("compare-learners", out=ROOT / "data" / "compare-learners-full", scale="full", trials=10)
    old = {"centralized", "local", "agree-reward", "agree-all", "agree-all-k30", "zenoh-async"}
    assert {k for k, _ in compare.done} >= old
    assert all((k, i) in compare.done for k in old for i in range(10))
    assert "theta_rounds" not in json.loads((ROOT / "data" / "compare-learners-full" / "agree-all" /
                                             "trial-000.json").read_text())["config"]
    assert all(RunConfig.from_dict(compare.done[(k, 0)].config).theta_rounds == 0 for k in old)


def test_a_retest_repeats_the_stored_test_at_the_training_horizon_and_adds_longer_ones(tmp_path):
    plan = plan_experiment("compare-learners", out=tmp_path, scale="tiny")
    keys = ("local", "agree-all")
    run_experiment(replace(plan, trials=tuple(t for t in plan.trials if t.condition.key in keys)), procs=1)
    plan = plan_experiment("compare-learners", out=tmp_path, scale="tiny")
    assert retest(plan, [SCALES["tiny"].steps, 30], procs=1) == 4
    again = plan_experiment("compare-learners", out=tmp_path, scale="tiny")
    assert retest(again, [SCALES["tiny"].steps, 30], procs=1) == 0
    stored = next((tmp_path / "local").glob("trial-000.T30.json"))
    older = {k: v for k, v in json.loads(stored.read_text()).items() if k not in ("figures", "theta_gap")}
    stored.write_text(json.dumps(older))  # a re-test kept before the theta figures: it runs again
    assert retest(plan_experiment("compare-learners", out=tmp_path, scale="tiny"), [30], procs=1) == 1
    again = plan_experiment("compare-learners", out=tmp_path, scale="tiny")
    assert again.done[("local", 0)].horizons[30].theta_gap > 0
    for k in keys:
        r = again.done[(k, 0)]
        same = r.horizons[r.config["steps"]]
        assert (same.n_stuck, same.displacement, same.policy_tv) == (r.n_stuck, r.displacement, r.policy_tv)
        assert r.horizons[30].displacement != r.displacement and 0 < r.at_training_horizon("policy_tv") < 1
    lam = again.done[("agree-all", 0)].at_training_horizon("final_lambda2")
    assert 0.5 < lam < 1 and again.done[("local", 0)].at_training_horizon("final_lambda2") is None
    write_report(again)
    assert "T = 30" in (tmp_path / "report.md").read_text()


def test_trials_of_another_setup_in_the_directory_are_refused_not_overwritten(tmp_path):
    run_experiment(plan_experiment("aspect-ratio", out=tmp_path, scale="tiny"), procs=1)
    with pytest.raises(ValueError, match="another setup"):
        plan_experiment("aspect-ratio", out=tmp_path, scale="tiny", alpha=0.05)


def test_the_report_tells_a_killed_session_from_one_still_running(tmp_path):
    plan = plan_experiment("aspect-ratio", out=tmp_path, scale="tiny")
    run_experiment(plan, procs=1)
    sessions = json.loads((tmp_path / "sessions.json").read_text())
    killed = dict(sessions[0], running=True)  # a kill leaves its session marked running
    (tmp_path / "sessions.json").write_text(json.dumps([killed, *sessions]))
    write_report(plan)
    text = (tmp_path / "report.md").read_text()
    assert "2 recorded session(s) (1 ended by a kill" in text and "still running" not in text
    (tmp_path / "sessions.json").write_text(json.dumps([killed]))
    write_report(plan)
    assert "(the last is still running)" in (tmp_path / "report.md").read_text()


def test_learning_and_test_seeds_are_fixed_per_trial_and_never_meet():
    plan = plan_experiment("stuck-table", out="/nonexistent", scale="quick", trials=4, seed=3)
    learn = {t.config.seed for t in plan.trials}
    test = {t.test_seed for t in plan.trials}
    assert learn == {3, 4, 5, 6} and test == {TEST_SEED_OFFSET + s for s in learn} and not learn & test
    assert [t.index for t in plan.trials[:18]] == [0] * 18  # trial 0 of every condition first
    with pytest.raises(ValueError, match="trials"):
        plan_experiment("stuck-table", out="/nonexistent", trials=0)
    with pytest.raises(ValueError, match="scale"):
        plan_experiment("stuck-table", out="/nonexistent", scale="huge")
    with pytest.raises(ValueError, match="experiment"):
        plan_experiment("no-such-experiment", out="/nonexistent")


def test_stuck_table_rows_are_the_thesis_restrictions_with_one_learning_rate():
    plan = plan_experiment("stuck-table", out="/nonexistent", scale="full")
    cfgs = [c.config for c in plan.conditions]
    assert {c.learner for c in cfgs} == {"centralized"} and {c.alpha for c in cfgs} == {RunConfig().alpha}
    assert {c.episodes for c in cfgs} == {100_000} and {c.steps for c in cfgs} == {50}
    assert plan.trials_per_condition == 10 and plan.scale.test_runs == 10
    assert {c.shape for c in cfgs} == {"5x3", "5x4", "4x5"}
    rows = {(c.prescreen, c.support, c.support_rule if c.support != "off" else "-") for c in cfgs}
    assert rows == {(False, "off", "-"), (True, "off", "-"), (True, "1hop", "freeze"), (True, "1hop", "no-overhang"),
                    (True, "multihop", "freeze"), (True, "multihop", "no-overhang")}


def test_growth_runs_through_rectangles_from_2x2_with_a_tenth_of_the_episodes_each():
    for final, stages in GROWTH.items():
        cfg = RunConfig(shape=final, episodes=1000, growth=growth_spec(final, 1000))
        shapes = [s.name for s, _ in cfg.stages]
        assert shapes[0] == "2x2" and shapes[-1] == final and len(set(shapes)) == len(shapes)
        assert [e for _, e in cfg.stages[:-1]] == [100] * len(stages)
        sizes = [s.n for s, _ in cfg.stages]
        assert sizes == sorted(sizes)


def test_the_prespecified_rows_copy_the_gait_where_it_goes():
    cfg = RunConfig(shape="5x3", steps=20)
    visits = gait_visits(cfg, runs=3, seed=1)
    theta, frozen = prespecified_policy(cfg, Prespec(fraction=0.5, strength=3.0, gait_runs=3), seed=1)
    given = np.flatnonzero(np.abs(theta).sum(axis=1) > 0)
    seen = np.flatnonzero(visits)
    assert set(given) <= set(seen) and abs(len(given) - len(seen) / 2) <= 1
    assert np.array_equal(np.flatnonzero(frozen), given)
    for o in given:
        order = preference_order(int(o))
        assert [int(a) for a in np.argsort(-theta[o], kind="stable")[:len(order)]] == list(order)
    _, free = prespecified_policy(cfg, Prespec(frozen=False), seed=1)
    assert not free.any()
    with pytest.raises(ValueError, match="fraction"):
        Prespec(fraction=0.0)


def test_downsample_and_stats():
    episodes, means = downsample(np.arange(10.0), 4)
    assert episodes[-1] == 10 and len(means) == 4
    assert np.isclose(np.average(means, weights=np.diff(np.r_[0, episodes])), 4.5)
    assert mean_se([1.0, 3.0]) == (2.0, 1.0)
    assert fmt_mean_se([1.0, 3.0], 1, planned=10) == "2.0 ± 1.0 (n=2)" and fmt_mean_se([]) == "—"
    assert fmt_mean_se([13.94], 2) == "13.94"  # one trial has no standard error to show


def test_block_means_weigh_curve_points_by_their_episodes_and_leave_unreached_blocks_out():
    rewards = np.arange(1.0, 101.0)  # one per episode
    ends, means = downsample(rewards, 7)  # uneven points: 14 or 15 episodes each
    edges = [0, ends[2], ends[5], 100]
    expect = [rewards[a:b].mean() for a, b in zip(edges[:-1], edges[1:])]
    assert np.allclose(block_means(ends, means, edges), expect)
    assert np.allclose(block_means(np.arange(1, 101), rewards, edges), expect)
    short = block_means(np.arange(1, 61), rewards[:60], block_edges(100, 4))  # 60 of 100 episodes so far
    assert np.allclose(short[:2], [13.0, 38.0]) and np.isnan(short[2:]).all()
    assert block_edges(100_000)[1:3] == [10_000, 20_000]
    assert (block_cell([1.0, 2.0]), block_cell([-1.214], signed=True), block_cell([-1.0, -2.0], signed=True),
            block_cell([np.nan]), block_cell([])) == ("1.50 ± 0.50", "−1.21", "−1.50 ± 0.50", "—", "—")
    twin = types.SimpleNamespace(curve_episode=list(range(4, 41, 4)), curve_reward=[float(k) for k in range(10)])
    x, gaps = minus_twin(np.arange(1, 26), rewards[:25], twin)  # 25 episodes so far: 6 whole blocks of 4
    assert list(x) == [4, 8, 12, 16, 20, 24]
    assert np.allclose(gaps, [rewards[4 * k:4 * k + 4].mean() - k for k in range(6)])


def test_async_agreement_puts_each_zenoh_condition_beside_its_synchronous_twin_per_block(tmp_path):
    """The per-block table and figure show each Zenoh condition minus the twin, on the seeds both finished."""
    plan = plan_experiment("async-agreement", out=tmp_path, scale="tiny")
    twin = run_trial(next(t for t in plan.trials if t.condition.key == "in-process-snapshot"), tmp_path)
    zenoh = replace(twin, condition="zenoh", curve_reward=[r - 1.5 + 0.1 * k for k, r in enumerate(twin.curve_reward)])
    records = {c.key: [] for c in plan.conditions} | {"in-process-snapshot": [twin], "zenoh": [zenoh]}
    report = plan.experiment.report(plan.conditions, records, plan.scale, 1)
    table = next(t for t in report.tables if t.name == "async-agreement-blocks")
    assert [f.name for f in report.figures] == ["async-agreement", "async-agreement-vs-twin"]
    assert report.figures[1].png[:4] == b"\x89PNG"
    alone = records | {"in-process-snapshot": []}  # no twin finished: nothing to set the Zenoh trial against
    assert [f.name for f in plan.experiment.report(plan.conditions, alone, plan.scale, 1).figures] == ["async-agreement"]
    run = tmp_path / "zenoh-delay" / "trial-000-run"  # a trial under way, beside the twin run_trial finished
    run.mkdir(parents=True)
    (run / "metrics.csv").write_text("episode,reward,wall_s\n" + "".join(f"{k + 1},{k / 10},0.5\n" for k in range(25)))
    assert write_report(plan).figures[-1].caption.endswith("and each minus the twin's finished trial")
    labels = {c.key: c.label for c in plan.conditions}
    md = (tmp_path / "report.md").read_text()
    section = md[md.index("## Under way"):].split("\n## ")[0]
    under_way = [line for line in [t for t in section.split("\n\n") if t.startswith("| ")][1].splitlines()
                 if "---" not in line]
    assert under_way[0].endswith(f"| {labels['zenoh-delay']}, so far | {labels['zenoh-delay']} − twin |")
    so_far = [np.mean([k / 10 for k in range(4 * j, 4 * j + 4)]) for j in range(6)]
    assert [line.split(" | ")[-2:] for line in under_way[1:7]] == [
        [f"{r:.2f}", f"{r - twin.curve_reward[j]:+.2f} |".replace("-", "−")] for j, r in enumerate(so_far)]
    assert table.columns == ("episodes", labels["in-process-snapshot"], labels["zenoh"], f"{labels['zenoh']} − twin")
    assert len(twin.curve_reward) == len(table.rows) == 10  # tiny: 40 episodes, a curve point per block of 4
    for k, row in enumerate(table.rows):
        assert row == (f"{4 * k + 1}–{4 * k + 4}", f"{twin.curve_reward[k]:.2f}", f"{zenoh.curve_reward[k]:.2f}",
                       f"{0.1 * k - 1.5:+.2f}".replace("-", "−"))


def test_a_new_experiment_is_one_registry_entry(tmp_path, monkeypatch):
    def conditions(scale, base):
        return [Condition("toy", "toy", base.replace(shape="2x2"))]

    def report(conds, records, scale, planned):
        rows = tuple((c.key, str(len(records[c.key]))) for c in conds)
        return Report((Table("toy", "toy table", ("condition", "trials"), rows),), (), {"ok": True})

    module = types.ModuleType("toy_experiment")
    module.EXPERIMENT = Experiment("toy", "Toy", "A toy.", conditions, report)
    monkeypatch.setitem(sys.modules, "toy_experiment", module)
    monkeypatch.setitem(EXPERIMENT_MODULES, "toy", "toy_experiment")
    plan = plan_experiment("toy", out=tmp_path, scale="tiny")
    run_experiment(plan, procs=1)
    write_report(plan)
    assert _rows(tmp_path / "toy.csv") == [{"condition": "toy", "trials": "1"}]


@pytest.mark.procs
def test_srmr_experiment_runs_over_processes_resumes_and_reports(tmp_path):
    out = tmp_path / "ar"
    cmd = [sys.executable, "-m", "tools.cli", "experiment", "aspect-ratio", "--scale", "tiny", "--out", str(out)]
    p = subprocess.run([*cmd, "--procs", "2"], check=False, cwd=ROOT, capture_output=True, text=True, timeout=240)
    assert p.returncode == 0, p.stderr
    assert "0 finished, 10 to run" in p.stdout and (out / "report.md").is_file()
    assert json.loads((out / "sessions.json").read_text())[0]["procs"] == 2
    p = subprocess.run(cmd, check=False, cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert "10 finished, 0 to run" in p.stdout
    assert len(json.loads((out / "sessions.json").read_text())) == 1  # nothing ran: no new session
    p = subprocess.run([sys.executable, "-m", "tools.cli", "experiment", "aspect-ratio", "--trials", "0",
                        "--out", str(out)], check=False, cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert p.returncode == 2 and "trials 0" in p.stderr


@pytest.mark.parametrize("existing", [False, True], ids=["new-directory", "existing-results"])
def test_actor_trials_below_one_is_refused_before_the_results_directory_is_touched(tmp_path, existing):
    out = tmp_path / "aa"
    if existing:
        out.mkdir()
        (out / "sessions.json").write_text("[]\n")
    before = sorted((q.relative_to(tmp_path), q.stat().st_mtime_ns) for q in tmp_path.rglob("*"))
    p = subprocess.run([sys.executable, "-m", "tools.cli", "experiment", "async-agreement", "--scale", "tiny",
                        "--actor-trials", "0", "--out", str(out)],
                       check=False, cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert p.returncode == 2
    assert p.stderr.strip().splitlines() == ["srmr experiment: error: --actor-trials 0: need at least 1"]
    assert sorted((q.relative_to(tmp_path), q.stat().st_mtime_ns) for q in tmp_path.rglob("*")) == before


@pytest.mark.procs
@pytest.mark.parametrize(("procs", "sig"), [(1, signal.SIGINT), (2, signal.SIGINT), (2, signal.SIGTERM)])
def test_an_interrupted_experiment_stops_cleanly_and_records_its_session(tmp_path, procs, sig):
    out = tmp_path / "st"
    p = subprocess.Popen([sys.executable, "-m", "tools.cli", "experiment", "stuck-table", "--scale", "quick",
                          "--trials", "1", "--procs", str(procs), "--quiet", "--out", str(out)],
                         cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        while not (out / "sessions.json").exists() and time.monotonic() < deadline and p.poll() is None:
            time.sleep(0.1)
        time.sleep(1.0)  # let the pool's workers start
        p.send_signal(sig)
        _, err = p.communicate(timeout=60)
    finally:
        p.kill()
    assert p.returncode == 130 and "interrupted" in err and "the same command resumes" in err
    assert "Traceback" not in err, err  # neither the parent nor a worker dies noisily
    session = json.loads((out / "sessions.json").read_text())[-1]
    assert session["running"] is False and session["trials_run"] < 18
    assert not list(out.rglob(".*.tmp"))
    plan = plan_experiment("stuck-table", out=out, scale="quick", trials=1)
    assert len(plan.done) == session["trials_run"] and len(plan.pending) == 18 - session["trials_run"]


@pytest.mark.procs
@pytest.mark.timeout(400)
@pytest.mark.parametrize("ctrl_c", [False, True], ids=["kill", "ctrl-c"])
def test_zenoh_trials_run_two_at_once_and_stop_together_keeping_their_checkpoints(tmp_path, ctrl_c):
    """``--actor-trials 2``: two trials over Zenoh learn at once; ``kill`` (the parent alone) or Ctrl-C
    (the whole group) stops both, each keeps its checkpoint, and no process of the run is left."""
    out = tmp_path / "aa"
    p = subprocess.Popen([sys.executable, "-m", "tools.cli", "experiment", "async-agreement", "--scale", "quick",
                          "--trials", "1", "--actor-trials", "2", "--quiet", "--out", str(out)],
                         cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    runs = [out / key / "trial-000-run" for key in ("zenoh", "zenoh-delay")]
    try:
        deadline = time.monotonic() + 240
        # both learning: each world has checkpointed (a module process may write its checkpoint first)
        while not all(list(r.glob("checkpoints/world-*.json")) for r in runs) and time.monotonic() < deadline \
                and p.poll() is None:
            time.sleep(0.2)
        assert p.poll() is None, p.stderr.read()
        if ctrl_c:
            os.killpg(p.pid, signal.SIGINT)
        else:
            p.send_signal(signal.SIGTERM)
        _, err = p.communicate(timeout=120)
        assert not wait_gone(lambda: in_group(p.pid), 30), "processes of the interrupted experiment are still running"
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(p.pid, signal.SIGKILL)
    assert p.returncode == 130 and err.strip().splitlines()[-1] == "srmr experiment: interrupted", err
    assert "Traceback" not in err, err
    assert json.loads((out / "sessions.json").read_text())[-1]["actor_trials"] == 2
    for r in runs:
        assert json.loads((r / "world.json").read_text())["stop_reason"] == "interrupted"
        assert list((r / "checkpoints").glob("world-*.json")) and not list(r.rglob(".*.tmp"))
    plan = plan_experiment("async-agreement", out=out, scale="quick", trials=1)
    assert sorted(t.condition.key for t in plan.pending) == ["zenoh", "zenoh-delay", "zenoh-loss"]


@pytest.mark.procs
@pytest.mark.timeout(300)
def test_compare_learners_at_tiny_scale_learns_in_process_and_over_zenoh(tmp_path):
    plan = plan_experiment("compare-learners", out=tmp_path, scale="tiny")
    keys = [c.key for c in plan.conditions]
    assert keys == ["centralized", "local", "agree-reward", "agree-all", "agree-all-k30", "agree-all-neighbors-eps",
                    "agree-all-theta1", "agree-all-theta1-n-agreed", "agree-all-alpha3", "zenoh-async"]
    by = {c.key: c.config for c in plan.conditions}
    assert by["agree-all-theta1"] == by["agree-all"].replace(theta_rounds=1)
    assert by["agree-all-theta1-n-agreed"] == by["agree-all-theta1"].replace(module_count="agreed")
    assert by["agree-all-alpha3"] == by["agree-all"].replace(alpha=by["agree-all"].alpha / 3)
    assert by["agree-all-neighbors-eps"].agreement == "neighbors" and by["agree-all-neighbors-eps"].agree_eps > 0
    assert all(by[k].theta_rounds == 0 for k in ("agree-reward", "agree-all", "agree-all-k30", "zenoh-async"))
    ran = run_experiment(plan, procs=2)
    assert sorted(r.condition for r in ran) == sorted(keys)
    theta, cfg = load_policy(tmp_path / "zenoh-async" / "trial-000.npz")
    assert cfg.mode == "async" and cfg.agreement == "push-sum" and theta.shape == (15, 256, 9)
    assert (tmp_path / "zenoh-async" / "trial-000-run" / "world.json").is_file()  # it ran over Zenoh
    write_report(plan)
    md = (tmp_path / "report.md").read_text()
    assert "Finished: 10 of 10 trials" in md and "agree-all over Zenoh" in md and "policy distance" in md
    assert "minus centralized, paired by seed" in md and "(n = 1: no interval)" in md  # one seed: no interval
    assert (tmp_path / "compare-learners.png").read_bytes()[:4] == b"\x89PNG"


@pytest.mark.procs
@pytest.mark.timeout(400)
def test_async_agreement_at_tiny_scale_learns_over_zenoh_under_each_shim_beside_in_process(tmp_path):
    plan = plan_experiment("async-agreement", out=tmp_path, scale="tiny")
    assert [c.key for c in plan.conditions] == ["in-process", "in-process-snapshot", "zenoh", "zenoh-delay",
                                                "zenoh-loss"]
    by = {c.key: c.config for c in plan.conditions}
    assert by["in-process-snapshot"] == by["in-process"].replace(activation="snapshot")
    assert by["in-process-snapshot"] == by["zenoh"].replace(agreement="metropolis", mode="sync")
    ran = run_experiment(plan, procs=1)
    assert sorted(r.condition for r in ran) == sorted(c.key for c in plan.conditions)
    assert len({r.seed for r in ran}) == 1  # the same seed in every condition
    tags = {c["key"]: c["tags"] for c in json.loads((tmp_path / "experiment.json").read_text())["conditions"]}
    agree_sent = {}
    for key, delay, loss in (("zenoh", "0", "0.0"), ("zenoh-delay", "exp:1ms", "0.0"), ("zenoh-loss", "0", "0.1")):
        assert (tags[key]["engine"], tags[key]["delay"], tags[key]["loss"]) == ("actors", delay, loss)
        theta, cfg = load_policy(tmp_path / key / "trial-000.npz")
        assert (cfg.activation, cfg.mode, cfg.agreement, cfg.theta_rounds) == ("snapshot", "async", "push-sum", 1)
        rows = _rows(tmp_path / key / "trial-000-run" / "metrics.csv")
        assert len(rows) == SCALES["tiny"].episodes
        agree_sent[key] = sum(int(r["agree_messages"]) for r in rows)  # per episode
    every = SCALES["tiny"].episodes * 15 * (10 + 1)  # K = 10 rounds and one theta round, 15 modules
    assert agree_sent["zenoh"] == every
    assert 0.97 * every < agree_sent["zenoh-delay"] < every  # some were still in their delay at a report
    assert 0.8 * every < agree_sent["zenoh-loss"] < 0.97 * every  # the shim dropped about 10 %
    assert plan_experiment("async-agreement", out=tmp_path, scale="tiny").pending == []  # resumes: all done
    write_report(plan)
    md = (tmp_path / "report.md").read_text()
    assert "Finished: 5 of 5 trials" in md and "10 % loss" in md and "wall min / trial" in md
    assert "| Zenoh, async push-sum, snapshot, 10 % loss − twin |" in md  # the per-block table, every condition


def test_report_shows_an_actor_trial_under_way_from_its_run_directory(tmp_path):
    """A Zenoh trial cut short (its run directory holds metrics so far, no record) is reported as
    under way, with its episodes, its reward so far, its mean per block and its curve, not as finished."""
    plan = plan_experiment("async-agreement", out=tmp_path, scale="tiny")
    run = tmp_path / "zenoh" / "trial-000-run"
    run.mkdir(parents=True)
    rewards = np.linspace(0.0, 3.0, 25)
    (run / "metrics.csv").write_text("episode,reward,wall_s\n" + "".join(
        f"{k + 1},{r},0.5\n" for k, r in enumerate(rewards)) + "26,9")  # a partial last line is ignored
    report = write_report(plan)
    md = (tmp_path / "report.md").read_text()
    section = md[md.index("## Under way"):].split("\n## ")[0]
    trials, blocks = (t.splitlines() for t in section.split("\n\n") if t.startswith("| "))
    rows = [line for line in trials if "---" not in line][1:]
    assert rows == [f"| Zenoh, async push-sum, snapshot, no shim | 0 | 25 of 40 | {rewards.mean():.2f} "
                    f"| 0 min 12 s | 2.0 | 0 min 08 s |"]  # only the trial whose run directory is there; 15 left at 2/s
    assert blocks[0] == "| episodes | Zenoh, async push-sum, snapshot, no shim, so far |"
    assert blocks[2:] == [f"| {4 * k + 1}–{4 * k + 4} | {rewards[4 * k:4 * k + 4].mean():.2f} |" for k in range(6)] + [
        f"| 25 | {rewards[24]:.2f} |"]  # the last block ends with the trial so far
    assert report.figures[-1].name == "async-agreement-under-way"
    assert "minus the twin" not in report.figures[-1].caption  # no twin has finished to set it against
    assert (tmp_path / "async-agreement-under-way.png").read_bytes()[:4] == b"\x89PNG"
    assert "Finished: 0 of 5 trials" in md


def test_episodes_a_cut_short_actor_trial_checkpointed_count_as_done_not_as_this_sittings_progress(tmp_path,
                                                                                                   monkeypatch):
    """The progress bar starts at them: counted as speed they made a resumed sitting's rate and
    time left wrong by orders of magnitude. Which episode a trial resumes from is resume_point's to
    say (tests/test_damaged_files.py checks it on real checkpoints); here it says 20."""
    from types import SimpleNamespace

    from srmr_actors.actors import resume

    plan = plan_experiment("async-agreement", out=tmp_path, scale="tiny")
    trial = next(t for t in plan.pending if t.condition.key == "zenoh")
    run = tmp_path / "zenoh" / "trial-000-run"
    run.mkdir(parents=True)
    (run / "trial.json").write_text(json.dumps({"config": trial.config.to_dict(), "delay": "0", "loss": 0.0,
                                                "procs": 2}))
    asked = []
    monkeypatch.setattr(resume, "resume_point", lambda out, blocks, cfg: asked.append(out) or SimpleNamespace(episode=20))
    assert plan.resumed_episodes == 20
    assert asked == [run]
    assert plan.pending_episodes == sum(t.config.episodes for t in plan.pending)  # the bar's total stays whole
    (run / "trial.json").unlink()  # not a trial that would go on: it starts afresh
    assert plan.resumed_episodes == 0


def test_the_wall_time_line_names_the_machines_its_sessions_ran_on_and_never_guesses_one():
    """A run resumed on another machine spans both; with no session recorded, not the reader's machine."""
    from types import SimpleNamespace

    from srmr_actors.experiments.runner import _timing

    records = {"c": [SimpleNamespace(finished="2026-12-14T20:00:00+00:00", wall_time_s=60.0)]}
    intel = {"cpu_count": 2, "processor": "Intel", "elapsed_s": 100.0, "procs": 1, "running": False}
    amd = {**intel, "processor": "AMD"}
    assert _timing([intel, amd], records).startswith("Wall time on 2 cores, AMD; 2 cores, Intel: 3 min 20 s over 2")
    assert _timing([], records).startswith("Wall time (machine not recorded): no session recorded")
    assert "at once" not in _timing([intel, amd], records)  # sessions from before --actor-trials ran one
    assert "1 process, Zenoh trials 1 or 2 at once;" in _timing([intel, {**amd, "actor_trials": 2}], records)


def test_the_async_study_pairs_each_condition_with_its_synchronous_control(tmp_path):
    """Two seeds at tiny scale: every asynchronous condition differs from its control only in how it
    agrees, and the report gives each its paired difference with an interval (n = 2)."""
    plan = plan_experiment("async-study", out=tmp_path, scale="tiny", trials=2)
    by = {c.key: c for c in plan.conditions}
    assert len(by) == 22 and {"sync-agree-all", "sync-agree-reward", "all-none-jittered-loss0-s2"} <= set(by)
    control = by["sync-agree-all"].config
    for c in plan.conditions:
        if c.tags.get("learner") == "agree-all" and c.key != "sync-agree-all":
            same = c.config.replace(mode="sync", agree_delay="0", agree_loss=0.0, staleness=2, round_time="1ms")
            assert same == control and c.config.mode == "async", c.key
    assert by["all-none-jittered-loss0-s2"].config.round_time != by["all-none-loss0-s2"].config.round_time
    keys = ("sync-agree-all", "all-none-loss0-s2", "all-exp5ms-loss30-s2", "all-none-jittered-loss0-s2")
    run_experiment(replace(plan, trials=tuple(t for t in plan.trials if t.condition.key in keys)), procs=2)
    report = write_report(plan_experiment("async-study", out=tmp_path, scale="tiny", trials=2))
    md = (tmp_path / "report.md").read_text()
    rows = {line.split(" | ")[0].lstrip("| "): line for line in md.splitlines() if line.startswith("| agree-all")}
    assert "(the control)" in rows["agree-all, synchronous (control)"]
    assert " at n = 2" in rows["agree-all, delay exp:5ms, loss 30%, staleness 2"]
    assert any(f.name == "async-study" for f in report.figures)
    assert (tmp_path / "async-study.png").read_bytes()[:4] == b"\x89PNG"


def test_the_async_study_contrasts_average_per_seed_and_pair_only_complete_seeds():
    """A factor's contrast is the per-seed mean over its conditions minus the other side's: a seed
    missing one condition of either side is left out, and the difference is what was put in."""
    from srmr_actors.experiments.async_study import CONTRASTS, contrasts

    keys = {k for _, a, b in CONTRASTS for k in (*a, *b)}
    final = {k: {s: 10.0 + s for s in range(4)} for k in keys}
    for loss in (0, 10, 30):
        final[f"all-exp20ms-loss{loss}-s2"] = {s: 10.0 + s + 0.5 * (s + loss / 10) for s in range(4)}
    del final["all-exp1ms-loss10-s2"][3]
    got = contrasts(final)
    d = got["agree-all: delay exp:20ms − exp:1ms, over loss 0, 10, 30 %"]
    assert d.n == 3 and abs(d.mean - (0.5 * 1 + 0.5 * 4 / 3)) < 1e-12  # seeds 0-2; loss adds 0, 0.5, 1.5
    assert got["agree-all: delay exp:5ms − exp:1ms, over loss 0, 10, 30 %"].n == 3
    assert got["agree-all: staleness 8 − 0, at exp:5ms, loss 0"].n == 4
    assert got["agree-all: staleness 8 − 0, at exp:5ms, loss 0"].words().startswith("+0.00 (+0.00 to +0.00)")
