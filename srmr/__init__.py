"""srmr's Python API: configure, learn, evaluate, run the actors, read a trace — from one place.

    import srmr

    cfg = srmr.RunConfig(shape="5x3", episodes=2000, learner="agree-all", seed=0)   # or srmr.load_config(FILE)
    result = srmr.learn(cfg)                          # the in-process engine: .theta, .rewards per episode
    print(srmr.evaluate(result.theta, cfg, runs=10, seed=1_000_000).summary())
    run = srmr.run_actors(cfg.replace(episodes=50), srmr.ActorOptions(procs=2), "results/api-run")
    trace = srmr.read_trace("run.mcap")              # .messages, .config; or the mcap reader with DecoderFactory

The command line (``srmr learn``, ``srmr run`` ...) calls these same functions. ``world.aec_env`` and
``world.parallel_env`` (PettingZoo) are here too.
"""

from __future__ import annotations

from pathlib import Path

from srmr_actors.actors.launcher import ActorRun, run_actors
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
    "ActorOptions", "ActorRun", "DecoderFactory", "Evaluation", "RunConfig", "Trace", "TrainResult", "aec_env",
    "evaluate", "evaluate_gait", "learn", "load_config", "load_policy", "parallel_env", "read_trace", "run_actors",
    "save_policy",
]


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
