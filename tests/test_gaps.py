"""GAPS maths: the update is the likelihood-ratio gradient of log pi (docs/DESIGN.md §3)."""

import numpy as np
import pytest

from srmr_actors.config import RunConfig
from srmr_actors.engine.blocks import train
from srmr_actors.engine.evaluate import policy_chooser
from srmr_actors.learning.gaps import action_probs, decide, exp_table, sample_action
from srmr_actors.streams import module_rng, world_rng
from world import Lattice, rollout


def log_pi(theta_row, mask, a):
    p = np.empty(9)
    action_probs(theta_row, mask, p)
    return np.log(p[a])


@pytest.mark.parametrize("masked", [False, True])
def test_decision_gradient_matches_finite_difference(masked):
    rng = np.random.default_rng(1)
    for _ in range(20):
        theta = rng.normal(size=9)
        mask = rng.random(9) < 0.5 if masked else np.ones(9, bool)
        mask[0] = True
        probs = np.empty(9)
        a = decide(theta[None, None], exp_table(theta[None, None]), 0, 0, mask, rng.random(), probs)
        assert mask[a]
        n_minus_e = -probs.copy()
        n_minus_e[a] += 1.0
        h = 1e-6
        fd = np.empty(9)
        for b in range(9):
            tp, tm = theta.copy(), theta.copy()
            tp[b] += h
            tm[b] -= h
            fd[b] = (log_pi(tp, mask, a) - log_pi(tm, mask, a)) / (2 * h)
        np.testing.assert_allclose(n_minus_e, fd, atol=1e-6)
        assert np.all(probs[~mask] == 0.0)


def test_sampling_follows_the_probabilities():
    probs = np.array([0.1, 0.0, 0.3, 0.0, 0.6, 0, 0, 0, 0])
    u = np.random.default_rng(0).random(200_000)
    counts = np.bincount([sample_action(probs, x) for x in u], minlength=9) / len(u)
    np.testing.assert_allclose(counts, probs, atol=0.005)
    assert sample_action(probs, 0.9999999999) == 4


def test_cached_decision_equals_plain_softmax_even_when_legal_rows_underflow():
    theta = np.zeros(9)
    theta[5] = 2000.0  # the cached row is exp(theta - 2000): every other entry underflows
    mask = np.ones(9, bool)
    mask[5] = False
    probs = np.empty(9)
    decide(theta[None, None], exp_table(theta[None, None]), 0, 0, mask, 0.3, probs)
    expect = np.empty(9)
    action_probs(theta, mask, expect)
    np.testing.assert_allclose(probs, expect)
    assert probs.sum() == pytest.approx(1.0)


@pytest.mark.parametrize("prescreen", [True, False])
def test_episode_update_is_reward_times_episode_gradient(prescreen):
    """One centralized episode with alpha=1: theta moves by R * d/dtheta sum_t log pi(a_t|o_t)."""
    cfg = RunConfig(shape="3x2", episodes=1, steps=6, learner="centralized", alpha=1.0, prescreen=prescreen,
                    seed=4)
    theta0 = np.random.default_rng(2).normal(scale=0.3, size=(1, 256, 9))
    result = train(cfg, theta0=theta0)
    # replay the same episode in Python with the same streams, recording every decision
    shape = cfg.final_shape
    rngs = [module_rng(cfg.seed, i) for i in range(shape.n)]
    choose = policy_chooser(theta0, prescreen, rngs)
    decisions = []

    def recording(i, o, m):
        a = choose(i, o, m)
        decisions.append((o, m.copy() if prescreen else np.ones(9, bool), a))
        return a

    ro = rollout(Lattice(shape.cells), recording, cfg.steps, world_rng(cfg.seed))
    assert ro.reward == pytest.approx(result.rewards[0])
    grad = np.zeros((256, 9))
    h = 1e-6
    for o in {d[0] for d in decisions}:
        for b in range(9):
            for sgn in (1, -1):
                row = theta0[0, o].copy()
                row[b] += sgn * h
                grad[o, b] += sgn * sum(log_pi(row, m, a) for (oo, m, a) in decisions if oo == o) / (2 * h)
    np.testing.assert_allclose(result.theta[0] - theta0[0], ro.reward * grad, atol=1e-5)
    assert np.abs(grad).sum() > 0
