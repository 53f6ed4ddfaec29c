"""How an actor run is wired and timed: what the network adds to a RunConfig (docs/DESIGN.md §5, §9)."""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, replace

from .transport.config import check_endpoints
from .transport.keys import check_run
from .transport.shim import parse_delay

__all__ = ["ActorOptions", "ON_DEATH"]

ON_DEATH = ("continue", "stop")


@dataclass(frozen=True)
class ActorOptions:
    """Endpoints, processes, deadlines and the delay/loss shim of one actor run."""

    run: str = "srmr"
    """Run id: every key lives under srmr/<run>/."""
    endpoint: str = "tcp/127.0.0.1:7447"
    """Where the world service listens; module processes connect to it (``srmr router``: where it listens)."""
    listen: str = ""
    """Where this process listens for the others (module processes: loopback, any port, if empty)."""
    router: str = ""
    """A router's endpoint: every process connects there only (a star) instead of meshing directly."""
    tls: str = ""
    """Directory of the run's certificates (srmr certs): TLS with mutual authentication and access control."""
    zenoh_config: str = ""
    """The user's own Zenoh config file (JSON5), laid under ours."""
    procs: int = 2
    """Module processes (module actors are spread over them as asyncio tasks)."""
    turn_deadline: float = 2.0
    """Seconds the world waits for an action before the turn becomes a NOP."""
    round_deadline: float = 2.0
    """Seconds a module waits for its neighbours' round values before using the latest it has."""
    barrier_deadline: float = 30.0
    """Seconds the world waits for every module's end-of-episode report."""
    startup_timeout: float = 60.0
    """Seconds to wait for every process to come up and mesh."""
    free_tick: float = 0.002
    """Wall-clock tick of the free activation model, seconds."""
    delay: str = "0"
    """Shim delay on agreement messages: 0, 2ms, uniform:1ms:5ms, exp:2ms."""
    loss: float = 0.0
    """Shim loss probability on agreement messages."""
    per_link: bool = False
    """Draw delays and losses per (sender, receiver key) link instead of globally."""
    on_death: str = "continue"
    """When a module dies: continue (its turns become NOP) or stop the run with a message."""
    checkpoint_every: int = 50
    """Episodes between metric checkpoints written by the world service."""

    def __post_init__(self) -> None:
        check_run(self.run)
        for name in ("endpoint", "listen", "router"):
            if getattr(self, name):
                check_endpoints(name, [getattr(self, name)], tls=bool(self.tls))
        if self.router and self.listen:
            raise ValueError(f"listen {self.listen}: with a router every process connects to it and listens "
                             "nowhere; drop --listen or --router")
        parse_delay(self.delay)
        if not 0.0 <= self.loss < 1.0:
            raise ValueError(f"loss {self.loss}: a probability in [0, 1)")
        if self.procs < 1:
            raise ValueError(f"procs {self.procs}: need at least 1 module process")
        if self.on_death not in ON_DEATH:
            raise ValueError(f"on-death {self.on_death!r}: use continue or stop")
        for name in ("turn_deadline", "round_deadline", "barrier_deadline", "startup_timeout", "free_tick"):
            if getattr(self, name) <= 0:
                raise ValueError(f"{name.replace('_', '-')} {getattr(self, name)}: must be positive")

    def replace(self, **changes: object) -> "ActorOptions":
        return replace(self, **changes)

    def to_dict(self) -> dict:
        return asdict(self)

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), sort_keys=True)
