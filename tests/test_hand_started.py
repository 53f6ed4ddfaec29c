"""Parts of a run started by hand (srmr world / modules / merge) fail loudly, with one error line."""

import subprocess
import sys
import uuid
from pathlib import Path

import pytest

from srmr_actors.transport.config import free_port

pytestmark = pytest.mark.timeout(180)
ROOT = Path(__file__).parent.parent


def _srmr(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "tools.cli", *args], capture_output=True, text=True,
                          timeout=timeout, cwd=ROOT)


@pytest.mark.parametrize("part", ["world", "modules"])
def test_a_part_alone_times_out_and_exits_non_zero(tmp_path, part):
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    args = [part, "--shape", "3x2", "--episodes", "2", "--run-id", f"h{uuid.uuid4().hex[:8]}", "--endpoint",
            endpoint, "--startup-timeout", "3", "--out", str(tmp_path / part)]
    done = _srmr(*args, *(["--ids", "0-2"] if part == "modules" else []))
    errors = [line for line in done.stderr.splitlines() if "error:" in line]
    assert done.returncode != 0, done.stderr
    assert len(errors) == 1 and "within 3.0s" in errors[0] and "Traceback" not in done.stderr, done.stderr


def test_merge_refuses_what_is_no_world_results_directory(tmp_path):
    done = _srmr("merge", str(tmp_path))
    assert done.returncode != 0 and done.stderr.count("\n") == 1
    assert "not a results directory srmr world wrote" in done.stderr


def test_listen_and_router_together_are_refused(tmp_path):
    done = _srmr("modules", "--ids", "0", "--router", "tcp/127.0.0.1:7447", "--listen", "tcp/127.0.0.1:0",
                 "--out", str(tmp_path))
    assert done.returncode != 0 and "drop --listen or --router" in done.stderr
