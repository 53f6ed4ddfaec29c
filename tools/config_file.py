"""``--config FILE`` (docs/DESIGN.md §7): a TOML file, or a previous run's ``config.json``, sets the
same settings as the flags; flags given beside it win.

A TOML file holds flag names as keys (``episodes = 500``, ``support-rule = "no-overhang"``; dashes
or underscores), at the top level or in ``[config]`` / ``[options]`` tables laid out like
config.json. A config.json gives its ``config`` (the RunConfig, complete) and ``options`` (the
ActorOptions) entries; its run id and endpoint are left out, since they name that run, not how it
was configured (a new run takes a fresh one). Anything the command does not know is refused.
"""

from __future__ import annotations

import argparse
import json
import tomllib
from dataclasses import fields
from pathlib import Path
from typing import Any

from srmr_actors.config import RunConfig, complete_stored
from srmr_actors.transport.options import ActorOptions

__all__ = ["CONFIG_FIELDS", "OPTION_FIELDS", "add_out_flags", "apply_config_file", "read_config_file"]

CONFIG_FIELDS = "_config_fields"
"""Namespace attribute with the file's RunConfig fields, including those the command has no flag for."""
OPTION_FIELDS = "_option_fields"
"""Namespace attribute with the file's ActorOptions fields (only for commands that run actors)."""

_RUN_FIELDS = {f.name for f in fields(RunConfig)}
_OPTION_FIELDS = {f.name for f in fields(ActorOptions)}
_RUN_IDENTITY = ("run", "endpoint", "listen", "router")


def add_out_flags(parser: argparse.ArgumentParser) -> None:
    """Add ``--config FILE`` and ``--force`` to a command that writes a results directory."""
    parser.add_argument("--config", dest="config_file", metavar="FILE",
                        help="settings from a TOML file or a previous run's config.json; flags given beside it win")
    parser.add_argument("--force", action="store_true",
                        help="empty a results directory that holds another run instead of refusing it")


def _flat(table: dict[str, Any]) -> dict[str, Any]:
    return {key.replace("-", "_"): value for key, value in table.items()}


def read_config_file(path: str | Path) -> dict[str, Any]:
    """The settings a file gives, by flag destination (``support_rule``, not ``support-rule``)."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ValueError(f"--config {path}: cannot read it ({exc.strerror or exc})") from None
    if path.suffix == ".json":
        try:
            saved = json.loads(text)
        except json.JSONDecodeError as exc:
            raise ValueError(f"--config {path}: not JSON ({exc})") from None
        if not isinstance(saved, dict) or not isinstance(saved.get("config"), dict):
            raise ValueError(f"--config {path}: a results config.json has a 'config' entry; this file has none")
        options = {k: v for k, v in saved.get("options", {}).items() if k not in _RUN_IDENTITY}
        trials = {"trials": saved["trials"]} if isinstance(saved.get("trials"), int) else {}
        return {**options, **trials, **complete_stored(saved["config"])}
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"--config {path}: not TOML ({exc}); use a .toml file or a results config.json") from None
    settings = _flat({k: v for k, v in doc.items() if not isinstance(v, dict)})
    for table in ("config", "options"):
        settings.update(_flat(doc.get(table, {})))
    tables = sorted(k for k, v in doc.items() if isinstance(v, dict) and k not in ("config", "options"))
    if tables:
        raise ValueError(f"--config {path}: unknown tables {tables}; use top-level keys, [config] or [options]")
    return settings


def apply_config_file(parser: argparse.ArgumentParser, argv: list[str] | None,
                      args: argparse.Namespace) -> argparse.Namespace:
    """Parse ``argv`` again with the file's settings as the command's defaults, so given flags win."""
    path = getattr(args, "config_file", None)
    if not path:
        return args
    sub = next(a for a in parser._subparsers._group_actions if isinstance(a, argparse._SubParsersAction))
    command = sub.choices[args.command]
    settings = read_config_file(path)
    dests = {a.dest for a in command._actions}
    from_json = Path(path).suffix == ".json"
    unknown = sorted(k for k in settings if k not in dests and k not in _RUN_FIELDS | _OPTION_FIELDS)
    if unknown:
        raise ValueError(f"--config {path}: unknown settings {unknown}")
    runs_actors = bool(dests & (_OPTION_FIELDS - _RUN_FIELDS - {"procs", "checkpoint_every"}))  # both engines take these
    foreign = sorted(k for k in settings if k not in dests and k not in _RUN_FIELDS
                     and not (runs_actors and k in _OPTION_FIELDS))
    if foreign and not from_json:
        raise ValueError(f"--config {path}: srmr {args.command} takes no {', '.join(foreign)}")
    command.set_defaults(**{k: v for k, v in settings.items() if k in dests},
                         **{CONFIG_FIELDS: {k: v for k, v in settings.items() if k in _RUN_FIELDS},
                            OPTION_FIELDS: {k: v for k, v in settings.items() if runs_actors and k in _OPTION_FIELDS}})
    return parser.parse_args(argv)
