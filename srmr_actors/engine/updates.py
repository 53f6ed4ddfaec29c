"""A module's end-of-episode GAPS update from its agreed vector: one function for both agreement
modes, so the synchronous kernel and virtual-time agreement update alike (docs/DESIGN.md §3)."""

from __future__ import annotations

from numba import njit

from ..learning.agreement_vector import REWARD, unpack
from ..learning.gaps import agreed_step, gaps_update

__all__ = ["CENTRALIZED", "LOCAL", "AGREE_REWARD", "AGREE_ALL", "agreed_update"]

CENTRALIZED, LOCAL, AGREE_REWARD, AGREE_ALL = 0, 1, 2, 3


@njit(cache=True)
def agreed_update(learner, policy, counters, i, est, alpha, n, urows, nu, hat) -> None:
    """Module i's update from ``est``, its agreed vector (agree-reward: the reward alone; agree-all:
    the reward and the counter tables packed on ``urows[:nu]``, unpacked into the ``hat`` buffers)."""
    theta, expt, frozen = policy.theta, policy.expt, policy.frozen
    n_oa, e_oa, rows, n_rows = counters.n_oa, counters.e_oa, counters.rows, counters.n_rows
    if learner == AGREE_REWARD:
        gaps_update(theta[i], expt[i], n_oa[i], e_oa[i], rows[i], n_rows[i], alpha * est[REWARD], frozen)
        return
    n_hat, e_hat = hat
    unpack(est, urows, nu, n_hat, e_hat)
    gaps_update(theta[i], expt[i], n_hat, e_hat, urows, nu, agreed_step(alpha, est[REWARD], n), frozen)
