"""The virtual-time twin beside a traced Zenoh run: does it mix values as stale as the actors did?

The twin replays the traced run's config in virtual time (``mode`` async) with the delays the trace
measured (``--delay trace:FILE``: their quantiles every 5 %), each module's round time drawn from
the intervals between its consecutive rounds there (``--round-time trace:FILE``) and the run's
loss, through the
protocol's own virtual-time driver, which records the staleness of every value a module mixes as
``srmr trace timing`` reads it off the trace. The two staleness distributions are compared by the
two-sample Kolmogorov-Smirnov statistic over rounds behind ("none yet" counted as -1), and the
disagreement over the reward rounds (max - min of the modules' estimates sent in round k, as a share
of round 0's, the mean over episodes) of the run and of its twin.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..config import RunConfig
from ..protocol import ModuleCore, WorldEpisode, play
from ..protocol.virtual_time import agree_in_virtual_time
from ..streams import world_rng
from .reader import Trace
from .render import round_estimates
from .timing import agreement_timing, delay_spec

__all__ = ["Calibration", "calibrate", "ks_statistic", "relative_disagreement", "twin_agreement"]


@dataclass(frozen=True)
class Calibration:
    """Staleness of mixed neighbour values, traced run against twin (-1: nothing had arrived)."""

    twin: RunConfig
    traced: np.ndarray
    replayed: np.ndarray
    disagreement_traced: np.ndarray
    """Per reward round k: max - min of the estimates sent in round k over round 0's, mean over episodes."""
    disagreement_twin: np.ndarray

    @property
    def ks(self) -> float:
        return ks_statistic(self.traced, self.replayed)

    def shares(self, values: np.ndarray) -> dict[str, float]:
        top = int(max(self.traced.max(initial=0), self.replayed.max(initial=0)))
        return {("none" if k < 0 else str(k)): float((values == k).mean()) if values.size else 0.0
                for k in range(-1, top + 1)}


def ks_statistic(a: np.ndarray, b: np.ndarray) -> float:
    """The largest distance between the two samples' empirical distribution functions."""
    if not a.size or not b.size:
        raise ValueError("a staleness sample is empty: the traced run needs async agreement with neighbours")
    grid = np.union1d(a, b)
    fa = np.searchsorted(np.sort(a), grid, side="right") / a.size
    fb = np.searchsorted(np.sort(b), grid, side="right") / b.size
    return float(np.abs(fa - fb).max())


def relative_disagreement(per_episode: list[np.ndarray]) -> np.ndarray:
    """The mean over episodes of each round's disagreement as a share of its round 0's (episodes
    whose round 0 already agreed, or that lack rounds, left out)."""
    rounds = max((len(d) for d in per_episode), default=0)
    kept = [d / d[0] for d in per_episode if len(d) == rounds and d[0] > 0]
    return np.mean(kept, axis=0) if kept else np.zeros(0)


def _spread(by_round: dict[int, dict[int, float]]) -> np.ndarray:
    """max - min over the modules of the estimate each sent in reward round k, k in order."""
    return np.array([max(by_round[k].values()) - min(by_round[k].values()) for k in sorted(by_round)])


def _estimates(sent: list[tuple[int, int, dict]], rounds: int) -> dict[int, dict[int, float]]:
    """Reward round k -> module -> the estimate r/w it sent (``render.round_estimates`` of one episode)."""
    est: dict[int, dict[int, float]] = {}
    for i, k, body in sent:
        if k < rounds and body["w"] != 0:
            est.setdefault(k, {}).setdefault(i, body["r"] / body["w"])
    return est


def twin_agreement(cfg: RunConfig) -> tuple[np.ndarray, np.ndarray]:
    """The staleness of every mixed neighbour value, and the relative disagreement per reward round,
    over cfg.episodes episodes of the protocol played offline, agreement in virtual time (slow:
    Python; a few hundred 5x3 episodes take seconds)."""
    if cfg.mode != "async":
        raise ValueError(f"mode {cfg.mode}: staleness is async agreement's; the twin of a sync run mixes fresh values")
    cores = {i: ModuleCore(i, cfg) for i in range(cfg.n_modules)}
    rng, out, spreads = world_rng(cfg.seed), [], []
    for ep in range(cfg.episodes):
        world = WorldEpisode(cfg, ep, rng, alive=range(cfg.n_modules))
        play(world, lambda ask, ep=ep: cores[ask.module].act(ep, ask.t, ask.body)["a"])
        rewards, _ = world.rewards()
        sent: list[tuple[int, int, dict]] = []
        agree_in_virtual_time(cfg, ep, cores, rewards, staleness=out, sent=sent)
        spreads.append(_spread(_estimates(sent, cfg.rounds)))
    return np.array(out, dtype=np.int64), relative_disagreement(spreads)



def calibrate(trace: Trace, round_time: str | None = None) -> Calibration:
    """The twin of ``trace``'s run beside it, over the run's episodes; ``round_time``: each module's
    compute time per round in virtual time (default: the trace's round intervals)."""
    cfg = trace.config
    if cfg.mode != "async":
        raise ValueError(f"the traced run used {cfg.mode} agreement: calibration compares async agreement")
    timing = agreement_timing(trace)
    loss = float(trace.options.get("loss", 0.0))
    twin = cfg.replace(agree_delay=delay_spec(timing.all_delays_s), agree_loss=loss,
                       round_time=round_time or delay_spec(timing.intervals_s))
    traced = np.concatenate([timing.staleness, np.full(timing.none_yet, -1, np.int64)])
    stale, disagreement = twin_agreement(twin)
    spreads = [_spread(by_round) for _, by_round in sorted(round_estimates(trace).items())]
    return Calibration(twin, traced, stale, relative_disagreement(spreads), disagreement)

