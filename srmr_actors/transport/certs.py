"""A run's certificate authority and one certificate per role, for Zenoh TLS with mutual authentication.

``srmr certs DIR`` writes ``ca.pem`` (and ``ca.key``, which stays where certificates are made),
``<role>.pem`` / ``<role>.key`` per role, and ``roles.json``: which common name (CN) each role has
and, for module processes, which module ids it hosts. Every process of a ``--tls DIR`` run reads
``roles.json`` to pick its own certificate and to build the access control that confines every
other role to its own keys (access.py). A role's CN is its name: ``world``, ``modules-0-7``,
``recorder``, ``replay``, ``router``.

Certificates carry the SANs ``localhost``, ``127.0.0.1`` and ``::1`` plus every address given with
``--san``: Zenoh checks that the address it connects to is named in the peer's certificate.
"""

from __future__ import annotations

import datetime
import ipaddress
import json
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

from .config import is_ip_address

__all__ = ["SERVICE_ROLES", "Role", "RunCerts", "ids_label", "load_certs", "make_certs"]

SERVICE_ROLES = ("world", "recorder", "replay", "router")
"""Roles every run has besides its module processes."""

_MANIFEST = "roles.json"
_LOOPBACK_SANS = ("localhost", "127.0.0.1", "::1")


def ids_label(ids: Sequence[int]) -> str:
    """Module ids as a name: [0, 1, 2, 5] -> '0-2_5' (contiguous runs joined by '-', runs by '_')."""
    ids = sorted(set(ids))
    if not ids:
        raise ValueError("a module process hosts at least one module id")
    runs: list[list[int]] = [[ids[0], ids[0]]]
    for i in ids[1:]:
        if i == runs[-1][1] + 1:
            runs[-1][1] = i
        else:
            runs.append([i, i])
    return "_".join(str(a) if a == b else f"{a}-{b}" for a, b in runs)


@dataclass(frozen=True)
class Role:
    """One process's identity in a TLS run: its CN (the role's name), and the module ids it hosts."""

    name: str
    ids: tuple[int, ...] = ()

    @property
    def kind(self) -> str:
        return "modules" if self.ids else self.name


def module_role(ids: Sequence[int]) -> Role:
    return Role(f"modules-{ids_label(ids)}", tuple(sorted(set(ids))))


@dataclass(frozen=True)
class RunCerts:
    """A certificate directory as ``roles.json`` describes it."""

    directory: Path
    roles: tuple[Role, ...]

    @property
    def ca(self) -> Path:
        return self.directory / "ca.pem"

    def files(self, role: Role) -> tuple[Path, Path]:
        """(certificate, private key) of ``role``; FileNotFoundError names what is missing."""
        cert, key = self.directory / f"{role.name}.pem", self.directory / f"{role.name}.key"
        for path in (self.ca, cert, key):
            if not path.is_file():
                raise FileNotFoundError(f"{path} is missing: copy it from the directory srmr certs made")
        return cert, key

    def role(self, name: str) -> Role:
        for role in self.roles:
            if role.name == name:
                return role
        raise ValueError(f"{self.directory} has no certificate for role {name!r} "
                         f"(it has {', '.join(r.name for r in self.roles)})")

    def modules_role(self, ids: Sequence[int]) -> Role:
        """The module process role that hosts exactly ``ids``."""
        wanted = module_role(ids)
        for role in self.roles:
            if role.ids == wanted.ids:
                return role
        blocks = ", ".join(ids_label(r.ids) for r in self.roles if r.ids)
        raise ValueError(f"{self.directory} has no certificate for module ids {ids_label(ids)}; "
                         f"its module processes host {blocks} (make certificates with srmr certs --ids)")

    @property
    def module_roles(self) -> tuple[Role, ...]:
        return tuple(r for r in self.roles if r.ids)


def _name(cn: str) -> x509.Name:
    return x509.Name([x509.NameAttribute(NameOID.ORGANIZATION_NAME, "srmr run"),
                      x509.NameAttribute(NameOID.COMMON_NAME, cn)])


def _san(address: str) -> x509.GeneralName:
    try:
        return x509.IPAddress(ipaddress.ip_address(address))
    except ValueError:
        return x509.DNSName(address)


def _write_key(path: Path, key: ec.EllipticCurvePrivateKey) -> None:
    data = key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                             serialization.NoEncryption())
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "wb") as f:
        f.write(data)


def _write_cert(path: Path, cert: x509.Certificate) -> None:
    path.write_bytes(cert.public_bytes(serialization.Encoding.PEM))


def make_certs(directory: str | Path, module_ids: Sequence[Sequence[int]], *, sans: Sequence[str] = (),
               days: int = 30) -> RunCerts:
    """Write a fresh run CA and certificates for the service roles and one per block of module ids.

    Refuses a directory that already holds a ``roles.json`` (a second CA would lock out the first
    run's processes), overlapping module blocks, and SANs that are neither IP addresses nor names.
    """
    directory = Path(directory)
    if (directory / _MANIFEST).exists():
        raise ValueError(f"{directory} already holds a run's certificates; use a new directory")
    if days < 1:
        raise ValueError(f"days {days}: certificates must be valid for at least 1 day")
    roles = [Role(name) for name in SERVICE_ROLES] + [module_role(ids) for ids in module_ids]
    seen: set[int] = set()
    for role in roles:
        if seen & set(role.ids):
            raise ValueError(f"module ids {sorted(seen & set(role.ids))} are in two module processes")
        seen |= set(role.ids)
    if not seen:
        raise ValueError("no module ids: give the module processes' blocks (e.g. --ids 0-7 --ids 8-14)")
    for address in sans:
        if not address or any(c in address for c in " /:") and not is_ip_address(address):
            raise ValueError(f"SAN {address!r}: use an IP address or a host name")
    directory.mkdir(parents=True, exist_ok=True)
    now = datetime.datetime.now(datetime.UTC)
    start, end = now - datetime.timedelta(minutes=5), now + datetime.timedelta(days=days)

    ca_key = ec.generate_private_key(ec.SECP256R1())
    ca_name = _name("srmr run CA")
    ca_cert = (x509.CertificateBuilder().subject_name(ca_name).issuer_name(ca_name)
               .public_key(ca_key.public_key()).serial_number(x509.random_serial_number())
               .not_valid_before(start).not_valid_after(end)
               .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
               .add_extension(x509.KeyUsage(digital_signature=False, content_commitment=False,
                                            key_encipherment=False, data_encipherment=False, key_agreement=False,
                                            key_cert_sign=True, crl_sign=True, encipher_only=False,
                                            decipher_only=False), critical=True)
               .add_extension(x509.SubjectKeyIdentifier.from_public_key(ca_key.public_key()), critical=False)
               .sign(ca_key, hashes.SHA256()))
    _write_key(directory / "ca.key", ca_key)
    _write_cert(directory / "ca.pem", ca_cert)

    alt_names = x509.SubjectAlternativeName([_san(a) for a in dict.fromkeys([*_LOOPBACK_SANS, *sans])])
    for role in roles:
        key = ec.generate_private_key(ec.SECP256R1())
        cert = (x509.CertificateBuilder().subject_name(_name(role.name)).issuer_name(ca_name)
                .public_key(key.public_key()).serial_number(x509.random_serial_number())
                .not_valid_before(start).not_valid_after(end)
                .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
                .add_extension(alt_names, critical=False)
                .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH,
                                                      ExtendedKeyUsageOID.CLIENT_AUTH]), critical=False)
                .add_extension(x509.AuthorityKeyIdentifier.from_issuer_public_key(ca_key.public_key()),
                               critical=False)
                .sign(ca_key, hashes.SHA256()))
        _write_key(directory / f"{role.name}.key", key)
        _write_cert(directory / f"{role.name}.pem", cert)
    manifest = {"roles": [{"name": r.name, "ids": list(r.ids)} for r in roles], "sans": list(sans),
                "not_after": end.isoformat(timespec="seconds")}
    (directory / _MANIFEST).write_text(json.dumps(manifest, indent=2) + "\n")
    return RunCerts(directory, tuple(roles))


def load_certs(directory: str | Path) -> RunCerts:
    """The roles of a directory ``srmr certs`` made; ValueError if it is not one."""
    directory = Path(directory)
    try:
        manifest = json.loads((directory / _MANIFEST).read_text())
        roles = tuple(Role(str(r["name"]), tuple(int(i) for i in r["ids"])) for r in manifest["roles"])
    except FileNotFoundError:
        raise ValueError(f"{directory} holds no {_MANIFEST}: make the run's certificates with srmr certs") from None
    except (ValueError, KeyError, TypeError) as exc:
        raise ValueError(f"{directory / _MANIFEST} is not a certificate manifest srmr certs wrote: {exc}") from None
    return RunCerts(directory, roles)
