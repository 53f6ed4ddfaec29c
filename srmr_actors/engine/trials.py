"""Independent learning trials spread over the cores, with progress reported back to the parent."""

from __future__ import annotations

import multiprocessing as mp
import os
import pickle
import queue as queue_mod
import signal
import sys
from collections.abc import Callable, Sequence

import numpy as np

from ..config import RunConfig
from ..parent_watch import interrupt_once_on_stop, stop_with_parent
from .blocks import TrainResult, train

__all__ = ["run_trials", "pool_map", "spawn_map"]


def _worker(index: int, cfg: RunConfig, theta0, frozen, progress: Callable[[int], None]) -> tuple[int, TrainResult]:
    return index, train(cfg, theta0=theta0, frozen=frozen, progress=progress)


_progress_q: mp.Queue | None = None


def _start_worker(progress_q: mp.Queue) -> None:
    """Ctrl-C is the parent's to handle (it stops the pool); a worker that saw it too would die mid-write
    and print a traceback of its own."""
    global _progress_q
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    stop_with_parent()  # its trial's record is written atomically: one cut short leaves nothing behind
    _progress_q = progress_q


def _report(n: int) -> None:
    _progress_q.put(n)


def _call(worker: Callable, args: tuple):
    return worker(*args, _report)


def _drain(progress_q: mp.Queue, progress: Callable[[int], None], wait: float) -> None:
    """Pass on what the workers reported: the first count within ``wait`` seconds, the rest at once."""
    try:
        progress(progress_q.get(timeout=wait))
        while True:
            progress(progress_q.get_nowait())
    except queue_mod.Empty:
        pass


def pool_map(worker: Callable, argsets: Sequence[tuple], *, procs: int, progress: Callable[[int], None],
             on_result: Callable[[object], None]) -> None:
    """Run worker(*args, report) for each argset in ``procs`` spawned processes; what they ``report(n)``
    reaches ``progress`` and each result reaches ``on_result`` in the parent as it finishes.

    On Ctrl-C the workers are terminated and KeyboardInterrupt reaches the caller; results already
    passed to ``on_result`` are all that survive, so workers should write their own files atomically."""
    ctx = mp.get_context("spawn")
    progress_q = ctx.Queue()
    with ctx.Pool(max(1, min(procs, len(argsets))), initializer=_start_worker, initargs=(progress_q,)) as pool:
        pending = [pool.apply_async(_call, (worker, args)) for args in argsets]
        while pending:
            _drain(progress_q, progress, 0.2)
            for job in [j for j in pending if j.ready()]:
                pending.remove(job)
                on_result(job.get())
        _drain(progress_q, progress, 0.05)


def _spawned(worker: Callable, index: int, args: tuple, progress_q: mp.Queue, results_q: mp.Queue) -> None:
    interrupt_once_on_stop()
    stop_with_parent()
    try:
        results_q.put((index, True, worker(*args, progress_q.put)))
    except KeyboardInterrupt:
        sys.exit(130)
    except Exception as exc:  # the parent raises it: one line there, no traceback here
        try:
            pickle.dumps(exc)
        except Exception:
            exc = RuntimeError(f"{type(exc).__name__}: {exc}")
        results_q.put((index, False, exc))


def spawn_map(worker: Callable, argsets: Sequence[tuple], *, procs: int, progress: Callable[[int], None],
              on_result: Callable[[object], None]) -> None:
    """As :func:`pool_map`, for workers that start processes of their own (a pool's daemonic workers
    may not): one spawned process per argset, ``procs`` at a time.

    Ctrl-C reaches every process of the terminal's group, ``kill`` only this one; either way each
    running worker is interrupted once and stops as it would alone (an actor trial stops its world
    and modules and keeps its checkpoint), then KeyboardInterrupt reaches the caller. A worker's
    exception stops the others the same way and reaches the caller as itself."""
    ctx = mp.get_context("spawn")
    progress_q, results_q = ctx.Queue(), ctx.Queue()
    todo = list(enumerate(argsets))
    running: dict[int, mp.process.BaseProcess] = {}
    try:
        while todo or running:
            while todo and len(running) < procs:
                index, args = todo.pop(0)
                running[index] = ctx.Process(target=_spawned, args=(worker, index, args, progress_q, results_q),
                                             name=f"srmr-worker-{index}")
                running[index].start()
            _drain(progress_q, progress, 0.2)
            ended = [k for k, p in running.items() if not p.is_alive()]  # before the results: theirs are in
            while True:
                try:
                    index, ok, value = results_q.get_nowait()
                except queue_mod.Empty:
                    break
                running.pop(index).join()
                if not ok:
                    raise value
                on_result(value)
            for index in (k for k in ended if k in running):
                code = running.pop(index).exitcode
                raise KeyboardInterrupt if code == 130 else RuntimeError(f"worker {index} ended with exit code {code}")
        _drain(progress_q, progress, 0.0)
    except BaseException:
        for p in running.values():
            if p.is_alive():
                os.kill(p.pid, signal.SIGTERM)
        for p in running.values():
            p.join(120)
            if p.is_alive():
                p.kill()
                p.join(5)
        raise


def run_trials(
    cfgs: Sequence[RunConfig],
    *,
    procs: int,
    theta0: np.ndarray | None = None,
    frozen: np.ndarray | None = None,
    progress: Callable[[int], None] | None = None,
    on_result: Callable[[int, TrainResult], None] | None = None,
    cluster: str | None = None,
) -> list[TrainResult]:
    """Train every config (one trial each); results in input order. ``on_result`` sees each as it ends.
    With ``cluster`` (a Dask scheduler's address) each trial is one task there."""
    notify = progress or (lambda n: None)
    results: dict[int, TrainResult] = {}

    def finished(index: int, result: TrainResult) -> None:
        results[index] = result
        if on_result is not None:
            on_result(index, result)

    if cluster is not None:
        from ..cluster import Task, cluster_map

        cluster_map(cluster, [Task(_worker, (k, cfg, theta0, frozen)) for k, cfg in enumerate(cfgs)],
                    progress=notify, on_result=lambda k, res, files: finished(*res))
    elif procs <= 1 or len(cfgs) == 1:
        for k, cfg in enumerate(cfgs):
            finished(k, train(cfg, theta0=theta0, frozen=frozen, progress=notify))
    else:
        pool_map(_worker, [(k, cfg, theta0, frozen) for k, cfg in enumerate(cfgs)], procs=procs,
                 progress=notify, on_result=lambda res: finished(*res))
    return [results[k] for k in range(len(cfgs))]
