"""``srmr record``, ``srmr replay``, ``srmr render`` and ``srmr trace info``: message traces (docs/DESIGN.md §6).

Flags are parsed here only; each command is an importable function that takes plain values.
"""

from __future__ import annotations

import argparse
import asyncio
import base64
import json
import os
from pathlib import Path

from srmr_actors.config import RunConfig
from srmr_actors.trace.reader import Trace, read_trace, recording_summary
from srmr_actors.transport.options import ActorOptions

from .flags import add_actor_flags
from .watched import TIMEOUT_S, Watched, add_watch_flags, watched_run

__all__ = ["export", "info", "record", "register", "render", "replay", "summary_line", "verify"]

_DEFAULT_ENDPOINT = ActorOptions().endpoint
_NETWORK = ("router", "tls", "zenoh_config")


def summary_line(path: str | Path) -> str:
    """One line on a finished recording: messages, keys, missing seqs and drops."""
    s = recording_summary(path)
    if not s:
        return f"trace {path}: no recorder summary (the recorder did not close the file); see srmr trace info"
    return (f"trace {path}: {s['messages']} messages on {len(s['keys'])} keys; {s['missing']} missing seqs, "
            f"{s['dropped_by_recorder']} dropped by the recorder, {s['undecodable']} undecodable")


def _load(path: str | Path) -> Trace:
    trace = read_trace(path)
    if not trace.complete:
        print(f"warning: {trace.problem}")
    return trace


def record(watched: Watched, trace: str | Path, *, listen: str | None = None,
           config: str | Path | None = None, duration: float | None = None, until_world_stops: bool = True,
           network: ActorOptions | None = None, timeout: float = ActorOptions().startup_timeout) -> dict:
    """Record the ``watched`` run (its id, endpoint and credential, tools/watched.py) until the world
    stops it (or ``duration``, or Ctrl-C); returns the summary. Hearing nothing of the run within
    ``timeout`` seconds (its world's token or any message) raises TimeoutError in one line and leaves
    ``trace`` as it was; the file appears when the recording ends. ``config``: a results directory's
    config.json, kept as the trace's ``srmr.config`` metadata. ``network``: the run's router,
    certificates and Zenoh config file (docs/DEPLOY.md).
    """
    from srmr_actors.trace.recorder import record as record_run

    run, target = watched.run, Path(trace)
    partial = target.with_name(f".{target.name}.recording")

    meta = None
    if config is not None:
        saved = json.loads(Path(config).read_text())
        if "config" not in saved:
            raise ValueError(f"{config} has no 'config' entry; pass a results directory's config.json")
        meta = {"config": RunConfig.from_dict(saved["config"]).to_json(),
                "options": json.dumps(saved.get("options", {}), sort_keys=True)}
    try:
        asyncio.run(record_run(partial, run, watched.endpoint, listen=listen, config=meta, duration=duration,
                               until_world_stops=until_world_stops, network=network, wait_for_world=timeout,
                               secret=watched.secret, observer=watched.observer,
                               on_subscribed=lambda: print(f"recording run {run} into {trace}", flush=True)))
    except KeyboardInterrupt:
        pass  # the recording was cancelled and the file closed on the way out
    except BaseException:
        partial.unlink(missing_ok=True)
        raise
    os.replace(partial, target)
    print(summary_line(trace))
    return recording_summary(trace)


def replay(path: str | Path, endpoint: str, *, connect: bool = False, rate: float = 1.0,
           keys: str | None = None, run: str | None = None, loop: bool = False, wait_for: str | None = None,
           start_after: float = 0.0, network: ActorOptions | None = None):
    """Republish a trace with its recorded timing; prints and returns the timing report."""
    from srmr_actors.trace.replay import plan
    from srmr_actors.trace.replay import replay as replay_messages

    messages = plan(_load(path), key_pattern=keys, run=run)
    span = messages[-1].offset_ns / 1e9 / rate
    print(f"replaying {len(messages)} messages over {span:.3f} s (rate {rate:g}) "
          f"{'to' if connect else 'listening on'} {endpoint}")
    try:
        report = asyncio.run(replay_messages(messages, endpoint, connect=connect, rate=rate, loop=loop,
                                             wait_for=wait_for, delay=start_after, network=network))
    except KeyboardInterrupt:
        print("replay interrupted")
        return None
    late = report.lateness_us()
    print(f"sent {report.sent} messages in {report.loops} loop(s); lateness (us) p50 {late['p50']:.1f}, "
          f"p90 {late['p90']:.1f}, p99 {late['p99']:.1f}, max {late['max']:.1f}")
    return report


def verify(path: str | Path, actor: str = "world") -> bool:
    """Re-execute ``actor`` against the trace; prints "identical" or the first divergence."""
    from srmr_actors.trace.verify import verify as verify_trace

    verdict = verify_trace(_load(path), actor)
    print(verdict)
    return verdict.identical


def render(path: str | Path, *, episode: int | None = None, out: str | Path | None = None,
           fps: float = 8.0) -> tuple[Path, Path]:
    """The lattice over one episode (GIF, or self-contained HTML by the suffix of ``out``) and the
    episode's agreement convergence (PNG, also embedded in the HTML); returns both paths.

    ``episode`` counts from 1, as metrics.csv's ``episode`` column does (the wire's ``ep`` + 1)."""
    from srmr_actors.files import write_atomic
    from srmr_actors.trace.render import convergence, convergence_png, episode_frames, episodes
    from world.render import gif_bytes, html_animation

    trace = _load(path)
    cfg = trace.config
    seen = [ep + 1 for ep in episodes(trace)]
    if not seen:
        raise ValueError(f"{path} holds no episode (no observation or agreement messages)")
    if episode is None:
        episode = seen[-1]
    elif episode not in seen:
        raise ValueError(f"{path} holds episodes {seen[0]}..{seen[-1]} (counted from 1, as in metrics.csv), "
                         f"not {episode}")
    stem = Path(path).with_suffix("")
    out = Path(out) if out is not None else stem.with_name(f"{stem.name}-ep{episode}.gif")
    if out.suffix not in (".gif", ".html"):
        raise ValueError(f"render output {out}: use a .gif or .html file name")
    frames, wrong = episode_frames(trace, episode - 1)
    if wrong:
        print(f"warning: the rebuilt end cells of {wrong} modules differ from their recorded reward positions")
    titles = [f"episode {episode}, t = {t}" for t in range(len(frames))]
    png_path = out.with_name(f"{out.stem}-agreement.png")
    png = b""
    if cfg.learner != "local":
        conv = convergence(trace, episode - 1)
        png = convergence_png(conv, f"agreement on the reward, episode {episode}: {cfg.agreement}, "
                                    f"{cfg.final_shape.name}, {cfg.mode}")
        write_atomic(png_path, png)
    if out.suffix == ".gif":
        write_atomic(out, gif_bytes(frames, cfg.final_shape.terrain, titles=titles, fps=fps))
    else:
        page = html_animation(frames, cfg.final_shape.terrain, titles=titles, fps=fps)
        if png:
            img = (f'<img alt="agreement convergence" src="data:image/png;base64,'
                   f'{base64.b64encode(png).decode()}">\n</body>')
            page = page.replace("</body>", img, 1)
        write_atomic(out, page)
    print(f"wrote {out}" + (f" and {png_path}" if png else " (local learner: no agreement to plot)"))
    return out, png_path


def info(path: str | Path) -> str:
    """``srmr trace info``: keys, counts, time span and gaps of a trace."""
    from srmr_actors.trace.info import format_info, trace_info

    text = format_info(trace_info(read_trace(path)))
    print(text)
    return text


def timing(path: str | Path, json_out: str | Path | None = None) -> dict:
    """``srmr trace timing FILE [--json OUT]``: agreement delays and the staleness of mixed values."""
    from srmr_actors.files import write_json
    from srmr_actors.trace.timing import agreement_timing

    summary = agreement_timing(read_trace(path)).summary()
    q = summary["delay_quantiles_s"]
    print(f"{summary['messages']} agreement messages; delay (recorder receipt - sender stamp), ms: "
          + (", ".join(f"q{float(k):g} {v * 1e3:.3f}" for k, v in q.items()) if q else "none"))
    if summary["delay_spec"]:
        print(f"to draw these delays in virtual time: --delay {summary['delay_spec']} (or --delay trace:{path})")
    if summary["round_time_spec"]:
        print(f"and these round intervals: --round-time {summary['round_time_spec']} (or --round-time trace:{path})")
    hist = summary["staleness_histogram"]
    total = sum(hist.values()) + summary["mixed_before_any_arrival"]
    print("staleness of mixed neighbour values (rounds behind: share): "
          + ", ".join(f"{k}: {v / total:.1%}" for k, v in hist.items())
          + f", none yet: {summary['mixed_before_any_arrival'] / total:.1%}" if total else "no mixed values")
    if json_out is not None:
        write_json(json_out, summary)
    return summary


def calibrate(path: str | Path, round_time: str | None = None, json_out: str | Path | None = None) -> dict:
    """``srmr trace calibrate FILE [--round-time D] [--json OUT]``: the twin's staleness beside the trace's."""
    from srmr_actors.files import write_json
    from srmr_actors.trace.calibration import calibrate as twin_beside

    c = twin_beside(read_trace(path), round_time=round_time)
    traced, twin = c.shares(c.traced), c.shares(c.replayed)
    print(f"twin: {c.twin.episodes} episodes in virtual time, --delay trace:{path}, --loss {c.twin.agree_loss:g}, "
          f"--round-time {c.twin.round_time}")
    print("staleness of mixed neighbour values (rounds behind: traced run / twin): "
          + ", ".join(f"{k}: {traced[k]:.1%} / {twin[k]:.1%}" for k in traced))
    print(f"two-sample KS statistic {c.ks:.3f} (n = {c.traced.size} traced, {c.replayed.size} twin)")
    print("disagreement per reward round, share of round 0's (traced run / twin): "
          + ", ".join(f"{k}: {a:.2f} / {b:.2f}" for k, (a, b) in enumerate(zip(c.disagreement_traced,
                                                                               c.disagreement_twin))))
    doc = {"twin_config": c.twin.to_dict(), "traced": traced, "twin": twin, "ks": c.ks,
           "n_traced": int(c.traced.size), "n_twin": int(c.replayed.size),
           "disagreement_traced": c.disagreement_traced.tolist(), "disagreement_twin": c.disagreement_twin.tolist()}
    if json_out is not None:
        write_json(json_out, doc)
    return doc


def export(path: str | Path, json_out: str | Path, *, lattice: bool = False) -> dict[str, int]:
    """``srmr trace export FILE --json OUT.mcap [--lattice]``: the trace with JSON-encoded channels."""
    from srmr_actors.trace.export import LATTICE_TOPIC, export_json

    counts = export_json(path, json_out, lattice=lattice)
    skipped = f"; left out {counts['skipped']} payloads that are no srmr message" if counts["skipped"] else ""
    images = f"; {counts['lattice']} lattice images on {LATTICE_TOPIC}" if lattice else ""
    print(f"wrote {json_out}: {counts['written']} JSON messages{skipped}{images}")
    return counts


def _network(args: argparse.Namespace, run: str) -> ActorOptions:
    return ActorOptions(run=run, router=args.router or "", tls=args.tls or "", zenoh_config=args.zenoh_config or "")


def _record(args: argparse.Namespace) -> int:
    source = args.from_dir
    watched = watched_run(source, args.run, args.endpoint or (None if source else _DEFAULT_ENDPOINT),
                          args.secret_file)
    config = args.config or (Path(source) / "config.json" if source else None)
    timeout = args.timeout or (TIMEOUT_S if source else ActorOptions().startup_timeout)
    record(watched, args.trace or f"trace-{watched.run}.mcap", listen=args.listen, config=config,
           duration=args.duration, until_world_stops=args.until_stop, network=_network(args, watched.run),
           timeout=timeout)
    return 0


def _replay(args: argparse.Namespace) -> int:
    if args.verify:
        refused = [flag for flag, used in (("--rate", args.rate != 1.0), ("--keys", args.keys), ("--run", args.run),
                                           ("--loop", args.loop), ("--connect", args.connect),
                                           ("--wait-for", args.wait_for)) if used]
        if refused:
            raise ValueError(f"--verify re-executes offline and takes no republishing flag: {', '.join(refused)}")
        return 0 if verify(args.file, args.actor) else 1
    if args.actor != "world":
        raise ValueError("--actor selects what --verify re-executes; add --verify")
    # the access control names the run: with --tls, the one the trace is republished under
    run = args.run or (_load(args.file).messages[0].key.split("/")[1] if args.tls else ActorOptions().run)
    network = _network(args, run)
    replay(args.file, args.endpoint, connect=args.connect, rate=args.rate, keys=args.keys, run=args.run,
           loop=args.loop, wait_for=args.wait_for, start_after=args.start_after, network=network)
    return 0


def _render(args: argparse.Namespace) -> int:
    render(args.file, episode=args.episode, out=args.out, fps=args.fps)
    return 0


def _info(args: argparse.Namespace) -> int:
    info(args.file)
    return 0


def _timing(args: argparse.Namespace) -> int:
    timing(args.file, args.json)
    return 0


def _calibrate(args: argparse.Namespace) -> int:
    calibrate(args.file, args.round_time, args.json)
    return 0


def _export(args: argparse.Namespace) -> int:
    export(args.file, args.json, lattice=args.lattice)
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    """Add record, replay, render and trace (info) to the ``srmr`` subcommands."""
    p = sub.add_parser("record", help="record a running run's messages to an MCAP trace")
    p.add_argument("--from", dest="from_dir", metavar="DIR", help="the results directory of a running srmr run: "
                   "its config.json names the run and endpoint, its observer.key lets the recorder in")
    p.add_argument("--run", "--run-id", dest="run", metavar="ID", help="run id: records srmr/<ID>/** "
                   "(default: the --from directory's)")
    p.add_argument("--endpoint", metavar="tcp/IP:PORT", help="the world service's endpoint to connect to "
                   f"(default: the --from directory's, else {_DEFAULT_ENDPOINT})")
    p.add_argument("--trace", "--out", dest="trace", metavar="FILE",
                   help="MCAP file to write (default: trace-<ID>.mcap)")
    p.add_argument("--listen", metavar="tcp/IP:PORT",
                   help="also listen here; module processes given this as their --endpoint bootstrap through "
                        "the recorder, so nothing they send is missed")
    p.add_argument("--config", metavar="JSON", help="the run's results config.json, kept as trace metadata "
                   "(replay --verify and render need it)")
    add_actor_flags(p, _NETWORK)
    p.add_argument("--duration", type=float, metavar="S", help="stop after S seconds (default: no limit)")
    add_watch_flags(p, default=None, default_text=f"{TIMEOUT_S:g} with --from, else "
                    f"{ActorOptions().startup_timeout:g}, for a run that may start later")
    p.add_argument("--until-stop", action=argparse.BooleanOptionalAction, default=True,
                   help="stop when the world ends the run (default: yes)")
    p.set_defaults(func=_record)

    p = sub.add_parser("replay", help="republish a trace with its original timing, or --verify an actor against it")
    p.add_argument("file", help="MCAP trace")
    p.add_argument("--rate", type=float, default=1.0, metavar="R", help="speed factor (default: 1, as recorded)")
    p.add_argument("--keys", metavar="PATTERN", help="only keys matching, e.g. m/*/act,world/ctl ('*' one chunk, "
                   "'**' any; relative to srmr/<run>/)")
    p.add_argument("--run", "--run-id", dest="run", metavar="NEWID", help="republish under this run id")
    p.add_argument("--loop", action="store_true", help="repeat until Ctrl-C")
    p.add_argument("--endpoint", default=_DEFAULT_ENDPOINT, metavar="tcp/IP:PORT",
                   help=f"listen here for subscribers (default: {_DEFAULT_ENDPOINT})")
    p.add_argument("--connect", action="store_true", help="connect to --endpoint instead of listening on it")
    add_actor_flags(p, _NETWORK)
    p.add_argument("--wait-for", metavar="KEYEXPR", help="start once a liveliness token on KEYEXPR is alive")
    p.add_argument("--start-after", type=float, default=0.0, metavar="S",
                   help="seconds to wait before the first message (default: 0; not --delay, which is the shim's "
                        "delay distribution in run and agree)")
    p.add_argument("--verify", action="store_true", help="re-execute an actor offline against the trace's inputs "
                   "and compare its outputs message by message")
    p.add_argument("--actor", default="world", metavar="world|m/ID", help="what --verify re-executes (default: world)")
    p.set_defaults(func=_replay)

    p = sub.add_parser("render", help="animate the lattice of one episode, and its agreement, from a trace alone")
    p.add_argument("file", help="MCAP trace")
    p.add_argument("--episode", type=int, metavar="E", help="episode, from 1 as in metrics.csv (default: the last "
                   "one in the trace)")
    p.add_argument("--out", metavar="FILE", help="FILE.gif or FILE.html (default: <trace>-ep<E>.gif); the "
                   "convergence plot goes beside it as FILE-agreement.png")
    p.add_argument("--fps", type=float, default=8.0, help="frames per second (default: 8)")
    p.set_defaults(func=_render)

    p = sub.add_parser("trace", help="look into a trace file")
    tsub = p.add_subparsers(dest="trace_command", required=True, metavar="SUBCOMMAND")
    q = tsub.add_parser("info", help="keys, message counts, time span and gaps")
    q.add_argument("file", help="MCAP trace")
    q.set_defaults(func=_info)
    q = tsub.add_parser("timing", help="agreement messages' delays and how stale the values modules mixed were")
    q.add_argument("file", help="MCAP trace of a run (srmr run --trace)")
    q.add_argument("--json", metavar="OUT.json", help="also write the quantiles and the histogram as JSON")
    q.set_defaults(func=_timing)
    q = tsub.add_parser("calibrate", help="the virtual-time twin of a traced async run, with the delays the trace "
                        "measured: how stale the values its modules mixed were, beside the run's")
    q.add_argument("file", help="MCAP trace of an async run (srmr run --mode async --trace)")
    q.add_argument("--round-time", metavar="D", default=None, help="each module's compute time per round in virtual "
                   "time, a distribution like --delay (default: the run config's)")
    q.add_argument("--json", metavar="OUT.json", help="also write both histograms and the statistic as JSON")
    q.set_defaults(func=_calibrate)
    q = tsub.add_parser("export", help="write the trace again with JSON-encoded messages, for generic MCAP viewers")
    q.add_argument("file", help="MCAP trace")
    q.add_argument("--json", required=True, metavar="OUT.mcap", help="the MCAP file to write (JSON channels, "
                   "each with its JSON Schema)")
    q.add_argument("--lattice", action="store_true", help="add the lattice of every timestep as PNG images "
                   "(foxglove.CompressedImage on /srmr/lattice), rebuilt from the recorded actions")
    q.set_defaults(func=_export)
