"""The modules' recorded answers to their turns: single ACT messages and the entries of batched ACTS
(docs/DESIGN.md §5, §6). Verify and render take a trace's answers from here, as the world took them."""

from __future__ import annotations

from collections.abc import Iterable
from typing import NamedTuple

from srmr_actors.transport.codec import Message

__all__ = ["Answer", "hosts", "recorded_answers"]


class Answer(NamedTuple):
    """One module's recorded answer to its turn of (ep, t)."""

    module: int
    ep: int
    t: int
    action: int
    host: int | None
    """The id naming the ``m/<host>/acts`` key it came on; None for a single ACT."""


def hosts(recs: Iterable[tuple[str, int | None, Message]]) -> dict[int, int]:
    """Module -> the host id its (last) ready report named, from (kind, key's module id, message)."""
    return {mid: m.body["host"] for kind, mid, m in recs if kind == "stats" and m.src == mid and "host" in m.body}


def recorded_answers(recs: Iterable[tuple[str, int | None, Message]]) -> list[Answer]:
    """Every answer the world would take, in recorded order, from (kind, key's module id, message):
    an ACT on its own module's key, and each entry of an ACTS whose module's ready report named that
    key's host (as the world checks)."""
    recs = [r for r in recs if r[0] in ("act", "acts", "stats")]
    host_of = hosts(recs)
    out = []
    for kind, mid, m in recs:
        if m.src != mid:
            continue
        if kind == "act":
            out.append(Answer(mid, m.ep, m.t, m.body["a"], None))
        elif kind == "acts":
            out += [Answer(i, m.ep, m.t, a, mid) for i, a in zip(m.body["mods"].tolist(), m.body["actions"].tolist())
                    if host_of.get(i) == mid]
    return out
