"""``srmr``: one subcommand per job; each parses its flags here and calls an importable function."""

from __future__ import annotations

import argparse
import importlib
import sys

from .flags import add_actor_flags, add_flags, config_from_args, options_from_args

__all__ = ["main", "build_parser", "COMMAND_MODULES"]

#: modules that add their own subcommands with ``register(sub)``; keep one idea per module
COMMAND_MODULES: tuple[str, ...] = ("tools.agree_cli", "tools.experiment_cli", "tools.trace_cli")


def _learn(args: argparse.Namespace) -> int:
    from .learn import learn

    if args.resume:
        learn(None, args.resume, resume=True, quiet=args.quiet, checkpoint_every=args.checkpoint_every)
        return 0
    learn(config_from_args(args), args.out, trials=args.trials, procs=args.procs,
          init_policy=args.init_policy, freeze_init=args.freeze_init, quiet=args.quiet,
          checkpoint_every=args.checkpoint_every)
    return 0


def _evaluate(args: argparse.Namespace) -> int:
    from .evaluate import evaluate

    return evaluate(args.policy, gait=args.gait, shape=args.shape, runs=args.runs, steps=args.steps,
                    seed=args.seed, gif=args.gif)


def _bench(args: argparse.Namespace) -> int:
    from .bench import bench

    bench(modules=args.modules, episodes=args.episodes, actors=args.actors)
    return 0


def _run(args: argparse.Namespace) -> int:
    from .run import run

    if args.resume:
        run(None, None, args.resume, quiet=args.quiet, trace=args.trace, resume=True)
        return 0
    run(config_from_args(args), options_from_args(args), args.out, quiet=args.quiet, trace=args.trace)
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

    router(args.endpoint)
    return 0


_ACTOR_RUN = ("shape", "episodes", "steps", "learner", "agreement", "rounds", "mode", "staleness", "agree_time",
              "agree_eps", "activation", "alpha",
              "alpha_schedule", "alpha_tau", "prescreen", "support", "support_rule", "seed")
_RUN_DEFAULTS = dict(episodes=200, learner="agree-all", alpha=0.01)


def _actor_job(sub: argparse._SubParsersAction, name: str, help: str,
               actor_flags: tuple[str, ...] | None = None, **actor_defaults: object) -> argparse.ArgumentParser:
    """A subcommand of the actor engine: the run's learning flags (same defaults for run, world and
    modules, so that separately started processes agree) and the named ActorOptions flags (default: all)."""
    p = sub.add_parser(name, help=help)
    add_flags(p, _ACTOR_RUN, **_RUN_DEFAULTS)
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
    """Usage errors in one line (the usage text is one --help away)."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="srmr", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("learn", help="learn in the in-process engine and write a results directory")
    add_flags(p, ("shape", "episodes", "steps", "learner", "agreement", "rounds", "alpha", "alpha_schedule",
                  "alpha_tau", "prescreen", "support", "support_rule", "growth", "seed"))
    p.add_argument("--trials", type=int, default=1, help="independent trials, seeds seed..seed+N-1 (default: 1)")
    p.add_argument("--procs", type=int, default=None, help="processes for the trials (default: one per core)")
    p.add_argument("--init-policy", metavar="NPZ", help="start from this policy's theta")
    p.add_argument("--freeze-init", action="store_true", help="freeze the rows the initial policy gives (non-zero)")
    p.add_argument("--out", default="results/learn", help="results directory (default: results/learn)")
    p.add_argument("--checkpoint-every", type=int, default=1000, metavar="E",
                   help="episodes between checkpoints of a single trial (default: 1000)")
    p.add_argument("--resume", metavar="DIR", help="continue the interrupted trial in DIR from its last checkpoint "
                                                    "(its own config; other flags are ignored)")
    p.add_argument("--quiet", action="store_true", help="no progress bar or summary")
    p.set_defaults(func=_learn)

    p = _actor_job(sub, "run", "the main job: world service and module processes over Zenoh", run=None, endpoint=None)
    p.add_argument("--out", default="results/run", help="results directory (default: results/run)")
    p.add_argument("--trace", metavar="FILE", help="record every message of the run to this MCAP file")
    p.add_argument("--resume", metavar="DIR", help="continue the interrupted run in DIR from its last checkpoint "
                                                    "(its own config and options; other flags are ignored)")
    p.add_argument("--quiet", action="store_true", help="no progress bar or summary")
    p.set_defaults(func=_run)

    p = _actor_job(sub, "world", "the world service alone (module processes started with srmr modules)",
                   ("run", "endpoint", "turn_deadline", "barrier_deadline", "startup_timeout", "on_death",
                    "checkpoint_every"))
    p.add_argument("--out", default="results/world", help="results directory (default: results/world)")
    _secret_flag(p)
    p.set_defaults(func=_world)

    p = _actor_job(sub, "modules", "host some module actors, connecting to a world service",
                   ("run", "endpoint", "round_deadline", "startup_timeout", "delay", "loss", "per_link",
                    "checkpoint_every"))
    p.add_argument("--ids", required=True, help="module ids to host, e.g. 0-7 or 0,2,4")
    p.add_argument("--out", default="results/world", help="where the policies go (parts/; default: results/world)")
    _secret_flag(p)
    p.set_defaults(func=_modules)

    p = sub.add_parser("router", help="a bare Zenoh router for runs spread over several hosts")
    add_actor_flags(p, ("endpoint",))
    p.set_defaults(func=_router)

    p = sub.add_parser("evaluate", help="test a saved policy (or the reference gait): displacement, stuck runs")
    p.add_argument("policy", nargs="?", help="policy.npz (omit with --gait)")
    p.add_argument("--gait", action="store_true", help="test the hand-designed reference gait instead")
    p.add_argument("--shape", default=None, help="shape for --gait (default: 5x3) or to override the policy's")
    p.add_argument("--runs", type=int, default=10, help="test episodes (default: 10)")
    p.add_argument("--steps", type=int, default=None, metavar="T", help="timesteps per test (default: learned T)")
    p.add_argument("--seed", type=int, default=0, help="seed of the test runs (default: 0)")
    p.add_argument("--gif", metavar="FILE", help="write an animation of the last test run")
    p.set_defaults(func=_evaluate)

    p = sub.add_parser("bench", help="decisions per second of the engines against their floors")
    p.add_argument("--modules", default="15,100,1000", help="module counts to time (default: 15,100,1000)")
    p.add_argument("--episodes", type=int, default=2000, help="episodes timed at 15 modules (fewer when larger)")
    p.add_argument("--actors", action=argparse.BooleanOptionalAction, default=False,
                   help="also time the actor engine over Zenoh")
    p.set_defaults(func=_bench)

    for name in COMMAND_MODULES:
        importlib.import_module(name).register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    from srmr_actors.launcher import RunFailed

    try:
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
