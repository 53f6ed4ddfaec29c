"""``srmr run`` (the main job), ``srmr world``, ``srmr modules`` and ``srmr router``."""

from __future__ import annotations

import asyncio
import contextlib
from pathlib import Path

import numpy as np
from tqdm import tqdm

from srmr_actors.config import RunConfig
from srmr_actors.evaluate import evaluate_gait
from srmr_actors.launcher import run_actors
from srmr_actors.options import ActorOptions

from .results import claim_out, plot_curves, write_config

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
        trace: str | Path | None = None, force: bool = False, view: bool = False, view_port: int = 0):
    """A multi-process run over Zenoh; writes the results directory and returns the ActorRun.

    ``trace``: also record every message to this MCAP file (DESIGN §6) and report its gaps.
    ``out`` is refused if it holds another run, unless ``force`` empties it. ``view``: serve the
    live view beside the run (on ``view_port``, 0: a free one) and print its address.
    """
    check_actor_config(cfg)
    out = claim_out(out, force)
    write_config(out, cfg, options=opts.to_dict(), seed=cfg.seed, engine="actors")
    with LiveView(opts, view_port) if view else contextlib.nullcontext():
        return _run(cfg, opts, out, quiet=quiet, trace=trace)


class LiveView:
    """``srmr run --view``: the view server in a process of its own for the run's duration."""

    def __init__(self, opts: ActorOptions, port: int, timeout: float = 30.0) -> None:
        import multiprocessing as mp

        from .view_cli import view_process

        ctx = mp.get_context("spawn")
        mine, theirs = ctx.Pipe(duplex=False)
        self._proc = ctx.Process(target=view_process, args=(opts.endpoint, opts.run, port, theirs),
                                 name="srmr-view", daemon=True)
        self._proc.start()
        address = mine.recv() if mine.poll(timeout) else "error: the view server did not start within 30 s"
        if address.startswith("error"):
            self.__exit__()
            raise RuntimeError(f"--view: {address.removeprefix('error: ')}")
        print(f"live view: {address} (run {opts.run}; it stops with the run)", flush=True)

    def __enter__(self) -> LiveView:
        return self

    def __exit__(self, *exc: object) -> None:
        if self._proc.is_alive():
            self._proc.terminate()
        self._proc.join(10)
        if self._proc.is_alive():
            self._proc.kill()
            self._proc.join(5)


def _run(cfg: RunConfig, opts: ActorOptions, out: Path, *, quiet: bool, trace: str | Path | None):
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
        print(f"messages sent by the world: {result.world.get('messages_sent', 0)}; {rejects_line(result.world)}")
        print(f"results in {out}/ (config.json, metrics.csv, policy.npz, learning_curve.png, world.json)")
        if trace is not None:
            from .trace_cli import summary_line

            print(summary_line(trace))
    return result


def rejects_line(world: dict) -> str:
    """The run's rejected messages, and what they mean for its results."""
    kinds: dict[str, int] = {}
    for counts in (world.get("rejects", {}), world.get("module_rejects", {})):
        for kind, n in counts.items():
            kinds[kind] = kinds.get(kind, 0) + n
    total = sum(kinds.values())
    if not total:
        return "rejected messages: 0 (every message received passed its checks)"
    by_kind = ", ".join(f"{k} {n}" for k, n in kinds.items() if n)
    return (f"rejected messages: {total} ({by_kind}); each was ignored and changed nothing. 'episode' rejects are "
            "late messages of an episode already finished; any other kind means a foreign or broken sender: "
            "see world.json")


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
