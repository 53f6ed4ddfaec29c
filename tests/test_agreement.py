"""Agreement arithmetic: K synchronous rounds equal W^K x (docs/DESIGN.md §4)."""

import numpy as np
import pytest

from srmr_actors.learning.agreement import (
    ALGORITHMS,
    EXACT,
    PUSH_SUM,
    agree_sync,
    algorithm_code,
    mixing_matrix,
    neighbor_csr,
)
from world import shape_from_ascii

RECT = np.array([(x, y) for y in range(3) for x in range(5)], dtype=np.int64)
IRREGULAR = np.array(shape_from_ascii("#...\n#...\n####\n.#..").cells, dtype=np.int64)


def run(alg, pos, x, rounds):
    indptr, indices = neighbor_csr(pos)
    X = np.array(x, dtype=np.float64).reshape(len(pos), -1)
    if algorithm_code(alg) == PUSH_SUM:
        X = np.hstack([X, np.ones((len(pos), 1))])
    out = agree_sync(X.copy(), indptr, indices, pos, algorithm_code(alg), rounds, np.empty_like(X), np.empty(4))
    return out[:, :-1] / out[:, -1:] if algorithm_code(alg) == PUSH_SUM else out


@pytest.mark.parametrize("alg", [a for a in ALGORITHMS if a != "exact"])
@pytest.mark.parametrize("pos", [RECT, IRREGULAR], ids=["5x3", "irregular"])
def test_sync_rounds_equal_matrix_product(alg, pos):
    x = np.random.default_rng(0).normal(size=(len(pos), 3))
    rounds = 7
    got = run(alg, pos, x, rounds)
    state = np.hstack([x, np.ones((len(pos), 1))]) if alg == "push-sum" else x.copy()
    for k in range(rounds):
        state = mixing_matrix(alg, pos, k) @ state
    expect = state[:, :-1] / state[:, -1:] if alg == "push-sum" else state
    np.testing.assert_allclose(got, expect, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("alg", ["metropolis", "pairwise", "push-sum"])
def test_exact_average_algorithms_converge_to_the_mean(alg):
    x = np.random.default_rng(1).normal(size=len(IRREGULAR))
    got = run(alg, IRREGULAR, x, 400)
    np.testing.assert_allclose(got[:, 0], x.mean(), atol=1e-9)


def test_metropolis_is_doubly_stochastic_and_neighbors_is_not():
    Wm = mixing_matrix("metropolis", IRREGULAR)
    np.testing.assert_allclose(Wm.sum(axis=0), 1)
    np.testing.assert_allclose(Wm.sum(axis=1), 1)
    Wn = mixing_matrix("neighbors", IRREGULAR)
    np.testing.assert_allclose(Wn.sum(axis=1), 1)
    assert np.abs(Wn.sum(axis=0) - 1).max() > 0.1


def test_neighbors_settles_away_from_the_mean_on_an_irregular_graph():
    x = np.zeros(len(IRREGULAR))
    x[0] = 1.0  # the tip of the long arm
    got = run("neighbors", IRREGULAR, x, 500)[:, 0]
    assert np.ptp(got) < 1e-9  # it agrees...
    assert abs(got[0] - x.mean()) > 1e-3  # ...on the wrong value


def test_pairwise_rounds_are_matchings():
    for k in range(4):
        W = mixing_matrix("pairwise", RECT, k)
        assert set(np.round(W[W > 0], 12)) <= {0.5, 1.0}
        np.testing.assert_allclose(W, W.T)


def test_exact_is_the_column_mean():
    x = np.random.default_rng(2).normal(size=(len(RECT), 2))
    indptr, indices = neighbor_csr(RECT)
    out = agree_sync(x.copy(), indptr, indices, RECT, EXACT, 1, np.empty_like(x), np.empty(4))
    np.testing.assert_allclose(out, np.broadcast_to(x.mean(axis=0), x.shape))


def test_unknown_algorithm_is_refused():
    with pytest.raises(ValueError, match="push-sum"):
        algorithm_code("gossip")
