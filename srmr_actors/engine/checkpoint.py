"""Checkpoints of the in-process engine: everything a trial needs to go on exactly where it was.

θ, the episode counter, the per-episode records so far and the state of every random stream (the
world's and each module's), in one ``.npz`` written atomically. Each stream is drawn in a fixed
order whatever the block size, so a trial resumed at a checkpoint draws the same numbers as one
that never stopped, and ends with the same θ bit for bit.
"""

from __future__ import annotations

import io
import json
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np

from ..config import RunConfig
from ..files import write_atomic

__all__ = ["TrainState", "save_state", "load_state", "check_same_config", "CHECKPOINT"]

CHECKPOINT = "checkpoint.npz"
"""Name of a results directory's checkpoint file."""


@dataclass
class TrainState:
    """A trial after ``done`` episodes."""

    config: RunConfig
    done: int
    theta: np.ndarray
    world_rng: dict
    module_rngs: list[dict]
    rewards: np.ndarray
    agree_error: np.ndarray
    n_modules: np.ndarray
    frozen: np.ndarray | None = None
    """Observation rows GAPS may not change (srmr learn --freeze-init), if any."""
    dirty: np.ndarray | None = None
    """Observation rows some module has changed (theta mixing runs over these)."""
    agree_rounds: np.ndarray | None = None
    """Agreement rounds run per episode so far."""
    count: np.ndarray | None = None
    """Each module's count share (``module_count`` agreed)."""
    theta_blocks: np.ndarray | None = None
    """The theta figures after each block so far (``TrainResult.theta_blocks``)."""


def save_state(path: str | Path, state: TrainState) -> None:
    buf = io.BytesIO()
    np.savez(buf, config=np.array(state.config.to_json()), done=np.array(state.done), theta=state.theta,
             rngs=np.array(json.dumps({"world": state.world_rng, "modules": state.module_rngs})),
             rewards=state.rewards[:state.done], agree_error=state.agree_error[:state.done],
             n_modules=state.n_modules[:state.done],
             **({} if state.frozen is None else {"frozen": np.asarray(state.frozen, np.bool_)}),
             **({} if state.dirty is None else {"dirty": np.asarray(state.dirty, np.bool_)}),
             **({} if state.agree_rounds is None else {"agree_rounds": state.agree_rounds[:state.done]}),
             **({} if state.count is None else {"count": state.count}),
             **({} if state.theta_blocks is None else {"theta_blocks": state.theta_blocks}))
    write_atomic(path, buf.getvalue())


def load_state(path: str | Path) -> TrainState:
    """The checkpoint in ``path``; ValueError with one line if it is missing or damaged."""
    try:
        with np.load(path, allow_pickle=False) as data:
            cfg = RunConfig.from_dict(json.loads(str(data["config"])))
            rngs = json.loads(str(data["rngs"]))
            done = int(data["done"])
            state = TrainState(cfg, done, np.array(data["theta"]), rngs["world"], rngs["modules"],
                               np.array(data["rewards"]), np.array(data["agree_error"]), np.array(data["n_modules"]),
                               np.array(data["frozen"]) if "frozen" in data else None,
                               np.array(data["dirty"]) if "dirty" in data else None,
                               np.array(data["agree_rounds"]) if "agree_rounds" in data else None,
                               np.array(data["count"]) if "count" in data else None,
                               np.array(data["theta_blocks"]) if "theta_blocks" in data else None)
    except FileNotFoundError:
        raise ValueError(f"{path}: no checkpoint to resume from") from None
    except Exception as exc:  # a damaged archive in any of numpy's ways
        raise ValueError(f"{path}: not a readable checkpoint ({type(exc).__name__}: {exc})") from None
    if not 0 < done <= cfg.episodes or len(state.rewards) != done or not np.isfinite(state.theta).all() or \
            (cfg.module_count == "agreed") != (state.count is not None):
        raise ValueError(f"{path}: an inconsistent checkpoint (episode {done} of {cfg.episodes})")
    return state


def check_same_config(checkpointed: RunConfig, configured: RunConfig, out: str | Path) -> None:
    """Refuse (ValueError, one line naming the fields that differ) to resume ``out`` when its config.json
    no longer holds the config its checkpoints were made with: the resumed run would compute the one
    and be labelled the other. Both engines' resumes ask this."""
    changed = [f.name for f in fields(RunConfig) if getattr(checkpointed, f.name) != getattr(configured, f.name)]
    if changed:
        what = ", ".join(f"{name} {getattr(configured, name)!r} in config.json but {getattr(checkpointed, name)!r} "
                         "in the checkpoints" for name in changed)
        raise ValueError(f"resume: {out}/config.json no longer matches its checkpoints ({what}); restore "
                         "config.json, or start a new run")
