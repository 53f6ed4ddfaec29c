"""Zenoh access control that confines each role of a run to its own keys (docs/DESIGN.md §5).

One builder serves both ways a process proves who it is: the common name (CN) of its TLS
certificate (``--tls``), or its Zenoh username (user/password authentication, transport/auth.py).
Zenoh checks a message where it *enters* a process (ingress), against the identity of the link it
came in on, so every process of a run carries the same rules for every role, and a process with
valid credentials still cannot make anyone accept its puts on another role's keys. What each role
may put or declare a token on:

- ``world``: ``world/ctl``, ``world/turns``, every module's ``obs`` and ``reward``, the live view's frames; tokens
  ``alive/world`` and its config digest ``alive/config/<digest>``;
- ``modules-…`` (TLS: one per process, its own modules' keys) or ``modules`` (usernames: any
  module's): ``act``, ``acts``, ``agree`` and ``stats``; tokens ``alive/m/<id>``;
- ``replay``: every key of the run (it re-publishes a recorded run);
- ``router``: everything, since all it delivers comes from others; it applies the same rules
  on its own ingress, so in a star the check happens at the router;
- ``recorder`` / ``observer`` (also the live view's; and anything else with the run's credentials):
  nothing; it may only subscribe.

Everyone may subscribe to the run's keys and see which runs' worlds are there (so a module given
the wrong run id is told). With usernames only a listener learns who connected (Zenoh's
user/password check is one-way), so only the world, which accepts every link, applies these rules.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from . import keys
from .certs import Role, RunCerts
from .keys import MODULE_KINDS

__all__ = ["Grant", "access_control", "role_grants", "tls_access", "run_access", "USER_ROLES"]

_SUBSCRIBE = ["declare_subscriber", "declare_liveliness_subscriber", "liveliness_query"]
_ALL = ["put", "delete", "declare_subscriber", "query", "reply", "declare_queryable",
        "liveliness_token", "liveliness_query", "declare_liveliness_subscriber"]
_WORLD_PUTS = ("world/ctl", "world/turns", "m/*/obs", "m/*/reward", "@view/frame")
_WORLD_TOKENS = ("alive/world", "alive/config/*")
_MODULE_PUTS = tuple(kind for kind in MODULE_KINDS if kind not in ("obs", "reward"))

USER_ROLES = ("world", "modules", "observer")
"""The usernames of a run with user/password authentication."""


@dataclass(frozen=True)
class Grant:
    """What one role may do on the wire, and how its sessions are recognised."""

    name: str
    """Unique id of the role (the rules' and subjects' ids stem from it)."""
    cert_common_names: tuple[str, ...] = ()
    """Common names of its TLS certificates."""
    usernames: tuple[str, ...] = ()
    """Zenoh usernames of its sessions (transport/auth/usrpwd)."""
    puts: tuple[str, ...] = ()
    """Key expressions it may put on."""
    tokens: tuple[str, ...] = ()
    """Key expressions it may declare liveliness tokens on."""
    everything: bool = False
    """Every message on the run's keys (a router forwards what others sent)."""


def role_grants(role: Role, run: str) -> tuple[list[str], list[str]]:
    """(keys ``role`` may put on, keys it may hold liveliness tokens on) in run ``run``."""
    root = f"srmr/{run}"
    if role.ids:
        return ([f"{root}/m/{i}/{kind}" for i in role.ids for kind in _MODULE_PUTS],
                [f"{root}/alive/m/{i}" for i in role.ids])
    if role.name == "world":
        return [f"{root}/{k}" for k in _WORLD_PUTS], [f"{root}/{k}" for k in _WORLD_TOKENS]
    if role.name in ("replay", "router"):
        return [f"{root}/**"], [f"{root}/**"]
    if role.name == "modules":  # usernames: one role for every module process
        return [f"{root}/m/*/{kind}" for kind in _MODULE_PUTS], [f"{root}/alive/m/*"]
    return [], []


def access_control(grants: Sequence[Grant], run: str) -> dict:
    """The ``access_control`` section every process of run ``run`` uses: default deny, grants by role."""
    names = [g.name for g in grants]
    if len(set(names)) != len(names):
        raise ValueError(f"role names must be unique: {names}")
    rules: list[dict] = [
        {"id": "egress", "messages": _ALL, "flows": ["egress"], "permission": "allow",
         "key_exprs": ["**", f"srmr/{run}/@view/frame"]},  # '**' matches no '@' chunk
        {"id": "subscribe", "messages": _SUBSCRIBE, "flows": ["ingress"], "permission": "allow",
         "key_exprs": [f"srmr/{run}/**", f"srmr/{run}/@view/frame", keys.any_world()]},  # '**' matches no '@'
    ]
    subjects: list[dict] = [{"id": "run"}]
    policies: list[dict] = [{"rules": ["egress", "subscribe"], "subjects": ["run"]}]
    for grant in grants:
        granted = []
        if grant.everything:
            rules.append({"id": grant.name, "messages": _ALL, "flows": ["ingress"], "permission": "allow",
                          "key_exprs": [f"srmr/{run}/**"]})
            granted.append(grant.name)
        else:
            for kind, exprs in (("put", grant.puts), ("liveliness_token", grant.tokens)):
                if exprs:
                    rules.append({"id": f"{grant.name}-{kind}", "messages": [kind], "flows": ["ingress"],
                                  "permission": "allow", "key_exprs": list(exprs)})
                    granted.append(f"{grant.name}-{kind}")
        if not granted:
            continue
        # zenoh ANDs the properties inside one subject: one subject per kind of identity
        own = []
        if grant.cert_common_names:
            own.append({"id": grant.name, "cert_common_names": list(grant.cert_common_names)})
        if grant.usernames:
            own.append({"id": f"{grant.name}-users" if own else grant.name, "usernames": list(grant.usernames)})
        if not own:
            raise ValueError(f"role {grant.name!r} names no subject: give cert_common_names or usernames")
        subjects += own
        policies.append({"rules": granted, "subjects": [s["id"] for s in own]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects,
            "policies": policies}


def _grant(role: Role, run: str, **identity: tuple[str, ...]) -> Grant:
    puts, tokens = role_grants(role, run)
    return Grant(role.name, puts=tuple(puts), tokens=tuple(tokens), everything=role.name == "router", **identity)


def tls_access(certs: RunCerts, run: str) -> dict:
    """A TLS run's section: each role recognised by its certificate's common name."""
    return access_control([_grant(role, run, cert_common_names=(role.name,)) for role in certs.roles], run)


def run_access(run: str) -> dict:
    """A user/password run's section: each role recognised by its username."""
    return access_control([_grant(Role(name), run, usernames=(name,)) for name in USER_ROLES], run)
