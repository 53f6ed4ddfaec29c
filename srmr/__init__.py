"""srmr's Python API: configure, learn, evaluate, run the actors, read a trace — from one place.

    import srmr

    cfg = srmr.RunConfig(shape="5x3", episodes=2000, seed=0)      # or srmr.load_config(FILE)
    result = srmr.learn(cfg)                          # the in-process engine: .theta, .rewards per episode
    print(srmr.evaluate(result.theta, cfg, runs=10, seed=1_000_000).summary())
    run = srmr.run_actors(cfg.replace(episodes=10), out="results/api-run", trace="run.mcap")  # or RunFailed
    trace = srmr.read_trace("run.mcap")              # .messages, .config; or the mcap reader with DecoderFactory

The command line (``srmr learn``, ``srmr run`` ...) calls these same functions, with RunConfig's defaults.
A script that runs the actors needs ``if __name__ == "__main__":`` (their processes are spawned, and
import the script again). ``world.aec_env`` and ``world.parallel_env`` (PettingZoo) are here too.
"""

from __future__ import annotations

from pathlib import Path

from srmr_actors.actors.launcher import ActorRun, RunFailed
from srmr_actors.config import RunConfig
from srmr_actors.engine.blocks import TrainResult
from srmr_actors.engine.blocks import train as learn
from srmr_actors.engine.evaluate import Evaluation, evaluate_gait
from srmr_actors.engine.evaluate import evaluate_policy as evaluate
from srmr_actors.policy import load_policy, save_policy
from srmr_actors.trace import DecoderFactory
from srmr_actors.trace.reader import Trace, read_trace
from srmr_actors.transport.options import ActorOptions
from world import aec_env, parallel_env

__all__ = [
    "ActorOptions", "ActorRun", "DecoderFactory", "Evaluation", "RunConfig", "RunFailed", "Trace",
    "TrainResult", "aec_env", "evaluate", "evaluate_gait", "learn", "load_config", "load_policy",
    "parallel_env", "read_trace", "run_actors", "save_policy",
]


def run_actors(cfg: RunConfig, opts: ActorOptions | None = None, out: str | Path = "results/run", *,
               trace: str | Path | None = None, force: bool = False, quiet: bool = True) -> ActorRun:
    """The actor engine over Zenoh, as ``srmr run``: writes the same results directory ``out`` (config.json,
    metrics.csv, policy.npz, learning_curve.png, world.json; refused if it holds another run unless
    ``force``) and returns the ActorRun; ``trace=FILE`` also records every message as MCAP.

    Like ``srmr run`` without --run-id and --endpoint, a run id or endpoint left at ActorOptions'
    defaults (those of hand-started processes) becomes a fresh run id and a free loopback port, so two
    runs never meet. A part that fails raises RunFailed: ``reason`` (one line), ``files`` (what was
    written), ``result`` (the ActorRun of what was kept)."""
    from tools.run import run

    return run(cfg, _launched(opts or ActorOptions()), out, trace=trace, force=force, quiet=quiet)


def _launched(opts: ActorOptions) -> ActorOptions:
    """``opts`` with a fresh run id and a free port where they hold the hand-started defaults."""
    unset = {name: None for name in ("run", "endpoint") if getattr(opts, name) == getattr(ActorOptions, name)}
    return ActorOptions.private(**{**opts.to_dict(), **unset}) if unset else opts


def load_config(path: str | Path) -> RunConfig:
    """The RunConfig of a TOML file or of a results directory's config.json, as ``--config`` reads it
    (settings the file leaves out take RunConfig's defaults)."""
    from dataclasses import fields

    from tools.config_file import read_config_file

    names = {f.name for f in fields(RunConfig)}
    settings = read_config_file(path)
    unknown = sorted(set(settings) - names - {f.name for f in fields(ActorOptions)} - {"trials"})
    if unknown:
        raise ValueError(f"{path}: unknown settings {unknown}")
    return RunConfig(**{k: v for k, v in settings.items() if k in names})
