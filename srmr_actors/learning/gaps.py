"""GAPS: gradient ascent in policy space for a Gibbs table policy (docs/DESIGN.md §3).

pi(a|o) = exp(theta[o, a]) / sum_b exp(theta[o, b])       (over legal b when pre-screened)
per episode: N_oa[o, a] += 1 for the action taken, E_oa[o, :] += pi(.|o)
at the end:  theta += alpha * R * (N_oa - E_oa)

theta only changes between episodes, so each row keeps exp(theta[o] - max theta[o]) cached
(``expt``): a decision is then a masked sum and one draw, with no exponential.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from world.actions import N_ACTIONS

__all__ = ["action_probs", "sample_action", "decide", "refresh_exp", "exp_table", "gaps_update", "agreed_step"]

_TINY = 1e-250  # below this the cached row has underflowed on the legal actions


@njit(cache=True)
def action_probs(theta_row, mask, out) -> None:
    """Softmax of theta_row over the actions where mask is True; 0 elsewhere (no cache)."""
    m = -np.inf
    for a in range(theta_row.shape[0]):
        if mask[a] and theta_row[a] > m:
            m = theta_row[a]
    z = 0.0
    for a in range(theta_row.shape[0]):
        if mask[a]:
            out[a] = np.exp(theta_row[a] - m)
            z += out[a]
        else:
            out[a] = 0.0
    for a in range(theta_row.shape[0]):
        out[a] /= z


@njit(cache=True)
def sample_action(probs, u) -> int:
    """Inverse-CDF draw with one uniform u in [0, 1): the first a whose cumulative mass exceeds u."""
    c = 0.0
    last = 0
    for a in range(probs.shape[0]):
        if probs[a] > 0.0:
            c += probs[a]
            last = a
            if u < c:
                return a
    return last  # u fell in the rounding gap below 1.0


@njit(cache=True)
def refresh_exp(theta_row, exp_row) -> None:
    """exp_row = exp(theta_row - max theta_row): the cache ``decide`` reads."""
    m = theta_row[0]
    for a in range(1, theta_row.shape[0]):
        if theta_row[a] > m:
            m = theta_row[a]
    for a in range(theta_row.shape[0]):
        exp_row[a] = np.exp(theta_row[a] - m)


def exp_table(theta: np.ndarray) -> np.ndarray:
    """The cache for a whole table, as refresh_exp computes it row by row."""
    out = np.empty_like(theta)
    flat_t = theta.reshape(-1, theta.shape[-1])
    flat_o = out.reshape(-1, theta.shape[-1])
    for k in range(flat_t.shape[0]):
        refresh_exp(flat_t[k], flat_o[k])
    return out


@njit(cache=True)
def decide(theta, expt, g, o, mask, u, probs) -> int:
    """One decision of learner g at observation o: pi(.|o) restricted to the mask into ``probs``, and
    the sampled action. Tables are (G, O, 9) and indexed in place: no row views on the hot path."""
    z = 0.0
    for a in range(N_ACTIONS):
        if mask[a]:
            z += expt[g, o, a]
    if z < _TINY:
        action_probs(theta[g, o], mask, probs)
    else:
        inv = 1.0 / z
        for a in range(N_ACTIONS):
            probs[a] = expt[g, o, a] * inv if mask[a] else 0.0
    return sample_action(probs, u)


@njit(cache=True)
def agreed_step(alpha, r_hat, n) -> float:
    """agree-all: alpha * R_hat * N, rescaling agreed means of the counters to pooled scale."""
    return alpha * r_hat * n


@njit(cache=True)
def gaps_update(theta, expt, n_oa, e_oa, rows, n_rows, alpha_r, frozen) -> None:
    """theta[o] += alpha*R * (N_oa[o] - E_oa[o]) on the visited rows, frozen rows untouched."""
    for k in range(n_rows):
        o = rows[k]
        if frozen[o]:
            continue
        for a in range(theta.shape[1]):
            theta[o, a] += alpha_r * (n_oa[o, a] - e_oa[o, a])
        refresh_exp(theta[o], expt[o])
