"""Sequence gap counting: every sender numbers its messages on a key from 0 without gaps (docs/DESIGN.md §5),
so any number a receiver never saw was lost (or sent before it listened)."""

from __future__ import annotations

from dataclasses import dataclass, field

__all__ = ["SeqTracker", "StreamGaps"]


@dataclass
class StreamGaps:
    """What one (key, sender) stream looked like to the receiver."""

    received: int = 0
    """Messages seen, duplicates included."""
    duplicates: int = 0
    """Messages whose seq had been seen before."""
    reordered: int = 0
    """Messages that arrived after one with a higher seq."""
    top: int = -1
    """Highest seq seen."""
    _next: int = 0
    """Lowest seq not yet seen."""
    _ahead: set[int] = field(default_factory=set)
    """Seen seqs above ``_next`` (only while something below them is missing)."""

    def add(self, seq: int) -> None:
        self.received += 1
        if seq < self._next or seq in self._ahead:
            self.duplicates += 1
            return
        if seq < self.top:
            self.reordered += 1
        self.top = max(self.top, seq)
        if seq == self._next:
            self._next += 1
            while self._next in self._ahead:
                self._ahead.discard(self._next)
                self._next += 1
        else:
            self._ahead.add(seq)

    @property
    def missing(self) -> int:
        """Seqs in 0..top never seen: losses, or messages sent before the receiver listened."""
        return self.top + 1 - (self.received - self.duplicates)

    def as_dict(self) -> dict[str, int]:
        return {"received": self.received, "missing": self.missing, "duplicates": self.duplicates,
                "reordered": self.reordered, "top": self.top}


class SeqTracker:
    """Gap counts per (key, sender); losses after a stream's last seen message cannot be seen."""

    def __init__(self) -> None:
        self._streams: dict[tuple[str, int], StreamGaps] = {}

    def add(self, key: str, src: int, seq: int) -> None:
        if isinstance(seq, bool) or not isinstance(seq, int) or seq < 0:
            raise ValueError(f"seq {seq!r} on {key!r} is invalid; sequence numbers are ints >= 0")
        stream = self._streams.get((key, src))
        if stream is None:
            stream = self._streams[(key, src)] = StreamGaps()
        stream.add(seq)

    @property
    def streams(self) -> dict[tuple[str, int], StreamGaps]:
        return dict(self._streams)

    @property
    def missing(self) -> int:
        """All missing seqs over every stream."""
        return sum(s.missing for s in self._streams.values())

    def report(self) -> dict[str, dict[str, int]]:
        """Per stream ``"<key> src=<src>"``: received, missing, duplicates, reordered, top seq."""
        return {f"{key} src={src}": s.as_dict() for (key, src), s in sorted(self._streams.items())}
