"""Zenoh access control from a description of roles: who may publish and subscribe where.

A :class:`Role` names its subjects — Zenoh usernames (user/password authentication) or
certificate common names (TLS) — and the key expressions it may publish on and subscribe to.
:func:`access_control` turns roles into the ``access_control`` section of a zenoh config; every
process of a run carries the same section, so each refuses, on arrival, a ``put`` from a remote
whose role may not publish on that key (a module posing as the world on ``world/ctl``, say).
Anything not allowed is denied; a remote that matches no role can do nothing.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from . import keys

__all__ = ["Role", "access_control", "run_roles", "run_access", "ROLES"]

_DECLARE = ["declare_subscriber", "liveliness_token", "declare_liveliness_subscriber", "liveliness_query"]


@dataclass(frozen=True)
class Role:
    """A part of a run and what it may do on the wire."""

    name: str
    """Unique id of the role (also the rule and subject ids' stem)."""
    usernames: tuple[str, ...] = ()
    """Zenoh usernames of its sessions (transport/auth/usrpwd)."""
    cert_common_names: tuple[str, ...] = ()
    """Common names of its TLS certificates."""
    publish: tuple[str, ...] = ()
    """Key expressions it may put on."""
    subscribe: tuple[str, ...] = ()
    """Key expressions it may subscribe to (and hold or watch liveliness tokens on)."""

    def __post_init__(self) -> None:
        if not self.usernames and not self.cert_common_names:
            raise ValueError(f"role {self.name!r} names no subject: give usernames or cert_common_names")


def _subjects(role: Role) -> list[dict]:
    """One subject per identity kind: zenoh ANDs the properties inside a subject, so keep them apart."""
    out = []
    if role.usernames:
        out.append({"id": f"{role.name}-users", "usernames": list(role.usernames)})
    if role.cert_common_names:
        out.append({"id": f"{role.name}-certs", "cert_common_names": list(role.cert_common_names)})
    return out


def access_control(roles: Sequence[Role]) -> dict:
    """The ``access_control`` config section (zenoh 1.x) for ``roles``; default deny.

    Per role: ``put`` arriving from it (ingress) only on its ``publish`` keys; ``put`` sent to it
    (egress) and its subscriptions and liveliness declarations only on its ``subscribe`` keys.
    """
    names = [r.name for r in roles]
    if len(set(names)) != len(names):
        raise ValueError(f"role names must be unique: {names}")
    rules, subjects, policies = [], [], []
    for role in roles:
        own = []
        if role.publish:
            rules.append({"id": f"{role.name}-publish", "permission": "allow", "flows": ["ingress"],
                          "messages": ["put", "delete"], "key_exprs": list(role.publish)})
            own.append(f"{role.name}-publish")
        if role.subscribe:
            rules.append({"id": f"{role.name}-receive", "permission": "allow", "flows": ["egress"],
                          "messages": ["put", "delete"], "key_exprs": list(role.subscribe)})
            rules.append({"id": f"{role.name}-declare", "permission": "allow", "flows": ["ingress", "egress"],
                          "messages": _DECLARE, "key_exprs": list(role.subscribe)})
            own += [f"{role.name}-receive", f"{role.name}-declare"]
        role_subjects = _subjects(role)
        subjects += role_subjects
        if own:
            policies.append({"id": role.name, "rules": own, "subjects": [s["id"] for s in role_subjects]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects,
            "policies": policies}


ROLES = ("world", "modules", "observer")
"""The roles of a run: the world service, module processes, and watchers (launcher, recorder)."""


def run_roles(run: str, *, usernames: bool = True) -> list[Role]:
    """The roles of run ``run``: the world publishes world keys, module processes module keys,
    observers nothing; everyone may subscribe to the whole run, and see which runs' worlds are
    there (so a module given the wrong run id is told). Subjects are the role names as usernames
    (or, with ``usernames=False``, as certificate common names)."""
    everything = (keys.all_keys(run), keys.any_world())
    world_keys = (keys.world_ctl(run), *(keys.module_wildcard(run, k) for k in ("obs", "reward")))
    module_keys = tuple(keys.module_wildcard(run, k) for k in ("act", "agree", "stats"))
    publish = {"world": world_keys, "modules": module_keys, "observer": ()}

    def subject(name: str) -> dict:
        return {"usernames": (name,)} if usernames else {"cert_common_names": (name,)}

    return [Role(name, publish=publish[name], subscribe=everything, **subject(name)) for name in ROLES]


def run_access(run: str) -> dict:
    """The access control section every authenticated process of run ``run`` carries."""
    return access_control(run_roles(run))
