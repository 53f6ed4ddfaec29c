"""Refresh the docs from the finished experiments: ``python -m tools.refresh_docs [DATA] [DOCS]``.

Every directory of DATA (default ``data/``) that holds an experiment's ``experiment.json`` gets its
report rewritten from its stored trials (``report.md``, the tables as CSV, ``trials.csv``,
``curves.csv``, the figures), as ``srmr experiment NAME --report-only`` would; those of its figures
the pages show (a file of the same name in DOCS, default ``docs/``) are then copied over them, so a
figure taken off the pages stays off. Nothing is trained or tested: a run still going is reported
as far as it has got.
"""

from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

from srmr_actors.experiments import plan_experiment, write_report

__all__ = ["refresh_docs"]


def refresh_docs(data: str | Path = "data", docs: str | Path = "docs") -> list[Path]:
    """Rewrite every experiment report under ``data`` and refresh its figures in ``docs``; returns the copies."""
    data, docs = Path(data), Path(docs)
    if not data.is_dir():
        raise ValueError(f"{data}: no such directory of experiment results")
    copied = []
    for spec_path in sorted(data.glob("*/experiment.json")):
        spec = json.loads(spec_path.read_text())
        out = spec_path.parent
        plan = plan_experiment(spec["experiment"], out=out, scale=spec["scale"]["name"], trials=spec["trials"],
                               seed=spec["base"]["seed"], alpha=spec["base"]["alpha"])
        report = write_report(plan)
        shown = [f"{fig.name}.png" for fig in report.figures if (docs / f"{fig.name}.png").is_file()]
        for name in shown:
            copied.append(Path(shutil.copyfile(out / name, docs / name)))
        print(f"{out}: {len(plan.done)} of {len(plan.trials)} trials; figures refreshed in {docs}/: "
              f"{', '.join(shown) or 'none'}")
    return copied


def main(argv: list[str]) -> int:
    if len(argv) > 2:
        print("usage: python -m tools.refresh_docs [DATA] [DOCS]", file=sys.stderr)
        return 2
    try:
        refresh_docs(*argv)
    except ValueError as exc:
        print(f"refresh_docs: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
