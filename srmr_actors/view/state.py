"""What a viewer knows of a run, built from the messages it receives (pure: no I/O, no clocks).

Fed the world's frames, its control messages (episode start and end, with the global reward) and
the modules' agreement messages; read as JSON-ready snapshots by the page. Episodes are counted
from 1 here, as in metrics.csv (the wire's ``ep`` + 1).
"""

from __future__ import annotations

from typing import Any

from srmr_actors.transport.codec import I32_ARRAY, WORLD, Field, Message, Reject, Schema, decode
from srmr_actors.transport.messages import AGREE, CTL

__all__ = ["FRAME", "ViewState", "disagreement"]

FRAME = Schema({"pos": Field(I32_ARRAY), "terrain": Field(I32_ARRAY)})
"""A live-view frame: the module cells and the terrain, flat (x, y) pairs."""

_ANY_MODULE = range(WORLD, 1 << 20)
_LIMITS = {"n_modules": 1 << 20}
"""A viewer does not know the module count before the first frame; it reads only r, w and src."""

_KEPT_EPISODES = 3
"""Agreement rounds are kept for the last few episodes only."""


def disagreement(values: dict[int, dict[int, float]]) -> tuple[list[int], list[float]]:
    """(rounds, max - min over the modules of their estimate in that round), as trace.render computes it."""
    rounds = sorted(values)
    return rounds, [max(values[k].values()) - min(values[k].values()) for k in rounds]


class ViewState:
    """A run as seen by one viewer."""

    def __init__(self, run: str) -> None:
        self.run = run
        self.status = "waiting for the world's first frame"
        self.episode = 0
        """The episode shown, from 1 (0: none yet)."""
        self.t = 0
        self.pos: list[list[int]] = []
        self.terrain: list[list[int]] = []
        self.rewards: list[tuple[int, float]] = []
        """(episode, global reward) of every episode that ended while this viewer listened."""
        self.frames = 0
        self.over = ""
        """Why the run ended, once it has (the world's stop, or its service gone); what was shown stays."""
        self.rejected = 0
        """Messages that failed the receiver's checks (foreign or broken), ignored."""
        self.version = 0
        """Bumped on every change, so a page is sent only what is new."""
        self.rounds: int | None = None
        """K, from the world's episode start: rounds t < K agree on the reward, the later ones (theta
        mixing) carry no reward estimate. Agreement heard before the first start is not shown."""
        self._agree: dict[int, dict[int, dict[int, float]]] = {}

    def _decode(self, payload: bytes, schema: Schema) -> Message | None:
        """The message, or None for one this run did not send (checked as every receiver checks)."""
        try:
            return decode(payload, schema, run=self.run, senders=_ANY_MODULE, limits=_LIMITS)
        except Reject:
            self.rejected += 1
            return None

    def frame(self, payload: bytes) -> None:
        m = self._decode(payload, FRAME)
        if m is None:
            return
        self.episode, self.t = m.ep + 1, m.t
        self.pos = m.body["pos"].reshape(-1, 2).tolist()
        self.terrain = m.body["terrain"].reshape(-1, 2).tolist()
        self.frames += 1
        if not self.over:
            self.status = "running"
        self.version += 1

    def control(self, payload: bytes) -> None:
        m = self._decode(payload, CTL)
        if m is None:
            return
        if m.body["cmd"] == "start" and "rounds" in m.body:
            self.rounds = m.body["rounds"]
        elif m.body["cmd"] == "end" and "reward" in m.body:
            if not self.rewards or m.ep + 1 > self.rewards[-1][0]:
                self.rewards.append((m.ep + 1, m.body["reward"]))
        elif m.body["cmd"] == "stop":
            self.end(f"the world stopped it: {m.body.get('reason') or 'no reason given'}")
        self.version += 1

    def end(self, reason: str) -> None:
        """The run is over (the first reason stays); the last frame, rewards and agreement stay shown."""
        if not self.over:
            self.over = reason
            self.status = f"the run has ended ({reason}); the last state stays shown"
            self.version += 1

    def agreement(self, payload: bytes) -> None:
        m = self._decode(payload, AGREE)
        if m is None or self.rounds is None or m.t >= self.rounds or m.src < 0 or not m.body["w"]:
            return
        rounds = self._agree.setdefault(m.ep, {})
        rounds.setdefault(m.t, {})[m.src] = m.body["r"] / m.body["w"]
        for old in sorted(self._agree)[:-_KEPT_EPISODES]:
            del self._agree[old]
        self.version += 1

    def snapshot(self, rewards_from: int = 0) -> dict[str, Any]:
        """The page's view: the lattice now, rewards from index ``rewards_from`` on, and the
        disagreement per round of the last episode whose agreement is over (the one before the
        newest with agreement messages; the newest only while it is the first)."""
        agree: dict[str, Any] = {"episode": 0, "rounds": [], "disagreement": []}
        if self._agree:
            seen = sorted(self._agree)
            ep = seen[-2] if len(seen) > 1 else seen[-1]
            rounds, spread = disagreement(self._agree[ep])
            agree = {"episode": ep + 1, "rounds": rounds, "disagreement": spread}
        return {"mode": "live", "run": self.run, "status": self.status, "ended": bool(self.over),
                "episode": self.episode, "t": self.t,
                "n_modules": len(self.pos), "pos": self.pos, "terrain": self.terrain, "frames": self.frames,
                "rewards_from": rewards_from, "rewards": [list(r) for r in self.rewards[rewards_from:]],
                "agreement": agree}
