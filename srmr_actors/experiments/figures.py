"""The experiments' figures, rendered to PNG bytes (the runner writes them): curves, bars, lines."""

from __future__ import annotations

import io
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

__all__ = ["CurvePanel", "LinePanel", "bars_png", "curves_png", "lines_png", "mean_with_band"]


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", bbox_inches="tight")  # a title wider than its panel is not cut
    _plt().close(fig)
    return buf.getvalue()


def mean_with_band(ax, x, runs: np.ndarray, *, label: str, lw: float, alpha: float) -> bool:
    """Plot the mean of ``runs`` (trials, points) and, for more than one trial, its ± standard-error
    band in the line's own colour (bands draw from a colour cycle of their own). True if banded."""
    mean = runs.mean(axis=0)
    line, = ax.plot(x, mean, lw=lw, label=label)
    if runs.shape[0] < 2:
        return False
    se = runs.std(axis=0, ddof=1) / np.sqrt(runs.shape[0])
    ax.fill_between(x, mean - se, mean + se, color=line.get_color(), alpha=alpha, lw=0)
    return True


@dataclass(frozen=True)
class CurvePanel:
    """Learning curves of one panel: label -> (episode of each point, (trials, points) rewards)."""

    title: str
    curves: Mapping[str, tuple[np.ndarray, np.ndarray]]
    reference: float | None = None
    """Reference gait's mean displacement, drawn as a dashed line."""
    reference_label: str = "reference gait"
    """What the dashed line is, in the legend (beside its value)."""
    ylabel: str | None = None
    """This panel's own y axis (a difference, say): the panels of a figure with one share no y axis."""
    marks: Sequence[int] = field(default_factory=tuple)
    """Episodes to mark with a thin vertical line (growth stage ends)."""


_LEGEND_ENTRIES_INSIDE = 5
_LEGEND_LABEL_INSIDE = 50
"""A legend of at most that many entries, none longer than this many characters, goes where it
covers the least of its panel; a longer one goes under it (inside, it would hide the curves)."""


def curves_png(panels: Sequence[CurvePanel], *, title: str, ylabel: str = "reward (eastward displacement)") -> bytes:
    """Mean curve with a ± standard-error band per label, one panel per entry (``ylabel`` for those
    without their own)."""
    plt = _plt()
    cols = min(len(panels), 3)
    rows = -(-len(panels) // cols)
    entries = max(len(p.curves) + (p.reference is not None) for p in panels)
    longest = max((len(label) for p in panels for label in p.curves), default=0)
    below = entries > _LEGEND_ENTRIES_INSIDE or longest > _LEGEND_LABEL_INSIDE
    height = 3.6 + (0.12 * entries if below else 0.0)
    own_y = any(p.ylabel is not None for p in panels)
    fig, axes = plt.subplots(rows, cols, figsize=(4.6 * cols, height * rows), dpi=110, squeeze=False,
                             sharey=not own_y)
    for ax, panel in zip(axes.flat, panels):
        for label, (x, runs) in panel.curves.items():
            runs = np.atleast_2d(np.asarray(runs, dtype=np.float64))
            if runs.size == 0:
                continue
            mean_with_band(ax, x, runs, label=f"{label} (n={runs.shape[0]})", lw=1.2, alpha=0.2)
        for m in panel.marks:
            ax.axvline(m, color="0.6", lw=0.6, ls=":")
        if panel.reference is not None:
            ax.axhline(panel.reference, color="k", ls="--", lw=0.8,
                       label=f"{panel.reference_label} ({panel.reference:.1f})")
        ax.set_title(panel.title, fontsize=9)
        ax.set_xlabel("episode")
        ax.grid(alpha=0.3)
        if below:
            ax.legend(fontsize=6.5, loc="upper center", bbox_to_anchor=(0.5, -0.24))
        else:
            ax.legend(fontsize=6.5, loc="best")
    for k, (ax, panel) in enumerate(zip(axes.flat, panels)):
        if panel.ylabel is not None or k % cols == 0:
            ax.set_ylabel(panel.ylabel or ylabel, fontsize=8)
    for ax in list(axes.flat)[len(panels):]:
        ax.set_visible(False)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return _png(fig)


def bars_png(groups: Sequence[str], series: Mapping[str, tuple[Sequence[float], Sequence[float]]], *,
             title: str, ylabel: str, ymax: float | None = None) -> bytes:
    """Grouped bars with standard-error whiskers: series label -> (mean per group, s.e. per group)."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(9, 4.2), dpi=110)
    width = 0.8 / max(1, len(series))
    x = np.arange(len(groups))
    for k, (label, (means, ses)) in enumerate(series.items()):
        ax.bar(x + (k - (len(series) - 1) / 2) * width, np.nan_to_num(means), width, yerr=np.nan_to_num(ses),
               capsize=2, label=label)
    ax.set_xticks(x, groups)
    ax.set_ylabel(ylabel)
    if ymax is not None:
        ax.set_ylim(0, ymax)
    ax.set_title(title, fontsize=10)
    ax.grid(axis="y", alpha=0.3)
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    return _png(fig)


@dataclass(frozen=True)
class LinePanel:
    """One panel of lines with error bars: label -> (x, mean, s.e.)."""

    title: str
    ylabel: str
    lines: Mapping[str, tuple[Sequence[float], Sequence[float], Sequence[float]]]
    xlabel: str = ""
    logx: bool = False
    bands: bool = False
    """Draw the spread as a shaded band around each line instead of error bars."""


def lines_png(panels: Sequence[LinePanel], *, title: str) -> bytes:
    plt = _plt()
    fig, axes = plt.subplots(1, len(panels), figsize=(4.8 * len(panels), 3.8), dpi=110, squeeze=False)
    for ax, panel in zip(axes[0], panels):
        colours: dict[str, str] = {}
        for label, (x, m, se) in panel.lines.items():
            ref = "reference" in label
            colour = colours.setdefault(label.split(",")[0], f"C{len(colours)}")
            if panel.bands:
                x, m, se = (np.asarray(v, dtype=np.float64) for v in (x, m, se))
                ax.plot(x, m, marker="o", ms=4, lw=1.2, color=colour, label=label)
                ax.fill_between(x, m - se, m + se, color=colour, alpha=0.2, lw=0)
                continue
            ax.errorbar(x, m, yerr=se, marker="x" if ref else "o", ms=4, capsize=3, lw=0.9 if ref else 1.2,
                        ls="--" if ref else "-", color=colour, label=label)
        if panel.logx:
            ax.set_xscale("log", base=2)
            ax.set_xticks(sorted({v for x, _, _ in panel.lines.values() for v in x}))
            from matplotlib.ticker import ScalarFormatter

            ax.get_xaxis().set_major_formatter(ScalarFormatter())
        ax.set_title(panel.title, fontsize=9)
        ax.set_xlabel(panel.xlabel)
        ax.set_ylabel(panel.ylabel)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return _png(fig)
