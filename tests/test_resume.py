"""Kill a run mid-way with SIGKILL, resume it, and end with the θ of a run that was never interrupted."""

import contextlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from srmr_actors.engine.checkpoint import CHECKPOINT, load_state
from srmr_actors.policy import load_policy

pytestmark = pytest.mark.timeout(600)
SRMR = [sys.executable, "-m", "tools.cli"]
ROOT = Path(__file__).resolve().parents[1]
LEARN = ["learn", "--shape", "3x2", "--episodes", "60000", "--steps", "12", "--learner", "agree-all",
         "--rounds", "2", "--alpha", "0.02", "--seed", "5", "--checkpoint-every", "3000", "--quiet"]


def srmr(*args, timeout=400):
    return subprocess.run([*SRMR, *args], cwd=ROOT, capture_output=True, text=True, timeout=timeout)


def _kill_after_checkpoint(args: list[str], checkpoint: Path, at_least: int) -> int:
    """Start the command, SIGKILL it once its checkpoint holds ``at_least`` episodes; the episode it had."""
    proc = subprocess.Popen([*SRMR, *args], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 300
        while time.monotonic() < deadline and proc.poll() is None:
            if checkpoint.exists():
                try:
                    done = load_state(checkpoint).done
                except ValueError:  # being replaced right now
                    done = 0
                if done >= at_least:
                    os.kill(proc.pid, signal.SIGKILL)
                    proc.wait(30)
                    return done
            time.sleep(0.05)
        raise AssertionError(f"no checkpoint of {at_least} episodes: {proc.communicate(timeout=30)[1][-2000:]}")
    finally:
        proc.kill()


def test_learn_killed_and_resumed_ends_with_the_uninterrupted_theta(tmp_path):
    ref = srmr(*LEARN, "--out", str(tmp_path / "ref"))
    assert ref.returncode == 0, ref.stderr
    out = tmp_path / "killed"
    done = _kill_after_checkpoint([*LEARN, "--out", str(out)], out / CHECKPOINT, 9000)
    assert 9000 <= done < 60000
    assert not (out / "policy.npz").exists(), "killed before the end, yet a final policy?"
    resumed = srmr("learn", "--resume", str(out), "--quiet")
    assert resumed.returncode == 0, resumed.stderr
    expect, _ = load_policy(tmp_path / "ref" / "policy.npz")
    theta, _ = load_policy(out / "policy.npz")
    assert np.array_equal(theta, expect)
    assert (out / "metrics.csv").read_text() == (tmp_path / "ref" / "metrics.csv").read_text()
    blocks = (out / "theta_agreement.csv").read_text()  # the theta figures per block, carried over the resume
    assert blocks == (tmp_path / "ref" / "theta_agreement.csv").read_text() and len(blocks.splitlines()) == 61
    assert not (out / CHECKPOINT).exists() and not list(out.rglob("*.tmp"))


def test_resume_without_a_checkpoint_is_one_line(tmp_path):
    p = srmr("learn", "--resume", str(tmp_path), "--quiet", timeout=60)
    assert p.returncode != 0 and "no checkpoint" in p.stderr and len(p.stderr.strip().splitlines()) == 1


RUN = ["--shape", "3x2", "--episodes", "400", "--steps", "6", "--learner", "agree-all", "--agreement", "metropolis",
       "--rounds", "2", "--alpha", "0.05", "--seed", "3", "--module-count", "agreed"]
"""With the module count agreed, the modules' count shares are resumed too (the run would differ without)."""


def test_run_killed_whole_and_resumed_ends_with_the_uninterrupted_theta(tmp_path):
    out = tmp_path / "killed"
    proc = subprocess.Popen([*SRMR, "run", *RUN, "--checkpoint-every", "20", "--quiet", "--out", str(out)], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        deadline = time.monotonic() + 240
        done = 0
        while time.monotonic() < deadline and proc.poll() is None and done < 100:
            time.sleep(0.05)
            world = out / "world.json"
            try:
                done = json.loads(world.read_text())["episodes_done"] if world.exists() else 0
            except (ValueError, KeyError):
                done = 0
        assert done >= 100 and proc.poll() is None, "the run did not get far enough to be killed mid-way"
        os.killpg(proc.pid, signal.SIGKILL)  # the launcher and every part at once
        proc.wait(30)
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
    killed_at = json.loads((out / "world.json").read_text())["episodes_done"]
    assert killed_at < 400
    resumed = srmr("run", "--resume", str(out), "--quiet")
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    learn = srmr("learn", *RUN, "--out", str(tmp_path / "learn"), "--quiet")
    assert learn.returncode == 0, learn.stderr
    expect, _ = load_policy(tmp_path / "learn" / "policy.npz")
    theta, _ = load_policy(out / "policy.npz")
    assert np.array_equal(theta, expect)
    rows = (out / "metrics.csv").read_text().splitlines()[1:]
    assert [int(r.split(",")[0]) for r in rows] == list(range(1, 401))
    learned = [r.split(",")[1] for r in (tmp_path / "learn" / "metrics.csv").read_text().splitlines()[1:]]
    assert [r.split(",")[1] for r in rows] == learned
    header = (out / "metrics.csv").read_text().splitlines()[0].split(",")
    counts = [header.index("module_messages"), header.index("agree_messages")]
    assert len({tuple(r.split(",")[k] for k in counts) for r in rows}) == 1  # per episode, across the resume
    assert json.loads((out / "config.json").read_text())["resumed_from_episode"] <= killed_at
    assert not list(out.rglob("*.tmp"))


TRIAL = ("import json; from srmr_actors.config import RunConfig; from srmr_actors.actors.launcher import learn_over_zenoh; "
         "learn_over_zenoh(RunConfig.from_dict(json.loads({cfg!r})), {out!r})")


def test_actor_trial_cut_short_goes_on_from_its_checkpoint(tmp_path):
    """An experiment's trial over Zenoh killed mid-way resumes from its checkpoint, and counts the
    earlier sitting's wall time, when run again with the same setup."""
    from srmr_actors.actors.launcher import RunFailed, learn_over_zenoh, resumable_episodes
    from srmr_actors.config import RunConfig
    from srmr_actors.files import read_csv_rows

    cfg = RunConfig(shape="3x2", episodes=300, steps=6, learner="agree-all", agreement="metropolis", rounds=2,
                    alpha=0.05, seed=3)
    out = tmp_path / "trial-000-run"
    code = TRIAL.format(cfg=cfg.to_json(), out=str(out))
    proc = subprocess.Popen([sys.executable, "-c", code], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        deadline = time.monotonic() + 240
        done = 0
        while time.monotonic() < deadline and proc.poll() is None and done < 40:
            time.sleep(0.05)
            done = len(read_csv_rows(out / "metrics.csv")) if (out / "metrics.csv").exists() else 0
        assert done >= 40 and proc.poll() is None, "the trial did not get far enough to be killed mid-way"
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(30)
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
    before = read_csv_rows(out / "metrics.csv")
    assert len(before) < 300
    with pytest.raises(RunFailed, match="another setup"):
        learn_over_zenoh(cfg.replace(seed=4), out)
    ticks = []
    will_resume_at = resumable_episodes(out)
    result = learn_over_zenoh(cfg, out, progress=ticks.append)
    assert not result.failure and len(result.rewards) == 300
    resumed_at = result.world["resumed_from_episode"]
    assert 10 <= resumed_at <= len(before) and resumed_at == will_resume_at  # went on, did not start over
    assert sum(ticks) == 300 - resumed_at  # progress counts this sitting's episodes only
    earlier = sum(float(r["wall_s"]) for r in before[:resumed_at])
    assert result.world["resumed_s"] == pytest.approx(earlier, rel=1e-6)
    after = read_csv_rows(out / "metrics.csv")
    assert [r["reward"] for r in after[:resumed_at]] == [r["reward"] for r in before[:resumed_at]]


@pytest.mark.parametrize("stored", ["as-written", "before-a-field-existed"])
def test_an_actor_trial_with_many_episodes_but_no_usable_checkpoint_is_refused_not_restarted(tmp_path, stored):
    """Starting over would delete its episodes (a half-copied or damaged trial): say so, touch nothing.
    A trial stored before a config field existed is still the same setup (that field at its default)."""
    from srmr_actors.actors.launcher import RunFailed, learn_over_zenoh
    from srmr_actors.config import RunConfig
    from srmr_actors.files import write_csv, write_json

    cfg = RunConfig(shape="3x2", episodes=300, steps=6, learner="agree-all", agreement="metropolis", rounds=2,
                    alpha=0.05, seed=3)
    out = tmp_path / "trial-000-run"
    config = cfg.to_dict()
    if stored == "before-a-field-existed":
        del config["agree_eps"]
    write_json(out / "trial.json", {"config": config, "delay": "0", "loss": 0.0, "procs": 2})
    write_csv(out / "metrics.csv", {"episode": list(range(1, 101)), "reward": [1.0] * 100, "wall_s": [0.1] * 100})
    (out / "checkpoints").mkdir()
    (out / "checkpoints" / "world-00000100.json").write_text("{}")  # its modules' checkpoints are missing
    before = sorted(p.relative_to(out) for p in out.rglob("*"))
    with pytest.raises(RunFailed, match="metrics.csv holds 100 episodes: not starting over"):
        learn_over_zenoh(cfg, out)
    assert sorted(p.relative_to(out) for p in out.rglob("*")) == before
