"""The world's side of the live view: one lattice frame per timestep on ``srmr/<run>/@view/frame``
(body schema ``state.FRAME``), built and sent only while a viewer subscribes (zenoh's matching status), so that a run nobody
watches pays one attribute read per timestep."""

from __future__ import annotations

import time

import numpy as np

from srmr_actors.transport import keys
from srmr_actors.transport.bus import Bus
from srmr_actors.transport.codec import WORLD, Header, encode
from world import Lattice

__all__ = ["FrameFeed"]


class FrameFeed:
    """Publishes (episode, timestep, module cells, terrain) frames while someone watches."""

    def __init__(self, bus: Bus, run: str, terrain: np.ndarray) -> None:
        self._run = run
        self._out = bus.watched_publisher(keys.view_frames(run))
        self._terrain = np.asarray(terrain, dtype=np.int32).reshape(-1, 2).ravel()
        self._seq = 0

    @property
    def watched(self) -> bool:
        """Whether a viewer subscribes now."""
        return self._out.matching

    @property
    def sent(self) -> int:
        """Frames sent so far."""
        return self._out.sent

    def show(self, ep: int, t: int, lattice: Lattice) -> None:
        """The lattice after timestep ``t`` of episode ``ep`` (t = 0: before the first), if watched;
        its cells are read only then."""
        if not self._out.matching:
            return
        body = {"pos": np.ascontiguousarray(lattice.positions, dtype=np.int32).ravel(), "terrain": self._terrain}
        self._out.put(encode(Header(self._run, ep, t, WORLD, self._seq, time.time_ns()), body))
        self._seq += 1
