"""What every experiment is made of: scales, conditions, trials, trial records and reports.

An experiment is a list of conditions (one learning config each) and a report over the trials that
finished. Both are pure: the runner (``runner.py``) does the learning, the testing and all the I/O.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import MISSING, asdict, dataclass, field, fields

import numpy as np

from ..config import RunConfig

__all__ = [
    "FIGURES",
    "RECORD_VERSION",
    "SCALES",
    "TEST_SEED_OFFSET",
    "Condition",
    "Experiment",
    "Figure",
    "PolicyTestFigures",
    "Prespec",
    "Records",
    "Report",
    "Retest",
    "Scale",
    "Table",
    "Trial",
    "TrialRecord",
    "fmt_mean_se",
    "mean_se",
]

#: test runs of trial seed s use seed TEST_SEED_OFFSET + s: never a learning seed of the same experiment
TEST_SEED_OFFSET = 1_000_000
#: version of the per-trial JSON record; a record of another version is run again
RECORD_VERSION = 1
#: the test figures a record or re-test holds: 1 up to the policy distance and |lambda_2|, 2 with the
#: share of deterministic decisions and the theta gap and spread, 3 with the runs stuck at half the
#: horizon and how far they moved after it (``srmr experiment --retest T`` adds them)
FIGURES = 3
_KEY = re.compile(r"^[a-z0-9][a-z0-9.+-]*$")


@dataclass(frozen=True)
class Scale:
    """How much of the protocol to run: episodes and trials per condition, and the test."""

    name: str
    episodes: int
    """Learning episodes per trial."""
    trials: int
    """Trials per condition (seeds seed, seed+1, ...), unless --trials says otherwise."""
    steps: int = 50
    """Timesteps per episode (T), also of the test runs."""
    test_runs: int = 10
    """Test runs per learned policy (Table 4.5 counts stuck runs out of 10)."""
    curve_points: int = 1000
    """Points kept of each learning curve (means over equal blocks of episodes)."""


SCALES: dict[str, Scale] = {
    "tiny": Scale("tiny", episodes=40, trials=1, steps=12, curve_points=10),
    "quick": Scale("quick", episodes=5_000, trials=3, curve_points=250),
    "medium": Scale("medium", episodes=30_000, trials=5, curve_points=600),
    "full": Scale("full", episodes=100_000, trials=10, curve_points=1000),
}
"""tiny: seconds, for tests; quick: minutes, a check; medium: tens of minutes; full: the thesis' protocol."""


@dataclass(frozen=True)
class Prespec:
    """A partially pre-specified policy: the reference gait's rows for a share of the observations it visits."""

    fraction: float = 0.5
    """Share of the observations the reference gait visits (on the final shape) whose rows are given."""
    strength: float = 3.0
    """theta[o, k-th preference] = strength * (len(preferences) - k); other actions stay 0."""
    frozen: bool = True
    """Whether GAPS may change the given rows (False: they are only the starting point)."""
    gait_runs: int = 10
    """Reference-gait episodes that find the visited observations."""

    def __post_init__(self) -> None:
        if not 0.0 < self.fraction <= 1.0:
            raise ValueError(f"pre-specified fraction {self.fraction}: need 0 < fraction <= 1")
        if self.strength <= 0:
            raise ValueError(f"pre-specified strength {self.strength}: must be positive")


@dataclass(frozen=True)
class Condition:
    """One learning config of an experiment, trained once per trial with the trial's seed."""

    key: str
    """Directory name, unique in the experiment: lower case letters, digits, '.', '+', '-'."""
    label: str
    """What a reader sees in tables and legends."""
    config: RunConfig
    """The learning config; the runner replaces its seed per trial."""
    prespec: Prespec | None = None
    """Start from (and optionally freeze) part of the reference gait."""
    tags: Mapping[str, str] = field(default_factory=dict)
    """Experiment-specific fields its report groups by (row, shape, method...)."""

    def __post_init__(self) -> None:
        if not _KEY.match(self.key):
            raise ValueError(f"condition key {self.key!r}: use lower case letters, digits, '.', '+' and '-'")


@dataclass(frozen=True)
class Trial:
    """One learning run of one condition, then its test."""

    experiment: str
    condition: Condition
    index: int
    config: RunConfig
    """The condition's config with this trial's seed."""
    test_seed: int
    test_runs: int
    curve_points: int

    @property
    def stem(self) -> str:
        return f"trial-{self.index:03d}"

    def identity(self) -> dict:
        """What a stored record must match to count as this trial's result."""
        return {"version": RECORD_VERSION, "experiment": self.experiment, "condition": self.condition.key,
                "index": self.index, "config": self.config.to_dict(), "test_seed": self.test_seed,
                "test_runs": self.test_runs, "curve_points": self.curve_points,
                "prespec": asdict(self.condition.prespec) if self.condition.prespec else None}


@dataclass(frozen=True, kw_only=True)
class PolicyTestFigures:
    """What a test of a stored policy gives (``runner._test_fields``), held alike by a trial record (at the
    training horizon) and a re-test (at another); figures kept later than the first records are None in
    files written before them."""

    n_stuck: int
    """Stuck test runs out of test_runs (docs/DESIGN.md §2)."""
    stuck: list[bool]
    displacement: list[float]
    """Eastward displacement of the centre of mass per test run."""
    displacement_mean: float
    policy_tv: float | None = None
    """Between-module policy distance over the test decisions (``Evaluation.policy_tv``; None: one shared
    table, or a record written before it was kept — a re-test at the training horizon then gives it)."""
    final_lambda2: float | None = None
    """|lambda_2| of the agreement matrix on the test runs' final lattices (``Evaluation.final_lambda2``;
    None: no agreement)."""
    deterministic: float | None = None
    """Share of deterministic test decisions (``Evaluation.deterministic``)."""
    theta_gap: float | None = None
    """Largest |theta_i - theta_j| over module pairs and entries (``Evaluation.theta_gap``; None: one table)."""
    theta_spread: float | None = None
    """Largest ||theta_i - mean theta|| / ||mean theta|| (``Evaluation.theta_spread``; None: one table)."""
    midway: dict[str, list[bool]] | None = None
    """Per stuck-test window (a str key, as JSON has it), the runs stuck at T // 2 (``Evaluation.midway``)."""
    after_midway: list[float] | None = None
    """How far each run moved east from T // 2 to T (``Evaluation.after_midway``)."""
    figures: int = 1
    """Which test figures it holds (FIGURES when it has every one a test gives now)."""


@dataclass(frozen=True)
class Retest(PolicyTestFigures):
    """A stored policy tested again at another horizon T, with the trial's test seed: no retraining."""

    steps: int
    test_seed: int
    test_runs: int
    code: str
    finished: str

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: Mapping) -> Retest:
        return cls(**{f.name: data[f.name] for f in fields(cls) if f.name in data or f.default is MISSING})


@dataclass(frozen=True)
class TrialRecord(PolicyTestFigures):
    """A finished trial, as its JSON file holds it, with its test at the training horizon."""

    version: int
    experiment: str
    condition: str
    index: int
    config: dict
    prespec: dict | None
    test_seed: int
    test_runs: int
    curve_points: int
    last_1000_mean: float
    """Mean learning reward over the last min(1000, episodes) episodes."""
    curve_episode: list[int]
    """Last episode (1-based) of each block of the downsampled learning curve."""
    curve_reward: list[float]
    """Mean learning reward per block."""
    wall_time_s: float
    finished: str
    """UTC time the trial finished (ISO 8601)."""
    code: str = ""
    """The code that ran it (``code_version()``); empty in records written before it was kept."""
    agree_rounds_mean: float | None = None
    """Agreement rounds per episode, mean over the episodes (in-process; None before it was kept)."""
    horizons: Mapping[int, Retest] = field(default_factory=dict, compare=False)
    """Re-tests of the stored policy at other horizons T (read from their own files, never written here)."""

    @property
    def seed(self) -> int:
        return int(self.config["seed"])

    def at_training_horizon(self, name: str) -> float | None:
        """A test figure kept later than this record (``policy_tv``, ``final_lambda2``, ...): from the
        record, else from its re-test at the training horizon, else None."""
        if getattr(self, name) is not None:
            return getattr(self, name)
        again = self.horizons.get(int(self.config["steps"]))
        return getattr(again, name) if again is not None else None

    def identity(self) -> dict:
        return {k: getattr(self, k) for k in ("version", "experiment", "condition", "index", "config", "test_seed",
                                              "test_runs", "curve_points", "prespec")}

    def to_dict(self) -> dict:
        out = asdict(self)
        del out["horizons"]
        return out

    @classmethod
    def from_dict(cls, data: Mapping) -> TrialRecord:
        names = set(cls.__dataclass_fields__)
        required = {f.name for f in fields(cls) if f.default is MISSING and f.default_factory is MISSING}  # later fields have defaults
        missing = required - set(data)
        if missing:
            raise ValueError(f"trial record lacks {sorted(missing)}")
        return cls(**{k: data[k] for k in names if k in data})


#: finished records per condition key, in trial order
Records = Mapping[str, Sequence[TrialRecord]]


@dataclass(frozen=True)
class Table:
    """A results table: the report writes it as CSV and as Markdown."""

    name: str
    title: str
    columns: tuple[str, ...]
    rows: tuple[tuple[str, ...], ...]
    note: str = ""

    def markdown(self) -> str:
        lines = ["| " + " | ".join(self.columns) + " |", "|" + "|".join("---" for _ in self.columns) + "|"]
        lines += ["| " + " | ".join(row) + " |" for row in self.rows]
        return "\n".join(lines)


@dataclass(frozen=True)
class Figure:
    name: str
    """File name without extension: the runner writes NAME.png."""
    caption: str
    png: bytes


@dataclass(frozen=True)
class Report:
    tables: tuple[Table, ...]
    figures: tuple[Figure, ...]
    summary: dict
    """Numbers for summary.json (JSON-serialisable)."""


@dataclass(frozen=True)
class Experiment:
    """An entry of the registry: its conditions at a scale, and its report over finished trials."""

    name: str
    title: str
    description: str
    conditions: Callable[[Scale, RunConfig], list[Condition]]
    """(scale, base config with episodes, steps, alpha and base seed) -> conditions."""
    report: Callable[[Sequence[Condition], Records, Scale, int], Report]
    """(conditions, finished records, scale, planned trials per condition) -> report."""
    twin: str | None = None
    """The key of a condition the others are set against block by block (their differences from it
    are the result): a trial under way is then shown minus the twin's finished trial of its seed."""


def counted(n: int, noun: str, plural: str = "") -> str:
    """``1 trial``, ``2 trials``: a count with its noun in the right number."""
    return f"{n} {noun if n == 1 else plural or noun + 's'}"


def mean_se(values: Sequence[float]) -> tuple[float, float]:
    """Mean and standard error of the mean (0 for fewer than two values; nan for none)."""
    x = np.asarray(values, dtype=np.float64)
    if x.size == 0:
        return math.nan, math.nan
    se = float(x.std(ddof=1) / math.sqrt(x.size)) if x.size > 1 else 0.0
    return float(x.mean()), se


def fmt_mean_se(values: Sequence[float], digits: int = 1, planned: int | None = None) -> str:
    """'2.1 ± 0.6', with '(n=7)' when fewer trials than planned have finished, '—' when none has;
    one trial has no standard error, so it is its value alone."""
    if len(values) == 0:
        return "—"
    m, se = mean_se(values)
    text = f"{m:.{digits}f} ± {se:.{digits}f}" if len(values) > 1 else f"{m:.{digits}f}"
    if planned is not None and len(values) < planned:
        text += f" (n={len(values)})"
    return text
