"""The forged messages that once stopped, wedged or poisoned a run: each is refused and counted, and
the run learns what it learns undisturbed (docs/DESIGN.md §5, §9)."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from srmr_actors.actors.launcher import run_actors
from srmr_actors.config import RunConfig
from srmr_actors.engine.blocks import train
from srmr_actors.transport.options import ActorOptions

pytestmark = pytest.mark.timeout(300)
HERE = Path(__file__).parent
CFG = RunConfig(shape="3x2", episodes=20, steps=12, learner="agree-all", agreement="metropolis", rounds=3, seed=11,
                alpha=0.05)


def _opts() -> ActorOptions:
    return ActorOptions.private(procs=2, startup_timeout=90, barrier_deadline=90, turn_deadline=30,
                                round_deadline=30)


def _attack(tmp_path: Path, attack: str, *, secure: bool, seconds: float = 150, cfg: RunConfig = CFG):
    opts = _opts()
    forger = subprocess.Popen([sys.executable, str(HERE / "forger.py"), opts.endpoint, opts.run, attack,
                               str(CFG.steps), str(seconds)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        result = run_actors(cfg, opts, tmp_path, secure=secure)
        out, err = forger.communicate(timeout=seconds + 60)
    finally:
        forger.kill()
    return result, out.strip(), err


@pytest.mark.parametrize("attack, where, kind, least", [
    ("future-obs", "module_rejects", "episode", 1),
    ("stranger-acts", "rejects", "sender", 1),
    ("huge-reward", "module_rejects", "range", 1),
    ("replay-ready", "rejects", "replay", 1),
    # module 0's own process refuses the copy; the other decodes (and refuses) it only in an episode
    # where one of its modules is module 0's neighbour: a process decodes only the values it mixes
    ("replay-agree", "module_rejects", "replay", 1),
], ids=["obs-ep-2**62", "acts-for-another-process", "reward-1e300", "replayed-seq-0-ready", "replayed-agreement-value"])
def test_a_forged_message_is_refused_counted_and_changes_nothing(tmp_path, attack, where, kind, least):
    """In a run without authentication (so the forger can reach it), the receivers' own checks. Batched
    answers come with snapshot turns, where the world takes each module's only from its own process."""
    cfg = CFG.replace(activation="snapshot") if attack == "stranger-acts" else CFG
    result, out, err = _attack(tmp_path, attack, secure=False, cfg=cfg)
    assert out == f"sent {attack}", (out, err)
    assert result.failure == "" and result.stop_reason == "finished"
    counts = f"world {result.world['rejects']}, modules {result.world['module_rejects']}"
    assert result.world[where][kind] >= least, counts
    assert np.array_equal(result.theta, train(cfg).theta)
    assert np.abs(result.theta).max() < 1e3


@pytest.mark.parametrize("attack", ["stop", "act"], ids=["world-ctl-stop", "forged-act"])
def test_a_forger_without_the_secret_never_reaches_an_authenticated_run(tmp_path, attack):
    """A stop or act with the right sender id is well formed; what keeps it out is authentication.
    (The same forger does reach an unauthenticated run: the tests above count its messages.)"""
    result, out, err = _attack(tmp_path, attack, secure=True, seconds=40)
    assert out == f"missed {attack}", (out, err)
    assert result.failure == "" and result.stop_reason == "finished"
    assert sum(result.world["rejects"].values()) + sum(result.world["module_rejects"].values()) == 0
    assert np.array_equal(result.theta, train(CFG).theta)
