"""Agreement values on the wire and in a module process's inbox (docs/DESIGN.md §3, §4, §5).

A module's agreement vector (laid out in :mod:`srmr_actors.learning.agreement_vector`) holds its reward and
its counter tables on every row; on the wire only the non-zero table entries travel. theta mixing's
rounds follow an episode's K rounds on the same key, numbered K, K+1, ...; their vector is
theta.flat, whose non-zero entries travel as the table part (``n_val``; ``e_val`` all zero). The
inbox keeps what neighbours sent, by episode, sender and round, and answers the questions a round
asks of it: are all round-k values in, which value stands in for a late one, what is the freshest
value a neighbour has sent.
"""

from __future__ import annotations

import numpy as np

from world.actions import N_ACTIONS

from ..config import RunConfig
from ..learning.agreement_vector import REWARD, WEIGHT, count_index, table_blocks, vector_length
from .reject import Reject

__all__ = ["AgreementInbox", "body_to_theta", "body_to_vector", "table_size", "theta_to_body", "vector_to_body"]


def table_size(cfg: RunConfig) -> int:
    """Entries of one counter table on the wire: n_obs x 9 when the tables are agreed on, else 0."""
    return cfg.n_obs * N_ACTIONS if cfg.learner == "agree-all" else 0


def vector_to_body(x: np.ndarray, deg: int, size: int, push_sum: bool, counted: bool = False) -> dict:
    """Sparse wire form of an agreement vector whose tables hold ``size`` entries: only non-zero ones
    (and the count share ``c`` if ``counted``)."""
    n_part, e_part = table_blocks(x, size)
    idx = np.nonzero((n_part != 0) | (e_part != 0))[0].astype(np.int32)
    body = {"deg": deg, "r": float(x[REWARD]), "w": float(x[WEIGHT]) if push_sum else 1.0, "idx": idx,
            "n_val": n_part[idx], "e_val": e_part[idx], "size": size}
    if counted:
        body["c"] = float(x[count_index(size)])
    return body


def theta_to_body(x: np.ndarray, deg: int, push_sum: bool) -> dict:
    """Sparse wire form of a theta-mixing vector theta.flat (+ the push-sum weight last)."""
    theta = x[:-1] if push_sum else x
    idx = np.nonzero(theta)[0].astype(np.int32)
    return {"deg": deg, "r": 0.0, "w": float(x[-1]) if push_sum else 1.0, "idx": idx, "n_val": theta[idx],
            "e_val": np.zeros(len(idx)), "size": len(theta)}


def body_to_theta(body: dict, push_sum: bool) -> np.ndarray:
    """The dense theta-mixing vector of a wire body (the inverse of :func:`theta_to_body`)."""
    x = np.zeros(body["size"] + (1 if push_sum else 0))
    x[np.asarray(body["idx"], dtype=np.int64)] = body["n_val"]
    if push_sum:
        x[-1] = body["w"]
    return x


def body_to_vector(body: dict, size: int, push_sum: bool, counted: bool = False) -> np.ndarray:
    """The dense agreement vector of a wire body (the inverse of :func:`vector_to_body`); Reject a body
    without the count share when the run agrees on the module count."""
    x = np.zeros(vector_length(size, push_sum, counted))
    x[REWARD] = body["r"]
    if counted:
        if "c" not in body:
            raise Reject("schema", "agree body lacks the count share c, which this run (module count agreed) needs")
        x[count_index(size)] = body["c"]
    n_part, e_part = table_blocks(x, size)
    idx = np.asarray(body["idx"], dtype=np.int64)
    n_part[idx] = body["n_val"]
    e_part[idx] = body["e_val"]
    if push_sum:
        x[WEIGHT] = body["w"]
    return x


class AgreementInbox:
    """Neighbours' agreement vectors by (episode, sender) and round, each decoded once."""

    def __init__(self, cfg: RunConfig) -> None:
        self.size = table_size(cfg)
        self.theta_size = cfg.n_obs * N_ACTIONS
        self.push_sum = cfg.agreement == "push-sum"
        self.counted = cfg.module_count == "agreed"
        self.rounds = cfg.rounds
        self.theta_rounds = cfg.theta_rounds
        self._store: dict[tuple[int, int], dict[int, np.ndarray]] = {}

    def _same_phase(self, k: int):
        """Rounds of the same agreement as round k: the episode's K rounds, or theta mixing's."""
        mixing = k >= self.rounds
        return lambda r: (r >= self.rounds) == mixing

    def add(self, ep: int, src: int, k: int, body: dict) -> None:
        """Keep sender ``src``'s round-k value of episode ``ep``; Reject a table size or a round
        this run does not have."""
        mixing = k >= self.rounds
        want = self.theta_size if mixing else self.size
        if body["size"] != want:
            raise Reject("range", f"table size {body['size']} in round {k}, this run uses {want}")
        if k >= self.rounds + self.theta_rounds:
            raise Reject("range", f"round {k} >= {self.rounds} + {self.theta_rounds} theta rounds")
        self._store.setdefault((ep, src), {})[k] = body_to_theta(body, self.push_sum) if mixing \
            else body_to_vector(body, self.size, self.push_sum, self.counted)

    def has_round(self, ep: int, k: int, nbrs: list[int]) -> bool:
        return all(k in self._store.get((ep, j), ()) for j in nbrs)

    def round_values(self, ep: int, k: int, nbrs: list[int], own: np.ndarray) -> list[np.ndarray]:
        """Each neighbour's round-k value; for a late one its latest older value of the same
        agreement, or ``own`` if none."""
        same = self._same_phase(k)
        out = []
        for j in nbrs:
            got = self._store.get((ep, j), {})
            if k in got:
                out.append(got[k])
            else:
                older = [r for r in got if r < k and same(r)]
                out.append(got[max(older)] if older else own)
        return out

    def latest(self, ep: int, j: int, k: int = 0) -> tuple[int, np.ndarray] | None:
        """(round, vector) of the freshest value neighbour j has sent in episode ep, in the agreement
        round k belongs to."""
        same = self._same_phase(k)
        got = [r for r in self._store.get((ep, j), ()) if same(r)]
        if not got:
            return None
        r = max(got)
        return r, self._store[(ep, j)][r]

    def fresh(self, ep: int, nbrs: list[int], min_round: int) -> bool:
        """Every neighbour has sent a value of round >= min_round (bounded staleness)."""
        return all(any(r >= min_round for r in self._store.get((ep, j), ())) for j in nbrs)

    def prune(self, ep: int) -> None:
        """Forget episodes before ep - 1 (the previous one may still have late rounds in flight)."""
        for key in [key for key in self._store if key[0] < ep - 1]:
            del self._store[key]
