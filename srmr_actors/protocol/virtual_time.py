"""The protocol's virtual-time driver: asynchronous agreement with simulated delay, loss and compute
time, over the very objects the module actors drive (docs/DESIGN.md §4).

Each module keeps its own :class:`AgreementInbox` (a value reaches each neighbour when its link
delivers it) and runs its :class:`Agreement`, update and :class:`ThetaMixing` as the module actor
does in async mode: send, wait until every neighbour has sent a round >= k - staleness (or the round
deadline passes), mix the freshest values, spend the round's compute time. Events are handled in
the order of their virtual time, ties in the order they were scheduled, and every delay, loss and
compute time is a counter-based draw (``streams.counter_uniform``): the compiled twin
(``engine.virtual_time``) follows the same events with the same numbers, and a test shows the two
give the same theta bit for bit.
"""

from __future__ import annotations

import heapq

from ..config import ROUND_DEADLINE_S, RunConfig, parse_delay
from ..streams import LINK_DELAY, LINK_LOSS, ROUND_TIME, counter_uniform, sample_delay
from .inbox import AgreementInbox
from .module_episode import ModuleCore
from .world_episode import Reward

__all__ = ["agree_in_virtual_time"]

_READY, _ARRIVAL = 0, 1
_SENDING, _WAITING, _DONE = 0, 1, 2


def _behind(inbox: AgreementInbox, episode: int, j: int, k: int) -> int:
    """Rounds neighbour j's freshest value of this agreement lags round k (0 if ahead; -1: none)."""
    got = inbox.latest(episode, j, k)
    return -1 if got is None else max(0, k - got[0])


def agree_in_virtual_time(cfg: RunConfig, episode: int, cores: dict[int, ModuleCore], rewards: list[Reward],
                          staleness: list[int] | None = None, sent: list[tuple[int, int, dict]] | None = None) -> None:
    """The agreement, update and theta mixing of episode ``episode`` of every module with a reward
    message in ``rewards`` (ascending module id), in virtual time; the cores end in the next episode.
    ``staleness`` gets, for each neighbour value a module mixes before it sends again, how many rounds
    behind the round the module last sent it is (-1: nothing of that agreement had arrived), as
    ``srmr trace timing`` reads it off a trace; ``sent`` gets (module, wire round, body) of every value
    sent, as a trace holds them."""
    delay, work = ((*d.code, d.table) for d in (parse_delay(cfg.agree_delay), parse_delay(cfg.round_time)))
    body = {rw.module: rw.body for rw in rewards}
    current = {i: cores[i].agreement(episode, body[i]) for i in body}
    inbox = {i: AgreementInbox(cfg) for i in body}
    status = dict.fromkeys(body, _SENDING)
    token = dict.fromkeys(body, 0)
    mixing = dict.fromkeys(body, False)
    events: list[tuple] = []
    order = 0

    def push(t: float, kind: int, i: int, a: int, wire: int, payload: dict | None = None) -> None:
        nonlocal order
        heapq.heappush(events, (t, order, kind, i, a, wire, payload))
        order += 1

    for i in body:
        push(0.0, _READY, i, 0, 0)
    while events:
        t, _, kind, i, a, wire, payload = heapq.heappop(events)
        if kind == _ARRIVAL:
            inbox[i].add(episode, a, wire, payload)
            if status[i] != _WAITING:
                continue
        elif a != token[i]:
            continue  # a deadline that a mix has overtaken
        ag = current[i]
        if kind == _READY and status[i] == _SENDING and ag.round < (cfg.theta_rounds if mixing[i] else cfg.rounds):
            k = ag.wire_round
            out = ag.outgoing()
            if sent is not None:
                sent.append((i, k, out))
            for j in ag.nbrs:
                if counter_uniform(cfg.seed, LINK_LOSS, episode, i, j, k) >= cfg.agree_loss:
                    u = counter_uniform(cfg.seed, LINK_DELAY, episode, i, j, k)
                    push(t + sample_delay(*delay, u), _ARRIVAL, j, i, k, out)
            status[i] = _WAITING
            token[i] += 1
            push(t + ROUND_DEADLINE_S, _READY, i, token[i], 0)
            kind = _ARRIVAL  # try to mix at once, as on an arrival
        if status[i] == _WAITING:
            need = ag.wire_round - cfg.staleness
            if kind == _ARRIVAL and need >= 0 and not inbox[i].fresh(episode, ag.nbrs, need):
                continue
            token[i] += 1
            behind = [] if staleness is None else [_behind(inbox[i], episode, j, ag.wire_round) for j in ag.nbrs]
            ag.take_latest(inbox[i])
            if not ag.done(t):
                if staleness is not None:  # a mix a send follows: what a trace shows of it
                    staleness.extend(behind)
                status[i] = _SENDING
                u = counter_uniform(cfg.seed, ROUND_TIME, episode, i, -1, ag.wire_round - 1)
                push(t + sample_delay(*work, u), _READY, i, token[i], 0)
                continue
        if not mixing[i]:
            cores[i].update(episode, body[i], ag)
            theta_mixing = cores[i].theta_mixing(episode, body[i])
            if theta_mixing is not None:
                current[i], mixing[i], status[i] = theta_mixing, True, _SENDING
                token[i] += 1
                push(t, _READY, i, token[i], 0)
                continue
        else:
            cores[i].mix(ag)
        status[i] = _DONE
        token[i] += 1
