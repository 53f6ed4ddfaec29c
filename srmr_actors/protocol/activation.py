"""Activation models: who is asked when, and in which order answers move the lattice (docs/DESIGN.md §2).

Each model is a strategy over an episode's :class:`Turns` (a :class:`~.world_episode.WorldEpisode`), interchangeable the way an
agent-based model swaps its scheduler. ``play`` is a generator: each item it yields is a batch of
observations to send; the driver sends them, lets answers come in (until the batch is answered or
its deadline passes, or for a ``timed`` model until the next wall-clock tick) and resumes it, which
applies the answers and makes the next batch.
"""

from __future__ import annotations

from collections.abc import Collection, Iterator
from typing import NamedTuple, Protocol

__all__ = ["ACTIVATIONS", "Activation", "Ask", "Free", "Sequential", "Snapshot", "Turns"]


class Ask(NamedTuple):
    """An observation message to send: module ``module``'s turn ``turn`` of timestep ``t``."""

    module: int
    t: int
    body: dict


class Turns(Protocol):
    """What a model needs of an episode (the protocol's ``WorldEpisode`` is one)."""

    steps: int
    alive: Collection[int]

    def draw_order(self) -> list[int]: ...
    def ask(self, t: int, ids: list[int], turns: list[int]) -> list[Ask]: ...
    def apply(self, ids: list[int]) -> None: ...
    def end_timestep(self) -> None: ...
    def take_arrived(self) -> list[int]: ...
    def forget_all(self) -> None: ...


class Activation:
    """A turn model; ``timed`` models end their batches on a clock, the others when answered."""

    timed = False

    def play(self, ep: Turns) -> Iterator[list[Ask]]:
        raise NotImplementedError


class Sequential(Activation):
    """One module at a time in the order drawn for the timestep; each sees the lattice at its turn.

    The thesis' synchronous turn-taking, and the in-process engine's semantics."""

    def play(self, ep: Turns) -> Iterator[list[Ask]]:
        for t in range(ep.steps):
            for turn, i in enumerate(ep.draw_order()):
                if i in ep.alive:
                    yield ep.ask(t, [i], [turn])
                    ep.apply([i])
            ep.end_timestep()


class Snapshot(Activation):
    """Everyone observes the start-of-step lattice; answers are applied in the drawn order, each
    re-checked for legality on the lattice as it is by then."""

    def play(self, ep: Turns) -> Iterator[list[Ask]]:
        for t in range(ep.steps):
            asked = [i for i in ep.draw_order() if i in ep.alive]
            yield ep.ask(t, asked, list(range(len(asked))))
            ep.apply(asked)
            ep.end_timestep()


class Free(Activation):
    """Modules act whenever their answer arrives: each wall-clock tick applies the answers that came
    in since the last one, in arrival order, and asks those modules again."""

    timed = True

    def play(self, ep: Turns) -> Iterator[list[Ask]]:
        first = sorted(ep.alive)
        asks = ep.ask(0, first, [0] * len(first))
        for tick in range(1, ep.steps + 1):
            yield asks
            arrived = ep.take_arrived()
            ep.apply(arrived)
            ep.end_timestep()
            again = [] if tick == ep.steps else [(turn, i) for turn, i in enumerate(arrived) if i in ep.alive]
            asks = ep.ask(tick, [i for _, i in again], [turn for turn, _ in again])
        ep.forget_all()


ACTIVATIONS: dict[str, Activation] = {"sequential": Sequential(), "snapshot": Snapshot(), "free": Free()}
"""The models by their ``--activation`` name."""
