"""Submitting trials to a Dask distributed scheduler and collecting what they send back."""

from __future__ import annotations

import contextlib
import logging
import queue
import socket
import time
import uuid
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from ..provenance import code_version
from .bundle import Bundle, pack, replace_dir

__all__ = ["Task", "check_cluster", "cluster_map"]

NEEDS = "--cluster needs Dask distributed: pip install -e '.[cluster]'"
CONNECT_S = 10.0
"""How long to try to reach the scheduler before saying it cannot be reached."""
WORKERS_S = 60.0
"""How long to wait for a first worker before saying the cluster has none."""


@dataclass(frozen=True)
class Task:
    """One trial: ``fn(*args, progress)`` run on a worker in a directory of its own.

    ``files`` are written there first (a trial cut short: its run directory, relative to ``home``);
    while it runs, the files under ``watch`` come back to ``home`` as they change (checkpoints)."""

    fn: Callable
    args: tuple
    home: Path | None = None
    watch: str | None = None
    files: Bundle = field(default_factory=dict)

    @classmethod
    def resumable(cls, fn: Callable, args: tuple, home: Path, watch: str) -> Task:
        """A task that starts from what ``home / watch`` holds now, and keeps it current."""
        return cls(fn, args, home, watch, pack(home, watch))


def check_cluster(address: str) -> None:
    """Refuse, before anything is written, an address that names no scheduler, a machine without Dask, a
    cluster without workers, or workers that run other code than this command."""
    _check_address(address)
    with _quiet():
        client = _connect(address)
        try:
            _check_workers(client, address)
        finally:
            client.close(timeout=10)


def _check_address(address: str) -> None:
    """An address of a known scheme and with a port, where something listens; Dask installed."""
    scheme, _, rest = address.partition("://")
    if not rest or scheme not in ("tcp", "tls", "inproc", "ucx", "ws", "wss"):
        raise ValueError(f"--cluster {address!r}: give the Dask scheduler's address, e.g. tcp://scheduler:8786")
    try:
        import distributed  # noqa: F401
    except ImportError:
        raise ValueError(NEEDS) from None
    if scheme in ("tcp", "tls"):
        host, _, port = rest.rpartition(":")
        try:
            socket.create_connection((host.strip("[]"), int(port)), timeout=CONNECT_S).close()
        except ValueError:
            raise ValueError(f"--cluster {address!r}: the address needs a port, "
                             f"e.g. {scheme}://{rest}:8786") from None
        except OSError as exc:
            raise ValueError(f"--cluster {address}: nothing answers there ({exc.strerror or exc})") from None


@contextlib.contextmanager
def _quiet() -> Iterator[None]:
    """Dask's own logged errors held back: they reach the user as our one line, not as its tracebacks."""
    import distributed  # noqa: F401  (its logging is set up on import)

    handlers = logging.getLogger("distributed").handlers
    levels = [h.level for h in handlers]
    for h in handlers:
        h.setLevel(logging.CRITICAL + 1)
    try:
        yield
    finally:
        for h, level in zip(handlers, levels):
            h.setLevel(level)


def _connect(address: str):
    from distributed import Client

    try:
        return Client(address, timeout=CONNECT_S, set_as_default=False)
    except (OSError, TimeoutError) as exc:
        raise ValueError(f"--cluster {address}: no Dask scheduler answered within {CONNECT_S:.0f} s "
                         f"({type(exc).__name__})") from None
    except ValueError as exc:  # an address of an unknown scheme
        raise ValueError(f"--cluster {address}: {exc}") from None


def _check_workers(client, address: str) -> None:
    """A worker must be there, and every worker must run this code: a trial's record names its code."""
    try:
        client.wait_for_workers(1, timeout=WORKERS_S)
    except TimeoutError:
        raise ValueError(f"--cluster {address}: the scheduler has no worker after "
                         f"{WORKERS_S:.0f} s") from None
    ours = code_version()
    other = {w: v for w, v in client.run(code_version).items() if v != ours}
    if other:
        worker, version = next(iter(other.items()))
        raise ValueError(f"--cluster {address}: worker {worker} runs {version}, this command {ours}; "
                         f"install the same code on every worker")


def cluster_map(address: str, tasks: Sequence[Task], *, progress: Callable[[int], None],
                on_result: Callable[[int, object, Bundle], None]) -> None:
    """Run every task on the cluster at ``address``; ``progress`` and ``on_result(index, value, files)``
    are called in this thread as counts and results arrive.

    A task whose worker is lost is run again by the scheduler, from the newest checkpoint shipped.
    A task's error stops the others and reaches the caller as RuntimeError (one line); so does
    Ctrl-C, as KeyboardInterrupt. Either way the trials still under way are cancelled, and their
    checkpoints so far are in their ``home``."""
    if not tasks:
        return
    _check_address(address)
    with _quiet():
        client = _connect(address)
        try:
            _run_all(client, address, tasks, progress, on_result)
        finally:
            client.close(timeout=10)


def _run_all(client, address: str, tasks: Sequence[Task], progress: Callable[[int], None],
             on_result: Callable[[int, object, Bundle], None]) -> None:
    from distributed import Variable

    topic = f"srmr-{uuid.uuid4().hex[:12]}"
    events: queue.SimpleQueue = queue.SimpleQueue()
    futures = {}
    counted: dict[tuple[int, str], int] = {}  # episodes passed on, per trial and sitting
    variables = [Variable(f"{topic}-{k}", client=client) for k in range(len(tasks))]
    try:
        _check_workers(client, address)
        client.subscribe_topic(topic, lambda event: events.put(event[1]))
        for k, task in enumerate(tasks):
            variables[k].set(task.files)
            futures[k] = client.submit(_run_task, topic, k, task.fn, task.args, task.watch,
                                       key=f"{topic}-trial-{k}", pure=False)
        while futures:
            _pass_on(events, tasks, variables, counted, progress)
            for k in [k for k, f in futures.items() if f.done()]:
                future = futures.pop(k)
                if client.status != "running" or future.status == "cancelled":
                    raise RuntimeError(f"--cluster {address}: the scheduler went away; the trials finished "
                                       f"so far are kept, and the same command goes on from them")
                if future.status != "finished":
                    raise RuntimeError(f"trial {k} on the cluster: {_one_line(future.exception())}")
                value, files, sitting, episodes = future.result()
                progress(episodes - counted.get((k, sitting), 0))  # its last counts may still be on their way
                counted[(k, sitting)] = -1
                on_result(k, value, files)
            time.sleep(0.2)
    finally:
        for f in futures.values():
            f.cancel()
        try:
            client.unsubscribe_topic(topic)
            for v in variables:
                v.delete()
        except Exception:  # the scheduler is gone: nothing left to tidy there
            pass


def _run_task(*args):
    from .task import run_task

    return run_task(*args)


def _one_line(exc: BaseException | None) -> str:
    text = str(exc) if exc is not None else "no error given"
    if type(exc).__name__ == "KilledWorker":
        text = "its worker was lost too many times in a row"
    return text.strip().splitlines()[-1] if text.strip() else type(exc).__name__


def _pass_on(events: queue.SimpleQueue, tasks: Sequence[Task], variables: list, counted: dict,
             progress: Callable[[int], None]) -> None:
    """Progress counts to ``progress`` (none of a finished trial's); a shipped checkpoint into its
    task's home."""
    while True:
        try:
            kind, k, value = events.get_nowait()
        except queue.Empty:
            return
        if kind == "progress":
            sitting, episodes = value
            seen = counted.get((k, sitting), 0)
            if seen >= 0 and episodes > seen:
                progress(episodes - seen)
                counted[(k, sitting)] = episodes
        elif kind == "checkpoint" and tasks[k].home is not None:
            replace_dir(variables[k].get(timeout=30), tasks[k].home, tasks[k].watch)
