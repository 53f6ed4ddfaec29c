"""Actor-engine speed against the raw Zenoh round trip measured in the same run (docs/DESIGN.md §8)."""

from __future__ import annotations

import csv
import tempfile
import uuid
from pathlib import Path

import numpy as np

from srmr_actors.config import RunConfig
from srmr_actors.launcher import run_actors, split_ids
from srmr_actors.options import ActorOptions
from srmr_actors.transport.certs import make_certs
from srmr_actors.transport.config import Tls, free_port
from srmr_actors.transport.pingpong import RoundTrip, measure_round_trip

__all__ = ["bench_actors", "critical_path_exchanges"]


def critical_path_exchanges(cfg: RunConfig) -> float:
    """Sequential world<->module round trips per episode: one per turn (sequential) or per timestep
    (snapshot), then the reward out and the report back (one), and K agreement rounds (half a trip each:
    one message from each neighbour)."""
    turns = cfg.steps * cfg.n_modules if cfg.activation == "sequential" else cfg.steps
    return turns + 1 + 0.5 * cfg.rounds


def _timed_run(cfg: RunConfig, procs: int, tls: bool) -> dict:
    opts = ActorOptions(run=f"bench{uuid.uuid4().hex[:8]}", endpoint=f"tcp/127.0.0.1:{free_port()}", procs=procs)
    with tempfile.TemporaryDirectory() as out:
        if tls:
            opts = opts.replace(tls=str(make_certs(Path(out) / "certs", split_ids(cfg.n_modules, procs)).directory))
        result = run_actors(cfg, opts, out)
        rows = list(csv.DictReader((Path(out) / "metrics.csv").open()))
    rows = rows[1:] if len(rows) > 2 else rows  # the first episode pays for process warm-up
    wall = np.array([float(r["wall_s"]) for r in rows])
    agree = np.array([float(r["agree_s"]) for r in rows])
    msgs = int(rows[-1]["module_messages"]) + result.world.get("messages_sent", 0)
    return {"episode_s": float(np.median(wall)), "agree_s": float(np.median(agree)),
            "msgs_per_s": msgs / max(result.seconds, 1e-9), "seconds": result.seconds}


def _round_trip(tls: bool) -> RoundTrip:
    if not tls:
        return measure_round_trip(2000)
    with tempfile.TemporaryDirectory() as d:
        certs = make_certs(Path(d), [[0]])
        cert, key = certs.files(certs.role("world"))
        return measure_round_trip(2000, tls=Tls(certs.ca, cert, key))


def bench_actors(episodes: int = 8, procs: int = 2, tls: bool = False) -> None:
    """``tls``: every link mutual TLS with the run's access control, as ``srmr run --tls`` (the
    certificates are made for the bench)."""
    trip = _round_trip(tls)
    rtt = trip.median
    print(f"raw Zenoh round trip{' over mutual TLS' if tls else ''} (z_ping/z_pong style, plain callbacks): "
          f"median {rtt * 1e6:.0f} us, CPU of both processes {trip.cpu * 1e6:.0f} us per round trip")
    print(f"{'run':>28} {'episode ms':>10} {'crit. path ms':>13} {'ratio':>6} {'round ms':>8} "
          f"{'round/RTT':>9} {'msgs/s':>8}")
    cases = [
        ("5x3 sequential", RunConfig(shape="5x3", episodes=episodes, learner="agree-all", rounds=10)),
        ("5x3 snapshot", RunConfig(shape="5x3", episodes=episodes, learner="agree-all", rounds=10,
                                   activation="snapshot")),
        ("10x10 (100 modules) seq.", RunConfig(shape="10x10", episodes=3, learner="agree-all", rounds=10)),
    ]
    for name, cfg in cases:
        r = _timed_run(cfg, procs, tls)
        crit = critical_path_exchanges(cfg) * rtt
        per_round = r["agree_s"] / cfg.rounds
        print(f"{name:>28} {r['episode_s'] * 1e3:>10.1f} {crit * 1e3:>13.1f} {r['episode_s'] / crit:>6.2f} "
              f"{per_round * 1e3:>8.2f} {per_round / rtt:>9.2f} {r['msgs_per_s']:>8.0f}")
