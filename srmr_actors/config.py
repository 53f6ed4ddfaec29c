"""Run configuration: one frozen dataclass shared by every engine and command (docs/DESIGN.md §7)."""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, fields, replace

from world import Shape, shape_from_spec
from world.lattice import SUPPORT_MODES, SUPPORT_RULES
from world.observation import n_observations

__all__ = ["RunConfig", "complete_stored", "same_setup", "LEARNERS", "AGREEING", "THETA_ROUNDS_DEFAULT", "ACTIVATIONS",
           "IN_PROCESS_ACTIVATIONS", "MODES", "ALPHA_SCHEDULES", "ALGORITHMS"]

LEARNERS = ("centralized", "local", "agree-reward", "agree-all")
ALGORITHMS = ("neighbors", "metropolis", "pairwise", "push-sum", "exact")
"""Agreement algorithms by name; their arithmetic and codes are in learning/agreement.py."""
ACTIVATIONS = ("sequential", "snapshot", "free")
IN_PROCESS_ACTIVATIONS = ACTIVATIONS[:2]
"""The turn models the in-process engine plays (free turns happen on wall-clock ticks: actors only)."""
MODES = ("sync", "async")
ALPHA_SCHEDULES = ("const", "inv")
#: the learners that agree with their lattice neighbours, and may mix theta with them after each update (docs/DESIGN.md §3)
AGREEING = ("agree-reward", "agree-all")
#: theta rounds per episode of a theta-mixing learner unless the config says otherwise
THETA_ROUNDS_DEFAULT = 1
#: what a stored config that lacks a field ran with (the field came later; its default may differ)
_BEFORE_FIELD = {"theta_rounds": 0}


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
    episodes: int = 20000
    """Learning episodes in total (over all growth stages)."""
    steps: int = 50
    """Timesteps per episode (T)."""
    learner: str = "centralized"
    """centralized | local | agree-reward | agree-all (docs/DESIGN.md §3)."""
    agreement: str = "metropolis"
    """Agreement algorithm for the agree-* learners (docs/DESIGN.md §4)."""
    rounds: int = 10
    """Agreement rounds K per episode."""
    theta_rounds: int | None = None
    """theta mixing: agreement rounds M on theta after each update (agree-reward, agree-all); None: the
    learner's default (THETA_ROUNDS_DEFAULT for those two, 0 for the others)."""
    mode: str = "sync"
    """Agreement mode: sync (round barrier) or async."""
    staleness: int = 2
    """async agreement: a module may update with neighbour values up to this many rounds old."""
    agree_time: float = 0.0
    """Stop agreeing after this many seconds (0: no time budget)."""
    agree_eps: float = 0.0
    """Stop agreeing once a round changes the reward estimate by less than this (0: never early)."""
    agree_loss: float = 0.0
    """In-process engine: the chance that a module's agreement message of a round reaches none of its
    neighbours; push-sum then runs as robust push-sum (over Zenoh the shim's loss does this)."""
    activation: str = "sequential"
    """Turn model of the actor engine: sequential, snapshot or free."""
    alpha: float = 0.002
    """GAPS learning rate."""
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

        need(self.episodes >= 1, f"episodes {self.episodes}: need at least 1")
        need(self.steps >= 1, f"steps {self.steps}: need at least 1")
        need(self.learner in LEARNERS, f"learner {self.learner!r}: use one of {', '.join(LEARNERS)}")
        need(self.agreement in ALGORITHMS, f"agreement {self.agreement!r}: use one of {', '.join(ALGORITHMS)}")
        need(self.rounds >= 0, f"rounds {self.rounds}: need 0 or more")
        if self.theta_rounds is None:
            object.__setattr__(self, "theta_rounds", THETA_ROUNDS_DEFAULT if self.learner in AGREEING else 0)
        need(isinstance(self.theta_rounds, int) and self.theta_rounds >= 0,
             f"theta rounds {self.theta_rounds}: need 0 or more")
        need(self.theta_rounds == 0 or self.learner in AGREEING,
             f"theta rounds {self.theta_rounds}: theta mixing is for {' and '.join(AGREEING)}, "
             f"not {self.learner}")
        need(self.mode in MODES, f"mode {self.mode!r}: use sync or async")
        need(self.staleness >= 0, f"staleness {self.staleness}: need 0 or more rounds")
        need(self.agree_time >= 0 and self.agree_eps >= 0, "agree time budget and epsilon must be 0 or more")
        need(0 <= self.agree_loss < 1, f"agree loss {self.agree_loss}: a probability in [0, 1)")
        need(not self.agree_loss or (self.agreement == "push-sum" and self.learner in AGREEING and not self.agree_eps),
             f"agree loss {self.agree_loss}: lost messages are modelled for push-sum agreement of "
             f"{' and '.join(AGREEING)}, without an epsilon stop")
        need(self.activation in ACTIVATIONS, f"activation {self.activation!r}: use one of {', '.join(ACTIVATIONS)}")
        need(self.alpha > 0, f"alpha {self.alpha}: must be positive")
        need(self.alpha_schedule in ALPHA_SCHEDULES, f"alpha schedule {self.alpha_schedule!r}: use const or inv")
        need(self.alpha_tau > 0, f"alpha tau {self.alpha_tau}: must be positive")
        need(self.support in SUPPORT_MODES, f"support {self.support!r}: use one of {', '.join(SUPPORT_MODES)}")
        need(self.support_rule in SUPPORT_RULES,
             f"support rule {self.support_rule!r}: use one of {', '.join(SUPPORT_RULES)}")
        need(self.seed >= 0, f"seed {self.seed}: must be 0 or more")
        stages = self.stages  # parses shape and growth, raising on bad specs
        need(sum(e for _, e in stages[:-1]) < self.episodes,
             f"growth stages use {sum(e for _, e in stages[:-1])} episodes, not fewer than the {self.episodes} in all")

    @property
    def n_obs(self) -> int:
        """Observation count: 256 Moore patterns, doubled by the support bit."""
        return n_observations(self.support)

    @property
    def final_shape(self) -> Shape:
        return shape_from_spec(self.shape)

    @property
    def stages(self) -> list[tuple[Shape, int]]:
        """(shape, episodes) per growth stage, the final shape taking the remaining episodes."""
        out: list[tuple[Shape, int]] = []
        if self.growth.strip():
            for part in self.growth.split(","):
                spec, sep, count = part.strip().rpartition(":")
                if not sep or not count.isdigit() or int(count) < 1:
                    raise ValueError(f"growth stage {part!r}: write SHAPE:EPISODES, e.g. 2x2:1000")
                out.append((shape_from_spec(spec), int(count)))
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
        for name, value in data.items():
            want = type(known[name].default) if known[name].default is not None else int  # None: learner's default
            if value is None and known[name].default is None:
                continue
            ok = isinstance(value, want) and not (want is int and isinstance(value, bool))
            if want is float:
                ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
            if not ok:
                raise ValueError(f"config field {name!r} is {value!r} ({type(value).__name__}); "
                                 f"expected a {'finite ' if want is float else ''}{want.__name__}")
        return cls(**data)
