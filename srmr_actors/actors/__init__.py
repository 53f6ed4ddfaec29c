"""The actor engine's processes: the world service, the module actors, the launcher that starts and
collects them, their checkpoints and metrics.csv. Shells over ``protocol`` that talk through
``transport`` (docs/DESIGN.md §1, §5, §9)."""
