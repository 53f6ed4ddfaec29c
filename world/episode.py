"""Episodes under synchronous turn taking, rewards and the stuck test (docs/DESIGN.md §2)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .lattice import Lattice

__all__ = ["turn_order", "local_rewards", "global_reward", "is_stuck", "Rollout", "rollout", "STUCK_WINDOW"]

STUCK_WINDOW = 10

#: chooses module i's action from its observation and legal mask
Chooser = Callable[[int, int, np.ndarray], int]


def turn_order(u: np.ndarray) -> np.ndarray:
    """The timestep's module order from one uniform per module (stable argsort: both engines agree)."""
    return np.argsort(u, kind="mergesort")


def local_rewards(start: np.ndarray, end: np.ndarray) -> np.ndarray:
    """Each module's own eastward displacement x_i(T) - x_i(0)."""
    return (end[:, 0] - start[:, 0]).astype(np.float64)


def global_reward(start: np.ndarray, end: np.ndarray) -> float:
    """Mean local reward: the centre of mass' eastward displacement."""
    return float(local_rewards(start, end).mean())


def is_stuck(com_x: np.ndarray | list[float], window: int = STUCK_WINDOW) -> bool:
    """No eastward progress of the centre of mass over the last ``window`` timesteps."""
    com_x = np.asarray(com_x, dtype=np.float64)
    if com_x.size <= window:
        raise ValueError(f"stuck test needs at least {window} timesteps, got {com_x.size - 1}")
    return bool(com_x[-1] - com_x[-1 - window] <= 0.0)


@dataclass(frozen=True)
class Rollout:
    """What one episode did: frames[t] are positions before timestep t (frames[-1] at the end)."""

    frames: list[np.ndarray]
    moves: int

    @property
    def com_x(self) -> np.ndarray:
        return np.array([f[:, 0].mean() for f in self.frames])

    @property
    def rewards(self) -> np.ndarray:
        return local_rewards(self.frames[0], self.frames[-1])

    @property
    def reward(self) -> float:
        return global_reward(self.frames[0], self.frames[-1])

    @property
    def stuck(self) -> bool:
        return is_stuck(self.com_x)


def rollout(lattice: Lattice, choose: Chooser, steps: int, rng: np.random.Generator) -> Rollout:
    """Run ``steps`` timesteps on ``lattice`` (mutated); each timestep every module takes one turn."""
    frames = [lattice.positions.copy()]
    moves = 0
    for _ in range(steps):
        for i in turn_order(rng.random(lattice.n)):
            i = int(i)
            a = choose(i, lattice.observe(i), lattice.legal_mask(i))
            moves += lattice.step(i, a)
        frames.append(lattice.positions.copy())
    return Rollout(frames, moves)
