"""What keeps a run to itself: a fresh run id per launch and a digest of what the run computes.

Two runs on one machine must never meet (docs/DESIGN.md §5): every command that launches its own
processes takes a fresh run id and a free loopback port, and a module process joins only a world
that computes the same thing, which it recognises by :func:`config_digest`.
"""

from __future__ import annotations

import hashlib
import json
import secrets

from ..config import RunConfig

__all__ = ["fresh_run_id", "config_digest"]


def fresh_run_id() -> str:
    """A run id no other run on this machine has (40 random bits)."""
    return f"r{secrets.token_hex(5)}"


def config_digest(cfg: RunConfig) -> str:
    """16 hex digits of SHA-256 over every RunConfig field (the fields that decide what is computed:
    shape, learner, agreement, rounds, activation, rates, support, seed, episodes...), canonical JSON."""
    text = json.dumps(cfg.to_dict(), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:16]
