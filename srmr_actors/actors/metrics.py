"""An actor run's metrics.csv: one row per episode, written by the world as it goes and read back on
resume, by the launcher's summary and by an experiment's report on a trial still under way."""

from __future__ import annotations

from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np

from ..files import read_csv_rows

__all__ = ["EpisodeRecord", "Metrics", "metrics_columns", "read_metrics", "read_records"]


@dataclass
class EpisodeRecord:
    """One row of metrics.csv."""

    episode: int
    reward: float
    agreed_reward: float
    wall_s: float
    play_s: float
    agree_s: float
    module_msgs: int
    agree_msgs: int
    turns: int
    missed: int
    alive: int


_COLUMNS = {"episode": "episode", "reward": "reward", "agreed_reward": "agreed_reward", "wall_s": "wall_s",
            "play_s": "play_s", "agree_s": "agree_s", "module_messages": "module_msgs",
            "agree_messages": "agree_msgs", "missed_turns": "missed", "alive": "alive"}
"""metrics.csv's column -> EpisodeRecord's field (``turns`` is not written: it is steps x modules)."""


def metrics_columns(records: list[EpisodeRecord]) -> dict[str, list]:
    """The columns of metrics.csv for these records, in file order."""
    return {col: [getattr(r, name) for r in records] for col, name in _COLUMNS.items()}


def read_records(path: str | Path, limit: int | None, turns: int) -> list[EpisodeRecord]:
    """The first ``limit`` rows of metrics.csv as records (``turns`` per episode: steps x modules);
    ValueError naming the file and row for a damaged one (a missing column, a value that is no number,
    episodes out of order)."""
    types = {f.name: f.type for f in fields(EpisodeRecord)}
    cast = {"int": int, "float": float}
    records = []
    for k, r in enumerate(read_csv_rows(path, limit)):
        try:
            rec = EpisodeRecord(turns=turns, **{name: cast[types[name]](r[col]) for col, name in _COLUMNS.items()})
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"{path} is damaged at episode row {k + 1} ({type(exc).__name__}: {exc})") from None
        if rec.episode != k + 1:
            raise ValueError(f"{path} is damaged at episode row {k + 1} (it says episode {rec.episode})")
        records.append(rec)
    return records


@dataclass(frozen=True)
class Metrics:
    """What a run's metrics.csv holds so far: its learning rewards and the wall time they took."""

    rewards: np.ndarray
    wall_s: float

    @property
    def episodes(self) -> int:
        return len(self.rewards)


def read_metrics(out: str | Path, limit: int | None = None) -> Metrics:
    """The rewards and summed wall time of a results directory's metrics.csv (none if it has none);
    ValueError naming the file for a damaged one."""
    path = Path(out) / "metrics.csv"
    rows = read_csv_rows(path, limit) if path.exists() else []
    try:
        return Metrics(np.array([float(r["reward"]) for r in rows]), float(sum(float(r["wall_s"]) for r in rows)))
    except (KeyError, TypeError, ValueError) as exc:
        raise ValueError(f"{path} is damaged ({type(exc).__name__}: {exc})") from None
