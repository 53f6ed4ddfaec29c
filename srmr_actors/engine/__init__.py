"""The in-process engine: whole blocks of episodes in one compiled kernel (``blocks``), its checkpoints,
trials over the cores, test runs of a policy (``evaluate``) and its speed bench (docs/DESIGN.md §1, §8)."""
