"""Zenoh access control that confines each role of a TLS run to its own keys (docs/DESIGN.md §5).

Zenoh checks a message where it *enters* a process (ingress), against the common name (CN) of the
certificate of the link it came in on. So every process of a run carries the same rules for every
role, and a module process holding a valid certificate still cannot make anyone accept its puts on
another module's keys or on the world's. What each role may put or declare a token on:

- ``world``: ``world/ctl``, every module's ``obs`` and ``reward``, the live view's frames; token
  ``alive/world``;
- ``modules-…``: its own modules' ``act``, ``agree`` and ``stats``; tokens ``alive/m/<id>``;
- ``replay``: every key of the run (it re-publishes a recorded run);
- ``router``: everything, since all it delivers comes from others; it applies the same rules
  on its own ingress, so in a star the check happens at the router;
- ``recorder`` (also the live view's; and anything else with a run certificate): nothing; it may
  only subscribe.
"""

from __future__ import annotations

from .certs import Role, RunCerts
from .keys import MODULE_KINDS

__all__ = ["access_control", "role_grants"]

_SUBSCRIBE = ["declare_subscriber", "declare_liveliness_subscriber", "liveliness_query"]
_ALL = ["put", "delete", "declare_subscriber", "query", "reply", "declare_queryable",
        "liveliness_token", "liveliness_query", "declare_liveliness_subscriber"]
_WORLD_PUTS = ("world/ctl", "m/*/obs", "m/*/reward", "@view/frame")
_MODULE_PUTS = tuple(kind for kind in MODULE_KINDS if kind not in ("obs", "reward"))


def role_grants(role: Role, run: str) -> tuple[list[str], list[str]]:
    """(keys ``role`` may put on, keys it may hold liveliness tokens on) in run ``run``."""
    root = f"srmr/{run}"
    if role.ids:
        return ([f"{root}/m/{i}/{kind}" for i in role.ids for kind in _MODULE_PUTS],
                [f"{root}/alive/m/{i}" for i in role.ids])
    if role.name == "world":
        return [f"{root}/{k}" for k in _WORLD_PUTS], [f"{root}/alive/world"]
    if role.name in ("replay", "router"):
        return [f"{root}/**"], [f"{root}/**"]
    return [], []


def access_control(certs: RunCerts, run: str) -> dict:
    """The ``access_control`` section every process of run ``run`` uses: default deny, grants by CN."""
    rules: list[dict] = [
        {"id": "egress", "messages": _ALL, "flows": ["egress"], "permission": "allow", "key_exprs": ["**"]},
        {"id": "subscribe", "messages": _SUBSCRIBE, "flows": ["ingress"], "permission": "allow",
         "key_exprs": [f"srmr/{run}/**", f"srmr/{run}/@view/frame"]},  # '**' matches no '@' chunk
    ]
    subjects: list[dict] = [{"id": "run"}]
    policies: list[dict] = [{"rules": ["egress", "subscribe"], "subjects": ["run"]}]
    for role in certs.roles:
        puts, tokens = role_grants(role, run)
        granted = []
        if role.name == "router":
            rules.append({"id": "router", "messages": _ALL, "flows": ["ingress"], "permission": "allow",
                          "key_exprs": [f"srmr/{run}/**"]})
            granted.append("router")
        else:
            for kind, keys in (("put", puts), ("liveliness_token", tokens)):
                if keys:
                    rules.append({"id": f"{role.name}-{kind}", "messages": [kind], "flows": ["ingress"],
                                  "permission": "allow", "key_exprs": keys})
                    granted.append(f"{role.name}-{kind}")
        if granted:
            subjects.append({"id": role.name, "cert_common_names": [role.name]})
            policies.append({"rules": granted, "subjects": [role.name]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects,
            "policies": policies}
