"""``srmr run`` (the main job), ``srmr world``, ``srmr modules`` and ``srmr router``."""

from __future__ import annotations

import asyncio
from pathlib import Path

import numpy as np
from tqdm import tqdm

from srmr_actors.config import RunConfig
from srmr_actors.evaluate import evaluate_gait
from srmr_actors.launcher import run_actors
from srmr_actors.options import ActorOptions

from .results import plot_curves, write_config

__all__ = ["run", "check_actor_config"]


def check_actor_config(cfg: RunConfig) -> None:
    """What the actor engine does not do, refused up front with the alternative."""
    if cfg.learner == "centralized":
        raise ValueError("the actor engine runs per-module learners (local, agree-reward, agree-all); "
                         "use srmr learn for centralized")
    if cfg.agreement == "exact":
        raise ValueError("exact agreement is an in-process reference; over Zenoh use neighbors, metropolis, "
                         "pairwise or push-sum")
    if cfg.growth:
        raise ValueError("incremental growth runs in the in-process engine (srmr learn)")


def run(cfg: RunConfig, opts: ActorOptions, out: str | Path, *, quiet: bool = False,
        trace: str | Path | None = None):
    """A multi-process run over Zenoh; writes the results directory and returns the ActorRun.

    ``trace``: also record every message to this MCAP file (docs/DESIGN.md §6) and report its gaps.
    """
    check_actor_config(cfg)
    out = Path(out)
    write_config(out, cfg, options=opts.to_dict(), seed=cfg.seed, engine="actors")
    bar = tqdm(total=cfg.episodes, unit="ep", desc=f"run {cfg.learner}/{cfg.agreement} {cfg.final_shape.name} "
               f"({opts.procs} procs)", disable=quiet)

    def on_end(ep: int, reward: float) -> None:
        bar.update(1)
        bar.set_postfix(reward=f"{reward:+.2f}")

    try:
        result = run_actors(cfg, opts, out, on_end=on_end, trace=trace)
    finally:
        bar.close()
    rewards = np.atleast_1d(result.rewards)
    gait = evaluate_gait(cfg, runs=10, seed=cfg.seed).mean
    if len(rewards):
        plot_curves(out / "learning_curve.png", {f"{cfg.learner} over Zenoh": rewards[None, :]},
                    title=f"srmr run: {cfg.learner}/{cfg.agreement} K={cfg.rounds} on {cfg.final_shape.name}, "
                          f"{cfg.activation}, seed {cfg.seed}", reference=gait)
    if not quiet:
        tail = rewards[-min(50, len(rewards)):].mean() if len(rewards) else float("nan")
        print(f"{len(rewards)} episodes in {result.seconds:.1f} s ({result.stop_reason}); "
              f"mean reward of the last {min(50, len(rewards))}: {tail:.3f}; reference gait {gait:.3f}")
        rejects = sum(result.world.get("rejects", {}).values()) + sum(result.world.get("module_rejects", {}).values())
        print(f"messages sent by the world: {result.world.get('messages_sent', 0)}; rejected messages: {rejects}")
        print(f"results in {out}/ (config.json, metrics.csv, policy.npz, learning_curve.png, world.json)")
        if trace is not None:
            from .trace_cli import summary_line

            print(summary_line(trace))
    return result


def world_only(cfg: RunConfig, opts: ActorOptions, out: str | Path) -> None:
    """The world service alone, for runs whose module processes are started by hand."""
    from srmr_actors.launcher import world_process

    check_actor_config(cfg)
    Path(out).mkdir(parents=True, exist_ok=True)
    world_process(cfg.to_json(), opts.to_json(), str(out))


def modules_only(cfg: RunConfig, opts: ActorOptions, ids: list[int], out: str | Path) -> None:
    from srmr_actors.launcher import modules_process

    check_actor_config(cfg)
    bad = [i for i in ids if not 0 <= i < cfg.n_modules]
    if bad:
        raise ValueError(f"module ids {bad} are outside 0..{cfg.n_modules - 1} for shape {cfg.final_shape.name}")
    modules_process(cfg.to_json(), opts.to_json(), ids, str(out))


def parse_ids(text: str) -> list[int]:
    """'0-4,7' -> [0, 1, 2, 3, 4, 7]."""
    ids: list[int] = []
    for part in text.split(","):
        lo, _, hi = part.strip().partition("-")
        if not lo.isdigit() or (hi and not hi.isdigit()):
            raise ValueError(f"module ids {text!r}: write e.g. 0-4,7")
        ids.extend(range(int(lo), int(hi or lo) + 1))
    return sorted(set(ids))


def router(endpoint: str) -> None:
    """A bare Zenoh router for runs spread over several hosts; runs until interrupted."""
    from srmr_actors.transport.router import serve_router

    print(f"zenoh router listening on {endpoint}; Ctrl-C stops it")
    asyncio.run(serve_router(endpoint))
