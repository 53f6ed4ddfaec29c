"""Checkpoints of an actor run and resuming from them (docs/DESIGN.md §5, §9).

Every ``checkpoint_every`` episodes each part saves what decides the rest of the run: the world
its random stream (turn order) and episode counter (its per-episode records are metrics.csv, which
it appends to just before); each module process,
once all of its modules have finished the episode, every module's θ, random stream and decision
count and the process's shim stream. Agreement starts afresh each episode, so nothing of it is
carried. A part keeps its last two checkpoints (``.../<part>-E.*``), so a run killed while some
parts wrote episode E and others had not still has an episode that every part saved.

A resumed run starts new processes (a fresh run id and port) from the newest episode every part
saved; for sequential activation with synchronous agreement it ends with the θ of a run that
was never interrupted, bit for bit.
"""

from __future__ import annotations

import hashlib
import io
import json
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from world.actions import N_ACTIONS

from ..config import RunConfig
from ..engine.checkpoint import check_same_config
from ..files import module_part, write_atomic
from .metrics import read_records

__all__ = ["ResumePoint", "resume_point", "save_world_checkpoint", "save_modules_checkpoint", "restore_world",
           "restore_modules", "read_world_checkpoint", "read_modules_checkpoint", "KEEP"]

KEEP = 2
"""Checkpoints each part keeps."""

_DIR = "checkpoints"
_NAME = re.compile(r"(world|modules-\d+)-(\d{8})\.(?:json|npz)")
"""A checkpoint's file name: its part and episode."""


def _keep_last(directory: Path, stem: str) -> None:
    """Drop this part's older checkpoints, but never the one at the newest episode every part saved:
    a part that stopped (a full disk, a dead process) must not see the others rotate that away."""
    shared = _shared_episodes(directory)
    files = sorted(directory.glob(f"{stem}-*"))
    for old in files[:-KEEP]:
        if not shared or _episode_of(old) != shared[-1]:
            old.unlink(missing_ok=True)


def _episode_of(path: Path) -> int | None:
    m = _NAME.fullmatch(path.name)
    return int(m.group(2)) if m else None


def _shared_episodes(directory: Path) -> list[int]:
    """The episodes, oldest first, at which every part in ``directory`` has a checkpoint."""
    by_part: dict[str, set[int]] = {}
    for path in directory.glob("*-*"):
        if m := _NAME.fullmatch(path.name):
            by_part.setdefault(m.group(1), set()).add(int(m.group(2)))
    return sorted(set.intersection(*by_part.values())) if "world" in by_part and len(by_part) > 1 else []


def _digest(state: dict) -> str:
    return hashlib.sha256(json.dumps(state, sort_keys=True).encode()).hexdigest()


def save_world_checkpoint(out: Path, world) -> None:
    """The world after ``world.ep`` episodes: its stream, counter and config, with a checksum of them
    (a flipped digit would still be valid JSON)."""
    directory = out / _DIR
    state = {"episode": world.ep, "rng": world.rng.bit_generator.state, "config": world.cfg.to_dict()}
    write_atomic(directory / f"world-{world.ep:08d}.json", json.dumps({**state, "sha256": _digest(state)}))
    _keep_last(directory, "world")


def save_modules_checkpoint(out: Path, host, episode: int) -> None:
    """A module process's modules after ``episode`` episodes (all of them have finished it)."""
    ids = sorted(host.actors)
    buf = io.BytesIO()
    np.savez(buf, ids=np.array(ids), theta=np.array([host.actors[i].core.learner.theta for i in ids]),
             decisions=np.array([host.actors[i].core.learner.decisions for i in ids]),
             **({} if host.cfg.module_count != "agreed" else
                {"count_share": np.array([host.actors[i].core.count_share for i in ids])}),
             rngs=np.array(json.dumps({"modules": [host.actors[i].core.learner.rng.bit_generator.state for i in ids],
                                       "shim": None if host.shim is None else host.shim_rng.bit_generator.state})),
             config=np.array(host.cfg.to_json()))
    directory = out / _DIR
    stem = module_part(ids)
    write_atomic(directory / f"{stem}-{episode:08d}.npz", buf.getvalue())
    _keep_last(directory, stem)


@dataclass(frozen=True)
class WorldState:
    """What a world checkpoint holds."""

    episode: int
    rng: dict
    config: RunConfig | None
    """None in a checkpoint written before checkpoints carried their config."""


@dataclass(frozen=True)
class ModulesState:
    """What a module process's checkpoint holds, row k for module ``ids[k]``."""

    ids: list[int]
    theta: np.ndarray
    decisions: list[int]
    rngs: list[dict]
    shim: dict | None
    config: RunConfig | None
    count_share: np.ndarray | None = None
    """Each module's count share (``module_count`` agreed)."""


def _valid_stream(state: object) -> dict:
    """A random stream's state as numpy's PCG64 takes it (which checks it)."""
    np.random.PCG64().state = state
    return state


def read_world_checkpoint(path: Path, episode: int) -> WorldState:
    """The world checkpoint at ``path`` for ``episode``; ValueError "PATH is damaged (why)" otherwise."""
    try:
        state = json.loads(path.read_bytes())
        if not isinstance(state, dict):
            raise ValueError("not a JSON object")
        checksum = state.pop("sha256", None)
        if checksum is not None and checksum != _digest(state):
            raise ValueError("its checksum does not match its content")
        if state["episode"] != episode:
            raise ValueError(f"it holds episode {state['episode']!r}")
        config = RunConfig.from_dict(state["config"]) if "config" in state else None
        return WorldState(episode, _valid_stream(state["rng"]), config)
    except Exception as exc:  # noqa: BLE001 - damaged bytes fail in many ways (JSON, keys, types, numpy)
        raise ValueError(f"{path} is damaged ({_why(exc)})") from None


def read_modules_checkpoint(path: Path, ids: list[int], n_obs: int) -> ModulesState:
    """The checkpoint at ``path`` of the module process hosting ``ids`` (each θ of ``n_obs`` rows);
    ValueError "PATH is damaged (why)" otherwise. Every array is read, so the zip's CRCs are checked."""
    try:
        with np.load(path, allow_pickle=False) as data:
            saved = [int(i) for i in data["ids"]]
            theta = np.array(data["theta"], dtype=np.float64)
            decisions = [int(d) for d in data["decisions"]]
            rngs = json.loads(str(data["rngs"]))
            config = RunConfig.from_dict(json.loads(str(data["config"]))) if "config" in data else None
            share = np.array(data["count_share"], dtype=np.float64) if "count_share" in data else None
        if saved != ids:
            raise ValueError(f"it holds modules {saved}, this process hosts {ids}")
        if theta.shape != (len(ids), n_obs, N_ACTIONS) or len(decisions) != len(ids) or \
                len(rngs["modules"]) != len(ids):
            raise ValueError(f"θ of shape {theta.shape} for {len(ids)} modules")
        if not np.isfinite(theta).all():
            raise ValueError("θ holds NaN or infinite values")
        if share is not None and (share.shape != (len(ids),) or not ((share >= 0) & (share <= 1)).all()):
            raise ValueError(f"count shares {share.tolist()[:4]} are not {len(ids)} numbers in [0, 1]")
        streams = [_valid_stream(s) for s in rngs["modules"]]
        shim = None if rngs["shim"] is None else _valid_stream(rngs["shim"])
        return ModulesState(saved, theta, decisions, streams, shim, config, share)
    except Exception as exc:  # noqa: BLE001 - a damaged archive fails in any of numpy's and zipfile's ways
        raise ValueError(f"{path} is damaged ({_why(exc)})") from None


def _why(exc: BaseException) -> str:
    text = str(exc).replace("\n", " ")
    return f"{type(exc).__name__}: {text}" if not isinstance(exc, ValueError) or not text else text


@dataclass(frozen=True)
class ResumePoint:
    """The newest episode every part saved intact, and where each part's state is."""

    episode: int
    world: Path
    modules: dict[int, Path]
    """First module id of a process -> its checkpoint file."""
    note: str = ""
    """Why a newer episode every part saved was passed over (damaged files); empty when none was."""
    unchecked: bool = False
    """The checkpoints carry no config (written before they did), so config.json could not be checked."""


def resume_point(out: Path, blocks: list[list[int]], cfg: RunConfig) -> ResumePoint:
    """Where the run in ``out`` (of config ``cfg``, its config.json's) can go on: the newest episode at
    which every part's checkpoint is intact and metrics.csv holds every episode. ValueError with one
    line if there is none, or if the checkpoints were made with another config than ``cfg``."""
    directory = out / _DIR
    episodes = {ep: directory / f"world-{ep:08d}.json" for ep in
                (_episode_of(p) for p in directory.glob("world-*.json")) if ep is not None}
    metrics = out / "metrics.csv"
    try:
        rows = len(read_records(metrics, None, cfg.steps * cfg.n_modules)) if metrics.exists() else 0
    except ValueError as exc:
        raise ValueError(f"resume: {exc}") from None
    passed: list[str] = []
    """Why each newer episode every part saved cannot be resumed from."""
    for ep in sorted(episodes, reverse=True):
        parts = {ids[0]: directory / f"{module_part(ids)}-{ep:08d}.npz" for ids in blocks}
        if not all(p.exists() for p in parts.values()):
            continue  # a part stopped before it saved this episode: not damage
        try:
            if rows < ep:
                raise ValueError(f"{metrics} holds {rows} episodes, fewer than the checkpoints' {ep}")
            configs = [read_world_checkpoint(episodes[ep], ep).config,
                       *(read_modules_checkpoint(p, ids, cfg.n_obs).config for p, ids in zip(parts.values(), blocks))]
        except ValueError as exc:
            passed.append(f"episode {ep}: {exc}")
            continue
        for saved in configs:
            if saved is not None:
                check_same_config(saved, cfg, out)
        note = f"resuming from episode {ep}, not {'; '.join(passed)}" if passed else ""
        return ResumePoint(ep, episodes[ep], parts, note, unchecked=None in configs)
    if passed:
        raise ValueError(f"resume: no checkpoint that every part saved can be used ({'; '.join(passed)})")
    raise ValueError(f"{out}: no checkpoint that the world and every module process saved "
                     f"(found world checkpoints {sorted(episodes) or 'none'}); nothing to resume")


def restore_world(world, point: ResumePoint) -> None:
    """Put a fresh WorldService where the checkpointed one was; its records are metrics.csv's first
    rows (written before the checkpoint), so the checkpoint itself stays small."""
    state = read_world_checkpoint(point.world, point.episode)
    world.ep = state.episode
    world.rng.bit_generator.state = state.rng
    records = read_records(point.world.parent.parent / "metrics.csv", world.ep, world.cfg.steps * world.n)
    if len(records) != world.ep:
        raise ValueError(f"metrics.csv holds {len(records)} episodes, the checkpoint {world.ep}")
    world.records = records  # message counts start afresh: the module processes are new


def restore_modules(host, path: Path, episode: int) -> None:
    """Put a fresh ModuleHost's modules where the checkpointed ones were."""
    from ..learning.gaps import exp_table

    state = read_modules_checkpoint(path, sorted(host.actors), host.cfg.n_obs)
    for k, mid in enumerate(state.ids):
        actor = host.actors[mid]
        lr = actor.core.learner
        lr.theta[:] = state.theta[k]
        lr.expt[:] = exp_table(lr.theta)
        lr.rng.bit_generator.state = state.rngs[k]
        lr.decisions = state.decisions[k]
        if actor.core.count_share is not None:
            if state.count_share is None:
                raise ValueError(f"{path} holds no count shares, which this run (module count agreed) needs")
            actor.core.count_share = float(state.count_share[k])
        actor.core.episode = episode
    if host.shim is not None and state.shim is not None:
        host.shim_rng.bit_generator.state = state.shim
