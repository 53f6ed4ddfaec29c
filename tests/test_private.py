"""Runs stay private: fresh run ids and ports, authenticated sessions, joining only the right world."""

import json
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import zenoh

from srmr_actors.actors.launcher import run_actors
from srmr_actors.config import RunConfig
from srmr_actors.policy import load_policy
from srmr_actors.transport import keys
from srmr_actors.transport.auth import Security, new_secret
from srmr_actors.transport.config import zenoh_config
from srmr_actors.transport.options import ActorOptions

pytestmark = pytest.mark.timeout(300)
SRMR = [sys.executable, "-m", "tools.cli"]
ROOT = Path(__file__).resolve().parents[1]
ARGS = ["--shape", "3x2", "--episodes", "4", "--steps", "6", "--learner", "agree-all", "--agreement", "metropolis",
        "--rounds", "2", "--alpha", "0.05", "--seed", "3"]


def test_two_default_runs_at_once_stay_apart_and_each_learns_what_learn_learns(tmp_path):
    runs = [subprocess.Popen([*SRMR, "run", *ARGS, "--out", str(tmp_path / name)], cwd=ROOT,
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for name in ("a", "b")]
    try:
        outs = [p.communicate(timeout=240) for p in runs]
    finally:
        for p in runs:
            p.kill()
    learn = subprocess.run([*SRMR, "learn", *ARGS, "--out", str(tmp_path / "learn"), "--quiet"], cwd=ROOT,
                           capture_output=True, text=True, timeout=240)
    assert learn.returncode == 0, learn.stderr
    expect, _ = load_policy(tmp_path / "learn" / "policy.npz")
    ids = set()
    for name, p, (out, err) in zip("ab", runs, outs):
        assert p.returncode == 0, err[-2000:]
        assert "rejected messages: 0" in out, out
        theta, _ = load_policy(tmp_path / name / "policy.npz")
        assert np.array_equal(theta, expect), f"run {name} learned another theta than srmr learn"
        saved = json.loads((tmp_path / name / "config.json").read_text())
        assert saved["run_id"] in out and saved["endpoint"] in out
        ids.add((saved["run_id"], saved["endpoint"]))
    assert len({i for i, _ in ids}) == 2 and len({e for _, e in ids}) == 2


def _peers_and_samples(endpoint: str, run: str, security: Security | None, seconds: float = 3.0):
    """What a session of an outsider (with or without credentials) reaches: peer ids, samples of the run."""
    got = []
    config = zenoh_config(connect=[endpoint])
    if security is not None:
        security.apply(config)
    with zenoh.open(config) as session:
        session.declare_subscriber(keys.all_keys(run), lambda s: got.append(str(s.key_expr)))
        time.sleep(seconds)
        return list(session.info.peers_zid()), got


@pytest.mark.parametrize("secure", [True, False], ids=["authenticated", "negative-control-open"])
def test_a_process_without_the_secret_cannot_open_a_session_to_a_launched_run(tmp_path, secure):
    cfg = RunConfig(shape="3x2", episodes=400, steps=6, learner="agree-all", rounds=2, seed=1)
    opts = ActorOptions.private(procs=1, startup_timeout=90)
    box = {}
    runner = threading.Thread(target=lambda: box.update(r=run_actors(cfg, opts, tmp_path, secure=secure,
                                                                     on_end=lambda ep, r: box.update(ep=ep))))
    runner.start()
    try:
        deadline = time.monotonic() + 120
        while "ep" not in box and time.monotonic() < deadline and runner.is_alive():
            time.sleep(0.1)
        assert "ep" in box, "the run did not start"
        peers, samples = _peers_and_samples(opts.endpoint, opts.run, None)
        wrong_peers, wrong_samples = _peers_and_samples(opts.endpoint, opts.run,
                                                        Security(new_secret(), "observer", opts.run))
    finally:
        runner.join(240)
    if secure:
        assert peers == [] and samples == [], "a session without the secret reached the run"
        assert wrong_peers == [] and wrong_samples == [], "a session with a wrong secret reached the run"
    else:  # the same outsider does reach an unauthenticated run: the check above can fail
        assert peers and samples
    assert box["r"].failure == "" and box["r"].stop_reason == "finished"


def _world(out: Path, args: list[str]) -> subprocess.Popen:
    return subprocess.Popen([*SRMR, "world", *args, "--out", str(out)], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def test_a_hand_started_world_refuses_a_taken_endpoint_with_one_line(tmp_path):
    import socket

    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        p = subprocess.run([*SRMR, "world", "--endpoint", f"tcp/127.0.0.1:{port}", "--out", str(tmp_path / "w")],
                           cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert p.returncode != 0
    lines = [line for line in p.stderr.splitlines() if not line.startswith("warning:")]
    assert len(lines) == 1 and "Traceback" not in p.stderr, p.stderr
    assert f"127.0.0.1:{port}" in lines[0] and "in use" in lines[0]


@pytest.mark.parametrize("module_args, reason", [
    (["--run-id", "other"], "serves run"),
    (["--seed", "5"], "another config"),
], ids=["wrong-run-id", "wrong-config"])
def test_a_module_process_joins_only_a_world_of_its_run_and_config(tmp_path, module_args, reason):
    from srmr_actors.transport.config import free_port

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    secret = tmp_path / "secret"
    common = ["--shape", "2x1", "--episodes", "2", "--steps", "3"]
    world = _world(tmp_path / "w", [*common, "--run-id", "mine", "--endpoint", endpoint, "--secret-file", str(secret),
                                    "--startup-timeout", "120"])
    try:
        deadline = time.monotonic() + 60
        while not secret.exists() and time.monotonic() < deadline:
            time.sleep(0.1)
        args = [*common, "--run-id", "mine", "--startup-timeout", "8", *module_args]
        p = subprocess.run([*SRMR, "modules", *args, "--ids", "0-1", "--endpoint", endpoint, "--secret-file",
                            str(secret), "--out", str(tmp_path / "m")], cwd=ROOT, capture_output=True, text=True,
                           timeout=120)
    finally:
        world.kill()
        world.communicate(timeout=30)
    assert p.returncode != 0
    assert len(p.stderr.strip().splitlines()) == 1 and "Traceback" not in p.stderr, p.stderr
    assert reason in p.stderr
    assert not (tmp_path / "m" / "parts").exists(), "a refused module process wrote policies"
