"""What ``srmr view`` and ``srmr record`` watch: the run a results directory names (its config.json)
and the credential to join it with (its observer.key, or a hand-started run's ``--secret-file``)."""

from __future__ import annotations

import argparse
import json
from dataclasses import dataclass, field
from pathlib import Path

from srmr_actors.transport.auth import OBSERVER_KEY, ObserverKey, read_observer_key, read_secret_file

from .flags import _seconds

__all__ = ["Watched", "add_watch_flags", "watched_run"]

TIMEOUT_S = 10.0
"""Seconds a watcher waits to hear from its run before it gives up."""


@dataclass(frozen=True)
class Watched:
    """A run to watch and the credential to watch it with (none: an unauthenticated or TLS run)."""

    run: str
    endpoint: str
    secret: str | None = field(default=None, repr=False)
    observer: ObserverKey | None = field(default=None, repr=False)


def watched_run(directory: str | Path | None, run: str | None = None, endpoint: str | None = None,
                secret_file: str | None = None) -> Watched:
    """The run of results ``directory`` (``run`` and ``endpoint``, if given, win), joined with
    ``secret_file``'s secret if given, else with the directory's observer key if it has one.
    ValueError in one line for a directory that names no actor run or holds a damaged credential."""
    observer = None
    if directory is not None:
        path = Path(directory)
        config = path / "config.json"
        if not config.is_file():
            raise ValueError(f"{path} holds no config.json: it is not the results directory of an srmr run")
        try:
            options = json.loads(config.read_text()).get("options") or {}
            named = options["run"], options["endpoint"]
        except (OSError, UnicodeDecodeError, ValueError, AttributeError, KeyError, TypeError):
            raise ValueError(f"{config} names no actor run (no options.run and options.endpoint): only what "
                             "srmr run or srmr world writes can be watched") from None
        if not all(isinstance(v, str) for v in named):
            raise ValueError(f"{config}: options.run and options.endpoint must be strings")
        run, endpoint = run or named[0], endpoint or named[1]
        if secret_file is None and (path / OBSERVER_KEY).exists():
            observer = read_observer_key(path / OBSERVER_KEY)
    if run is None or endpoint is None:
        raise ValueError("say which run: its results directory, or --run-id (and --endpoint)")
    secret = read_secret_file(secret_file) if secret_file is not None else None
    return Watched(run, endpoint, secret, observer)


def add_watch_flags(parser: argparse.ArgumentParser, default: float | None = TIMEOUT_S,
                    default_text: str = f"{TIMEOUT_S:g}") -> None:
    """``--secret-file`` and ``--timeout``, as both watchers take them."""
    parser.add_argument("--secret-file", metavar="FILE",
                        help=f"a hand-started run's secret (srmr world --secret-file) (default: the results "
                             f"directory's {OBSERVER_KEY}, which srmr run writes)")
    parser.add_argument("--timeout", type=_seconds, default=default, metavar="S",
                        help="seconds to wait to hear from the run (its world's token or any message) before "
                             f"giving up in one line (default: {default_text})")
