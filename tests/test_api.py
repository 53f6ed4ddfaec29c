"""The Python API (``import srmr``) and the refusal of a local module that shadows ``world`` or ``tools``."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import srmr

ROOT = Path(__file__).resolve().parents[1]
OLD_TRACE = ROOT / "tests" / "data" / "old-format-trace.mcap"


def test_the_api_learns_evaluates_saves_and_reads_what_the_command_line_writes(tmp_path):
    assert all(hasattr(srmr, name) for name in srmr.__all__)
    cfg = srmr.RunConfig(shape="3x2", episodes=200, learner="agree-all", seed=2)
    result = srmr.learn(cfg)
    assert isinstance(result, srmr.TrainResult) and result.rewards.shape == (200,)
    again = srmr.learn(cfg)
    assert np.array_equal(result.theta, again.theta)  # seeded: the same θ
    report = srmr.evaluate(result.theta, cfg, runs=4, seed=1_000_000)
    assert isinstance(report, srmr.Evaluation) and report.displacement.shape == (4,)
    srmr.save_policy(tmp_path / "p.npz", result.theta, cfg)
    theta, loaded = srmr.load_policy(tmp_path / "p.npz")
    assert loaded == cfg and np.array_equal(theta, result.theta)
    toml = tmp_path / "c.toml"
    toml.write_text('shape = "3x2"\nepisodes = 200\nlearner = "agree-all"\nseed = 2\nprocs = 3\n')
    assert srmr.load_config(toml) == cfg
    toml.write_text('episdoes = 200\n')
    with pytest.raises(ValueError, match="unknown settings"):
        srmr.load_config(toml)
    trace = srmr.read_trace(OLD_TRACE)
    assert isinstance(trace, srmr.Trace) and len(trace.messages) == 14 and trace.config.shape == "2x1"
    env = srmr.parallel_env(shape="3x2", steps=3)
    assert len(env.reset(seed=0)[0]) == 6


def test_run_actors_keeps_what_it_is_given_and_refuses_a_taken_endpoint_with_run_failed(tmp_path):
    """A given endpoint is the one it tries (a missing run id or endpoint is fresh: tests/test_readme.py),
    and the refusal is a RunFailed with the one line, before anything is written."""
    import socket

    held = socket.socket()
    held.bind(("127.0.0.1", 0))
    held.listen()
    port = held.getsockname()[1]
    try:
        with pytest.raises(srmr.RunFailed, match=f"tcp/127.0.0.1:{port}: Address already in use") as failed:
            srmr.run_actors(srmr.RunConfig(shape="2x1", episodes=1),
                            srmr.ActorOptions(endpoint=f"tcp/127.0.0.1:{port}"), tmp_path / "out")
    finally:
        held.close()
    assert failed.value.files == () and failed.value.result is None and not (tmp_path / "out").exists()
    assert "\n" not in failed.value.reason


@pytest.mark.parametrize("shadow", ["world.py", "tools/__init__.py"])
def test_a_local_module_shadowing_world_or_tools_is_refused_with_its_path(tmp_path, shadow):
    (tmp_path / shadow).parent.mkdir(parents=True, exist_ok=True)
    (tmp_path / shadow).write_text("x = 1\n")
    p = subprocess.run([sys.executable, "-c", "import srmr"], cwd=tmp_path, capture_output=True, text=True,
                       timeout=60, env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"})
    assert p.returncode == 1
    name = shadow.split("/")[0].removesuffix(".py")
    assert f"ShadowedPackageError: 'import {name}' finds {tmp_path / shadow}" in p.stderr
    assert "shadows srmr's package" in p.stderr
    ok = subprocess.run([sys.executable, "-c", "import srmr"], cwd=ROOT, capture_output=True, text=True, timeout=60,
                        env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"})
    assert ok.returncode == 0, ok.stderr
