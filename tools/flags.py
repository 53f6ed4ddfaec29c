"""The common flags of docs/DESIGN.md §7, defined once so a flag means the same in every command."""

from __future__ import annotations

import argparse
import math
from dataclasses import fields
from pathlib import Path

from srmr_actors.config import (
    ACTIVATIONS,
    ALGORITHMS,
    ALPHA_SCHEDULES,
    LEARNERS,
    MODES,
    MODULE_COUNTS,
    THETA_ROUNDS_DEFAULT,
    RunConfig,
)
from srmr_actors.transport.options import ON_DEATH, ActorOptions
from world.lattice import SUPPORT_MODES, SUPPORT_RULES

from .config_file import CONFIG_FIELDS, OPTION_FIELDS

__all__ = ["add_flags", "add_cluster_flag", "config_from_args", "RUN_FLAGS", "ACTOR_FLAGS", "add_actor_flags", "options_from_args"]

_FIELD_DOCS = {f.name: f for f in fields(RunConfig)}


def _shape_arg(value: str) -> str:
    """A WxH name, or a file of ASCII art (its text goes into the config, so results are self-contained)."""
    path = Path(value)
    if "x" in value and value.replace("x", "").isdigit():
        return value
    if "\n" in value and set(value) <= set("#.X\n "):  # ASCII art itself, as a config file holds it
        return value
    if path.is_file():
        return path.read_text()
    raise argparse.ArgumentTypeError(f"{value!r} is neither WxH (e.g. 5x3) nor a readable ASCII shape file")


def _measured(what: str):
    """The type of a distribution flag: a spec as given, or ``trace:FILE.mcap``, the distribution of
    ``what`` that trace recorded ("delays": the agreement messages'; "intervals": between a module's
    rounds), as the ``quantiles:`` spec ``srmr trace timing`` prints (the config keeps that)."""
    def parse(text: str) -> str:
        if not text.startswith("trace:"):
            return text
        from srmr_actors.trace.reader import read_trace
        from srmr_actors.trace.timing import agreement_timing, delay_spec

        try:
            timing = agreement_timing(read_trace(text.removeprefix("trace:")))
            return delay_spec(timing.all_delays_s if what == "delays" else timing.intervals_s)
        except (OSError, ValueError) as exc:
            raise argparse.ArgumentTypeError(f"{text}: {exc}") from None
    return parse


_delay_arg, _round_time_arg = _measured("delays"), _measured("intervals")


_FLAGS: dict[str, dict] = {
    "shape": dict(type=_shape_arg, metavar="WxH|FILE", help="initial shape, e.g. 5x3, or an ASCII file"),
    "episodes": dict(type=int, help="learning episodes"),
    "steps": dict(type=int, metavar="T", help="timesteps per episode"),
    "learner": dict(choices=LEARNERS, help="GAPS variant"),
    "agreement": dict(choices=list(ALGORITHMS), metavar="ALG", help=f"agreement algorithm: {', '.join(ALGORITHMS)}"),
    "rounds": dict(type=int, metavar="K", help="agreement rounds per episode"),
    "theta_rounds": dict(type=int, metavar="M", help="theta mixing: agreement rounds on theta after each update "
                         f"(agree-reward, agree-all; default: {THETA_ROUNDS_DEFAULT} for those, 0 for the others)"),
    "module_count": dict(choices=MODULE_COUNTS, help="agree-all's N: given by the world service, or agreed by "
                         "the modules (a one-hot count share averaged episode after episode; sync metropolis or "
                         "pairwise)"),
    "mode": dict(choices=MODES, help="agreement mode"),
    "staleness": dict(type=int, metavar="S", help="async agreement: rounds a neighbour value may lag"),
    "agree_time": dict(type=float, metavar="S", help="agreement time budget in seconds (0: none)"),
    "agree_eps": dict(type=float, metavar="EPS", help="stop agreeing when a round changes the estimate less (0: never)"),
    "agree_loss": dict(flags=("--loss", "--agree-loss"), type=float, metavar="P",
                       help="in-process loss of agreement messages: async mode, each link loses each message with "
                       "chance P; sync mode, a module's message of a round reaches no neighbour (push-sum only, "
                       "run as robust push-sum)"),
    "agree_delay": dict(flags=("--delay",), type=_delay_arg, metavar="D", help="async mode in process: each "
                        "agreement message's delay in virtual time, per link: 2ms, uniform:1ms:5ms, exp:2ms, "
                        "quantiles:Q0,...,Qm, or trace:FILE.mcap (the delays a traced run measured)"),
    "round_time": dict(type=_round_time_arg, metavar="D", help="async mode in process: each module's compute time "
                       "per agreement round (trace:FILE.mcap: the intervals between a traced run's rounds), "
                       "in virtual time, a distribution like --delay"),
    "activation": dict(choices=ACTIVATIONS, help="turn model: sequential (each module sees the lattice the modules "
                       "before it left), snapshot (all see the start-of-step lattice), free (the actor engine only: "
                       "answers applied on wall-clock ticks)"),
    "alpha": dict(type=float, help="GAPS learning rate"),
    "alpha_schedule": dict(choices=ALPHA_SCHEDULES, help="learning-rate schedule"),
    "alpha_tau": dict(type=float, help="episodes scale of the inv schedule"),
    "prescreen": dict(action=argparse.BooleanOptionalAction, help="sample over legal actions only"),
    "support": dict(choices=list(SUPPORT_MODES), help="support signals"),
    "support_rule": dict(choices=list(SUPPORT_RULES), help="restriction driven by the support signal"),
    "growth": dict(metavar="WxH:EPS,...", help="incremental growth stages before the final shape"),
    "seed": dict(type=int, help="run seed (every random stream derives from it)"),
}
RUN_FLAGS = tuple(_FLAGS)


def add_flags(parser: argparse.ArgumentParser, names: tuple[str, ...] = RUN_FLAGS, *,
              choices: dict[str, tuple[str, ...]] | None = None, **defaults: object) -> None:
    """Add the named config flags; defaults come from RunConfig, and choices from the config's rules,
    unless a command narrows them (an engine that plays fewer turn models)."""
    for name in names:
        spec = dict(_FLAGS[name])
        if choices and name in choices:
            spec["choices"] = choices[name]
        default = defaults.get(name, _FIELD_DOCS[name].default)
        if default is not None:  # None: the help says what the default depends on
            spec["help"] = f"{spec['help']} (default: {default if not isinstance(default, str) or default else '-'})"
        flags = spec.pop("flags", ("--" + name.replace("_", "-"),))
        parser.add_argument(*flags, dest=name, default=default, **spec)


def add_cluster_flag(parser: argparse.ArgumentParser) -> None:
    """``--cluster ADDRESS``: the trials as tasks on an existing Dask distributed cluster."""
    parser.add_argument("--cluster", metavar="ADDRESS", default=None,
                        help="run each trial as one task on this Dask scheduler, e.g. tcp://scheduler:8786 "
                             "(needs the cluster extra; default: this machine's cores)")


def config_from_args(args: argparse.Namespace) -> RunConfig:
    """The RunConfig the parsed flags describe, over a ``--config`` file's fields; bad combinations
    raise ValueError with the rule."""
    values = {name: getattr(args, name) for name in RUN_FLAGS if hasattr(args, name)}
    return RunConfig(**{**getattr(args, CONFIG_FIELDS, {}), **values})


def _seconds(text: str) -> float:
    """A positive, finite number of seconds (nan and inf refused here, before they reach a config)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number of seconds") from None
    if not math.isfinite(value) or value <= 0:
        raise argparse.ArgumentTypeError(f"{text!r}: need a positive, finite number of seconds")
    return value


_ACTOR_FLAGS: dict[str, dict] = {
    "run": dict(flag="--run-id", metavar="ID", help="run id: keys live under srmr/<ID>/"),
    "endpoint": dict(metavar="tcp/IP:PORT", help="where the world service listens"),
    "listen": dict(metavar="tcp/IP:PORT", help="where this process listens for the others (across hosts: an "
                   "address they can reach; port 0 picks one)"),
    "router": dict(metavar="tcp/IP:PORT", help="connect only to this srmr router (a star) instead of meshing"),
    "tls": dict(metavar="DIR", help="the run's certificates from srmr certs: every link TLS with mutual "
                "authentication, each process confined to its own keys"),
    "zenoh_config": dict(metavar="FILE", help="your own Zenoh config (JSON5), laid under srmr's settings"),
    "procs": dict(type=int, metavar="P", help="module processes"),
    "turn_deadline": dict(type=_seconds, metavar="S", help="seconds before a missing action becomes a NOP"),
    "round_deadline": dict(type=_seconds, metavar="S", help="seconds a module waits per agreement round"),
    "barrier_deadline": dict(type=_seconds, metavar="S", help="seconds the world waits for end-of-episode reports"),
    "startup_timeout": dict(type=_seconds, metavar="S", help="seconds for every process to come up"),
    "delay": dict(type=_delay_arg, metavar="D", help="shim delay on agreement messages: 2ms, uniform:1ms:5ms, "
                  "exp:2ms, quantiles:Q0,...,Qm, or trace:FILE.mcap"),
    "loss": dict(type=float, metavar="P", help="shim loss probability on agreement messages"),
    "per_link": dict(action=argparse.BooleanOptionalAction, help="draw delay and loss per link"),
    "on_death": dict(choices=ON_DEATH, help="when a module dies: continue with its turns as NOP, or stop"),
    "checkpoint_every": dict(type=int, metavar="E", help="episodes between checkpoints of metrics and policies"),
}


ACTOR_FLAGS = tuple(_ACTOR_FLAGS)


def add_actor_flags(parser: argparse.ArgumentParser, names: tuple[str, ...] = ACTOR_FLAGS,
                    **defaults: object) -> None:
    """Add the named ActorOptions flags."""
    base = ActorOptions()
    for name in names:
        spec = dict(_ACTOR_FLAGS[name])
        flag = spec.pop("flag", "--" + name.replace("_", "-"))
        default = defaults.get(name, getattr(base, name))
        spec["help"] = f"{spec['help']} (default: {'a fresh one' if default is None else default if default != '' else '-'})"
        parser.add_argument(flag, dest=name, default=default, **spec)


def options_from_args(args: argparse.Namespace) -> ActorOptions:
    """The ActorOptions of the parsed flags (over those of --config); a run id or endpoint left
    unset is made fresh (a command that launches its own processes never shares them with another run)."""
    flags = {name: getattr(args, name) for name in _ACTOR_FLAGS if hasattr(args, name)}
    values = {**getattr(args, OPTION_FIELDS, {}), **{k: v for k, v in flags.items() if v is not None}}
    if "run" in flags and ("run" not in values or "endpoint" not in values):
        return ActorOptions.private(**values)
    return ActorOptions(**values)
