"""Policies on disk: ``.npz`` with theta (shared or per module) and the run's config (docs/DESIGN.md §3)."""

from __future__ import annotations

import io
import json
import zipfile
import zlib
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


def load_policy(path: str | Path) -> tuple[np.ndarray, RunConfig]:
    """theta of shape (G, O, 9) and the config it was learned with; a clear error for a bad file."""
    try:
        with np.load(path, allow_pickle=False) as data:
            theta = np.asarray(data["theta"], dtype=np.float64)
            cfg = RunConfig.from_dict(json.loads(str(data["config"])))
    except FileNotFoundError:
        raise ValueError(f"{path}: no such file") from None
    except (OSError, KeyError, ValueError, TypeError, EOFError, zipfile.BadZipFile, zlib.error) as exc:
        # an empty, truncated or CRC-damaged archive, or a config with a wrongly typed value
        raise ValueError(f"{path}: not an srmr policy file ({type(exc).__name__}: {exc})") from None
    if theta.ndim != 3 or theta.shape[1:] != (cfg.n_obs, N_ACTIONS):
        raise ValueError(f"{path}: theta has shape {theta.shape}, expected (G, {cfg.n_obs}, {N_ACTIONS})")
    if not np.isfinite(theta).all():
        raise ValueError(f"{path}: theta holds {int((~np.isfinite(theta)).sum())} NaN or infinite values")
    return theta, cfg
