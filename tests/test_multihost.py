"""Runs spread over hosts (docs/DESIGN.md §5): Linux network namespaces stand in for the hosts.

The world runs on one host, the module processes on two others (ids 0-5 and 6-11), the router
(star topology) on a fourth; everything is started by hand with ``srmr world`` / ``srmr modules``
/ ``srmr router`` as docs/DEPLOY.md says, then ``srmr merge`` completes the results directory.
Sequential activation with sync agreement is bit-identical between the engines, so each run must
end with the θ ``srmr learn`` (the in-process engine) reaches for the same seed. Intruders on a
fifth host try to stop the run and to act for module 0; with ``--tls`` they must change nothing.
"""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
import time
import uuid
from pathlib import Path

import numpy as np
import pytest
from netns import Lab

from srmr_actors.config import RunConfig
from srmr_actors.engine.blocks import train
from srmr_actors.policy import load_policy
from srmr_actors.trace.reader import recording_summary
from srmr_actors.transport.certs import make_certs

pytestmark = pytest.mark.timeout(420)

HERE = Path(__file__).parent
CFG = RunConfig(shape="4x3", episodes=6, steps=12, learner="agree-all", agreement="metropolis", rounds=3,
                seed=11, alpha=0.05)
BLOCKS = ["0-5", "6-11"]
PORT = 7447  # every host is a fresh namespace: the port is free there
RUN_S = 300.0
"""Bound on one run, start to merge."""


def _config_flags(cfg: RunConfig) -> list[str]:
    return ["--shape", cfg.shape, "--episodes", str(cfg.episodes), "--steps", str(cfg.steps),
            "--learner", cfg.learner, "--agreement", cfg.agreement, "--rounds", str(cfg.rounds),
            "--seed", str(cfg.seed), "--alpha", str(cfg.alpha), "--activation", cfg.activation,
            "--mode", cfg.mode]


@pytest.fixture(scope="module")
def expected() -> np.ndarray:
    """θ of the in-process engine (what ``srmr learn`` runs) for CFG."""
    return train(CFG).theta


class SplitRun:
    """One run with the world, two module processes and (star) a router on separate hosts; with
    ``recorder``, a recorder on a host of its own that the module processes bootstrap through (the
    way docs/DEPLOY.md records a mesh from its first message)."""

    def __init__(self, lab: Lab, tmp: Path, *, router: bool, tls: bool, startup: float = 120.0,
                 recorder: bool = False, cfg: RunConfig = CFG) -> None:
        self.lab, self.tmp, self.router, self.cfg = lab, tmp, router, cfg
        self.log_of: dict[int, Path] = {}
        self.run_id = f"mh{uuid.uuid4().hex[:8]}"
        hosts = ("w", "a", "b", *(["r"] if router else []), *(["c"] if recorder else []))
        addresses = {h: lab.host(h) for h in hosts}
        self.address = addresses
        self.certs = tmp / "certs"
        if tls:
            make_certs(self.certs, [list(range(6)), list(range(6, 12))], sans=list(addresses.values()))
        self.world_endpoint = f"tcp/{addresses['w']}:{PORT}"
        bootstrap = self.world_endpoint
        self.net = ["--run-id", self.run_id, *(["--tls", str(self.certs)] if tls else [])]
        if router:
            self.net += ["--router", f"tcp/{addresses['r']}:{PORT}"]
            self.start("r", ["router", "--endpoint", f"tcp/{addresses['r']}:{PORT}", "--run-id", self.run_id,
                             *(["--tls", str(self.certs)] if tls else [])])
        deadlines = ["--startup-timeout", str(startup)]
        self.recorder = None
        if recorder and router:  # a client of the router: subscribed before the world says a word
            self.recorder = self._start_recorder()
        self.world = self.start("w", ["world", *_config_flags(cfg), *self.net, "--endpoint", self.world_endpoint,
                                      "--procs", "2", *deadlines, "--turn-deadline", "30", "--barrier-deadline",
                                      "60", "--out", str(tmp / "w")])
        if recorder:
            bootstrap = f"tcp/{addresses['c']}:{PORT}"
        if recorder and not router:  # subscribed and listening before the modules bootstrap through it
            self.recorder = self._start_recorder(["--listen", bootstrap])
        self.modules = [
            self.start(h, ["modules", "--ids", ids, *_config_flags(cfg), *self.net, "--endpoint",
                           bootstrap, *([] if router else ["--listen", f"tcp/{addresses[h]}:0"]),
                           *deadlines, "--round-deadline", "30", "--out", str(tmp / h)])
            for h, ids in zip(("a", "b"), BLOCKS)]

    def _start_recorder(self, extra: tuple[str, ...] | list[str] = ()) -> subprocess.Popen:
        proc = self.start("c", ["record", *self.net, "--endpoint", self.world_endpoint, *extra,
                                "--trace", str(self.tmp / "trace.mcap")])
        log, deadline = self.log_of[proc.pid], time.monotonic() + 60
        while "recording run" not in log.read_text() and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.1)
        assert "recording run" in log.read_text(), f"the recorder did not start\n{self.logs()}"
        return proc

    def start(self, host: str, args: list[str], script: str = "-m tools.cli") -> subprocess.Popen:
        log = self.tmp / f"{host}-{args[0]}-{len(self.lab.procs)}.log"
        proc = self.lab.start(host, [*script.split(), *args], log)
        self.log_of[proc.pid] = log
        return proc

    def logs(self) -> str:
        return "\n".join(f"--- {p.name}\n{p.read_text()[-3000:]}" for p in sorted(self.tmp.glob("*.log")))

    def finish(self) -> dict:
        """Wait (bounded) for the world and the modules, merge, and return world.json."""
        for proc in (self.world, *self.modules):
            try:
                proc.wait(RUN_S)
            except subprocess.TimeoutExpired:
                pytest.fail(f"a process of the run did not end within {RUN_S}s\n{self.logs()}")
        codes = [p.returncode for p in (self.world, *self.modules)]
        assert codes == [0, 0, 0], f"exit codes {codes}\n{self.logs()}"
        merge = subprocess.run([sys.executable, "-m", "tools.cli", "merge", str(self.tmp / "w"),
                                str(self.tmp / "a"), str(self.tmp / "b")], capture_output=True, text=True,
                               timeout=120, cwd=HERE.parent)
        assert merge.returncode == 0, merge.stderr
        return json.loads((self.tmp / "w" / "world.json").read_text())

    def theta(self) -> np.ndarray:
        theta, cfg = load_policy(self.tmp / "w" / "policy.npz")
        assert cfg == self.cfg
        return theta


@pytest.mark.parametrize("tls", [False, True], ids=["tcp", "tls"])
@pytest.mark.parametrize("router", [False, True], ids=["mesh", "router"])
def test_split_run_learns_what_the_in_process_engine_learns(lab, tmp_path, expected, router, tls):
    run = SplitRun(lab, tmp_path, router=router, tls=tls)
    world = run.finish()
    assert world["stop_reason"] == "finished" and world["episodes_done"] == CFG.episodes, run.logs()
    theta = run.theta()
    for i in range(CFG.n_modules):
        assert np.array_equal(theta[i], expected[i]), f"module {i} differs"
    assert (tmp_path / "w" / "learning_curve.png").is_file() and (tmp_path / "w" / "config.json").is_file()


@pytest.mark.parametrize("router", [False, True], ids=["mesh", "router"])
def test_a_recorder_on_its_own_host_records_every_message_of_a_tls_run(lab, tmp_path, expected, router):
    run = SplitRun(lab, tmp_path, router=router, tls=True, recorder=True)
    world = run.finish()
    assert world["stop_reason"] == "finished" and np.array_equal(run.theta(), expected), run.logs()
    run.recorder.wait(60)
    summary = recording_summary(tmp_path / "trace.mcap")
    assert run.recorder.returncode == 0 and summary, run.logs()
    assert summary["missing"] == 0 and summary["dropped_by_recorder"] == 0 and summary["undecodable"] == 0, summary
    kinds = {key.rsplit("/", 1)[-1] for key in summary["keys"]}
    assert {"ctl", "obs", "act", "reward", "agree", "stats"} <= kinds, kinds
    assert summary["messages"] > 1000, summary


def _intrude(run: SplitRun, mode: str, **extra: str) -> subprocess.Popen:
    """An intruder on a host of its own, attacking the world's endpoint (or the router) until the run has ended."""
    if "x" not in run.lab.hosts:
        run.lab.host("x")
    target = f"tcp/{run.address['r']}:{PORT}" if run.router else run.world_endpoint
    args = [mode, target, run.run_id, "--until", str(run.tmp / "ended"), *(["--star"] if run.router else [])]
    for name, value in extra.items():
        args += [f"--{name}", value]
    return run.start("x", args, script=str(HERE / "intruder.py"))


def _report(run: SplitRun, intruders: list[subprocess.Popen]) -> list[dict[str, int]]:
    """Each intruder's counts of messages of the run it heard and of messages it sent."""
    (run.tmp / "ended").touch()
    reports = []
    for proc in intruders:
        proc.wait(60)
        text = run.log_of[proc.pid].read_text()
        assert proc.returncode == 0, text
        reports.append({w[0]: int(w[1]) for w in map(str.split, text.splitlines()) if w[:1] in (["received"], ["sent"])})
    return reports


def _same_run(run: SplitRun, expected: np.ndarray) -> None:
    world = run.finish()
    assert world["stop_reason"] == "finished" and world["episodes_done"] == CFG.episodes, run.logs()
    assert np.array_equal(run.theta(), expected), "the intruder changed what the run learned"


@pytest.mark.parametrize("router", [False, True], ids=["mesh", "router"])
def test_a_host_without_the_runs_certificate_cannot_join(lab, tmp_path, expected, router):
    run = SplitRun(lab, tmp_path, router=router, tls=True)
    foreign = make_certs(tmp_path / "foreign", [list(range(12))], sans=list(run.address.values()))
    intruders = [_intrude(run, "plain"), _intrude(run, "foreign", certs=str(foreign.directory), role="world")]
    _same_run(run, expected)
    for report in _report(run, intruders):
        assert report["sent"] > 0 and report["received"] == 0, report


@pytest.mark.parametrize("router", [False, True], ids=["mesh", "router"])
def test_a_module_process_cannot_publish_another_modules_or_the_worlds_keys(lab, tmp_path, expected, router):
    """A process with the valid certificate of module process 6-11 is let in (it hears the run) but
    its world stop commands and module 0 actions are refused by the access control (at the router
    in a star). With the access control switched off, the same process stops the run."""
    run = SplitRun(lab, tmp_path, router=router, tls=True)
    rogue = _intrude(run, "insider", certs=str(run.certs), role="modules-6-11")
    _same_run(run, expected)
    (report,) = _report(run, [rogue])
    assert report["sent"] > 0 and report["received"] > 0, report


def test_without_tls_the_same_intruder_stops_the_run(lab, tmp_path):
    """The negative control: what the tests above keep out does harm when let in. The run is long
    (about a minute unharmed) so that the intruder, started after it, joins it while it runs."""
    cfg = dataclasses.replace(CFG, episodes=240)
    run = SplitRun(lab, tmp_path, router=False, tls=False, startup=20.0, cfg=cfg)
    intruder = _intrude(run, "plain")
    for proc in (run.world, *run.modules):
        proc.wait(RUN_S)
    (report,) = _report(run, [intruder])
    assert report["received"] > 0
    # stopped before the modules were ready (the world times out) or during the episodes
    world_json = tmp_path / "w" / "world.json"
    done = json.loads(world_json.read_text())["episodes_done"] if world_json.exists() else 0
    assert run.world.returncode != 0 or done < cfg.episodes, run.logs()
    stopped = [run.log_of[p.pid].read_text() for p in run.modules]
    assert any("error: intruder" in log for log in stopped), run.logs()
