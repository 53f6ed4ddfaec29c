"""Run configuration: one frozen dataclass shared by every engine and command (docs/DESIGN.md §7)."""

from __future__ import annotations

import json
import math
import numbers
import re
from dataclasses import asdict, dataclass, fields, replace

import numpy as np

from world import Shape, shape_from_spec
from world.lattice import SUPPORT_MODES, SUPPORT_RULES
from world.observation import n_observations

__all__ = ["RunConfig", "complete_stored", "same_setup", "LEARNERS", "AGREEING", "THETA_ROUNDS_DEFAULT", "ACTIVATIONS",
           "IN_PROCESS_ACTIVATIONS", "MODES", "MODULE_COUNTS", "ALPHA_SCHEDULES", "ALGORITHMS", "MAX_MODULES",
           "ACTOR_MAX_MODULES", "BARRIER_PER_MODULE_S", "MAX_EPISODES", "MAX_STEPS", "MAX_ROUNDS", "MAX_ALPHA", "MAX_PROCS", "check_procs", "check_types",
           "Delay", "ExpDelay", "FixedDelay", "UniformDelay", "parse_delay"]

LEARNERS = ("centralized", "local", "agree-reward", "agree-all")
ALGORITHMS = ("neighbors", "metropolis", "pairwise", "push-sum", "exact")
"""Agreement algorithms by name; their arithmetic and codes are in learning/agreement.py."""
ACTIVATIONS = ("sequential", "snapshot", "free")
IN_PROCESS_ACTIVATIONS = ACTIVATIONS[:2]
"""The turn models the in-process engine plays (free turns happen on wall-clock ticks: actors only)."""
MODES = ("sync", "async")
MODULE_COUNTS = ("given", "agreed")
COUNT_KEEPING = ("metropolis", "pairwise")
"""Agreement whose synchronous rounds keep the sum of the values (symmetric weights): the count shares
of ``module_count = agreed`` sum to 1 in every episode, so each tends to 1/N."""
ROUND_DEADLINE_S = 2.0
"""How long a module waits for its neighbours' values of a round before it mixes what it has
(the actors' default round deadline, and async agreement's in virtual seconds)."""
ALPHA_SCHEDULES = ("const", "inv")
#: the learners that agree with their lattice neighbours, and may mix theta with them after each update (docs/DESIGN.md §3)
AGREEING = ("agree-reward", "agree-all")
#: theta rounds per episode of a theta-mixing learner unless the config says otherwise
THETA_ROUNDS_DEFAULT = 1
#: what a stored config that lacks a field ran with (the field came later; its default may differ)
_BEFORE_FIELD = {"theta_rounds": 0}
#: size limits of a config, far above real work (the thesis' robots have 15 to 20 modules, T = 50, 100,000
#: episodes) and below what would run for hours before its first episode ends or fill the memory
MAX_MODULES = 10_000
"""Modules of a shape or growth stage (the in-process engine plays about 5 episodes a second at 10,000)."""
BARRIER_PER_MODULE_S = 0.06
"""Seconds per module an end-of-episode barrier may take before any is measured (the world service,
the bench's skeleton): three times what a 1,000-module robot's agreement and update took on 2 cores
(17-19 s an episode, snapshot turns, 4 processes)."""
ACTOR_MAX_MODULES = 1_000
"""Modules of an actor run: one asyncio actor and its agreement messages per module; on 2 cores 1,000
modules (40x25, snapshot turns, 4 processes) play an episode in about 20 s, 17-19 s of it agreement."""
MAX_EPISODES = 10_000_000
MAX_STEPS = 10_000
MAX_ROUNDS = 10_000
"""Agreement rounds, theta rounds and staleness per episode."""
MAX_ALPHA = 1000.0
"""Largest learning rate: one step of a larger one already makes the softmax a hard choice."""
MAX_PROCS = 256
"""Processes of a run's trials or module actors."""


def check_procs(procs: object, what: str = "processes") -> int:
    """A process count, 1 to MAX_PROCS, or ValueError: one rule for trials and module processes."""
    if isinstance(procs, bool) or not isinstance(procs, numbers.Integral) or not 1 <= procs <= MAX_PROCS:
        raise ValueError(f"procs {procs!r}: need a whole number of {what}, 1 to {MAX_PROCS}")
    return int(procs)


def check_types(obj: object) -> None:
    """Refuse (ValueError) a dataclass field whose value is not of its default's kind: a whole number for
    an int, a finite number for a float (no nan or inf); numpy numbers become Python ones, as JSON needs."""
    for f in fields(obj):
        value, default = getattr(obj, f.name), f.default
        if value is None and default is None:  # None: a default that depends on other fields
            continue
        want = int if default is None else type(default)
        if want is int:
            ok = isinstance(value, numbers.Integral) and not isinstance(value, bool)
        elif want is float:
            ok = isinstance(value, numbers.Real) and not isinstance(value, bool) and math.isfinite(value)
        else:
            ok = isinstance(value, want)
        if not ok:
            kind = {int: "a whole number", float: "a finite number"}.get(want, f"a {want.__name__}")
            raise ValueError(f"{f.name.replace('_', '-')} {value!r}: need {kind}")
        if want is int or (want is float and not isinstance(value, (int, float))):
            object.__setattr__(obj, f.name, want(value))


def _sized_shape(spec: str) -> Shape:
    """The shape ``spec`` names, refused before it is built if it has more than MAX_MODULES modules."""
    rect = re.fullmatch(r"\s*(\d+)x(\d+)\s*", spec)
    n = int(rect[1]) * int(rect[2]) if rect else spec.count("#")
    if n > MAX_MODULES:
        raise ValueError(f"shape {spec.strip()[:40]!r} has {n:,} modules; srmr takes at most {MAX_MODULES:,}")
    return shape_from_spec(spec)


def complete_stored(data: dict) -> dict:
    """A config stored before some field existed, with that field set to what such runs did."""
    return {**_BEFORE_FIELD, **data}


def same_setup(stored: dict, wanted: dict) -> bool:
    """Equal setups (dicts with a ``config`` entry), their configs compared as RunConfig: one stored
    before a field existed still matches a config that leaves that field at its default."""
    try:
        same = RunConfig.from_dict(stored["config"]) == RunConfig.from_dict(wanted["config"])
    except (KeyError, TypeError, ValueError):
        return False
    return same and {k: v for k, v in stored.items() if k != "config"} == \
        {k: v for k, v in wanted.items() if k != "config"}


@dataclass(frozen=True)
class RunConfig:
    """Everything that decides what a run computes; written beside every result."""

    shape: str = "5x3"
    """Initial shape: WxH, or ASCII art ('#' module, '.' empty, 'X' terrain; bottom line y = 0)."""
    episodes: int = 200
    """Learning episodes in total (over all growth stages); the default is the quick start's run
    (a minute or two over Zenoh), the results pages learn for 20,000 to 100,000."""
    steps: int = 50
    """Timesteps per episode (T)."""
    learner: str = "agree-all"
    """centralized | local | agree-reward | agree-all (docs/DESIGN.md §3); the default is one both
    engines run; with theta mixing it is indistinguishable from centralized at n = 10 (docs/AGREEMENT.md)."""
    agreement: str = "metropolis"
    """Agreement algorithm for the agree-* learners (docs/DESIGN.md §4)."""
    rounds: int = 10
    """Agreement rounds K per episode."""
    theta_rounds: int | None = None
    """theta mixing: agreement rounds M on theta after each update (agree-reward, agree-all); None: the
    learner's default (THETA_ROUNDS_DEFAULT for those two, 0 for the others)."""
    module_count: str = "given"
    """agree-all's N in its step alpha * R * N: given (the world service's live module count) or agreed
    (each module's own estimate, by agreement on a one-hot count share carried between episodes;
    docs/DESIGN.md §3)."""
    mode: str = "sync"
    """Agreement mode: sync (round barrier) or async."""
    staleness: int = 2
    """async agreement: a module may update with neighbour values up to this many rounds old."""
    agree_time: float = 0.0
    """Stop agreeing after this many seconds (0: no time budget)."""
    agree_eps: float = 0.0
    """Stop agreeing once a round changes the reward estimate by less than this (0: never early)."""
    agree_loss: float = 0.0
    """In-process engine: the chance that an agreement message is lost. Sync mode: a module's message
    of a round reaches none of its neighbours, and push-sum runs as robust push-sum; async mode: each
    link loses each message on its own (over Zenoh the shim's loss does this)."""
    agree_delay: str = "0"
    """In-process async mode: each agreement message's delay in virtual seconds, a distribution as the
    shim's --delay (0, 2ms, uniform:1ms:5ms, exp:2ms), drawn per link (over Zenoh the shim delays)."""
    round_time: str = "1ms"
    """In-process async mode: each module's compute time per agreement round, in virtual seconds, a
    distribution like agree_delay. Not 0 by default: with no compute time only the ratios of delays
    decide the order of events, so every delay scale would give the same run."""
    activation: str = "sequential"
    """Turn model of the actor engine: sequential, snapshot or free."""
    alpha: float = 0.002
    """GAPS learning rate; the default has the highest mean of docs/LEARNING.md's sweep at 20,000 episodes
    (ahead of 0.0005 and 0.05 at n = 5, indistinguishable from 0.01), the rate of every result there."""
    alpha_schedule: str = "const"
    """const, or inv: alpha / (1 + episode / alpha_tau)."""
    alpha_tau: float = 10000.0
    """Episodes over which the inv schedule halves the rate."""
    prescreen: bool = True
    """Sample over the legal actions only (the world's mask)."""
    support: str = "off"
    """Support signals: off, 1hop or multihop (extra observation bit and a restriction)."""
    support_rule: str = "freeze"
    """freeze (a module lacking support only NOPs) or no-overhang (no move to an unsupported cell)."""
    growth: str = ""
    """Incremental growth: 'WxH:EPISODES,...' stages before the final shape; newcomers start from the current policy."""
    seed: int = 0
    """Run seed: every random stream derives from it."""

    def __post_init__(self) -> None:
        def need(ok: bool, msg: str) -> None:
            if not ok:
                raise ValueError(msg)

        check_types(self)
        need(1 <= self.episodes <= MAX_EPISODES, f"episodes {self.episodes}: need 1 to {MAX_EPISODES:,}")
        need(1 <= self.steps <= MAX_STEPS, f"steps {self.steps}: need 1 to {MAX_STEPS:,}")
        need(self.learner in LEARNERS, f"learner {self.learner!r}: use one of {', '.join(LEARNERS)}")
        need(self.agreement in ALGORITHMS, f"agreement {self.agreement!r}: use one of {', '.join(ALGORITHMS)}")
        need(0 <= self.rounds <= MAX_ROUNDS, f"rounds {self.rounds}: need 0 to {MAX_ROUNDS:,}")
        if self.theta_rounds is None:
            object.__setattr__(self, "theta_rounds", THETA_ROUNDS_DEFAULT if self.learner in AGREEING else 0)
        need(0 <= self.theta_rounds <= MAX_ROUNDS,
             f"theta rounds {self.theta_rounds}: need 0 to {MAX_ROUNDS:,}")
        need(self.theta_rounds == 0 or self.learner in AGREEING,
             f"theta rounds {self.theta_rounds}: theta mixing is for {' and '.join(AGREEING)}, "
             f"not {self.learner}")
        need(self.mode in MODES, f"mode {self.mode!r}: use sync or async")
        need(self.module_count in MODULE_COUNTS,
             f"module count {self.module_count!r}: use {' or '.join(MODULE_COUNTS)}")
        need(self.module_count == "given" or (self.learner == "agree-all" and self.mode == "sync" and
                                              self.agreement in COUNT_KEEPING and not self.agree_eps and
                                              not self.agree_time),
             f"module count agreed: built for agree-all with synchronous {' or '.join(COUNT_KEEPING)} agreement "
             "running all its rounds (no epsilon stop or time budget), which keeps the sum of the count shares")
        need(0 <= self.staleness <= MAX_ROUNDS,
             f"staleness {self.staleness}: need 0 to {MAX_ROUNDS:,} rounds")
        need(self.agree_time >= 0, f"agree-time {self.agree_time}: need 0 or more seconds")
        need(self.agree_eps >= 0, f"agree-eps {self.agree_eps}: need 0 or more")
        need(0 <= self.agree_loss < 1, f"agree loss {self.agree_loss}: a probability in [0, 1)")
        need(not self.agree_loss or self.mode == "async" or
             (self.agreement == "push-sum" and self.learner in AGREEING and not self.agree_eps),
             f"agree loss {self.agree_loss}: in sync mode lost messages are modelled for push-sum agreement "
             f"of {' and '.join(AGREEING)}, without an epsilon stop")
        need(not self.agree_loss or self.learner in AGREEING,
             f"agree loss {self.agree_loss}: only {' and '.join(AGREEING)} send agreement messages")
        parse_delay(self.round_time)
        parse_delay(self.agree_delay)
        need(self.agree_delay == "0" or self.mode == "async",
             f"agree delay {self.agree_delay!r}: delays in virtual time are for async mode (--mode async)")
        need(self.activation in ACTIVATIONS, f"activation {self.activation!r}: use one of {', '.join(ACTIVATIONS)}")
        need(0 < self.alpha <= MAX_ALPHA, f"alpha {self.alpha}: need a rate above 0, at most {MAX_ALPHA:g}")
        need(self.alpha_schedule in ALPHA_SCHEDULES, f"alpha schedule {self.alpha_schedule!r}: use const or inv")
        need(self.alpha_tau > 0, f"alpha tau {self.alpha_tau}: must be positive")
        need(self.support in SUPPORT_MODES, f"support {self.support!r}: use one of {', '.join(SUPPORT_MODES)}")
        need(self.support_rule in SUPPORT_RULES,
             f"support rule {self.support_rule!r}: use one of {', '.join(SUPPORT_RULES)}")
        need(0 <= self.seed < 2**63, f"seed {self.seed}: need 0 to 2**63 - 1")
        stages = self.stages  # parses shape and growth, raising on bad specs
        need(sum(e for _, e in stages[:-1]) < self.episodes,
             f"growth stages use {sum(e for _, e in stages[:-1])} episodes, not fewer than the {self.episodes} in all")

    @property
    def n_obs(self) -> int:
        """Observation count: 256 Moore patterns, doubled by the support bit."""
        return n_observations(self.support)

    @property
    def final_shape(self) -> Shape:
        return _sized_shape(self.shape)

    @property
    def stages(self) -> list[tuple[Shape, int]]:
        """(shape, episodes) per growth stage, the final shape taking the remaining episodes."""
        out: list[tuple[Shape, int]] = []
        if self.growth.strip():
            for part in self.growth.split(","):
                spec, sep, count = part.strip().rpartition(":")
                if not sep or not count.isdigit() or int(count) < 1:
                    raise ValueError(f"growth stage {part!r}: write SHAPE:EPISODES, e.g. 2x2:1000")
                out.append((_sized_shape(spec), int(count)))
        final = self.final_shape
        for shape, _ in out:
            if shape.n > final.n:
                raise ValueError(f"growth stage {shape.name} has {shape.n} modules, more than the final {final.n}")
        out.append((final, self.episodes - sum(e for _, e in out)))
        return out

    @property
    def n_modules(self) -> int:
        return self.final_shape.n

    def alpha_at(self, episode: int) -> float:
        if self.alpha_schedule == "inv":
            return self.alpha / (1.0 + episode / self.alpha_tau)
        return self.alpha

    def replace(self, **changes: object) -> "RunConfig":
        """A copy with ``changes``; a new learner brings its own default theta rounds unless they are given."""
        if changes.get("learner", self.learner) != self.learner:
            changes.setdefault("theta_rounds", None)
        return replace(self, **changes)

    def to_dict(self) -> dict:
        return asdict(self)

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2, sort_keys=True)

    @classmethod
    def from_dict(cls, data: dict) -> "RunConfig":
        """A stored config; a field it lacks takes the value runs had before the field existed."""
        data = complete_stored(data)
        known = {f.name: f for f in fields(cls)}
        unknown = set(data) - set(known)
        if unknown:
            raise ValueError(f"config has unknown fields {sorted(unknown)}")
        return cls(**data)  # __post_init__ checks every field's type and range


# -- delay distributions: the shim's --delay over Zenoh, and --delay and --round-time in virtual time --

DELAY_FIXED, DELAY_UNIFORM, DELAY_EXP, DELAY_QUANTILES = 0, 1, 2, 3
"""Kinds of a delay's ``code`` (kind, a, b), as the compiled virtual-time engine takes them (with the
delay's ``table`` of quantiles beside, empty but for a measured distribution)."""
MAX_QUANTILES = 101
"""Quantiles a measured delay distribution may give (every percent)."""
_NO_TABLE = np.zeros(0)
_UNITS = {"s": 1.0, "ms": 1e-3, "us": 1e-6}
_DURATION = re.compile(r"(\d+(?:\.\d*)?|\.\d+)(s|ms|us)")
_SPEC_HELP = ("use 0, a duration like 2ms, 500us or 1.5s, uniform:LOW:HIGH, exp:MEAN or quantiles:Q0,...,Qm "
              "(a measured distribution, as srmr trace timing prints it)")


class _Parametric:
    """A delay its ``code`` describes whole: no table of quantiles."""

    @property
    def table(self) -> np.ndarray:
        return _NO_TABLE


@dataclass(frozen=True)
class FixedDelay(_Parametric):
    """The same delay for every message."""

    seconds: float

    @property
    def mean_s(self) -> float:
        return self.seconds

    @property
    def code(self) -> tuple[int, float, float]:
        return DELAY_FIXED, self.seconds, 0.0

    def sample(self, rng: np.random.Generator) -> float:
        """Return the fixed delay; draws nothing."""
        return self.seconds


@dataclass(frozen=True)
class UniformDelay(_Parametric):
    """A delay drawn uniformly from [low, high]."""

    low: float
    high: float

    @property
    def mean_s(self) -> float:
        return (self.low + self.high) / 2

    @property
    def code(self) -> tuple[int, float, float]:
        return DELAY_UNIFORM, self.low, self.high

    def sample(self, rng: np.random.Generator) -> float:
        """Draw one delay, in seconds."""
        return float(rng.uniform(self.low, self.high))


@dataclass(frozen=True)
class ExpDelay(_Parametric):
    """An exponentially distributed delay with the given mean (memoryless: heavy reordering)."""

    mean: float

    @property
    def mean_s(self) -> float:
        return self.mean

    @property
    def code(self) -> tuple[int, float, float]:
        return DELAY_EXP, self.mean, 0.0

    def sample(self, rng: np.random.Generator) -> float:
        """Draw one delay, in seconds."""
        return float(rng.exponential(self.mean))


@dataclass(frozen=True)
class QuantileDelay:
    """A measured distribution, by its quantiles at probabilities 0, 1/m, ..., 1 (``srmr trace timing``
    prints them for a traced run): a draw lies uniformly between two neighbouring quantiles."""

    quantiles: tuple[float, ...]

    @property
    def mean_s(self) -> float:
        q = self.quantiles  # m pieces, each as likely, each uniform: the mean of their midpoints
        return sum(a + b for a, b in zip(q, q[1:])) / (2 * (len(q) - 1))

    @property
    def code(self) -> tuple[int, float, float]:
        return DELAY_QUANTILES, 0.0, 0.0

    @property
    def table(self) -> np.ndarray:
        return np.array(self.quantiles)

    def sample(self, rng: np.random.Generator) -> float:
        """Draw one delay, in seconds (the interpolation of ``streams.sample_delay``)."""
        q, m = self.quantiles, len(self.quantiles) - 1
        x = rng.random() * m
        i = min(int(x), m - 1)
        return q[i] + (q[i + 1] - q[i]) * (x - i)


Delay = FixedDelay | UniformDelay | ExpDelay | QuantileDelay


def _duration(text: str, spec: str) -> float:
    match = _DURATION.fullmatch(text)
    if match is None:
        raise ValueError(f"delay {spec!r}: {text!r} is not a duration; {_SPEC_HELP}")
    return float(match.group(1)) * _UNITS[match.group(2)]


def parse_delay(spec: str) -> Delay:
    """Parse a ``--delay`` flag: ``0``, ``2ms``, ``500us``, ``1.5s``, ``uniform:1ms:5ms``, ``exp:2ms``."""
    if not isinstance(spec, str):
        raise TypeError(f"delay spec {spec!r} must be a str; {_SPEC_HELP}")
    parts = spec.strip().split(":")
    if parts == ["0"]:
        return FixedDelay(0.0)
    if len(parts) == 1:
        return FixedDelay(_duration(parts[0], spec))
    if parts[0] == "uniform" and len(parts) == 3:
        low, high = _duration(parts[1], spec), _duration(parts[2], spec)
        if low > high:
            raise ValueError(f"delay {spec!r}: LOW must not exceed HIGH")
        return UniformDelay(low, high)
    if parts[0] == "exp" and len(parts) == 2:
        mean = _duration(parts[1], spec)
        if mean <= 0:
            raise ValueError(f"delay {spec!r}: the mean of exp must be positive")
        return ExpDelay(mean)
    if parts[0] == "quantiles" and len(parts) == 2:
        qs = tuple(_duration(q, spec) for q in parts[1].split(","))
        if not 2 <= len(qs) <= MAX_QUANTILES:
            raise ValueError(f"delay {spec!r}: give 2 to {MAX_QUANTILES} quantiles")
        if any(b < a for a, b in zip(qs, qs[1:])):
            raise ValueError(f"delay {spec!r}: quantiles must not decrease")
        return QuantileDelay(qs)
    raise ValueError(f"delay {spec!r} is invalid; {_SPEC_HELP}")
