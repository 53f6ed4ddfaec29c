"""Tests for world.aec: the PettingZoo AEC environment over the lattice (docs/DESIGN.md §2, §10).

The checkers below play whole episodes with masked random actions and check the world's
invariants at every turn: turn taking, legality of moves, rewards summing to displacements, the
episode end. Each checker is also fed a deliberately broken environment and must fail on it.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pytest

pytest.importorskip("pettingzoo")

from pettingzoo import AECEnv
from pettingzoo.test import api_test, render_test, seed_test
from pettingzoo.utils.conversions import parallel_to_aec

import world
from world.actions import DX, DY, N_ACTIONS
from world.aec import LatticeAECEnv
from world.episode import rollout, turn_order
from world.gait import reference_action
from world.lattice import Lattice
from world.render import ascii_art
from world.shapes import shape_from_spec

CONFIGS = [
    pytest.param({"shape": "5x3"}, id="5x3"),
    pytest.param({"shape": "3x5", "prescreen": False}, id="3x5-noprescreen"),
    pytest.param({"shape": "5x4", "support": "1hop"}, id="5x4-1hop"),
    pytest.param({"shape": "4x5", "support": "multihop"}, id="4x5-multihop"),
    pytest.param(
        {"shape": "4x5", "support": "1hop", "support_rule": "no-overhang"}, id="4x5-1hop-no-overhang"
    ),
    pytest.param({"shape": "#..\n###\n#X#"}, id="ascii-terrain"),
    pytest.param(
        {"shape": "....#\n#####\n..X..", "prescreen": False, "support": "1hop"},
        id="ascii-terrain-noprescreen-1hop",
    ),
]


@dataclass
class Turn:
    """One live turn: who acted, what it saw, what it did, where it was before and after."""

    agent: str
    obs: int
    mask: np.ndarray
    action: int
    before: np.ndarray
    after: np.ndarray
    reward_seen: float  # the cumulative reward last() reported at this turn


@dataclass
class Episode:
    turns: list[Turn] = field(default_factory=list)
    final_rewards: dict[str, float] = field(default_factory=dict)  # reported at the dead turn
    returns: dict[str, float] = field(default_factory=dict)  # everything last() reported
    start: np.ndarray | None = None
    end: np.ndarray | None = None
    dead_flags: dict[str, tuple[bool, bool]] = field(default_factory=dict)


def play(env: LatticeAECEnv, seed: int | None, action_seed: int = 0) -> Episode:
    """One full episode with actions sampled uniformly from the observed action mask."""
    env.reset(seed=seed)
    rng = np.random.default_rng(action_seed)
    ep = Episode(start=env.positions)
    ep.returns = {a: 0.0 for a in env.agents}
    for agent in env.agent_iter():
        obs, reward, terminated, truncated, _ = env.last()
        ep.returns[agent] += reward
        if terminated or truncated:
            ep.final_rewards[agent] = reward
            ep.dead_flags[agent] = (terminated, truncated)
            env.step(None)
            continue
        mask = obs["action_mask"]
        action = int(rng.choice(np.flatnonzero(mask)))
        before = env.positions
        env.step(action)
        ep.turns.append(
            Turn(agent, int(obs["observation"]), mask.copy(), action, before, env.positions, reward)
        )
    ep.end = ep.turns[-1].after
    return ep


def module_id(agent: str) -> int:
    prefix, _, num = agent.rpartition("_")
    assert prefix == "module", agent
    return int(num)


# --- checkers ------------------------------------------------------------------------------------


def check_turn_taking(ep: Episode, n: int, steps: int) -> None:
    """Every module exactly once per timestep, for exactly ``steps`` timesteps."""
    assert len(ep.turns) == n * steps, f"{len(ep.turns)} live turns, expected {n} x {steps}"
    for t in range(steps):
        ids = sorted(module_id(turn.agent) for turn in ep.turns[t * n : (t + 1) * n])
        assert ids == list(range(n)), f"timestep {t}: turns {ids} are not one per module"


def check_moves(
    ep: Episode, prescreen: bool, terrain: Any = (), support: str = "off", rule: str = "freeze"
) -> None:
    """A turn moves only its own module, by the chosen direction, and only if the move was legal.

    Without pre-screening the observed mask is all ones, so legality is recomputed on a fresh
    lattice in the turn's start state (same terrain, support and rule).
    """
    for k, turn in enumerate(ep.turns):
        i = module_id(turn.agent)
        others = np.arange(len(turn.before)) != i
        assert np.array_equal(turn.before[others], turn.after[others]), f"turn {k}: another module moved"
        step = turn.after[i] - turn.before[i]
        if prescreen:
            legal = turn.mask
        else:
            cells = [tuple(p) for p in turn.before.tolist()]
            legal = Lattice(cells, terrain, support=support, support_rule=rule).legal_mask(i)
        if turn.action == 0 or not legal[turn.action]:
            assert not step.any(), f"turn {k}: {turn.agent} moved on NOP or an illegal action {turn.action}"
        else:
            assert (step[0], step[1]) == (DX[turn.action], DY[turn.action]), (
                f"turn {k}: {turn.agent} took action {turn.action} but moved by {tuple(step)}"
            )


def check_rewards(ep: Episode) -> None:
    """Each agent's rewards over the episode sum to its own eastward displacement x_i(T) - x_i(0)."""
    assert ep.start is not None and ep.end is not None
    for agent, total in ep.returns.items():
        i = module_id(agent)
        dx = float(ep.end[i, 0] - ep.start[i, 0])
        assert total == dx, f"{agent}: rewards sum to {total}, displacement is {dx}"
    for k, turn in enumerate(ep.turns):
        assert turn.reward_seen in (-1.0, 0.0, 1.0), (
            f"turn {k}: reward {turn.reward_seen} is not one move's dx"
        )


def check_episode_end(env: LatticeAECEnv, ep: Episode) -> None:
    """After the last timestep every agent is truncated (none terminated), then all are retired."""
    assert set(ep.dead_flags) == set(env.possible_agents), "not every agent had its final dead turn"
    assert all(flags == (False, True) for flags in ep.dead_flags.values()), ep.dead_flags
    assert env.agents == [] and env.timestep == env.steps


# --- the PettingZoo conformance tests ------------------------------------------------------------


@pytest.mark.parametrize("kwargs", CONFIGS)
def test_api_test_passes(kwargs: dict[str, Any]) -> None:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        # 5 timesteps, so that api_test's play test goes through the episode end and the dead steps
        api_test(LatticeAECEnv(steps=5, seed=0, **kwargs), num_cycles=20)
        api_test(LatticeAECEnv(seed=0, **kwargs), num_cycles=20)
    assert not [str(w.message) for w in caught], "api_test raised warnings"


def test_api_test_through_the_factory() -> None:
    env = world.aec_env(shape="5x3", steps=50, prescreen=True, support="off", seed=3)
    assert isinstance(env, AECEnv) and isinstance(env, LatticeAECEnv)
    api_test(env, num_cycles=60)


@pytest.mark.parametrize("kwargs", CONFIGS[:4])
def test_seed_test_passes(kwargs: dict[str, Any]) -> None:
    seed_test(lambda: LatticeAECEnv(steps=10, **kwargs), num_cycles=100)


def test_spaces() -> None:
    env = LatticeAECEnv("5x4")
    assert env.possible_agents == [f"module_{i}" for i in range(20)]
    for agent in env.possible_agents:
        space = env.observation_space(agent)
        assert space["observation"].n == 256
        assert space["action_mask"].shape == (9,) and space["action_mask"].dtype == np.int8
        assert env.action_space(agent).n == N_ACTIONS
    assert env.observation_space("module_0") is not env.observation_space("module_1")
    assert LatticeAECEnv(support="1hop").observation_space("module_0")["observation"].n == 512
    assert env.metadata["name"] == "srmr_lattice_v0" and str(env) == "srmr_lattice_v0"


def test_observe_matches_the_lattice() -> None:
    env = LatticeAECEnv("5x3", support="1hop", seed=0)
    env.reset()
    ref = Lattice(shape_from_spec("5x3").cells, support="1hop")
    for agent in env.agents:
        i = module_id(agent)
        obs = env.observe(agent)
        assert obs["observation"] == ref.observe(i)
        assert obs["action_mask"].dtype == np.int8
        assert np.array_equal(obs["action_mask"], ref.legal_mask(i).astype(np.int8))
        assert env.infos[agent] == {"position": tuple(int(v) for v in ref.positions[i])}
    env = LatticeAECEnv("5x3", prescreen=False, seed=0)
    env.reset()
    assert all((env.observe(a)["action_mask"] == 1).all() for a in env.agents)


# --- the world's invariants over random rollouts -------------------------------------------------


@pytest.mark.parametrize("kwargs", CONFIGS)
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_random_episodes_keep_the_invariants(kwargs: dict[str, Any], seed: int) -> None:
    env = LatticeAECEnv(steps=20, **kwargs)
    ep = play(env, seed=seed, action_seed=seed)
    check_turn_taking(ep, env.max_num_agents, env.steps)
    check_moves(
        ep,
        kwargs.get("prescreen", True),
        env.terrain,
        kwargs.get("support", "off"),
        kwargs.get("support_rule", "freeze"),
    )
    check_rewards(ep)
    check_episode_end(env, ep)
    assert ep.end is not None and Lattice([tuple(p) for p in ep.end.tolist()], env.terrain).is_connected()


def test_default_episode_length_is_50_timesteps() -> None:
    env = LatticeAECEnv()
    ep = play(env, seed=5)
    check_turn_taking(ep, 15, 50)
    check_rewards(ep)
    check_episode_end(env, ep)


def test_masked_random_actions_move_or_nop() -> None:
    env = LatticeAECEnv("5x3", steps=30)
    ep = play(env, seed=11, action_seed=12)
    moved = 0
    for turn in ep.turns:
        i = module_id(turn.agent)
        assert turn.mask[turn.action] == 1 and turn.mask[0] == 1
        step = turn.after[i] - turn.before[i]
        if turn.action == 0:
            assert not step.any()
        else:  # a masked action is legal, so it always moves
            assert (step[0], step[1]) == (DX[turn.action], DY[turn.action])
            moved += 1
    assert moved > 0


def test_illegal_actions_fail_without_prescreening() -> None:
    env = LatticeAECEnv("5x3", prescreen=False, seed=0)
    env.reset()
    agent = env.agent_selection
    i = module_id(agent)
    legal = Lattice(shape_from_spec("5x3").cells).legal_mask(i)
    illegal = int(np.flatnonzero(~legal)[0])
    before = env.positions
    env.step(illegal)
    assert np.array_equal(env.positions, before)
    assert env.rewards[agent] == 0.0


def test_turn_order_is_the_world_stream() -> None:
    """Agent selection = turn_order(rng.random(N)) per timestep, rng = default_rng(seed)."""
    env = LatticeAECEnv("5x3", steps=8)
    ep = play(env, seed=42)
    rng = np.random.default_rng(42)
    expected = [f"module_{int(i)}" for _ in range(8) for i in turn_order(rng.random(15))]
    assert [turn.agent for turn in ep.turns] == expected


def test_same_trajectory_as_the_in_process_rollout() -> None:
    """Same seed, same choices: the AEC env and world.rollout end in the same lattice."""
    shape = shape_from_spec("5x3")
    lattice = Lattice(shape.cells)
    ref = rollout(lattice, lambda i, obs, mask: reference_action(obs, mask), 20, np.random.default_rng(7))
    env = LatticeAECEnv(shape, steps=20)
    env.reset(seed=7)
    for agent in env.agent_iter():
        obs, _, terminated, truncated, _ = env.last()
        if terminated or truncated:
            env.step(None)
            continue
        env.step(reference_action(int(obs["observation"]), obs["action_mask"].astype(bool)))
    assert np.array_equal(env.positions, ref.frames[-1])
    assert ref.frames[-1][:, 0].mean() > ref.frames[0][:, 0].mean()  # the reference gait walks east


# --- seeding ---------------------------------------------------------------------------------------


def trajectory(ep: Episode) -> list[tuple[str, int, int, tuple[int, ...]]]:
    return [(t.agent, t.obs, t.action, tuple(t.after.ravel().tolist())) for t in ep.turns]


def test_seeded_resets_give_the_same_trajectory() -> None:
    env = LatticeAECEnv("5x3", steps=15)
    first = trajectory(play(env, seed=3, action_seed=9))
    play(env, seed=4, action_seed=1)  # something else in between
    again = trajectory(play(env, seed=3, action_seed=9))
    other_env = trajectory(play(LatticeAECEnv("5x3", steps=15, seed=123), seed=3, action_seed=9))
    assert first == again == other_env
    assert trajectory(play(env, seed=4, action_seed=9)) != first


def test_constructor_seed_seeds_the_stream_and_unseeded_resets_continue_it() -> None:
    a = LatticeAECEnv("5x3", steps=5, seed=8)
    b = LatticeAECEnv("5x3", steps=5, seed=8)
    a1, b1 = trajectory(play(a, seed=None)), trajectory(play(b, seed=None))
    assert a1 == b1
    assert trajectory(play(a, seed=None)) == trajectory(play(b, seed=None)) != a1
    assert trajectory(play(LatticeAECEnv("5x3", steps=5), seed=8)) == a1


# --- rendering and bad input --------------------------------------------------------------------


def test_render_ansi() -> None:
    spec = "#..\n###\n#X#"
    env = LatticeAECEnv(spec, render_mode="ansi", seed=0)
    env.reset()
    shape = shape_from_spec(spec)
    assert env.render() == ascii_art(np.array(shape.cells), shape.terrain)
    quiet = LatticeAECEnv(spec)
    quiet.reset()
    with pytest.warns(UserWarning, match="render_mode"):
        assert quiet.render() is None


def test_human_mode_prints_the_ansi_drawing(capsys) -> None:
    env = LatticeAECEnv("3x2", render_mode="human", seed=0)
    env.reset()
    assert env.render() is None
    assert capsys.readouterr().out.strip() == ascii_art(env.positions, env._lattice.terrain).strip()


def _parallel_as_aec(render_mode: str | None = None) -> AECEnv:
    return parallel_to_aec(world.parallel_env(render_mode=render_mode))  # render_test steps an AEC env


@pytest.mark.parametrize("make", [world.aec_env, _parallel_as_aec], ids=["aec", "parallel"])
def test_pettingzoo_render_test_passes(make) -> None:
    render_test(make)  # every mode in metadata, "human" included


@pytest.mark.parametrize(
    "kwargs, error",
    [
        ({"steps": 0}, ValueError),
        ({"steps": 2.5}, ValueError),
        ({"support": "2hop"}, ValueError),
        ({"support_rule": "loose"}, ValueError),
        ({"render_mode": "window"}, ValueError),
        ({"shape": "5by3"}, ValueError),
        ({"shape": 15}, TypeError),
    ],
)
def test_bad_arguments_are_refused(kwargs: dict[str, Any], error: type[Exception]) -> None:
    with pytest.raises(error):
        LatticeAECEnv(**kwargs)


def test_bad_actions_are_refused() -> None:
    env = LatticeAECEnv(seed=0)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(0)
    env.reset()
    for action, error in (
        (9, ValueError),
        (-1, ValueError),
        (None, ValueError),
        (1.5, TypeError),
        ("E", TypeError),
    ):
        with pytest.raises(error):
            env.step(action)
    agent = env.agent_selection
    env.step(np.int32(0))  # numpy integers are fine
    assert env.agent_selection != agent


# --- the checkers can fail -----------------------------------------------------------------------


class _RepeatsAnAgent(LatticeAECEnv):
    """Broken: the first module of each timestep's order gets two turns, the last none."""

    def _draw_order(self) -> None:
        super()._draw_order()
        assert self._order is not None
        self._order = self._order.copy()
        self._order[-1] = self._order[0]


class _AbsoluteReward(LatticeAECEnv):
    """Broken: rewards the mover's x position instead of its step."""

    def step(self, action: Any) -> None:
        agent = self.agent_selection
        live = not (self.terminations[agent] or self.truncations[agent])
        super().step(action)
        if live:
            x = float(self.infos[agent]["position"][0])
            self._cumulative_rewards[agent] += x - self.rewards[agent]
            self.rewards[agent] = x


class _TeleportsEast(LatticeAECEnv):
    """Broken: an E move that fails still shifts the module one cell east."""

    def step(self, action: Any) -> None:
        agent = self.agent_selection
        live = not (self.terminations[agent] or self.truncations[agent])
        super().step(action)
        if live and action == 3 and not self.rewards[agent]:
            i = module_id(agent)
            self._lattice._pos[i, 0] += 1  # deliberately corrupt the state


def test_checkers_catch_broken_envs() -> None:
    with pytest.raises(AssertionError, match="one per module"):
        check_turn_taking(play(_RepeatsAnAgent("5x3", steps=3), seed=0), 15, 3)
    with pytest.raises(AssertionError, match="displacement"):
        check_rewards(play(_AbsoluteReward("5x3", steps=3), seed=0))
    with pytest.raises(AssertionError, match="moved"):
        check_moves(play(_TeleportsEast("5x3", steps=5, prescreen=False), seed=0), False)
    with pytest.raises(AssertionError):
        check_turn_taking(play(LatticeAECEnv("5x3", steps=3), seed=0), 15, 4)
