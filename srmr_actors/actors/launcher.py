"""``srmr run``: the world service and P module processes over real Zenoh sockets (docs/DESIGN.md §5).

Processes are started with ``spawn``. The launcher watches the world's control key for progress,
stops everything on Ctrl-C (each child saves what it has), merges the module policies and writes
the same results directory as ``srmr learn``.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import multiprocessing as mp
import os
import shutil
import signal
import sys
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from ..config import ACTOR_MAX_MODULES, RunConfig, same_setup
from ..files import module_part
from ..parent_watch import stop_with_parent
from ..transport.options import ActorOptions

__all__ = ["ActorRun", "RunFailed", "run_actors", "collect", "check_before_launch", "serve_world_files", "host_modules_files", "split_ids", "world_process", "modules_process", "merge_parts",
           "agreement_history", "learn_over_zenoh", "resumable_episodes"]

log = logging.getLogger("srmr.launcher")


def split_ids(n: int, procs: int) -> list[list[int]]:
    """Contiguous blocks of module ids, one per process (fewer processes than modules if needed)."""
    procs = max(1, min(procs, n))
    bounds = np.linspace(0, n, procs + 1).round().astype(int)
    return [list(range(bounds[k], bounds[k + 1])) for k in range(procs)]


class RunFailed(RuntimeError):
    """A run, or one part of it, ended otherwise than by finishing; the message is the line to show.

    ``reason`` is that line, ``files`` the results files the run left (names in its results directory),
    ``result`` the :class:`ActorRun` of what it kept (None when it failed before it started)."""

    def __init__(self, reason: str, *, files: tuple[str, ...] = (), result: ActorRun | None = None) -> None:
        super().__init__(reason)
        self.reason = reason
        self.files = tuple(files)
        self.result = result


def _quiet_interrupts() -> None:
    """Children stop when the launcher tells them to, not on the terminal's Ctrl-C."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _stop_on_sigterm(loop: asyncio.AbstractEventLoop, task: asyncio.Task) -> None:
    loop.add_signal_handler(signal.SIGTERM, task.cancel)


def _as_child(part: str, out: str, body: Callable[[], None]) -> None:
    """A child process's body: a failure becomes one line in out/<part>.error (the traceback of an
    unexpected one below it, for the record) and exit status 1, never a traceback on the terminal;
    its log is out/<part>.log."""
    _quiet_interrupts()
    stop_with_parent()
    try:  # warnings (a module went away, the first reject of a kind) go to out/<part>.log, not the terminal
        handler: logging.Handler = logging.FileHandler(Path(out, f"{part}.log"), delay=True)
    except OSError:
        handler = logging.NullHandler()
    handler.setFormatter(logging.Formatter("%(asctime)s %(name)s %(levelname)s: %(message)s"))
    logging.basicConfig(level=logging.WARNING, handlers=[handler], force=True)
    logging.raiseExceptions = False  # a log line the disk has no room for is lost, not a traceback on stderr
    try:
        body()
    except RunFailed as exc:
        _write_error(out, part, str(exc))
        sys.exit(1)
    except Exception as exc:  # a bug or the machine: still one line, and the details on disk
        _write_error(out, part, f"{part} crashed: {type(exc).__name__}: {exc}", traceback.format_exc())
        sys.exit(1)


def _write_error(out: str, part: str, line: str, details: str = "") -> None:
    with contextlib.suppress(OSError):
        Path(out, f"{part}.error").write_text(line.replace("\n", " ") + "\n" + details)


def serve_world_files(cfg: RunConfig, opts: ActorOptions, out: str | Path, agree_values: list[float] | None = None,
                      secret: str | None = None, resume=None) -> str:
    """Run the world service, writing metrics.csv and world.json as it goes (and when stopped);
    returns why it stopped, or raises RunFailed (endpoint taken, timeouts, results not writable)."""
    from ..files import append_csv, write_json
    from ..transport.config import listen_refusal
    from .metrics import metrics_columns
    from .resume import save_world_checkpoint
    from .world_service import serve_world

    refusal = None if opts.router else listen_refusal(opts.listen or opts.endpoint, tls=bool(opts.tls))
    if refusal:
        raise RunFailed(f"world: {refusal}")
    out_dir = Path(out)
    state: dict = {}

    def checkpoint(world) -> None:
        recs = world.records
        written = state.get("written", 0)
        fresh = not 0 < written <= len(recs)  # a new file, or records replaced (a resumed world)
        new = recs if fresh else recs[written:]
        append_csv(out_dir / "metrics.csv", metrics_columns(new), fresh=fresh)
        state["written"] = len(recs)
        write_json(out_dir / "world.json", {
            "episodes_done": len(recs), "stop_reason": world.stop_reason, "rejects": world.rejects.as_dict(),
            "module_rejects": sum(world.module_rejects.values()), "messages_sent": world.messages_sent,
            "alive_at_end": sorted(world.alive), "modules": world.n, "deaths": world.deaths,
            "run": opts.run, "endpoint": opts.endpoint,
        })

    def on_episode(world, rec) -> None:
        state["world"] = world
        if rec.episode % opts.checkpoint_every == 0:
            checkpoint(world)
            save_world_checkpoint(out_dir, world)

    async def main() -> str:
        task = asyncio.current_task()
        _stop_on_sigterm(asyncio.get_running_loop(), task)
        world = None
        try:
            values = None if agree_values is None else np.array(agree_values, dtype=np.float64)
            world = await serve_world(cfg, opts, on_episode, values, secret, resume)
            return world.stop_reason
        finally:
            world = world or state.get("world")
            if world is not None:
                checkpoint(world)

    try:
        return asyncio.run(main())
    except asyncio.CancelledError:
        return "interrupted"
    except (TimeoutError, ConnectionError) as exc:
        raise RunFailed(str(exc)) from None
    except OSError as exc:
        raise RunFailed(f"world: cannot write the results in {out}: {exc.strerror} ({exc.filename})") from None


def world_process(cfg_json: str, opts_json: str, out: str, agree_values: list[float] | None = None,
                  secret: str | None = None, resume=None) -> None:
    """Process entry: the world service; exit status 1 (and out/world.error) unless it finished."""
    def body() -> None:
        reason = serve_world_files(RunConfig.from_dict(json.loads(cfg_json)), ActorOptions(**json.loads(opts_json)),
                                   out, agree_values, secret, resume)
        if reason != "finished":
            raise RunFailed(reason)

    _as_child("world", out, body)


def host_modules_files(cfg: RunConfig, opts: ActorOptions, ids: list[int], out: str | Path,
                       secret: str | None = None, resume: tuple[Path, int] | None = None,
                       on_joined: Callable[[], None] | None = None) -> str:
    """Host module actors ``ids`` until the world stops; returns the world's reason or raises RunFailed.
    ``on_joined`` is called once they have all joined the run."""
    from .module_actor import JoinRefused, host_modules

    name = f"modules {ids[0]}-{ids[-1]}" if len(ids) > 1 else f"module {ids[0]}"

    async def main() -> str:
        _stop_on_sigterm(asyncio.get_running_loop(), asyncio.current_task())
        return await host_modules(cfg, opts, ids, Path(out), secret, resume, on_joined)

    try:
        return asyncio.run(main())
    except asyncio.CancelledError:
        return "interrupted"
    except (JoinRefused, TimeoutError, ConnectionError) as exc:
        raise RunFailed(f"{name}: {exc}") from None
    except OSError as exc:
        raise RunFailed(f"{name}: cannot write the policies in {out}: {exc.strerror} ({exc.filename})") from None


def modules_process(cfg_json: str, opts_json: str, ids: list[int], out: str, secret: str | None = None,
                    resume: tuple[Path, int] | None = None, joined=None) -> None:
    """Process entry: module actors ``ids``; exit status 1 (and out/modules-ID.error) unless the run
    finished. ``joined`` (a multiprocessing Event) is set once its modules have joined the run."""
    def body() -> None:
        reason = host_modules_files(RunConfig.from_dict(json.loads(cfg_json)), ActorOptions(**json.loads(opts_json)),
                                    ids, out, secret, resume, None if joined is None else joined.set)
        if reason not in ("finished", "interrupted"):
            raise RunFailed(f"modules {ids[0]}-{ids[-1]}: {reason}")

    _as_child(module_part(ids), out, body)


def merge_parts(out: Path, n: int) -> tuple[np.ndarray, dict[str, int], dict[int, int]]:
    """Every module's theta from out/parts/ in id order, the modules' reject counts per kind, and the
    episode each module's saved policy stems from (a dead process leaves its last checkpoint)."""
    thetas: dict[int, np.ndarray] = {}
    episodes: dict[int, int] = {}
    rejects: dict[str, int] = {}
    for part in sorted((out / "parts").glob("modules-*.npz")):
        try:
            with np.load(part, allow_pickle=False) as data:
                for mid, th, ep in zip(data["ids"], np.array(data["theta"], np.float64), data["episodes"]):
                    thetas[int(mid)] = th
                    episodes[int(mid)] = int(ep)
                for kind, count in json.loads(str(data["rejects"])).items():
                    rejects[kind] = rejects.get(kind, 0) + int(count)
        except Exception as exc:  # noqa: BLE001 - a damaged archive fails in any of numpy's and zipfile's ways
            raise RuntimeError(f"{part} is damaged ({type(exc).__name__}: {exc})") from None
    missing = sorted(set(range(n)) - set(thetas))
    if missing:
        raise RuntimeError(f"no policy was saved for modules {missing}")
    return np.array([thetas[i] for i in range(n)]), rejects, episodes


@dataclass(frozen=True)
class ActorRun:
    """What an actor run left behind, finished or not."""

    out: Path
    theta: np.ndarray | None
    rewards: np.ndarray
    stop_reason: str
    world: dict
    seconds: float
    failure: str = ""
    """Empty if every part finished; else the one line that says what went wrong first (run_actors
    raises it as RunFailed, whose ``result`` this is)."""
    files: tuple[str, ...] = ()
    """The results files the run left in ``out`` (names), for the summary."""


async def _watch_progress(opts: ActorOptions, on_end: Callable[[int, float], None], stop: asyncio.Event,
                          secret: str | None) -> None:
    from ..transport import keys
    from ..transport.bus import Bus
    from ..transport.codec import WORLD, Reject, decode
    from ..transport.messages import CTL
    from ..transport.network import session_config

    async with Bus(session_config(opts, "recorder", secret=secret)) as bus:
        inbox = bus.subscribe(keys.world_ctl(opts.run))
        while not stop.is_set():
            try:
                rec = await inbox.get(0.2)
                m = decode(rec.payload, CTL, run=opts.run, senders={WORLD})
            except (TimeoutError, Reject):
                continue
            if m.body["cmd"] == "end":
                on_end(m.ep, m.body.get("reward", 0.0))


def check_before_launch(cfg: RunConfig, opts: ActorOptions, out: Path) -> None:
    """What would fail later, refused now with one line and before any process starts: a robot larger
    than the actor engine takes, a Zenoh config file zenoh refuses, a bad or taken endpoint, a results
    directory that cannot be written."""
    from ..files import check_writable
    from ..transport.config import listen_refusal, user_zenoh_config

    if cfg.n_modules > ACTOR_MAX_MODULES:
        raise ValueError(f"shape {cfg.final_shape.name} has {cfg.n_modules:,} modules; the actor engine "
                         f"takes at most {ACTOR_MAX_MODULES:,} (srmr learn takes more)")
    if opts.zenoh_config:
        user_zenoh_config(opts.zenoh_config)
    # ValueError for tls/... (without --tls), localhost, port 174813; through a router the world listens nowhere
    refusal = None if opts.router else listen_refusal(opts.listen or opts.endpoint, tls=bool(opts.tls))
    if refusal:
        raise RunFailed(refusal)
    check_writable(out)


def _warn_replaced_credentials(opts: ActorOptions) -> None:
    """One line on stderr naming the user's Zenoh credential settings the run's own replace (each part
    also logs those of its session)."""
    from ..transport.config import (CREDENTIAL_SETTINGS, user_settings, user_zenoh_config,
                                    warn_replaced_credentials)

    if opts.zenoh_config:
        theirs = user_settings(user_zenoh_config(opts.zenoh_config), CREDENTIAL_SETTINGS)
        warn_replaced_credentials(opts.zenoh_config, list(theirs),
                                  lambda line: print(f"warning: {line}", file=sys.stderr, flush=True))


def run_actors(cfg: RunConfig, opts: ActorOptions, out: str | Path, *,
               on_end: Callable[[int, float], None] | None = None,
               kill_after: tuple[int, float] | None = None,
               agree_values: np.ndarray | None = None,
               trace: str | Path | None = None,
               secure: bool = True,
               resume=None,
               secret: str | None = None) -> ActorRun:
    """Start the world and the module processes, wait for the end, merge results into ``out``.

    ``resume``: a :class:`resume.ResumePoint` of a run in ``out`` to continue from.

    ``secure``: the run gets a fresh secret, handed to every child as a spawn argument, and its
    sessions authenticate with it (transport/auth.py): a process without it cannot connect.
    ``out/observer.key`` (mode 0600) keeps the observer's credential alone, for watchers.

    ``trace=FILE`` records every message of the run to an MCAP file (``srmr run --trace``): the
    recorder process reaches the world before the modules start (they bootstrap through it, so
    nothing they send is missed), and stops after everyone else.

    ``kill_after=(process index, episode)`` kills that module process with SIGKILL once the episode
    has ended (fault tests); the kill time and the episodes ended by then go into world.json as
    ``killed_at`` and ``killed_after_episode``.

    Whatever ends the run, the results of every completed episode are written; then a run of which a
    part failed raises :class:`RunFailed` (its one line, the files written and the ActorRun of what was
    kept), and KeyboardInterrupt is re-raised.
    """
    from ..files import drop_partial_writes
    from ..transport.auth import OBSERVER_KEY, new_secret, write_observer_key

    out = Path(out)
    check_before_launch(cfg, opts, out)
    if secure or opts.tls:
        _warn_replaced_credentials(opts)
    for stale in [*out.glob("*.error"), *out.glob("*.log"),
                  *((out / "parts").glob("*.npz") if (out / "parts").exists() else ())]:
        stale.unlink()
    if secure and secret is None and not opts.tls:  # TLS runs authenticate by certificate
        secret = new_secret()
    if not secure:
        secret = None
    if secret is not None:  # what lets srmr view DIR and srmr record --from DIR in: subscribing only
        write_observer_key(out / OBSERVER_KEY, secret)
    else:
        (out / OBSERVER_KEY).unlink(missing_ok=True)
    if agree_values is not None and not opts.value_bound:  # receivers bound agreed values by the largest
        opts = opts.replace(value_bound=float(np.abs(agree_values).max()) or 1.0)
    ctx = mp.get_context("spawn")
    cfg_json, opts_json = cfg.to_json(), opts.to_json()
    values = None if agree_values is None else [float(v) for v in agree_values]
    world = ctx.Process(target=world_process, args=(cfg_json, opts_json, str(out), values, secret, resume),
                        name="srmr-world")
    blocks = split_ids(cfg.n_modules, opts.procs)
    # --trace: the module processes bootstrap through the recorder's listener (trace/recorder.py)
    trace_listen = None
    if trace is not None:
        from ..transport.config import free_port

        trace_listen = f"tcp/127.0.0.1:{free_port()}"
    mods_opts = opts if trace_listen is None else opts.replace(endpoint=trace_listen)
    joined = [ctx.Event() for _ in blocks]
    mods = [ctx.Process(target=modules_process, name=f"srmr-modules-{ids[0]}",
                        args=(cfg_json, mods_json, ids, str(out), secret,
                              None if resume is None else (resume.modules[ids[0]], resume.episode), event))
            for ids, mods_json, event in zip(blocks, _mesh(mods_opts, len(blocks)), joined)]
    t0 = time.perf_counter()
    world.start()
    # -- trace (docs/DESIGN.md §6): the recorder reaches the world, then the modules bootstrap through it --
    recorder = None
    if trace is not None:
        from ..trace.recorder import RecorderProcess

        try:
            recorder = RecorderProcess(ctx, trace, opts, trace_listen,
                                       {"config": cfg_json, "options": opts_json}, opts.startup_timeout, secret)
        except BaseException:
            world.kill()
            world.join(5)
            raise
    # -- end trace -----------------------------------------------------------------------------
    for p in mods:
        p.start()
    procs = [world, *mods]
    interrupted = False
    killed: dict = {}
    unjoined = None
    try:
        unjoined = asyncio.run(_supervise(opts, world, mods, joined, on_end, kill_after, killed, secret))
    except KeyboardInterrupt:
        interrupted = True
        _terminate(procs)
    finally:
        deadline = time.monotonic() + 20
        for p in procs:
            p.join(max(0.1, deadline - time.monotonic()))
        for p in procs:
            if p.is_alive():
                p.kill()
                p.join(5)
            if p.exitcode is not None and p.exitcode < 0:
                drop_partial_writes(out, p.pid)
        if recorder is not None:  # --trace: after everyone else, so it has the world's stop too
            recorder.stop()
    seconds = time.perf_counter() - t0
    world_info = json.loads((out / "world.json").read_text()) if (out / "world.json").exists() else {}
    failure = _failure(out, world, mods, blocks, world_info, unjoined)
    result = collect(cfg, out, seconds, killed, failure)
    if interrupted:
        raise KeyboardInterrupt
    if result.failure:
        raise RunFailed(result.failure, files=result.files, result=result)
    return result


def _mesh(opts: ActorOptions, procs: int) -> list[str]:
    """Each module process's options: on one machine, a port of its own and the earlier processes'
    endpoints to connect to, so the mesh does not depend on gossip (a router run needs neither)."""
    if opts.router or opts.listen:
        return [opts.to_json()] * procs
    from ..transport.config import free_port

    host = "127.0.0.1"
    listens = [f"tcp/{host}:{free_port()}" for _ in range(procs)]
    return [opts.replace(listen=listens[k], peers=tuple(listens[:k])).to_json() for k in range(procs)]


async def _supervise(opts, world, mods, joined, on_end, kill_after, killed: dict, secret: str | None) -> int | None:
    """Until the world process ends: progress from its control key, and the fault tests' kill.

    A module process that ends before its modules joined the run (its listen port taken, say) stops
    the run at once, rather than leaving the world to wait out its startup timeout; its index is
    returned. Once joined, a process that dies is the world's to notice (``--on-death``)."""
    stop = asyncio.Event()

    def ended(ep: int, reward: float) -> None:
        if on_end is not None:
            on_end(ep, reward)
        if kill_after is not None and ep >= kill_after[1] and not killed:
            mods[kill_after[0]].kill()
            killed["killed_at"] = time.time()
            killed["killed_after_episode"] = ep + 1  # episodes ended when the kill was sent

    watcher = asyncio.create_task(_watch_progress(opts, ended, stop, secret)) \
        if on_end is not None or kill_after is not None else None
    try:
        while world.is_alive():
            unjoined = next((k for k, p in enumerate(mods) if not p.is_alive() and not joined[k].is_set()), None)
            if unjoined is not None:
                _terminate([world, *mods])
                return unjoined
            await asyncio.sleep(0.05)
        # the world is gone: a process still waiting to join it never will
        _terminate([p for k, p in enumerate(mods) if not joined[k].is_set()])
        return None
    finally:
        stop.set()
        if watcher is not None:
            await asyncio.gather(watcher, return_exceptions=True)


def _terminate(procs) -> None:
    """SIGTERM: each saves what it has and exits."""
    for p in procs:
        if p.is_alive():
            os.kill(p.pid, signal.SIGTERM)


def _died(proc) -> str:
    code = proc.exitcode
    if code is not None and code < 0:
        return f"killed by {signal.Signals(-code).name}"
    return f"exit status {code}"


def _failure(out: Path, world, mods: list, blocks: list[list[int]], world_info: dict, unjoined: int | None) -> str:
    """The first thing that went wrong, in one line: the error of a module process that ended before
    it joined (the world was stopped for it), else the world's, else a module process's."""
    def first_line(path: Path) -> str:
        return path.read_text().splitlines()[0] if path.exists() and path.read_text().strip() else ""

    if unjoined is not None:
        ids = blocks[unjoined]
        return first_line(out / f"{module_part(ids)}.error") or \
            f"modules {ids[0]}-{ids[-1]} ended ({_died(mods[unjoined])}) before they joined the run"

    world_error = first_line(out / "world.error")
    if world_error:
        return world_error
    if world.exitcode != 0:
        done = world_info.get("episodes_done", 0)
        return f"the world service died ({_died(world)}) after {done} episodes"
    for ids, proc in zip(blocks, mods):
        line = first_line(out / f"{module_part(ids)}.error")
        if line:
            return line
        if proc.exitcode != 0:
            death = world_info.get("deaths", {}).get(str(ids[0]), {})
            when = f" during episode {death['episode']}" if "episode" in death else ""
            return f"modules {ids[0]}-{ids[-1]} died ({_died(proc)}){when}; their policies are their last checkpoint"
    return ""


def collect(cfg: RunConfig, out: Path, seconds: float | None = None, extra: dict | None = None,
            failure: str = "") -> ActorRun:
    """Merge out/parts/ into out/policy.npz and the modules' counts into world.json, whatever ended
    the run; ``seconds`` defaults to the sum of the episodes' wall times."""
    from ..files import write_json
    from ..policy import save_policy
    from .metrics import read_metrics

    try:
        world = json.loads((out / "world.json").read_text())
        world = world if isinstance(world, dict) else {}
    except (OSError, ValueError):  # none yet, or damaged: what follows writes it anew
        world = {}
    theta = None
    if (out / "parts").exists() and any((out / "parts").glob("modules-*.npz")):
        try:
            theta, module_rejects, episodes = merge_parts(out, cfg.n_modules)
        except RuntimeError as exc:
            failure = failure or str(exc)
        else:
            save_policy(out / "policy.npz", theta, cfg)
            world["module_rejects"] = module_rejects
            world["policy_episodes"] = episodes
            done = world.get("episodes_done", 0)
            stale = {i: ep for i, ep in episodes.items() if ep < done}
            if stale:
                world["stale_policies"] = {str(i): ep for i, ep in sorted(stale.items())}
    world.update(extra or {})
    if world:
        write_json(out / "world.json", world)
    metrics = read_metrics(out)
    if seconds is None:
        seconds = metrics.wall_s
    files = tuple(name for name in ("config.json", "metrics.csv", "policy.npz", "world.json")
                  if (out / name).exists())
    return ActorRun(out, theta, metrics.rewards, world.get("stop_reason", ""), world, seconds, failure, files)


def agreement_history(out: str | Path) -> np.ndarray:
    """Rows (module id, round, wall time, estimate) of every module's last agreement, from out/parts/."""
    rows = [np.load(part)["history"] for part in sorted(Path(out, "parts").glob("modules-*.npz"))]
    return np.vstack(rows) if rows else np.zeros((0, 4))


def learn_over_zenoh(cfg: RunConfig, out: str | Path, *, delay: str = "0", loss: float = 0.0, procs: int = 2,
                     progress: Callable[[int], None] | None = None) -> ActorRun:
    """One learning run of the actor engine on a fresh port and run id (experiments use it like train).

    The run checkpoints as ``srmr run`` does, so a trial cut short goes on from its newest checkpoint
    when it is run again with the same setup (``trial.json`` in ``out`` says which); the result's
    ``world`` then holds ``resumed_from_episode`` and ``resumed_s`` (the wall time of the
    earlier sittings' episodes, from metrics.csv). ``progress`` counts only this sitting's episodes."""
    from ..files import write_json
    from .metrics import read_metrics
    from .resume import resume_point

    out = Path(out)
    setup = {"config": cfg.to_dict(), "delay": delay, "loss": loss, "procs": procs}
    opts = ActorOptions.private(procs=procs, delay=delay, loss=loss)
    point, earlier = None, 0.0
    if (out / "trial.json").exists():
        if not same_setup(json.loads((out / "trial.json").read_text()), json.loads(json.dumps(setup))):
            raise RunFailed(f"{out} holds part of a trial of another setup; remove it to start that trial over")
        try:
            point = resume_point(out, split_ids(cfg.n_modules, procs), cfg)
        except ValueError as exc:
            # cut short before every part checkpointed: start over, unless that would throw away
            # more than the first checkpoints' worth of episodes (a damaged or half-copied trial)
            learned = read_metrics(out).episodes
            if learned > 2 * opts.checkpoint_every:
                raise RunFailed(f"{exc}, but metrics.csv holds {learned} episodes: not starting over "
                                "over them; restore its checkpoints, or remove it to start that trial over") from None
            point = None
    if point is None:
        if out.exists():
            shutil.rmtree(out)
        out.mkdir(parents=True)
        write_json(out / "trial.json", setup)
    else:
        earlier = read_metrics(out, point.episode).wall_s
    counted = point.episode if point else 0  # episodes of earlier sittings: not this one's progress

    def count_to(episodes: int) -> None:
        # by the episode number, not one per message: the watcher may subscribe after the first ends
        nonlocal counted
        if progress and episodes > counted:
            progress(episodes - counted)
            counted = episodes

    try:
        result = run_actors(cfg, opts, out, on_end=(lambda ep, r: count_to(ep + 1)) if progress else None,
                            resume=point)
    except RunFailed as exc:
        raise RunFailed(f"actor run in {out}: {exc.reason}", files=exc.files, result=exc.result) from None
    count_to(len(result.rewards))
    if point is None:
        return result
    return replace(result, world={**result.world, "resumed_from_episode": point.episode, "resumed_s": earlier})


def resumable_episodes(out: str | Path) -> int:
    """The episode a trial cut short in ``out`` goes on from when :func:`learn_over_zenoh` runs it
    again (0 if it would start afresh), so progress can count only the episodes still to learn."""
    from .resume import resume_point

    try:
        setup = json.loads(Path(out, "trial.json").read_text())
        cfg = RunConfig.from_dict(setup["config"])
        return resume_point(Path(out), split_ids(cfg.n_modules, setup["procs"]), cfg).episode
    except (OSError, ValueError, KeyError, TypeError):
        return 0
