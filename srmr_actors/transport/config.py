"""The one helper that turns endpoints into a ``zenoh.Config``, so every session is configured alike,
and the one that says on which thread zenoh runs our callbacks."""

from __future__ import annotations

import errno
import ipaddress
import json
import logging
import random
import re
import socket
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import zenoh

__all__ = ["CREDENTIAL_SETTINGS", "DEFAULT_LISTEN", "Tls", "as_tls", "check_endpoints", "ephemeral_range",
           "free_port", "lay_credentials", "listen_refusal", "on_network_thread", "user_settings",
           "user_zenoh_config", "warn_replaced_credentials", "zenoh_config"]

log = logging.getLogger("srmr.transport")

DEFAULT_LISTEN = "tcp/127.0.0.1:0"
"""Listen endpoint of a peer given none: loopback, any free port. Peers need one to mesh."""

_ENDPOINT = re.compile(r"(?P<proto>tcp|tls)/(?:(?P<ip4>[0-9.]+)|\[(?P<ip6>[0-9A-Fa-f:.]+)\]):(?P<port>[0-9]{1,5})")


@dataclass(frozen=True)
class Tls:
    """This process's side of mutual TLS: the run CA it trusts and the certificate it shows."""

    ca: Path
    cert: Path
    key: Path


def is_ip_address(text: str) -> bool:
    """Whether ``text`` is an IPv4 or IPv6 address (not a host name)."""
    try:
        ipaddress.ip_address(text)
    except ValueError:
        return False
    return True


def check_endpoints(role: str, endpoints: Sequence[str], *, tls: bool = False) -> list[str]:
    """Explicit ``tcp/IP:PORT`` endpoints (``tls/IP:PORT`` too when ``tls``); ValueError otherwise."""
    if isinstance(endpoints, str):
        raise TypeError(f"{role} must be a list of endpoints, not the str {endpoints!r}")
    least = 1 if role in ("connect", "router") else 0
    for endpoint in endpoints:
        match = _ENDPOINT.fullmatch(endpoint) if isinstance(endpoint, str) else None
        if (
            match is None
            or not is_ip_address(match["ip4"] or match["ip6"])
            or not least <= int(match["port"]) <= 65535
        ):
            raise ValueError(
                f"{role} endpoint {endpoint!r} is invalid; use an explicit tcp/IP:PORT such as "
                f"tcp/127.0.0.1:7447 (PORT {least}..65535, IPv6 as tcp/[::1]:PORT)"
            )
        if match["proto"] == "tls" and not tls:
            raise ValueError(f"{role} endpoint {endpoint!r} is a TLS endpoint: give the run's certificates "
                             "with --tls DIR")
    return list(endpoints)


def as_tls(endpoint: str) -> str:
    """``tcp/IP:PORT`` -> ``tls/IP:PORT``: with ``--tls`` every link is TLS, whatever it was written as."""
    return "tls/" + endpoint.removeprefix("tcp/").removeprefix("tls/")


CREDENTIAL_SETTINGS = ("transport/auth/usrpwd", "access_control")
"""A user's Zenoh settings that the run's own credentials and access control replace (auth.py, access.py)."""


def user_zenoh_config(path: str | Path) -> zenoh.Config:
    """The user's own Zenoh config file (JSON5) as zenoh reads it; ValueError naming the file and the
    problem in one line (a launcher calls this before it spawns anything)."""
    try:
        return zenoh.Config.from_file(str(path))
    except (zenoh.ZError, OSError, ValueError) as exc:
        raise ValueError(f"zenoh config {path}: {_zenoh_problem(str(exc))}") from None


def _zenoh_problem(text: str) -> str:
    """Zenoh's error about a config in one line: its message and where, not zenoh's source location."""
    text = re.sub(r"\s+at \S+\.rs:\d+\.?$", "", text.strip())
    found = re.search(r'msg: "(.*?)", location: Some\(Location \{ line: (\d+), column: (\d+)', text)
    if found:
        message = found[1].replace('\\"', '"')
        return f"{message} (line {found[2]}, column {found[3]})"
    found = re.search(r"-->\s*(\d+):(\d+).*?=\s*(.+)", text, re.DOTALL)
    if found:
        return f"{found[3].strip()} (line {found[1]}, column {found[2]})"
    return " ".join(text.split()) or "zenoh does not accept it"


def user_settings(config: zenoh.Config, keys: Sequence[str]) -> dict[str, str]:
    """Those of ``keys`` that ``config`` sets to other than zenoh's defaults, with their JSON."""
    defaults = zenoh.Config()
    return {k: config.get_json(k) for k in keys if config.get_json(k) != defaults.get_json(k)}


def lay_credentials(config: zenoh.Config, base: str | Path | None,
                    apply: Callable[[zenoh.Config], None]) -> None:
    """``apply`` the run's credentials and access control to ``config``, built over the user's file
    ``base``, logging one warning that names the user's own such settings they replace."""
    theirs = user_settings(config, CREDENTIAL_SETTINGS) if base else {}
    apply(config)
    replaced = [k for k, v in theirs.items() if config.get_json(k) != v]
    warn_replaced_credentials(base, replaced)


_warned_files: set[str] = set()


def warn_replaced_credentials(base: str | Path | None, keys: Sequence[str],
                              say: Callable[[str], None] = log.warning) -> None:
    """Say, once per process and file, that the run's credentials replace the user's settings ``keys``
    of ``base`` (a launcher says it on stderr before its own sessions would say it again)."""
    if keys and str(base) not in _warned_files:
        _warned_files.add(str(base))
        say(f"zenoh config {base} sets {', '.join(keys)}; "
            "the run's own credentials and access control replace them")


def zenoh_config(listen: Sequence[str] = (), connect: Sequence[str] = (), *, mode: str = "peer",
                 tls: Tls | None = None, access: Mapping | None = None, base: str | Path | None = None,
                 connect_timeout: float = 30.0) -> zenoh.Config:
    """A config with multicast scouting off and only the given endpoints.

    ``mode="peer"`` (peers that mesh directly): what zenoh 1.10 needs for modules that only
    ``connect`` to the world to reach each other (checked with three processes: world listening on
    tcp/127.0.0.1:P, modules A and B connecting):

    - Peers do not forward data, subscriptions or liveliness tokens for other peers: in zenoh 1.x
      ``routing/peer/mode`` ("linkstate") no longer exists, so a star around the world carries
      nothing from A to B. A and B need a direct session.
    - That session comes from gossip scouting: the world tells A about B's *listen locators* and A
      autoconnects to B. Gossip is on by default (one hop suffices: everyone is a neighbour of the
      world), but a peer must listen on something: with ``listen`` empty, B is unreachable and A's
      publications never reach it; with gossip disabled they do not either. Zenoh's own default
      listen endpoint, ``tcp/[::]:0``, works but opens every interface.

    So for peers this helper enables one-hop gossip with peer autoconnect, and a peer given no
    listen endpoint listens on loopback, port 0 (:data:`DEFAULT_LISTEN`). The mesh forms
    asynchronously, a few ms after ``open``; until A's session to B exists, A's publications are not
    delivered to B (zenoh keeps no history), so wait for the peer's liveliness token before relying
    on it.

    A star through ``srmr router`` needs ``mode="client"`` on every other process (checked across
    namespaces): a router forwards between its clients, but it leaves peers connected to it to mesh
    among themselves (it forwarded none of one peer's liveliness tokens to another). Clients and the
    router (``mode="router"``) do without gossip; clients listen nowhere. A client keeps trying to
    reach its router for ``connect_timeout`` seconds (zenoh's own default is to try once), so the
    processes of a star may start in any order.

    ``tls``: every endpoint becomes ``tls/`` and links need a certificate from the same CA, both
    ways (mutual TLS; the peer's address must be among its certificate's SANs). ``access``: a Zenoh
    ``access_control`` section (access.py). ``base``: the user's own Zenoh config file (JSON5); ours
    is laid over it, and each of its settings that ours replace is logged as a warning.
    Raises ValueError for an endpoint that is not ``tcp/IP:PORT`` or ``tls/IP:PORT`` (with ``tls``).
    """
    listen_endpoints = check_endpoints("listen", listen, tls=tls is not None)
    connect_endpoints = check_endpoints("connect", connect, tls=tls is not None)
    if mode not in ("peer", "client", "router"):
        raise ValueError(f"mode {mode!r}: use peer, client or router")
    if mode == "client" and listen_endpoints:
        raise ValueError(f"a client listens nowhere (listen={listen_endpoints}): it connects to a router")
    mesh = mode == "peer"
    if mesh and not listen_endpoints:
        listen_endpoints = [DEFAULT_LISTEN]
    if tls is not None:
        listen_endpoints = [as_tls(e) for e in listen_endpoints]
        connect_endpoints = [as_tls(e) for e in connect_endpoints]
    ours: dict[str, object] = {
        "mode": mode,
        "listen/endpoints": listen_endpoints,
        "connect/endpoints": connect_endpoints,
        "scouting/multicast/enabled": False,
        "scouting/gossip/enabled": mesh,
        # A process started before the world listens keeps retrying, briefly apart: runs start in ~0.1 s.
        "connect/retry": {"period_init_ms": 50, "period_max_ms": 500, "period_increase_factor": 2},
    }
    if mode == "client":
        ours["connect/timeout_ms"] = int(connect_timeout * 1000)
    if mesh:
        ours["scouting/gossip/multihop"] = False
        ours["scouting/gossip/autoconnect"] = {"router": [], "peer": ["router", "peer"]}
    if tls is not None:
        ours.update({
            "transport/link/tls/root_ca_certificate": str(tls.ca),
            "transport/link/tls/listen_certificate": str(tls.cert),
            "transport/link/tls/listen_private_key": str(tls.key),
            "transport/link/tls/connect_certificate": str(tls.cert),
            "transport/link/tls/connect_private_key": str(tls.key),
            "transport/link/tls/enable_mtls": True,
            "transport/link/tls/verify_name_on_connect": True,
            "transport/link/protocols": ["tls"],
        })
    if access is not None:
        ours["access_control"] = dict(access)
    config = zenoh.Config() if base is None else user_zenoh_config(base)
    defaults = zenoh.Config() if base is not None else None
    for key, value in ours.items():
        if defaults is not None:
            theirs = json.loads(config.get_json(key))
            if theirs != value and theirs != json.loads(defaults.get_json(key)):
                log.warning("zenoh config %s sets %s to %s; srmr uses %s", base, key,
                            json.dumps(theirs), json.dumps(value))
        config.insert_json5(key, json.dumps(value))
    return config


def listen_refusal(endpoint: str, *, tls: bool = False) -> str | None:
    """Why nobody can listen on ``endpoint`` now (another process does, say), or None if one can;
    ValueError for an endpoint that is no ``tcp/IP:PORT`` (or ``tls/IP:PORT`` with ``tls``)."""
    match = _ENDPOINT.fullmatch(check_endpoints("listen", [endpoint], tls=tls)[0])
    host, family = (match["ip4"], socket.AF_INET) if match["ip4"] else (match["ip6"], socket.AF_INET6)
    with socket.socket(family, socket.SOCK_STREAM) as sock:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as zenoh: TIME_WAIT does not count
        try:
            sock.bind((host, int(match["port"])))
        except OSError as exc:
            taken = " (another run or program is using it; pick another --endpoint)" \
                if exc.errno == errno.EADDRINUSE else ""
            return f"cannot listen on {endpoint}: {exc.strerror}{taken}"
    return None


def on_network_thread(callback: Callable[[Any], Any]) -> zenoh.handlers.Callback:
    """A zenoh handler that runs ``callback`` on the zenoh thread that receives the sample.

    A plain Python callable given to zenoh runs on a Python thread of its own, fed from the network
    thread: one more thread wake per sample, which on a small machine costs as much as the wire
    (docs/PERFORMANCE.md). The callback must return quickly; it holds the network thread (and the
    GIL) while it runs.
    """
    return zenoh.handlers.Callback(callback, indirect=False)


_LOWEST_PICKED = 10_000
"""Ports below this are left to services that listen on fixed ports."""


def ephemeral_range(path: str | Path = "/proc/sys/net/ipv4/ip_local_port_range") -> tuple[int, int] | None:
    """The ports the kernel hands out as source ports of outgoing connections (Linux), else None."""
    try:
        low, high = (int(w) for w in Path(path).read_text().split())
    except (OSError, ValueError):
        return None
    return low, high


def _bound(port: int) -> int | None:
    """The port a listener could bind, found by binding it a moment (0: the kernel picks); None if taken."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        try:
            sock.bind(("127.0.0.1", port))
        except OSError:
            return None
        return int(sock.getsockname()[1])


def free_port(ephemeral: tuple[int, int] | None = None) -> int:
    """A TCP port on 127.0.0.1 that was free a moment ago, chosen at random below the kernel's
    ephemeral range when there is room.

    A port is picked some time before the process that listens on it binds it. A port from the
    kernel's own choice (bind to 0) lies in the ephemeral range, where any outgoing connection of
    the machine may take it as its source port in the meantime; one of the module processes of a
    run then failed with "Address already in use". Below that range only a process binding that
    very port explicitly can take it. ``ephemeral``: the range (default: the kernel's).
    """
    low, _ = ephemeral or ephemeral_range() or (0, 0)
    if low - _LOWEST_PICKED >= 1000:
        pick = random.SystemRandom()
        for _ in range(200):
            port = _bound(pick.randrange(_LOWEST_PICKED, low))
            if port is not None:
                return port
    port = _bound(0)  # no room below the range: the kernel's choice
    if port is None:
        raise OSError("no free TCP port on 127.0.0.1")
    return port
