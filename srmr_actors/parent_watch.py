"""A spawned child whose parent dies stops as if told to (SIGTERM): otherwise it learns on with
nobody to collect its results, and a later sitting would write into the same directory beside it."""

from __future__ import annotations

import multiprocessing as mp
import os
import signal
import threading
from multiprocessing.connection import wait

__all__ = ["stop_with_parent", "interrupt_once_on_stop"]


def stop_with_parent() -> None:
    """Send this process SIGTERM once its multiprocessing parent has gone, however it went (even SIGKILL)."""
    parent = mp.parent_process()
    if parent is None or parent.sentinel is None:
        return

    def watch() -> None:
        wait([parent.sentinel])  # readable once the parent's end of the pipe is closed: it has exited
        os.kill(os.getpid(), signal.SIGTERM)

    threading.Thread(target=watch, name="srmr-parent-watch", daemon=True).start()


_interrupted = False


def _interrupt_once(signum: int, frame: object) -> None:
    global _interrupted
    if not _interrupted:
        _interrupted = True
        raise KeyboardInterrupt


def interrupt_once_on_stop() -> None:
    """Ctrl-C and SIGTERM raise KeyboardInterrupt in this process, once however many arrive (Ctrl-C
    reaches a child from the terminal and again from its parent), so that a trial's own clean stop
    is not cut short by the second. (A handler, not SIG_IGN: a signal already pending when the
    disposition changed would be reported as a race.)"""
    signal.signal(signal.SIGINT, _interrupt_once)
    signal.signal(signal.SIGTERM, _interrupt_once)
