"""Everything that learns or talks, in packages by role (docs/DESIGN.md §1): ``learning`` (GAPS and
agreement arithmetic), ``protocol`` (the actor protocol, no I/O), ``engine`` (the in-process engine),
``transport`` (Zenoh), ``trace``, ``view``, ``actors`` (the world service, module actors, launcher) and
``experiments``; the modules at this level are what all of them share.

Importing it refuses a shadowed install: srmr's top-level packages ``world`` and ``tools`` have common
names, and a local ``world.py`` or ``tools/`` on ``sys.path`` (a notebook's folder, say) would be
imported in their place and fail far from the cause."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

SIBLINGS = ("world", "tools")
"""Top-level packages installed beside ``srmr_actors``."""


class ShadowedPackageError(ImportError):
    """Another module of the same name is found before one of srmr's own packages."""


def _origin(name: str) -> Path | None:
    module = sys.modules.get(name)
    where = getattr(module, "__file__", None) if module is not None else None
    if where is None:
        try:
            spec = importlib.util.find_spec(name)
        except (ImportError, ValueError):
            return None
        where = spec.origin if spec is not None else None
    return Path(where).resolve() if where else None


def check_not_shadowed(root: Path = Path(__file__).resolve().parents[1]) -> None:
    """Raise ShadowedPackageError naming the module that hides ``world`` or ``tools``."""
    for name in SIBLINGS:
        expected = root / name / "__init__.py"
        found = _origin(name)
        if found != expected:
            where = found or "a namespace directory without __init__.py"
            raise ShadowedPackageError(
                f"'import {name}' finds {where}, not srmr's {expected}: a local module or folder named "
                f"{name!r} shadows srmr's package; rename it, or run from another directory")


check_not_shadowed()
