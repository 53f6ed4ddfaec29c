"""How one process of an actor run joins it: endpoints by topology and role, TLS identity, access control.

Two topologies (docs/DESIGN.md §5, docs/DEPLOY.md):

- **mesh** (no ``router``): the world listens on ``endpoint``; every other process connects to it
  and listens on ``listen`` (default: loopback, any port), where the others reach it directly
  once the world has gossiped its address. Across hosts, ``listen`` must be an address the other
  hosts can reach.
- **star** (``router`` given): every process, the world included, connects to the router as a
  Zenoh client and nothing else; the router forwards everything. ``listen`` has no use then.

With ``tls`` (a directory ``srmr certs`` made) every link is TLS with mutual authentication, the
process shows its role's certificate, and every process applies the run's access control
(transport/access.py).
"""

from __future__ import annotations

from collections.abc import Sequence

import zenoh

from .access import tls_access
from .auth import ObserverKey, Security
from .certs import Role, RunCerts, load_certs
from .config import Tls, lay_credentials, zenoh_config
from .options import ActorOptions

__all__ = ["nothing_heard", "role_of", "router_session_config", "session_config"]

Who = str | Sequence[int]
"""A service role's name (``world``, ``recorder``, ``replay``) or the module ids a process hosts."""


def role_of(certs: RunCerts, who: Who) -> Role:
    return certs.role(who) if isinstance(who, str) else certs.modules_role(who)


def _security(opts: ActorOptions, who: Who) -> dict:
    if not opts.tls:
        return {}
    certs = load_certs(opts.tls)
    cert, key = certs.files(role_of(certs, who))
    return {"tls": Tls(certs.ca, cert, key), "access": tls_access(certs, opts.run)}


def session_config(opts: ActorOptions, who: Who, *, listen: str = "", serve: bool | None = None,
                   secret: str | None = None, observer: ObserverKey | None = None) -> zenoh.Config:
    """The Zenoh config of ``who``'s session in the run ``opts`` describes.

    ``secret``: the run's secret (a launched run's, or ``--secret-file``): the session
    authenticates with Zenoh user/password under its role (transport/auth.py). ``observer``: only
    the observer's credential (a results directory's observer.key): the session is a client of the
    world (or the router), trying to reach it for ``opts.startup_timeout`` seconds, and listens nowhere.

    ``listen``: the endpoint of this session (the recorder's, for processes to bootstrap through);
    by default the process listens on ``opts.listen``. ``serve``: listen on ``opts.endpoint`` as the
    world does (default: only the world), not connect to it (a replay that others connect to).
    """
    own = [e for e in (listen or opts.listen,) if e]
    if observer is not None:
        if own:
            raise ValueError(f"listen {own[0]}: a session with the observer credential only connects")
        config = zenoh_config([], [opts.router or opts.endpoint], mode="client",
                              base=opts.zenoh_config or None, connect_timeout=opts.startup_timeout,
                              **_security(opts, who))
        lay_credentials(config, opts.zenoh_config, observer.apply)
        return config
    if opts.router:
        listen_on, connect, mode = [], [opts.router], "client"
    elif who == "world" if serve is None else serve:
        listen_on, connect, mode = [opts.listen or opts.endpoint], [], "peer"
    else:
        listen_on, connect, mode = own, [opts.endpoint, *opts.peers], "peer"
    config = zenoh_config(listen_on, connect, mode=mode, base=opts.zenoh_config or None,
                          connect_timeout=opts.startup_timeout, **_security(opts, who))
    if secret:
        security = Security(secret, _user_role(who), opts.run)
        lay_credentials(config, opts.zenoh_config, lambda c: security.apply(c, access=not opts.tls))
    return config


def nothing_heard(run: str, endpoint: str, seconds: float, looked_for: Sequence[str]) -> str:
    """The one line of a watcher (recorder, view) that heard nothing of its run."""
    return (f"heard nothing of run {run} at {endpoint} within {seconds:g} s (looked for "
            f"{', '.join(looked_for)}); is the run still going, and are this its endpoint and credential?")


def _user_role(who: Who) -> str:
    """The user/password role of ``who``: the world, module processes, or an observer (recorder, view)."""
    if not isinstance(who, str):
        return "modules"
    return "world" if who == "world" else "observer"


def router_session_config(opts: ActorOptions) -> zenoh.Config:
    """``srmr router``: router mode, listening on ``opts.endpoint`` (the address the others give as --router)."""
    return zenoh_config([opts.endpoint], [], mode="router", base=opts.zenoh_config or None,
                        **_security(opts, "router"))
