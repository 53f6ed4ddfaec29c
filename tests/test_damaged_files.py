"""Damaged, edited and cut files on the resume, merge and trace paths, and a disk that fills mid-run:
one line on stderr naming the cause, a non-zero exit, nothing lost; a damaged newest checkpoint falls
back to the newest intact one every part saved (docs/DESIGN.md §9)."""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import test_failures as failures

from srmr_actors.actors.launcher import split_ids
from srmr_actors.actors.resume import resume_point, save_world_checkpoint
from srmr_actors.config import RunConfig
from srmr_actors.files import module_part, read_csv_rows

pytestmark = pytest.mark.timeout(300)
SRMR = [sys.executable, "-m", "tools.cli"]
ROOT = Path(__file__).resolve().parents[1]
RUN = ["--shape", "3x2", "--steps", "6", "--rounds", "2", "--learner", "agree-all", "--agreement", "metropolis",
       "--alpha", "0.05", "--seed", "0"]
EPISODES = 120


def srmr(*args, timeout=240):
    return subprocess.run([*SRMR, *args], cwd=ROOT, capture_output=True, text=True, timeout=timeout)


def one_line_error(p: subprocess.CompletedProcess) -> str:
    """The single error line of a command that failed (warnings aside); fails the test otherwise."""
    assert p.returncode not in (0, None), p.stdout + p.stderr
    return failures.one_line_error(p.stderr)


def _episodes_done(out: Path) -> int:
    try:
        return json.loads((out / "world.json").read_text())["episodes_done"]
    except (OSError, ValueError, KeyError):
        return 0


def stopped_run(out: Path, at_least: int, *args: str, episodes: int = EPISODES, every: int = 10,
                timeout: float = 150) -> subprocess.CompletedProcess:
    """A 3x2 actor run checkpointing every ``every`` episodes, sent SIGTERM (as Ctrl-C) once world.json
    counts ``at_least`` episodes, or left to end by itself within ``timeout`` s; its whole process
    group is killed on the way out."""
    proc = subprocess.Popen([*SRMR, "run", *RUN, "--episodes", str(episodes), "--checkpoint-every", str(every),
                             "--quiet", "--out", str(out), *args], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline and proc.poll() is None and _episodes_done(out) < at_least:
            time.sleep(0.05)
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
        stdout, stderr = proc.communicate(timeout=60)
        return subprocess.CompletedProcess(proc.args, proc.returncode, stdout, stderr)
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)


def snapshot(out: Path) -> dict[str, bytes]:
    return {str(p.relative_to(out)): p.read_bytes() for p in sorted(out.rglob("*")) if p.is_file()}


def _cfg(out: Path) -> RunConfig:
    return RunConfig.from_dict(json.loads((out / "config.json").read_text())["config"])


def _blocks(out: Path) -> list[list[int]]:
    return split_ids(_cfg(out).n_modules, json.loads((out / "config.json").read_text())["options"]["procs"])


@pytest.fixture(scope="module")
def interrupted(tmp_path_factory) -> Path:
    """An actor run stopped after at least 40 of its 120 episodes, with two checkpoints per part."""
    out = tmp_path_factory.mktemp("interrupted") / "run"
    p = stopped_run(out, 40)
    assert p.returncode == 130 and _episodes_done(out) < EPISODES, p.stderr[-2000:]
    return out


def _copy(interrupted: Path, tmp_path: Path) -> Path:
    out = tmp_path / "run"
    shutil.copytree(interrupted, out)
    return out


def _flip(path: Path) -> None:
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF
    path.write_bytes(bytes(data))


def _cut(path: Path, keep: float = 0.5) -> None:
    path.write_bytes(path.read_bytes()[:int(path.stat().st_size * keep)])


@pytest.mark.procs
@pytest.mark.parametrize("part", ["modules", "world"])
def test_a_damaged_newest_checkpoint_falls_back_to_the_older_one_every_part_saved(interrupted, tmp_path, part):
    out = _copy(interrupted, tmp_path)
    newest = resume_point(out, _blocks(out), _cfg(out))
    block = _blocks(out)[0]
    victim = newest.modules[block[0]] if part == "modules" else newest.world
    (_flip if part == "modules" else _cut)(victim)
    before = read_csv_rows(out / "metrics.csv")
    p = srmr("run", "--resume", str(out), "--quiet")
    assert p.returncode == 0, p.stderr[-2000:]
    older = newest.episode - 10
    assert f"warning: resuming from episode {older}, not episode {newest.episode}: {victim} is damaged" in p.stderr
    after = read_csv_rows(out / "metrics.csv")
    assert [int(r["episode"]) for r in after] == list(range(1, EPISODES + 1))
    # the episodes played again from the older checkpoint are the ones played the first time
    assert [r["reward"] for r in after[:newest.episode]] == [r["reward"] for r in before[:newest.episode]]


@pytest.mark.procs
@pytest.mark.parametrize("damage", ["every-world-checkpoint", "metrics-cut", "config-seed-edited"])
def test_a_run_that_cannot_be_resumed_says_why_in_one_line_and_changes_nothing(interrupted, tmp_path, damage):
    out = _copy(interrupted, tmp_path)
    if damage == "every-world-checkpoint":
        for path in (out / "checkpoints").glob("world-*.json"):
            _flip(path)
        expect = "world-"
    elif damage == "metrics-cut":
        _cut(out / "metrics.csv", 0.3)
        expect = "metrics.csv holds"
    else:
        saved = json.loads((out / "config.json").read_text())
        saved["config"]["seed"] = 1
        (out / "config.json").write_text(json.dumps(saved))
        expect = "config.json no longer matches its checkpoints (seed 1 in config.json but 0 in the checkpoints)"
    before = snapshot(out)
    line = one_line_error(srmr("run", "--resume", str(out), "--quiet", timeout=120))
    assert expect in line and line.startswith("srmr run: error: resume: ")
    assert snapshot(out) == before


def test_a_part_that_stopped_keeps_the_checkpoint_every_part_saved_while_the_others_go_on(tmp_path):
    """A module process that stops checkpointing (its disk full, say) while the world goes on: the
    world's rotation keeps the last episode both saved, so the run can still be resumed."""
    cfg = RunConfig(shape="3x2", episodes=100, steps=6, learner="agree-all")
    blocks = split_ids(cfg.n_modules, 2)
    stuck, going = (tmp_path / "checkpoints" / module_part(ids) for ids in blocks)
    world = SimpleNamespace(cfg=cfg, rng=np.random.default_rng(0), module_sent={0: 1})
    (tmp_path / "checkpoints").mkdir()
    for ep in range(10, 60, 10):
        world.ep = ep
        save_world_checkpoint(tmp_path, world)
        for part in (going, stuck) if ep <= 20 else (going,):
            Path(f"{part}-{ep:08d}.npz").write_bytes(b"")  # only the names count for the rotation
    assert sorted(p.name for p in (tmp_path / "checkpoints").glob("world-*")) == \
        ["world-00000020.json", "world-00000040.json", "world-00000050.json"]


def test_merge_given_only_some_module_directories_is_one_line_and_writes_no_policy(tmp_path):
    cfg = RunConfig(shape="3x2", episodes=2, steps=6, learner="agree-all")
    out, mods = tmp_path / "world", tmp_path / "modules-0"
    (mods / "parts").mkdir(parents=True)
    out.mkdir()
    (out / "config.json").write_text(json.dumps({"config": cfg.to_dict()}))
    (out / "metrics.csv").write_text("episode,reward,wall_s\n1,0.5,0.1\n2,0.5,0.1\n")
    (out / "world.json").write_text(json.dumps({"episodes_done": 2, "module_rejects": 0, "rejects": {}}))
    ids = split_ids(cfg.n_modules, 2)[0]
    np.savez(mods / "parts" / f"{module_part(ids)}.npz", ids=np.array(ids), theta=np.zeros((len(ids), cfg.n_obs, 9)),
             episodes=np.array([2] * len(ids)), rejects=np.array("{}"))
    line = one_line_error(srmr("merge", str(out), str(mods), timeout=60))
    assert "no policy was saved for modules [3, 4, 5]" in line
    assert not (out / "policy.npz").exists()


def test_the_rejects_line_takes_a_world_json_whose_module_rejects_are_a_sum():
    from tools.run import rejects_line

    assert rejects_line({"rejects": {"episode": 1}, "module_rejects": 2}).startswith("rejected messages: 3 (")


def _interrupted_learn(out: Path) -> None:
    """An in-process trial of 30 episodes stopped at its checkpoint of episode 20, as Ctrl-C leaves it."""
    from srmr_actors.engine.blocks import train
    from srmr_actors.engine.checkpoint import CHECKPOINT, save_state
    from tools.results import write_config

    cfg = RunConfig(shape="3x2", episodes=30, steps=6, learner="agree-all", rounds=2, seed=0)
    out.mkdir(parents=True)
    train(cfg, on_checkpoint=lambda st: st.done == 20 and save_state(out / CHECKPOINT, st), checkpoint_every=10)
    write_config(out, cfg, seed=cfg.seed, engine="in-process")


@pytest.mark.parametrize("damage", ["checkpoint-flipped", "checkpoint-cut", "config-seed-edited"])
def test_learn_resume_of_a_damaged_or_edited_directory_is_one_line_and_changes_nothing(tmp_path, damage):
    from srmr_actors.engine.checkpoint import CHECKPOINT

    out = tmp_path / "learn"
    _interrupted_learn(out)
    if damage == "config-seed-edited":
        saved = json.loads((out / "config.json").read_text())
        saved["config"]["seed"] = 1
        (out / "config.json").write_text(json.dumps(saved))
        expect = "seed 1 in config.json but 0 in the checkpoints"
    else:
        (_flip if damage == "checkpoint-flipped" else _cut)(out / CHECKPOINT)
        expect = f"{out / CHECKPOINT}: not a readable checkpoint"
    before = snapshot(out)
    assert expect in one_line_error(srmr("learn", "--resume", str(out), "--quiet", timeout=120))
    assert snapshot(out) == before


@pytest.mark.parametrize("command", [["trace", "info"], ["replay", "--verify"], ["render"]])
@pytest.mark.parametrize("size", [10, 13, 16])
def test_a_trace_cut_inside_its_header_is_one_line(tmp_path, command, size):
    from srmr_actors.trace.writer import TraceWriter

    whole = tmp_path / "whole.mcap"
    with TraceWriter(whole, {"config": RunConfig(shape="3x1").to_json(), "options": "{}"}):
        pass
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(whole.read_bytes()[:size])
    line = one_line_error(srmr(*command, str(cut), timeout=60))
    assert f"{cut}: not a complete MCAP trace" in line


def _mounted_tmpfs(where: Path, size: str):
    where.mkdir()
    subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(where)], check=True,
                   capture_output=True)
    return where


@pytest.mark.procs
@pytest.mark.skipif(os.geteuid() != 0, reason="mounting a small tmpfs to fill needs root")
def test_a_disk_that_fills_mid_run_leaves_a_run_that_resumes_once_space_is_freed(tmp_path):
    disk = _mounted_tmpfs(tmp_path / "disk", "70m")  # the run needs 64 MiB free to start
    try:
        out, filler = disk / "run", disk / "filler"
        proc = subprocess.Popen([*SRMR, "run", *RUN, "--episodes", str(EPISODES), "--checkpoint-every", "5",
                                 "--quiet", "--out", str(out)], cwd=ROOT, stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True, start_new_session=True)
        try:
            deadline = time.monotonic() + 120
            while time.monotonic() < deadline and proc.poll() is None and _episodes_done(out) < 20:
                time.sleep(0.05)
            assert proc.poll() is None, "the run ended before the disk was filled"
            with open(filler, "wb") as f, contextlib.suppress(OSError):
                while True:
                    f.write(b"\0" * (1 << 20))
                    f.flush()
            stdout, stderr = proc.communicate(timeout=150)
        finally:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.pid, signal.SIGKILL)
        full = subprocess.CompletedProcess(proc.args, proc.returncode, stdout, stderr)
        assert "No space left on device" in one_line_error(full)
        kept = read_csv_rows(out / "metrics.csv")
        filler.unlink()
        p = srmr("run", "--resume", str(out), "--quiet")
        assert p.returncode == 0, p.stderr[-2000:]
        rows = read_csv_rows(out / "metrics.csv")
        assert [int(r["episode"]) for r in rows] == list(range(1, EPISODES + 1))
        resumed = json.loads((out / "config.json").read_text())["resumed_from_episode"]
        assert 20 <= resumed <= len(kept)
        assert [r["reward"] for r in rows[:resumed]] == [r["reward"] for r in kept[:resumed]]
    finally:
        subprocess.run(["umount", "-l", str(disk)], capture_output=True)
