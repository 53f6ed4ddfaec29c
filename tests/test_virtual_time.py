"""Asynchronous agreement in virtual time (srmr learn --mode async): what its delays, losses and
compute times change, and what they must not (docs/DESIGN.md §4)."""

import subprocess
import sys

import numpy as np
import pytest

from srmr_actors.config import RunConfig
from srmr_actors.engine.blocks import train
from srmr_actors.engine.checkpoint import load_state, save_state

ASYNC = RunConfig(shape="4x3", episodes=40, steps=20, learner="agree-all", rounds=5, theta_rounds=1, seed=5,
                  alpha=0.05, mode="async", agree_delay="exp:1ms", agree_loss=0.1)


def test_a_seed_gives_one_run_and_the_delay_scale_matters_once_rounds_take_time():
    theta = train(ASYNC).theta
    np.testing.assert_array_equal(train(ASYNC).theta, theta)
    assert not np.array_equal(train(ASYNC.replace(agree_delay="exp:20ms")).theta, theta)
    assert not np.array_equal(train(ASYNC.replace(seed=6)).theta, train(ASYNC.replace(seed=6, agree_loss=0.3)).theta)


def test_without_compute_time_only_the_ratios_of_delays_order_the_events():
    """Scaling every delay keeps the order of events when rounds take no time: the same theta."""
    free = ASYNC.replace(round_time="0")
    np.testing.assert_array_equal(train(free).theta, train(free.replace(agree_delay="exp:20ms")).theta)


def test_a_huge_staleness_never_waits_and_learns_otherwise_than_no_staleness():
    loose, strict = train(ASYNC.replace(staleness=100)).theta, train(ASYNC.replace(staleness=0)).theta
    assert not np.array_equal(loose, strict)
    assert np.isfinite(loose).all() and np.isfinite(strict).all()


@pytest.mark.parametrize("flags, says", [
    (["--delay", "2ms"], "async mode"),
    (["--mode", "async", "--delay", "soon"], "not a duration"),
    (["--mode", "async", "--round-time", "exp:0ms"], "mean of exp must be positive"),
])
def test_learn_refuses_virtual_time_it_cannot_use_in_one_line(tmp_path, flags, says):
    p = subprocess.run([sys.executable, "-m", "tools.cli", "learn", "--episodes", "5", "--out", str(tmp_path / "o"),
                        *flags], capture_output=True, text=True, timeout=120)
    assert p.returncode != 0 and says in p.stderr
    assert len(p.stderr.strip().splitlines()) == 1 and "Traceback" not in p.stderr
    assert not (tmp_path / "o").exists()


def test_a_trial_resumed_from_its_checkpoint_ends_as_one_never_interrupted(tmp_path):
    """Virtual time's draws are counter-based: a resumed trial has no stream of them to restore."""
    saved = []

    def keep(state):
        if not saved:
            save_state(tmp_path / "ckpt.npz", state)
            saved.append(state.done)

    whole = train(ASYNC, on_checkpoint=keep, checkpoint_every=15)
    resumed = train(ASYNC, resume=load_state(tmp_path / "ckpt.npz"), checkpoint_every=15)
    assert saved == [15]
    np.testing.assert_array_equal(resumed.theta, whole.theta)
    np.testing.assert_array_equal(resumed.rewards, whole.rewards)


def test_the_twin_records_how_stale_each_mixed_value_was_and_ks_compares_two_samples():
    """Staleness 0 waits for every neighbour's round k before mixing: nothing mixed is behind. A
    staleness bound of 2 with delays far above the round time mixes before anything came, mostly."""
    from srmr_actors.trace.calibration import ks_statistic, twin_agreement

    def twin_staleness(cfg):
        return twin_agreement(cfg)[0]

    base = RunConfig(shape="3x2", episodes=3, steps=6, learner="agree-all", rounds=4, seed=2, mode="async")
    waits = twin_staleness(base.replace(staleness=0, round_time="uniform:0.9ms:1.1ms"))
    assert waits.size > 0 and not waits.any()
    late = twin_staleness(base.replace(staleness=2, agree_delay="quantiles:50ms,60ms", round_time="1ms"))
    assert (late == -1).mean() > 0.5 and late.max() <= 2
    expect = max((late == -1).mean(), (late > 0).mean())  # the CDFs differ most below 0 or at 0
    assert ks_statistic(waits, waits) == 0.0 and ks_statistic(waits, late) == pytest.approx(expect)
    with pytest.raises(ValueError, match="sync"):
        twin_staleness(base.replace(mode="sync"))
