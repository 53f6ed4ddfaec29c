"""``srmr view``: the live view of a running run, or a trace with a slider (docs/DESIGN.md §7)."""

from __future__ import annotations

import argparse
import asyncio
import json
from pathlib import Path

from srmr_actors.transport.options import ActorOptions

from .flags import add_actor_flags
from .watched import TIMEOUT_S, add_watch_flags, watched_run

__all__ = ["register", "source_of", "view", "view_process"]


def source_of(target: str | None, endpoint: str | None, run: str | None, timeout: float = TIMEOUT_S,
              network: ActorOptions | None = None, secret_file: str | None = None):
    """What to show: a trace file, a results directory's run (tools/watched.py: its config.json names
    the run id and endpoint, its observer.key the credential), or ``--endpoint`` with ``--run-id``
    (found through the world's token when omitted). A live view that hears nothing of its run within
    ``timeout`` seconds ends in one line. ``network``: the run's router, certificates and Zenoh config
    file (docs/DEPLOY.md); ``secret_file``: a hand-started run's secret."""
    from srmr_actors.view.server import LiveSource, TraceSource, find_run

    if target is not None and Path(target).suffix == ".mcap":
        if not Path(target).is_file():
            raise ValueError(f"trace {target} does not exist")
        return TraceSource(Path(target))
    if target is None and endpoint is None:
        raise ValueError("say what to show: a TRACE.mcap, a results DIR of a running srmr run, or --endpoint")
    network = (network or ActorOptions()).replace(startup_timeout=timeout)
    if target is None and run is None:
        run = asyncio.run(find_run(endpoint, timeout, network))
    watched = watched_run(target, run, endpoint, secret_file)
    return LiveSource(watched.endpoint, watched.run, network, watched.secret, watched.observer)


def view(source, port: int = 0) -> None:
    """Serve the page until Ctrl-C, printing its address."""
    from srmr_actors.view.server import serve

    what = f"trace {source.path}" if hasattr(source, "path") else f"run {source.run} at {source.endpoint}"
    address = []

    def ready(url: str) -> None:
        address.append(url)
        print(f"srmr view of {what}: {url} (Ctrl-C stops)", flush=True)

    def ended(reason: str) -> None:
        print(f"{what} has ended ({reason}); {address[0]} keeps its last state (Ctrl-C stops)", flush=True)

    try:
        asyncio.run(serve(source, port=port, on_ready=ready, on_end=ended))
    except KeyboardInterrupt:
        pass
    except (TimeoutError, ConnectionError):  # the run's, said in one line already
        raise
    except OSError as exc:
        raise RuntimeError(f"cannot serve on 127.0.0.1:{port}: {exc.strerror or exc}") from None


def view_process(opts_json: str, port: int, ready, secret: str | None = None) -> None:
    """A process beside ``srmr run --view``: serves the run's live view, sends its address to ``ready``."""
    import signal

    from srmr_actors.view.server import LiveSource, serve

    async def main() -> None:
        stop = asyncio.Event()
        asyncio.get_running_loop().add_signal_handler(signal.SIGTERM, stop.set)
        opts = ActorOptions(**json.loads(opts_json))
        await serve(LiveSource(opts.endpoint, opts.run, opts, secret), port=port, on_ready=ready.send, stop=stop)

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C goes to srmr run, which stops this process
    try:
        asyncio.run(main())
    except OSError as exc:
        ready.send(f"error: cannot serve on 127.0.0.1:{port}: {exc.strerror or exc}")


def _main(args: argparse.Namespace) -> int:
    network = ActorOptions(listen=args.listen or "", router=args.router or "", tls=args.tls or "",
                           zenoh_config=args.zenoh_config or "")
    view(source_of(args.target, args.endpoint, args.run, args.timeout, network, args.secret_file), args.port)
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``srmr view``."""
    p = sub.add_parser("view", help="a local web page showing a running run live, or a trace with a slider")
    p.add_argument("target", nargs="?", metavar="TRACE.mcap|DIR",
                   help="a trace file, or the results directory of a running srmr run")
    p.add_argument("--endpoint", metavar="tcp/IP:PORT", help="the running world's endpoint")
    p.add_argument("--run", "--run-id", dest="run", metavar="ID",
                   help="the run id (default: the run whose world answers at --endpoint)")
    add_actor_flags(p, ("listen", "router", "tls", "zenoh_config"))
    p.add_argument("--port", type=int, default=0, help="the page's port on 127.0.0.1 (default: a free one)")
    add_watch_flags(p)
    p.set_defaults(func=_main)
