"""The physics of the lattice robot: pure and deterministic, no I/O, no clocks (docs/DESIGN.md §2)."""

from .actions import ACTIONS, N_ACTIONS, NOP
from .episode import global_reward, is_stuck, local_rewards, rollout, turn_order
from .gait import reference_action
from .lattice import Lattice
from .shapes import Shape, rectangle, shape_from_ascii, shape_from_spec

__all__ = [
    "ACTIONS", "N_ACTIONS", "NOP", "Lattice", "Shape", "rectangle", "shape_from_ascii", "shape_from_spec",
    "global_reward", "local_rewards", "is_stuck", "rollout", "turn_order", "reference_action", "aec_env",
    "parallel_env",
]


def aec_env(shape: str = "5x3", steps: int = 50, prescreen: bool = True, support: str = "off",
            seed: int | None = None, *, support_rule: str = "freeze", render_mode: str | None = None):
    """PettingZoo AEC environment over this world (optional extra ``pettingzoo``, imported lazily)."""
    from .aec import LatticeAECEnv

    return LatticeAECEnv(shape=shape, steps=steps, prescreen=prescreen, support=support, seed=seed,
                         support_rule=support_rule, render_mode=render_mode)


def parallel_env(shape: str = "5x3", steps: int = 50, prescreen: bool = True, support: str = "off",
                 seed: int | None = None, *, support_rule: str = "freeze", render_mode: str | None = None):
    """PettingZoo ``ParallelEnv`` over this world: every module chooses from the start-of-step lattice,
    and the moves are applied in the timestep's drawn turn order, each re-checked (the actor engine's
    ``snapshot`` activation). Made the usual way, ``aec_to_parallel(aec_env(...))``."""
    from pettingzoo.utils.conversions import aec_to_parallel

    return aec_to_parallel(aec_env(shape, steps, prescreen, support, seed, support_rule=support_rule,
                                   render_mode=render_mode))
