"""Experiments on a Dask distributed cluster (docs/DESIGN.md §7): real schedulers and workers.

Each trial runs on a worker in a directory of its own, so its records must land here as a local
run writes them (in-process trials bit for bit); a worker killed mid-trial must not stop the
experiment, and its trial must go on from the checkpoint it shipped, not from episode 0."""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from processes import in_group, stop_groups

from srmr_actors.actors.launcher import resumable_episodes
from srmr_actors.config import RunConfig
from srmr_actors.engine.blocks import train
from srmr_actors.experiments import plan_experiment, run_experiment
from srmr_actors.experiments.base import Scale

pytest.importorskip("distributed", reason="the cluster extra (pip install -e '.[cluster]') is not installed")
pytestmark = pytest.mark.timeout(420)

ROOT = Path(__file__).resolve().parent.parent
PORT = 8786  # every lab host is a fresh namespace: the port is free there
UNCOMPARED = ("wall_time_s", "finished", "code")
"""A record's fields that say when and with what code it ran, not what it learned."""


def _python(args: list[str], log: Path, cwd: Path) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    with log.open("wb") as out:
        return subprocess.Popen([sys.executable, *args], stdout=out, stderr=subprocess.STDOUT, env=env, cwd=cwd,
                                start_new_session=True)


@contextlib.contextmanager
def _cluster(home: Path, workers: list[list[str]]) -> Iterator[tuple[str, list[subprocess.Popen]]]:
    """A scheduler on 127.0.0.1 and one-thread workers (each given its extra arguments), each started from a
    directory of its own under ``home``."""
    procs: list[subprocess.Popen] = []
    file = home / "scheduler.json"
    try:
        procs.append(_python(["-m", "distributed.cli.dask_scheduler", "--host", "127.0.0.1", "--port", "0",
                              "--no-dashboard", "--scheduler-file", str(file)], home / "scheduler.log", home))
        deadline = time.monotonic() + 60
        while not file.is_file() and time.monotonic() < deadline:
            time.sleep(0.2)
        address = json.loads(file.read_text())["address"]
        for k, extra in enumerate(workers):
            name = f"w{k + 1}"
            (home / name).mkdir()
            procs.append(_python(["-m", "distributed.cli.dask_worker", address, "--nthreads", "1", "--no-dashboard",
                                  "--local-directory", str(home / name), *extra], home / f"{name}.log", home / name))
        yield address, procs[1:]
    finally:
        stop_groups(procs)


@pytest.fixture
def local_cluster(tmp_path) -> Iterator[tuple[str, list[subprocess.Popen]]]:
    """Two workers."""
    with _cluster(tmp_path, [[], []]) as cluster:
        yield cluster


def _running_the_trial(workers: list[subprocess.Popen]) -> subprocess.Popen | None:
    """The worker whose process group holds a trial's child process."""
    for worker in workers:
        for pid in in_group(worker.pid):
            try:
                if b"srmr_actors.cluster.child" in Path(f"/proc/{pid}/cmdline").read_bytes():
                    return worker
            except OSError:
                pass
    return None


def test_a_trial_whose_worker_is_killed_goes_on_from_its_checkpoint_on_another(local_cluster, tmp_path):
    address, workers = local_cluster
    scale = Scale("tiny", episodes=60, trials=1, steps=12, curve_points=10)
    plan = plan_experiment("compare-learners", out=tmp_path / "exp", scale=scale)
    plan = dataclasses.replace(plan, trials=tuple(t for t in plan.trials if t.condition.key == "zenoh-async"))
    episodes = plan.trials[0].config.episodes
    counts: list[tuple[float, int]] = []
    outcome: list = []

    def experiment() -> None:
        try:
            outcome.append(run_experiment(plan, progress=lambda n: counts.append((time.monotonic(), n)),
                                          cluster=address))
        except BaseException as exc:
            outcome.append(exc)

    thread = threading.Thread(target=experiment, daemon=True)
    thread.start()
    run_dir = tmp_path / "exp" / "zenoh-async" / "trial-000-run"
    deadline = time.monotonic() + 180
    while not (shipped := resumable_episodes(run_dir)) and time.monotonic() < deadline and thread.is_alive():
        time.sleep(0.2)
    victim = _running_the_trial(workers)
    assert shipped > 0 and victim is not None, "no checkpoint came back from the running trial"
    os.killpg(victim.pid, signal.SIGKILL)
    killed = time.monotonic()
    thread.join(300)
    assert not thread.is_alive() and outcome and isinstance(outcome[0], list), outcome
    assert len(outcome[0]) == 1, [(r.condition, r.index) for r in outcome[0]]
    [record] = outcome[0]
    assert record.config["episodes"] == episodes and len(record.displacement) == record.test_runs
    assert (tmp_path / "exp" / "zenoh-async" / "trial-000.json").is_file()
    learned_after = sum(n for t, n in counts if t > killed + 2.0)  # the second sitting's episodes
    assert 0 < learned_after <= episodes - shipped, (learned_after, shipped)
    rows = (run_dir / "metrics.csv").read_text().splitlines()[1:]
    assert [int(r.split(",")[0]) for r in rows] == list(range(1, episodes + 1))


def _records(out: Path, keys: set[str]) -> dict[str, tuple[dict, dict]]:
    """Per condition: the trial's record without its timing fields, and its policy's arrays."""
    found = {}
    for key in keys:
        record = json.loads((out / key / "trial-000.json").read_text())
        with np.load(out / key / "trial-000.npz") as policy:
            found[key] = ({k: v for k, v in record.items() if k not in UNCOMPARED},
                          {name: policy[name] for name in policy.files})
    return found


def test_an_experiment_on_a_cluster_of_namespaced_hosts_lands_what_a_local_run_writes(lab, tmp_path):
    """Scheduler, two workers and the client each on a host of its own; nothing shares a directory
    with the client but through the cluster's messages (the workers write only their own)."""
    hosts = {h: lab.host(h) for h in ("s", "a", "b", "c")}
    scheduler = f"tcp://{hosts['s']}:{PORT}"
    lab.start("s", ["-m", "distributed.cli.dask_scheduler", "--host", hosts["s"], "--port", str(PORT),
                    "--no-dashboard"], tmp_path / "scheduler.log")
    for h in ("a", "b"):
        lab.start(h, ["-m", "distributed.cli.dask_worker", scheduler, "--host", hosts[h], "--nthreads", "1",
                      "--no-dashboard", "--local-directory", str(tmp_path / f"worker-{h}")], tmp_path / f"{h}.log")
    out = tmp_path / "cluster"
    client = lab.start("c", ["-m", "tools.cli", "experiment", "compare-learners", "--scale", "tiny",
                             "--cluster", scheduler, "--out", str(out), "--quiet"], tmp_path / "client.log")
    learner = lab.start("c", ["-m", "tools.cli", "learn", "--shape", "4x3", "--episodes", "30", "--steps", "12",
                              "--trials", "2", "--cluster", scheduler, "--out", str(tmp_path / "learn"), "--quiet"],
                        tmp_path / "learn.log")
    plan = plan_experiment("compare-learners", out=tmp_path / "local", scale="tiny")
    in_process = {t.condition.key for t in plan.trials if t.condition.tags.get("engine") != "actors"}
    run_experiment(dataclasses.replace(plan, trials=tuple(t for t in plan.trials if t.condition.key in in_process)),
                   procs=1)
    for proc, log in ((client, "client.log"), (learner, "learn.log")):
        assert proc.wait(300) == 0, (tmp_path / log).read_text()[-3000:]
    here, there = _records(tmp_path / "local", in_process), _records(out, in_process)
    for key in sorted(in_process):
        assert here[key][0] == there[key][0], key
        assert all(np.array_equal(here[key][1][name], there[key][1][name]) for name in here[key][1]), key
    zenoh = json.loads((out / "zenoh-async" / "trial-000.json").read_text())
    [zenoh_trial] = [t for t in plan.trials if t.condition.key == "zenoh-async"]
    assert zenoh["config"]["episodes"] == zenoh_trial.config.episodes and zenoh["test_runs"] == 10
    assert (out / "zenoh-async" / "trial-000-run" / "metrics.csv").is_file()
    session = json.loads((out / "sessions.json").read_text())[-1]
    assert session["cluster"] == scheduler and session["procs"] is None and session["trials_run"] == 10
    assert f"Wall time on the Dask cluster at {scheduler}" in (out / "report.md").read_text()
    for k in range(2):
        with np.load(tmp_path / "learn" / "trials" / f"trial-{k:03d}" / "policy.npz") as policy:
            theta = policy["theta"]
        expected = train(RunConfig(shape="4x3", episodes=30, steps=12, seed=k)).theta
        assert np.array_equal(theta, expected), f"trial {k} differs from the in-process engine's"


def test_a_bundle_naming_a_place_outside_its_directory_writes_nothing(tmp_path):
    from srmr_actors.cluster.bundle import pack, unpack

    for name in ("../escaped", str(tmp_path / "escaped"), "a/../../escaped"):
        with pytest.raises(ValueError, match="outside its directory"):
            unpack({"fine.txt": b"x", name: b"y"}, tmp_path / "d")
        assert not (tmp_path / "d").exists() and not (tmp_path / "escaped").exists()
    unpack({"a/b.txt": b"x", "c.txt": b"y"}, tmp_path / "d")
    assert pack(tmp_path / "d") == {"a/b.txt": b"x", "c.txt": b"y"}


def test_workers_that_run_other_code_are_refused_before_anything_is_written(tmp_path):
    """A record names the code that produced it, so a worker of another version must stop the command before
    the experiment's directory exists."""
    other = tmp_path / "other_version.py"
    other.write_text("import srmr_actors.provenance as p\np.code_version = lambda: 'srmr 0.0.0 (git 0000000000)'\n")
    with _cluster(tmp_path, [["--preload", str(other)]]) as (address, _):
        done = subprocess.run([sys.executable, "-m", "tools.cli", "experiment", "stuck-table", "--scale", "tiny",
                               "--cluster", address, "--out", str(tmp_path / "st")],
                              capture_output=True, text=True, cwd=ROOT, timeout=180)
    assert done.returncode != 0
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "runs srmr 0.0.0 (git 0000000000)" in lines[0], done.stderr
    assert not (tmp_path / "st").exists()
