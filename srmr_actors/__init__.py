"""Everything that learns or talks: GAPS learners and agreement maths (pure), the Zenoh transport,
the world and module actors, the launcher, and the in-process engine (docs/DESIGN.md §1)."""
