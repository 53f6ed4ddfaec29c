"""The in-process engine: learners, equivalences, growth, frozen rows, policies on disk."""

import numpy as np
import pytest

from srmr_actors.config import RunConfig
from srmr_actors.engine.blocks import grow_theta, train
from srmr_actors.policy import load_policy, save_policy


def test_agree_all_with_exact_agreement_is_centralized():
    c = train(RunConfig(episodes=300, learner="centralized", seed=3))
    a = train(RunConfig(episodes=300, learner="agree-all", agreement="exact", seed=3))
    np.testing.assert_array_equal(a.rewards, c.rewards)
    for i in range(a.theta.shape[0]):
        np.testing.assert_allclose(a.theta[i], c.theta[0], rtol=0, atol=1e-12)
    assert np.abs(c.theta).max() > 0.1


def test_agree_reward_with_exact_agreement_uses_the_global_reward():
    """Exact reward agreement: every module's R is the mean, so agree_error is 0."""
    a = train(RunConfig(episodes=50, learner="agree-reward", agreement="exact", seed=1))
    assert np.all(a.agree_error < 1e-12)
    m = train(RunConfig(episodes=50, learner="agree-reward", agreement="metropolis", rounds=2, seed=1))
    assert m.agree_error.max() > 0.01


@pytest.mark.parametrize("learner", ["centralized", "local", "agree-reward", "agree-all"])
def test_same_seed_same_run_other_seed_other_run(learner):
    cfg = RunConfig(episodes=60, learner=learner, seed=5, rounds=3)
    a, b = train(cfg), train(cfg)
    np.testing.assert_array_equal(a.theta, b.theta)
    np.testing.assert_array_equal(a.rewards, b.rewards)
    c = train(cfg.replace(seed=6))
    assert not np.array_equal(a.rewards, c.rewards)
    assert a.theta.shape == ((1 if learner == "centralized" else 15), 256, 9)


def test_centralized_learns_to_move_east():
    r = train(RunConfig(episodes=2000, learner="centralized", seed=0))
    assert r.rewards[-300:].mean() > r.rewards[:100].mean() + 1.5


def test_local_rewards_alone_learn_worse_than_pooled():
    cen = np.mean([train(RunConfig(episodes=1500, learner="centralized", seed=s)).rewards[-300:].mean()
                   for s in range(2)])
    loc = np.mean([train(RunConfig(episodes=1500, seed=s, learner="local")).rewards[-300:].mean()
                   for s in range(2)])
    assert cen > loc


def test_growth_stages_and_newcomers_start_from_the_mean_policy():
    cfg = RunConfig(shape="3x2", growth="2x2:40", episodes=100, learner="local", seed=2)
    r = train(cfg)
    assert r.n_modules.tolist() == [4] * 40 + [6] * 60
    assert r.theta.shape == (6, 256, 9)
    first = train(cfg.replace(shape="2x2", growth="", episodes=40))
    np.testing.assert_array_equal(r.rewards[:40], first.rewards)
    grown = grow_theta(first.theta, 6)
    np.testing.assert_array_equal(grown[:4], first.theta)
    np.testing.assert_allclose(grown[4], first.theta.mean(axis=0))
    np.testing.assert_allclose(grown[5], first.theta.mean(axis=0))


def test_frozen_rows_do_not_change():
    theta0 = np.zeros((1, 256, 9))
    frozen = np.zeros(256, bool)
    frozen[:128] = True
    theta0[0, :128, 3] = 1.0
    r = train(RunConfig(episodes=300, learner="centralized", seed=1), theta0=theta0, frozen=frozen)
    np.testing.assert_array_equal(r.theta[0, :128], theta0[0, :128])
    assert np.abs(r.theta[0, 128:]).max() > 0


def test_support_learning_uses_512_observations():
    r = train(RunConfig(episodes=30, learner="centralized", support="multihop", support_rule="no-overhang"))
    assert r.theta.shape == (1, 512, 9)


def test_policy_round_trip_and_bad_files(tmp_path):
    cfg = RunConfig(episodes=10, learner="local")
    r = train(cfg)
    save_policy(tmp_path / "p.npz", r.theta, cfg)
    theta, cfg2 = load_policy(tmp_path / "p.npz")
    np.testing.assert_array_equal(theta, r.theta)
    assert cfg2 == cfg
    (tmp_path / "bad.npz").write_bytes(b"not a zip")
    with pytest.raises(ValueError, match="not an srmr policy"):
        load_policy(tmp_path / "bad.npz")
    np.savez(tmp_path / "other.npz", x=np.zeros(3))
    with pytest.raises(ValueError, match="not an srmr policy"):
        load_policy(tmp_path / "other.npz")


@pytest.mark.parametrize("bad, match", [
    (dict(learner="tabular"), "learner"),
    (dict(agreement="gossip"), "agreement"),
    (dict(shape="5y3"), "shape"),
    (dict(growth="2x2"), "growth stage"),
    (dict(growth="9x9:10"), "more than the final"),
    (dict(growth="2x2:100", episodes=100), "not fewer"),
    (dict(support="2hop"), "support"),
    (dict(alpha=0.0), "alpha"),
])
def test_bad_config_is_refused(bad, match):
    with pytest.raises(ValueError, match=match):
        RunConfig(**bad)


def test_async_mode_changes_nothing_for_learners_that_do_not_agree():
    for learner in ("centralized", "local"):
        cfg = RunConfig(learner=learner, episodes=30, steps=10, seed=3)
        np.testing.assert_array_equal(train(cfg.replace(mode="async", agree_delay="exp:2ms")).theta, train(cfg).theta)


def test_free_activation_is_refused_in_process():
    with pytest.raises(ValueError, match="wall-clock"):
        train(RunConfig(activation="free", episodes=1))


@pytest.mark.parametrize("n", [1, 2, 15, 16, 17, 100, 1000])
def test_turn_order_sort_matches_numpy_stable_argsort(n):
    from srmr_actors.engine.blocks import _stable_argsort
    from world import turn_order

    rng = np.random.default_rng(n)
    for u in (rng.random(n), np.round(rng.random(n), 1)):  # the second has many ties
        order, tmp = np.empty(n, np.int64), np.empty(n, np.int64)
        _stable_argsort(u, order, tmp)
        np.testing.assert_array_equal(order, turn_order(u))
