"""One module's learner as the actors run it: the same compiled arithmetic as the in-process kernel.

The actor shell feeds it observations and agreed values; everything here is pure (no I/O, no clock),
so the equivalence with ``engine.run_block`` can be read off line by line.
"""

from __future__ import annotations

import numpy as np

from world.actions import N_ACTIONS, bits_mask

from ..config import RunConfig
from ..streams import module_rng
from .agreement import ALGORITHMS, PAIRWISE, PUSH_SUM, mix, mixing_weights, pairwise_partner
from .agreement_vector import REWARD, WEIGHT, count_index, pack, table_blocks, vector_length
from .gaps import agreed_step, decide, exp_table, gaps_update, refresh_exp

__all__ = ["ModuleLearner", "AgreementState", "RobustPushSum", "episode_vector", "warm_up"]

_ALL_LEGAL = np.ones(N_ACTIONS, dtype=np.bool_)


class ModuleLearner:
    """theta, its exp cache, the episode counters and the module's own random stream."""

    module_id: int
    theta: np.ndarray
    n_oa: np.ndarray
    e_oa: np.ndarray

    def __init__(self, module_id: int, cfg: RunConfig, theta0: np.ndarray | None = None,
                 frozen: np.ndarray | None = None) -> None:
        self.module_id = module_id
        self.cfg = cfg
        self.theta = np.zeros((cfg.n_obs, N_ACTIONS)) if theta0 is None else np.array(theta0, dtype=np.float64)
        if self.theta.shape != (cfg.n_obs, N_ACTIONS):
            raise ValueError(f"module {module_id}: theta has shape {self.theta.shape}, need ({cfg.n_obs}, {N_ACTIONS})")
        self.expt = exp_table(self.theta)
        self._theta3 = self.theta[None]  # views: decide indexes (G, O, 9) tables
        self._expt3 = self.expt[None]
        self.frozen = np.zeros(cfg.n_obs, np.bool_) if frozen is None else np.asarray(frozen, np.bool_)
        self.n_oa = np.zeros_like(self.theta)
        self.e_oa = np.zeros_like(self.theta)
        self._rows: list[int] = []
        self._visited = np.zeros(cfg.n_obs, np.bool_)
        self._probs = np.empty(N_ACTIONS)
        self.rng = module_rng(cfg.seed, module_id)
        self.decisions = 0

    def decide(self, obs: int, mask: np.ndarray) -> int:
        """Sample an action with one uniform from this module's stream and count it (docs/DESIGN.md §3)."""
        if not 0 <= obs < self.cfg.n_obs:
            raise ValueError(f"observation {obs} out of range 0..{self.cfg.n_obs - 1}")
        used = mask if self.cfg.prescreen else _ALL_LEGAL
        a = int(decide(self._theta3, self._expt3, 0, obs, used, self.rng.random(), self._probs))
        if not self._visited[obs]:
            self._visited[obs] = True
            self._rows.append(obs)
        self.n_oa[obs, a] += 1.0
        self.e_oa[obs] += self._probs
        self.decisions += 1
        return a

    @property
    def rows(self) -> np.ndarray:
        return np.array(self._rows, dtype=np.int64)

    def set_theta(self, theta: np.ndarray) -> None:
        """Take theta as theta mixing left it, refreshing the decision cache of the rows that changed."""
        changed = np.nonzero((theta != self.theta).any(axis=1))[0]
        self.theta[:] = theta
        for o in changed:
            refresh_exp(self.theta[o], self.expt[o])

    def update(self, alpha_r: float, n_hat: np.ndarray | None = None, e_hat: np.ndarray | None = None,
               rows: np.ndarray | None = None) -> None:
        """theta += alpha R (N - E) over the visited rows, or over ``rows`` with agreed tables; then reset."""
        n_tab = self.n_oa if n_hat is None else n_hat
        e_tab = self.e_oa if e_hat is None else e_hat
        rows = self.rows if rows is None else rows
        gaps_update(self.theta, self.expt, n_tab, e_tab, rows, len(rows), alpha_r, self.frozen)
        for o in self._rows:
            self.n_oa[o] = 0.0
            self.e_oa[o] = 0.0
            self._visited[o] = False
        self._rows.clear()


def episode_vector(r: float, n_oa: np.ndarray | None, e_oa: np.ndarray | None,
                   count_share: float | None = None) -> np.ndarray:
    """What a module agrees on after an episode: its reward and, for agree-all, its counter tables on
    every row and (``module_count`` agreed) its count share (the layout of :mod:`.agreement_vector`)."""
    n_rows = 0 if n_oa is None else n_oa.shape[0]
    x = np.empty(vector_length(n_rows * N_ACTIONS, False, count_share is not None))
    if n_oa is None:
        x[REWARD] = r
    else:
        pack(x, r, n_oa, e_oa, np.arange(n_rows), n_rows)
    if count_share is not None:
        x[count_index(n_rows * N_ACTIONS)] = count_share
    return x


class AgreementState:
    """One module's agreed estimates through the synchronous rounds of one episode.

    ``values`` is what is agreed on: after an episode the :func:`episode_vector` (laid out by
    :mod:`.agreement_vector`), or theta.flat when mixing theta, with the push-sum weight appended here; columns mix independently, so
    it gives the in-process kernel's numbers entry for entry.
    """

    def __init__(self, alg: int, values: np.ndarray, with_tables: bool = False) -> None:
        self.alg = alg
        self.agrees_on_tables = with_tables
        """Agree-all: ``values`` holds the counter tables beside the reward."""
        self.x = np.concatenate([values, [1.0]]) if alg == PUSH_SUM else np.array(values, dtype=np.float64)
        self._w = np.empty(4)

    def step(self, k: int, deg: int, nbr_degs: np.ndarray, nbr_x: list[np.ndarray], pos: tuple[int, int],
             nbr_pos: np.ndarray) -> None:
        """One round from the neighbours' round-k vectors, given in ascending neighbour id."""
        partner = -1
        if self.alg == PAIRWISE:
            partner = pairwise_partner(k, pos[0], pos[1], nbr_pos[:, 0].copy(), nbr_pos[:, 1].copy())
        w_self = mixing_weights(self.alg, deg, np.asarray(nbr_degs, np.int64), partner, self._w)
        X = np.vstack([self.x, *nbr_x]) if nbr_x else self.x[None, :]
        out = np.empty_like(self.x)
        mix(X, 0, np.arange(1, len(nbr_x) + 1, dtype=np.int64), w_self, self._w, out)
        self.x = out

    def estimate(self) -> np.ndarray:
        """The agreed vector (push-sum: sums over weight)."""
        if self.alg == PUSH_SUM:
            return self.x[:WEIGHT] / self.x[WEIGHT]
        return self.x

    def agreed_update(self, learner: ModuleLearner, alpha: float, n: float, n_obs: int) -> float:
        """Apply the learner's update from the agreed estimates (agree-all's step scaled by the module
        count ``n``); returns the agreed reward."""
        est = self.estimate()
        r_hat = float(est[REWARD])
        if not self.agrees_on_tables:
            learner.update(alpha * r_hat)
            return r_hat
        n_block, e_block = table_blocks(est, n_obs * N_ACTIONS)
        n_hat = n_block.reshape(n_obs, N_ACTIONS)
        e_hat = e_block.reshape(n_obs, N_ACTIONS)
        rows = np.nonzero((n_hat != 0).any(axis=1) | (e_hat != 0).any(axis=1))[0].astype(np.int64)
        learner.update(agreed_step(alpha, r_hat, n), n_hat, e_hat, rows)
        return r_hat


class RobustPushSum(AgreementState):
    """Push-sum with running sums: the exact mean under message loss, delay and reordering.

    Each node broadcasts the running total sigma of all mass it has ever sent; a receiver adds
    sigma_j - (the last sigma_j it saw). A lost message's mass arrives with the next one, so mass is
    conserved in the network (Hadjicostis, Dominguez-Garcia and Vaidya's robust ratio consensus).
    emit():      share = (s, w) / (1 + d);  sigma += share;  (s, w) = share
    absorb(j):   (s, w) += sigma_j - rho_j;  rho_j = sigma_j   (only if newer than the last seen)
    """

    def __init__(self, values: np.ndarray, deg: int, with_tables: bool = False) -> None:
        super().__init__(PUSH_SUM, values, with_tables)
        self.deg = deg
        self.sigma = np.zeros_like(self.x)
        self._rho: dict[int, tuple[int, np.ndarray]] = {}

    def emit(self) -> np.ndarray:
        """The running sums to send this round; keeps our own share."""
        share = self.x / (1.0 + self.deg)
        self.sigma = self.sigma + share
        self.x = share
        return self.sigma

    def absorb(self, j: int, k: int, sigma_j: np.ndarray) -> None:
        """Take neighbour j's round-k running sums, unless we already have a newer one."""
        last = self._rho.get(j)
        if last is not None and k <= last[0]:
            return
        self.x = self.x + (sigma_j - (last[1] if last is not None else 0.0))
        self._rho[j] = (k, sigma_j)


def warm_up(cfg: RunConfig) -> None:
    """Compile every kernel a module calls, on throwaway data, before the first turn's deadline runs.

    Touches no learner's random stream: a cold numba cache must not change what a run computes."""
    learner = ModuleLearner(0, cfg)
    probs = np.empty(N_ACTIONS)
    for mask in (bits_mask((1 << N_ACTIONS) - 1), _ALL_LEGAL):
        decide(learner._theta3, learner._expt3, 0, 0, mask, 0.5, probs)
    learner.update(0.0)
    agree_all = cfg.learner == "agree-all"
    alg = PUSH_SUM if cfg.agreement == "exact" else ALGORITHMS[cfg.agreement]
    tables = (learner.n_oa, learner.e_oa) if agree_all else (None, None)
    state = AgreementState(alg, episode_vector(0.0, *tables), agree_all)
    state.step(0, 1, np.array([1]), [state.x.copy()], (0, 0), np.array([[1, 0]]))
    state.agreed_update(learner, 0.0, 1, cfg.n_obs)
    table_blocks(state.x, 0)  # as the wire form takes its views
