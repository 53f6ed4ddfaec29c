"""What a Dask worker runs for one trial: the trial in a child process, its checkpoints shipped back.

The trial runs in a process of its own (a worker's process may not start the processes of a Zenoh
trial) in a fresh directory, starting from the files its Variable holds. While it runs, each new set
of the files under ``watch`` (an actor trial's checkpoints) replaces the Variable's, and the client
is told: a trial rescheduled after its worker was lost starts from them. Progress goes to the
client as events on the run's topic, at most a few a second."""

from __future__ import annotations

import os
import pickle
import shutil
import subprocess
import sys
import tempfile
import threading
import time
import uuid
from collections.abc import Callable
from pathlib import Path

from .bundle import pack, unpack
from .child import RESULT

__all__ = ["run_task"]

SHIP_EVERY_S = 5.0
"""Least time between two shipments of a running trial's checkpoints (each is its whole run directory)."""
PROGRESS_EVERY_S = 0.5


def _stamp(root: Path, watch: str) -> tuple:
    """What changes when a new checkpoint lands under ``watch``: names and sizes of its checkpoints."""
    found = (root / watch).glob("checkpoints/*")
    return tuple(sorted((p.name, p.stat().st_size) for p in found if p.is_file()))


def _cancelled() -> bool:
    """Whether the scheduler no longer wants this task (the client went, or cancelled it)."""
    from distributed import get_worker
    from distributed.worker import thread_state

    ts = get_worker().state.tasks.get(thread_state.key)
    return ts is None or ts.state in ("cancelled", "released", "forgotten")


def run_task(topic: str, index: int, fn: Callable, args: tuple,
             watch: str | None) -> tuple[object, dict, str, int]:
    """Run ``fn(*args, progress)`` in a child process; return its value, the files it wrote, and
    this sitting's name and episode count (the client adds what its events have not yet said)."""
    from distributed import Variable, get_worker

    worker = get_worker()
    sitting = uuid.uuid4().hex[:8]  # a rescheduled run of the same trial counts its episodes apart
    variable = Variable(f"{topic}-{index}")
    root = Path(tempfile.mkdtemp(prefix="srmr-trial-", dir=worker.local_directory))
    try:
        unpack(variable.get(timeout=30), root)
        read_counts, write_counts = os.pipe()
        call = pickle.dumps((fn, args))
        child = subprocess.Popen([sys.executable, "-m", "srmr_actors.cluster.child", str(write_counts)],
                                 cwd=root, stdin=subprocess.PIPE, pass_fds=(write_counts,))
        os.close(write_counts)
        done = [0]
        threading.Thread(target=_count, args=(read_counts, done), daemon=True).start()
        try:
            child.stdin.write(len(call).to_bytes(8, "little") + call)
            child.stdin.flush()
            shipped, sent, last_ship, last_count = _stamp(root, watch) if watch else (), 0, 0.0, 0.0
            while child.poll() is None:
                time.sleep(0.2)
                now = time.monotonic()
                if done[0] > sent and now - last_count >= PROGRESS_EVERY_S:
                    sent, last_count = done[0], now
                    worker.log_event(topic, ("progress", index, (sitting, sent)))
                if watch and now - last_ship >= SHIP_EVERY_S and (stamp := _stamp(root, watch)) != shipped:
                    variable.set(pack(root, watch))
                    worker.log_event(topic, ("checkpoint", index, watch))
                    shipped, last_ship = stamp, now
                if _cancelled():
                    child.terminate()
                    child.wait(120)
                    raise RuntimeError(f"trial {index} was cancelled")
        finally:
            if child.poll() is None:
                child.kill()
                child.wait(5)
        if child.returncode != 0 or not (root / RESULT).is_file():
            raise RuntimeError(f"trial {index} on worker {worker.address} ended with exit code "
                               f"{child.returncode}")
        ok, value = pickle.loads((root / RESULT).read_bytes())
        (root / RESULT).unlink()
        if not ok:
            raise RuntimeError(value)
        return value, pack(root), sitting, done[0]
    finally:
        shutil.rmtree(root, ignore_errors=True)


def _count(fd: int, done: list[int]) -> None:
    with os.fdopen(fd) as lines:
        for line in lines:
            done[0] += int(line)
