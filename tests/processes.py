"""Which processes are still alive (zombies waiting for a reaper do not count), and stopping them, for tests
that start runs."""

from __future__ import annotations

import os
import signal
import subprocess
import time
from pathlib import Path


def _stat(pid: int) -> tuple[str, int] | None:
    """(state, process group) of a process, None once it is gone."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    fields = text.rsplit(")", 1)[1].split()  # after "pid (comm)", which may hold spaces
    return fields[0], int(fields[2])


def alive(pids: list[int], group: int | None = None) -> list[int]:
    """Those of ``pids`` still alive (and in process group ``group``, when given)."""
    return [p for p in pids if (s := _stat(p)) is not None and s[0] != "Z" and group in (None, s[1])]


def in_group(pgid: int) -> list[int]:
    """The live processes of a process group."""
    return alive([int(p.name) for p in Path("/proc").iterdir() if p.name.isdigit()], pgid)


def wait_gone(find, timeout: float) -> list[int]:
    """Poll ``find()`` (live pids) until it is empty or ``timeout`` passes; what is left."""
    deadline = time.monotonic() + timeout
    while (left := find()) and time.monotonic() < deadline:
        time.sleep(0.2)
    return left


def stop_groups(procs: list[subprocess.Popen], bound_s: float = 10.0) -> None:
    """Stop each process and its children (each its own session): SIGTERM, then SIGKILL after ``bound_s``."""
    for proc in procs:
        _signal_group(proc, signal.SIGTERM)
    for proc in procs:
        try:
            proc.wait(bound_s)
        except subprocess.TimeoutExpired:
            _signal_group(proc, signal.SIGKILL)
            proc.wait(bound_s)


def _signal_group(proc: subprocess.Popen, sig: int) -> None:
    """Signal the process's group, unless it is gone already."""
    try:
        os.killpg(proc.pid, sig)
    except ProcessLookupError:
        pass
