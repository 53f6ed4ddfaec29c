"""Agreement convergence from per-module histories: error to the exact mean and disagreement (docs/DESIGN.md §4)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Convergence", "convergence", "second_eigenvalue_modulus", "theta_agreement"]


@dataclass(frozen=True)
class Convergence:
    """Per round k: when the last module finished it, the max error to the exact mean and max - min."""

    round: np.ndarray
    time_s: np.ndarray
    max_error: np.ndarray
    disagreement: np.ndarray
    rms_error: np.ndarray

    def time_to(self, eps: float) -> float:
        """Seconds until the max error first fell under eps (nan if never)."""
        hit = np.flatnonzero(self.max_error < eps)
        return float(self.time_s[hit[0]]) if hit.size else float("nan")

    def rounds_to(self, eps: float) -> float:
        hit = np.flatnonzero(self.max_error < eps)
        return float(self.round[hit[0]]) if hit.size else float("nan")


def convergence(history: np.ndarray, x0: np.ndarray) -> Convergence:
    """history rows (module, round, wall time, estimate); a module that stopped early keeps its last value."""
    n = len(x0)
    mean = float(np.mean(x0))
    ids = history[:, 0].astype(int)
    rounds = history[:, 1].astype(int)
    if set(ids) != set(range(n)):
        raise ValueError(f"history covers modules {sorted(set(ids))}, expected 0..{n - 1}")
    last = rounds.max()
    value = np.full((last + 1, n), np.nan)
    stamp = np.full((last + 1, n), np.nan)
    value[rounds, ids] = history[:, 3]
    stamp[rounds, ids] = history[:, 2]
    for k in range(1, last + 1):  # carry a finished module's value forward
        gone = np.isnan(value[k])
        value[k, gone] = value[k - 1, gone]
        stamp[k, gone] = stamp[k - 1, gone]
    t0 = np.nanmin(stamp[0])
    err = np.abs(value - mean)
    return Convergence(np.arange(last + 1), np.nanmax(stamp, axis=1) - t0, err.max(axis=1),
                       value.max(axis=1) - value.min(axis=1), np.sqrt((err ** 2).mean(axis=1)))


def theta_agreement(theta: np.ndarray, pos: np.ndarray | None = None) -> tuple[float, float, float]:
    """How far apart the modules' tables theta (N, O, 9) are: the largest |theta_i - theta_j| over all
    module pairs and entries; the same over the pairs face-adjacent at ``pos`` (N, 2) (nan without);
    and the largest ||theta_i - mean|| / ||mean|| (Frobenius). All nan for one shared table."""
    if theta.shape[0] == 1:
        return float("nan"), float("nan"), float("nan")
    gap = float((theta.max(axis=0) - theta.min(axis=0)).max())
    near = float("nan")
    if pos is not None:
        at = {(int(x), int(y)): i for i, (x, y) in enumerate(pos)}
        pairs = [(i, at[(int(x) + dx, int(y) + dy)]) for i, (x, y) in enumerate(pos)
                 for dx, dy in ((1, 0), (0, 1)) if (int(x) + dx, int(y) + dy) in at]
        near = max((float(np.abs(theta[i] - theta[j]).max()) for i, j in pairs), default=float("nan"))
    mean = theta.mean(axis=0)
    norm = float(np.linalg.norm(mean))
    spread = float(np.linalg.norm(theta - mean, axis=(1, 2)).max() / norm) if norm > 0 else float("nan")
    return gap, near, spread


def second_eigenvalue_modulus(W: np.ndarray) -> float:
    """|lambda_2| of W: the rate at which the error of x <- W x shrinks per round (for doubly stochastic W)."""
    moduli = np.sort(np.abs(np.linalg.eigvals(W)))[::-1]
    return float(moduli[1]) if len(moduli) > 1 else 0.0
