"""Zenoh key expressions of one run, all under ``srmr/<run>/`` (docs/DESIGN.md §5).

Builders refuse bad run ids and module ids, and :func:`parse` is their exact inverse, so a key seen
on the wire maps back to one (run, kind, module) triple or is refused as foreign.
"""

from __future__ import annotations

import re
from typing import Literal, get_args

__all__ = [
    "MODULE_KINDS",
    "Kind",
    "ModuleKind",
    "act",
    "acts",
    "agree",
    "alive_module",
    "alive_modules",
    "alive_world",
    "all_keys",
    "any_world",
    "check_module_id",
    "check_run",
    "module_wildcard",
    "obs",
    "parse",
    "reward",
    "stats",
    "world_config",
    "world_configs",
    "view_frames",
    "world_ctl",
    "world_turns",
]

ModuleKind = Literal["obs", "act", "acts", "reward", "agree", "stats"]
MODULE_KINDS: tuple[ModuleKind, ...] = get_args(ModuleKind)
"""Kinds published per module, under ``srmr/<run>/m/<id>/<kind>``."""

Kind = Literal[ModuleKind, "ctl", "turns", "alive"]
"""What a key carries; ``alive`` keys are liveliness tokens (module id None for the world's)."""

_MODULE_KIND: dict[str, ModuleKind] = {kind: kind for kind in MODULE_KINDS}

_RUN_ID = re.compile(r"[A-Za-z0-9_-]{1,64}")
_MODULE_ID = re.compile(r"0|[1-9][0-9]*")  # canonical decimal, so that key <-> id is one to one
_ROOT = "srmr"


def check_run(run: str) -> str:
    """Return ``run`` if it is a valid run id; run ids become key chunks, so no '/', '*' or '$'."""
    if not isinstance(run, str) or not _RUN_ID.fullmatch(run):
        raise ValueError(f"run id {run!r} is invalid; use 1 to 64 characters from [A-Za-z0-9_-]")
    return run


def check_module_id(mid: int) -> int:
    """Return ``mid`` if it is a module id: a non-negative int (bools refused)."""
    if isinstance(mid, bool) or not isinstance(mid, int) or mid < 0:
        raise ValueError(f"module id {mid!r} is invalid; use an int >= 0")
    return mid


def _module_key(run: str, mid: int, kind: ModuleKind) -> str:
    return f"{_ROOT}/{check_run(run)}/m/{check_module_id(mid)}/{kind}"


def world_ctl(run: str) -> str:
    """Episode start/end/stop and barriers, published by the world service."""
    return f"{_ROOT}/{check_run(run)}/world/ctl"


def world_turns(run: str) -> str:
    """A batch of turns (snapshot and free activation): every asked module's observation, legal mask
    and turn in one message that each module process reads, instead of one ``obs`` per module."""
    return f"{_ROOT}/{check_run(run)}/world/turns"


def obs(run: str, mid: int) -> str:
    """Observation, legal mask and turn for module ``mid``, published by the world."""
    return _module_key(run, mid, "obs")


def act(run: str, mid: int) -> str:
    """Module ``mid``'s chosen action."""
    return _module_key(run, mid, "act")


def acts(run: str, mid: int) -> str:
    """A module process's answers to one batch of turns, under its first module's id ``mid``."""
    return _module_key(run, mid, "acts")


def reward(run: str, mid: int) -> str:
    """Module ``mid``'s local reward and neighbour ids, published by the world."""
    return _module_key(run, mid, "reward")


def agree(run: str, mid: int) -> str:
    """Module ``mid``'s agreement values, subscribed by its neighbours."""
    return _module_key(run, mid, "agree")


def stats(run: str, mid: int) -> str:
    """Module ``mid``'s per-episode statistics."""
    return _module_key(run, mid, "stats")


def module_wildcard(run: str, kind: ModuleKind) -> str:
    """One ``kind`` of every module: what the world subscribes to for actions or stats."""
    if kind not in MODULE_KINDS:
        raise ValueError(f"kind {kind!r} is not a module kind; use one of {MODULE_KINDS}")
    return f"{_ROOT}/{check_run(run)}/m/*/{kind}"


def alive_module(run: str, mid: int) -> str:
    """Liveliness token of module ``mid``."""
    return f"{_ROOT}/{check_run(run)}/alive/m/{check_module_id(mid)}"


def alive_modules(run: str) -> str:
    """Every module's liveliness token: what the world watches to notice a dead module."""
    return f"{_ROOT}/{check_run(run)}/alive/m/*"


def alive_world(run: str) -> str:
    """Liveliness token of the world service."""
    return f"{_ROOT}/{check_run(run)}/alive/world"


def world_config(run: str, digest: str) -> str:
    """Liveliness token the world holds beside its own: the digest of the config it computes."""
    if not isinstance(digest, str) or not re.fullmatch(r"[0-9a-f]{1,64}", digest):
        raise ValueError(f"config digest {digest!r} is invalid; use hex digits")
    return f"{_ROOT}/{check_run(run)}/alive/config/{digest}"


def world_configs(run: str) -> str:
    """Every config-digest token of run ``run``."""
    return f"{_ROOT}/{check_run(run)}/alive/config/*"


def any_world() -> str:
    """The world token of every run: to tell a module which runs it could have meant."""
    return f"{_ROOT}/*/alive/world"


def all_keys(run: str) -> str:
    """Everything of one run: what the trace recorder subscribes to."""
    return f"{_ROOT}/{check_run(run)}/**"


def view_frames(run: str) -> str:
    """Lattice frames for live viewers, published by the world only while one subscribes. The
    verbatim chunk ``@view`` is matched by no wildcard, so the recorder's ``srmr/<run>/**`` does not
    subscribe to it (and so does not make the world publish frames for every traced run)."""
    return f"{_ROOT}/{check_run(run)}/@view/frame"


def parse(key: str) -> tuple[str, Kind, int | None]:
    """Split a concrete key into (run, kind, module id or None); ValueError for any foreign key."""
    parts = key.split("/") if isinstance(key, str) else []
    if len(parts) < 3 or parts[0] != _ROOT or not _RUN_ID.fullmatch(parts[1]):
        raise ValueError(f"key {key!r} is not under 'srmr/<run>/' with a valid run id")
    run, rest = parts[1], parts[2:]
    if rest == ["world", "ctl"]:
        return run, "ctl", None
    if rest == ["world", "turns"]:
        return run, "turns", None
    if rest == ["alive", "world"]:
        return run, "alive", None
    if len(rest) == 3 and rest[:2] == ["alive", "m"] and _MODULE_ID.fullmatch(rest[2]):
        return run, "alive", int(rest[2])
    if len(rest) == 3 and rest[0] == "m" and _MODULE_ID.fullmatch(rest[1]) and rest[2] in _MODULE_KIND:
        return run, _MODULE_KIND[rest[2]], int(rest[1])
    raise ValueError(
        f"key {key!r} is not a srmr key; expected world/ctl, world/turns, alive/world, alive/m/<id> "
        f"or m/<id>/<kind> with kind in {MODULE_KINDS} after 'srmr/<run>/'"
    )
