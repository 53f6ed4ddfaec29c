"""Traces of real runs: real processes, real Zenoh sessions on free loopback ports (docs/DESIGN.md §6, §9).

One traced run (world + 3 module processes + the recorder) is shared by the tests that only read
its trace; every wait is bounded and every process is stopped by a fixture or a finally.
"""

from __future__ import annotations

import argparse
import asyncio
import csv
import json
import multiprocessing
import os
import select
import signal
import subprocess
import sys
import time
import uuid
from pathlib import Path

import jsonschema
import msgpack
import numpy as np
import pytest
from mcap.reader import make_reader

from srmr_actors.actors.launcher import run_actors
from srmr_actors.config import RunConfig
from srmr_actors.trace import DecoderFactory
from srmr_actors.trace.export import export_json
from srmr_actors.trace.info import trace_info
from srmr_actors.trace.reader import Trace, read_trace, recording_summary
from srmr_actors.trace.render import convergence, episode_frames
from srmr_actors.trace.replay import plan, replay
from srmr_actors.trace.verify import verify
from srmr_actors.trace.writer import TraceWriter
from srmr_actors.transport import keys
from srmr_actors.transport.bus import Bus
from srmr_actors.transport.codec import WORLD, decode
from srmr_actors.transport.config import free_port, zenoh_config
from srmr_actors.transport.messages import SCHEMAS
from srmr_actors.transport.options import ActorOptions

pytestmark = [pytest.mark.timeout(120), pytest.mark.procs]
ROOT = Path(__file__).resolve().parents[1]
SRMR = [sys.executable, "-m", "tools.cli"]
CFG = RunConfig(shape="4x3", episodes=4, steps=10, learner="agree-all", agreement="metropolis", rounds=3, seed=11)
WORLD_KINDS = ("ctl", "obs", "reward")


def _opts(**changes) -> ActorOptions:
    return ActorOptions(run=f"t{uuid.uuid4().hex[:10]}", endpoint=f"tcp/127.0.0.1:{free_port()}", procs=2,
                        startup_timeout=60, barrier_deadline=60).replace(**changes)


@pytest.fixture(scope="module")
def traced(tmp_path_factory):
    """A finished run with 3 module processes and its trace."""
    out = tmp_path_factory.mktemp("traced")
    opts = _opts(procs=3)
    result = run_actors(CFG, opts, out, trace=out / "run.mcap")
    assert result.stop_reason == "finished"
    return opts, out, out / "run.mcap", result


def _kind(key: str) -> str:
    return keys.parse(key)[1]


def test_trace_of_a_three_process_run_decodes_and_matches_the_run_counters_without_gaps(traced):
    opts, out, path, _ = traced
    counts: dict[str, int] = {}
    with path.open("rb") as f:
        reader = make_reader(f)
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            kind = _kind(channel.topic)
            assert schema.name == f"srmr.{kind}" and channel.message_encoding == "msgpack"
            m = decode(message.data, SCHEMAS[kind], run=opts.run, senders=range(WORLD, CFG.n_modules),
                       limits={"n_modules": CFG.n_modules})
            assert (message.publish_time, message.sequence) == (m.stamp, m.seq)
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
    assert RunConfig.from_dict(json.loads(meta["srmr.config"]["config"])) == CFG
    assert json.loads(meta["srmr.config"]["options"]) == opts.to_dict()
    world = json.loads((out / "world.json").read_text())
    rows = list(csv.DictReader((out / "metrics.csv").open()))
    assert sum(c for k, c in counts.items() if _kind(k) in WORLD_KINDS) == world["messages_sent"]
    per_episode = sum(int(r["module_messages"]) for r in rows)  # the ready reports come before episode 1
    assert sum(c for k, c in counts.items() if _kind(k) not in WORLD_KINDS) == per_episode + CFG.n_modules
    n, eps = CFG.n_modules, CFG.episodes
    for i in range(n):
        assert counts[keys.obs(opts.run, i)] == counts[keys.act(opts.run, i)] == eps * CFG.steps
        assert counts[keys.agree(opts.run, i)] == eps * (CFG.rounds + CFG.theta_rounds)  # K rounds, then θ rounds
        assert counts[keys.stats(opts.run, i)] == eps + 1  # the ready report, then one per episode
        assert counts[keys.reward(opts.run, i)] == eps
    assert counts[keys.world_ctl(opts.run)] == 2 * eps + 1
    summary = recording_summary(path)
    assert summary["keys"] == counts
    assert summary["missing"] == 0 and summary["dropped_by_recorder"] == 0 and summary["undecodable"] == 0
    assert trace_info(read_trace(path))["missing"] == 0


def test_the_standard_mcap_reader_decodes_every_message_of_a_fresh_trace_and_the_json_export_validates(
        traced, tmp_path):
    opts, _, path, _ = traced
    total = len(read_trace(path).messages)
    with path.open("rb") as f:
        decoded = [(schema, channel, message, doc) for schema, channel, message, doc
                   in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages(log_time_order=False)]
    assert len(decoded) == total
    for schema, channel, message, doc in decoded:
        wire = decode(message.data, SCHEMAS[_kind(channel.topic)], run=opts.run, senders=range(WORLD, CFG.n_modules),
                      limits={"n_modules": CFG.n_modules})
        assert doc == {"v": 1, **{k: getattr(wire, k) for k in ("run", "ep", "t", "src", "seq", "stamp")},
                       **{k: v.tolist() if isinstance(v, np.ndarray) else v for k, v in wire.body.items()}}
        jsonschema.validate(doc, json.loads(schema.data))
    out = tmp_path / "run.json.mcap"
    frames = CFG.episodes * (CFG.steps + 1)
    assert export_json(path, out, lattice=True) == {"written": total, "skipped": 0, "lattice": frames}
    seen = images = 0
    with out.open("rb") as f:
        for schema, channel, message in make_reader(f).iter_messages(log_time_order=False):
            assert channel.message_encoding == "json"
            if channel.topic == "/srmr/lattice":
                images += schema.name == "foxglove.CompressedImage"
            else:
                assert schema.name == f"srmr.{_kind(channel.topic)}"
                seen += 1
            jsonschema.validate(json.loads(message.data), json.loads(schema.data))
    assert (seen, images) == (total, frames)


def test_verify_is_identical_on_the_clean_trace(traced):
    trace = read_trace(traced[2])
    for actor in ("world", "m/0", "m/7", "m/11"):
        verdict = verify(trace, actor)
        assert verdict.identical, str(verdict)
        assert verdict.compared > 0
    assert verify(trace, "world").compared == json.loads((traced[1] / "world.json").read_text())["messages_sent"]


def _altered(trace: Trace, path: Path, key: str, ep: int, t: int, field: str, change) -> tuple[object, object]:
    """A copy of ``trace`` with one message's ``field`` changed; returns (old, new) values."""
    old = new = None
    with TraceWriter(path, trace.metadata["srmr.config"]) as w:
        for m in trace.messages:
            payload = m.payload
            doc = msgpack.unpackb(payload, raw=False)
            if m.key == key and (doc["ep"], doc["t"]) == (ep, t) and old is None:
                old, new = doc[field], change(doc[field])
                doc[field] = new
                payload = msgpack.packb(doc, use_bin_type=True)
            w.add(m.key, payload, m.log_ns)
    assert old is not None, f"no message on {key} at ({ep}, {t})"
    return old, new


def test_verify_names_the_first_divergence_when_one_recorded_message_is_altered(traced, tmp_path):
    opts, _, path, _ = traced
    trace = read_trace(path)
    obs_key = keys.obs(opts.run, 5)
    old, new = _altered(trace, tmp_path / "obs.mcap", obs_key, 2, 3, "obs", lambda v: (v + 1) % 256)
    verdict = verify(read_trace(tmp_path / "obs.mcap"), "world")
    d = verdict.divergence
    assert d is not None and (d.key, d.ep, d.t, d.field) == (obs_key, 2, 3, "obs")
    assert (d.recorded, d.replayed) == (repr(new), repr(old))

    act_key = keys.act(opts.run, 4)
    old, new = _altered(trace, tmp_path / "act.mcap", act_key, 1, 2, "a", lambda v: (v + 1) % 9)
    d = verify(read_trace(tmp_path / "act.mcap"), "m/4").divergence
    assert d is not None and (d.key, d.ep, d.t, d.field, d.recorded, d.replayed) == \
        (act_key, 1, 2, "a", repr(new), repr(old))
    assert verify(read_trace(tmp_path / "act.mcap"), "m/3").identical  # module 3's own outputs are intact

    p = subprocess.run([*SRMR, "replay", str(tmp_path / "obs.mcap"), "--verify"], cwd=ROOT, capture_output=True,
                       text=True, timeout=60, check=False)
    assert p.returncode == 1, p.stderr
    assert f"first divergence on {obs_key} (episode 3, t 3" in p.stdout and "field obs" in p.stdout  # from 1
    p = subprocess.run([*SRMR, "replay", str(path), "--verify", "--actor", "m/2"], cwd=ROOT, capture_output=True,
                       text=True, timeout=60, check=False)
    assert p.returncode == 0 and "m/2: identical" in p.stdout, p.stdout + p.stderr


def test_render_rebuilds_the_lattice_and_the_agreement_from_the_trace_alone(traced, tmp_path):
    from tools.trace_cli import render

    trace = read_trace(traced[2])
    frames, wrong = episode_frames(trace, 3)
    assert len(frames) == CFG.steps + 1 and wrong == 0  # end cells equal the world's recorded reward pos
    assert np.array_equal(frames[0], np.array(CFG.final_shape.cells))
    conv = convergence(trace, 3)
    assert list(conv.round) == [0, 1, 2] and list(conv.modules) == [CFG.n_modules] * 3
    assert conv.disagreement[-1] <= conv.disagreement[0] and conv.rms_error[-1] <= conv.rms_error[0]
    anim, png = render(traced[2], episode=4, out=tmp_path / "ep4.gif")  # counted from 1, as metrics.csv: ep 3
    assert anim.read_bytes()[:6] == b"GIF89a" and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with pytest.raises(ValueError, match="holds episodes 1..4"):
        render(traced[2], episode=0)
    page, _ = render(traced[2], out=tmp_path / "last.html")
    assert page.name == "last.html" and "episode 4, t = 0" in page.read_text()
    assert "srmr-data" in page.read_text() and "data:image/png;base64," in page.read_text()


def test_snapshot_turns_go_as_one_message_per_timestep_and_verify_follows_them(tmp_path):
    """Snapshot turns: one world/turns message per timestep and one m/<host>/acts answer per module
    process; verify compares the world's batches and each module's own entries of its process's."""
    cfg = CFG.replace(shape="3x2", episodes=3, steps=6, activation="snapshot")
    opts = _opts()
    result = run_actors(cfg, opts, tmp_path, trace=tmp_path / "run.mcap")
    assert result.stop_reason == "finished"
    trace = read_trace(tmp_path / "run.mcap")
    counts: dict[str, int] = {}
    for m in trace.messages:
        counts[m.key] = counts.get(m.key, 0) + 1
    turns, hosts = keys.world_turns(opts.run), (keys.acts(opts.run, 0), keys.acts(opts.run, 3))
    assert counts[turns] == counts[hosts[0]] == counts[hosts[1]] == cfg.episodes * cfg.steps
    assert not any(keys.parse(k)[1] in ("obs", "act") for k in counts)
    for actor in ("world", "m/0", "m/4"):
        verdict = verify(trace, actor)
        assert verdict.identical and verdict.compared > 0, str(verdict)
    _, wrong = episode_frames(trace, 2)
    assert wrong == 0

    def second_plus_one(v: bytes) -> bytes:
        a = np.frombuffer(v, np.int32).copy()
        a[1] = (a[1] + 1) % 9
        return a.tobytes()

    _altered(trace, tmp_path / "acts.mcap", hosts[1], 1, 2, "actions", second_plus_one)
    docs = (msgpack.unpackb(m.payload) for m in trace.messages if m.key == hosts[1])
    mods = np.frombuffer(next(d["mods"] for d in docs if (d["ep"], d["t"]) == (1, 2)), np.int32)
    changed = int(mods[1])
    altered = read_trace(tmp_path / "acts.mcap")
    d = verify(altered, f"m/{changed}").divergence
    assert d is not None and (d.key, d.ep, d.t, d.field) == (f"{hosts[1]}[{changed}]", 1, 2, "a")
    assert verify(altered, f"m/{int(mods[0])}").identical  # its process's other entries are intact


def _subscriber(endpoint: str, run: str, expect: int, timeout: float, queue) -> None:
    """Another process: subscribe to the run, then declare the token the replay waits for."""
    async def main() -> list[tuple[str, bytes, int]]:
        async with Bus(zenoh_config(connect=[endpoint])) as bus:
            inbox = bus.subscribe(keys.all_keys(run), maxsize=100_000)
            got: list[tuple[str, bytes, int]] = []
            with bus.token(f"srmr/{run}/alive/viewer"):
                try:
                    while len(got) < expect:
                        rec = await inbox.get(timeout)
                        got.append((rec.key, rec.payload, rec.recv_ns))
                except TimeoutError:
                    pass
            return got

    queue.put(asyncio.run(main()))


def test_replay_at_rate_1_keeps_the_timing_and_a_subscriber_process_sees_the_same_messages(traced):
    trace = read_trace(traced[2])
    run = f"r{uuid.uuid4().hex[:8]}"
    messages = plan(trace, run=run)
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    ctx = multiprocessing.get_context("spawn")
    queue = ctx.Queue()
    sub = ctx.Process(target=_subscriber, args=(endpoint, run, len(messages), 10.0, queue), daemon=True)
    sub.start()
    try:
        report = asyncio.run(replay(messages, endpoint, rate=1.0, wait_for=f"srmr/{run}/alive/**", wait_timeout=60))
        got = queue.get(timeout=60)
    finally:
        sub.kill()
        sub.join(5)
    assert report.sent == len(messages)
    assert [(k, p) for k, p, _ in got] == [(m.key, m.payload) for m in messages]  # same order on every key
    recv = np.array([ns for _, _, ns in got], dtype=np.int64)
    want = np.array([m.offset_ns for m in messages], dtype=np.int64)
    error_us = np.abs((recv - recv[0]) - want) / 1e3  # each message's offset from the first, against the trace's
    q50, q90, q99 = np.percentile(error_us, [50, 90, 99])
    print(f"\nreplay of {len(messages)} messages over {want[-1] / 1e9:.2f} s at rate 1: timing error at the "
          f"subscriber (us) p50 {q50:.0f} p90 {q90:.0f} p99 {q99:.0f} max {error_us.max():.0f}; sender lateness "
          f"{report.lateness_us()}; load average {os.getloadavg()[0]:.1f}")
    # Bounds for a shared 2-core machine: at load ~5 the replay process itself is preempted for ms
    # (its own lateness, measured before each put, shows it); the span bound shows there is no drift.
    assert q50 < 20_000 and q90 < 60_000 and error_us.max() < 300_000
    assert abs((recv[-1] - recv[0]) - want[-1]) < 0.1 * want[-1] + 100e6


def test_ctrl_c_during_a_traced_run_leaves_a_complete_readable_trace(tmp_path):
    opts = _opts()
    path = tmp_path / "int.mcap"
    proc = subprocess.Popen([*SRMR, "run", "--shape", "4x3", "--episodes", "100000", "--steps", "10",
                             "--rounds", "3", "--procs", "2", "--endpoint", opts.endpoint, "--run-id", opts.run,
                             "--out", str(tmp_path / "r"), "--trace", str(path), "--quiet"],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    try:
        deadline = time.monotonic() + 60
        while not (tmp_path / "r" / "parts").exists() and time.monotonic() < deadline:
            time.sleep(0.2)
        time.sleep(2.0)  # a few episodes
        os.killpg(proc.pid, signal.SIGINT)  # what the terminal sends to the whole group on Ctrl-C
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(10)
    assert proc.returncode == 130, err
    trace = read_trace(path)
    assert trace.complete, trace.problem
    assert trace.recording["messages"] == len(trace.messages) > 0
    assert trace.recording["missing"] == 0
    assert trace.config.shape == "4x3"
    # the run stopped inside an episode: verify compares the complete ones only, and says so
    for actor in ("world", "m/0", "m/11"):
        verdict = verify(trace, actor)
        assert verdict.identical, str(verdict)
        assert verdict.compared > 0
        assert any("skipped 1 incomplete episode" in note for note in verdict.notes), verdict.notes
    p = subprocess.run([*SRMR, "replay", str(path), "--verify"], cwd=ROOT, capture_output=True, text=True,
                       timeout=60, check=False)
    assert p.returncode == 0 and "world: identical" in p.stdout and "skipped 1 incomplete" in p.stdout, \
        p.stdout + p.stderr


async def _publish_then_interrupt(endpoint: str, run: str, proc: subprocess.Popen) -> None:
    async with Bus(zenoh_config(listen=[endpoint])) as bus:
        out = bus.publisher(keys.act(run, 0), src=0, run=run)
        for i in range(400):
            out.put({"a": i % 9}, ep=0, t=i)
            await asyncio.sleep(0.005)
        proc.send_signal(signal.SIGINT)  # Ctrl-C while the session still publishes


def test_srmr_record_stops_on_ctrl_c_and_leaves_a_complete_file(tmp_path):
    run, endpoint, path = f"r{uuid.uuid4().hex[:8]}", f"tcp/127.0.0.1:{free_port()}", tmp_path / "rec.mcap"
    proc = subprocess.Popen([*SRMR, "record", "--run", run, "--endpoint", endpoint, "--trace", str(path)],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        ready, _, _ = select.select([proc.stdout], [], [], 60)  # a loaded machine starts it slowly
        first = proc.stdout.readline() if ready else ""
        assert first.startswith("recording run"), first  # subscribed: what is published now is heard
        asyncio.run(_publish_then_interrupt(endpoint, run, proc))
        stdout, err = proc.communicate(timeout=30)
    finally:
        proc.kill()
        proc.wait(10)
    assert proc.returncode == 0, err
    trace = read_trace(path)
    assert trace.complete and len(trace.messages) > 0 and "trace" in stdout
    seqs = [msgpack.unpackb(m.payload)["seq"] for m in trace.messages]
    assert seqs == list(range(seqs[0], seqs[0] + len(seqs)))  # whatever it heard, it heard without a gap
    assert trace.metadata["srmr.recording"]["stop_reason"] == "cancelled"


def test_recording_keeps_up_with_a_15_module_run(tmp_path):
    cfg = RunConfig(shape="5x3", episodes=2, steps=50, learner="agree-all", agreement="metropolis", rounds=10, seed=3)
    path = tmp_path / "15.mcap"
    result = run_actors(cfg, _opts(procs=3), tmp_path, trace=path)
    assert result.stop_reason == "finished"
    trace = read_trace(path)
    info = trace_info(trace)
    rec = trace.recording
    busy = [m.log_ns for m in trace.messages if _kind(m.key) != "stats"]  # from the first turn to the last round
    rate = len(busy) / ((max(busy) - min(busy)) / 1e9)
    print(f"\n15-module run: {info['messages']} messages in {info['span_s']:.2f} s; {rate:.0f} messages/s while "
          f"playing and agreeing; missing {info['missing']}, dropped {rec['dropped_by_recorder']}")
    assert info["missing"] == 0 and rec["missing"] == 0 and rec["dropped_by_recorder"] == 0
    assert verify(trace, "world").identical


def test_timing_reads_every_agreement_message_and_sync_rounds_mix_fresh_values(traced, tmp_path):
    """srmr trace timing: one delay per agreement message, and under sync agreement a module mixes
    round k's values after they came: staleness 0 for most of them (the recorder's clock stands
    in for the module's, so some may look one round old)."""
    from srmr_actors.config import parse_delay
    from srmr_actors.trace.calibration import calibrate
    from srmr_actors.trace.timing import agreement_timing
    from tools.flags import _delay_arg
    from tools.trace_cli import timing

    _, _, trace_path, _ = traced
    t = agreement_timing(read_trace(trace_path))
    wire_rounds = CFG.rounds + CFG.theta_rounds
    assert sum(len(v) for v in t.delays_s.values()) == CFG.n_modules * CFG.episodes * wire_rounds
    assert sorted(t.delays_s) == list(range(CFG.n_modules))
    assert (t.all_delays_s > 0).all() and (t.all_delays_s < 5).all()
    assert t.staleness.size + t.none_yet > 0
    assert (t.staleness == 0).mean() > 0.75  # 0.86 with both cores busy elsewhere: the recorder lags its run
    summary = timing(trace_path, tmp_path / "timing.json")
    assert json.loads((tmp_path / "timing.json").read_text()) == json.loads(json.dumps(summary))
    # --delay trace:FILE: the virtual-time engine draws from the distribution the trace measured
    measured = parse_delay(_delay_arg(f"trace:{trace_path}"))
    assert summary["delay_spec"] == _delay_arg(f"trace:{trace_path}")
    np.testing.assert_allclose(measured.quantiles, np.quantile(t.all_delays_s, np.linspace(0, 1, 21)), atol=1e-7)
    with pytest.raises(argparse.ArgumentTypeError, match="is not an MCAP trace"):
        _delay_arg(f"trace:{tmp_path / 'timing.json'}")
    assert t.intervals_s.size > 0 and (t.intervals_s >= 0).all() and summary["round_time_spec"].startswith("quantiles:")
    with pytest.raises(ValueError, match="sync agreement"):
        calibrate(read_trace(trace_path))  # sync rounds mix fresh values: nothing to calibrate


def test_the_twin_of_a_traced_async_run_draws_its_delays_and_round_times_and_mixes_alike(tmp_path):
    """srmr trace calibrate: the twin takes the trace's delays and round intervals; its staleness
    sample lies beside the run's (what the statistic says of them is docs/AGREEMENT.md's to report)."""
    from srmr_actors.trace.calibration import calibrate
    from tools.trace_cli import calibrate as calibrate_cli

    cfg = CFG.replace(shape="3x2", episodes=4, steps=6, mode="async", staleness=1)
    result = run_actors(cfg, _opts(), tmp_path, trace=tmp_path / "run.mcap")
    assert result.stop_reason == "finished"
    c = calibrate(read_trace(tmp_path / "run.mcap"))
    assert c.twin.agree_delay.startswith("quantiles:") and c.twin.round_time.startswith("quantiles:")
    assert c.twin.episodes == cfg.episodes and c.traced.size > 0 and c.replayed.size > 0
    assert 0.0 <= c.ks <= 1.0 and sum(c.shares(c.replayed).values()) == pytest.approx(1.0)
    for d in (c.disagreement_traced, c.disagreement_twin):  # per reward round, as a share of round 0's
        assert d.size == cfg.rounds and d[0] == 1.0 and (d >= 0).all()
    doc = calibrate_cli(tmp_path / "run.mcap", json_out=tmp_path / "cal.json")
    assert json.loads((tmp_path / "cal.json").read_text())["ks"] == doc["ks"] == c.ks  # deterministic twin
