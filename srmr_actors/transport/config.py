"""The one helper that turns endpoints into a ``zenoh.Config`` (STYLE habit 1, like zenoh's common.py)."""

from __future__ import annotations

import errno
import ipaddress
import json
import re
import socket
from collections.abc import Sequence

import zenoh

from .auth import Security

__all__ = ["DEFAULT_LISTEN", "free_port", "listen_refusal", "zenoh_config"]

DEFAULT_LISTEN = "tcp/127.0.0.1:0"
"""Listen endpoint of a peer given none: loopback, any free port. Peers need one to mesh."""

_ENDPOINT = re.compile(r"tcp/(?:(?P<ip4>[0-9.]+)|\[(?P<ip6>[0-9A-Fa-f:.]+)\]):(?P<port>[0-9]{1,5})")


def _is_ip(text: str) -> bool:
    try:
        ipaddress.ip_address(text)
    except ValueError:
        return False
    return True


def _check_endpoints(role: str, endpoints: Sequence[str]) -> list[str]:
    if isinstance(endpoints, str):
        raise TypeError(f"{role} must be a list of endpoints, not the str {endpoints!r}")
    least = 1 if role == "connect" else 0
    for endpoint in endpoints:
        match = _ENDPOINT.fullmatch(endpoint) if isinstance(endpoint, str) else None
        if (
            match is None
            or not _is_ip(match["ip4"] or match["ip6"])
            or not least <= int(match["port"]) <= 65535
        ):
            raise ValueError(
                f"{role} endpoint {endpoint!r} is invalid; use an explicit tcp/IP:PORT such as "
                f"tcp/127.0.0.1:7447 (PORT {least}..65535, IPv6 as tcp/[::1]:PORT)"
            )
    return list(endpoints)


def zenoh_config(listen: Sequence[str] = (), connect: Sequence[str] = (),
                 security: Security | None = None) -> zenoh.Config:
    """A peer-mode config with multicast scouting off and only the given TCP endpoints.

    What zenoh 1.10 needs for modules that only ``connect`` to the world to reach each other
    (checked with three processes: world listening on tcp/127.0.0.1:P, modules A and B connecting):

    - Peers do not forward data, subscriptions or liveliness tokens for other peers: in zenoh 1.x
      ``routing/peer/mode`` ("linkstate") no longer exists, so a star around the world carries
      nothing from A to B. A and B need a direct session.
    - That session comes from gossip scouting: the world tells A about B's *listen locators* and A
      autoconnects to B. Gossip is on by default (one hop suffices: everyone is a neighbour of the
      world), but a peer must listen on something: with ``listen`` empty, B is unreachable and A's
      publications never reach it; with gossip disabled they do not either. Zenoh's own default
      listen endpoint, ``tcp/[::]:0``, works but opens every interface.

    So this helper always enables one-hop gossip with peer autoconnect, and a peer given no listen
    endpoint listens on loopback, port 0 (:data:`DEFAULT_LISTEN`). The mesh forms asynchronously, a
    few ms after ``open``; until A's session to B exists, A's publications are not delivered to B
    (zenoh keeps no history), so wait for the peer's liveliness token before relying on it.
    Raises ValueError for an endpoint that is not ``tcp/IP:PORT``. With ``security``, the session
    authenticates with the run's secret and carries the run's access control (auth.py).
    """
    listen_endpoints = _check_endpoints("listen", listen) or [DEFAULT_LISTEN]
    connect_endpoints = _check_endpoints("connect", connect)
    config = zenoh.Config()
    config.insert_json5("mode", json.dumps("peer"))
    config.insert_json5("listen/endpoints", json.dumps(listen_endpoints))
    config.insert_json5("connect/endpoints", json.dumps(connect_endpoints))
    config.insert_json5("scouting/multicast/enabled", "false")
    config.insert_json5("scouting/gossip/enabled", "true")
    config.insert_json5("scouting/gossip/multihop", "false")
    config.insert_json5("scouting/gossip/autoconnect", json.dumps({"router": [], "peer": ["router", "peer"]}))
    # A process started before the world listens keeps retrying, briefly apart: runs start in ~0.1 s.
    config.insert_json5("connect/retry", json.dumps({"period_init_ms": 50, "period_max_ms": 500,
                                                     "period_increase_factor": 2}))
    if security is not None:
        security.apply(config)
    return config


def listen_refusal(endpoint: str) -> str | None:
    """Why nobody can listen on ``endpoint`` now (another process does, say), or None if one can."""
    match = _ENDPOINT.fullmatch(_check_endpoints("listen", [endpoint])[0])
    host, family = (match["ip4"], socket.AF_INET) if match["ip4"] else (match["ip6"], socket.AF_INET6)
    with socket.socket(family, socket.SOCK_STREAM) as sock:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as zenoh: TIME_WAIT does not count
        try:
            sock.bind((host, int(match["port"])))
        except OSError as exc:
            return f"cannot listen on {endpoint}: {exc.strerror}" + (
                " (another run or program is using it; pick another --endpoint)" if exc.errno == errno.EADDRINUSE else "")
    return None


def free_port() -> int:
    """A TCP port on 127.0.0.1 that was free a moment ago (another process may still take it)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])
