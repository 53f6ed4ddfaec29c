"""Pictures from a trace alone (docs/DESIGN.md §6): the lattice over one episode, and that episode's agreement.

Observations carry no positions, so the lattice is rebuilt by the world's own protocol object
(:class:`~srmr_actors.protocol.WorldEpisode`, with the recorded config and seed), fed the recorded
actions (``m/<id>/act``, and the entries of ``m/<host>/acts``). That is exact for sequential and snapshot activation; free activation
applies answers in arrival order on wall-clock ticks and is refused. The rebuilt end positions are
checked against the ``pos`` the world sent in each module's reward message.
"""

from __future__ import annotations

import io
from dataclasses import dataclass

import numpy as np

from srmr_actors.protocol import WorldEpisode, play, skip_episodes
from srmr_actors.streams import world_rng
from srmr_actors.transport import keys
from srmr_actors.transport.codec import WORLD, Reject, decode
from srmr_actors.transport.messages import ACT, ACTS, AGREE, OBS, REWARD, STATS, TURNS

from .answers import recorded_answers
from .reader import Trace

__all__ = ["Convergence", "convergence", "convergence_png", "episode_frames", "episodes", "round_estimates"]


def _decoded(trace: Trace, kind: str, schema, n: int):
    """(module id, message) of every valid recorded message of ``kind``, in recorded order (module
    id None for the world's ``turns``)."""
    for m in trace.messages:
        try:
            run, k, mid = keys.parse(m.key)
            if k != kind or (mid is None and kind != "turns") or (mid is not None and mid >= n):
                continue
            yield mid, decode(m.payload, schema, run=run, senders=range(WORLD, n), limits={"n_modules": n})
        except (ValueError, Reject):
            continue


def episodes(trace: Trace) -> list[int]:
    """Episodes with at least one recorded observation or agreement message."""
    n = trace.config.n_modules
    seen = {msg.ep for _, msg in _asked(trace, n)}
    seen |= {msg.ep for _, msg in _decoded(trace, "agree", AGREE, n)}
    return sorted(seen)


def _asked(trace: Trace, n: int):
    """The recorded observations: single OBS messages and batches of turns."""
    yield from _decoded(trace, "obs", OBS, n)
    yield from _decoded(trace, "turns", TURNS, n)


def episode_frames(trace: Trace, episode: int) -> tuple[list[np.ndarray], int]:
    """The lattice before the first and after every timestep of ``episode``, and how many modules'
    rebuilt end cells differ from the recorded reward ``pos`` (0 for a faithful rebuild).

    Raises ValueError for free activation, or an episode with no recorded observation.
    """
    cfg = trace.config
    n = cfg.n_modules
    if not any(msg.ep == episode for _, msg in _asked(trace, n)):
        raise ValueError(f"episode {episode} has no recorded observations; episodes in the trace: "
                         f"{episodes(trace)}")
    acts: dict[tuple[int, int], int] = {}
    answers = [(kind, mid, msg) for kind, schema in (("act", ACT), ("acts", ACTS), ("stats", STATS))
               for mid, msg in _decoded(trace, kind, schema, n)]
    for a in recorded_answers(answers):
        if a.ep == episode:
            acts.setdefault((a.module, a.t), a.action)
    rng = world_rng(cfg.seed)
    skip_episodes(cfg, rng, episode)
    frames: list[np.ndarray] = []
    world = WorldEpisode(cfg, episode, rng, alive=range(n),
                         on_timestep=lambda ep: frames.append(ep.lattice.positions.copy()))
    frames.append(world.lattice.positions.copy())
    play(world, lambda ask: acts.get((ask.module, ask.t)))
    end = {mid: tuple(int(v) for v in msg.body["pos"]) for mid, msg in _decoded(trace, "reward", REWARD, n)
           if msg.ep == episode}
    wrong = sum(tuple(int(v) for v in frames[-1][mid]) != cell for mid, cell in end.items())
    return frames, wrong


@dataclass(frozen=True)
class Convergence:
    """Agreement on the reward over the rounds of one episode, from the modules' agree messages."""

    round: np.ndarray
    """Round indices k."""
    disagreement: np.ndarray
    """max - min over the modules of the estimate r/w sent in round k (named as in ``convergence.Convergence``)."""
    rms_error: np.ndarray
    """RMS over the modules of (estimate - mean of the round-0 values): the error to the exact mean."""
    modules: np.ndarray
    """How many modules' round-k values the trace holds."""


def round_estimates(trace: Trace) -> dict[int, dict[int, dict[int, float]]]:
    """Episode -> reward round k -> module -> the estimate r/w it sent in round k (its first copy;
    theta rounds left out), for every episode in one pass over the trace."""
    n = trace.config.n_modules
    values: dict[int, dict[int, dict[int, float]]] = {}
    for mid, msg in _decoded(trace, "agree", AGREE, n):
        if msg.src == mid and msg.body["w"] != 0 and msg.t < trace.config.rounds:
            values.setdefault(msg.ep, {}).setdefault(msg.t, {}).setdefault(mid, msg.body["r"] / msg.body["w"])
    return values


def convergence(trace: Trace, episode: int) -> Convergence:
    """Disagreement and error to the exact mean per round; ValueError when the episode has no rounds."""
    values = round_estimates(trace).get(episode, {})
    if 0 not in values:
        raise ValueError(f"episode {episode} has no recorded round-0 agreement values (learner "
                         f"{trace.config.learner!r}; the local learner does not agree)")
    mean0 = float(np.mean(list(values[0].values())))
    rounds = np.array(sorted(values))
    est = [np.array(list(values[k].values())) for k in rounds]
    return Convergence(rounds, np.array([e.max() - e.min() for e in est]),
                       np.array([float(np.sqrt(np.mean((e - mean0) ** 2))) for e in est]),
                       np.array([len(e) for e in est]))


def convergence_png(conv: Convergence, title: str) -> bytes:
    """A log-scale plot of disagreement and error against round, as PNG bytes (matplotlib, Agg)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator

    floor = 1e-16  # exact agreement would vanish from a log axis
    fig, ax = plt.subplots(figsize=(6, 3.6), dpi=100)
    ax.semilogy(conv.round, np.maximum(conv.disagreement, floor), "o-", label="disagreement max - min")
    ax.semilogy(conv.round, np.maximum(conv.rms_error, floor), "s--", label="RMS error to the round-0 mean")
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_xlabel("agreement round k")
    ax.set_ylabel("spread and error of the modules'\nreward estimates (cells, log scale)")
    ax.set_title(title, fontsize=9)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    plt.close(fig)
    return buf.getvalue()
