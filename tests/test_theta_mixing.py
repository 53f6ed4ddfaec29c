"""theta mixing (--theta-rounds) and agreement stopped at epsilon, in the in-process engine."""

import numpy as np
import pytest

from srmr_actors.config import THETA_ROUNDS_DEFAULT, RunConfig
from srmr_actors.engine.blocks import Graph, Policy, Rounds, mix_theta, train
from srmr_actors.engine.evaluate import evaluate_policy
from srmr_actors.learning.agreement import (
    agree_sync,
    algorithm_code,
    mixing_matrix,
    neighbor_csr,
    second_eigenvalue,
)
from srmr_actors.learning.convergence import theta_agreement
from srmr_actors.learning.gaps import exp_table
from world import shape_from_spec
from world.episode import is_stuck

LINE_AND_BLOCK = np.array([(0, 0), (1, 0), (2, 0), (3, 0), (0, 1), (1, 1), (2, 1), (1, 2)], dtype=np.int64)


def _mixed(theta, alg, rounds, first_round=0, dirty=None, frozen=None):
    theta = theta.copy()
    expt = exp_table(theta)
    n_obs = theta.shape[1]
    dirty = np.ones(n_obs, np.bool_) if dirty is None else dirty
    frozen = np.zeros(n_obs, np.bool_) if frozen is None else frozen
    indptr, indices = neighbor_csr(LINE_AND_BLOCK)
    no_loss = np.zeros((0, len(LINE_AND_BLOCK)), np.bool_)
    mix_theta(Policy(theta, expt, frozen, dirty, np.zeros(len(theta))), Graph(indptr, indices, LINE_AND_BLOCK),
              Rounds(algorithm_code(alg), rounds, first_round, 0.0, no_loss))
    np.testing.assert_array_equal(expt, exp_table(theta))  # the decision cache follows theta
    return theta


@pytest.mark.parametrize("alg", ["neighbors", "metropolis", "pairwise"])
@pytest.mark.parametrize("rounds", [1, 3])
def test_sync_rounds_on_theta_equal_w_to_the_m_theta(alg, rounds):
    theta = np.random.default_rng(1).normal(size=(len(LINE_AND_BLOCK), 6, 9))
    first = 5
    W = np.eye(len(LINE_AND_BLOCK))
    for k in range(rounds):
        W = mixing_matrix(alg, LINE_AND_BLOCK, first + k) @ W
    want = np.einsum("ij,jka->ika", W, theta)
    np.testing.assert_allclose(_mixed(theta, alg, rounds, first), want, rtol=0, atol=1e-12)
    assert not np.allclose(want, theta)


def test_push_sum_on_theta_is_the_ratio_of_mixed_sums_and_weights():
    theta = np.random.default_rng(2).normal(size=(len(LINE_AND_BLOCK), 4, 9))
    P = np.linalg.matrix_power(mixing_matrix("push-sum", LINE_AND_BLOCK), 4)
    want = np.einsum("ij,jka->ika", P, theta) / P.sum(axis=1)[:, None, None]
    np.testing.assert_allclose(_mixed(theta, "push-sum", 4), want, rtol=0, atol=1e-12)


def test_exact_theta_mixing_is_the_true_mean_and_leaves_clean_and_frozen_rows_alone():
    theta = np.random.default_rng(3).normal(size=(len(LINE_AND_BLOCK), 5, 9))
    dirty = np.array([True, True, False, True, True])
    frozen = np.array([False, False, False, False, True])
    out = _mixed(theta, "exact", 1, dirty=dirty, frozen=frozen)
    for o in (0, 1, 3):
        np.testing.assert_allclose(out[:, o], np.broadcast_to(theta[:, o].mean(axis=0), out[:, o].shape), atol=1e-14)
    np.testing.assert_array_equal(out[:, 2], theta[:, 2])
    np.testing.assert_array_equal(out[:, 4], theta[:, 4])


def test_agree_all_with_exact_theta_mixing_leaves_every_module_with_the_centralized_theta():
    c = train(RunConfig(episodes=300, learner="centralized", seed=3))
    a = train(RunConfig(episodes=300, learner="agree-all", agreement="exact", theta_rounds=2, seed=3))
    np.testing.assert_array_equal(a.rewards, c.rewards)
    for i in range(a.theta.shape[0]):
        np.testing.assert_array_equal(a.theta[i], a.theta[0])
        np.testing.assert_allclose(a.theta[i], c.theta[0], rtol=0, atol=1e-12)
    assert np.abs(c.theta).max() > 0.1


def test_agree_reward_with_exact_theta_mixing_is_centralized_at_alpha_over_n():
    """Each module steps along its own counters; the exact mean of the steps is the pooled step / N."""
    cfg = RunConfig(episodes=300, learner="agree-reward", agreement="exact", theta_rounds=1, seed=4, alpha=0.03)
    a = train(cfg)
    c = train(cfg.replace(learner="centralized", alpha=cfg.alpha / cfg.n_modules))
    np.testing.assert_array_equal(a.rewards, c.rewards)
    np.testing.assert_allclose(a.theta, np.broadcast_to(c.theta, a.theta.shape), rtol=0, atol=1e-12)


def test_one_episode_then_m_rounds_is_w_to_the_m_over_the_final_lattice():
    """The engine mixes over the lattice the episode ended in, on the rows that were updated."""
    cfg = RunConfig(episodes=1, learner="agree-reward", rounds=4, theta_rounds=0, seed=7, alpha=0.1)
    plain = train(cfg)
    mixed = train(cfg.replace(theta_rounds=3))
    np.testing.assert_array_equal(mixed.final_pos, plain.final_pos)
    assert not np.array_equal(plain.final_pos, np.array(shape_from_spec("5x3").cells))
    W = np.linalg.matrix_power(mixing_matrix("metropolis", plain.final_pos), 3)
    np.testing.assert_allclose(mixed.theta, np.einsum("ij,jka->ika", W, plain.theta), rtol=0, atol=1e-13)
    assert np.abs(mixed.theta - plain.theta).max() > 1e-3


def test_theta_mixing_pulls_the_policies_together():
    """Between-module total-variation distance at test, and the gap and spread of the tables themselves:
    no mixing > one round > four rounds > exact (0)."""
    cfg = RunConfig(episodes=400, learner="agree-all", rounds=3, theta_rounds=0, seed=2)
    tests = [evaluate_policy(train(cfg.replace(theta_rounds=m)).theta, cfg, runs=3, seed=9) for m in (0, 1, 4)]
    for figure in ("policy_tv", "theta_gap", "theta_spread"):  # in action probabilities and in theta
        values = [getattr(t, figure) for t in tests]
        assert values[0] > values[1] > values[2] > 0, figure
    assert all(0 < t.deterministic < 1 for t in tests)
    exact = train(cfg.replace(agreement="exact", theta_rounds=1)).theta
    mean = evaluate_policy(exact, cfg, runs=3, seed=9)
    assert mean.policy_tv == 0 and mean.theta_gap == 0 and mean.theta_spread < 1e-12  # the mean rounds
    shared = evaluate_policy(exact[:1], cfg, runs=1, seed=9)  # one shared table
    assert np.isnan(shared.policy_tv) and np.isnan(shared.theta_gap) and 0 < shared.deterministic < 1


def test_theta_rounds_default_by_learner_and_stored_configs_without_the_field_read_zero():
    assert RunConfig(learner="agree-all").theta_rounds == THETA_ROUNDS_DEFAULT
    assert RunConfig(learner="agree-reward").theta_rounds == THETA_ROUNDS_DEFAULT
    assert RunConfig(learner="centralized").theta_rounds == 0
    assert RunConfig(learner="centralized").replace(learner="agree-all").theta_rounds == THETA_ROUNDS_DEFAULT
    assert RunConfig(learner="agree-all", theta_rounds=3).replace(rounds=4).theta_rounds == 3
    stored = RunConfig(learner="agree-all").to_dict()
    del stored["theta_rounds"]
    assert RunConfig.from_dict(stored).theta_rounds == 0
    with pytest.raises(ValueError, match="theta mixing is for agree-reward and agree-all"):
        RunConfig(learner="local", theta_rounds=2)
    with pytest.raises(ValueError, match="theta rounds -1"):
        RunConfig(learner="agree-all", theta_rounds=-1)


def _eps_reference(X, W, rounds, eps):
    """Plain rounds x <- W x; a module whose estimate moves by < eps stops, neighbours keep its last value."""
    x = X.copy()
    sent = X.copy()
    stopped = np.zeros(len(X), bool)
    final = X.copy()
    for _ in range(rounds):
        new = W @ sent
        for i in range(len(X)):
            if stopped[i]:
                continue
            if abs(new[i, 0] - sent[i, 0]) < eps:
                stopped[i] = True
                final[i] = new[i]
            else:
                x[i] = new[i]
        sent = np.where(stopped[:, None], sent, x)
        if stopped.all():
            break
    return np.where(stopped[:, None], final, x)


@pytest.mark.parametrize("eps", [0.0, 0.05, 0.3, 100.0])
def test_agreement_stopped_at_epsilon_per_module(eps):
    pos = LINE_AND_BLOCK
    X = np.random.default_rng(5).normal(size=(len(pos), 3))
    indptr, indices = neighbor_csr(pos)
    used = np.zeros(1, np.int64)
    out = agree_sync(X.copy(), indptr, indices, pos, algorithm_code("neighbors"), 40, np.empty_like(X),
                     np.empty(4), 0, eps, used)
    np.testing.assert_allclose(out, _eps_reference(X, mixing_matrix("neighbors", pos), 40, eps), atol=1e-12)
    assert used[0] == (40 if eps == 0 else 1 if eps == 100 else used[0])
    assert (used[0] < 40) == (eps > 0)


def test_in_process_learning_stops_agreeing_at_epsilon():
    cfg = RunConfig(episodes=30, learner="agree-all", agreement="neighbors", rounds=200, theta_rounds=0, seed=1)
    assert train(cfg).agree_rounds.tolist() == [200] * 30
    stopped = train(cfg.replace(agree_eps=0.05)).agree_rounds
    assert 1 <= stopped.min() and stopped.max() < 200


def test_second_eigenvalue_is_the_rate_of_the_matrix_on_the_lattice_given():
    flat = np.array(shape_from_spec("5x3").cells)
    assert second_eigenvalue("metropolis", flat) == pytest.approx(0.911, abs=1e-3)
    line = np.array([(x, 0) for x in range(15)])  # a longer graph mixes more slowly
    assert second_eigenvalue("metropolis", line) > 0.97
    assert np.isnan(second_eigenvalue("pairwise", flat)) and second_eigenvalue("exact", flat) < 1e-12


def test_a_test_follows_each_run_past_half_its_horizon():
    """The midway figures of a test: which runs were stuck at T // 2 by each window that fits, and how far
    each then moved; read off the last run's own centre-of-mass track."""
    cfg = RunConfig(episodes=300, learner="agree-all", rounds=3, seed=2, alpha=0.05)
    test = evaluate_policy(train(cfg).theta, cfg, runs=4, steps=120, seed=9)
    assert sorted(test.midway) == [10, 50] and all(len(v) == 4 for v in test.midway.values())
    com = test.last.com_x
    assert test.midway[10][-1] == is_stuck(com[:61], 10) and test.midway[50][-1] == is_stuck(com[:61], 50)
    assert test.after_midway[-1] == com[-1] - com[60]
    assert not np.all(test.after_midway == test.after_midway[0])  # each run its own track
    assert evaluate_policy(train(cfg).theta, cfg, runs=1, steps=20, seed=9).midway is None  # no window fits


def test_theta_agreement_is_measured_over_all_pairs_over_neighbours_and_after_every_block():
    theta = np.zeros((3, 2, 9))
    theta[0, 0, 0], theta[2, 0, 0] = 1.0, -1.0  # modules 0 and 2 differ most, and are not neighbours
    pos = np.array([[0, 0], [1, 0], [2, 0]])
    gap, near, spread = theta_agreement(theta, pos)
    assert (gap, near) == (2.0, 1.0) and np.isnan(spread)  # the mean table is 0: no relative spread
    assert all(np.isnan(theta_agreement(theta[:1], pos[:1])))
    cfg = RunConfig(shape="4x3", episodes=300, steps=10, learner="agree-all", rounds=3, seed=2, alpha=0.05)
    result = train(cfg)
    blocks = result.theta_blocks
    assert blocks[-1, 0] == cfg.episodes and np.all(np.diff(blocks[:, 0]) > 0)
    assert tuple(blocks[-1, 1:]) == theta_agreement(result.theta, result.final_pos)
    assert train(cfg.replace(learner="centralized")).theta_blocks is None
