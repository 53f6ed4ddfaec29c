"""Every way a run can fail ends with one line on stderr, no traceback, a non-zero exit status, and a
summary that names only files that exist (docs/DESIGN.md §9)."""

import contextlib
import io
import json
import os
import re
import signal
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest

from srmr_actors.config import RunConfig
from srmr_actors.policy import policy_bytes
from srmr_actors.transport.config import free_port

pytestmark = pytest.mark.timeout(300)
SRMR = [sys.executable, "-m", "tools.cli"]
ROOT = Path(__file__).resolve().parents[1]
SMALL = ["--shape", "3x2", "--steps", "6", "--rounds", "2", "--quiet"]


def srmr(*args, timeout=240):
    return subprocess.run([*SRMR, *args], cwd=ROOT, capture_output=True, text=True, timeout=timeout)


def one_line_error(stderr: str) -> str:
    """The single error line of a failed command (warnings aside); fails the test otherwise."""
    assert "Traceback" not in stderr, stderr
    lines = [line for line in stderr.splitlines() if line.strip() and not line.startswith("warning:")]
    assert len(lines) == 1, stderr
    return lines[0]


def listed_files_exist(stdout: str, out: Path) -> None:
    match = re.search(r"results in .*/ \((.*)\)", stdout)
    assert match, stdout
    for name in match.group(1).split(", "):
        assert (out / name).is_file(), f"the summary names {name}, which does not exist"


# -- refused before anything starts ------------------------------------------------------------
@pytest.mark.parametrize("endpoint", ["tls/127.0.0.1:7447", "tcp/localhost:7447", "tcp/127.0.0.1:174813"])
def test_a_bad_endpoint_is_refused_in_the_parent_before_anything_is_spawned(tmp_path, endpoint):
    p = srmr("run", *SMALL, "--episodes", "2", "--endpoint", endpoint, "--out", str(tmp_path / "r"), timeout=60)
    assert p.returncode != 0
    assert endpoint in one_line_error(p.stderr)
    assert not (tmp_path / "r").exists()


def test_a_taken_port_is_refused_before_anything_is_spawned(tmp_path):
    import socket

    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        endpoint = f"tcp/127.0.0.1:{taken.getsockname()[1]}"
        p = srmr("run", *SMALL, "--episodes", "2", "--endpoint", endpoint, "--out", str(tmp_path / "r"), timeout=60)
    assert p.returncode != 0 and "in use" in one_line_error(p.stderr)
    assert not (tmp_path / "r" / "config.json").exists()


@pytest.mark.parametrize("command", ["run", "learn"])
@pytest.mark.parametrize("where", ["existing-file", "unwritable"])
def test_a_results_directory_that_cannot_be_written_is_refused_before_any_work(tmp_path, command, where):
    out = tmp_path / "file"
    out.write_text("not a directory")
    if where == "unwritable":  # proc refuses new entries even to root
        out = Path("/proc/self/srmr-results")
    t0 = time.monotonic()
    p = srmr(command, "--episodes", "100000", "--out", str(out), timeout=120)
    assert p.returncode != 0
    assert str(out) in one_line_error(p.stderr)
    assert time.monotonic() - t0 < 60, "it trained before it failed"


@pytest.mark.parametrize("args", [["run", "--turn-deadline", "nan"], ["run", "--barrier-deadline", "inf"],
                                  ["learn", "--alpha", "nan"]])
def test_nan_and_inf_are_refused_at_the_edge(tmp_path, args):
    p = srmr(*args, "--out", str(tmp_path / "r"), timeout=60)
    assert p.returncode != 0
    assert "nan" in one_line_error(p.stderr).lower() or "inf" in p.stderr.lower()
    assert not (tmp_path / "r").exists()


# -- files that are not what they claim ----------------------------------------------------------
def _policy(theta=None, **config) -> bytes:
    cfg = RunConfig(shape="2x1", learner="local")
    theta = np.zeros((2, 256, 9)) if theta is None else theta
    data = policy_bytes(theta, cfg)
    if not config:
        return data
    with np.load(io.BytesIO(data)) as z:
        arrays = dict(z)
    arrays["config"] = np.array(json.dumps({**json.loads(str(arrays["config"])), **config}))
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return buf.getvalue()


def _crc_damaged() -> bytes:
    data = bytearray(_policy(np.ones((2, 256, 9))))
    with zipfile.ZipFile(io.BytesIO(bytes(data))) as z:
        info = z.getinfo("theta.npy")
    start = info.header_offset + 30 + len(info.filename) + 40  # inside theta's compressed bytes
    data[start] ^= 0xFF
    return bytes(data)


@pytest.mark.parametrize("content, message", [
    (b"", "not an srmr policy"),
    (lambda: _policy()[:200], "not an srmr policy"),
    (_crc_damaged, "not an srmr policy"),
    (lambda: _policy(episodes="ten"), "episodes 'ten'"),
    (lambda: _policy(np.full((2, 256, 9), np.nan)), "NaN or infinite"),
    (lambda: _policy(np.full((2, 256, 9), np.inf)), "NaN or infinite"),
], ids=["empty", "truncated", "crc-damaged", "wrongly-typed-config", "nan-theta", "inf-theta"])
def test_evaluate_of_a_damaged_policy_is_one_line(tmp_path, content, message):
    path = tmp_path / "policy.npz"
    path.write_bytes(content() if callable(content) else content)
    p = srmr("evaluate", str(path), "--runs", "1", timeout=60)
    assert p.returncode != 0
    assert message in one_line_error(p.stderr)


@pytest.mark.parametrize("command", [["trace", "info"], ["replay"]])
def test_a_missing_trace_is_one_line(tmp_path, command):
    p = srmr(*command, str(tmp_path / "none.mcap"), timeout=60)
    assert p.returncode != 0 and "none.mcap" in one_line_error(p.stderr)


# -- parts that fail mid-run ---------------------------------------------------------------------
def _children(pid: int) -> list[tuple[int, str]]:
    """(pid, role) of the launcher's spawned children in start order: world first, then modules."""
    kids = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            ppid = int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1])
            cmdline = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode()
        except (OSError, IndexError, ValueError):
            continue
        if ppid == pid and "spawn_main" in cmdline and "resource_tracker" not in cmdline:
            kids.append(int(entry.name))
    kids.sort()
    return [(k, "world" if n == 0 else "modules") for n, k in enumerate(kids)]


def _run_until(tmp_path: Path, extra: list[str], episodes_done: int = 2) -> tuple[subprocess.Popen, Path]:
    out = tmp_path / "r"
    proc = subprocess.Popen([*SRMR, "run", *SMALL, "--episodes", "100000", "--out", str(out), *extra], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 150
    while time.monotonic() < deadline and proc.poll() is None:
        world = out / "world.json"
        if world.exists() and json.loads(world.read_text()).get("episodes_done", 0) >= episodes_done:
            return proc, out
        time.sleep(0.2)
    proc.kill()
    raise AssertionError(f"the run did not get going: {proc.communicate()[1][-2000:]}")


def _finish(proc: subprocess.Popen, timeout: float = 120) -> tuple[str, str]:
    try:
        return proc.communicate(timeout=timeout)
    finally:
        proc.kill()


@pytest.mark.parametrize("victim, on_death, message", [
    ("world", "continue", "the world service died (killed by SIGKILL)"),
    ("modules", "continue", "died (killed by SIGKILL)"),
    ("modules", "stop", "--on-death stop"),
], ids=["dead-world", "dead-module-process", "on-death-stop"])
def test_a_part_that_dies_fails_the_run_loudly_and_keeps_what_was_done(tmp_path, victim, on_death, message):
    proc, out = _run_until(tmp_path, ["--checkpoint-every", "1", "--on-death", on_death, "--turn-deadline", "1",
                                      "--episodes", "30"])
    pid = next(k for k, role in _children(proc.pid) if role == victim)
    os.kill(pid, signal.SIGKILL)
    stdout, stderr = _finish(proc)
    assert proc.returncode not in (0, None)
    assert message in one_line_error(stderr)
    listed_files_exist(stdout, out)
    rows = (out / "metrics.csv").read_text().splitlines()[1:]
    assert len(rows) >= 2
    assert (out / "policy.npz").is_file()
    assert not list(out.rglob("*.tmp"))


def test_what_a_process_killed_mid_write_left_is_removed_and_nothing_else(tmp_path):
    """The test above catches a SIGKILL mid-write only now and then; this is the clean-up it needs."""
    from srmr_actors.files import drop_partial_writes

    (tmp_path / "parts").mkdir()
    left = tmp_path / "parts" / ".modules-00000.npz.4242.tmp"
    other = tmp_path / ".world.json.4243.tmp"  # another process's write, maybe still going on
    for path in (left, other, tmp_path / "parts" / "modules-00000.npz"):
        path.write_bytes(b"x")
    drop_partial_writes(tmp_path, 4242)
    assert not left.exists() and other.exists() and (tmp_path / "parts" / "modules-00000.npz").exists()


def test_a_barrier_timeout_fails_the_run_loudly(tmp_path):
    proc, out = _run_until(tmp_path, ["--turn-deadline", "0.3", "--barrier-deadline", "2", "--episodes", "30",
                                      "--checkpoint-every", "1"])
    pid = [k for k, role in _children(proc.pid) if role == "modules"][-1]
    os.kill(pid, signal.SIGSTOP)  # alive for liveliness, silent for the barrier
    try:
        stdout, stderr = _finish(proc, timeout=150)
    finally:
        with contextlib.suppress(ProcessLookupError):  # the launcher has killed it already
            os.kill(pid, signal.SIGKILL)
    assert proc.returncode not in (0, None)
    assert "end-of-episode report" in one_line_error(stderr)
    listed_files_exist(stdout, out)


@pytest.mark.parametrize("command", ["world", "modules"])
def test_nobody_to_meet_is_one_line_and_non_zero(tmp_path, command):
    extra = ["--ids", "0-1"] if command == "modules" else []
    p = srmr(command, "--shape", "2x1", "--endpoint", f"tcp/127.0.0.1:{free_port()}", "--startup-timeout", "3",
             "--out", str(tmp_path / "w"), *extra, timeout=120)
    assert p.returncode != 0
    assert "within 3.0s" in one_line_error(p.stderr)
