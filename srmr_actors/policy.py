"""Policies on disk: ``.npz`` with theta (shared or per module) and the run's config (docs/DESIGN.md §3)."""

from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np

from world.actions import N_ACTIONS

from .config import RunConfig
from .files import write_atomic

__all__ = ["save_policy", "load_policy", "policy_bytes"]


def policy_bytes(theta: np.ndarray, cfg: RunConfig) -> bytes:
    buf = io.BytesIO()
    np.savez_compressed(buf, theta=theta, config=np.array(cfg.to_json()), shared=np.array(theta.shape[0] == 1))
    return buf.getvalue()


def save_policy(path: str | Path, theta: np.ndarray, cfg: RunConfig) -> None:
    """Written to a temporary file and renamed, so a crash never leaves half a policy."""
    write_atomic(path, policy_bytes(theta, cfg))


def _not_an_archive(path: str | Path) -> bool:
    """Whether the file is readable and no zip archive (an .npz is one): np.load takes it for a pickle."""
    try:
        with open(path, "rb") as f:
            return f.read(4) != b"PK\x03\x04"
    except OSError:
        return False


def load_policy(path: str | Path) -> tuple[np.ndarray, RunConfig]:
    """theta of shape (G, O, 9) and the config it was learned with; a clear error for a bad file."""
    try:
        with np.load(path, allow_pickle=False) as data:
            theta = np.asarray(data["theta"], dtype=np.float64)
            cfg = RunConfig.from_dict(json.loads(str(data["config"])))
    except FileNotFoundError:
        raise ValueError(f"{path}: no such file") from None
    except Exception as exc:  # noqa: BLE001 - an empty, truncated or CRC-damaged archive fails in any of
        # zipfile's, zlib's and numpy's ways (a damaged array header even in tokenize's), or a config is wrongly typed
        if _not_an_archive(path):  # numpy's own words would be about pickles
            raise ValueError(f"{path}: not an srmr policy file (a .npz written by srmr learn or srmr run)") \
                from None
        raise ValueError(f"{path}: not an srmr policy file ({type(exc).__name__}: {exc})") from None
    if theta.ndim != 3 or theta.shape[1:] != (cfg.n_obs, N_ACTIONS):
        raise ValueError(f"{path}: theta has shape {theta.shape}, expected (G, {cfg.n_obs}, {N_ACTIONS})")
    if not np.isfinite(theta).all():
        raise ValueError(f"{path}: theta holds {int((~np.isfinite(theta)).sum())} NaN or infinite values")
    return theta, cfg
