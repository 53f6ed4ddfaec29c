"""Hosts for tests: Linux network namespaces on one bridge, made by the test and removed after it.

Each :class:`Lab` makes a "switch" namespace holding a bridge and, per host, a namespace with one
veth interface (``eth0``) whose other end is on the bridge. Every interface and address lives only
inside the lab's namespaces: the machine's own interfaces and routes are never touched, and no
packet leaves them. Names carry the test process id and a counter, so parallel tests never meet.
Needs root (CAP_SYS_ADMIN) and iproute2; :func:`lab_or_skip` says why when they are missing, and
fails instead of skipping where ``CI=true``.
"""

from __future__ import annotations

import itertools
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from processes import stop_groups

__all__ = ["Lab", "lab_or_skip"]

_COUNTER = itertools.count()
_SUBNET = "10.213.0"


def _ip(*args: str) -> None:
    done = subprocess.run(["ip", *args], capture_output=True, text=True, timeout=10)
    if done.returncode != 0:
        raise RuntimeError(f"ip {' '.join(args)}: {done.stderr.strip()}")


class Lab:
    """Namespaces joined by one bridge; :meth:`host` adds one, :meth:`start` runs a process in it."""

    def __init__(self) -> None:
        self.tag = f"srmr{os.getpid()}n{next(_COUNTER)}"
        self.switch = f"{self.tag}sw"
        self.hosts: dict[str, str] = {}
        self.procs: list[subprocess.Popen] = []
        self._namespaces: list[str] = []
        try:
            self._add_namespace(self.switch)
            _ip("-n", self.switch, "link", "add", "br0", "type", "bridge")
            _ip("-n", self.switch, "link", "set", "br0", "up")
        except BaseException:
            self.close()
            raise

    def _add_namespace(self, name: str) -> None:
        _ip("netns", "add", name)
        self._namespaces.append(name)
        _ip("-n", name, "link", "set", "lo", "up")

    def namespace(self, host: str) -> str:
        return f"{self.tag}{host}"

    def host(self, host: str) -> str:
        """A new host on the bridge; returns its address (10.213.0.k, only inside this lab)."""
        ns = self.namespace(host)
        address = f"{_SUBNET}.{len(self.hosts) + 1}"
        self._add_namespace(ns)
        port = f"p{len(self.hosts)}"
        _ip("link", "add", "eth0", "netns", ns, "type", "veth", "peer", "name", port, "netns", self.switch)
        _ip("-n", self.switch, "link", "set", port, "master", "br0")
        _ip("-n", self.switch, "link", "set", port, "up")
        _ip("-n", ns, "addr", "add", f"{address}/24", "dev", "eth0")
        _ip("-n", ns, "link", "set", "eth0", "up")
        self.hosts[host] = address
        return address

    def start(self, host: str, args: list[str], log: Path) -> subprocess.Popen:
        """``python ARGS`` inside ``host``'s namespace, output to ``log``; stopped by :meth:`close`."""
        env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parent.parent)}
        out = log.open("wb")
        proc = subprocess.Popen(["ip", "netns", "exec", self.namespace(host), sys.executable, *args],
                                stdout=out, stderr=subprocess.STDOUT, env=env, start_new_session=True)
        out.close()
        self.procs.append(proc)
        return proc

    def close(self) -> None:
        """Stop every process (SIGTERM, then SIGKILL after a bound) and delete every namespace."""
        try:
            stop_groups(self.procs)
        finally:
            for ns in reversed(self._namespaces):
                subprocess.run(["ip", "netns", "del", ns], capture_output=True, timeout=10)
            self._namespaces.clear()


def lab_or_skip() -> Lab:
    """A new Lab, or a skip saying why namespaces cannot be made here (a failure in CI)."""
    reason = None
    if shutil.which("ip") is None:
        reason = "iproute2's ip command is missing"
    elif os.geteuid() != 0:
        reason = "network namespaces need root (CAP_SYS_ADMIN)"
    else:
        try:
            return Lab()
        except (RuntimeError, OSError, subprocess.TimeoutExpired) as exc:
            reason = f"cannot make a network namespace: {exc}"
    if os.environ.get("CI") == "true":
        pytest.fail(f"CI must run the multi-host tests, but {reason}")
    pytest.skip(reason)
