"""``srmr``: one subcommand per job; each parses its flags here and calls an importable function."""

from __future__ import annotations

import argparse
import difflib
import importlib
import re
import signal
import sys

from srmr_actors.config import IN_PROCESS_ACTIVATIONS
from srmr_actors.transport.options import ActorOptions

from .config_file import add_out_flags, apply_config_file
from .flags import ACTOR_FLAGS, add_actor_flags, add_cluster_flag, add_flags, config_from_args, options_from_args

__all__ = ["main", "build_parser", "COMMAND_MODULES"]

#: modules that add their own subcommands with ``register(sub)``; keep one idea per module
COMMAND_MODULES: tuple[str, ...] = ("tools.agree_cli", "tools.compare", "tools.experiment_cli", "tools.trace_cli",
                                     "tools.view_cli")


def _learn(args: argparse.Namespace) -> int:
    from .learn import learn

    if args.resume:
        learn(None, args.resume, resume=True, quiet=args.quiet, checkpoint_every=args.checkpoint_every,
              cluster=args.cluster)
        return 0
    learn(config_from_args(args), args.out, trials=args.trials, procs=args.procs,
          init_policy=args.init_policy, freeze_init=args.freeze_init, quiet=args.quiet, force=args.force,
          checkpoint_every=args.checkpoint_every, cluster=args.cluster)
    return 0


def _evaluate(args: argparse.Namespace) -> int:
    from .evaluate import evaluate

    return evaluate(args.policy, gait=args.gait, shape=args.shape, runs=args.runs, steps=args.steps,
                    seed=args.seed, gif=args.gif)


def _bench(args: argparse.Namespace) -> int:
    from .bench import bench

    if args.tls and not args.actors:
        raise ValueError("--tls times the actor engine over TLS; add --actors")
    if args.cases is not None and not args.actors:
        raise ValueError("--cases picks actor cases; add --actors")
    bench(modules=args.modules, episodes=args.episodes, actors=args.actors, tls=args.tls, json_path=args.json,
          async_episodes=args.async_episodes, cases=args.cases)
    return 0


def _run(args: argparse.Namespace) -> int:
    from .run import run

    if args.resume:
        run(None, None, args.resume, quiet=args.quiet, trace=args.trace, resume=True, view=args.view,
            view_port=args.view_port)
        return 0
    run(config_from_args(args), options_from_args(args), args.out, quiet=args.quiet, trace=args.trace,
        force=args.force, view=args.view, view_port=args.view_port)
    return 0


def _world(args: argparse.Namespace) -> int:
    from .run import world_only

    world_only(config_from_args(args), options_from_args(args), args.out, secret_file=args.secret_file)
    return 0


def _modules(args: argparse.Namespace) -> int:
    from .run import modules_only, parse_ids

    modules_only(config_from_args(args), options_from_args(args), parse_ids(args.ids), args.out,
                 secret_file=args.secret_file)
    return 0


def _router(args: argparse.Namespace) -> int:
    from .run import router

    router(options_from_args(args))
    return 0


def _merge(args: argparse.Namespace) -> int:
    from .run import merge

    merge(args.out, args.parts)
    return 0


def _certs(args: argparse.Namespace) -> int:
    from .certs import certs

    certs(args.dir, shape=args.shape, procs=args.procs, ids=args.ids, sans=args.san, days=args.days)
    return 0


_NETWORK = ("listen", "router", "tls", "zenoh_config")
_ACTOR_RUN = ("shape", "episodes", "steps", "learner", "agreement", "rounds", "theta_rounds", "module_count", "mode",
              "staleness",
              "agree_time",
              "agree_eps", "activation", "alpha",
              "alpha_schedule", "alpha_tau", "prescreen", "support", "support_rule", "seed")


def _actor_job(sub: argparse._SubParsersAction, name: str, help: str,
               actor_flags: tuple[str, ...] | None = None, **actor_defaults: object) -> argparse.ArgumentParser:
    """A subcommand of the actor engine: the run's learning flags (RunConfig's defaults, as for srmr learn
    and the API, so that separately started processes agree) and the named ActorOptions flags (default:
    all)."""
    p = sub.add_parser(name, help=help)
    add_flags(p, _ACTOR_RUN)
    if actor_flags is None:
        add_actor_flags(p, **actor_defaults)
    else:
        add_actor_flags(p, actor_flags, **actor_defaults)
    return p


def _secret_flag(p: argparse.ArgumentParser) -> None:
    p.add_argument("--secret-file", metavar="FILE",
                   help="the run's secret (srmr world creates FILE, mode 0600, if it does not exist; give "
                        "srmr modules the same FILE); without it the run's sessions are not authenticated")


class _Parser(argparse.ArgumentParser):
    """Usage errors in one line (the usage text is one --help away) naming the nearest flag or choice to a
    mistyped one; no prefix stands for a flag, so ``--episode`` is refused rather than taken for
    ``--episodes``. Subcommands' parsers are of this class too (argparse makes them of their parent's)."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **{"allow_abbrev": False, **kwargs})

    def parse_args(self, args=None, namespace=None):
        parsed, extra = self.parse_known_args(args, namespace)
        if extra:
            flags = [w.split("=")[0] for w in extra if w.startswith("-")]
            self.error(f"unrecognized arguments: {' '.join(extra)}"
                       f"{_nearest(flags, self._chosen(parsed)._option_string_actions)}")
        return parsed

    def _chosen(self, parsed: argparse.Namespace) -> argparse.ArgumentParser:
        """The (sub)command parser the command line chose: an unknown flag is one of its flags mistyped."""
        parser = self
        while sub := next((a for a in parser._actions if isinstance(a, argparse._SubParsersAction)), None):
            if getattr(parsed, sub.dest, None) not in sub.choices:
                break
            parser = sub.choices[getattr(parsed, sub.dest)]
        return parser

    def error(self, message: str):
        if bad := re.search(r"invalid choice: '([^']*)' \(choose from (.*)\)$", message):
            message += _nearest([bad.group(1)], re.findall(r"'([^']*)'", bad.group(2)))
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _nearest(words: list[str], known) -> str:
    """"; did you mean X?" for the first of ``words`` close to one of ``known``, else nothing."""
    for word in words:
        if close := difflib.get_close_matches(word, list(known), n=1):
            return f"; did you mean {close[0]}?"
    return ""


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="srmr", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("learn", help="learn in the in-process engine and write a results directory")
    add_flags(p, ("shape", "episodes", "steps", "learner", "agreement", "rounds", "theta_rounds", "module_count",
                  "mode", "staleness", "agree_delay", "agree_loss", "round_time", "agree_time", "agree_eps", "activation", "alpha", "alpha_schedule", "alpha_tau", "prescreen", "support", "support_rule", "growth",
                  "seed"), choices={"activation": IN_PROCESS_ACTIVATIONS})
    p.add_argument("--trials", type=int, default=1, help="independent trials, seeds seed..seed+N-1 (default: 1)")
    p.add_argument("--procs", type=int, default=None, help="processes for the trials (default: one per core)")
    add_cluster_flag(p)
    p.add_argument("--init-policy", metavar="NPZ", help="start from this policy's theta")
    p.add_argument("--freeze-init", action="store_true", help="freeze the rows the initial policy gives (non-zero)")
    p.add_argument("--out", default="results/learn", help="results directory (default: results/learn)")
    p.add_argument("--checkpoint-every", type=int, default=1000, metavar="E",
                   help="episodes between checkpoints of a single trial (default: 1000)")
    p.add_argument("--resume", metavar="DIR", help="continue the interrupted trial in DIR from its last checkpoint "
                                                    "(its own config; other flags are ignored)")
    p.add_argument("--quiet", action="store_true", help="no progress bar or summary")
    add_out_flags(p)
    p.set_defaults(func=_learn)

    p = _actor_job(sub, "run", "the main job: world service and module processes over Zenoh",
                   tuple(f for f in ACTOR_FLAGS if f not in ("listen", "router")), run=None, endpoint=None)
    p.add_argument("--out", default="results/run", help="results directory (default: results/run)")
    p.add_argument("--trace", metavar="FILE", help="record every message of the run to this MCAP file")
    p.add_argument("--view", action="store_true", help="serve the live view (a page on 127.0.0.1) beside the run "
                   "and print its address")
    p.add_argument("--view-port", type=int, default=0, metavar="PORT", help="the live view's port (default: a free one)")
    p.add_argument("--resume", metavar="DIR", help="continue the interrupted run in DIR from its last checkpoint "
                                                    "(its own config and options; other flags are ignored)")
    p.add_argument("--quiet", action="store_true", help="no progress bar or summary")
    add_out_flags(p)
    p.set_defaults(func=_run)

    p = _actor_job(sub, "world", "the world service alone (module processes started with srmr modules)",
                   ("run", "endpoint", *_NETWORK, "procs", "turn_deadline", "barrier_deadline", "startup_timeout",
                    "on_death", "checkpoint_every"))
    p.add_argument("--out", default="results/world", help="results directory (default: results/world)")
    _secret_flag(p)
    p.set_defaults(func=_world)

    p = _actor_job(sub, "modules", "host some module actors, connecting to a world service",
                   ("run", "endpoint", *_NETWORK, "round_deadline", "startup_timeout", "delay", "loss",
                    "per_link", "checkpoint_every"))
    p.add_argument("--ids", required=True, help="module ids to host, e.g. 0-7 or 0,2,4")
    p.add_argument("--out", default="results/world", help="where the policies go (parts/; default: results/world)")
    _secret_flag(p)
    p.set_defaults(func=_modules)

    p = sub.add_parser("router", help="a bare Zenoh router for runs spread over several hosts")
    add_actor_flags(p, ("run", "tls", "zenoh_config"))
    p.add_argument("--endpoint", default=ActorOptions().endpoint, metavar="tcp/IP:PORT",
                   help=f"where the router listens: the others' --router (default: {ActorOptions().endpoint})")
    p.set_defaults(func=_router)

    p = sub.add_parser("merge", help="finish a hand-started run: merge the module processes' policies into "
                       "the world's results directory")
    p.add_argument("out", help="the results directory srmr world wrote")
    p.add_argument("parts", nargs="*", help="other --out directories of srmr modules (default: OUT alone)")
    p.set_defaults(func=_merge)

    p = sub.add_parser("certs", help="a run CA and a certificate per role, for --tls")
    p.add_argument("dir", help="new directory for the certificates")
    add_flags(p, ("shape",))
    add_actor_flags(p, ("procs",))
    p.add_argument("--ids", action="append", metavar="IDS",
                   help="module ids of one process, e.g. 0-7; repeat per process (instead of --shape/--procs)")
    p.add_argument("--san", action="append", default=[], metavar="ADDR",
                   help="an address the processes use (IP or host name), put in every certificate; repeat")
    p.add_argument("--days", type=int, default=30, help="validity in days (default: 30)")
    p.set_defaults(func=_certs)

    p = sub.add_parser("evaluate", help="test a saved policy (or the reference gait): displacement, stuck runs")
    p.add_argument("policy", nargs="?", help="policy.npz (omit with --gait)")
    p.add_argument("--gait", action="store_true", help="test the hand-designed reference gait instead")
    p.add_argument("--shape", default=None, help="shape for --gait (default: 5x3) or to override the policy's")
    p.add_argument("--runs", type=int, default=10, help="test episodes (default: 10)")
    p.add_argument("--steps", type=int, default=None, metavar="T", help="timesteps per test (default: learned T)")
    p.add_argument("--seed", type=int, default=None, help="seed of the test runs (default: 1,000,000 + the "
                   "policy's learning seed, the test protocol of docs/RESULTS.md; 1,000,000 for --gait)")
    p.add_argument("--gif", metavar="FILE", help="write an animation of the last test run")
    p.set_defaults(func=_evaluate)

    p = sub.add_parser("bench", help="decisions per second of the engines against their floors")
    p.add_argument("--modules", default="15,100,1000", help="module counts to time (default: 15,100,1000)")
    p.add_argument("--episodes", type=int, default=2000, help="episodes timed at 15 modules (fewer when larger)")
    p.add_argument("--actors", action=argparse.BooleanOptionalAction, default=False,
                   help="also time the actor engine over Zenoh")
    p.add_argument("--tls", action="store_true",
                   help="with --actors: every link mutual TLS with access control (certificates made for the bench)")
    p.add_argument("--json", metavar="FILE", help="write the actor figures as JSON (with --actors)")
    p.add_argument("--cases", metavar="NAMES", default=None,
                   help="with --actors: only these cases, comma-separated (default: 5x3-sequential, 5x3-snapshot, "
                        "10x10-sequential, 40x25-snapshot)")
    p.add_argument("--async", dest="async_episodes", type=int, default=0, metavar="E",
                   help="also time an E-episode 5x3 trial with sync and with async agreement in virtual time")
    p.set_defaults(func=_bench)

    for name in COMMAND_MODULES:
        importlib.import_module(name).register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    # ``kill`` ends a command as Ctrl-C does: children stopped, results so far written, one line
    signal.signal(signal.SIGTERM, signal.default_int_handler)
    try:
        parser = build_parser()  # imports every command's module: seconds on a busy machine
        args = parser.parse_args(argv)
        from srmr_actors.actors.launcher import RunFailed
    except KeyboardInterrupt:  # Ctrl-C or kill before the command began: nothing to stop or write
        print("srmr: interrupted", file=sys.stderr)
        return 130

    try:
        args = apply_config_file(parser, argv, args)
        return int(args.func(args) or 0)
    except RunFailed as exc:  # the run started and failed: its results so far are written
        print(f"srmr {args.command}: error: {exc}", file=sys.stderr)
        return 1
    except OSError as exc:
        where = f" ({exc.filename})" if exc.filename else ""
        parser.exit(2, f"srmr {args.command}: error: {exc.strerror or exc}{where}\n")
    except (ValueError, RuntimeError, TimeoutError) as exc:
        parser.exit(2, f"srmr {args.command}: error: {exc}\n")
    except KeyboardInterrupt:
        print(f"srmr {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
