"""A default ``srmr run`` (private: fresh run id, free port, per-run secret) in the background, as a
user starts one with ``srmr run --out DIR &``, for the tests that watch it from outside."""

from __future__ import annotations

import contextlib
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SRMR = [sys.executable, "-m", "tools.cli"]


@contextlib.contextmanager
def background_run(out: Path, *flags: str, first_episode: bool = True,
                   timeout: float = 90.0) -> Iterator[subprocess.Popen]:
    """``srmr run --shape 3x2 FLAGS --out OUT``, yielded once its observer key is written and (with
    ``first_episode``) its progress line counts a first episode; its stderr goes to ``OUT.stderr``;
    stopped (Ctrl-C, then kill) on every path."""
    stderr = out.with_name(out.name + ".stderr")
    with stderr.open("w") as err:
        proc = subprocess.Popen([*SRMR, "run", "--shape", "3x2", *flags, "--out", str(out)], cwd=ROOT,
                                stdout=subprocess.DEVNULL, stderr=err, text=True)
    try:
        deadline = time.monotonic() + timeout
        while not (out / "observer.key").exists() or (first_episode and "1/" not in stderr.read_text()):
            assert proc.poll() is None, f"srmr run exited early:\n{stderr.read_text()[-2000:]}"
            assert time.monotonic() < deadline, f"srmr run did not start within {timeout} s"
            time.sleep(0.1)
        yield proc
    finally:
        stop(proc)


def stop(proc: subprocess.Popen) -> None:
    """Ctrl-C, then kill: whatever is left of ``proc`` is gone."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(60)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(10)
