"""Why a received message is refused: the one exception every receiver's check raises (docs/DESIGN.md §5).

It lives with the protocol, below the wire codec, because the protocol's objects refuse what does not
fit an episode (a turn not awaited, a round out of range) with the same kinds the codec uses."""

from __future__ import annotations

from typing import Literal, get_args

__all__ = ["REJECT_KINDS", "Reject", "RejectKind"]

RejectKind = Literal["oversized", "msgpack", "schema", "version", "run", "sender", "episode", "range", "replay"]
REJECT_KINDS: tuple[RejectKind, ...] = get_args(RejectKind)
"""Why a message was refused, in the order decode checks them (``replay``: :class:`SeqGuard`, after)."""


class Reject(ValueError):
    """A received payload that must be ignored; ``kind`` says which rule it broke."""

    def __init__(self, kind: RejectKind, detail: str) -> None:
        if kind not in REJECT_KINDS:
            raise ValueError(f"reject kind {kind!r} is unknown; use one of {REJECT_KINDS}")
        super().__init__(kind, detail)  # both in args, so a Reject pickles across processes
        self.kind: RejectKind = kind
        self.detail = detail

    def __str__(self) -> str:
        return f"{self.kind}: {self.detail}"
