"""Results directories: atomic writes, metrics CSV and learning-curve plots (docs/DESIGN.md §7)."""

from __future__ import annotations

import io
import shutil
import textwrap
import warnings
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from srmr_actors.config import RunConfig
from srmr_actors.files import write_atomic, write_csv, write_json
from srmr_actors.provenance import code_version
from srmr_actors.transport.options import ActorOptions

__all__ = [
    "claim_out",
    "plot_curves",
    "smooth",
    "write_actor_config",
    "write_atomic",
    "write_config",
    "write_csv",
    "write_json",
]

_RUN_MARKERS = ("config.json", "metrics.csv")
"""Files whose presence says a directory holds a run's results."""


def claim_out(out: str | Path, force: bool = False) -> Path:
    """The results directory of a new run: refused when it holds another run's results (whose files
    would otherwise mix with the new ones), unless ``force``, which empties it first."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"results directory {out} is a file; choose a directory")
    held = [name for name in _RUN_MARKERS if (out / name).exists()]
    if held and not force:
        raise ValueError(f"{out}/ holds another run ({', '.join(held)}); choose another --out, "
                         "or add --force to empty it first")
    if held:
        for entry in out.iterdir():
            if entry.is_dir() and not entry.is_symlink():
                shutil.rmtree(entry)
            else:
                entry.unlink()
    out.mkdir(parents=True, exist_ok=True)
    return out


def write_config(out: Path, cfg: RunConfig, **fields: object) -> None:
    """A results directory's config.json: the run config, what else produced it, and the code that ran."""
    write_json(out / "config.json", {"config": cfg.to_dict(), **fields, "code": code_version()})


def write_actor_config(out: Path, cfg: RunConfig, opts: ActorOptions, **fields: object) -> None:
    """config.json of an actor run (srmr run, srmr world, srmr.run_actors): beside the config, the options
    and the run id and endpoint, which --resume, srmr view DIR and srmr merge read back."""
    write_config(out, cfg, options=opts.to_dict(), seed=cfg.seed, engine="actors", run_id=opts.run,
                 endpoint=opts.endpoint, **fields)


def smooth(y: np.ndarray, window: int) -> np.ndarray:
    """Trailing moving average (shorter at the start), so curves stay aligned with episodes."""
    y = np.asarray(y, dtype=np.float64)
    window = max(1, int(window))
    c = np.cumsum(np.insert(y, 0, 0.0))
    idx = np.arange(1, len(y) + 1)
    lo = np.maximum(0, idx - window)
    return (c[idx] - c[lo]) / (idx - lo)


def smoothing_window(episodes: int) -> int:
    """The learning curves' default trailing-mean window: 5 % of the run, so a curve shows some twenty
    independent points whatever its length, within [1, 1000] episodes."""
    return min(1000, max(1, episodes // 20))


def plot_curves(path: str | Path, curves: Mapping[str, np.ndarray], *, title: str,
                ylabel: str = "global reward (cells moved east per episode)",
                reference: float | None = None, window: int | None = None,
                counts: Mapping[str, str] | None = None) -> Path:
    """Learning curves: each entry is (trials, episodes); mean with a ± standard-error band, every
    curve smoothed by one trailing mean (default window: ``smoothing_window`` of the longest curve),
    which the legend's title states. The legend gives each curve's n, or ``counts[label]`` instead."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from srmr_actors.experiments.figures import mean_with_band  # with matplotlib: not at every command's start

    fig, ax = plt.subplots(figsize=(8, 4.5), dpi=110)
    longest = max(np.atleast_2d(np.asarray(r)).shape[1] for r in curves.values())
    w = window or smoothing_window(longest)
    banded = False
    for label, runs in curves.items():
        runs = np.atleast_2d(np.asarray(runs, dtype=np.float64))
        sm = np.array([smooth(r, w) for r in runs])
        n = (counts or {}).get(label, f"n={runs.shape[0]}")
        x = np.arange(1, runs.shape[1] + 1)
        banded |= mean_with_band(ax, x, sm, label=f"{label} ({n})", lw=1.4, alpha=0.25)
    if reference is not None:
        ax.axhline(reference, color="k", ls="--", lw=1, label=f"reference gait ({reference:.2f})")
    smoothing = f"trailing mean over {w} episodes" if w > 1 else "not smoothed"
    ax.set_xlabel(f"episode{' (bands: ± s.e. over trials)' if banded else ''}")
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=9)
    ax.grid(alpha=0.3)
    handles, labels = ax.get_legend_handles_labels()
    labels = [textwrap.fill(x, 90, subsequent_indent="  ") for x in labels]
    if max(len(x) for x in labels) > 60:  # long labels under the axes, where they hide no curve
        ax.legend(handles, labels, fontsize=7, title=f"curves: {smoothing}", title_fontsize=8,
                  loc="upper left", bbox_to_anchor=(0.0, -0.14), frameon=False)
    else:
        ax.legend(handles, labels, fontsize=8, title=f"curves: {smoothing}", title_fontsize=8)
    fig.tight_layout()
    buf = io.BytesIO()
    with warnings.catch_warnings():  # "loc='best' can be slow" with long curves: a second, not the user's concern
        warnings.filterwarnings("ignore", message="Creating legend with loc")
        fig.savefig(buf, format="png", bbox_inches="tight")
    plt.close(fig)
    return write_atomic(path, buf.getvalue())
