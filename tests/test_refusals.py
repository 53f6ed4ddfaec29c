"""Absurd values, sizes and files are refused in one line before anything runs or is written."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from srmr_actors.config import RunConfig
from srmr_actors.policy import save_policy
from srmr_actors.transport.options import ActorOptions

pytestmark = pytest.mark.timeout(300)
SRMR = [sys.executable, "-m", "tools.cli"]
ROOT = Path(__file__).resolve().parents[1]
TINY = ["--shape", "3x2", "--steps", "6", "--rounds", "2", "--episodes", "2", "--quiet"]


def srmr(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([*SRMR, *args], cwd=ROOT, capture_output=True, text=True, timeout=timeout)


def refused(p: subprocess.CompletedProcess, out: Path) -> str:
    """The one error line of a command refused with exit 2 that wrote nothing."""
    assert p.returncode == 2 and "Traceback" not in p.stderr, p.stderr
    lines = [line for line in p.stderr.splitlines() if line.strip()]
    assert len(lines) == 1, p.stderr
    assert not out.exists()
    return lines[0]


@pytest.mark.parametrize("command", ["learn", "run"])
@pytest.mark.parametrize("flag, value, said", [
    ("--alpha", "inf", "alpha inf: need a finite number"),
    ("--alpha", "-1", "alpha -1.0: need a rate above 0"),
    ("--agree-eps", "nan", "agree-eps nan"),
    ("--alpha-tau", "0", "alpha tau 0.0: must be positive"),
])
def test_a_non_finite_or_out_of_range_flag_is_one_line(tmp_path, command, flag, value, said):
    out = tmp_path / "r"
    assert said in refused(srmr(command, *TINY, flag, value, "--out", str(out)), out)


@pytest.mark.parametrize("changes", [dict(agreement="push-sum"), dict(learner="agree-reward"), dict(mode="async"),
                                     dict(agree_eps=0.01), dict(agreement="neighbors")])
def test_an_agreed_module_count_without_sum_keeping_rounds_is_refused(changes):
    """Only rounds that keep the shares' sum make each share tend to 1/N; elsewhere the estimate would drift."""
    with pytest.raises(ValueError, match="module count agreed: built for agree-all with synchronous metropolis or "
                                         "pairwise agreement"):
        RunConfig(module_count="agreed", **changes)
    RunConfig(module_count="agreed")  # the defaults take it


def test_an_agreed_module_count_is_refused_in_one_line_on_the_command_line(tmp_path):
    out = tmp_path / "r"
    said = refused(srmr("learn", *TINY, "--module-count", "agreed", "--agreement", "push-sum", "--out", str(out)), out)
    assert "module count agreed: built for agree-all" in said


def test_a_config_file_with_inf_is_refused_like_the_flag(tmp_path):
    toml, stored, out = tmp_path / "c.toml", tmp_path / "config.json", tmp_path / "r"
    toml.write_text("alpha = inf\n")
    stored.write_text('{"config": {"alpha": Infinity}}')
    for path in (toml, stored):
        assert "alpha inf: need a finite number" in refused(srmr("learn", *TINY, "--config", str(path),
                                                                 "--out", str(out)), out)


def test_the_api_refuses_every_absurd_number_with_a_value_error():
    for bad in [dict(alpha=float("inf")), dict(alpha="0.1"), dict(steps=0), dict(episodes=True),
                dict(agree_time=float("nan")), dict(staleness=-1), dict(seed=-1), dict(rounds=10**6)]:
        with pytest.raises(ValueError):
            RunConfig(**bad)
    for bad in [dict(loss=float("nan")), dict(loss=1.0), dict(turn_deadline=float("inf")), dict(procs=0),
                dict(checkpoint_every=0), dict(delay="999999s"), dict(value_bound=-1.0)]:
        with pytest.raises(ValueError):
            ActorOptions(**bad)


@pytest.mark.parametrize("command", ["learn", "run"])
def test_a_robot_past_the_size_limit_is_refused_at_once(tmp_path, command):
    out = tmp_path / "r"
    line = refused(srmr(command, *TINY, "--shape", "1000x1000", "--out", str(out), timeout=60), out)
    assert "1,000,000 modules" in line and "at most 10,000" in line


def test_the_actor_engine_refuses_more_modules_than_it_takes(tmp_path):
    out = tmp_path / "r"
    line = refused(srmr("run", *TINY, "--shape", "50x50", "--out", str(out), timeout=60), out)
    assert "2,500 modules" in line and "at most" in line


@pytest.mark.parametrize("command", ["learn", "run"])
def test_procs_0_is_refused_alike_by_both_engines(tmp_path, command):
    out = tmp_path / "r"
    line = refused(srmr(command, *TINY, "--procs", "0", "--out", str(out)), out)
    assert "procs 0: need a whole number" in line


def test_an_initial_policy_of_another_shape_is_refused_naming_both(tmp_path):
    policy, out = tmp_path / "p15.npz", tmp_path / "r"
    save_policy(policy, np.ones((15, 256, 9)), RunConfig(shape="5x3", learner="local"))
    line = refused(srmr("learn", *TINY, "--learner", "local", "--shape", "4x5", "--init-policy", str(policy),
                        "--out", str(out)), out)
    assert "(15, 256, 9)" in line and "(20, 256, 9)" in line


@pytest.mark.procs
def test_a_malformed_zenoh_config_is_refused_before_anything_is_spawned(tmp_path):
    bad, out = tmp_path / "mine.json5", tmp_path / "r"
    bad.write_text("{ mode: 5 }")
    line = refused(srmr("run", *TINY, "--zenoh-config", str(bad), "--out", str(out), timeout=30), out)
    assert str(bad) in line and "line 1, column" in line and ".rs:" not in line


@pytest.mark.procs
def test_replaced_credentials_of_a_users_zenoh_config_are_named_once(tmp_path):
    mine, out = tmp_path / "mine.json5", tmp_path / "r"
    mine.write_text('{ transport: { auth: { usrpwd: { user: "me", password: "secret-of-mine" } } } }')
    p = srmr("run", *TINY, "--learner", "agree-reward", "--zenoh-config", str(mine), "--out", str(out),
             timeout=240)
    assert p.returncode == 0, p.stderr
    warnings = [line for line in p.stderr.splitlines() if "transport/auth/usrpwd" in line]
    assert len(warnings) == 1 and warnings[0].startswith("warning: zenoh config") and str(mine) in warnings[0]
    assert "secret-of-mine" not in p.stderr
    assert "transport/auth/usrpwd" in (out / "world.log").read_text()


@pytest.mark.procs
def test_a_stopped_module_process_is_named_as_stalled_not_as_a_world_gone(tmp_path):
    from test_failures import _children, _run_until

    proc, _ = _run_until(tmp_path, ["--episodes", "400", "--checkpoint-every", "1"])
    pid = [k for k, role in _children(proc.pid) if role == "modules"][-1]
    try:
        os.kill(pid, signal.SIGSTOP)  # longer than zenoh's 10 s lease: the world drops its session
        time.sleep(14)
        os.kill(pid, signal.SIGCONT)
        _, stderr = proc.communicate(timeout=180)
    finally:
        proc.kill()
        with contextlib.suppress(ProcessLookupError):
            os.kill(pid, signal.SIGCONT)
            os.kill(pid, signal.SIGKILL)
    line = [line for line in stderr.splitlines() if "error:" in line]
    assert proc.returncode == 1 and len(line) == 1, stderr
    assert "modules 3-5: stalled: no heartbeat for 1" in line[0] and "world service went away" not in stderr


@pytest.mark.parametrize("command", ["learn", "experiment"])
@pytest.mark.parametrize("address, said", [
    ("scheduler:8786", "give the Dask scheduler's address"),
    ("tcp://127.0.0.1", "the address needs a port"),
    ("tcp://127.0.0.1:1", "nothing answers there"),
])
def test_a_cluster_address_that_reaches_no_scheduler_is_one_line(tmp_path, command, address, said):
    out = tmp_path / "r"
    args = ["experiment", "stuck-table", "--scale", "tiny"] if command == "experiment" else ["learn", *TINY, "--trials", "2"]
    assert said in refused(srmr(*args, "--cluster", address, "--out", str(out)), out)


@pytest.mark.parametrize("args", [["learn", *TINY, "--trials", "2", "--procs", "2"],
                                  ["experiment", "stuck-table", "--scale", "tiny", "--actor-trials", "2"]])
def test_local_process_counts_beside_a_cluster_are_refused(tmp_path, args):
    out = tmp_path / "r"
    assert "with --cluster the workers' threads decide" in refused(
        srmr(*args, "--cluster", "tcp://127.0.0.1:1", "--out", str(out)), out)
