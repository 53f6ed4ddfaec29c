"""The in-process engine's lost agreement messages (``agree_loss``): robust push-sum in synchronous rounds."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from srmr_actors.config import RunConfig
from srmr_actors.engine.blocks import train
from srmr_actors.engine.checkpoint import load_state, save_state
from srmr_actors.learning.agreement import PUSH_SUM, agree_sync, neighbor_csr, robust_push_sum_sync
from srmr_actors.learning.learner import RobustPushSum
from srmr_actors.streams import lost_messages
from tools.run import check_actor_config
from world import shape_from_ascii

IRREGULAR = np.array(shape_from_ascii("#...\n#...\n####\n.#..").cells, dtype=np.int64)
ROOT = Path(__file__).resolve().parents[1]
RECT = np.array([(x, y) for y in range(3) for x in range(5)], dtype=np.int64)


def with_weight(x: np.ndarray) -> np.ndarray:
    return np.hstack([x, np.ones((len(x), 1))])


def robust(x: np.ndarray, pos: np.ndarray, lost: np.ndarray) -> np.ndarray:
    indptr, indices = neighbor_csr(pos)
    X = with_weight(x)
    robust_push_sum_sync(X, indptr, indices, lost)
    return X


def test_without_loss_it_is_push_sum():
    x = np.random.default_rng(0).normal(size=(len(RECT), 4))
    indptr, indices = neighbor_csr(RECT)
    X = with_weight(x)
    plain = agree_sync(X.copy(), indptr, indices, RECT, PUSH_SUM, 7, np.empty_like(X), np.empty(4))
    np.testing.assert_allclose(robust(x, RECT, np.zeros((7, len(RECT)), np.bool_)), plain, rtol=1e-12, atol=1e-12)


def test_it_computes_what_the_actors_robust_push_sum_computes_bit_for_bit():
    """Each module a RobustPushSum, all emitting before any absorbs, lost messages skipped."""
    rng = np.random.default_rng(1)
    x = rng.normal(size=(len(IRREGULAR), 3))
    lost = rng.random((9, len(IRREGULAR))) < 0.3
    indptr, indices = neighbor_csr(IRREGULAR)
    nbrs = [indices[indptr[i]:indptr[i + 1]] for i in range(len(IRREGULAR))]
    states = [RobustPushSum(x[i], len(nbrs[i])) for i in range(len(IRREGULAR))]
    for k in range(len(lost)):
        sent = [s.emit().copy() for s in states]
        for i, s in enumerate(states):
            for j in nbrs[i]:
                if not lost[k, j]:
                    s.absorb(int(j), k, sent[j])
    assert np.array_equal(robust(x, IRREGULAR, lost), np.array([s.x for s in states]))


def test_under_heavy_loss_it_still_reaches_the_exact_mean():
    """Running sums bring a lost message's mass with the next one; plain push-sum would lose it."""
    x = np.random.default_rng(2).normal(size=(len(IRREGULAR), 2))
    lost = np.random.default_rng(3).random((600, len(IRREGULAR))) < 0.4
    out = robust(x, IRREGULAR, lost)
    np.testing.assert_allclose(out[:, :-1] / out[:, -1:], np.broadcast_to(x.mean(axis=0), x.shape), atol=1e-9)


def test_no_mass_is_lost_once_a_round_gets_through():
    """After a round without loss every neighbour holds its neighbours' latest running sums, so the
    sums and weights add up to what the modules started with, whatever was lost before."""
    x = np.random.default_rng(4).normal(size=(len(RECT), 3))
    lost = np.random.default_rng(5).random((8, len(RECT))) < 0.5
    lost[-1] = False
    out = robust(x, RECT, lost)
    np.testing.assert_allclose(out.sum(axis=0), with_weight(x).sum(axis=0), rtol=1e-12)
    lost[-1, 3] = True  # module 3's last shares in flight: missing from the sums
    short = robust(x, RECT, lost)
    assert short[:, -1].sum() < len(RECT) - 1e-3


def test_lost_messages_are_drawn_per_episode_at_the_given_rate():
    cfg = RunConfig(learner="agree-all", agreement="push-sum", rounds=10, theta_rounds=1, agree_loss=0.1, seed=4)
    draws = np.stack([lost_messages(cfg, e, 15) for e in range(2000)])
    assert draws.shape == (2000, 11, 15)
    assert abs(draws.mean() - 0.1) < 0.005
    assert np.array_equal(lost_messages(cfg, 1234, 15), draws[1234])  # no state: an episode's draws are its own
    assert not np.array_equal(lost_messages(cfg.replace(seed=5), 1234, 15), draws[1234])
    assert lost_messages(cfg.replace(agree_loss=0.0), 3, 15).shape == (0, 15)


BASE = dict(shape="4x2", learner="agree-all", agreement="push-sum", rounds=4, theta_rounds=1,
            activation="snapshot", steps=12, alpha=0.02, seed=6)


def test_a_lossy_trial_resumed_from_a_checkpoint_ends_as_the_uninterrupted_one(tmp_path):
    cfg = RunConfig(**BASE, episodes=600, agree_loss=0.2)
    whole = train(cfg)
    saved = tmp_path / "checkpoint.npz"

    def save_first(state):
        if not saved.exists():
            save_state(saved, state)

    train(cfg, on_checkpoint=save_first, checkpoint_every=250)
    state = load_state(saved)
    resumed = train(cfg, resume=state)
    assert state.done == 250
    assert np.array_equal(resumed.theta, whole.theta)
    assert np.array_equal(resumed.rewards, whole.rewards)


def test_loss_changes_what_is_learned_and_the_agreement_error():
    plain = train(RunConfig(**BASE, episodes=300))
    lossy = train(RunConfig(**BASE, episodes=300, agree_loss=0.3))
    assert not np.array_equal(plain.theta, lossy.theta)
    assert lossy.agree_error.mean() > plain.agree_error.mean()


@pytest.mark.parametrize("bad, match", [
    (dict(agree_loss=1.0), r"\[0, 1\)"),
    (dict(agree_loss=-0.1), r"\[0, 1\)"),
    (dict(agree_loss=0.1, agreement="metropolis"), "push-sum"),
    (dict(agree_loss=0.1, learner="local", theta_rounds=0), "push-sum"),
    (dict(agree_loss=0.1, agree_eps=0.01), "epsilon"),
])
def test_loss_is_refused_where_it_is_not_modelled(bad, match):
    with pytest.raises(ValueError, match=match):
        RunConfig(**{**BASE, **bad})


def test_the_actor_engine_refuses_it_and_names_its_own_loss():
    with pytest.raises(ValueError, match="--loss"):
        check_actor_config(RunConfig(**BASE, agree_loss=0.1))


def _learn(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "tools.cli", "learn", *args, "--quiet"], cwd=ROOT,
                          capture_output=True, text=True, timeout=240)


@pytest.mark.procs
def test_srmr_learn_takes_the_loss_flag_into_the_config_and_refuses_it_for_other_algorithms(tmp_path):
    flags = ["--shape", "4x2", "--learner", "agree-all", "--agreement", "push-sum", "--episodes", "40", "--steps", "8"]
    ok = _learn(*flags, "--agree-loss", "0.1", "--out", str(tmp_path / "lossy"))
    assert ok.returncode == 0, ok.stderr
    assert json.loads((tmp_path / "lossy" / "config.json").read_text())["config"]["agree_loss"] == 0.1
    bad = _learn(*flags, "--agreement", "metropolis", "--agree-loss", "0.1", "--out", str(tmp_path / "bad"))
    assert bad.returncode != 0
    assert len(bad.stderr.strip().splitlines()) == 1 and "push-sum" in bad.stderr
    assert not (tmp_path / "bad").exists()
