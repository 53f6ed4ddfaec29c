"""Files that must never be seen half-written: results, checkpoints, policies (docs/DESIGN.md §9)."""

from __future__ import annotations

import contextlib
import csv
import fcntl
import io
import json
import os
import shutil
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path

import numpy as np

__all__ = ["write_atomic", "write_json", "write_csv", "append_csv", "read_csv_rows", "check_writable",
           "holding", "module_part"]

MIN_FREE_BYTES = 64 << 20
"""Free space a results directory needs before a run starts (policies and checkpoints are a few MiB)."""


def module_part(ids: Sequence[int]) -> str:
    """The name a module process's files go by (its .error, .log, parts and checkpoints): its first id."""
    return f"modules-{ids[0]:05d}"


def check_writable(out: str | Path, min_free: int = MIN_FREE_BYTES) -> Path:
    """Create ``out`` if needed and prove a file can be written there, before any work starts;
    ValueError with one line (a file in the way, no permission, a full disk) otherwise."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"results directory {out} is an existing file; choose another --out")
    try:
        out.mkdir(parents=True, exist_ok=True)
        write_atomic(out / ".srmr-write-test", b"ok").unlink()
        free = shutil.disk_usage(out).free
    except OSError as exc:
        raise ValueError(f"results directory {out} is not writable: {exc.strerror}") from None
    if free < min_free:
        raise ValueError(f"results directory {out}: only {free >> 20} MiB free, need {min_free >> 20} MiB")
    return out


@contextlib.contextmanager
def holding(out: str | Path) -> Iterator[Path]:
    """Hold results directory ``out`` (made if missing) for one command: a second process that
    would write there at the same time — the same experiment started twice, a run resumed while it
    still runs, ``--force`` over a running run — is refused with ValueError instead of mixing its
    files with ours. An advisory lock on the directory itself (flock): no file to leave behind,
    and the kernel drops it when the process ends, however it ends."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        yield out  # not a directory: the command's own checks say so
        return
    out.mkdir(parents=True, exist_ok=True)
    fd = os.open(out, os.O_RDONLY | os.O_DIRECTORY)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise ValueError(f"{out}/ is being written by another srmr process; wait for it to end, "
                             "or choose another --out") from None
        yield out
    finally:
        os.close(fd)  # releases the lock


def write_atomic(path: str | Path, data: bytes | str) -> Path:
    """Write beside the target and rename: readers never see half a file, a crash leaves the old one."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        tmp.write_bytes(data.encode() if isinstance(data, str) else data)
        os.replace(tmp, path)
    except OSError as exc:  # a full disk: no .tmp survives, and the error names the file, not the .tmp
        tmp.unlink(missing_ok=True)
        raise OSError(exc.errno, exc.strerror, str(path)) from None
    except BaseException:  # an interrupt: no .tmp survives
        tmp.unlink(missing_ok=True)
        raise
    return path


def drop_partial_writes(directory: str | Path, pid: int) -> None:
    """Remove what write_atomic in process ``pid`` left when that process was killed mid-write
    (SIGKILL runs no cleanup): the files it was replacing are whole, the .tmp beside them is junk."""
    for tmp in Path(directory).rglob(f".*.{pid}.tmp"):
        tmp.unlink(missing_ok=True)


def write_json(path: str | Path, obj: object) -> Path:
    return write_atomic(path, json.dumps(obj, indent=2, sort_keys=True) + "\n")


def _csv_text(columns: Mapping[str, Sequence | np.ndarray], header: bool = True) -> str:
    names = list(columns)
    lengths = {len(v) for v in columns.values()}
    if len(lengths) != 1:
        raise ValueError(f"csv columns differ in length: { {k: len(v) for k, v in columns.items()} }")
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    if header:
        w.writerow(names)
    for row in zip(*(columns[k] for k in names)):
        w.writerow([f"{v:.6g}" if isinstance(v, (float, np.floating)) else v for v in row])
    return buf.getvalue()


def write_csv(path: str | Path, columns: Mapping[str, Sequence | np.ndarray]) -> Path:
    """One row per index of equally long columns."""
    return write_atomic(path, _csv_text(columns))


def append_csv(path: str | Path, columns: Mapping[str, Sequence | np.ndarray], *, fresh: bool) -> Path:
    """Add the rows of ``columns`` to the CSV at ``path`` (``fresh``: start it, with the header,
    atomically), so a frequent checkpoint costs its new rows, not the whole history; flushed to disk.
    A crash mid-append can leave a partial last line, which ``read_csv_rows`` drops."""
    if fresh:
        return write_csv(path, columns)
    rows = memoryview(_csv_text(columns, header=False).encode())
    fd = os.open(path, os.O_WRONLY | os.O_APPEND)
    try:
        end = os.lseek(fd, 0, os.SEEK_END)
        try:
            while rows:
                rows = rows[os.write(fd, rows):]
            os.fsync(fd)
        except OSError as exc:  # a full disk: take back the rows half written, so the next append starts a line
            os.ftruncate(fd, end)
            raise OSError(exc.errno, exc.strerror, str(path)) from None
    finally:
        os.close(fd)
    return Path(path)


def read_csv_rows(path: str | Path, limit: int | None = None) -> list[dict[str, str]]:
    """The complete rows of a CSV (a partial last line left by a crash is dropped), at most ``limit``;
    ValueError naming the file if it is no text CSV."""
    try:
        text = Path(path).read_text()
        if not text.endswith("\n"):
            text = text[:text.rfind("\n") + 1]
        rows = list(csv.DictReader(io.StringIO(text)))
    except (UnicodeDecodeError, csv.Error) as exc:
        raise ValueError(f"{path} is damaged ({type(exc).__name__}: {exc})") from None
    return rows if limit is None else rows[:limit]
