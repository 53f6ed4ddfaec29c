"""Asynchronous agreement in virtual time: the actors' async mode (docs/DESIGN.md §4), compiled.

After an episode every agreeing module runs its rounds on its own clock. A round: send the current
value to every neighbour (each link loses the message or delays it, by draws of its own), then wait
until every neighbour has sent a value of round >= k - staleness (or a deadline passes), then mix
with the freshest value received from each, then spend the round's compute time. Push-sum runs on
running sums (robust push-sum), so lost or late mass arrives with a later message. After its K
rounds (or an epsilon stop, or the time budget) a module updates, then runs its M theta rounds on
the same links. Events happen in the order of their virtual time, ties in the order they were
scheduled: the protocol's virtual-time driver (``protocol.virtual_time``) keeps the same order with
the same draws, and the two give the same theta bit for bit.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from ..config import ROUND_DEADLINE_S, RunConfig, parse_delay
from ..learning.agreement import PAIRWISE, PUSH_SUM, mixing_weights, pairwise_partner
from ..learning.agreement_vector import REWARD
from ..learning.gaps import refresh_exp
from .updates import agreed_update
from ..streams import LINK_DELAY, LINK_LOSS, ROUND_TIME, counter_uniform, sample_delay

__all__ = ["Clock", "clock_of", "learn_async"]


class Clock(NamedTuple):
    """How virtual time passes in async agreement: the run seed of the counter-based draws, the
    staleness bound, per-link loss and delay (a distribution's kind, a, b and quantile table), each
    round's compute time (likewise), the wait after which a module mixes what it has, and the time budget (0: none)."""

    asynchronous: bool
    seed: int
    staleness: int
    loss: float
    delay_kind: int
    delay_a: float
    delay_b: float
    delay_table: np.ndarray
    work_kind: int
    work_a: float
    work_b: float
    work_table: np.ndarray
    deadline: float
    budget: float


def clock_of(cfg: RunConfig) -> Clock:
    """The Clock of a RunConfig; a module waits at most the actors' round deadline for fresh values."""
    d, w = parse_delay(cfg.agree_delay), parse_delay(cfg.round_time)
    return Clock(cfg.mode == "async", int(cfg.seed), int(cfg.staleness), float(cfg.agree_loss), *d.code, d.table,
                 *w.code, w.table, ROUND_DEADLINE_S, float(cfg.agree_time))


_READY, _ARRIVAL = 0, 1
_SENDING, _WAITING, _DONE = 0, 1, 2
_MAX_DEG = 4


class _Events(NamedTuple):
    """A binary heap of events by (virtual time, order scheduled); ``meta`` holds [size, next order]."""

    time: np.ndarray
    order: np.ndarray
    what: np.ndarray
    """(capacity, 4): kind, module, sender slot or token, wire round."""
    meta: np.ndarray


@njit(cache=True)
def _new_events(capacity):
    return _Events(np.empty(capacity), np.empty(capacity, np.int64), np.empty((capacity, 4), np.int64),
                   np.zeros(2, np.int64))


@njit(cache=True)
def _before(ev, a, b) -> bool:
    return ev.time[a] < ev.time[b] or (ev.time[a] == ev.time[b] and ev.order[a] < ev.order[b])


@njit(cache=True)
def _swap(ev, a, b) -> None:
    ev.time[a], ev.time[b] = ev.time[b], ev.time[a]
    ev.order[a], ev.order[b] = ev.order[b], ev.order[a]
    for c in range(4):
        ev.what[a, c], ev.what[b, c] = ev.what[b, c], ev.what[a, c]


@njit(cache=True)
def _push(ev, t, kind, module, slot, wire) -> None:
    k = ev.meta[0]
    ev.time[k], ev.order[k] = t, ev.meta[1]
    ev.what[k, 0], ev.what[k, 1], ev.what[k, 2], ev.what[k, 3] = kind, module, slot, wire
    ev.meta[0] += 1
    ev.meta[1] += 1
    while k > 0 and _before(ev, k, (k - 1) // 2):
        _swap(ev, k, (k - 1) // 2)
        k = (k - 1) // 2


@njit(cache=True)
def _pop(ev):
    """Move the earliest event to the end of the heap's storage and return its index there."""
    last = ev.meta[0] - 1
    _swap(ev, 0, last)
    ev.meta[0] = last
    k = 0
    while True:
        c = 2 * k + 1
        if c >= last:
            break
        if c + 1 < last and _before(ev, c + 1, c):
            c += 1
        if not _before(ev, c, k):
            break
        _swap(ev, k, c)
        k = c
    return last


class _Phase(NamedTuple):
    """One agreement (the K reward rounds, or the M theta rounds) of every module: current values x,
    every value sent by round, push-sum's running sums and the last sums absorbed from each slot."""

    x: np.ndarray
    sent: np.ndarray
    sigma: np.ndarray
    rho: np.ndarray
    """(N, 4): round of the running sums last absorbed from each neighbour slot, or -1."""
    best: np.ndarray
    """(N, 4): the freshest round received from each neighbour slot in this agreement, or -1."""


@njit(cache=True)
def _new_phase(n, rounds, m):
    return _Phase(np.empty((n, m)), np.empty((n, max(rounds, 1), m)), np.zeros((n, m)),
                  np.full((n, _MAX_DEG), -1, np.int64), np.full((n, _MAX_DEG), -1, np.int64))


@njit(cache=True)
def _estimate0(x, push_sum) -> float:
    m = x.shape[0] - 1
    return x[REWARD] / x[m] if push_sum else x[REWARD]


@njit(cache=True)
def _slot(indptr, indices, j, i) -> int:
    for s in range(indptr[j + 1] - indptr[j]):
        if indices[indptr[j] + s] == i:
            return s
    return -1


@njit(cache=True)
def _fresh(heard, i, deg, need) -> bool:
    """Every neighbour of module i has sent some round >= need (bounded staleness)."""
    for s in range(deg):
        if heard[i, s] < need:
            return False
    return True


@njit(cache=True)
def _send(ph, i, r, wire, t, indptr, indices, push_sum, clock, episode, ev) -> None:
    """Module i's round-r message (its value, or push-sum's running sums) on every link that keeps it."""
    deg = indptr[i + 1] - indptr[i]
    x = ph.x[i]
    out = ph.sent[i, r]
    if push_sum:
        for c in range(x.shape[0]):
            share = x[c] / (1.0 + deg)
            ph.sigma[i, c] = ph.sigma[i, c] + share
            x[c] = share
            out[c] = ph.sigma[i, c]
    else:
        out[:] = x
    for s in range(deg):
        j = indices[indptr[i] + s]
        lost = counter_uniform(clock.seed, LINK_LOSS, episode, i, j, wire) < clock.loss
        if not lost:
            u = counter_uniform(clock.seed, LINK_DELAY, episode, i, j, wire)
            d = sample_delay(clock.delay_kind, clock.delay_a, clock.delay_b, clock.delay_table, u)
            _push(ev, t + d, _ARRIVAL, j, _slot(indptr, indices, j, i), wire)


@njit(cache=True)
def _mix_latest(ph, i, pairing_round, alg, indptr, indices, pos, push_sum, wbuf, nbr_buf, out) -> None:
    """Module i's round from the freshest value of each neighbour (its own where it has none);
    ``nbr_buf`` (3, 4) holds the neighbours' degrees and positions."""
    deg = indptr[i + 1] - indptr[i]
    x = ph.x[i]
    if push_sum:
        for s in range(deg):
            k = ph.best[i, s]
            if k >= 0 and k > ph.rho[i, s]:
                sig = ph.sent[indices[indptr[i] + s], k]
                if ph.rho[i, s] >= 0:
                    old = ph.sent[indices[indptr[i] + s], ph.rho[i, s]]
                    for c in range(x.shape[0]):
                        x[c] = x[c] + (sig[c] - old[c])
                else:
                    for c in range(x.shape[0]):
                        x[c] = x[c] + (sig[c] - 0.0)
                ph.rho[i, s] = k
        return
    nbr_degs, nx, ny = nbr_buf[0, :deg], nbr_buf[1, :deg], nbr_buf[2, :deg]
    for s in range(deg):
        j = indices[indptr[i] + s]
        nbr_degs[s] = indptr[j + 1] - indptr[j]
        nx[s], ny[s] = pos[j, 0], pos[j, 1]
    partner = -1
    if alg == PAIRWISE:
        partner = pairwise_partner(pairing_round, pos[i, 0], pos[i, 1], nx, ny)
    w_self = mixing_weights(alg, deg, nbr_degs, partner, wbuf)
    m = x.shape[0]
    for c in range(m):
        out[c] = w_self * x[c]
    for s in range(deg):
        k = ph.best[i, s]
        row = ph.sent[indices[indptr[i] + s], k] if k >= 0 else x
        ws = wbuf[s]
        for c in range(m):
            out[c] += ws * row[c]
    x[:] = out[:m]


@njit(cache=True)
def learn_async(x0, policy, counters, learning, alpha, urows, nu, hat, mix_rows, n_mix, graph, episode,
                rounds_run):
    """One episode's asynchronous agreement, updates and theta mixing, in virtual time.

    ``x0`` (N, m) holds each module's agreement vector (push-sum: with its weight 1 last), packed on
    ``urows[:nu]`` for agree-all; a module's update (``updates.agreed_update``) follows its own K
    rounds; theta rounds run on the rows ``mix_rows[:n_mix]``. Returns each module's agreed reward;
    ``rounds_run`` gets the reward rounds each ran."""
    indptr, indices, pos = graph
    theta, expt = policy.theta, policy.expt
    alg, rounds, theta_rounds, eps, clock = learning.alg, learning.rounds, learning.theta_rounds, learning.eps, \
        learning.clock
    n, m1 = x0.shape
    push_sum = alg == PUSH_SUM
    n_act = theta.shape[2]
    m2 = n_mix * n_act + (1 if push_sum else 0)
    reward = _new_phase(n, rounds, m1)
    reward.x[:] = x0
    mixing = _new_phase(n, theta_rounds, m2)
    phase = np.zeros(n, np.int64)
    rnd = np.zeros(n, np.int64)
    status = np.zeros(n, np.int64)
    token = np.zeros(n, np.int64)
    est_prev = np.empty(n)
    agreed = np.empty(n)
    heard = np.full((n, _MAX_DEG), -1, np.int64)
    """The highest round received from each neighbour slot in this episode, either agreement."""
    ev = _new_events(8 * n * (rounds + theta_rounds + 2))
    wbuf = np.empty(_MAX_DEG)
    nbr_buf = np.empty((3, _MAX_DEG), np.int64)
    out = np.empty(max(m1, m2))
    est = np.empty(m1)
    for i in range(n):
        est_prev[i] = _estimate0(reward.x[i], push_sum)
        _push(ev, 0.0, _READY, i, 0, 0)
    while ev.meta[0] > 0:
        e = _pop(ev)
        t = ev.time[e]
        kind, i, a, wire = ev.what[e, 0], ev.what[e, 1], ev.what[e, 2], ev.what[e, 3]
        if kind == _ARRIVAL:
            heard[i, a] = max(heard[i, a], wire)
            ph, r = (reward, wire) if wire < rounds else (mixing, wire - rounds)
            ph.best[i, a] = max(ph.best[i, a], r)
            if status[i] != _WAITING:
                continue
        elif a != token[i]:
            continue  # a deadline that a mix has overtaken
        ph = reward if phase[i] == 0 else mixing
        base = 0 if phase[i] == 0 else rounds
        if kind == _READY and status[i] == _SENDING and rnd[i] < (rounds if phase[i] == 0 else theta_rounds):
            _send(ph, i, rnd[i], base + rnd[i], t, indptr, indices, push_sum, clock, episode, ev)
            status[i] = _WAITING
            token[i] += 1
            _push(ev, t + clock.deadline, _READY, i, token[i], 0)
            kind = _ARRIVAL  # try to mix at once, as on an arrival
        if status[i] == _WAITING:
            need = base + rnd[i] - clock.staleness
            if kind == _ARRIVAL and need >= 0 and not _fresh(heard, i, indptr[i + 1] - indptr[i], need):
                continue
            token[i] += 1
            pairing = rnd[i] if phase[i] == 0 else episode * theta_rounds + rnd[i]
            _mix_latest(ph, i, pairing, alg, indptr, indices, pos, push_sum, wbuf, nbr_buf, out)
            rnd[i] += 1
            if phase[i] == 0:
                now = _estimate0(ph.x[i], push_sum)
                finished = rnd[i] >= rounds or (clock.budget > 0 and t >= clock.budget) or \
                    (eps > 0 and abs(now - est_prev[i]) < eps)  # every agreement starts at virtual time 0
                est_prev[i] = now
            else:
                finished = rnd[i] >= theta_rounds
            if not finished:
                status[i] = _SENDING
                u = counter_uniform(clock.seed, ROUND_TIME, episode, i, -1, base + rnd[i] - 1)
                _push(ev, t + sample_delay(clock.work_kind, clock.work_a, clock.work_b, clock.work_table, u), _READY, i, token[i], 0)
                continue
        # module i has finished its current agreement at time t
        x = ph.x[i]
        if phase[i] == 0:
            rounds_run[i] = rnd[i]
            for c in range(m1 - (1 if push_sum else 0)):
                est[c] = x[c] / x[m1 - 1] if push_sum else x[c]
            agreed[i] = est[REWARD]
            agreed_update(learning.learner, policy, counters, i, est, alpha, n, urows, nu, hat)
            if theta_rounds > 0:
                phase[i], rnd[i], status[i] = 1, 0, _SENDING
                token[i] += 1
                for u in range(n_mix):
                    for c in range(n_act):
                        mixing.x[i, u * n_act + c] = theta[i, mix_rows[u], c]
                if push_sum:
                    mixing.x[i, m2 - 1] = 1.0
                _push(ev, t, _READY, i, token[i], 0)
                continue
        else:
            for u in range(n_mix):
                o = mix_rows[u]
                for c in range(n_act):
                    theta[i, o, c] = x[u * n_act + c] / x[m2 - 1] if push_sum else x[u * n_act + c]
                refresh_exp(theta[i, o], expt[i, o])
        phase[i], status[i] = 2, _DONE
        token[i] += 1
    return agreed
