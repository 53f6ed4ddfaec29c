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

import io
import json
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..files import module_part, write_atomic
from .metrics import read_records

__all__ = ["ResumePoint", "resume_point", "save_world_checkpoint", "save_modules_checkpoint", "restore_world",
           "restore_modules", "KEEP"]

KEEP = 2
"""Checkpoints each part keeps."""

_DIR = "checkpoints"


def _keep_last(directory: Path, stem: str) -> None:
    files = sorted(directory.glob(f"{stem}-*"))
    for old in files[:-KEEP]:
        old.unlink(missing_ok=True)


def save_world_checkpoint(out: Path, world) -> None:
    """The world after ``world.ep`` episodes: its stream, counter and records."""
    directory = out / _DIR
    state = {"episode": world.ep, "rng": world.rng.bit_generator.state, "module_sent": world.module_sent}
    write_atomic(directory / f"world-{world.ep:08d}.json", json.dumps(state))
    _keep_last(directory, "world")


def save_modules_checkpoint(out: Path, host, episode: int) -> None:
    """A module process's modules after ``episode`` episodes (all of them have finished it)."""
    ids = sorted(host.actors)
    buf = io.BytesIO()
    np.savez(buf, ids=np.array(ids), theta=np.array([host.actors[i].core.learner.theta for i in ids]),
             decisions=np.array([host.actors[i].core.learner.decisions for i in ids]),
             rngs=np.array(json.dumps({"modules": [host.actors[i].core.learner.rng.bit_generator.state for i in ids],
                                       "shim": None if host.shim is None else host.shim_rng.bit_generator.state})))
    directory = out / _DIR
    stem = module_part(ids)
    write_atomic(directory / f"{stem}-{episode:08d}.npz", buf.getvalue())
    _keep_last(directory, stem)


@dataclass(frozen=True)
class ResumePoint:
    """The newest episode every part saved, and where each part's state is."""

    episode: int
    world: Path
    modules: dict[int, Path]
    """First module id of a process -> its checkpoint file."""


def resume_point(out: Path, blocks: list[list[int]]) -> ResumePoint:
    """Where the run in ``out`` can go on; ValueError with one line if nowhere."""
    directory = out / _DIR
    episodes = {int(m.group(1)): p for p in directory.glob("world-*.json")
                if (m := re.fullmatch(r"world-(\d+)\.json", p.name))}
    for ep in sorted(episodes, reverse=True):
        parts = {ids[0]: directory / f"{module_part(ids)}-{ep:08d}.npz" for ids in blocks}
        if all(p.exists() for p in parts.values()):
            return ResumePoint(ep, episodes[ep], parts)
    raise ValueError(f"{out}: no checkpoint that the world and every module process saved "
                     f"(found world checkpoints {sorted(episodes) or 'none'}); nothing to resume")


def restore_world(world, point: ResumePoint) -> None:
    """Put a fresh WorldService where the checkpointed one was; its records are metrics.csv's first
    rows (written before the checkpoint), so the checkpoint itself stays small."""
    state = json.loads(point.world.read_text())
    world.ep = state["episode"]
    world.rng.bit_generator.state = state["rng"]
    records = read_records(point.world.parent.parent / "metrics.csv", world.ep, world.cfg.steps * world.n)
    if len(records) != world.ep:
        raise ValueError(f"metrics.csv holds {len(records)} episodes, the checkpoint {world.ep}")
    world.records = records
    world.module_sent = {int(k): v for k, v in state["module_sent"].items()}


def restore_modules(host, path: Path, episode: int) -> None:
    """Put a fresh ModuleHost's modules where the checkpointed ones were."""
    from ..learning.gaps import exp_table

    with np.load(path, allow_pickle=False) as data:
        ids = [int(i) for i in data["ids"]]
        if sorted(host.actors) != ids:
            raise ValueError(f"{path} holds modules {ids}, this process hosts {sorted(host.actors)}")
        rngs = json.loads(str(data["rngs"]))
        for k, mid in enumerate(ids):
            actor = host.actors[mid]
            lr = actor.core.learner
            lr.theta[:] = data["theta"][k]
            lr.expt[:] = exp_table(lr.theta)
            lr.rng.bit_generator.state = rngs["modules"][k]
            lr.decisions = int(data["decisions"][k])
            actor.core.episode = episode
        if host.shim is not None and rngs["shim"] is not None:
            host.shim_rng.bit_generator.state = rngs["shim"]
