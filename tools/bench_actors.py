"""Actor-engine speed against its skeletons and round trips measured in the same run (docs/DESIGN.md §8)."""

from __future__ import annotations

import csv
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from srmr_actors.actors.launcher import run_actors, split_ids
from srmr_actors.config import RunConfig
from srmr_actors.files import write_json
from srmr_actors.transport.certs import make_certs
from srmr_actors.transport.config import Tls
from srmr_actors.transport.options import ActorOptions
from srmr_actors.transport.pingpong import measure_round_trip
from srmr_actors.transport.skeleton import Pattern, run_skeleton

__all__ = ["CASES", "Case", "bench_actors", "critical_path_exchanges", "measure_case", "pick_cases"]


@dataclass(frozen=True)
class Case:
    name: str
    """As in the JSON's ``case`` field."""
    cfg: RunConfig
    procs: int | None = None
    """Module processes of this case (None: the bench's ``procs``)."""
    skeleton: bool = True
    """Whether the case is measured against its skeleton. At 1,000 modules the skeleton, which sends
    every agreement value from zenoh's receive thread, does not finish its rounds within a minute."""


def _cases(episodes: int, big_episodes: int, steps: int = 50, rounds: int = 10) -> list[Case]:
    # no theta rounds: the skeleton's pattern has the K agreement rounds only, so that a round
    # of the run and a round of its skeleton carry the same messages
    base = RunConfig(shape="5x3", episodes=episodes, learner="agree-all", rounds=rounds, steps=steps, theta_rounds=0)
    return [
        Case("5x3-sequential", base),
        Case("5x3-snapshot", base.replace(activation="snapshot")),
        Case("10x10-sequential", base.replace(shape="10x10", episodes=big_episodes)),
        # 1,000 module actors: how the cost per decision grows with size
        Case("40x25-snapshot", base.replace(shape="40x25", activation="snapshot", episodes=big_episodes), procs=4,
             skeleton=False),
    ]


CASES = tuple(c.name for c in _cases(1, 1))


def pick_cases(names: str | None) -> tuple[str, ...]:
    """The cases a comma-separated ``--cases`` names (None: every case); ValueError for one unknown."""
    picked = CASES if names is None else tuple(c.strip() for c in names.split(",") if c.strip())
    unknown = sorted(set(picked) - set(CASES))
    if unknown or not picked:
        raise ValueError(f"bench case {', '.join(unknown) or '(none)'}: use some of {', '.join(CASES)}")
    return picked


def critical_path_exchanges(cfg: RunConfig) -> float:
    """Sequential world<->module round trips per episode: one per turn (sequential) or per timestep
    (snapshot), then the reward out and the report back (one), and K agreement rounds (half a trip each:
    one message from each neighbour)."""
    turns = cfg.steps * cfg.n_modules if cfg.activation == "sequential" else cfg.steps
    return turns + 1 + 0.5 * cfg.rounds


def _fresh() -> tuple[str, str]:
    fresh = ActorOptions.private()
    return fresh.run, fresh.endpoint


def _timed_run(cfg: RunConfig, procs: int, tls: bool = False) -> tuple[float, float, float]:
    """Median episode, agreement and turns (play) seconds of one actor run (the first episode,
    which pays for process warm-up, left out when there are more than two)."""
    run, endpoint = _fresh()
    opts = ActorOptions(run=run, endpoint=endpoint, procs=procs)
    with tempfile.TemporaryDirectory() as out:
        if tls:
            opts = opts.replace(tls=str(make_certs(Path(out) / "certs", split_ids(cfg.n_modules, procs)).directory))
        run_actors(cfg, opts, out)
        rows = list(csv.DictReader((Path(out) / "metrics.csv").open()))
    rows = rows[1:] if len(rows) > 2 else rows
    return tuple(float(np.median([float(r[name]) for r in rows])) for name in ("wall_s", "agree_s", "play_s"))


def _skeleton(cfg: RunConfig, procs: int):
    run, endpoint = _fresh()
    return run_skeleton(Pattern.of(cfg, split_ids(cfg.n_modules, procs), run, endpoint))


def _round_trip(pings: int, tls: bool, asyncio_sides: bool = False) -> float:
    if not tls:
        return measure_round_trip(pings, asyncio_sides=asyncio_sides).median
    with tempfile.TemporaryDirectory() as d:
        certs = make_certs(Path(d), [[0]])
        cert, key = certs.files(certs.role("world"))
        return measure_round_trip(pings, asyncio_sides=asyncio_sides, tls=Tls(certs.ca, cert, key)).median


SKELETON_FIELDS = ("skeleton_ms", "ratio_skeleton", "skeleton_round_ms", "round_ratio_skeleton", "msgs_per_s",
                   "skeleton_ms_before_after")
"""What a case measured without its skeleton has as None."""


def measure_case(case: Case, procs: int, rtt: float, tls: bool = False) -> dict:
    """One case's figures: its skeleton right before and after the actor run, averaged."""
    cfg = case.cfg
    before = _skeleton(cfg, procs) if case.skeleton else None
    episode_s, agree_s, play_s = _timed_run(cfg, procs, tls)
    per_round = agree_s / cfg.rounds if cfg.rounds else 0.0
    crit = critical_path_exchanges(cfg) * rtt
    figures = {
        "case": case.name,
        "episode_ms": episode_s * 1e3,
        "critical_path_ms": crit * 1e3,
        "ratio": episode_s / crit,
        "round_ms": per_round * 1e3,
        "round_per_rtt": per_round / rtt,
        "episodes_per_s": 1.0 / episode_s,
        "decision_us": play_s / (cfg.steps * cfg.n_modules) * 1e6,
        **dict.fromkeys(SKELETON_FIELDS),
    }
    if before is None:
        return figures
    after = _skeleton(cfg, procs)
    skel_ep = (before.episode + after.episode) / 2
    skel_round = (before.round + after.round) / 2
    return {**figures,
            "skeleton_ms": skel_ep * 1e3,
            "ratio_skeleton": episode_s / skel_ep,
            "skeleton_round_ms": skel_round * 1e3,
            "round_ratio_skeleton": per_round / skel_round if skel_round else 0.0,
            "msgs_per_s": before.messages_per_episode / episode_s,
            "skeleton_ms_before_after": [before.episode * 1e3, after.episode * 1e3]}


def _cell(value: float | None, width: int, digits: int) -> str:
    return f"{'-':>{width}}" if value is None else f"{value:>{width}.{digits}f}"


def bench_actors(episodes: int = 8, procs: int = 2, json_path: str | None = None, *, tls: bool = False,
                 big_episodes: int = 3, steps: int = 50, rounds: int = 10, pings: int = 2000,
                 cases: tuple[str, ...] = CASES) -> dict:
    """Print the actor figures (and write them as JSON to ``json_path``); returns them.

    ``tls``: the actor runs and round trips use mutual TLS with the run's access control, as
    ``srmr run --tls`` (certificates made for the bench); the skeletons stay on plain TCP, so
    their ratios include what TLS costs. The defaults are the benchmark; fewer episodes, steps,
    rounds and pings make a quick check, and ``cases`` a part of it.
    """
    over = " over mutual TLS" if tls else ""
    rtt = _round_trip(pings, tls)
    artt = _round_trip(pings, tls, asyncio_sides=True)
    print(f"raw Zenoh round trip{over} (z_ping/z_pong style, plain callbacks): median {rtt * 1e6:.0f} us")
    print(f"asyncio <-> asyncio round trip{over} (call_soon_threadsafe both sides): median {artt * 1e6:.0f} us")
    if tls:
        print("skeletons on plain TCP: their ratios include what TLS costs")
    print(f"{'case':>17} {'episode ms':>10} {'skeleton':>8} {'ratio':>5} {'crit.path':>9} {'ratio':>5} "
          f"{'round ms':>8} {'skel.':>5} {'ratio':>5} {'rnd/RTT':>7} {'msgs/s':>7} {'ep/s':>5} {'dec us':>6}")
    results = []
    for case in _cases(episodes, big_episodes, steps, rounds):
        if case.name not in cases:
            continue
        r = measure_case(case, case.procs or procs, rtt, tls)
        results.append(r)
        print(f"{r['case']:>17} {r['episode_ms']:>10.1f} {_cell(r['skeleton_ms'], 8, 1)} "
              f"{_cell(r['ratio_skeleton'], 5, 2)} {r['critical_path_ms']:>9.1f} {r['ratio']:>5.2f} "
              f"{r['round_ms']:>8.2f} {_cell(r['skeleton_round_ms'], 5, 2)} {_cell(r['round_ratio_skeleton'], 5, 2)} "
              f"{r['round_per_rtt']:>7.1f} {_cell(r['msgs_per_s'], 7, 0)} {r['episodes_per_s']:>5.1f} "
              f"{r['decision_us']:>6.1f}", flush=True)
    doc = {"rtt_us": rtt * 1e6, "asyncio_rtt_us": artt * 1e6, "procs": procs, "episodes": episodes,
           "big_episodes": big_episodes,
           "steps": steps, "rounds": rounds, "tls": tls, "cases": results}
    if json_path is not None:
        write_json(json_path, doc)
    return doc
