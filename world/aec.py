"""The lattice world as a PettingZoo AEC environment (docs/DESIGN.md §2, §10 ``world.aec_env``).

One agent per module, ``module_0`` … ``module_{N-1}`` (agent name suffix = module id). The agent
selection follows the world's synchronous turn taking: each timestep draws a fresh order
``turn_order(rng.random(N))`` from the environment's world stream, and every module gets exactly
one turn in it, observing the lattice as it is at its own turn. ``agents`` lists the live agents in
this timestep's turn order, so one cycle through ``agents`` is one timestep: that is what lets
PettingZoo's ``aec_to_parallel`` turn this env into ``world.parallel_env``, where every module
chooses from the start-of-step lattice and the moves are applied in the drawn order, each one
re-checked (a move made illegal by an earlier one fails), as the actor engine's ``snapshot``
activation does. After ``steps`` timesteps every
agent is truncated (the episode has a fixed length, nobody terminates); each then takes its final
``step(None)`` as PettingZoo requires, and ``agents`` empties.

Rewards: a move's reward goes to the module that made it, its eastward step ``dx``
(-1, 0 or +1; 0 for NOP and failed moves). An agent's rewards over an episode therefore sum to its
local reward ``x_i(T) - x_i(0)`` of docs/DESIGN.md §2. A reward is visible in ``_cumulative_rewards`` at
once and reaches the agent through ``last()`` at its next turn (or its final, dead turn).

Randomness: the generator is made from the constructor ``seed`` and replaced by a fresh one on
``reset(seed=s)``; ``reset()`` without a seed continues the current stream (the gymnasium
convention). The stream is consumed as ``world.rollout`` consumes it, one ``rng.random(N)`` per
timestep, so equal seeds and equal choices give the in-process engine's trajectory.

This module imports ``pettingzoo`` and ``gymnasium`` at the top; ``world`` itself imports it only
inside ``world.aec_env``, so the rest of ``world`` works without that optional extra.
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces
from pettingzoo import AECEnv

from .actions import N_ACTIONS
from .episode import turn_order
from .lattice import SUPPORT_MODES, SUPPORT_RULES, Lattice
from .observation import n_observations
from .shapes import Shape, shape_from_spec

__all__ = ["Action", "AgentID", "LatticeAECEnv", "Obs"]

AgentID = str
"""``module_<id>``."""
Obs = dict[str, Any]
"""``{"observation": np.int64 index, "action_mask": int8 array of shape (9,)}``."""
Action = int
"""An action index 0–8 in ``world.ACTIONS`` order."""

_PREFIX = "module_"


class LatticeAECEnv(AECEnv[AgentID, Obs, Action]):
    """PettingZoo ``AECEnv`` over one lattice robot under synchronous turn taking.

    ``shape``: a ``WxH`` spec, shape ASCII art, or a ``world.Shape``. ``steps``: timesteps T per
    episode. ``prescreen``: the observation's ``action_mask`` is the legal mask (else all ones;
    illegal actions fail either way, the module stays). ``support``: ``"off"``, ``"1hop"`` or
    ``"multihop"`` support signals (the observation gains the "I lack support" bit: 512 values);
    ``support_rule``: ``"freeze"`` or ``"no-overhang"``, used when support is on. ``seed``: seeds
    the turn-order stream until a ``reset(seed=...)`` replaces it. ``render_mode``: None,
    ``"ansi"`` (``render()`` returns the lattice as ASCII art), ``"human"`` (``render()`` prints that
    art: a terminal is the only display the world assumes) or ``"rgb_array"`` (an ``(H, W, 3)``
    uint8 image, 16 pixels a cell, of a view that follows the robot eastward and keeps its size).
    """

    # a plain class attribute, as AECEnv declares it (a ClassVar would clash with the base's annotation)
    metadata = {  # noqa: RUF012
        "name": "srmr_lattice_v0",
        "render_modes": ["ansi", "human", "rgb_array"],
        # one cycle through ``agents`` (reordered each timestep) is one timestep: see the module doc
        "is_parallelizable": True,
    }

    possible_agents: list[AgentID]
    agents: list[AgentID]
    rewards: dict[AgentID, float]
    _cumulative_rewards: dict[AgentID, float]
    terminations: dict[AgentID, bool]
    truncations: dict[AgentID, bool]
    infos: dict[AgentID, dict[str, Any]]
    agent_selection: AgentID
    observation_spaces: dict[AgentID, spaces.Dict]
    action_spaces: dict[AgentID, spaces.Discrete]
    render_mode: str | None

    def __init__(
        self,
        shape: str | Shape = "5x3",
        steps: int = 50,
        prescreen: bool = True,
        support: str = "off",
        seed: int | None = None,
        *,
        support_rule: str = "freeze",
        render_mode: str | None = None,
    ) -> None:
        super().__init__()
        if isinstance(shape, Shape):
            self._shape = shape
        elif isinstance(shape, str):
            self._shape = shape_from_spec(shape)
        else:
            raise TypeError(
                f"shape must be a WxH spec, ASCII art or a world.Shape, got {type(shape).__name__}"
            )
        if isinstance(steps, bool) or not isinstance(steps, (int, np.integer)) or steps < 1:
            raise ValueError(f"steps {steps!r}: an episode needs a whole number of timesteps >= 1")
        if support not in SUPPORT_MODES:
            raise ValueError(f"support {support!r}: use one of {', '.join(SUPPORT_MODES)}")
        if support_rule not in SUPPORT_RULES:
            raise ValueError(f"support rule {support_rule!r}: use one of {', '.join(SUPPORT_RULES)}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            modes = ", ".join(self.metadata["render_modes"])
            raise ValueError(f"render_mode {render_mode!r}: use None or one of {modes}")
        self._steps = int(steps)
        self._prescreen = bool(prescreen)
        self._support = support
        self._support_rule = support_rule
        self.render_mode = render_mode

        self._n = self._shape.n
        self.possible_agents = [f"{_PREFIX}{i}" for i in range(self._n)]
        self._index = {agent: i for i, agent in enumerate(self.possible_agents)}
        n_obs = n_observations(support)
        # one space object per agent, so that seeding one agent's space leaves the others alone
        self.observation_spaces = {
            agent: spaces.Dict(
                {
                    "observation": spaces.Discrete(n_obs),
                    "action_mask": spaces.Box(0, 1, shape=(N_ACTIONS,), dtype=np.int8),
                }
            )
            for agent in self.possible_agents
        }
        self.action_spaces = {agent: spaces.Discrete(N_ACTIONS) for agent in self.possible_agents}

        self._rng = np.random.default_rng(seed)
        self._lattice = self._new_lattice()
        self._order: np.ndarray | None = None  # this timestep's module order; None before reset()
        self._turn = 0  # turns taken in this timestep
        self._t = 0  # timesteps completed
        self._skip_agent_selection: AgentID | None = None  # used by AECEnv._was_dead_step
        self.agents = []
        self.rewards = {}
        self._cumulative_rewards = {}
        self.terminations = {}
        self.truncations = {}
        self.infos = {}

    # --- read-only views ----------------------------------------------------------------------

    @property
    def steps(self) -> int:
        """Timesteps T per episode."""
        return self._steps

    @property
    def timestep(self) -> int:
        """Timesteps completed in this episode (0 … T)."""
        return self._t

    @property
    def positions(self) -> np.ndarray:
        """N×2 int array of module cells now (a copy)."""
        return self._lattice.positions.copy()

    @property
    def terrain(self) -> tuple[tuple[int, int], ...]:
        return self._lattice.terrain

    # --- PettingZoo API -------------------------------------------------------------------------

    def observation_space(self, agent: AgentID) -> spaces.Dict:
        return self.observation_spaces[agent]

    def action_space(self, agent: AgentID) -> spaces.Discrete:
        return self.action_spaces[agent]

    def reset(self, seed: int | None = None, options: dict[str, Any] | None = None) -> None:
        """Back to the initial shape; a ``seed`` replaces the turn-order generator. ``options`` is ignored."""
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        self._lattice = self._new_lattice()
        self.agents = list(self.possible_agents)
        self.rewards = {agent: 0.0 for agent in self.agents}
        self._cumulative_rewards = {agent: 0.0 for agent in self.agents}
        self.terminations = {agent: False for agent in self.agents}
        self.truncations = {agent: False for agent in self.agents}
        self.infos = {agent: self._info(i) for i, agent in enumerate(self.agents)}
        self._skip_agent_selection = None
        self._t = 0
        self._draw_order()
        self.agent_selection = self._selected()

    def observe(self, agent: AgentID) -> Obs:
        i = self._index[agent]
        if self._prescreen:
            mask = self._lattice.legal_mask(i).astype(np.int8)
        else:
            mask = np.ones(N_ACTIONS, dtype=np.int8)
        return {"observation": np.int64(self._lattice.observe(i)), "action_mask": mask}

    def step(self, action: Action | None) -> None:
        """Apply ``action`` for ``agent_selection``; an illegal action fails and the module stays."""
        if self._order is None:
            raise RuntimeError("step() before reset(): call reset() to start an episode")
        agent = self.agent_selection
        if self.terminations[agent] or self.truncations[agent]:
            self._was_dead_step(action)
            return
        a = self._check_action(action)
        i = self._index[agent]

        self._cumulative_rewards[agent] = 0.0
        self._clear_rewards()
        x0 = int(self._lattice.positions[i, 0])
        if self._lattice.step(i, a):
            self.infos[agent] = self._info(i)
        # the move's eastward step dx: sums to x_i(T) - x_i(0) over the episode
        self.rewards[agent] = float(int(self._lattice.positions[i, 0]) - x0)

        self._turn += 1
        if self._turn == self._n:
            self._t += 1
            if self._t == self._steps:
                for other in self.agents:
                    self.truncations[other] = True
            else:
                self._draw_order()
        if self._t == self._steps:
            # every agent is done: each takes its final step(None), in agents order
            self.agent_selection = self.agents[0]
        else:
            self.agent_selection = self._selected()
        self._accumulate_rewards()

    def render(self) -> str | None:
        if self.render_mode is None:
            gymnasium.logger.warn(
                "render() called with render_mode None; make the env with render_mode='ansi', 'human' or "
                "'rgb_array'"
            )
            return None
        from .render import ascii_art, rgb_array  # Pillow and friends only when drawing

        pos = self._lattice.positions
        if self.render_mode == "human":
            print(ascii_art(pos, self._lattice.terrain), end="\n\n")
            return None
        if self.render_mode == "ansi":
            return ascii_art(pos, self._lattice.terrain)
        return rgb_array(pos, self._lattice.terrain, bounds=self._view(pos), cell_px=16)

    def state(self) -> np.ndarray:
        """The global state: module cells, N×2 int (a copy)."""
        return self.positions

    def close(self) -> None:
        """Nothing to release: the environment holds no windows, files or connections."""

    # --- helpers --------------------------------------------------------------------------------

    def _new_lattice(self) -> Lattice:
        return Lattice(
            self._shape.cells, self._shape.terrain, support=self._support, support_rule=self._support_rule
        )

    def _view(self, pos: np.ndarray) -> tuple[int, int, int, int]:
        """N + 2 columns from the robot's westmost cell and N + 2 rows from the ground's top row: a
        connected robot of N modules spans at most N of each, so every frame has one size (videos)."""
        left = int(pos[:, 0].min()) - 1
        return left, left + self._n + 1, -1, self._n

    def _draw_order(self) -> None:
        """A fresh turn order for the coming timestep, from the world stream (docs/DESIGN.md §2); ``agents``
        follows it."""
        self._order = turn_order(self._rng.random(self._n))
        self.agents = [self.possible_agents[int(i)] for i in self._order]
        self._turn = 0

    def _selected(self) -> AgentID:
        if self._order is None:
            raise RuntimeError("no turn order before reset(): call reset() to start an episode")
        return self.possible_agents[int(self._order[self._turn])]

    def _info(self, i: int) -> dict[str, Any]:
        x, y = self._lattice.positions[i]
        return {"position": (int(x), int(y))}

    def _check_action(self, action: Any) -> int:
        if action is None:
            raise ValueError(f"{self.agent_selection} is live: give an action 0..{N_ACTIONS - 1}, not None")
        if isinstance(action, np.ndarray) and action.shape in ((), (1,)):
            action = action.reshape(()).item()
        if isinstance(action, (bool, np.bool_)) or not isinstance(action, (int, np.integer)):
            raise TypeError(f"action {action!r} ({type(action).__name__}): use an integer 0..{N_ACTIONS - 1}")
        if not 0 <= action < N_ACTIONS:
            raise ValueError(f"action {action} out of range 0..{N_ACTIONS - 1}")
        return int(action)
