"""Agreement among real module processes over Zenoh (docs/DESIGN.md §4): sync equals W^K x, robust push-sum is
exact under loss and delay, neighbours' averaging is not the mean."""

import uuid

import numpy as np
import pytest

from srmr_actors.actors.launcher import agreement_history, run_actors
from srmr_actors.config import RunConfig
from srmr_actors.learning.agreement import mixing_matrix
from srmr_actors.learning.convergence import convergence
from srmr_actors.transport.config import free_port
from srmr_actors.transport.options import ActorOptions
from world import shape_from_ascii

pytestmark = [pytest.mark.timeout(240), pytest.mark.procs]  # every test here starts processes or sessions

IRREGULAR = "#...\n#...\n####\n.#.."


def agree(tmp_path, cfg, values, **opts):
    o = ActorOptions(run=f"a{uuid.uuid4().hex[:10]}", endpoint=f"tcp/127.0.0.1:{free_port()}", procs=2,
                     round_deadline=0.5, startup_timeout=60).replace(**opts)
    run_actors(cfg, o, tmp_path, agree_values=values)
    return convergence(agreement_history(tmp_path), values), agreement_history(tmp_path)


@pytest.mark.parametrize("alg", ["neighbors", "metropolis", "pairwise"])
def test_sync_rounds_over_zenoh_equal_the_matrix_product(tmp_path, alg):
    cfg = RunConfig(shape="4x3", episodes=1, learner="agree-reward", agreement=alg, rounds=12, seed=2)
    x0 = np.random.default_rng(5).normal(size=12)
    _, hist = agree(tmp_path, cfg, x0, round_deadline=5.0)
    got = np.array([hist[(hist[:, 0] == i) & (hist[:, 1] == cfg.rounds), 3][0] for i in range(12)])
    pos = np.array(cfg.final_shape.cells)
    x = x0.copy()
    for k in range(cfg.rounds):
        x = mixing_matrix(alg, pos, k) @ x
    np.testing.assert_allclose(got, x, rtol=1e-13, atol=1e-13)


def test_robust_push_sum_is_exact_under_loss_and_random_delays(tmp_path):
    cfg = RunConfig(shape=IRREGULAR, episodes=1, learner="agree-reward", agreement="push-sum", mode="async",
                    rounds=300, seed=4)
    x0 = np.random.default_rng(1).normal(size=len(shape_from_ascii(IRREGULAR).cells))
    conv, _ = agree(tmp_path, cfg, x0, loss=0.2, delay="exp:1ms")
    assert conv.max_error[-1] < 1e-6
    assert conv.max_error[0] > 0.1


def test_neighbors_averaging_settles_away_from_the_mean_on_an_irregular_graph(tmp_path):
    cfg = RunConfig(shape=IRREGULAR, episodes=1, learner="agree-reward", agreement="neighbors", rounds=150, seed=4)
    x0 = np.zeros(len(shape_from_ascii(IRREGULAR).cells))
    x0[0] = 1.0
    conv, _ = agree(tmp_path, cfg, x0)
    assert conv.disagreement[-1] < 1e-6  # they agree ...
    assert conv.max_error[-1] > 1e-3     # ... on something other than the mean


def test_onehot_push_sum_counts_the_modules(tmp_path):
    cfg = RunConfig(shape="3x2", episodes=1, learner="agree-reward", agreement="push-sum", rounds=80, seed=1)
    x0 = np.zeros(6)
    x0[0] = 1.0
    _, hist = agree(tmp_path, cfg, x0)
    final = hist[hist[:, 1] == hist[:, 1].max(), 3]
    np.testing.assert_allclose(1.0 / final, 6.0, rtol=1e-6)


def test_async_agreement_learning_run_finishes_and_learns(tmp_path):
    cfg = RunConfig(shape="4x3", episodes=6, steps=12, learner="agree-all", agreement="push-sum", mode="async",
                    rounds=6, seed=3, alpha=0.05)
    o = ActorOptions(run=f"a{uuid.uuid4().hex[:10]}", endpoint=f"tcp/127.0.0.1:{free_port()}", procs=2,
                     delay="uniform:0ms:1ms", loss=0.1)
    result = run_actors(cfg, o, tmp_path)
    assert result.stop_reason == "finished" and len(result.rewards) == 6
    assert np.abs(result.theta).max() > 0


def test_async_theta_mixing_over_zenoh_pulls_the_policies_together(tmp_path):
    """Asynchronous robust push-sum on theta after each update, under delays and loss: the modules'
    tables end closer to each other than without the theta rounds (same seeds)."""
    cfg = RunConfig(shape="4x3", episodes=6, steps=12, learner="agree-all", agreement="push-sum", mode="async",
                    rounds=4, seed=3, alpha=0.05)
    spread = {}
    for m in (0, 8):
        o = ActorOptions(run=f"a{uuid.uuid4().hex[:10]}", endpoint=f"tcp/127.0.0.1:{free_port()}", procs=2,
                         delay="uniform:0ms:1ms", loss=0.1)
        result = run_actors(cfg.replace(theta_rounds=m), o, tmp_path / f"m{m}")
        assert result.stop_reason == "finished" and len(result.rewards) == 6
        spread[m] = float(np.abs(result.theta - result.theta.mean(axis=0)).mean())
    # measured 0.17-0.49 of it in 10 runs on a busy machine (at 3 rounds 0.3-0.79, once 0.88 in CI):
    # async rounds use what has arrived
    assert 0 < spread[8] < 0.8 * spread[0]
