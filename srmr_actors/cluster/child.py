"""The process a trial runs in on a worker: ``python -m srmr_actors.cluster.child PROGRESS_FD``.

Its stdin carries the pickled call and then stays open: when it closes, the worker that started
this process has gone (or cancelled the trial), and the trial stops as Ctrl-C stops it at home,
keeping its checkpoint. The working directory is the trial's own; progress counts go to
PROGRESS_FD, one per line; the result (or the error, as one line) is pickled to RESULT."""

from __future__ import annotations

import os
import pickle
import signal
import sys
import threading

from ..parent_watch import interrupt_once_on_stop

RESULT = "result.pickle"


def _read(n: int) -> bytes:
    """Exactly ``n`` bytes of stdin, unbuffered (a buffered reader's lock would hold up the exit)."""
    data = b""
    while len(data) < n and (part := os.read(0, n - len(data))):
        data += part
    return data


def _stop_when_stdin_closes() -> None:
    while os.read(0, 1 << 16):
        pass
    os.kill(os.getpid(), signal.SIGTERM)


def main(progress_fd: int) -> int:
    interrupt_once_on_stop()
    fn, args = pickle.loads(_read(int.from_bytes(_read(8), "little")))
    threading.Thread(target=_stop_when_stdin_closes, name="srmr-worker-watch", daemon=True).start()
    counts = os.fdopen(progress_fd, "w", buffering=1)

    def progress(n: int) -> None:
        counts.write(f"{int(n)}\n")

    try:
        outcome = (True, fn(*args, progress))
    except KeyboardInterrupt:
        return 130
    except Exception as exc:  # the client raises it: one line there
        outcome = (False, f"{type(exc).__name__}: {exc}")
    with open(RESULT + ".part", "wb") as f:
        pickle.dump(outcome, f)
    os.replace(RESULT + ".part", RESULT)
    return 0


if __name__ == "__main__":
    sys.exit(main(int(sys.argv[1])))
