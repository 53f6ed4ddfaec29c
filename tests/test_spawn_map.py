"""spawn_map: trials that start processes of their own, several at once, stopped together."""

from __future__ import annotations

import time

import pytest

from srmr_actors.trials import spawn_map

pytestmark = pytest.mark.procs


def square_after(seconds: float, x: int, report) -> int:
    report(x)
    time.sleep(seconds)
    return x * x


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
