"""Seeded delay/loss shim (docs/DESIGN.md §5): asynchrony beyond the tens of microseconds loopback gives.

Each message gets a delay (fixed, uniform, exponential or a measured distribution) and is dropped with probability
``loss``. Every draw consumes the same random numbers whatever its outcome (one uniform for loss,
then the delay's own numbers), so changing ``loss`` does not shift the delays of the messages that
survive. With ``per_link`` every (src, dst) link has its own generator, derived from the shim's
SeedSequence and the link alone, so a link's fate does not depend on traffic elsewhere.
"""

from __future__ import annotations

import numpy as np

from ..config import Delay, ExpDelay, FixedDelay, QuantileDelay, UniformDelay, parse_delay

__all__ = ["Delay", "ExpDelay", "FixedDelay", "Link", "QuantileDelay", "Shim", "UniformDelay", "parse_delay"]

Link = tuple[int, int]
"""(src, dst) endpoints of a message, each WORLD (-1) or a module id."""

_LINK_TAG = 0x4C494E4B  # "LINK": keeps link seeds apart from SeedSequence.spawn() children


class Shim:
    """Draws each message's fate: a delay in seconds, or None when the message is lost."""

    def __init__(self, delay: Delay, loss: float, rng: np.random.Generator, per_link: bool) -> None:
        """``rng`` draws for every link, or with ``per_link`` only lends its SeedSequence."""
        if not isinstance(delay, (FixedDelay, UniformDelay, ExpDelay, QuantileDelay)):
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
