"""How an actor run is wired and timed: what the network adds to a RunConfig (docs/DESIGN.md §5, §9)."""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, replace

from ..config import MAX_EPISODES, ROUND_DEADLINE_S, RunConfig, check_procs, check_types
from .config import check_endpoints
from .keys import check_run
from .messages import WireBounds
from .shim import parse_delay

__all__ = ["ActorOptions", "ON_DEATH"]

ON_DEATH = ("continue", "stop")
MAX_SECONDS = 86_400
"""Longest deadline, timeout, tick or shim delay: a day."""


@dataclass(frozen=True)
class ActorOptions:
    """Endpoints, processes, deadlines and the delay/loss shim of one actor run."""

    run: str = "srmr"
    """Run id: every key lives under srmr/<run>/ (the default of hand-started processes;
    launched runs take a fresh one, see :meth:`private`)."""
    endpoint: str = "tcp/127.0.0.1:7447"
    """Where the world service listens; module processes connect to it (default of hand-started
    processes; launched runs take a free port; ``srmr router``: where it listens)."""
    listen: str = ""
    """Where this process listens for the others (module processes: loopback, any port, if empty)."""
    router: str = ""
    """A router's endpoint: every process connects there only (a star) instead of meshing directly."""
    peers: tuple[str, ...] = ()
    """Other module processes' listen endpoints a module process connects to directly. A launched run
    gives every module process its own port and the earlier ones' endpoints, so the mesh forms without
    waiting on gossip (which now and then leaves two processes that start together unaware of each other)."""
    tls: str = ""
    """Directory of the run's certificates (srmr certs): TLS with mutual authentication and access control."""
    zenoh_config: str = ""
    """The user's own Zenoh config file (JSON5), laid under ours."""
    procs: int = 2
    """Module processes (module actors are spread over them; each steps its own in one task)."""
    turn_deadline: float = 2.0
    """Seconds the world waits for an action before the turn becomes a NOP."""
    round_deadline: float = ROUND_DEADLINE_S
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
    checkpoint_every: int = 10
    """Episodes between checkpoints (metrics, policies, the state a resume needs); each costs the
    new metrics rows and a few hundred KB of policies (docs/DESIGN.md §9)."""
    value_bound: float = 0.0
    """Largest |value| a reward or agreed value may have on the wire; 0: T, what a module can move in
    an episode (srmr agree sets the largest initial value)."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "peers", tuple(self.peers))  # JSON gives a list
        check_types(self)
        check_run(self.run)
        for name in ("endpoint", "listen", "router"):
            if getattr(self, name):
                check_endpoints(name, [getattr(self, name)], tls=bool(self.tls))
        check_endpoints("peers", self.peers, tls=bool(self.tls))
        if self.router and self.peers:
            raise ValueError("peers: with a router every process connects to it only")
        if self.router and self.listen:
            raise ValueError(f"listen {self.listen}: with a router every process connects to it and listens "
                             "nowhere; drop --listen or --router")
        shim = parse_delay(self.delay)
        if max(*shim.code[1:], *shim.table) > MAX_SECONDS:
            raise ValueError(f"delay {self.delay!r}: at most {MAX_SECONDS:,} s")
        if not 0.0 <= self.loss < 1.0:
            raise ValueError(f"loss {self.loss}: a probability in [0, 1)")
        check_procs(self.procs, "module processes")
        if not 1 <= self.checkpoint_every <= MAX_EPISODES:
            raise ValueError(f"checkpoint-every {self.checkpoint_every}: need 1 to {MAX_EPISODES:,} episodes")
        if self.on_death not in ON_DEATH:
            raise ValueError(f"on-death {self.on_death!r}: use continue or stop")
        if self.value_bound < 0:
            raise ValueError(f"value bound {self.value_bound}: need a finite number >= 0")
        for name in ("turn_deadline", "round_deadline", "barrier_deadline", "startup_timeout", "free_tick"):
            if not 0 < getattr(self, name) <= MAX_SECONDS:
                raise ValueError(f"{name.replace('_', '-')} {getattr(self, name)}: need seconds above 0, "
                                 f"at most {MAX_SECONDS:,}")

    def fresh(self) -> "ActorOptions":
        """These options under a fresh run id, on a free loopback port (docs/DESIGN.md §5)."""
        from .config import free_port
        from .private import fresh_run_id

        return self.replace(run=fresh_run_id(), endpoint=f"tcp/127.0.0.1:{free_port()}")

    @classmethod
    def private(cls, run: str | None = None, endpoint: str | None = None, **changes: object) -> "ActorOptions":
        """Options of a launched run: a fresh run id and a free loopback port unless given."""
        opts = cls(**changes).fresh()
        return opts.replace(run=run or opts.run, endpoint=endpoint or opts.endpoint)

    def wire_bounds(self, cfg: RunConfig) -> WireBounds:
        """The float ranges receivers of this run accept (transport/messages.py)."""
        return WireBounds(cfg.n_modules, cfg.steps, cfg.rounds, self.value_bound or float(cfg.steps),
                          cfg.agreement == "push-sum",
                          theta_bound=cfg.episodes * cfg.alpha * cfg.steps * cfg.steps * cfg.n_modules)

    def replace(self, **changes: object) -> "ActorOptions":
        return replace(self, **changes)

    def to_dict(self) -> dict:
        """The options as JSON holds them (``peers`` a list)."""
        return {**asdict(self), "peers": list(self.peers)}

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), sort_keys=True)
