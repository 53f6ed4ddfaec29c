"""``srmr run`` (the main job), ``srmr world``, ``srmr modules`` and ``srmr router``."""

from __future__ import annotations

import asyncio
import json
import sys
from pathlib import Path

import numpy as np
from tqdm import tqdm

from srmr_actors.config import RunConfig
from srmr_actors.evaluate import evaluate_gait
from srmr_actors.files import check_writable
from srmr_actors.launcher import (
    RunFailed,
    check_before_launch,
    host_modules_files,
    run_actors,
    serve_world_files,
    split_ids,
)
from srmr_actors.options import ActorOptions
from srmr_actors.private import config_digest
from srmr_actors.resume import resume_point
from srmr_actors.transport.auth import read_secret_file, write_secret_file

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


def run(cfg: RunConfig | None, opts: ActorOptions | None, out: str | Path, *, quiet: bool = False,
        trace: str | Path | None = None, resume: bool = False):
    """A multi-process run over Zenoh; writes the results directory and returns the ActorRun.

    ``trace``: also record every message to this MCAP file (DESIGN §6) and report its gaps.
    ``resume``: continue the interrupted run in ``out`` (its own config and options, under a fresh
    run id and port) from the newest checkpoint every part saved.
    Raises RunFailed (after writing and naming what the run left) if any part of it failed.
    """
    out = Path(out)
    point = None
    if resume:
        cfg, opts, point = _resume(out)
    check_actor_config(cfg)
    check_before_launch(opts, out)
    if point is None and (out / "metrics.csv").exists():
        raise ValueError(f"{out} holds the results of a run already; choose another --out (or --resume {out})")
    write_config(out, cfg, options=opts.to_dict(), seed=cfg.seed, engine="actors", run_id=opts.run,
                 endpoint=opts.endpoint, **({"resumed_from_episode": point.episode} if point else {}))
    if not quiet:
        again = f", resuming at episode {point.episode}" if point else ""
        print(f"run {opts.run} on {opts.endpoint} (authenticated sessions){again}, results in {out}/")
    bar = tqdm(total=cfg.episodes, unit="ep", desc=f"run {cfg.learner}/{cfg.agreement} {cfg.final_shape.name} "
               f"({opts.procs} procs)", disable=quiet, initial=point.episode if point else 0)

    def on_end(ep: int, reward: float) -> None:
        bar.update(1)
        bar.set_postfix(reward=f"{reward:+.2f}")

    try:
        result = run_actors(cfg, opts, out, on_end=on_end, trace=trace, resume=point)
    finally:
        bar.close()
    rewards = np.atleast_1d(result.rewards)
    gait = evaluate_gait(cfg, runs=10, seed=cfg.seed).mean
    files = list(result.files)
    if len(rewards):
        plot_curves(out / "learning_curve.png", {f"{cfg.learner} over Zenoh": rewards[None, :]},
                    title=f"srmr run: {cfg.learner}/{cfg.agreement} K={cfg.rounds} on {cfg.final_shape.name}, "
                          f"{cfg.activation}, seed {cfg.seed}", reference=gait)
        files.append("learning_curve.png")
    if not quiet:
        n_tail = min(50, len(rewards))
        tail = f"; mean reward of the last {n_tail}: {rewards[-n_tail:].mean():.3f}" if n_tail else ""
        print(f"{len(rewards)} episodes in {result.seconds:.1f} s ({result.stop_reason or 'no episode'}){tail}; "
              f"reference gait {gait:.3f}")
        rejects = sum(result.world.get("rejects", {}).values()) + sum(result.world.get("module_rejects", {}).values())
        print(f"messages sent by the world: {result.world.get('messages_sent', 0)}; rejected messages: {rejects}")
        stale = result.world.get("stale_policies")
        if stale:
            print(f"policies of modules {', '.join(stale)} are from their last checkpoint "
                  f"(episodes {', '.join(map(str, stale.values()))})")
        if trace is not None and Path(trace).exists():
            from .trace_cli import summary_line

            print(summary_line(trace))
    if not quiet or result.failure:  # a failed run always says what it kept
        print(f"results in {out}/ ({', '.join(files) or 'nothing written'})")
    if result.failure:
        raise RunFailed(result.failure)
    return result


def _resume(out: Path):
    """The config, fresh options and resume point of the interrupted run in ``out``."""
    try:
        saved = json.loads((out / "config.json").read_text())
        cfg = RunConfig.from_dict(saved["config"])
        opts = ActorOptions(**saved["options"]).fresh()
    except FileNotFoundError:
        raise ValueError(f"{out}: no config.json, so no run to resume") from None
    except (KeyError, TypeError, json.JSONDecodeError) as exc:
        raise ValueError(f"{out}/config.json is not an srmr run's ({type(exc).__name__}: {exc})") from None
    return cfg, opts, resume_point(out, split_ids(cfg.n_modules, opts.procs))


def _secret(secret_file: str | None, *, create: bool) -> str | None:
    """The secret of a hand-started run: read from the file (made, 0600, by the world if missing)."""
    if secret_file is None:
        print("warning: no --secret-file: this run's sessions are not authenticated; any local process "
              "can join it", file=sys.stderr)
        return None
    if create and not Path(secret_file).exists():
        secret = write_secret_file(secret_file)
        print(f"wrote a new secret to {secret_file} (mode 600): give it to srmr modules --secret-file")
        return secret
    return read_secret_file(secret_file)


def world_only(cfg: RunConfig, opts: ActorOptions, out: str | Path, *, secret_file: str | None = None) -> None:
    """The world service alone, for runs whose module processes are started by hand."""
    check_actor_config(cfg)
    check_before_launch(opts, Path(out))
    secret = _secret(secret_file, create=True)
    print(f"world of run {opts.run} listening on {opts.endpoint}, config digest {config_digest(cfg)}")
    reason = serve_world_files(cfg, opts, out, secret=secret)
    if reason != "finished":
        raise RunFailed(reason)


def modules_only(cfg: RunConfig, opts: ActorOptions, ids: list[int], out: str | Path, *,
                 secret_file: str | None = None) -> None:
    """Module actors ``ids`` for a world started by hand (same run id, flags and secret)."""
    check_actor_config(cfg)
    bad = [i for i in ids if not 0 <= i < cfg.n_modules]
    if bad:
        raise ValueError(f"module ids {bad} are outside 0..{cfg.n_modules - 1} for shape {cfg.final_shape.name}")
    check_writable(out)
    reason = host_modules_files(cfg, opts, ids, out, secret=_secret(secret_file, create=False))
    if reason != "finished":
        raise RunFailed(reason)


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
