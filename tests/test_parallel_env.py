"""world.parallel_env: PettingZoo's ParallelEnv over the lattice, made with aec_to_parallel (docs/DESIGN.md §10),
with the actor engine's snapshot semantics; both envs render ansi and rgb_array."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("pettingzoo")

from pettingzoo.test import parallel_api_test
from pettingzoo.utils.conversions import aec_to_parallel

import world
from world.episode import turn_order
from world.lattice import Lattice
from world.render import PALETTE, ascii_art
from world.shapes import shape_from_spec


@pytest.mark.parametrize("kwargs", [{}, {"shape": "4x5", "support": "multihop"}, {"shape": "3x5", "prescreen": False}])
def test_parallel_api_test_passes(kwargs):
    parallel_api_test(world.parallel_env(**kwargs), num_cycles=60)


def test_aec_to_parallel_of_the_aec_env_passes_too():
    parallel_api_test(aec_to_parallel(world.aec_env(shape="4x3", steps=20)), num_cycles=30)


def _masked_choice(rng: np.random.Generator, mask: np.ndarray) -> int:
    return int(rng.choice(np.flatnonzero(mask)))


def test_a_parallel_step_is_a_snapshot_applied_in_the_drawn_turn_order():
    """Everyone sees the start-of-step lattice; moves go in turn_order(rng.random(N)), each re-checked."""
    shape, steps, seed = shape_from_spec("5x3"), 12, 7
    env = world.parallel_env(steps=steps)
    obs, _ = env.reset(seed=seed)
    lat, world_rng, choose = Lattice(shape.cells), np.random.default_rng(seed), np.random.default_rng(0)
    failed = 0
    for t in range(steps):
        assert set(obs) == set(env.possible_agents)
        for name, o in obs.items():
            i = int(name.removeprefix("module_"))
            assert o["observation"] == lat.observe(i) and (o["action_mask"] == lat.legal_mask(i)).all()
        actions = {name: _masked_choice(choose, o["action_mask"]) for name, o in sorted(obs.items())}
        x0 = lat.positions[:, 0].copy()
        for i in turn_order(world_rng.random(shape.n)):
            failed += not lat.step(int(i), actions[f"module_{i}"]) and actions[f"module_{i}"] != 0
        obs, rewards, terms, truncs, _ = env.step(actions)
        assert {name: float(r) for name, r in rewards.items()} == {
            f"module_{i}": float(lat.positions[i, 0] - x0[i]) for i in range(shape.n)}
        assert not any(terms.values()) and all(truncs.values()) == (t == steps - 1)
    assert env.agents == [] and failed > 0  # some snapshot choices were made illegal by an earlier move


@pytest.mark.parametrize("make", [world.aec_env, world.parallel_env])
def test_both_envs_render_ansi_and_rgb_array(make):
    shape = shape_from_spec("5x3")
    text = make(render_mode="ansi")
    text.reset(seed=0)
    assert text.render() == ascii_art(np.array(shape.cells), shape.terrain)
    env = make(render_mode="rgb_array", steps=8)
    env.reset(seed=0)
    first = env.render()
    assert first.dtype == np.uint8 and first.ndim == 3 and first.shape[2] == 3
    assert (first.reshape(-1, 3) == PALETTE[0]).all(axis=1).sum() > 0  # module 0 is drawn in its colour
    sizes = {first.shape}
    if make is world.aec_env:
        for agent in env.agent_iter():
            o, *_ = env.last()
            env.step(None if env.truncations[agent] else int(np.flatnonzero(o["action_mask"])[-1]))
            sizes.add(env.render().shape)
    else:
        while env.agents:
            env.step({a: int(np.flatnonzero(env.aec_env.observe(a)["action_mask"])[-1]) for a in env.agents})
            sizes.add(env.render().shape)
    assert len(sizes) == 1  # one frame size over the episode, for video recorders
    assert not np.array_equal(env.render(), first)


def test_an_unknown_render_mode_is_refused():
    with pytest.raises(ValueError, match="render_mode 'window'"):
        world.parallel_env(render_mode="window")
