"""``srmr evaluate``: test runs of a saved policy or of the reference gait."""

from __future__ import annotations

from srmr_actors.config import RunConfig
from srmr_actors.engine.evaluate import evaluate_gait, evaluate_policy
from srmr_actors.experiments.base import TEST_SEED_OFFSET
from srmr_actors.policy import load_policy
from world import shape_from_spec
from world.render import gif_bytes

from .results import write_atomic

__all__ = ["evaluate"]


def evaluate(policy: str | None, *, gait: bool = False, shape: str | None = None, runs: int = 10,
             steps: int | None = None, seed: int | None = None, gif: str | None = None) -> int:
    """Print displacement ± s.e. and the stuck count; return 0. ``seed`` None: the docs' test protocol,
    1,000,000 + the policy's learning seed (1,000,000 for the gait), never a learning seed."""
    if gait == (policy is not None):
        raise ValueError("give a policy file or --gait, not both and not neither")
    chosen = shape_from_spec(shape) if shape else None
    if gait:
        cfg = RunConfig(shape=shape or "5x3")
        what = f"reference gait on {cfg.final_shape.name}"
        theta = None
    else:
        theta, cfg = load_policy(policy)
        what = f"{policy} ({cfg.learner}, {(chosen or cfg.final_shape).name}, learned with seed {cfg.seed})"
    protocol = seed is None
    seed = TEST_SEED_OFFSET + (0 if gait else cfg.seed) if protocol else seed
    if theta is None:
        report = evaluate_gait(cfg, runs=runs, steps=steps, seed=seed)
    else:
        report = evaluate_policy(theta, cfg, runs=runs, steps=steps, seed=seed, shape=chosen)
    source = " (1,000,000 + the learning seed: the test protocol)" if protocol and not gait else ""
    print(f"{what}, test seed {seed}{source}, T={steps or cfg.steps}: {report.summary()}")
    if gif:
        frames = report.last.frames
        titles = [f"t={t}" for t in range(len(frames))]
        write_atomic(gif, gif_bytes(frames, cfg.final_shape.terrain, titles=titles))
        print(f"animation of the last run in {gif}")
    return 0
