"""Driving the protocol without a network: every ask is answered at once (docs/DESIGN.md §6)."""

from __future__ import annotations

from collections.abc import Callable

from .world_episode import Ask, WorldEpisode

__all__ = ["play"]


def play(episode: WorldEpisode, answer: Callable[[Ask], int | None],
         send: Callable[[list[Ask]], None] | None = None) -> None:
    """Play ``episode``'s turns, answering each ask with ``answer(ask)`` (None: no answer, a NOP);
    ``send`` sees each batch first, as the world service would send it.

    Free activation is refused: its answers take effect in wall-clock arrival order."""
    if episode.timed:
        raise ValueError("free activation applies answers in their wall-clock arrival order at the world; "
                         "only sequential and snapshot activation can be played without a clock")
    while (asks := episode.next_asks()) is not None:
        if send is not None:
            send(asks)
        for ask in asks:
            a = answer(ask)
            if a is not None:
                episode.answer(ask.module, ask.t, a)
