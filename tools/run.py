"""``srmr run`` (the main job), ``srmr world``, ``srmr modules`` and ``srmr router``."""

from __future__ import annotations

import asyncio
import contextlib
from pathlib import Path

import numpy as np
from tqdm import tqdm

from srmr_actors.config import RunConfig
from srmr_actors.evaluate import evaluate_gait
from srmr_actors.launcher import ActorRun, collect, run_actors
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

    ``trace``: also record every message to this MCAP file (docs/DESIGN.md §6) and report its gaps.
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
        self._proc = ctx.Process(target=view_process, args=(opts.to_json(), port, theirs),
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
        print(f"messages sent by the world: {result.world.get('messages_sent', 0)}; {rejects_line(result.world)}")
        print(f"results in {out}/ (config.json, metrics.csv, policy.npz, learning_curve.png, world.json)")
        if trace is not None:
            from .trace_cli import summary_line

            print(summary_line(trace))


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
