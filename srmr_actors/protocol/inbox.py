"""Agreement values on the wire and in a module process's inbox (docs/DESIGN.md §4, §5).

A module's agreement vector is [r, n_oa.flat, e_oa.flat] (+ the push-sum weight last); on the wire
only the non-zero table entries travel. The inbox keeps what neighbours sent, by episode, sender
and round, and answers the questions a round asks of it: are all round-k values in, which value
stands in for a late one, what is the freshest value a neighbour has sent.
"""

from __future__ import annotations

import numpy as np

from world.actions import N_ACTIONS

from ..config import RunConfig
from ..transport.codec import Reject

__all__ = ["AgreementInbox", "body_to_vector", "table_size", "vector_to_body"]


def table_size(cfg: RunConfig) -> int:
    """Entries of one counter table on the wire: n_obs x 9 when the tables are agreed on, else 0."""
    return cfg.n_obs * N_ACTIONS if cfg.learner == "agree-all" else 0


def vector_to_body(x: np.ndarray, deg: int, size: int, push_sum: bool) -> dict:
    """Sparse wire form of an agreement vector: only non-zero table entries."""
    n_part = x[1:1 + size]
    e_part = x[1 + size:1 + 2 * size]
    idx = np.nonzero((n_part != 0) | (e_part != 0))[0].astype(np.int32)
    return {"deg": deg, "r": float(x[0]), "w": float(x[-1]) if push_sum else 1.0, "idx": idx,
            "n_val": n_part[idx], "e_val": e_part[idx], "size": size}


def body_to_vector(body: dict, size: int, push_sum: bool) -> np.ndarray:
    """The dense agreement vector of a wire body (the inverse of :func:`vector_to_body`)."""
    x = np.zeros(1 + 2 * size + (1 if push_sum else 0))
    x[0] = body["r"]
    idx = np.asarray(body["idx"], dtype=np.int64)
    x[1 + idx] = body["n_val"]
    x[1 + size + idx] = body["e_val"]
    if push_sum:
        x[-1] = body["w"]
    return x


class AgreementInbox:
    """Neighbours' agreement vectors by (episode, sender) and round, each decoded once."""

    def __init__(self, cfg: RunConfig) -> None:
        self.size = table_size(cfg)
        self.push_sum = cfg.agreement == "push-sum"
        self.rounds = cfg.rounds
        self._store: dict[tuple[int, int], dict[int, np.ndarray]] = {}

    def add(self, ep: int, src: int, k: int, body: dict) -> None:
        """Keep sender ``src``'s round-k value of episode ``ep``; Reject a table size or a round
        this run does not have."""
        if body["size"] != self.size:
            raise Reject("range", f"table size {body['size']}, this run uses {self.size}")
        if k >= self.rounds:
            raise Reject("range", f"round {k} >= {self.rounds}")
        self._store.setdefault((ep, src), {})[k] = body_to_vector(body, self.size, self.push_sum)

    def has_round(self, ep: int, k: int, nbrs: list[int]) -> bool:
        return all(k in self._store.get((ep, j), ()) for j in nbrs)

    def round_values(self, ep: int, k: int, nbrs: list[int], own: np.ndarray) -> list[np.ndarray]:
        """Each neighbour's round-k value; for a late one the latest older value, or ``own`` if none."""
        out = []
        for j in nbrs:
            got = self._store.get((ep, j), {})
            if k in got:
                out.append(got[k])
            else:
                older = [r for r in got if r < k]
                out.append(got[max(older)] if older else own)
        return out

    def latest(self, ep: int, j: int) -> tuple[int, np.ndarray] | None:
        """(round, vector) of the freshest value neighbour j has sent in episode ep."""
        got = self._store.get((ep, j))
        if not got:
            return None
        k = max(got)
        return k, got[k]

    def fresh(self, ep: int, nbrs: list[int], min_round: int) -> bool:
        """Every neighbour has sent a value of round >= min_round (bounded staleness)."""
        return all((got := self.latest(ep, j)) is not None and got[0] >= min_round for j in nbrs)

    def prune(self, ep: int) -> None:
        """Forget episodes before ep - 1 (the previous one may still have late rounds in flight)."""
        for key in [key for key in self._store if key[0] < ep - 1]:
            del self._store[key]
