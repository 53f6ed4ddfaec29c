"""The ``srmr`` command line: flag parsing at the edge, an importable function per command (docs/DESIGN.md §7)."""
