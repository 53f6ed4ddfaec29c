"""Which code produced a result: the package version and, in a git checkout, the commit."""

from __future__ import annotations

import functools
import subprocess
from importlib import metadata
from pathlib import Path

__all__ = ["code_version"]

_ROOT = Path(__file__).resolve().parent.parent


def _git(*args: str) -> str | None:
    try:
        done = subprocess.run(["git", "-C", str(_ROOT), *args], capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.TimeoutExpired):
        return None
    return done.stdout.strip() if done.returncode == 0 else None


@functools.cache
def code_version() -> str:
    """``srmr 0.1.0 (git 1a2b3c4)``, ``+dirty`` when the checkout's code has uncommitted changes; the version
    alone when the package is not run from a git checkout. Results carry it so that a figure can be traced to
    code. Results under ``data/`` are not code: a study writing there leaves the version as it was, so that
    processes started minutes apart from one checkout (a cluster's workers and its client) agree."""
    try:
        version = f"srmr {metadata.version('srmr')}"
    except metadata.PackageNotFoundError:
        version = "srmr (not installed)"
    if not (_ROOT / ".git").exists():
        return version
    commit = _git("rev-parse", "--short=10", "HEAD")
    if commit is None:
        return version
    dirty = _git("status", "--porcelain", "--untracked-files=no", "--", ".", ":(exclude)data")
    return f"{version} (git {commit}{'+dirty' if dirty else ''})"
