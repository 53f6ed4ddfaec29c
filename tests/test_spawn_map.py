"""spawn_map: trials that start processes of their own, several at once, stopped together."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
from processes import alive, wait_gone

from srmr_actors.engine.trials import spawn_map

pytestmark = pytest.mark.procs


def square_after(seconds: float, x: int, report) -> int:
    report(x)
    time.sleep(seconds)
    return x * x


def pid_then_sleep(seconds: float, report) -> None:
    report(os.getpid())
    time.sleep(seconds)


def fail_after(seconds: float, message: str, report) -> None:
    time.sleep(seconds)
    if message:
        raise ValueError(message)


def test_every_worker_runs_at_most_procs_at_a_time_and_reports_back():
    results, progress = [], []
    start = time.monotonic()
    spawn_map(square_after, [(1.0, x) for x in range(1, 5)], procs=2, progress=progress.append,
              on_result=results.append)
    assert sorted(results) == [1, 4, 9, 16] and sorted(progress) == [1, 2, 3, 4]
    assert time.monotonic() - start >= 2.0  # four one-second workers, two at a time


def test_a_failing_worker_stops_the_others_and_reaches_the_caller_as_itself():
    start = time.monotonic()
    with pytest.raises(ValueError, match="bad trial"):
        spawn_map(fail_after, [(0.5, "bad trial"), (60.0, "")], procs=2, progress=lambda n: None,
                  on_result=lambda r: None)
    assert time.monotonic() - start < 30  # the sleeping worker was interrupted, not waited out


def test_a_worker_whose_parent_is_killed_outright_stops():
    """Nobody would collect its result, and a later sitting would run the same trial beside it."""
    here = Path(__file__).parent
    script = (f"import sys; sys.path.insert(0, {str(here)!r})\n"
              "from test_spawn_map import pid_then_sleep\n"
              "from srmr_actors.engine.trials import spawn_map\n"
              "spawn_map(pid_then_sleep, [(120.0,)], procs=1, progress=lambda pid: print(pid, flush=True),\n"
              "          on_result=print)\n")
    parent = subprocess.Popen([sys.executable, "-c", script], cwd=here.parent, stdout=subprocess.PIPE, text=True)
    try:
        worker = int(parent.stdout.readline())
        assert alive([worker])
        parent.kill()
        parent.wait(10)
        left = wait_gone(lambda: alive([worker]), 30)
    finally:
        parent.kill()
    if left:
        os.kill(worker, 9)
    assert not left, "the worker outlived its parent"
