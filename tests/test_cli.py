"""The srmr command line as a user runs it: subprocesses with timeouts."""

import contextlib
import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from processes import in_group, wait_gone

from tools import cli

pytestmark = pytest.mark.procs  # every test here starts processes or Zenoh sessions

SRMR = [sys.executable, "-m", "tools.cli"]
ROOT = Path(__file__).resolve().parents[1]


def srmr(*args, timeout=240):
    return subprocess.run([*SRMR, *args], cwd=ROOT, capture_output=True, text=True, timeout=timeout)


def test_learn_writes_a_results_directory_and_evaluate_reads_it(tmp_path):
    out = tmp_path / "r"
    p = srmr("learn", "--episodes", "300", "--seed", "7", "--out", str(out), "--quiet")
    assert p.returncode == 0, p.stderr
    for name in ("config.json", "metrics.csv", "policy.npz", "learning_curve.png", "summary.json"):
        assert (out / name).is_file(), name
    rows = list(csv.DictReader((out / "metrics.csv").open()))
    assert len(rows) == 300 and rows[0]["episode"] == "1" and "reward" in rows[0]
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["seed"] == 7 and cfg["config"]["episodes"] == 300
    gif = tmp_path / "a.gif"
    p = srmr("evaluate", str(out / "policy.npz"), "--runs", "3", "--gif", str(gif))
    assert p.returncode == 0, p.stderr
    assert "stuck" in p.stdout and "/3" in p.stdout
    assert gif.read_bytes()[:6] == b"GIF89a"


def test_trials_write_one_directory_each_and_a_mean_curve(tmp_path):
    out = tmp_path / "t"
    p = srmr("learn", "--episodes", "100", "--trials", "2", "--out", str(out), "--quiet")
    assert p.returncode == 0, p.stderr
    assert (out / "trials" / "trial-000" / "policy.npz").is_file()
    assert (out / "trials" / "trial-001" / "metrics.csv").is_file()
    header = (out / "metrics.csv").read_text().splitlines()[0]
    assert header.startswith("episode,reward,reward_se")
    assert json.loads((out / "config.json").read_text())["seeds"] == [0, 1]


@pytest.mark.parametrize("args, message", [
    (["learn", "--learner", "nope"], "invalid choice"),
    (["learn", "--shape", "no-such-file.txt"], "neither WxH"),
    (["learn", "--growth", "2x2"], "SHAPE:EPISODES"),
    (["learn", "--episodes", "0"], "episodes 0: need 1 to"),
    (["evaluate"], "--gait"),
])
def test_bad_flags_give_a_clear_error_and_write_nothing(tmp_path, args, message):
    p = srmr(*args, "--out", str(tmp_path / "x")) if args[0] == "learn" else srmr(*args)
    assert p.returncode == 2
    assert message in p.stderr
    assert not (tmp_path / "x").exists()


def test_bad_shape_file_names_the_line(tmp_path):
    f = tmp_path / "shape.txt"
    f.write_text("##\n#Q\n")
    p = srmr("learn", "--shape", str(f), "--out", str(tmp_path / "x"))
    assert p.returncode == 2 and "line 2" in p.stderr and "'Q'" in p.stderr


def test_interrupt_stops_learning_and_leaves_no_partial_results(tmp_path):
    out = tmp_path / "r"
    proc = subprocess.Popen([*SRMR, "learn", "--episodes", "10000000", "--out", str(out)], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        while not out.exists() and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.2)  # the command holds its directory once it has started: then it is learning
        time.sleep(2)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=30)
    finally:
        proc.kill()
    assert proc.returncode == 130, err
    assert "interrupted" in err
    assert not any(p.name.endswith(".tmp") for p in out.rglob("*"))


def test_ctrl_c_while_a_command_starts_is_one_line_too(monkeypatch, capsys):
    """Importing every command's module takes seconds on a busy machine; Ctrl-C then is no traceback."""
    def interrupted():
        raise KeyboardInterrupt
    monkeypatch.setattr(cli, "build_parser", interrupted)
    assert cli.main(["learn"]) == 130
    assert capsys.readouterr().err == "srmr: interrupted\n"


def test_a_run_whose_command_is_killed_outright_stops_its_world_and_modules_too(tmp_path):
    """SIGKILL (or a crash) of ``srmr run`` itself: its world and module processes stop as if
    interrupted, keeping what they learned, instead of learning on with nobody to collect it."""
    out = tmp_path / "run"
    proc = subprocess.Popen([*SRMR, "run", "--episodes", "100000", "--checkpoint-every", "2", "--out", str(out),
                             "--quiet"], cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    try:
        deadline = time.monotonic() + 120
        while not (out / "checkpoints").is_dir() and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.5)
        assert proc.poll() is None and len(in_group(proc.pid)) >= 4  # the command, its world and modules
        proc.kill()
        proc.wait(10)
        left = wait_gone(lambda: in_group(proc.pid), 60)
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
    assert not left, f"processes {left} of the killed run are still running"
    assert json.loads((out / "world.json").read_text())["stop_reason"] == "interrupted"
    assert len((out / "metrics.csv").read_text().splitlines()) >= 3


def test_kill_while_a_command_starts_is_one_line_too():
    """``kill`` during the parser's imports ends as Ctrl-C does there, not silently on the signal's default."""
    script = ("import os, signal, sys, time\n"
              "from tools import cli\n"
              "def starting():\n"
              "    os.kill(os.getpid(), signal.SIGTERM)\n"
              "    time.sleep(30)\n"
              "cli.build_parser = starting\n"
              "sys.exit(cli.main(['learn']))\n")
    proc = subprocess.run([sys.executable, "-c", script], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert (proc.returncode, proc.stderr) == (130, "srmr: interrupted\n")


def test_a_killed_run_stops_as_ctrl_c_does_with_one_line_and_its_results_so_far(tmp_path):
    """``kill PID`` reaches only the command's own process: it must stop the world and the modules
    itself, write what it has and say so (before, it died silently on the signal's default)."""
    out = tmp_path / "run"
    proc = subprocess.Popen([*SRMR, "run", "--episodes", "100000", "--checkpoint-every", "2", "--out", str(out),
                             "--quiet"], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    try:
        deadline = time.monotonic() + 120
        while not (out / "checkpoints").is_dir() and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.5)
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=60)
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)  # its world and module processes too, on every path
    assert proc.returncode == 130, err[-2000:]
    assert err.strip().splitlines()[-1] == "srmr run: interrupted"
    assert json.loads((out / "world.json").read_text())["stop_reason"] == "interrupted"
    assert len((out / "metrics.csv").read_text().splitlines()) >= 3  # the header and two episodes at least


def test_a_results_directory_is_held_by_one_process_at_a_time(tmp_path):
    from srmr_actors.files import holding

    out = tmp_path / "new" / "out"
    with holding(out) as held:
        assert held.is_dir()
        with pytest.raises(ValueError, match="being written by another srmr process"):
            with holding(out):
                pass  # a second open of the directory, as another process would make
    with holding(out):
        pass  # released at the end of the first


def test_a_second_command_on_a_directory_in_use_is_refused_and_changes_nothing(tmp_path):
    """Even with --force, which would otherwise empty the running run's directory under it."""
    out = tmp_path / "r"
    first = subprocess.Popen([*SRMR, "learn", "--episodes", "10000000", "--checkpoint-every", "100", "--out",
                              str(out), "--quiet"], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                             text=True)
    try:
        deadline = time.monotonic() + 120
        while not (out / "checkpoint.npz").is_file() and time.monotonic() < deadline and first.poll() is None:
            time.sleep(0.5)
        assert (out / "checkpoint.npz").is_file()
        def names():  # the running run's own half-written .tmp comes and goes; the files it keeps must stay
            return sorted(p.name for p in out.iterdir() if not p.name.endswith(".tmp"))

        before = names()
        for args in (["learn", "--episodes", "50", "--force", "--out", str(out)], ["learn", "--resume", str(out)]):
            p = srmr(*args)
            assert p.returncode == 2, p.stderr
            assert p.stderr.strip().splitlines()[-1] == (
                f"srmr learn: error: {out}/ is being written by another srmr process; wait for it to end, "
                "or choose another --out")
        assert names() == before and first.poll() is None  # nothing emptied
    finally:
        first.kill()
        first.communicate(timeout=30)


def test_every_command_has_help():
    for cmd in ("learn", "evaluate", "bench"):
        p = srmr(cmd, "--help", timeout=60)
        assert p.returncode == 0 and "usage" in p.stdout


def test_run_over_zenoh_writes_the_results_directory(tmp_path):
    from srmr_actors.transport.config import free_port

    out = tmp_path / "run"
    p = srmr("run", "--shape", "3x2", "--episodes", "3", "--steps", "5", "--rounds", "2", "--out", str(out),
             "--endpoint", f"tcp/127.0.0.1:{free_port()}", "--run-id", "clitest", timeout=240)
    assert p.returncode == 0, p.stderr[-2000:]
    assert "3 episodes" in p.stdout and "rejected messages: 0" in p.stdout
    for name in ("config.json", "metrics.csv", "policy.npz", "learning_curve.png", "world.json"):
        assert (out / name).is_file(), name
    assert len((out / "metrics.csv").read_text().splitlines()) == 4


def test_agree_prints_the_table_and_writes_agree_csv(tmp_path):
    out = tmp_path / "agree"
    p = srmr("agree", "--shape", "3x2", "--rounds", "20", "--out", str(out), timeout=240)
    assert p.returncode == 0, p.stderr[-2000:]
    assert "metropolis" in p.stdout and "max error" in p.stdout
    header = (out / "metropolis" / "agree.csv").read_text().splitlines()[0]
    assert header.startswith("round,time_s,max_error,disagreement")
    assert (out / "convergence.png").is_file()
