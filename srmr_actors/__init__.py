"""Everything that learns or talks: GAPS learners and agreement maths (pure), the Zenoh transport,
the world and module actors, the launcher, and the in-process engine (docs/DESIGN.md §1)."""

from .layout import check_not_shadowed

check_not_shadowed()
