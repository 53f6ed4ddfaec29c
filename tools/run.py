"""``srmr run`` (the main job), ``srmr world``, ``srmr modules`` and ``srmr router``."""

from __future__ import annotations

import asyncio
import contextlib
import json
import sys
from pathlib import Path

import numpy as np

from srmr_actors.actors.launcher import (
    ActorRun,
    RunFailed,
    check_before_launch,
    collect,
    host_modules_files,
    merge_parts,
    run_actors,
    serve_world_files,
    split_ids,
)
from srmr_actors.actors.resume import resume_point
from srmr_actors.config import RunConfig
from srmr_actors.engine.evaluate import evaluate_gait
from srmr_actors.files import check_writable, holding
from srmr_actors.transport.auth import new_secret, read_secret_file, write_secret_file
from srmr_actors.transport.options import ActorOptions
from srmr_actors.transport.private import config_digest

from .episode_bar import EpisodeBar
from .results import claim_out, plot_curves, write_actor_config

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
    if cfg.agree_loss:
        raise ValueError("agree_loss is the in-process engine's model of lost messages; over Zenoh the shim "
                         "loses them: use --loss")
    if cfg.agree_delay != "0":
        raise ValueError("agree_delay is the in-process engine's virtual delay; over Zenoh the shim delays "
                         "agreement messages: use --delay")


def run(cfg: RunConfig | None, opts: ActorOptions | None, out: str | Path, *, quiet: bool = False,
        trace: str | Path | None = None, force: bool = False, view: bool = False, view_port: int = 0,
        resume: bool = False):
    """A multi-process run over Zenoh; writes the results directory and returns the ActorRun.

    ``trace``: also record every message to this MCAP file (docs/DESIGN.md §6) and report its gaps.
    ``out`` is refused if it holds another run, unless ``force`` empties it. ``view``: serve the
    live view beside the run (on ``view_port``, 0: a free one) and print its address.
    ``resume``: continue the interrupted run in ``out`` (its own config and options, under a fresh
    run id and port) from the newest checkpoint every part saved.
    Raises RunFailed (after writing and naming what the run left: its ``files`` and ``result``) if any
    part of it failed.
    """
    point = None
    if resume:
        out = Path(out)
        cfg, opts, point = _resume(out)
    check_actor_config(cfg)
    check_before_launch(cfg, opts, Path(out))
    with holding(out):
        if point is None:
            out = claim_out(out, force)
        write_actor_config(out, cfg, opts, **({"resumed_from_episode": point.episode} if point else {}))
        if not quiet:
            again = f", resuming at episode {point.episode}" if point else ""
            print(f"run {opts.run} on {opts.endpoint}{again}, results in {out}/", flush=True)
        secret = None if opts.tls else new_secret()  # TLS runs authenticate by certificate instead
        with LiveView(opts, view_port, secret) if view else contextlib.nullcontext():
            return _run(cfg, opts, out, quiet=quiet, trace=trace, point=point, secret=secret)


def _resume(out: Path):
    """The config, fresh options and resume point of the interrupted run in ``out``."""
    try:
        saved = json.loads((out / "config.json").read_text())
        cfg = RunConfig.from_dict(saved["config"])
        opts = ActorOptions(**saved["options"])
    except FileNotFoundError:
        raise ValueError(f"{out}: no config.json, so no run to resume") from None
    except (KeyError, TypeError, ValueError) as exc:  # damaged JSON, or a config or options it refuses
        raise ValueError(f"{out}/config.json is not an srmr run's ({type(exc).__name__}: {exc})") from None
    if _finished(out, cfg):
        raise ValueError(f"{out} holds a finished run ({cfg.episodes} episodes): nothing to resume")
    if not opts.router and not opts.listen:
        opts = opts.fresh()
    point = resume_point(out, split_ids(cfg.n_modules, opts.procs), cfg)
    for warning in (point.note, "the checkpoints carry no config (written by an older srmr): config.json is taken "
                    "as it is" if point.unchecked else ""):
        if warning:
            print(f"warning: {warning}", file=sys.stderr, flush=True)
    return cfg, opts, point


def _finished(out: Path, cfg: RunConfig) -> bool:
    """Whether world.json says the run in ``out`` finished (a damaged world.json says nothing: the
    resumed run writes it anew)."""
    try:
        world = json.loads((out / "world.json").read_text())
        return world.get("stop_reason") == "finished" and world.get("episodes_done") == cfg.episodes
    except (OSError, ValueError, AttributeError):
        return False


class LiveView:
    """``srmr run --view``: the view server in a process of its own for the run's duration."""

    def __init__(self, opts: ActorOptions, port: int, secret: str | None = None, timeout: float = 30.0) -> None:
        import multiprocessing as mp

        from .view_cli import view_process

        ctx = mp.get_context("spawn")
        mine, theirs = ctx.Pipe(duplex=False)
        self._proc = ctx.Process(target=view_process, args=(opts.to_json(), port, theirs, secret),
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


def _run(cfg: RunConfig, opts: ActorOptions, out: Path, *, quiet: bool, trace: str | Path | None, point,
         secret: str | None):
    bar = EpisodeBar(total=cfg.episodes, unit="ep",
                     desc=f"run {cfg.learner}/{cfg.agreement} {cfg.final_shape.name} ({opts.procs} procs)",
                     disable=quiet, initial=point.episode if point else 0)

    def on_end(ep: int, reward: float) -> None:
        bar.update(1)
        bar.set_postfix(reward=f"{reward:+.2f}")

    failed = None
    try:
        result = run_actors(cfg, opts, out, on_end=on_end, trace=trace, resume=point, secret=secret,
                            secure=secret is not None)
    except RunFailed as exc:
        if exc.result is None:  # refused before anything ran: nothing to plot or sum up
            raise
        failed, result = exc, exc.result
    finally:
        bar.close()
    files = _finish(cfg, out, result, quiet=quiet, trace=trace, failed=failed is not None)
    if failed is not None:
        raise RunFailed(failed.reason, files=files, result=result) from None
    return result


def _finish(cfg: RunConfig, out: Path, result: ActorRun, *, quiet: bool, trace: str | Path | None = None,
            failed: bool = False) -> tuple[str, ...]:
    """The learning curve and the summary lines of an actor run (a failed one too: what it kept);
    returns the results files it left."""
    rewards = np.atleast_1d(result.rewards)
    gait = evaluate_gait(cfg, runs=10, seed=cfg.seed).mean
    files = [name for name in ("config.json", "metrics.csv", "policy.npz", "world.json") if (out / name).exists()]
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
        print(f"messages sent by the world: {result.world.get('messages_sent', 0)}; {rejects_line(result.world)}")
        stale = result.world.get("stale_policies")
        if stale:
            print(f"policies of modules {', '.join(stale)} are from their last checkpoint "
                  f"(episodes {', '.join(map(str, stale.values()))})")
        if trace is not None and Path(trace).exists():
            from .trace_cli import summary_line

            print(summary_line(trace))
    if not quiet or failed:  # a failed run always says what it kept
        print(f"results in {out}/ ({', '.join(files) or 'nothing written'})")
    return tuple(files)


def rejects_line(world: dict) -> str:
    """The run's rejected messages, and what they mean for its results."""
    kinds: dict[str, int] = {}
    for counts in (world.get("rejects", {}), world.get("module_rejects", {})):
        if not isinstance(counts, dict):  # a world's own world.json sums its modules' rejects over the kinds
            counts = {"of kinds the modules did not say": counts} if isinstance(counts, int) else {}
        for kind, n in counts.items():
            kinds[kind] = kinds.get(kind, 0) + n
    total = sum(kinds.values())
    if not total:
        return "rejected messages: 0 (every message received passed its checks)"
    by_kind = ", ".join(f"{k} {n}" for k, n in kinds.items() if n)
    return (f"rejected messages: {total} ({by_kind}); each was ignored and changed nothing. 'episode' rejects are "
            "late messages of an episode already finished; any other kind means a foreign or broken sender: "
            "see world.json")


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
    """The world service alone, for runs whose module processes are started by hand; ``srmr merge OUT``
    then completes OUT as ``srmr run`` would have."""
    check_actor_config(cfg)
    out = Path(out)
    check_before_launch(cfg, opts, out)
    secret = None if opts.tls else _secret(secret_file, create=True)
    for stale in (out / "parts").glob("*.npz") if (out / "parts").exists() else ():
        stale.unlink()
    write_actor_config(out, cfg, opts)
    print(f"world of run {opts.run} on {opts.router or opts.endpoint}, config digest {config_digest(cfg)}",
          flush=True)
    reason = serve_world_files(cfg, opts, out, secret=secret)
    if reason != "finished":
        raise RunFailed(reason)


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
    try:
        merge_parts(out, cfg.n_modules)  # refused before anything is written: every module needs a policy
    except RuntimeError as exc:
        raise ValueError(f"merge: {exc}; give the --out directories of every srmr modules process") from None
    result = collect(cfg, out)
    _finish(cfg, out, result, quiet=False)
    return result


def modules_only(cfg: RunConfig, opts: ActorOptions, ids: list[int], out: str | Path, *,
                 secret_file: str | None = None) -> None:
    """Module actors ``ids`` for a world started by hand (same run id, flags and secret)."""
    check_actor_config(cfg)
    bad = [i for i in ids if not 0 <= i < cfg.n_modules]
    if bad:
        raise ValueError(f"module ids {bad} are outside 0..{cfg.n_modules - 1} for shape {cfg.final_shape.name}")
    check_writable(out)
    secret = None if opts.tls else _secret(secret_file, create=False)
    reason = host_modules_files(cfg, opts, ids, out, secret=secret)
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


def router(opts: ActorOptions) -> None:
    """A bare Zenoh router for runs spread over several hosts; runs until interrupted."""
    from srmr_actors.transport.network import router_session_config
    from srmr_actors.transport.router import serve_router

    config = router_session_config(opts)
    print(f"zenoh router listening on {config.get_json('listen/endpoints')}"
          f"{' (TLS, run ' + opts.run + ')' if opts.tls else ''}; Ctrl-C stops it", flush=True)
    asyncio.run(serve_router(config))
