"""When agreement values travelled, and how stale the values a module mixed were, read off a trace.

What the virtual-time engine (docs/DESIGN.md §4) is to be calibrated against. From a run recorded
with ``srmr run --trace``:

- **delay**: each agreement message's receipt at the recorder minus its sender's stamp — on one
  host, the delivery delay the module processes saw, up to the recorder's own scheduling;
- **round interval**: a module's round-(k + 1) stamp minus its round-k stamp (its wait and its
  compute time of a round: what the twin's round time stands for);
- **staleness**: a module's round-k message is sent right after it mixed round k − 1, so for each
  neighbour the freshest round of the same agreement the recorder had received by that send stands
  for what the module had: (k − 1) minus that round, or "none" when nothing had come.

Both use the recorder's clock for receipt; a module's own receipt may be a little earlier or later.
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass

import numpy as np

from ..transport import keys
from ..transport.codec import Reject, decode
from ..transport.messages import AGREE, REWARD
from .reader import Trace

__all__ = ["DELAY_POINTS", "AgreementTiming", "agreement_timing", "delay_spec"]

DELAY_POINTS = 21
"""Quantiles of a measured delay spec: every 5 %."""


def delay_spec(delays_s: np.ndarray, points: int = DELAY_POINTS) -> str:
    """The ``--delay`` spec that draws from these delays' distribution: its quantiles at 0, 1/(points
    - 1), ..., 1, in microseconds (a receipt a hair before its stamp, from clock granularity, as 0)."""
    if not delays_s.size:
        raise ValueError("no agreement message to measure a delay from")
    q = np.maximum(np.quantile(delays_s, np.linspace(0.0, 1.0, points)), 0.0)
    return "quantiles:" + ",".join(f"{v * 1e6:.1f}us" for v in q)


@dataclass(frozen=True)
class AgreementTiming:
    """Per-message delays (seconds) by sender, and the staleness (rounds) of every mixed neighbour value."""

    delays_s: dict[int, np.ndarray]
    staleness: np.ndarray
    none_yet: int
    """Mixed neighbour values for which nothing of that agreement had arrived yet."""
    intervals_s: np.ndarray
    """A module's sender stamp of round k + 1 minus that of round k, within one agreement: its wait
    and its compute time of one round, which the twin's ``--round-time`` stands for."""

    @property
    def all_delays_s(self) -> np.ndarray:
        return np.concatenate(list(self.delays_s.values())) if self.delays_s else np.zeros(0)

    def summary(self) -> dict:
        """Quantiles of the delay (and the ``--delay`` spec that draws from them, and the
        ``--round-time`` spec of the round intervals), the staleness histogram: what ``srmr trace
        timing`` prints and writes."""
        d = self.all_delays_s
        q = (0.0, 0.1, 0.25, 0.5, 0.75, 0.9, 0.99, 1.0)
        hist = np.bincount(self.staleness, minlength=1) if self.staleness.size else np.zeros(0, np.int64)
        return {"messages": int(d.size), "delay_quantiles_s": dict(zip(map(str, q), np.quantile(d, q).tolist()))
                if d.size else {}, "delay_mean_s": float(d.mean()) if d.size else None,
                "delay_spec": delay_spec(d) if d.size else None,
                "round_time_spec": delay_spec(self.intervals_s) if self.intervals_s.size else None,
                "staleness_histogram": {str(k): int(v) for k, v in enumerate(hist)},
                "mixed_before_any_arrival": self.none_yet}


def agreement_timing(trace: Trace) -> AgreementTiming:
    """Delays and staleness of a traced run's agreement (ValueError for a trace without its config)."""
    cfg = trace.config
    run = trace.run_id("timing")
    n, rounds = cfg.n_modules, cfg.rounds
    sent: dict[tuple[int, int], dict[int, tuple[int, int]]] = defaultdict(dict)
    """(episode, module) -> wire round -> (sender's stamp ns, recorder's receipt ns)."""
    nbrs: dict[tuple[int, int], list[int]] = {}
    for m in trace.messages:
        try:
            key_run, kind, mid = keys.parse(m.key)
            if key_run != run or kind not in ("agree", "reward"):
                continue
            msg = decode(m.payload, AGREE if kind == "agree" else REWARD, run=run, senders=range(-1, n),
                         limits={"n_modules": n})
        except (ValueError, Reject):
            continue
        if kind == "reward":
            nbrs[(msg.ep, mid)] = [int(j) for j in msg.body["nbrs"]]
        else:
            sent[(msg.ep, mid)].setdefault(msg.t, (m.publish_ns, m.log_ns))
    delays: dict[int, list[float]] = defaultdict(list)
    for (_, mid), by_round in sent.items():
        delays[mid].extend((log - stamp) / 1e9 for stamp, log in by_round.values())
    stale, none_yet, intervals = [], 0, []
    for by_round in sent.values():
        intervals += [(by_round[k + 1][0] - by_round[k][0]) / 1e9 for k in by_round
                      if k + 1 in by_round and (k < rounds) == (k + 1 < rounds)]
    for (ep, i), by_round in sent.items():
        for k, (stamp, _) in by_round.items():
            mixed = k - 1
            if mixed < 0 or (mixed < rounds) != (k < rounds):
                continue  # a first round: nothing was mixed before it in this agreement
            for j in nbrs.get((ep, i), []):
                fresh = _freshest(sent.get((ep, j), {}), stamp, mixed < rounds, rounds)
                if fresh is None:
                    none_yet += 1
                else:
                    stale.append(max(0, mixed - fresh))
    return AgreementTiming({mid: np.array(v) for mid, v in sorted(delays.items())},
                           np.array(stale, dtype=np.int64), none_yet, np.array(intervals))


def _freshest(by_round: dict[int, tuple[int, int]], before_ns: int, reward_phase: bool, rounds: int) -> int | None:
    """The highest round of the given agreement received by ``before_ns``, or None."""
    got = sorted(k for k, (_, log) in by_round.items() if log <= before_ns and (k < rounds) == reward_phase)
    return got[-1] if got else None
