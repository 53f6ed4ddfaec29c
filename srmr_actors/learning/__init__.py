"""The arithmetic both engines run: GAPS (policy tables, softmax sampling, the update), the learners'
per-module state, and agreement (mixing weights, rounds, push-sum) with its convergence measures.
Pure and compiled; it imports only ``world`` and the shared modules above it (docs/DESIGN.md §1, §3, §4)."""
