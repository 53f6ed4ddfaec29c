"""``srmr run`` (the main job), ``srmr world``, ``srmr modules`` and ``srmr router``."""

from __future__ import annotations

import asyncio
from pathlib import Path

import numpy as np
from tqdm import tqdm

from srmr_actors.config import RunConfig
from srmr_actors.evaluate import evaluate_gait
from srmr_actors.launcher import ActorRun, collect, run_actors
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

    ``trace``: also record every message to this MCAP file (DESIGN §6) and report its gaps.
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
    _finish(cfg, out, result, quiet=quiet, trace=trace)
    return result


def _finish(cfg: RunConfig, out: Path, result: ActorRun, *, quiet: bool, trace: str | Path | None = None) -> None:
    """The learning curve and the summary lines of a finished actor run."""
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


def world_only(cfg: RunConfig, opts: ActorOptions, out: str | Path) -> None:
    """The world service alone, for runs whose module processes are started by hand; ``srmr merge OUT``
    then completes OUT as ``srmr run`` would have."""
    from srmr_actors.launcher import world_process

    check_actor_config(cfg)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    for stale in (out / "parts").glob("*.npz") if (out / "parts").exists() else ():
        stale.unlink()
    write_config(out, cfg, options=opts.to_dict(), seed=cfg.seed, engine="actors")
    world_process(cfg.to_json(), opts.to_json(), str(out))
    if (out / "world.error").exists():
        raise RuntimeError(f"the world service failed: {(out / 'world.error').read_text().strip()}")


def merge(out: str | Path, parts: list[str] | None = None) -> ActorRun:
    """Complete a hand-started run's results directory: copy the module processes' parts/ from
    ``parts`` (their --out directories, e.g. fetched from other hosts) into ``out``, merge them into
    policy.npz and plot, as ``srmr run`` does."""
    import json
    import shutil

    out = Path(out)
    try:
        saved = json.loads((out / "config.json").read_text())
        cfg = RunConfig.from_dict(saved["config"])
    except (OSError, ValueError, KeyError) as exc:
        raise ValueError(f"{out} is not a results directory srmr world wrote (config.json: {exc})") from None
    if not (out / "metrics.csv").exists():
        raise ValueError(f"{out} has no metrics.csv: run srmr world --out {out} first")
    for directory in map(Path, parts or []):
        found = sorted((directory / "parts").glob("modules-*.npz"))
        if not found:
            raise ValueError(f"{directory} has no parts/modules-*.npz: give srmr modules' --out directories")
        if directory.resolve() != out.resolve():
            (out / "parts").mkdir(exist_ok=True)
            for part in found:
                shutil.copy2(part, out / "parts" / part.name)
    result = collect(cfg, out)
    _finish(cfg, out, result, quiet=False)
    return result


def modules_only(cfg: RunConfig, opts: ActorOptions, ids: list[int], out: str | Path) -> None:
    from srmr_actors.launcher import modules_process

    check_actor_config(cfg)
    bad = [i for i in ids if not 0 <= i < cfg.n_modules]
    if bad:
        raise ValueError(f"module ids {bad} are outside 0..{cfg.n_modules - 1} for shape {cfg.final_shape.name}")
    error = modules_process(cfg.to_json(), opts.to_json(), ids, str(out))
    if error:
        raise TimeoutError(error)


def parse_ids(text: str) -> list[int]:
    """'0-4,7' -> [0, 1, 2, 3, 4, 7]."""
    ids: list[int] = []
    for part in text.split(","):
        lo, _, hi = part.strip().partition("-")
        if not lo.isdigit() or (hi and not hi.isdigit()):
            raise ValueError(f"module ids {text!r}: write e.g. 0-4,7")
        ids.extend(range(int(lo), int(hi or lo) + 1))
    return sorted(set(ids))


def router(opts: ActorOptions) -> None:
    """A bare Zenoh router for runs spread over several hosts; runs until interrupted."""
    from srmr_actors.network import router_session_config
    from srmr_actors.transport.router import serve_router

    config = router_session_config(opts)
    print(f"zenoh router listening on {config.get_json('listen/endpoints')}"
          f"{' (TLS, run ' + opts.run + ')' if opts.tls else ''}; Ctrl-C stops it", flush=True)
    asyncio.run(serve_router(config))
