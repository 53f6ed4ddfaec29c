"""The actor engine over real Zenoh sockets between real processes (docs/DESIGN.md §5, §9)."""

import csv
import json
import subprocess
import sys
import uuid
from pathlib import Path

import numpy as np
import pytest

from srmr_actors.actors.launcher import RunFailed, run_actors, split_ids
from srmr_actors.config import RunConfig
from srmr_actors.engine.blocks import train
from srmr_actors.policy import load_policy
from srmr_actors.transport.config import free_port
from srmr_actors.transport.options import ActorOptions

pytestmark = [pytest.mark.timeout(240), pytest.mark.procs]  # every test here starts processes or sessions

HERE = Path(__file__).parent


@pytest.fixture
def opts():
    """Fresh port and run id per test: runs never hear each other."""
    return ActorOptions(run=f"t{uuid.uuid4().hex[:10]}", endpoint=f"tcp/127.0.0.1:{free_port()}", procs=2,
                        startup_timeout=90, barrier_deadline=90, turn_deadline=30, round_deadline=30)


def small(**changes):
    return RunConfig(shape="4x3", episodes=6, steps=12, learner="agree-all", agreement="metropolis", rounds=3,
                     seed=11, alpha=0.05).replace(**changes)


@pytest.mark.parametrize("changes", [
    dict(),
    dict(learner="agree-reward", agreement="neighbors"),
    dict(learner="local"),
    dict(agreement="push-sum", support="1hop"),
    dict(agreement="pairwise", prescreen=False),
    dict(theta_rounds=0),
    dict(agreement="pairwise", theta_rounds=3),
    dict(activation="snapshot"),
    dict(activation="snapshot", prescreen=False, learner="local"),
    dict(module_count="agreed", agreement="pairwise"),
], ids=["agree-all-metropolis-theta1", "agree-reward-neighbors-theta1", "local", "push-sum-1hop-theta1",
        "pairwise-noprescreen-theta1", "agree-all-no-theta-mixing", "pairwise-theta3", "snapshot-agree-all",
        "snapshot-noprescreen-local",
        "module-count-agreed-pairwise"])
def test_actor_run_equals_in_process_learning(tmp_path, opts, changes):
    cfg = small(**changes)
    result = run_actors(cfg, opts, tmp_path)
    expect = train(cfg)
    assert result.stop_reason == "finished", result.failure
    rows = list(csv.DictReader((tmp_path / "metrics.csv").open()))
    assert all(int(r["missed_turns"]) == 0 for r in rows), "a turn missed its deadline: not comparable"
    assert result.theta.shape == expect.theta.shape
    for i in range(cfg.n_modules):
        assert np.array_equal(result.theta[i], expect.theta[i]), f"module {i} differs"
    np.testing.assert_allclose(result.rewards, expect.rewards, atol=1e-6)  # csv keeps 6 digits
    theta, saved_cfg = load_policy(tmp_path / "policy.npz")
    assert np.array_equal(theta, expect.theta) and saved_cfg == cfg
    assert np.abs(expect.theta).max() > 0


def test_three_module_processes_with_snapshot_activation_learn_and_report(tmp_path, opts):
    cfg = small(activation="snapshot", episodes=5)
    result = run_actors(cfg, opts.replace(procs=3), tmp_path)
    assert result.stop_reason == "finished", result.failure
    rows = list(csv.DictReader((tmp_path / "metrics.csv").open()))
    assert [int(r["episode"]) for r in rows] == [1, 2, 3, 4, 5]
    assert all(int(r["missed_turns"]) == 0 for r in rows)
    assert np.abs(result.theta).max() > 0
    # per episode one world/turns message a timestep, a reward per module, start and end; then the stop
    assert result.world["messages_sent"] == cfg.episodes * (cfg.steps + cfg.n_modules + 2) + 1


def test_free_activation_runs_on_a_wall_clock(tmp_path, opts):
    cfg = small(activation="free", episodes=3, steps=20)
    result = run_actors(cfg, opts.replace(free_tick=0.005), tmp_path)
    assert result.stop_reason == "finished" and len(result.rewards) == 3


def test_foreign_garbage_changes_nothing_and_is_counted(tmp_path, opts):
    cfg = small(episodes=8)
    foreign = subprocess.Popen([sys.executable, str(HERE / "foreign_publisher.py"), opts.endpoint, opts.run,
                                str(cfg.n_modules), "120"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:  # unauthenticated, so the foreign process can connect: the receivers' checks are what is tested
        result = run_actors(cfg, opts, tmp_path, secure=False)
        out, err = foreign.communicate(timeout=60)
    finally:
        foreign.kill()
    sent = {line.split()[0]: int(line.split()[1]) for line in out.splitlines() if line.strip()}
    assert sent["msgpack"] > 0 and sent["episode"] > 0, (out, err)
    expect = train(cfg)
    assert result.stop_reason == "finished", result.failure
    assert np.array_equal(result.theta, expect.theta)
    world_rejects = result.world["rejects"]
    module_rejects = result.world["module_rejects"]
    for kind in ("msgpack", "version", "run", "sender", "episode", "range", "oversized"):
        assert world_rejects[kind] + module_rejects[kind] > 0, kind
    assert world_rejects["range"] > 0 and module_rejects["range"] > 0


@pytest.mark.parametrize("on_death", ["continue", "stop"])
def test_killed_module_process_is_noticed_and_nothing_written_is_lost(tmp_path, opts, on_death):
    cfg = small(episodes=8)
    opts = opts.replace(on_death=on_death, turn_deadline=1.0, round_deadline=2.0, checkpoint_every=1)
    dead = split_ids(cfg.n_modules, opts.procs)[1]
    with pytest.raises(RunFailed, match="died") as failed:  # the world or the launcher says so, in one line
        run_actors(cfg, opts, tmp_path, kill_after=(1, 2))
    result = failed.value.result
    world = json.loads((tmp_path / "world.json").read_text())
    assert sorted(int(k) for k in world["deaths"]) == dead
    noticed = max(d["noticed_at"] for d in world["deaths"].values())
    assert noticed - world["killed_at"] < opts.turn_deadline
    rows = list(csv.DictReader((tmp_path / "metrics.csv").open()))
    assert [int(r["episode"]) for r in rows] == list(range(1, len(rows) + 1))
    if on_death == "continue":
        assert result.stop_reason == "finished" and len(rows) == cfg.episodes
        assert int(rows[-1]["alive"]) == cfg.n_modules - len(dead)
    else:
        assert "died" in result.stop_reason and "--on-death stop" in result.stop_reason
        assert len(rows) < cfg.episodes
    theta, _ = load_policy(tmp_path / "policy.npz")
    assert theta.shape == (cfg.n_modules, 256, 9)
    # the kill lands once the launcher has seen episode 2 end (later if it heard the world late);
    # the killed process's last checkpoint is at most one episode past that
    assert 2 <= world["killed_after_episode"] < cfg.episodes
    assert all(world["policy_episodes"][str(i)] <= world["killed_after_episode"] + 1 for i in dead)


def test_a_module_process_that_fails_before_joining_stops_the_run_at_once_and_names_its_error(
        tmp_path, opts, monkeypatch):
    """Its listen port taken by another socket: the run stops as soon as that process has ended, and
    the failure line is its error, not the world's timeout waiting for modules that never come."""
    import socket

    import srmr_actors.transport.config as transport_config

    held = socket.socket()
    held.bind(("127.0.0.1", 0))
    held.listen()
    taken = held.getsockname()[1]
    ports = iter([taken])  # module process 0 listens on the first port the launcher picks
    pick = transport_config.free_port
    monkeypatch.setattr(transport_config, "free_port", lambda: next(ports, None) or pick())
    try:
        with pytest.raises(RunFailed) as failed:
            run_actors(small(), opts.replace(startup_timeout=60), tmp_path)
    finally:
        held.close()
    first = split_ids(small().n_modules, opts.procs)[0]
    reason, result = failed.value.reason, failed.value.result
    assert reason.startswith(f"modules {first[0]}-{first[-1]}: ") and str(failed.value) == reason, reason
    assert f"{taken}" in reason and "in use" in reason, reason
    assert failed.value.files == result.files and "metrics.csv" not in failed.value.files
    assert result.seconds < 60  # well inside the world's startup timeout, which it no longer waits out
    assert not (tmp_path / "metrics.csv").exists()  # no episode ran
