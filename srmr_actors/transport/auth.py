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

Watchers do not need the secret: the launcher leaves the observer role's password alone in the
results directory (:data:`OBSERVER_KEY`, mode 0600). The passwords are HMACs of the role names
keyed by the secret, so that one reveals neither the secret nor the other roles' passwords. A
session holding only it connects to the world as a Zenoh client, links to nothing else, and the
world's access control lets it subscribe only. A holder who instead listens as a peer could be
connected to by module processes (the world's gossip), which check no username on links they open;
the file's mode keeps it to the run's owner, who can read the processes' memory anyway.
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
from dataclasses import dataclass, field
from pathlib import Path

from .access import USER_ROLES, run_access

__all__ = [
    "OBSERVER_KEY",
    "ObserverKey",
    "Security",
    "forget_dictionary",
    "new_secret",
    "read_observer_key",
    "read_secret_file",
    "write_observer_key",
    "write_secret_file",
]

_SECRET_BYTES = 32
_OBSERVER = "observer"
_dictionaries: set[str] = set()

OBSERVER_KEY = "observer.key"
"""The file in a launched run's results directory holding the observer role's credential."""


def new_secret() -> str:
    """A fresh per-run secret (hex)."""
    return secrets.token_hex(_SECRET_BYTES)


def _password(secret: str, role: str) -> str:
    return hmac.new(secret.encode(), role.encode(), hashlib.sha256).hexdigest()


def _is_hex(text: str, least: int) -> bool:
    return len(text) >= least and all(c in "0123456789abcdef" for c in text)


def _read_private(path: Path, what: str) -> str:
    """The stripped text of a file only its owner may read; ValueError with the reason otherwise."""
    try:
        mode = path.stat().st_mode
        text = path.read_text().strip()
    except (OSError, UnicodeDecodeError) as exc:
        raise ValueError(f"{what} {path}: {getattr(exc, 'strerror', None) or 'not text'}") from None
    if mode & 0o077:
        raise ValueError(f"{what} {path} is readable by others (mode {mode & 0o777:o}); chmod 600 it")
    return text


def read_secret_file(path: str | Path) -> str:
    """The secret in ``path``; ValueError with the reason if it is missing, unreadable or open to others."""
    text = _read_private(Path(path), "secret file")
    if not _is_hex(text, 32):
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
class ObserverKey:
    """The observer role's credential alone: enough to subscribe to a run, not to speak in it."""

    password: str = field(repr=False)

    @classmethod
    def of(cls, secret: str) -> ObserverKey:
        """The observer credential of the run whose secret is ``secret``."""
        return cls(_password(secret, _OBSERVER))

    def apply(self, config) -> None:
        """Present the credential when connecting (no dictionary: an observer accepts no links)."""
        credential = {"user": _OBSERVER, "password": self.password}
        config.insert_json5("transport/auth/usrpwd", json.dumps(credential))


def write_observer_key(path: str | Path, secret: str) -> Path:
    """Write the observer credential of ``secret``'s run to ``path`` (mode 0600, replacing it whole)."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        with os.fdopen(fd, "w") as f:
            f.write(f"{_OBSERVER}:{ObserverKey.of(secret).password}\n")
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


def read_observer_key(path: str | Path) -> ObserverKey:
    """The credential in ``path``; ValueError with the reason if it is missing, damaged or open to others."""
    user, _, password = _read_private(Path(path), "observer key").partition(":")
    if user != _OBSERVER or not _is_hex(password, 64):
        raise ValueError(f"observer key {path} does not hold an observer credential (srmr run writes one)")
    return ObserverKey(password)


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
