"""``srmr view``: a web page on 127.0.0.1 that shows a run live, or a trace with a slider (aiohttp).

Live: one Zenoh session connects to the run's world endpoint and subscribes to the world's frames
(``@view/frame``, which the world publishes only while this subscriber exists), its control
messages (episode ends with the global reward) and the modules' agreement messages; the page gets
the state over server-sent events, at most ``_PUSH_HZ`` times a second. A view that hears nothing
of the run within its startup timeout ends with one line; once the run ends (the world's ``stop``,
or its liveliness token gone) the page says so and keeps what it showed. Trace: the trace is read
once; the page asks for one episode's frames (rebuilt from the recorded actions) and disagreement.

The server binds loopback only and answers only requests addressed to a loopback host name (a web
page elsewhere cannot reach it through DNS rebinding). The page's files ship in ``static/``.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import zenoh
from aiohttp import web

from srmr_actors.transport import keys
from srmr_actors.transport.auth import ObserverKey
from srmr_actors.transport.bus import Bus
from srmr_actors.transport.network import nothing_heard, session_config
from srmr_actors.transport.options import ActorOptions
from world.render import PALETTE

from .state import ViewState

__all__ = ["LiveSource", "TraceSource", "find_run", "serve"]

STATIC = Path(__file__).with_name("static")
_PUSH_HZ = 20.0
_LOOPBACK_HOSTS = {"127.0.0.1", "localhost", "[::1]"}


@dataclass(frozen=True)
class LiveSource:
    """A running run: the world's endpoint and the run id."""

    endpoint: str
    run: str
    network: ActorOptions | None = None
    """The run's router, certificates (the view shows the recorder's) and Zenoh config file."""
    secret: str | None = field(default=None, repr=False)
    """The run's secret (``srmr run --view`` hands it over, or ``--secret-file``): the view joins as an
    observer."""
    observer: ObserverKey | None = field(default=None, repr=False)
    """Only the observer's credential (the results directory's observer.key)."""

    def options(self) -> ActorOptions:
        """The run's options as the view joins it; ``startup_timeout`` bounds the wait for a first word."""
        return (self.network or ActorOptions()).replace(run=self.run, endpoint=self.endpoint)

    def session(self) -> zenoh.Config:
        return session_config(self.options(), "recorder", secret=self.secret, observer=self.observer)


@dataclass(frozen=True)
class TraceSource:
    """A trace file."""

    path: Path


async def find_run(endpoint: str, timeout: float, network: ActorOptions | None = None) -> str:
    """The run id of the world service reachable at ``endpoint`` (through its liveliness token)."""
    network = network or ActorOptions()
    if network.tls:
        raise ValueError("with --tls give the run id (--run-id): the run's access control names it")
    async with Bus(session_config(network.replace(endpoint=endpoint), "recorder")) as bus:
        watch = bus.watch_liveliness("srmr/*/alive/world")
        try:
            while True:
                seen = await watch.get(timeout)
                if seen.alive:
                    return keys.parse(seen.key)[0]
        except TimeoutError:
            raise TimeoutError(f"no world service seen at {endpoint} within {timeout:g} s; "
                               "is the run up, and is this its --endpoint?") from None
        finally:
            watch.close()


async def _follow(source: LiveSource, state: ViewState, on_end: Callable[[str], None]) -> None:
    """Feed ``state`` from the run until cancelled, and call ``on_end`` once with the reason when the
    run ends; TimeoutError (one line) if nothing of the run is heard within the startup timeout."""
    run, timeout = source.run, source.options().startup_timeout
    subscribed = (keys.view_frames(run), keys.world_ctl(run), keys.module_wildcard(run, "agree"))
    unheard = nothing_heard(run, source.endpoint, timeout, [keys.alive_world(run), *subscribed])
    heard = asyncio.Event()

    def take(apply: Callable[[Any], None], what: Any) -> None:
        was_over = state.over
        apply(what)
        heard.set()
        if state.over and not was_over:
            on_end(state.over)

    async def pump(inbox, apply: Callable[[bytes], None]) -> None:
        async for rec in inbox:
            take(apply, rec.payload)

    async def presence(watch) -> None:
        async for seen in watch:
            if seen.alive:
                heard.set()
            elif heard.is_set():
                take(state.end, "its world service is gone")

    try:
        async with Bus(source.session()) as bus:
            inboxes = [bus.subscribe(subscribed[0], maxsize=256), bus.subscribe(subscribed[1]),
                       bus.subscribe(subscribed[2])]
            tasks = [asyncio.create_task(pump(inbox, apply))
                     for inbox, apply in zip(inboxes, (state.frame, state.control, state.agreement))]
            tasks.append(asyncio.create_task(presence(bus.watch_liveliness(keys.alive_world(run)))))
            try:
                try:
                    await asyncio.wait_for(heard.wait(), timeout)
                except TimeoutError:
                    raise TimeoutError(unheard) from None
                await asyncio.gather(*tasks)
            finally:
                for task in tasks:
                    task.cancel()
                await asyncio.gather(*tasks, return_exceptions=True)
    except ConnectionError as exc:
        if source.observer is not None:  # a client session: no world to connect to
            raise TimeoutError(unheard) from None
        raise RuntimeError(f"live view of run {run}: {exc}") from None


def _trace_views(path: Path) -> tuple[dict[str, Any], Callable[[int], dict[str, Any]]]:
    """The trace's summary for the page, and a function giving one episode (from 1) of it."""
    from srmr_actors.trace.reader import read_trace
    from srmr_actors.trace.render import convergence, episode_frames, episodes

    trace = read_trace(path)
    cfg = trace.config
    state = ViewState(json.loads(trace.metadata.get("srmr.config", {}).get("options", "{}")).get("run", ""))
    for m in trace.messages:
        if m.key.endswith("/world/ctl"):
            state.run = state.run or m.key.split("/")[1]
            state.control(m.payload)
    seen = [ep + 1 for ep in episodes(trace)]
    summary = {"mode": "trace", "file": path.name, "run": state.run, "episodes": seen,
               "rewards": [list(r) for r in state.rewards], "n_modules": cfg.n_modules,
               "terrain": [list(c) for c in cfg.final_shape.terrain], "complete": trace.complete}

    def episode(e: int) -> dict[str, Any]:
        if e not in seen:
            raise web.HTTPNotFound(text=f"episode {e} is not in the trace; it holds {seen[:1]}..{seen[-1:]}")
        frames, _ = episode_frames(trace, e - 1)
        agree: dict[str, Any] = {"episode": e, "rounds": [], "disagreement": []}
        with contextlib.suppress(ValueError):  # the local learner does not agree
            conv = convergence(trace, e - 1)
            agree = {"episode": e, "rounds": conv.round.tolist(), "disagreement": conv.disagreement.tolist()}
        return {"episode": e, "frames": [f.tolist() for f in frames], "agreement": agree}

    return summary, episode


@web.middleware
async def _loopback_only(request: web.Request, handler):
    host = request.host.rsplit(":", 1)[0] if not request.host.startswith("[") else request.host.split("]")[0] + "]"
    if host not in _LOOPBACK_HOSTS:
        raise web.HTTPForbidden(text="srmr view answers loopback addresses only")
    return await handler(request)


def _app(source: LiveSource | TraceSource, state: ViewState | None) -> web.Application:
    app = web.Application(middlewares=[_loopback_only])
    about = {"mode": "live" if isinstance(source, LiveSource) else "trace", "palette": [list(c) for c in PALETTE]}

    async def index(_: web.Request) -> web.FileResponse:
        return web.FileResponse(STATIC / "index.html")

    async def mode(_: web.Request) -> web.Response:
        return web.json_response(about)

    app.router.add_get("/", index)
    app.router.add_get("/api/mode", mode)
    app.router.add_static("/static/", STATIC)
    if isinstance(source, TraceSource):
        summary, episode = _trace_views(source.path)

        async def trace_summary(_: web.Request) -> web.Response:
            return web.json_response(summary)

        async def trace_episode(request: web.Request) -> web.Response:
            try:
                e = int(request.match_info["e"])
            except ValueError:
                raise web.HTTPBadRequest(text="episode: a whole number from 1") from None
            return web.json_response(await asyncio.to_thread(episode, e))

        app.router.add_get("/api/trace", trace_summary)
        app.router.add_get("/api/trace/episode/{e}", trace_episode)
        return app
    assert state is not None

    async def state_now(_: web.Request) -> web.Response:
        return web.json_response(state.snapshot())

    async def events(request: web.Request) -> web.StreamResponse:
        """Server-sent events: a snapshot whenever the state changed (looked at ``_PUSH_HZ`` times a
        second), each reward sent once."""
        response = web.StreamResponse(headers={"Content-Type": "text/event-stream", "Cache-Control": "no-cache"})
        await response.prepare(request)
        sent_version, sent_rewards = -1, 0
        with contextlib.suppress(ConnectionResetError):  # the tab was closed: nothing to report
            while True:
                if state.version != sent_version:
                    sent_version = state.version
                    snap = state.snapshot(sent_rewards)
                    sent_rewards = len(state.rewards)
                    await response.write(f"data: {json.dumps(snap)}\n\n".encode())
                await asyncio.sleep(1.0 / _PUSH_HZ)
        return response

    app.router.add_get("/api/state", state_now)
    app.router.add_get("/api/events", events)
    return app


async def serve(source: LiveSource | TraceSource, *, port: int = 0,
                on_ready: Callable[[str], None] = lambda url: None, stop: asyncio.Event | None = None,
                on_end: Callable[[str], None] = lambda reason: None) -> None:
    """Serve the page on http://127.0.0.1:PORT/ (``port`` 0: a free one) until ``stop`` or cancellation;
    ``on_ready`` gets the address once it listens, ``on_end`` why a live run ended (the page stays)."""
    state = ViewState(source.run) if isinstance(source, LiveSource) else None
    app = _app(source, state)
    runner = web.AppRunner(app, handle_signals=False, access_log=None, shutdown_timeout=1.0)
    await runner.setup()
    follower = None
    try:
        site = web.TCPSite(runner, "127.0.0.1", port)
        await site.start()
        host, bound = runner.addresses[0][:2]
        if state is not None:
            follower = asyncio.create_task(_follow(source, state, on_end))
        on_ready(f"http://{host}:{bound}/")
        waits = [asyncio.create_task((stop or asyncio.Event()).wait())]
        if follower is not None:
            waits.append(follower)
        done, _ = await asyncio.wait(waits, return_when=asyncio.FIRST_COMPLETED)
        for task in done:
            task.result()  # a failed follower (bad endpoint) ends the server with its error
    finally:
        if follower is not None:
            follower.cancel()
            await asyncio.gather(follower, return_exceptions=True)
        await runner.cleanup()
