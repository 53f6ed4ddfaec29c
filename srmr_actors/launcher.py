"""``srmr run``: the world service and P module processes over real Zenoh sockets (docs/DESIGN.md §5).

Processes are started with ``spawn``. The launcher watches the world's control key for progress,
stops everything on Ctrl-C (each child saves what it has), merges the module policies and writes
the same results directory as ``srmr learn``.
"""

from __future__ import annotations

import asyncio
import json
import logging
import multiprocessing as mp
import os
import signal
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .config import RunConfig
from .options import ActorOptions

__all__ = ["ActorRun", "run_actors", "collect", "split_ids", "world_process", "modules_process", "merge_parts",
           "agreement_history", "learn_over_zenoh"]

log = logging.getLogger("srmr.launcher")


def split_ids(n: int, procs: int) -> list[list[int]]:
    """Contiguous blocks of module ids, one per process (fewer processes than modules if needed)."""
    procs = max(1, min(procs, n))
    bounds = np.linspace(0, n, procs + 1).round().astype(int)
    return [list(range(bounds[k], bounds[k + 1])) for k in range(procs)]


def _quiet_interrupts() -> None:
    """Children stop when the launcher tells them to, not on the terminal's Ctrl-C."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _stop_on_sigterm(loop: asyncio.AbstractEventLoop, task: asyncio.Task) -> None:
    loop.add_signal_handler(signal.SIGTERM, task.cancel)


def world_process(cfg_json: str, opts_json: str, out: str, agree_values: list[float] | None = None) -> None:
    """Process entry: run the world service, write metrics.csv and world.json (also when stopped)."""
    _quiet_interrupts()
    from .files import write_csv, write_json
    from .world_service import serve_world

    cfg = RunConfig.from_dict(json.loads(cfg_json))
    opts = ActorOptions(**json.loads(opts_json))
    out_dir = Path(out)
    state: dict = {}

    def checkpoint(world, rec=None) -> None:
        recs = world.records
        write_csv(out_dir / "metrics.csv", {
            "episode": [r.episode for r in recs], "reward": [r.reward for r in recs],
            "agreed_reward": [r.agreed_reward for r in recs], "wall_s": [r.wall_s for r in recs],
            "play_s": [r.play_s for r in recs], "agree_s": [r.agree_s for r in recs],
            "module_messages": [r.module_msgs for r in recs], "agree_messages": [r.agree_msgs for r in recs],
            "missed_turns": [r.missed for r in recs], "alive": [r.alive for r in recs],
        })
        write_json(out_dir / "world.json", {
            "episodes_done": len(recs), "stop_reason": world.stop_reason, "rejects": world.rejects.as_dict(),
            "module_rejects": sum(world.module_rejects.values()), "messages_sent": world.messages_sent,
            "alive_at_end": sorted(world.alive), "modules": world.n, "deaths": world.deaths,
        })

    def on_episode(world, rec) -> None:
        state["world"] = world
        if rec.episode % opts.checkpoint_every == 0:
            checkpoint(world)

    async def main() -> None:
        task = asyncio.current_task()
        _stop_on_sigterm(asyncio.get_running_loop(), task)
        world = None
        try:
            values = None if agree_values is None else np.array(agree_values, dtype=np.float64)
            world = await serve_world(cfg, opts, on_episode, values)
        finally:
            world = world or state.get("world")
            if world is not None:
                checkpoint(world)

    try:
        asyncio.run(main())
    except (asyncio.CancelledError, TimeoutError) as exc:
        (out_dir / "world.error").write_text(f"{type(exc).__name__}: {exc}\n")


def modules_process(cfg_json: str, opts_json: str, ids: list[int], out: str) -> str | None:
    """Process entry: host module actors ``ids`` until the world stops; what went wrong, if anything
    (a timeout), for ``srmr modules`` to exit non-zero with (the launcher learns it from the world)."""
    _quiet_interrupts()
    from .module_actor import host_modules

    cfg = RunConfig.from_dict(json.loads(cfg_json))
    opts = ActorOptions(**json.loads(opts_json))

    async def main() -> None:
        _stop_on_sigterm(asyncio.get_running_loop(), asyncio.current_task())
        await host_modules(cfg, opts, ids, Path(out))

    try:
        asyncio.run(main())
    except asyncio.CancelledError:
        pass
    except TimeoutError as exc:
        return str(exc)
    return None


def merge_parts(out: Path, n: int) -> tuple[np.ndarray, dict[str, int], dict[int, int]]:
    """Every module's theta from out/parts/ in id order, the modules' reject counts per kind, and the
    episode each module's saved policy stems from (a dead process leaves its last checkpoint)."""
    thetas: dict[int, np.ndarray] = {}
    episodes: dict[int, int] = {}
    rejects: dict[str, int] = {}
    for part in sorted((out / "parts").glob("modules-*.npz")):
        with np.load(part) as data:
            for mid, th, ep in zip(data["ids"], data["theta"], data["episodes"]):
                thetas[int(mid)] = th
                episodes[int(mid)] = int(ep)
            for kind, count in json.loads(str(data["rejects"])).items():
                rejects[kind] = rejects.get(kind, 0) + count
    missing = sorted(set(range(n)) - set(thetas))
    if missing:
        raise RuntimeError(f"no policy was saved for modules {missing}")
    return np.array([thetas[i] for i in range(n)]), rejects, episodes


@dataclass(frozen=True)
class ActorRun:
    """What a finished actor run left behind."""

    out: Path
    theta: np.ndarray
    rewards: np.ndarray
    stop_reason: str
    world: dict
    seconds: float


async def _watch_progress(opts: ActorOptions, on_end: Callable[[int, float], None], stop: asyncio.Event) -> None:
    from .transport import keys
    from .transport.bus import Bus
    from .transport.codec import WORLD, Reject, decode
    from .network import session_config
    from .transport.messages import CTL

    async with Bus(session_config(opts, "recorder")) as bus:
        inbox = bus.subscribe(keys.world_ctl(opts.run))
        while not stop.is_set():
            try:
                rec = await inbox.get(0.2)
                m = decode(rec.payload, CTL, run=opts.run, senders={WORLD})
            except (TimeoutError, Reject):
                continue
            if m.body["cmd"] == "end":
                on_end(m.ep, m.body.get("reward", 0.0))


def run_actors(cfg: RunConfig, opts: ActorOptions, out: str | Path, *,
               on_end: Callable[[int, float], None] | None = None,
               kill_after: tuple[int, float] | None = None,
               agree_values: np.ndarray | None = None,
               trace: str | Path | None = None) -> ActorRun:
    """Start the world and the module processes, wait for the end, merge results into ``out``.

    ``trace=FILE`` records every message of the run to an MCAP file (``srmr run --trace``): the
    recorder process reaches the world before the modules start (they bootstrap through it, so
    nothing they send is missed), and stops after everyone else.

    ``kill_after=(process index, episode)`` kills that module process with SIGKILL once the episode
    has ended (fault tests); the kill time goes into world.json as ``killed_at``.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    for stale in (out / "parts").glob("*.npz") if (out / "parts").exists() else ():
        stale.unlink()
    ctx = mp.get_context("spawn")
    cfg_json, opts_json = cfg.to_json(), opts.to_json()
    values = None if agree_values is None else [float(v) for v in agree_values]
    world = ctx.Process(target=world_process, args=(cfg_json, opts_json, str(out), values), name="srmr-world")
    blocks = split_ids(cfg.n_modules, opts.procs)
    # --trace: the module processes bootstrap through the recorder's listener (trace/recorder.py)
    trace_listen = None
    if trace is not None:
        from .transport.config import free_port

        trace_listen = f"tcp/127.0.0.1:{free_port()}"
    mods_json = opts_json if trace_listen is None else opts.replace(endpoint=trace_listen).to_json()
    mods = [ctx.Process(target=modules_process, args=(cfg_json, mods_json, ids, str(out)),
                        name=f"srmr-modules-{ids[0]}") for ids in blocks]
    t0 = time.perf_counter()
    world.start()
    # -- trace (docs/DESIGN.md §6): the recorder reaches the world, then the modules bootstrap through it --
    recorder = None
    if trace is not None:
        from .trace.recorder import RecorderProcess

        try:
            recorder = RecorderProcess(ctx, trace, opts, trace_listen,
                                       {"config": cfg_json, "options": opts_json}, opts.startup_timeout)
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
    try:
        if on_end is not None or kill_after is not None:
            asyncio.run(_supervise(opts, world, mods, on_end, kill_after, killed))
        else:
            world.join()
    except KeyboardInterrupt:
        interrupted = True
        for p in procs:
            if p.is_alive():
                os.kill(p.pid, signal.SIGTERM)
    finally:
        deadline = time.monotonic() + 20
        for p in procs:
            p.join(max(0.1, deadline - time.monotonic()))
        for p in procs:
            if p.is_alive():
                p.kill()
                p.join(5)
        if recorder is not None:  # --trace: after everyone else, so it has the world's stop too
            recorder.stop()
    seconds = time.perf_counter() - t0
    if interrupted:
        raise KeyboardInterrupt
    return collect(cfg, out, seconds, killed)


async def _supervise(opts, world, mods, on_end, kill_after, killed: dict) -> None:
    stop = asyncio.Event()

    def ended(ep: int, reward: float) -> None:
        if on_end is not None:
            on_end(ep, reward)
        if kill_after is not None and ep >= kill_after[1] and not killed:
            mods[kill_after[0]].kill()
            killed["killed_at"] = time.time()

    watcher = asyncio.create_task(_watch_progress(opts, ended, stop))
    try:
        while world.is_alive():
            await asyncio.sleep(0.05)
    finally:
        stop.set()
        await asyncio.gather(watcher, return_exceptions=True)


def collect(cfg: RunConfig, out: Path, seconds: float | None = None, extra: dict | None = None) -> ActorRun:
    """Merge out/parts/ into out/policy.npz and the modules' counts into world.json; ``seconds``
    defaults to the sum of the episodes' wall times."""
    from .files import write_json
    from .policy import save_policy

    error = out / "world.error"
    world = json.loads((out / "world.json").read_text()) if (out / "world.json").exists() else {}
    if error.exists() and not world.get("episodes_done"):
        raise RuntimeError(f"the world service failed: {error.read_text().strip()}")
    theta = None
    if (out / "parts").exists():
        theta, module_rejects, episodes = merge_parts(out, cfg.n_modules)
        save_policy(out / "policy.npz", theta, cfg)
        world["module_rejects"] = module_rejects
        world["policy_episodes"] = episodes
    world.update(extra or {})
    if world:
        write_json(out / "world.json", world)
    rewards = np.loadtxt(out / "metrics.csv", delimiter=",", skiprows=1, usecols=1, ndmin=1) \
        if (out / "metrics.csv").exists() else np.array([])
    if seconds is None:
        seconds = float(np.loadtxt(out / "metrics.csv", delimiter=",", skiprows=1, usecols=3, ndmin=1).sum()) \
            if (out / "metrics.csv").exists() else 0.0
    return ActorRun(out, theta, rewards, world.get("stop_reason", ""), world, seconds)


def agreement_history(out: str | Path) -> np.ndarray:
    """Rows (module id, round, wall time, estimate) of every module's last agreement, from out/parts/."""
    rows = [np.load(part)["history"] for part in sorted(Path(out, "parts").glob("modules-*.npz"))]
    return np.vstack(rows) if rows else np.zeros((0, 4))


def learn_over_zenoh(cfg: RunConfig, out: str | Path, *, delay: str = "0", loss: float = 0.0, procs: int = 2,
                     progress: Callable[[int], None] | None = None) -> ActorRun:
    """One learning run of the actor engine on a fresh port and run id (experiments use it like train)."""
    import uuid

    from .transport.config import free_port

    opts = ActorOptions(run=f"x{uuid.uuid4().hex[:10]}", endpoint=f"tcp/127.0.0.1:{free_port()}", procs=procs,
                        delay=delay, loss=loss)
    return run_actors(cfg, opts, out, on_end=(lambda ep, r: progress(1)) if progress else None)
