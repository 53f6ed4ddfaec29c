"""A directory's files as one picklable value, to carry a trial's files between machines."""

from __future__ import annotations

import shutil
from pathlib import Path, PurePosixPath

from ..files import write_atomic

__all__ = ["pack", "unpack", "replace_dir"]

Bundle = dict[str, bytes]
"""Relative POSIX path -> the file's bytes."""


def pack(root: str | Path, under: str = "") -> Bundle:
    """Every file below ``root / under``, keyed by its path relative to ``root`` ({} if it is absent)."""
    root = Path(root)
    top = root / under
    if not top.is_dir():
        return {}
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in sorted(top.rglob("*")) if p.is_file()}


def _checked(name: str) -> PurePosixPath:
    path = PurePosixPath(name)
    if not name or path.is_absolute() or ".." in path.parts or "\\" in name:
        raise ValueError(f"a trial's file {name!r} names a place outside its directory; refused")
    return path


def unpack(bundle: Bundle, root: str | Path) -> list[Path]:
    """Write every file of ``bundle`` below ``root`` (each atomically); a path that would leave
    ``root`` refuses the whole bundle before anything is written."""
    paths = [Path(root, _checked(name)) for name in bundle]
    for path, data in zip(paths, bundle.values()):
        path.parent.mkdir(parents=True, exist_ok=True)
        write_atomic(path, data)
    return paths


def replace_dir(bundle: Bundle, root: str | Path, under: str) -> None:
    """Make ``root / under`` hold exactly the bundle's files: written beside it first, then swapped
    in, so a reader sees the old set or the new one, never a mix (a checkpoint and its metrics)."""
    root = Path(root)
    for name in bundle:
        if not PurePosixPath(_checked(name)).is_relative_to(PurePosixPath(under)):
            raise ValueError(f"a trial's file {name!r} lies outside {under}; refused")
    target = root / under
    incoming = target.with_name(target.name + ".incoming")
    shutil.rmtree(incoming, ignore_errors=True)
    incoming.mkdir(parents=True)
    unpack({str(PurePosixPath(n).relative_to(under)): d for n, d in bundle.items()}, incoming)
    old = target.with_name(target.name + ".old")
    shutil.rmtree(old, ignore_errors=True)
    if target.exists():
        target.rename(old)
    incoming.rename(target)
    shutil.rmtree(old, ignore_errors=True)
