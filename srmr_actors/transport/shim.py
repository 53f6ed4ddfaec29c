"""Seeded delay/loss shim (docs/DESIGN.md §5): asynchrony beyond the tens of microseconds loopback gives.

Each message gets a delay (fixed, uniform or exponential) and is dropped with probability
``loss``. Every draw consumes the same random numbers whatever its outcome (one uniform for loss,
then the delay's own numbers), so changing ``loss`` does not shift the delays of the messages that
survive. With ``per_link`` every (src, dst) link has its own generator, derived from the shim's
SeedSequence and the link alone, so a link's fate does not depend on traffic elsewhere.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

__all__ = ["Delay", "ExpDelay", "FixedDelay", "Link", "Shim", "UniformDelay", "parse_delay"]

Link = tuple[int, int]
"""(src, dst) endpoints of a message, each WORLD (-1) or a module id."""

_UNITS = {"s": 1.0, "ms": 1e-3, "us": 1e-6}
_DURATION = re.compile(r"(\d+(?:\.\d*)?|\.\d+)(s|ms|us)")
_LINK_TAG = 0x4C494E4B  # "LINK": keeps link seeds apart from SeedSequence.spawn() children
_SPEC_HELP = "use 0, a duration like 2ms, 500us or 1.5s, uniform:LOW:HIGH or exp:MEAN"


@dataclass(frozen=True)
class FixedDelay:
    """The same delay for every message."""

    seconds: float

    def sample(self, rng: np.random.Generator) -> float:
        """Return the fixed delay; draws nothing."""
        return self.seconds


@dataclass(frozen=True)
class UniformDelay:
    """A delay drawn uniformly from [low, high]."""

    low: float
    high: float

    def sample(self, rng: np.random.Generator) -> float:
        """Draw one delay, in seconds."""
        return float(rng.uniform(self.low, self.high))


@dataclass(frozen=True)
class ExpDelay:
    """An exponentially distributed delay with the given mean (memoryless: heavy reordering)."""

    mean: float

    def sample(self, rng: np.random.Generator) -> float:
        """Draw one delay, in seconds."""
        return float(rng.exponential(self.mean))


Delay = FixedDelay | UniformDelay | ExpDelay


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
    raise ValueError(f"delay {spec!r} is invalid; {_SPEC_HELP}")


class Shim:
    """Draws each message's fate: a delay in seconds, or None when the message is lost."""

    def __init__(self, delay: Delay, loss: float, rng: np.random.Generator, per_link: bool) -> None:
        """``rng`` draws for every link, or with ``per_link`` only lends its SeedSequence."""
        if not isinstance(delay, (FixedDelay, UniformDelay, ExpDelay)):
            raise TypeError(f"delay {delay!r} must come from parse_delay()")
        if not 0.0 <= loss <= 1.0:
            raise ValueError(f"loss={loss!r} is invalid; use a probability in [0, 1]")
        seed = rng.bit_generator.seed_seq
        if per_link and not isinstance(seed, np.random.SeedSequence):
            raise TypeError(
                "a per-link shim needs a Generator seeded from a SeedSequence, e.g. default_rng(ss)"
            )
        self._delay = delay
        self._loss = float(loss)
        self._rng = rng
        self._seed = seed if isinstance(seed, np.random.SeedSequence) and per_link else None
        self._per_link = per_link
        self._links: dict[Link, np.random.Generator] = {}

    @property
    def delay(self) -> Delay:
        """The delay distribution."""
        return self._delay

    @property
    def loss(self) -> float:
        """Drop probability per message."""
        return self._loss

    @property
    def per_link(self) -> bool:
        """Whether each link draws from its own generator."""
        return self._per_link

    def _link_rng(self, link: Link | None) -> np.random.Generator:
        rng = self._links.get(link) if link is not None else None
        if rng is not None:
            return rng
        if link is None or self._seed is None:
            raise ValueError("a per-link shim needs the message's (src, dst) link")
        if len(link) != 2 or any(
            isinstance(end, bool) or not isinstance(end, int) or end < -1 for end in link
        ):
            raise ValueError(f"link {link!r} is invalid; use (src, dst) ints >= -1 (-1 = world)")
        src, dst = link
        child = np.random.SeedSequence(
            self._seed.entropy,
            spawn_key=(*self._seed.spawn_key, _LINK_TAG, src + 1, dst + 1),
            pool_size=self._seed.pool_size,
        )
        rng = self._links[link] = np.random.default_rng(child)
        return rng

    def draw(self, link: Link | None = None) -> float | None:
        """Return this message's delay in seconds, or None if it is lost."""
        rng = self._link_rng(link) if self._per_link else self._rng
        lost = rng.random() < self._loss
        delay = self._delay.sample(rng)
        return None if lost else delay
