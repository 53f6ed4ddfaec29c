"""Agreement (consensus) arithmetic over the face-adjacency graph (docs/DESIGN.md §4).

One round:  x_i <- w_ii x_i + sum_j w_ij x_j, own value first, then neighbours by ascending id,
so the in-process engine and the actors produce bit-identical numbers.

neighbors   w_ij = 1/(1+d_i)                       (row stochastic: not the exact average)
metropolis  w_ij = 1/(1+max(d_i, d_j)), w_ii = 1 - sum_j w_ij   (doubly stochastic)
pairwise    disjoint pairs average: w_ii = w_ip = 1/2 for this round's partner p
push-sum    s_i <- s_i/(1+d_i) + sum_j s_j/(1+d_j), same for the weights w; estimate s/w
            (under loss: robust push-sum, on running sums, :func:`robust_push_sum_sync`)
exact       the true mean (in-process reference only)
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ..config import ALGORITHMS as _NAMES

__all__ = [
    "ALGORITHMS", "NEIGHBORS", "METROPOLIS", "PAIRWISE", "PUSH_SUM", "EXACT", "algorithm_code",
    "pairwise_partner", "mixing_weights", "mix", "agree_sync", "robust_push_sum_sync", "mixing_matrix", "neighbor_csr", "second_eigenvalue",
]

NEIGHBORS, METROPOLIS, PAIRWISE, PUSH_SUM, EXACT = 0, 1, 2, 3, 4
ALGORITHMS = dict(zip(_NAMES, (NEIGHBORS, METROPOLIS, PAIRWISE, PUSH_SUM, EXACT), strict=True))
"""Each algorithm's code in the compiled kernels, by its name in config.ALGORITHMS."""


def algorithm_code(name: str) -> int:
    if name not in ALGORITHMS:
        raise ValueError(f"agreement algorithm {name!r}: use one of {', '.join(ALGORITHMS)}")
    return ALGORITHMS[name]


@njit(cache=True)
def pairwise_partner(k, x, y, nbr_x, nbr_y) -> int:
    """Slot of module (x, y)'s partner in round k, or -1.

    Lattice edges split into four matchings: horizontal with even / odd left x, vertical with
    even / odd lower y; round k uses matching k mod 4. Known from positions alone, so each
    module finds its partner locally.
    """
    c = k % 4
    if c < 2:
        px = x + 1 if x % 2 == c else x - 1
        py = y
    else:
        px = x
        py = y + 1 if y % 2 == c - 2 else y - 1
    for s in range(nbr_x.shape[0]):
        if nbr_x[s] == px and nbr_y[s] == py:
            return s
    return -1


@njit(cache=True)
def mixing_weights(alg, deg_i, nbr_degs, partner, w) -> float:
    """Fill w[j] for each neighbour slot and return the self weight w_ii."""
    d = nbr_degs.shape[0]
    if alg == NEIGHBORS:
        for j in range(d):
            w[j] = 1.0 / (1.0 + deg_i)
        return 1.0 / (1.0 + deg_i)
    if alg == METROPOLIS:
        total = 0.0
        for j in range(d):
            w[j] = 1.0 / (1.0 + max(deg_i, nbr_degs[j]))
            total += w[j]
        return 1.0 - total
    if alg == PAIRWISE:
        for j in range(d):
            w[j] = 0.0
        if partner < 0:
            return 1.0
        w[partner] = 0.5
        return 0.5
    if alg == PUSH_SUM:
        for j in range(d):
            w[j] = 1.0 / (1.0 + nbr_degs[j])
        return 1.0 / (1.0 + deg_i)
    raise ValueError("mixing_weights: no local weights for this algorithm")


@njit(cache=True)
def mix(X, self_row, nbr_rows, w_self, w, out) -> None:
    """out = w_self * X[self_row] + sum_j w[j] * X[nbr_rows[j]], summed in that order.

    Row by row, so that the inner loop runs along contiguous memory; every element still sums its
    terms in the fixed order (own value, then neighbours by ascending id)."""
    own = X[self_row]
    for m in range(X.shape[1]):
        out[m] = w_self * own[m]
    for j in range(nbr_rows.shape[0]):
        wj = w[j]
        row = X[nbr_rows[j]]
        for m in range(X.shape[1]):
            out[m] += wj * row[m]


@njit(cache=True)
def agree_sync(X, indptr, indices, pos, alg, rounds, Y, w, first_round=0, eps=0.0, used=None) -> np.ndarray:
    """K synchronous rounds on the rows of X (one row per module); returns the buffer holding the result.

    X and Y are equal-shaped work buffers; w has room for the largest degree. For ``exact`` every
    row becomes the column mean, summed by ascending module id. Round k uses pairwise matching
    first_round + k. With eps > 0 a module stops once a round moves its reward estimate (column 0;
    push-sum: column 0 over the weight, the last column) by less than eps: its neighbours keep the
    last value it sent, as the actors' neighbours do after the round deadline. ``used[0]`` (if
    given) gets the rounds run.
    """
    n, m = X.shape
    if alg == EXACT:
        for c in range(m):
            s = 0.0
            for i in range(n):
                s += X[i, c]
            mean = s / n
            for i in range(n):
                X[i, c] = mean
        if used is not None:
            used[0] = 1
        return X
    nb_deg = np.empty(4, dtype=np.int64)
    nb_x = np.empty(4, dtype=np.int64)
    nb_y = np.empty(4, dtype=np.int64)
    stopped = np.zeros(n, dtype=np.bool_)
    final = np.empty((n if eps > 0 else 0, m))
    n_stopped = 0
    ran = 0
    for k in range(rounds):
        for i in range(n):
            if stopped[i]:
                Y[i] = X[i]
                continue
            lo, hi = indptr[i], indptr[i + 1]
            d = hi - lo
            for s in range(d):
                j = indices[lo + s]
                nb_deg[s] = indptr[j + 1] - indptr[j]
                nb_x[s] = pos[j, 0]
                nb_y[s] = pos[j, 1]
            partner = -1
            if alg == PAIRWISE:
                partner = pairwise_partner(first_round + k, pos[i, 0], pos[i, 1], nb_x[:d], nb_y[:d])
            w_self = mixing_weights(alg, d, nb_deg[:d], partner, w)
            mix(X, i, indices[lo:hi], w_self, w, Y[i])
        ran += 1
        if eps > 0:
            for i in range(n):
                if not stopped[i] and abs(_estimate(Y[i], alg) - _estimate(X[i], alg)) < eps:
                    stopped[i] = True
                    n_stopped += 1
                    final[i] = Y[i]
                    Y[i] = X[i]  # what its neighbours go on seeing
        X, Y = Y, X
        if n_stopped == n:
            break
    for i in range(n):
        if stopped[i]:
            X[i] = final[i]
    if used is not None:
        used[0] = ran
    return X


@njit(cache=True)
def robust_push_sum_sync(X, indptr, indices, lost) -> None:
    """Synchronous rounds of robust push-sum on the rows of X (weight last), in place; module j's
    message of round k reaches none of its neighbours where ``lost[k, j]``.

    The arithmetic of the actors' RobustPushSum, all modules sending before any receives:
        emit:    share_i = x_i / (1 + d_i);  sigma_i += share_i;  x_i = share_i
        absorb:  x_i += sigma_j - rho_ij;  rho_ij = sigma_j     (j's message arrived; ascending j)
    A lost message's mass comes with j's next one; what is still in flight after the last round is
    missing from this agreement. Without loss it is push-sum, up to rounding.
    """
    n, m = X.shape
    sigma = np.zeros((n, m))
    rho = np.zeros((indices.shape[0], m))  # per directed edge: the last sigma_j that reached i
    for k in range(lost.shape[0]):
        for i in range(n):
            parts = 1.0 + (indptr[i + 1] - indptr[i])
            for c in range(m):
                X[i, c] = X[i, c] / parts
                sigma[i, c] += X[i, c]
        for i in range(n):
            for e in range(indptr[i], indptr[i + 1]):
                j = indices[e]
                if lost[k, j]:
                    continue
                for c in range(m):
                    X[i, c] += sigma[j, c] - rho[e, c]
                    rho[e, c] = sigma[j, c]


@njit(cache=True)
def _estimate(row, alg) -> float:
    """A module's reward estimate from its agreement vector: column 0, over the weight for push-sum."""
    return row[0] / row[row.shape[0] - 1] if alg == PUSH_SUM else row[0]


def neighbor_csr(positions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Face-adjacency of the modules at ``positions`` as CSR (indptr, indices), neighbours ascending."""
    where = {(int(x), int(y)): i for i, (x, y) in enumerate(positions.tolist())}
    indptr = [0]
    indices: list[int] = []
    for x, y in positions.tolist():
        nb = sorted(where[c] for c in ((x, y + 1), (x + 1, y), (x, y - 1), (x - 1, y)) if c in where)
        indices.extend(nb)
        indptr.append(len(indices))
    return np.array(indptr, dtype=np.int64), np.array(indices, dtype=np.int64)


def mixing_matrix(alg: str, positions: np.ndarray, k: int = 0) -> np.ndarray:
    """The round-k matrix W (x <- W x) that ``agree_sync`` applies, for analysis and tests."""
    code = algorithm_code(alg)
    if code == EXACT:
        n = len(positions)
        return np.full((n, n), 1.0 / n)
    indptr, indices = neighbor_csr(positions)
    n = len(positions)
    W = np.zeros((n, n))
    w = np.zeros(4)
    for i in range(n):
        nb = indices[indptr[i]:indptr[i + 1]]
        degs = indptr[nb + 1] - indptr[nb]
        partner = -1
        if code == PAIRWISE:
            partner = pairwise_partner(k, positions[i, 0], positions[i, 1], positions[nb, 0], positions[nb, 1])
        W[i, i] = mixing_weights(code, indptr[i + 1] - indptr[i], degs, partner, w)
        W[i, nb] = w[: len(nb)]
    return W


def second_eigenvalue(alg: str, positions: np.ndarray) -> float:
    """|lambda_2| of the matrix ``alg`` applies on the lattice at ``positions``: the rate at which its
    rounds shrink the disagreement there (nan for pairwise, whose matrix changes every round)."""
    if alg == "pairwise":
        return float("nan")
    moduli = np.sort(np.abs(np.linalg.eigvals(mixing_matrix(alg, np.asarray(positions, dtype=np.int64)))))
    return float(moduli[-2]) if len(moduli) > 1 else 0.0
