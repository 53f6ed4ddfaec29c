"""Independent learning trials spread over the cores, with progress reported back to the parent."""

from __future__ import annotations

import multiprocessing as mp
import queue as queue_mod
import signal
from collections.abc import Callable, Sequence

import numpy as np

from .config import RunConfig
from .engine import TrainResult, train

__all__ = ["run_trials", "pool_map"]


def _worker(index: int, cfg: RunConfig, theta0, frozen, progress: Callable[[int], None]) -> tuple[int, TrainResult]:
    return index, train(cfg, theta0=theta0, frozen=frozen, progress=progress)


_progress_q: mp.Queue | None = None


def _start_worker(progress_q: mp.Queue) -> None:
    """Ctrl-C is the parent's to handle (it stops the pool); a worker that saw it too would die mid-write
    and print a traceback of its own."""
    global _progress_q
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _progress_q = progress_q


def _report(n: int) -> None:
    _progress_q.put(n)


def _call(worker: Callable, args: tuple):
    return worker(*args, _report)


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
            try:
                progress(progress_q.get(timeout=0.2))
            except queue_mod.Empty:
                pass
            for job in [j for j in pending if j.ready()]:
                pending.remove(job)
                on_result(job.get())
        while True:
            try:
                progress(progress_q.get(timeout=0.05))
            except queue_mod.Empty:
                break


def run_trials(
    cfgs: Sequence[RunConfig],
    *,
    procs: int,
    theta0: np.ndarray | None = None,
    frozen: np.ndarray | None = None,
    progress: Callable[[int], None] | None = None,
    on_result: Callable[[int, TrainResult], None] | None = None,
) -> list[TrainResult]:
    """Train every config (one trial each); results in input order. ``on_result`` sees each as it ends."""
    notify = progress or (lambda n: None)
    results: dict[int, TrainResult] = {}

    def finished(index: int, result: TrainResult) -> None:
        results[index] = result
        if on_result is not None:
            on_result(index, result)

    if procs <= 1 or len(cfgs) == 1:
        for k, cfg in enumerate(cfgs):
            finished(k, train(cfg, theta0=theta0, frozen=frozen, progress=notify))
    else:
        pool_map(_worker, [(k, cfg, theta0, frozen) for k, cfg in enumerate(cfgs)], procs=procs,
                 progress=notify, on_result=lambda res: finished(*res))
    return [results[k] for k in range(len(cfgs))]
