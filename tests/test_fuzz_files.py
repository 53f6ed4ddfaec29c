"""Every kind of file srmr reads, cut, holed and flipped at random: its reader either gives back what
was written or refuses with one line of its own (ValueError), never another exception; and the
commands that read them say one line and exit non-zero (docs/DESIGN.md §9)."""

from __future__ import annotations

import contextlib
import io
import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from test_damaged_files import one_line_error, stopped_run

from srmr_actors.actors.launcher import split_ids
from srmr_actors.actors.metrics import read_metrics, read_records
from srmr_actors.actors.resume import read_modules_checkpoint, read_world_checkpoint, resume_point
from srmr_actors.config import RunConfig
from srmr_actors.engine.checkpoint import CHECKPOINT, load_state, save_state
from srmr_actors.policy import load_policy
from srmr_actors.trace.info import format_info, trace_info
from srmr_actors.trace.reader import read_trace

pytestmark = pytest.mark.timeout(300)
SRMR = [sys.executable, "-m", "tools.cli"]
ROOT = Path(__file__).resolve().parents[1]
SMALL = ["--shape", "3x2", "--steps", "6", "--rounds", "2", "--learner", "agree-all", "--alpha", "0.05", "--quiet"]
TOML = 'shape = "3x2"\nepisodes = 30\nsteps = 6\nlearner = "agree-all"\nsupport-rule = "no-overhang"\n'
FUZZ = settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])


def _run(*args: str) -> None:
    p = subprocess.run([*SRMR, *args], cwd=ROOT, capture_output=True, text=True, timeout=240)
    assert p.returncode == 0, p.stderr[-2000:]


@pytest.fixture(scope="module")
def originals(tmp_path_factory) -> dict[str, tuple[Path, str]]:
    """One intact file of every kind, as (its results directory, its path there), from tiny real runs:
    a trial of srmr learn, an in-process checkpoint, an actor run stopped after 3 or more episodes with
    a trace and a checkpoint per episode, a TOML config."""
    from srmr_actors.engine.blocks import train
    from tools.results import write_config

    root = tmp_path_factory.mktemp("originals")
    _run("learn", *SMALL, "--episodes", "30", "--out", str(root / "learn"))
    cfg = RunConfig(shape="3x2", episodes=30, steps=6, learner="agree-all", rounds=2)
    (root / "trial").mkdir()
    train(cfg, on_checkpoint=lambda st: st.done == 20 and save_state(root / "trial" / CHECKPOINT, st),
          checkpoint_every=10)
    write_config(root / "trial", cfg, seed=cfg.seed, engine="in-process")
    actors = root / "actors"
    p = stopped_run(actors, 3, "--trace", str(root / "run.mcap"), episodes=200, every=1)
    assert p.returncode == 130, p.stderr[-2000:]
    (root / "config.toml").write_text(TOML)
    ran = RunConfig.from_dict(json.loads((actors / "config.json").read_text())["config"])
    point = resume_point(actors, split_ids(ran.n_modules, 2), ran)
    return {"policy": (root / "learn", "policy.npz"), "in-process checkpoint": (root / "trial", CHECKPOINT),
            "world checkpoint": (actors, str(point.world.relative_to(actors))),
            "modules checkpoint": (actors, str(point.modules[0].relative_to(actors))),
            "actor config.json": (actors, "config.json"), "learn config.json": (root / "learn", "config.json"),
            "TOML config": (root, "config.toml"), "actor metrics.csv": (actors, "metrics.csv"),
            "learn metrics.csv": (root / "learn", "metrics.csv"), "trace": (root, "run.mcap")}


def damaged(data: bytes) -> st.SearchStrategy[bytes]:
    """``data`` cut short, with a hole, or with one byte changed."""
    n = len(data)
    cut = st.integers(0, n - 1).map(lambda k: data[:k])
    hole = st.tuples(st.integers(0, n - 1), st.integers(1, 64)).map(lambda t: data[:t[0]] + data[t[0] + t[1]:])
    flip = st.tuples(st.integers(0, n - 1), st.integers(1, 255)).map(
        lambda t: data[:t[0]] + bytes([data[t[0]] ^ t[1]]) + data[t[0] + 1:])
    return st.one_of(cut, hole, flip)


def _cli_config(path: Path, command: str) -> RunConfig:
    """The config ``srmr COMMAND --config PATH`` would run, read as the command line reads it."""
    from tools.cli import build_parser
    from tools.config_file import apply_config_file
    from tools.flags import config_from_args

    parser = build_parser()
    argv = [command, "--config", str(path)]
    with contextlib.redirect_stderr(io.StringIO()):  # a usage error prints one line and exits 2
        return config_from_args(apply_config_file(parser, argv, parser.parse_args(argv)))


def _read(kind: str, path: Path):
    """What the project's reader of ``kind`` makes of ``path`` (in a copy of its results directory)."""
    if kind == "policy":
        theta, cfg = load_policy(path)
        return theta.tobytes(), cfg
    if kind == "in-process checkpoint":
        s = load_state(path)
        return s.done, s.theta.tobytes(), s.rewards.tobytes(), s.world_rng, s.module_rngs
    if kind == "world checkpoint":
        return read_world_checkpoint(path, int(path.stem.rsplit("-", 1)[1]))
    if kind == "modules checkpoint":
        s = read_modules_checkpoint(path, split_ids(6, 2)[0], 256)
        return s.theta.tobytes(), s.decisions, s.rngs, s.shim, s.config
    if kind == "actor config.json":
        from tools.run import _resume

        cfg, _, point = _resume(path.parent)
        return cfg, point.episode
    if kind in ("learn config.json", "TOML config"):
        return _cli_config(path, "learn")
    if kind == "actor metrics.csv":
        records = read_records(path, None, 36)
        read_metrics(path.parent)
        return records
    if kind == "learn metrics.csv":
        from tools.compare import read_curves

        return read_curves(path.parent).rewards.tobytes()
    trace = read_trace(path)
    format_info(trace_info(trace))
    with contextlib.suppress(ValueError):  # a damaged config record is refused in one line, like a missing one
        trace.config  # noqa: B018 - reading it is the test
    return len(trace.messages), trace.options


STRICT = ("policy", "in-process checkpoint", "world checkpoint", "modules checkpoint")
"""Kinds that carry checksums (zip CRCs, the world checkpoint's SHA-256): damage never reads as valid."""


@pytest.mark.procs
@pytest.mark.parametrize("kind", ["policy", "in-process checkpoint", "world checkpoint", "modules checkpoint",
                                  "actor config.json", "learn config.json", "TOML config", "actor metrics.csv",
                                  "learn metrics.csv", "trace"])
@FUZZ
@given(data=st.data())
def test_a_damaged_file_reads_as_written_or_is_refused_in_one_line(originals, tmp_path_factory, kind, data):
    results, name = originals[kind]
    work = tmp_path_factory.getbasetemp() / "fuzz" / kind.replace(" ", "-")
    if not work.exists():
        shutil.copytree(results, work)
    path = work / name
    intact = path.read_bytes()
    expected = _read(kind, path)
    path.write_bytes(data.draw(damaged(intact)))
    try:
        got = _read(kind, path)
    except ValueError as exc:
        assert str(exc) and "\n" not in str(exc), repr(exc)
        return
    except SystemExit as exc:  # argparse's one-line usage error, as the command line prints it
        assert exc.code == 2
        return
    finally:
        path.write_bytes(intact)
    if kind in STRICT:
        assert all(np.array_equal(a, b) if isinstance(a, np.ndarray) else a == b
                   for a, b in zip(got if isinstance(got, tuple) else (got,), expected
                                   if isinstance(expected, tuple) else (expected,)))


@pytest.mark.procs
@pytest.mark.parametrize("kind, command", [
    ("policy", ["evaluate", "{file}", "--runs", "1"]),
    ("modules checkpoint", ["run", "--resume", "{dir}"]),
    ("actor config.json", ["run", "--resume", "{dir}"]),
    ("TOML config", ["learn", "--config", "{file}", "--out", "{dir}/out"]),
], ids=lambda v: v if isinstance(v, str) else v[0])
def test_each_command_that_reads_a_damaged_file_says_one_line(originals, tmp_path, kind, command):
    """Cut in half with a stray byte after (checkpoints: every one of the part's, so there is nothing
    to fall back to). The other kinds' commands: tests/test_damaged_files.py."""
    results, name = originals[kind]
    work = tmp_path / "work"
    shutil.copytree(results, work)
    target = work / name
    stem = target.name.rsplit("-", 1)[0]
    for path in target.parent.glob(f"{stem}-*") if kind in ("world checkpoint", "modules checkpoint") else [target]:
        data = path.read_bytes()
        path.write_bytes(data[:len(data) // 2] + b"\xff")
    before = {str(p): p.read_bytes() for p in work.rglob("*") if p.is_file()}
    p = subprocess.run([*SRMR, *(a.format(file=target, dir=work) for a in command)], cwd=ROOT,
                       capture_output=True, text=True, timeout=120)
    one_line_error(p)
    assert {str(p): p.read_bytes() for p in work.rglob("*") if p.is_file()} == before
