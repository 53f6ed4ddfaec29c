"""``srmr learn``: trials of the in-process engine and their results directory."""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import numpy as np

from srmr_actors.config import RunConfig, check_procs
from srmr_actors.engine.blocks import TrainResult, check_in_process, initial_theta, train
from srmr_actors.engine.checkpoint import CHECKPOINT, TrainState, check_same_config, load_state, save_state
from srmr_actors.engine.evaluate import evaluate_gait
from srmr_actors.engine.trials import run_trials
from srmr_actors.files import check_writable, holding
from srmr_actors.policy import load_policy, save_policy
from world.actions import N_ACTIONS

from .episode_bar import EpisodeBar
from .results import claim_out, plot_curves, write_config, write_csv, write_json

__all__ = ["learn", "write_result"]


def write_result(out: Path, result: TrainResult) -> None:
    """One trial's directory: config.json, metrics.csv, policy.npz, and for per-module tables
    theta_agreement.csv (how far apart they are after each block of episodes)."""
    cfg = result.config
    write_config(out, cfg, seed=cfg.seed, engine="in-process")
    write_csv(out / "metrics.csv", {
        "episode": np.arange(1, len(result.rewards) + 1),
        "reward": result.rewards,
        "agree_error": result.agree_error,
        "agree_rounds": result.agree_rounds,
        "modules": result.n_modules,
    })
    save_policy(out / "policy.npz", result.theta, cfg)
    if result.theta_blocks is not None and len(result.theta_blocks):
        b = result.theta_blocks
        write_csv(out / "theta_agreement.csv", {"episode": b[:, 0].astype(np.int64), "theta_gap": b[:, 1],
                                                "theta_gap_neighbours": b[:, 2], "theta_spread": b[:, 3]})


def _one_trial(cfg: RunConfig, out: Path, theta0, frozen, state: TrainState | None, every: int, bar,
               progress) -> TrainResult:
    """One trial with checkpoints; on Ctrl-C the results up to the last checkpoint are written."""
    def keep(st: TrainState) -> None:
        st.frozen = frozen
        save_state(out / CHECKPOINT, st)

    try:
        return train(cfg, theta0=theta0, frozen=frozen, progress=progress, resume=state, on_checkpoint=keep,
                     checkpoint_every=every)
    except KeyboardInterrupt:
        bar.close()
        if (out / CHECKPOINT).exists():
            last = load_state(out / CHECKPOINT)
            rounds = last.agree_rounds if last.agree_rounds is not None else np.zeros(last.done, np.int64)
            write_result(out, TrainResult(cfg, last.theta, last.rewards, last.agree_error, last.n_modules, rounds,
                                          np.array(cfg.final_shape.cells, np.int64)))  # positions: not checkpointed
            print(f"the {last.done} episodes up to the last checkpoint are in {out}/ (metrics.csv, policy.npz); "
                  f"srmr learn --resume {out} continues", file=sys.stderr)
        raise


def _configured(out: Path) -> RunConfig | None:
    """The config of ``out``'s config.json; None when it has none (a trial stopped before its results)."""
    try:
        return RunConfig.from_dict(json.loads((out / "config.json").read_text())["config"])
    except FileNotFoundError:
        return None
    except (OSError, KeyError, TypeError, ValueError) as exc:
        raise ValueError(f"{out}/config.json is not an srmr run's ({type(exc).__name__}: {exc})") from None


def learn(cfg: RunConfig | None, out: str | Path, *, trials: int = 1, procs: int | None = None,
          init_policy: str | None = None, freeze_init: bool = False, quiet: bool = False,
          force: bool = False, resume: bool = False, checkpoint_every: int = 1000,
          cluster: str | None = None) -> list[TrainResult]:
    """Run ``trials`` trials (seeds seed, seed+1, ...) and write the results directory ``out``
    (refused if it holds another run, unless ``force`` empties it).

    A single trial checkpoints every ``checkpoint_every`` episodes to out/checkpoint.npz;
    ``resume=True`` continues the trial checkpointed in ``out`` (its config, not ``cfg``), and ends
    with the θ the uninterrupted trial would have. Ctrl-C writes the results up to the last checkpoint.
    With ``cluster`` (a Dask scheduler's address) every trial is one task there, without checkpoints.
    """
    if cluster is not None:
        from srmr_actors.cluster import check_cluster

        if resume:
            raise ValueError("--resume goes on here from a checkpoint; a trial on --cluster keeps none")
        if procs is not None:
            raise ValueError("--procs shares out this machine's cores; with --cluster the workers' threads "
                             "decide how many trials run at once")
        check_cluster(cluster)
    if checkpoint_every < 1:
        raise ValueError(f"checkpoint-every {checkpoint_every}: need a whole number of episodes >= 1")
    if isinstance(trials, bool) or not isinstance(trials, int) or trials < 1:
        raise ValueError(f"trials {trials!r}: need a whole number, 1 or more")
    if procs is not None:
        check_procs(procs)
    if resume and not Path(out, CHECKPOINT).is_file():
        raise ValueError(f"{Path(out, CHECKPOINT)}: no checkpoint to resume from")  # before holding makes out
    theta0 = None
    if cfg is not None:
        check_in_process(cfg)  # a config file may name what this engine does not play: refused before out exists
        if init_policy:
            theta0, _ = load_policy(init_policy)
            initial_theta(cfg, cfg.stages[0][0].n, theta0)  # a policy of another shape: refused in one line
    with holding(out):
        return _learn(cfg, Path(out), trials=trials, procs=procs, theta0=theta0, freeze_init=freeze_init,
                      quiet=quiet, force=force, resume=resume, checkpoint_every=checkpoint_every, cluster=cluster)


def _learn(cfg: RunConfig | None, out: Path, *, trials: int, procs: int | None, theta0: np.ndarray | None,
           freeze_init: bool, quiet: bool, force: bool, resume: bool, checkpoint_every: int,
           cluster: str | None) -> list[TrainResult]:
    frozen = state = None
    if resume:
        state = load_state(out / CHECKPOINT)
        configured = _configured(out)
        if configured is not None:
            check_same_config(state.config, configured, out)
        cfg, frozen, trials = state.config, state.frozen, 1
        if not quiet:
            print(f"resuming {out}/ at episode {state.done} of {cfg.episodes}")
    else:
        out = claim_out(out, force)
    check_writable(out)  # before minutes of training, not after
    if theta0 is not None and freeze_init:
        frozen = np.abs(theta0).reshape(-1, cfg.n_obs, N_ACTIONS).sum(axis=(0, 2)) > 0
    cfgs = [cfg.replace(seed=cfg.seed + k) for k in range(trials)]
    procs = procs or min(trials, os.cpu_count() or 1)
    bar = EpisodeBar(total=cfg.episodes * trials, unit="ep",
                     desc=f"learn {cfg.learner} {cfg.final_shape.name}", disable=quiet, smoothing=0.05,
                     initial=state.done if state is not None else 0)
    progress = bar.update

    def save(k: int, result: TrainResult) -> None:
        write_result(out / "trials" / f"trial-{k:03d}" if trials > 1 else out, result)

    if trials == 1 and cluster is None:
        results = [_one_trial(cfg, out, theta0, frozen, state, checkpoint_every, bar, progress)]
        save(0, results[0])
        (out / CHECKPOINT).unlink(missing_ok=True)  # finished: nothing left to resume
    else:
        results = run_trials(cfgs, procs=procs, theta0=theta0, frozen=frozen, progress=progress, on_result=save,
                             cluster=cluster)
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
    if not quiet:  # Python-speed test runs: seconds per thousand modules, so say what is going on
        print(f"testing the reference gait for the plot: 10 runs of {cfg.steps} steps, "
              f"{cfg.n_modules} modules", flush=True)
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
