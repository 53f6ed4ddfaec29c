"""``srmr learn``: trials of the in-process engine and their results directory."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from tqdm import tqdm

from srmr_actors.config import RunConfig
from srmr_actors.engine import TrainResult
from srmr_actors.evaluate import evaluate_gait
from srmr_actors.policy import load_policy, save_policy
from srmr_actors.trials import run_trials
from world.actions import N_ACTIONS

from .results import claim_out, plot_curves, write_config, write_csv, write_json

__all__ = ["learn", "write_result"]


def write_result(out: Path, result: TrainResult) -> None:
    """One trial's directory: config.json, metrics.csv, policy.npz."""
    cfg = result.config
    write_config(out, cfg, seed=cfg.seed, engine="in-process")
    write_csv(out / "metrics.csv", {
        "episode": np.arange(1, len(result.rewards) + 1),
        "reward": result.rewards,
        "agree_error": result.agree_error,
        "modules": result.n_modules,
    })
    save_policy(out / "policy.npz", result.theta, cfg)


def learn(cfg: RunConfig, out: str | Path, *, trials: int = 1, procs: int | None = None,
          init_policy: str | None = None, freeze_init: bool = False, quiet: bool = False,
          force: bool = False) -> list[TrainResult]:
    """Run ``trials`` trials (seeds seed, seed+1, ...) and write the results directory ``out``
    (refused if it holds another run, unless ``force`` empties it)."""
    out = claim_out(out, force)
    theta0 = frozen = None
    if init_policy:
        theta0, _ = load_policy(init_policy)
        if freeze_init:
            frozen = np.abs(theta0).reshape(-1, cfg.n_obs, N_ACTIONS).sum(axis=(0, 2)) > 0
    cfgs = [cfg.replace(seed=cfg.seed + k) for k in range(trials)]
    procs = procs or min(trials, os.cpu_count() or 1)
    bar = tqdm(total=cfg.episodes * trials, unit="ep", desc=f"learn {cfg.learner} {cfg.final_shape.name}",
               disable=quiet, smoothing=0.05, postfix="compiling the engine (numba; ~40 s on a first run, then cached)")

    compiling = not quiet

    def progress(n: int) -> None:
        nonlocal compiling
        if compiling:  # the first episodes are done: compiling (or loading the cache) is over
            compiling = False
            bar.set_postfix_str("", refresh=False)
        bar.update(n)

    def save(k: int, result: TrainResult) -> None:
        write_result(out / "trials" / f"trial-{k:03d}" if trials > 1 else out, result)

    results = run_trials(cfgs, procs=procs, theta0=theta0, frozen=frozen, progress=progress, on_result=save)
    bar.close()
    rewards = np.array([r.rewards for r in results])
    if trials > 1:
        write_config(out, cfg, seeds=[c.seed for c in cfgs], trials=trials, engine="in-process")
        write_csv(out / "metrics.csv", {
            "episode": np.arange(1, cfg.episodes + 1),
            "reward": rewards.mean(axis=0),
            "reward_se": rewards.std(axis=0, ddof=1) / np.sqrt(trials),
            "agree_error": np.mean([r.agree_error for r in results], axis=0),
        })
        save_policy(out / "policy.npz", results[0].theta, results[0].config)
    gait = evaluate_gait(cfg, runs=10, seed=cfg.seed).mean
    title = (f"{cfg.learner} on {cfg.final_shape.name}, alpha={cfg.alpha}, prescreen={cfg.prescreen}, "
             f"support={cfg.support}, seeds {cfgs[0].seed}..{cfgs[-1].seed}")
    plot_curves(out / "learning_curve.png", {cfg.learner: rewards}, title=title, reference=gait)
    tail = rewards[:, -min(1000, cfg.episodes):].mean(axis=1)
    summary = {"last_1000_mean": float(tail.mean()), "last_1000_per_trial": tail.tolist(),
               "reference_gait_mean": gait, "trials": trials}
    write_json(out / "summary.json", summary)
    if not quiet:
        print(f"mean reward over the last {min(1000, cfg.episodes)} episodes: {tail.mean():.3f} "
              f"(per trial {np.round(tail, 3).tolist()}); reference gait {gait:.3f}")
        print(f"results in {out}/ (config.json, metrics.csv, policy.npz, learning_curve.png)")
    return results
