"""Who may join a run: a per-run secret, Zenoh user/password authentication and the run's roles.

The launcher makes one secret per run and hands it to its children as a spawn argument (never on
a command line). Every process derives each role's password from it (HMAC-SHA256 of the role
name), presents its own when it connects and checks the others' when it accepts a connection, so
a session without the secret cannot open a link to any process of the run. Zenoh reads the
password dictionary when the session opens: it lives in a 0600 temporary file that :class:`Bus`
removes right after ``zenoh.open`` (and, should the process die first, at exit).

Every process needs the whole dictionary because every process listens (the module processes
mesh directly), so the roles' access control (access.py, applied by the world, which accepts
every link and so knows each remote's username) keeps honest parts in their lanes but does not
stop a process of the run that holds the secret from posing as another role.
"""

from __future__ import annotations

import atexit
import contextlib
import hashlib
import hmac
import json
import os
import secrets
import tempfile
from dataclasses import dataclass
from pathlib import Path

from .access import USER_ROLES, run_access

__all__ = ["Security", "new_secret", "read_secret_file", "write_secret_file", "forget_dictionary"]

_SECRET_BYTES = 32
_dictionaries: set[str] = set()


def new_secret() -> str:
    """A fresh per-run secret (hex)."""
    return secrets.token_hex(_SECRET_BYTES)


def _password(secret: str, role: str) -> str:
    return hmac.new(secret.encode(), role.encode(), hashlib.sha256).hexdigest()


def read_secret_file(path: str | Path) -> str:
    """The secret in ``path``; ValueError with the reason if it is missing, unreadable or open to others."""
    path = Path(path)
    try:
        mode = path.stat().st_mode
        text = path.read_text().strip()
    except OSError as exc:
        raise ValueError(f"secret file {path}: {exc.strerror}") from None
    if mode & 0o077:
        raise ValueError(f"secret file {path} is readable by others (mode {mode & 0o777:o}); chmod 600 it")
    if len(text) < 32 or not all(c in "0123456789abcdef" for c in text):
        raise ValueError(f"secret file {path} does not hold a secret (write one with srmr world --secret-file)")
    return text


def write_secret_file(path: str | Path) -> str:
    """Make a fresh secret and write it to ``path`` with mode 0600; returns it."""
    secret = new_secret()
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(secret + "\n")
    return secret


@dataclass(frozen=True)
class Security:
    """One process's credentials in one run: the run's secret and the role it joins as."""

    secret: str
    role: str
    run: str

    def __post_init__(self) -> None:
        if self.role not in USER_ROLES:
            raise ValueError(f"role {self.role!r}: use one of {', '.join(USER_ROLES)}")

    def __repr__(self) -> str:  # never print the secret
        return f"Security(role={self.role!r}, run={self.run!r})"

    def apply(self, config, *, access: bool = True) -> None:
        """Put user/password authentication and (``access``: unless TLS brought its own) the run's
        access control into a zenoh config."""
        fd, path = tempfile.mkstemp(prefix="srmr-auth-", suffix=".txt")  # mode 0600
        with os.fdopen(fd, "w") as f:
            f.write("".join(f"{role}:{_password(self.secret, role)}\n" for role in USER_ROLES))
        _dictionaries.add(path)
        config.insert_json5("transport/auth/usrpwd", json.dumps(
            {"user": self.role, "password": _password(self.secret, self.role), "dictionary_file": path}))
        if self.role == "world" and access:
            # The world only accepts links, so it knows every remote's username and its access
            # control can tell roles apart; a connecting peer is not told the listener's username
            # (zenoh's user/password check is one-way), so module processes carry no access control.
            config.insert_json5("scouting/gossip/autoconnect", json.dumps({"router": [], "peer": []}))
            config.insert_json5("access_control", json.dumps(run_access(self.run)))


def forget_dictionary(config) -> None:
    """Remove the password dictionary a :class:`Security` wrote for ``config`` (zenoh has read it)."""
    try:
        path = config.get_json("transport/auth/usrpwd/dictionary_file")
    except Exception:  # no auth section: nothing to remove
        return
    path = json.loads(path) if isinstance(path, str) and path.startswith('"') else path
    if path in _dictionaries:
        _dictionaries.discard(path)
        with contextlib.suppress(FileNotFoundError):
            os.unlink(path)


@atexit.register
def _remove_left_dictionaries() -> None:
    for path in list(_dictionaries):
        with contextlib.suppress(FileNotFoundError):
            os.unlink(path)
