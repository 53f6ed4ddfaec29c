"""The in-process engine: the learners of docs/DESIGN.md §3 with synchronous agreement, compiled end to end.

One numba kernel runs a block of episodes; Python draws the random numbers for the block from
the run's streams (the same numbers the actors draw one by one) and handles growth stages.

numba's on-disk cache keys these kernels on this file only, yet they hold the kernels of
``world.kernels``, ``gaps`` and ``agreement`` compiled in: after editing those, touch this file (or
delete ``__pycache__``) or the old machine code keeps running.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numba import njit

from world import Shape
from world import kernels as K
from world.actions import N_ACTIONS
from world.lattice import rule_code, support_code

from ..config import IN_PROCESS_ACTIVATIONS, RunConfig
from ..learning.agreement import EXACT, PUSH_SUM, agree_sync, algorithm_code, robust_push_sum_sync
from ..learning.agreement_vector import REWARD, count_index, module_count, pack, vector_length
from ..learning.convergence import theta_agreement
from ..learning.gaps import decide, exp_table, gaps_update, refresh_exp
from ..streams import lost_messages, module_rng, world_rng
from .checkpoint import TrainState
from .updates import AGREE_ALL, AGREE_REWARD, CENTRALIZED, LOCAL, agreed_update
from .virtual_time import Clock, clock_of, learn_async

__all__ = ["TrainResult", "train", "LEARNER_CODES", "Board", "make_board", "Policy", "Rules", "Learning", "Draws",
           "BlockOut", "Graph", "Rounds"]

LEARNER_CODES = {"centralized": CENTRALIZED, "local": LOCAL, "agree-reward": AGREE_REWARD, "agree-all": AGREE_ALL}
_DRAWS_PER_BLOCK = 4_000_000  # uniforms pre-drawn per block: bounds memory at 10,000 modules
THETA_EVERY = 1000
"""Episodes between two records of how far apart the tables are (``TrainResult.theta_blocks``); blocks
end there too, which changes no number (the streams are drawn in order whatever the block size)."""


@dataclass(frozen=True)
class TrainResult:
    """What a trial learned and how it went, episode by episode."""

    config: RunConfig
    theta: np.ndarray
    """(1, O, 9) shared for centralized, else (N, O, 9) per module."""
    rewards: np.ndarray
    """Global reward (mean local displacement) per episode."""
    agree_error: np.ndarray
    """max_i |R_i - mean R| of the agreed reward per episode (0 without agreement)."""
    n_modules: np.ndarray
    """Module count per episode (changes with growth)."""
    agree_rounds: np.ndarray
    """Rounds of reward/counter agreement run per episode (fewer than K when stopped at epsilon)."""
    final_pos: np.ndarray
    """(N, 2) module positions at the end of the last episode: the lattice its agreement ran on."""
    count_share: np.ndarray | None = None
    """``module_count`` agreed: each module's count share after the last episode (1 / its N estimate)."""
    theta_blocks: np.ndarray | None = None
    """Per-module tables: every THETA_EVERY episodes and at the end of each growth stage, (episodes done,
    largest |theta_i - theta_j|, the same over the lattice neighbours of the last episode, largest
    relative distance from the mean table) (``learning.convergence.theta_agreement``); None for one
    shared table."""


class Board(NamedTuple):
    """The lattice in the engine's layout: a grid big enough for every position one episode reaches."""

    grid: np.ndarray
    ox: int
    oy: int
    pos: np.ndarray
    """(N, 2) cells now."""
    init: np.ndarray
    """(N, 2) cells at the start of every episode."""
    search: K.Search
    euler: np.ndarray
    """(1,): the Euler sum, kept current by every move."""


class Policy(NamedTuple):
    """The learners' tables: theta (G, O, 9), its exp cache, the rows GAPS must not change (O,), and
    the rows some module has changed (O,): theta mixing runs over those, the others are equal everywhere;
    and what else a module carries from episode to episode: its count share (N,) (``module_count``
    agreed; zeros otherwise)."""

    theta: np.ndarray
    expt: np.ndarray
    frozen: np.ndarray
    dirty: np.ndarray
    count: np.ndarray


class Rules(NamedTuple):
    """How decisions are screened and moves restricted (codes of ``world.lattice``), and the turn model."""

    prescreen: bool
    support: int
    rule: int
    snapshot: bool
    """Every module of a timestep decides on its start-of-step lattice, then the moves apply in the
    drawn order, each re-checked on the lattice as it is by then (``protocol.activation.Snapshot``)."""


class Learning(NamedTuple):
    """Who learns from what: the learner code, the agreement algorithm, its rounds K (a module stops
    early once a round moves its reward estimate by less than eps > 0), and the theta rounds M."""

    learner: int
    alg: int
    rounds: int
    eps: float
    theta_rounds: int
    clock: Clock
    """How async agreement runs in virtual time (``clock.asynchronous`` false: synchronous rounds)."""
    counted: bool = False
    """agree-all: N of its step is each module's agreed estimate, not the live count (``module_count``)."""


class Draws(NamedTuple):
    """A block's numbers: the learning rate per episode (B,) and the uniforms (B, T, N) of the world's
    turn order and of the modules' decisions; ``first`` is the block's first episode number. ``lost``
    (B, K + M, N) marks the agreement messages lost under ``agree_loss``; (B, 0, N) without loss."""

    alphas: np.ndarray
    world: np.ndarray
    modules: np.ndarray
    first: int
    lost: np.ndarray


class BlockOut(NamedTuple):
    """Per episode of a block: the global reward, the reward agreement error max_i |R_i - mean R|, and
    the agreement rounds run."""

    rewards: np.ndarray
    agree_error: np.ndarray
    agree_rounds: np.ndarray


class Graph(NamedTuple):
    """Who neighbours whom in this episode's final lattice (CSR rows ``indptr``, ``indices``) and where
    the modules are (``pos`` (N, 2): pairwise agreement picks partners by position)."""

    indptr: np.ndarray
    indices: np.ndarray
    pos: np.ndarray


class Rounds(NamedTuple):
    """One agreement's schedule: the algorithm code, K rounds, the number of the first (pairwise
    partners rotate with it), the epsilon stop (0: none), and the lost messages (K rows, or 0 without
    loss: then push-sum runs as robust push-sum)."""

    alg: int
    rounds: int
    first_round: int
    eps: float
    lost: np.ndarray


class Counters(NamedTuple):
    """One episode's GAPS counters per learner g: N (G, O, 9), E (G, O, 9), and the rows visited."""

    n_oa: np.ndarray
    e_oa: np.ndarray
    visited: np.ndarray
    """(G, O): row o was visited."""
    rows: np.ndarray
    """(G, O): the visited rows in visiting order, ``n_rows[g]`` of them."""
    n_rows: np.ndarray


class Scratch(NamedTuple):
    """Per-decision buffers: the legal mask, the action probabilities, the turn order's sort, and a
    snapshot timestep's actions (N,)."""

    mask: np.ndarray
    probs: np.ndarray
    order: np.ndarray
    order_tmp: np.ndarray
    actions: np.ndarray


def make_board(shape: Shape, steps: int) -> Board:
    """Modules move at most one cell per timestep, so a margin of T + 2 never overflows."""
    cells = np.array(shape.cells, dtype=np.int64)
    terrain = np.array(shape.terrain, dtype=np.int64).reshape(-1, 2)
    pts = np.vstack([cells, terrain])
    m = steps + 2
    xmin, xmax, ymax = pts[:, 0].min(), pts[:, 0].max(), pts[:, 1].max()
    ox, oy = int(m - xmin), 1
    grid = np.zeros((int(xmax - xmin) + 2 * m + 1, int(ymax) + m + 2), dtype=np.int32)
    grid[:, 0] = -1
    for x, y in terrain:
        grid[x + ox, y + oy] = -1
    for i, (x, y) in enumerate(cells):
        grid[x + ox, y + oy] = i + 1
    return Board(grid, ox, oy, cells.copy(), cells.copy(), K.new_search(len(cells)), K.new_euler(grid, ox, oy, cells))


@njit(cache=True)
def _stable_argsort(u, order, tmp):
    """numpy's stable argsort into reused buffers (ties keep index order): insertion sort on runs of
    16, then bottom-up merges. Both engines then order turns identically."""
    n = u.shape[0]
    for i in range(n):
        order[i] = i
    for lo in range(0, n, 16):
        hi = min(lo + 16, n)
        for i in range(lo + 1, hi):
            v = order[i]
            k = i
            while k > lo and u[order[k - 1]] > u[v]:
                order[k] = order[k - 1]
                k -= 1
            order[k] = v
    width = 16
    while width < n:
        for lo in range(0, n, 2 * width):
            mid = min(lo + width, n)
            hi = min(lo + 2 * width, n)
            a, b, k = lo, mid, lo
            while a < mid and b < hi:
                if u[order[b]] < u[order[a]]:
                    tmp[k] = order[b]
                    b += 1
                else:
                    tmp[k] = order[a]
                    a += 1
                k += 1
            while a < mid:
                tmp[k] = order[a]
                a += 1
                k += 1
            while b < hi:
                tmp[k] = order[b]
                b += 1
                k += 1
        for i in range(n):
            order[i] = tmp[i]
        width *= 2


@njit(cache=True)
def _csr_from_grid(grid, ox, oy, pos):
    n = pos.shape[0]
    indptr = np.zeros(n + 1, dtype=np.int64)
    indices = np.empty(4 * n, dtype=np.int64)
    c = 0
    for i in range(n):
        start = c
        for dx, dy in ((0, 1), (1, 0), (0, -1), (-1, 0)):
            v = grid[pos[i, 0] + dx + ox, pos[i, 1] + dy + oy]
            if v > 0:
                j = v - 1
                k = c
                while k > start and indices[k - 1] > j:  # insertion keeps neighbours ascending
                    indices[k] = indices[k - 1]
                    k -= 1
                indices[k] = j
                c += 1
        indptr[i + 1] = c
    return indptr, indices[:c]


@njit(cache=True)
def _with_weight(X):
    """X with push-sum's weight column (1) appended: what push-sum agrees on."""
    n, m = X.shape
    Xw = np.empty((n, m + 1))
    for i in range(n):
        for k in range(m):
            Xw[i, k] = X[i, k]
        Xw[i, m] = 1.0
    return Xw


@njit(cache=True)
def _mixed_rows(policy):
    """The rows theta mixing runs over, ascending: those some module has changed and GAPS may change."""
    rows = np.empty(policy.dirty.shape[0], dtype=np.int64)
    nr = 0
    for o in range(policy.dirty.shape[0]):
        if policy.dirty[o] and not policy.frozen[o]:
            rows[nr] = o
            nr += 1
    return rows, nr


@njit(cache=True)
def _agree(X, graph, sched, used):
    """Agree on the rows of X over ``graph`` as ``sched`` (a :class:`Rounds`) says; ``used[0]`` gets the
    rounds run. Push-sum carries a weight as an extra last column and estimates s / w; with lost
    messages it runs as robust push-sum."""
    indptr, indices, pos = graph
    alg, rounds, first_round, eps, lost = sched
    n, m = X.shape
    if alg != PUSH_SUM:
        return agree_sync(X, indptr, indices, pos, alg, rounds, np.empty((n, m)), np.empty(4), first_round, eps, used)
    Xw = _with_weight(X)
    if lost.shape[0] > 0:
        robust_push_sum_sync(Xw, indptr, indices, lost)
        used[0] = lost.shape[0]
        out = Xw
    else:
        out = agree_sync(Xw, indptr, indices, pos, alg, rounds, np.empty((n, m + 1)), np.empty(4), first_round, eps,
                         used)
    est = np.empty((n, m))
    for i in range(n):
        for k in range(m):
            est[i, k] = out[i, k] / out[i, m]
    return est


@njit(cache=True)
def mix_theta(policy, graph, sched) -> None:
    """theta mixing (docs/DESIGN.md §3): ``sched.rounds`` agreement rounds on the modules' theta tables,
    over the rows some module has changed (``policy.dirty``; the others are still equal everywhere),
    frozen rows left alone; ``sched`` as for :func:`_agree` (no epsilon stop)."""
    theta, expt = policy.theta, policy.expt
    rounds = sched.rounds
    n, n_obs, n_act = theta.shape
    rows, nr = _mixed_rows(policy)
    if nr == 0 or rounds == 0:
        return
    X = np.empty((n, nr * n_act))
    for i in range(n):
        for u in range(nr):
            for a in range(n_act):
                X[i, u * n_act + a] = theta[i, rows[u], a]
    est = _agree(X, graph, sched, np.zeros(1, dtype=np.int64))
    for i in range(n):
        for u in range(nr):
            o = rows[u]
            for a in range(n_act):
                theta[i, o, a] = est[i, u * n_act + a]
            refresh_exp(theta[i, o], expt[i, o])


@njit(cache=True)
def _max_error(est, mean_r) -> float:
    err = 0.0
    for i in range(est.shape[0]):
        err = max(err, abs(est[i, 0] - mean_r))
    return err


@njit(cache=True)
def _play(board, policy, rules, u_world, u_mod, counters, scratch):
    """One episode from the initial shape: T timesteps, every module one turn each, in the drawn order.
    Each decision adds to N_oa (action taken) and E_oa (the probabilities used). Sequential turns move
    a module right after its decision; snapshot turns decide all on the start-of-step lattice first."""
    grid, ox, oy, pos, init, euler = board.grid, board.ox, board.oy, board.pos, board.init, board.euler
    theta, expt = policy.theta, policy.expt
    n_oa, e_oa, visited, rows, n_rows = counters
    mask, probs, order, order_tmp, actions = scratch
    support, rule = rules.support, rules.rule
    n = pos.shape[0]
    groups = theta.shape[0]
    for i in range(n):
        grid[pos[i, 0] + ox, pos[i, 1] + oy] = 0
    for i in range(n):
        pos[i, 0] = init[i, 0]
        pos[i, 1] = init[i, 1]
        grid[pos[i, 0] + ox, pos[i, 1] + oy] = i + 1
    euler[0] = K.euler_sum(grid, ox, oy, pos)
    for t in range(u_world.shape[0]):
        _stable_argsort(u_world[t], order, order_tmp)
        for i in order:
            g = 0 if groups == 1 else i
            o = K.observation(grid, ox, oy, pos[i, 0], pos[i, 1], support)
            bits, search = K.local_legality(grid, ox, oy, pos, i, support, rule, euler)
            if rules.prescreen:
                if search and K.splits_robot(grid, ox, oy, pos, i, board.search):
                    bits = 1
                search = False
                for k in range(N_ACTIONS):
                    mask[k] = (bits >> k) & 1 == 1
            a = decide(theta, expt, g, o, mask, u_mod[t, i], probs)
            if not visited[g, o]:
                visited[g, o] = True
                rows[g, n_rows[g]] = o
                n_rows[g] += 1
            n_oa[g, o, a] += 1.0
            for k in range(N_ACTIONS):
                e_oa[g, o, k] += probs[k]
            if rules.snapshot:
                actions[i] = a
            elif (bits >> a) & 1 and a != 0 and not (
                    search and K.splits_robot(grid, ox, oy, pos, i, board.search)):
                K.move(grid, ox, oy, pos, i, a, euler)
        if rules.snapshot:
            for i in order:  # each move re-checked on the lattice the moves before it left
                K.step(grid, ox, oy, pos, i, actions[i], support, rule, board.search, euler)


@njit(cache=True)
def _agreement_vectors(learner, policy, counters, r, counted):
    """Each module's agreement vector (its reward; agree-all: and its counter tables, packed on the
    union of rows visited this episode, returned with it, and its count share if the modules agree on
    the count), marking the rows the updates will change."""
    dirty = policy.dirty
    n_oa, e_oa, rows, n_rows = counters.n_oa, counters.e_oa, counters.rows, counters.n_rows
    n, n_obs = r.shape[0], dirty.shape[0]
    urows = np.empty(n_obs, dtype=np.int64)
    nu = 0
    if learner == AGREE_REWARD:
        X = np.empty((n, 1))
        for i in range(n):
            X[i, REWARD] = r[i]
            for k in range(n_rows[i]):
                dirty[rows[i, k]] = True
        return X, urows, nu
    union = np.zeros(n_obs, dtype=np.bool_)
    for i in range(n):
        for k in range(n_rows[i]):
            union[rows[i, k]] = True
    for o in range(n_obs):
        if union[o]:
            urows[nu] = o
            nu += 1
            dirty[o] = True
    X = np.empty((n, vector_length(nu * N_ACTIONS, False, counted)))
    for i in range(n):
        pack(X[i], r[i], n_oa[i], e_oa[i], urows, nu)
        if counted:
            X[i, count_index(nu * N_ACTIONS)] = policy.count[i]
    return X, urows, nu


@njit(cache=True)
def _learn_async(learning, policy, X, urows, nu, alpha, graph, hat, episode, counters):
    """Agreement, updates and theta mixing of one episode in virtual time (``engine.virtual_time``);
    returns each module's agreed reward (N, 1) and the most reward rounds a module ran."""
    x0 = _with_weight(X) if learning.alg == PUSH_SUM else X
    rows, n_mix = _mixed_rows(policy)
    rounds_run = np.zeros(X.shape[0], dtype=np.int64)
    agreed = learn_async(x0, policy, counters, learning, alpha, urows, nu, hat, rows, n_mix, graph, episode,
                         rounds_run)
    return agreed.reshape((X.shape[0], 1)), rounds_run.max()


@njit(cache=True)
def _learn(learning, policy, counters, r, alpha, board, hat, episode, lost) -> tuple[float, int]:
    """The end-of-episode GAPS update of each learner (docs/DESIGN.md §3), then theta mixing if the run
    mixes; returns the reward agreement error and the agreement rounds run. ``hat`` is two (O, 9)
    buffers for the agreed counter tables; ``lost`` this episode's lost messages, K rounds then M."""
    theta, expt, frozen = policy.theta, policy.expt, policy.frozen
    n_oa, e_oa, visited, rows, n_rows = counters
    n = r.shape[0]
    mean_r = 0.0
    for i in range(n):
        mean_r += r[i]
    mean_r /= n
    if learning.learner == CENTRALIZED:
        gaps_update(theta[0], expt[0], n_oa[0], e_oa[0], rows[0], n_rows[0], alpha * mean_r, frozen)
        return 0.0, 0
    if learning.learner == LOCAL:
        for i in range(n):
            gaps_update(theta[i], expt[i], n_oa[i], e_oa[i], rows[i], n_rows[i], alpha * r[i], frozen)
        return 0.0, 0
    indptr, indices = _csr_from_grid(board.grid, board.ox, board.oy, board.pos)
    graph = Graph(indptr, indices, board.pos)
    X, urows, nu = _agreement_vectors(learning.learner, policy, counters, r, learning.counted)
    if learning.clock.asynchronous:
        agreed, rounds_run = _learn_async(learning, policy, X, urows, nu, alpha, graph, hat, episode, counters)
        return _max_error(agreed, mean_r), rounds_run
    used = np.zeros(1, dtype=np.int64)
    k = min(lost.shape[0], learning.rounds)
    est = _agree(X, graph, Rounds(learning.alg, learning.rounds, 0, learning.eps, lost[:k]), used)
    c = count_index(nu * N_ACTIONS)
    for i in range(n):
        n_i = float(n)
        if learning.counted:
            n_i = module_count(policy.count[i], est[i, c])
            policy.count[i] = est[i, c]
        agreed_update(learning.learner, policy, counters, i, est[i], alpha, n_i, urows, nu, hat)
    m = learning.theta_rounds
    mix_theta(policy, graph, Rounds(learning.alg, m, episode * m, 0.0, lost[k:]))
    return _max_error(est, mean_r), used[0]


@njit(cache=True)
def _clear(counters) -> None:
    """Zero the counters on the rows visited this episode only."""
    n_oa, e_oa, visited, rows, n_rows = counters
    for g in range(n_rows.shape[0]):
        for k in range(n_rows[g]):
            o = rows[g, k]
            visited[g, o] = False
            n_oa[g, o, :] = 0.0
            e_oa[g, o, :] = 0.0
        n_rows[g] = 0


@njit(cache=True)
def run_block(board, policy, rules, learning, draws, out):
    """Run len(draws.alphas) episodes, learning after each; results go to ``out`` (BlockOut of B)."""
    n = board.pos.shape[0]
    theta = policy.theta
    groups, n_obs = theta.shape[0], theta.shape[1]
    counters = Counters(np.zeros_like(theta), np.zeros_like(theta), np.zeros((groups, n_obs), dtype=np.bool_),
                        np.empty((groups, n_obs), dtype=np.int64), np.zeros(groups, dtype=np.int64))
    scratch = Scratch(np.ones(N_ACTIONS, dtype=np.bool_), np.empty(N_ACTIONS), np.empty(n, dtype=np.int64),
                      np.empty(n, dtype=np.int64), np.zeros(n, dtype=np.int64))
    hat = (np.zeros((n_obs, N_ACTIONS)), np.zeros((n_obs, N_ACTIONS)))
    r = np.empty(n)
    for b in range(draws.alphas.shape[0]):
        _play(board, policy, rules, draws.world[b], draws.modules[b], counters, scratch)
        total = 0.0
        for i in range(n):
            r[i] = board.pos[i, 0] - board.init[i, 0]
            total += r[i]
        out.rewards[b] = total / n
        out.agree_error[b], out.agree_rounds[b] = _learn(learning, policy, counters, r, draws.alphas[b], board, hat,
                                                         draws.first + b, draws.lost[b])
        _clear(counters)


def check_in_process(cfg: RunConfig) -> None:
    """ValueError unless this engine can run ``cfg`` (turns without a wall clock)."""
    if cfg.activation not in IN_PROCESS_ACTIVATIONS:
        raise ValueError(f"the in-process engine plays {' and '.join(IN_PROCESS_ACTIVATIONS)} turns; "
                         f"{cfg.activation} activation runs on wall-clock ticks: use srmr run")


def initial_theta(cfg: RunConfig, n: int, theta0: np.ndarray | None) -> np.ndarray:
    """Zeros, or a given policy: one shared table (2-D, or 1 group) for every learner, or one table per
    learner (1 for centralized, else one per module); any other shape is refused, naming both."""
    groups = 1 if cfg.learner == "centralized" else n
    theta = np.zeros((groups, cfg.n_obs, N_ACTIONS))
    if theta0 is not None:
        theta0 = np.asarray(theta0, dtype=np.float64)
        tables = theta0.reshape(-1, *theta0.shape[-2:]) if theta0.ndim in (2, 3) else theta0
        if tables.ndim != 3 or tables.shape[1:] != theta.shape[1:] or len(tables) not in (1, groups):
            raise ValueError(f"initial policy of shape {theta0.shape} does not fit this run's {theta.shape} "
                             f"({cfg.learner} on {n} modules, {cfg.n_obs} observations): give 1 shared table "
                             f"or {groups}")
        theta[:] = tables
    return theta


def grow_theta(theta: np.ndarray, n: int) -> np.ndarray:
    """Newcomers (ids past the current count) start from the mean of the current policies."""
    if theta.shape[0] in (1, n):
        return theta
    extra = np.repeat(theta.mean(axis=0, keepdims=True), n - theta.shape[0], axis=0)
    return np.concatenate([theta, extra])


def train(
    cfg: RunConfig,
    *,
    theta0: np.ndarray | None = None,
    frozen: np.ndarray | None = None,
    progress: Callable[[int], None] | None = None,
    resume: TrainState | None = None,
    on_checkpoint: Callable[[TrainState], None] | None = None,
    checkpoint_every: int = 0,
) -> TrainResult:
    """Learn for cfg.episodes episodes; ``frozen`` marks observation rows GAPS must not change.

    ``on_checkpoint`` receives the trial's state every ``checkpoint_every`` episodes; ``resume``
    continues from such a state, drawing what the uninterrupted trial would have drawn.
    """
    check_in_process(cfg)
    alg = algorithm_code(cfg.agreement)
    learner = LEARNER_CODES[cfg.learner]
    frozen = np.zeros(cfg.n_obs, np.bool_) if frozen is None else np.asarray(frozen, np.bool_)
    if frozen.shape != (cfg.n_obs,):
        raise ValueError(f"frozen rows mask has shape {frozen.shape}; need ({cfg.n_obs},)")
    stages = cfg.stages
    rules = Rules(cfg.prescreen, support_code(cfg.support), rule_code(cfg.support_rule), cfg.activation == "snapshot")
    learning = Learning(learner, alg, cfg.rounds, cfg.agree_eps, cfg.theta_rounds, clock_of(cfg),
                        cfg.module_count == "agreed")
    wrng = world_rng(cfg.seed)
    mrngs: list[np.random.Generator] = []
    theta = initial_theta(cfg, stages[0][0].n, theta0)
    rewards = np.empty(cfg.episodes)
    errors = np.empty(cfg.episodes)
    counts = np.empty(cfg.episodes, dtype=np.int64)
    rounds_run = np.zeros(cfg.episodes, dtype=np.int64)
    dirty = np.zeros(cfg.n_obs, np.bool_)  # rows some module has changed: theta mixing runs over these
    count = np.zeros(stages[0][0].n)
    count[0] = 1.0  # module 0 starts with the whole count share
    blocks: list[tuple[float, ...]] = []
    done = 0
    if resume is not None:
        done = resume.done
        theta = resume.theta.copy()
        wrng.bit_generator.state = resume.world_rng
        mrngs = [module_rng(cfg.seed, i) for i in range(len(resume.module_rngs))]
        for rng, st in zip(mrngs, resume.module_rngs):
            rng.bit_generator.state = st
        rewards[:done], errors[:done], counts[:done] = resume.rewards, resume.agree_error, resume.n_modules
        if resume.dirty is not None:
            dirty[:] = resume.dirty
        if resume.agree_rounds is not None:
            rounds_run[:done] = resume.agree_rounds
        if resume.count is not None:
            count = resume.count.copy()
        if resume.theta_blocks is not None:
            blocks = [tuple(row) for row in resume.theta_blocks]
    stage_end = 0
    for shape, episodes in stages:
        n = shape.n
        stage_end += episodes
        if done >= stage_end:
            continue  # a stage a resumed trial has finished
        mrngs.extend(module_rng(cfg.seed, i) for i in range(len(mrngs), n))
        count = np.concatenate([count, np.zeros(n - len(count))])  # newcomers hold no share yet
        if learner != CENTRALIZED and theta.shape[0] != n:
            theta = grow_theta(theta, n)
            dirty |= (theta != theta[:1]).any(axis=(0, 2))  # newcomers start from the mean: rows may differ
        expt = exp_table(theta)
        board = make_board(shape, cfg.steps)
        per_block = max(1, min(episodes, 2000, _DRAWS_PER_BLOCK // (2 * n * cfg.steps)))
        if checkpoint_every:
            per_block = min(per_block, checkpoint_every)
        while done < stage_end:
            b = min(per_block, stage_end - done)
            if checkpoint_every:  # blocks end on checkpoint episodes
                b = min(b, checkpoint_every - done % checkpoint_every)
            b = min(b, THETA_EVERY - done % THETA_EVERY)
            u_world = wrng.random((b, cfg.steps, n))
            u_mod = np.stack([mrngs[i].random((b, cfg.steps)) for i in range(n)], axis=-1)
            alphas = np.array([cfg.alpha_at(e) for e in range(done, done + b)])
            lost = np.stack([lost_messages(cfg, e, n) for e in range(done, done + b)])
            run_block(board, Policy(theta, expt, frozen, dirty, count), rules, learning,
                      Draws(alphas, u_world, u_mod, done, lost),
                      BlockOut(rewards[done:done + b], errors[done:done + b], rounds_run[done:done + b]))
            counts[done:done + b] = n
            done += b
            if learner != CENTRALIZED and (done % THETA_EVERY == 0 or done == stage_end):
                blocks.append((done, *theta_agreement(theta, board.pos)))
            if progress is not None:
                progress(b)
            if on_checkpoint is not None and checkpoint_every and done % checkpoint_every == 0 \
                    and done < cfg.episodes:
                on_checkpoint(TrainState(cfg, done, theta, wrng.bit_generator.state,
                                         [r.bit_generator.state for r in mrngs], rewards, errors, counts,
                                         dirty=dirty, agree_rounds=rounds_run,
                                         count=count if learning.counted else None,
                                         theta_blocks=_blocks_array(blocks, learner)))
    return TrainResult(cfg, theta, rewards, errors, counts, rounds_run, board.pos.copy(),
                       count.copy() if learning.counted else None, _blocks_array(blocks, learner))


def _blocks_array(blocks: list[tuple[float, ...]], learner: int) -> np.ndarray | None:
    return None if learner == CENTRALIZED else np.array(blocks, dtype=np.float64).reshape(-1, 4)


__all__ += ["run_block", "mix_theta", "initial_theta", "grow_theta", "EXACT", "check_in_process", "THETA_EVERY"]
