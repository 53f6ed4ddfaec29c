"""``srmr certs DIR``: the run CA and one certificate per role, for ``--tls DIR`` (docs/DEPLOY.md)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from srmr_actors.actors.launcher import split_ids
from srmr_actors.config import RunConfig
from srmr_actors.transport.certs import ids_label, make_certs

from .run import parse_ids

__all__ = ["certs"]


def certs(directory: str | Path, *, shape: str, procs: int, ids: Sequence[str] | None = None,
          sans: Sequence[str] = (), days: int = 30) -> None:
    """Module blocks from ``--ids`` (one per process), or as ``srmr run --procs`` splits ``shape``."""
    n = RunConfig(shape=shape).n_modules
    blocks = [parse_ids(text) for text in ids] if ids else split_ids(n, procs)
    bad = sorted(i for block in blocks for i in block if not 0 <= i < n)
    if bad:
        raise ValueError(f"module ids {bad} are outside 0..{n - 1} for shape {RunConfig(shape=shape).final_shape.name}")
    made = make_certs(directory, blocks, sans=sans, days=days)
    print(f"run CA and {len(made.roles)} certificates in {directory}/ (SANs: localhost, 127.0.0.1, ::1"
          f"{''.join(', ' + s for s in sans)})")
    print("roles: " + ", ".join(r.name for r in made.roles))
    print("module processes: " + "; ".join(f"--ids {ids_label(r.ids).replace('_', ',')}" for r in made.module_roles))
    print(f"keep {directory}/ca.key where certificates are made; each host needs ca.pem, roles.json and its "
          "roles' .pem/.key")
