"""``srmr evaluate``: test runs of a saved policy or of the reference gait."""

from __future__ import annotations

from srmr_actors.config import RunConfig
from srmr_actors.evaluate import evaluate_gait, evaluate_policy
from srmr_actors.policy import load_policy
from world import shape_from_spec
from world.render import gif_bytes

from .results import write_atomic

__all__ = ["evaluate"]


def evaluate(policy: str | None, *, gait: bool = False, shape: str | None = None, runs: int = 10,
             steps: int | None = None, seed: int = 0, gif: str | None = None) -> int:
    """Print displacement ± s.e. and the stuck count; return 0."""
    if gait == (policy is not None):
        raise ValueError("give a policy file or --gait, not both and not neither")
    chosen = shape_from_spec(shape) if shape else None
    if gait:
        cfg = RunConfig(shape=shape or "5x3")
        report = evaluate_gait(cfg, runs=runs, steps=steps, seed=seed)
        what = f"reference gait on {cfg.final_shape.name}"
    else:
        theta, cfg = load_policy(policy)
        report = evaluate_policy(theta, cfg, runs=runs, steps=steps, seed=seed, shape=chosen)
        what = f"{policy} ({cfg.learner}, {(chosen or cfg.final_shape).name}, learned with seed {cfg.seed})"
    print(f"{what}, test seed {seed}, T={steps or cfg.steps}: {report.summary()}")
    if gif:
        frames = report.last.frames
        titles = [f"t={t}" for t in range(len(frames))]
        write_atomic(gif, gif_bytes(frames, cfg.final_shape.terrain, titles=titles))
        print(f"animation of the last run in {gif}")
    return 0
