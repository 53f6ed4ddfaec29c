"""The virtual-time twin beside a traced Zenoh run: does it mix values as stale as the actors did?

The twin replays the traced run's config in virtual time (``mode`` async) with the delays the trace
measured (``--delay trace:FILE``: their quantiles every 5 %), each module's round time drawn from
the intervals between its consecutive rounds there (``--round-time trace:FILE``) and the run's
loss, through the
protocol's own virtual-time driver, which records the staleness of every value a module mixes as
``srmr trace timing`` reads it off the trace. The two staleness distributions are compared by the
two-sample Kolmogorov-Smirnov statistic over rounds behind ("none yet" counted as -1).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..config import RunConfig
from ..protocol import ModuleCore, WorldEpisode, play
from ..protocol.virtual_time import agree_in_virtual_time
from ..streams import world_rng
from .reader import Trace
from .timing import agreement_timing, delay_spec

__all__ = ["Calibration", "calibrate", "ks_statistic", "twin_staleness"]


@dataclass(frozen=True)
class Calibration:
    """Staleness of mixed neighbour values, traced run against twin (-1: nothing had arrived)."""

    twin: RunConfig
    traced: np.ndarray
    replayed: np.ndarray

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


def twin_staleness(cfg: RunConfig) -> np.ndarray:
    """The staleness of every mixed neighbour value over cfg.episodes episodes of the protocol played
    offline, agreement in virtual time (slow: Python; a few hundred 5x3 episodes take seconds)."""
    if cfg.mode != "async":
        raise ValueError(f"mode {cfg.mode}: staleness is async agreement's; the twin of a sync run mixes fresh values")
    cores = {i: ModuleCore(i, cfg) for i in range(cfg.n_modules)}
    rng, out = world_rng(cfg.seed), []
    for ep in range(cfg.episodes):
        world = WorldEpisode(cfg, ep, rng, alive=range(cfg.n_modules))
        play(world, lambda ask, ep=ep: cores[ask.module].act(ep, ask.t, ask.body)["a"])
        rewards, _ = world.rewards()
        agree_in_virtual_time(cfg, ep, cores, rewards, staleness=out)
    return np.array(out, dtype=np.int64)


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
    return Calibration(twin, traced, twin_staleness(twin))
