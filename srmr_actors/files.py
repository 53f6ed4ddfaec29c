"""Files that must never be seen half-written: results, checkpoints, policies (docs/DESIGN.md §9)."""

from __future__ import annotations

import csv
import io
import json
import os
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

__all__ = ["write_atomic", "write_json", "write_csv"]


def write_atomic(path: str | Path, data: bytes | str) -> Path:
    """Write beside the target and rename: readers never see half a file, a crash leaves the old one."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_bytes(data.encode() if isinstance(data, str) else data)
    os.replace(tmp, path)
    return path


def write_json(path: str | Path, obj: object) -> Path:
    return write_atomic(path, json.dumps(obj, indent=2, sort_keys=True) + "\n")


def write_csv(path: str | Path, columns: Mapping[str, Sequence | np.ndarray]) -> Path:
    """One row per index of equally long columns."""
    names = list(columns)
    lengths = {len(v) for v in columns.values()}
    if len(lengths) != 1:
        raise ValueError(f"csv columns differ in length: { {k: len(v) for k, v in columns.items()} }")
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(names)
    for row in zip(*(columns[k] for k in names)):
        w.writerow([f"{v:.6g}" if isinstance(v, (float, np.floating)) else v for v in row])
    return write_atomic(path, buf.getvalue())
