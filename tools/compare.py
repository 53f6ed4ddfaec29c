"""``srmr compare DIR...``: several results directories' learning curves on one plot, and a table.

A directory of ``srmr learn --trials N`` (or of an experiment's condition) holds its trials under
``trials/trial-*/``: its curve is their mean with a ± standard-error band, and its table row the
mean ± s.e. over trials of each trial's mean reward over its last episodes. A single-trial
directory (``srmr learn``, ``srmr run``) is one curve, n = 1. A directory that keeps only the mean
of its N trials (their ``trials/`` left out, ``summary.json`` naming N) is that mean, without a band
or a standard error, and says so. Above the table, and in the figure's legend, stand the settings in
which the directories' configs differ, so that a difference of α does not read as one of engines;
the engine is one of them, and a run over Zenoh shows its shim's delay and loss as its agreement's.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from srmr_actors.config import RunConfig
from srmr_actors.experiments.intervals import paired
from srmr_actors.files import read_csv_rows

from .results import plot_curves

__all__ = ["Curves", "compare", "differing_settings", "read_curves", "register"]


@dataclass(frozen=True)
class Curves:
    """The learning curves of one results directory."""

    label: str
    rewards: np.ndarray
    """(trials, episodes) global reward, cells."""
    config: dict
    """The directory's run config ({} when neither config.json nor trial.json is there)."""
    trials: int
    """The trials the curves stand for: the rows of ``rewards``, or N when they are N trials' mean."""
    seeds: tuple = ()
    """The trials' seeds, where the directory says them."""

    @property
    def mean_only(self) -> bool:
        """Only the trials' mean curve is kept: no band, no standard error."""
        return self.trials > len(self.rewards)

    @property
    def seed_text(self) -> str:
        """The seeds as a table cell: 0, 0-9 for a run of consecutive ones, else 0,3,7; ? if unknown."""
        seeds = list(self.seeds)
        if not seeds:
            return "?"
        if len(seeds) > 2 and all(isinstance(x, int) for x in seeds) and seeds == list(range(seeds[0], seeds[-1] + 1)):
            return f"{seeds[0]}-{seeds[-1]}"
        return ",".join(str(x) for x in seeds)


def _rewards(metrics: Path) -> np.ndarray:
    rows = read_csv_rows(metrics)  # a partial last line (a run killed mid-write) is dropped
    if not rows or "reward" not in rows[0]:
        raise ValueError(f"{metrics} has no 'reward' column: not a learning run's metrics")
    try:
        return np.array([float(r["reward"]) for r in rows])
    except (TypeError, ValueError) as exc:  # a row cut short or a value that is no number
        raise ValueError(f"{metrics} is damaged ({type(exc).__name__}: {exc})") from None


REAL = "real"
"""The round time of a run over Zenoh: what its rounds took, not a setting."""


def _stored(directory: Path) -> dict:
    """A run's stored config.json, or (an experiment's run over Zenoh, what it resumes from) trial.json,
    with its config as the run met it: the engine beside the settings, and over Zenoh the shim's delay
    and loss as the agreement's (the config's own are the in-process engine's, unused there)."""
    file = next((f for f in (directory / "config.json", directory / "trial.json") if f.is_file()), None)
    if file is None:
        return {}
    stored = json.loads(file.read_text())
    cfg = dict(stored.get("config") or {})
    if file.name == "trial.json" or stored.get("engine") == "actors":
        shim = stored.get("options") or stored  # trial.json keeps the shim's delay and loss at its top
        cfg.update(engine="actors", agree_delay=shim.get("delay", "0"), agree_loss=shim.get("loss", 0.0),
                   round_time=REAL)
    elif cfg:
        cfg["engine"] = stored.get("engine", "in-process")
    return {**stored, "config": cfg}


def read_curves(path: str | Path, label: str | None = None) -> Curves:
    """A directory's per-trial curves (its ``trials/trial-*/metrics.csv``, else its ``metrics.csv``)."""
    path = Path(path)
    trials = sorted(path.glob("trials/trial-*/metrics.csv"))
    files = trials or [path / "metrics.csv"]
    if not files[0].is_file():
        raise ValueError(f"{path} holds no metrics.csv: not a results directory of srmr learn or srmr run")
    runs = [_rewards(f) for f in files]
    shortest = min(len(r) for r in runs)
    stored = _stored(path)
    cfg = stored.get("config") or _common([_stored(f.parent).get("config", {}) for f in trials])
    n = len(runs)
    if not trials and (path / "summary.json").is_file():  # srmr learn --trials N, its trials/ not kept
        n = max(1, int(json.loads((path / "summary.json").read_text()).get("trials", 1)))
    seeds = stored.get("seeds") or [_stored(f.parent).get("config", {}).get("seed") for f in trials] \
        or [cfg.get("seed")]
    return Curves(label or str(path), np.array([r[:shortest] for r in runs]), cfg, n,
                  tuple(x for x in seeds if x is not None))


def _common(configs: list[dict]) -> dict:
    """What trials gathered into one directory (no config of its own) share, a setting they do not share
    as ``varies``; the seed aside."""
    differ = set(_differing(configs))
    names = dict.fromkeys(name for cfg in configs for name in cfg if name != "seed")
    return {n: "varies" if n in differ else configs[0].get(n) for n in names}


def _completed(config: dict) -> dict:
    """A stored config with the fields it lacks set as such runs had them (as it is, if not a RunConfig's)."""
    extra = {k: config[k] for k in ("engine", "round_time") if k in config and (k == "engine" or config[k] == REAL)}
    try:
        return {**RunConfig.from_dict({k: v for k, v in config.items() if k not in extra}).to_dict(), **extra}
    except (TypeError, ValueError):
        return config


def differing_settings(curves: list[Curves]) -> list[str]:
    """The config settings whose values are not the same in every directory, seeds aside (the table
    shows those), in the config's order."""
    return _differing([_completed(c.config) for c in curves])


def _differing(configs: list[dict]) -> list[str]:
    """The settings (seed aside) whose values are not the same in every config, in the configs' order."""
    names = dict.fromkeys(name for cfg in configs for name in cfg if name != "seed")
    return [n for n in names if len({json.dumps(cfg.get(n), sort_keys=True) for cfg in configs}) > 1]


def _short_labels(labels: list[str]) -> dict[str, str]:
    """Each directory without the folders every one of them sits in: what tells them apart in a legend."""
    parts = [Path(x).parts for x in labels]
    common = 0
    while len(parts) > 1 and all(len(p) > common + 1 and p[common] == parts[0][common] for p in parts):
        common += 1
    return {x: str(Path(*p[common:])) for x, p in zip(labels, parts)}


def _setting(value: object) -> str:
    if isinstance(value, str) and "\n" in value:
        return "ascii"
    if value in ("", None):
        return "-" if value == "" else "?"
    text = f"{value:g}" if isinstance(value, float) else str(value)
    return text if len(text) <= 32 else f"{text[:20]}…{text[-10:]}"  # a measured distribution: its ends


def _settings_text(c: Curves, names: list[str]) -> str:
    """``alpha=0.01, episodes=200``: this directory's values of the settings that differ."""
    return ", ".join(f"{n}={_setting(_completed(c.config).get(n))}" for n in names)


def _tail(c: Curves, last: int) -> tuple[float, float]:
    per_trial = c.rewards[:, -min(last, c.rewards.shape[1]):].mean(axis=1)
    se = per_trial.std(ddof=1) / np.sqrt(len(per_trial)) if len(per_trial) > 1 else float("nan")
    return float(per_trial.mean()), float(se)


def compare(dirs: list[str | Path], out: str | Path, *, last: int = 1000, window: int | None = None,
            first: int | None = None) -> list[Curves]:
    """Plot every directory's curve into ``out`` (PNG) and print a table; returns what was read.

    ``first``: only the first that many episodes of each (runs of different lengths, or one still
    going, compared over the same episodes)."""
    if not dirs:
        raise ValueError("compare needs at least one results directory")
    if first is not None and first < 1:
        raise ValueError(f"--first {first}: need a number of episodes >= 1")
    curves = [read_curves(d) for d in dirs]
    if first is not None:
        curves = [replace(c, rewards=c.rewards[:, :first]) for c in curves]
    labels = [c.label for c in curves]
    if len(set(labels)) < len(labels):
        raise ValueError(f"results directories given twice: {sorted({x for x in labels if labels.count(x) > 1})}")
    differ = differing_settings(curves) if len(curves) > 1 else []
    short = _short_labels(labels)
    legend = {c.label: f"{short[c.label]}: {_settings_text(c, differ)}" if differ else short[c.label] for c in curves}
    plot_curves(out, {legend[c.label]: c.rewards for c in curves}, window=window,
                title="srmr compare: learning curves",
                counts={legend[c.label]: f"mean of n={c.trials}" for c in curves if c.mean_only})
    if differ:
        print(f"settings that differ (seeds aside): {', '.join(differ)}")
        for c in curves:
            print(f"  {c.label}: {_settings_text(c, differ)}")
    elif len(curves) > 1:
        print("settings: the same in every directory (seeds aside)")
    windows = {c.label: min(last, c.rewards.shape[1]) for c in curves}
    same_window = len(set(windows.values())) == 1
    averaged = f"the last {next(iter(windows.values()))} episodes" if same_window else \
        f"the last E episodes (E: at most {last}, on each row)"
    width = max(len(x) for x in labels + ["directory"])
    seed_width = max(len(x) for x in [c.seed_text for c in curves] + ["seeds"])
    print(f"{'directory':<{width}}  {'learner':>12}  {'shape':>5}  {'turns':>10}  {'trials':>6}  {'episodes':>8}  "
          f"{'seeds':>{seed_width}}  reward over {averaged} (mean ± s.e. over trials)")
    for c in curves:
        mean, se = _tail(c, last)
        shape = c.config.get("shape", "?")
        shape = shape if "\n" not in shape else "ascii"
        spread = f" ± {se:.3f}" if np.isfinite(se) else ""
        if c.mean_only:
            spread = " (their mean; the trials' curves are not kept)"
        if not same_window:
            spread += f" (E = {windows[c.label]})"
        print(f"{c.label:<{width}}  {c.config.get('learner', '?'):>12}  {shape:>5}  "
              f"{c.config.get('activation', '?'):>10}  {c.trials:>6}  "
              f"{c.rewards.shape[1]:>8}  {c.seed_text:>{seed_width}}  {mean:+.3f}{spread}")
    _paired_lines(curves, last)
    print(f"plot in {out}")
    return curves


def _per_seed(c: Curves, last: int) -> dict:
    """Each trial's mean reward over its last episodes, by seed (none when the seeds or trials are unknown)."""
    if c.mean_only or len(c.seeds) != len(c.rewards):
        return {}
    tail = c.rewards[:, -min(last, c.rewards.shape[1]):].mean(axis=1)
    return dict(zip(c.seeds, tail.tolist()))


def _paired_lines(curves: list[Curves], last: int) -> None:
    """Each directory against the first, paired by the seeds both ran: n, the mean difference and its
    95 % t-interval, and the ratio's (docs/DESIGN.md §7)."""
    first = _per_seed(curves[0], last)
    for c in curves[1:]:
        d = paired(_per_seed(c, last), first)
        if d.n < 2:
            continue
        r = d.ratio
        print(f"{c.label} minus {curves[0].label}, paired by seed (95 % t-interval): {d.words(3)}; "
              f"ratio {r[0]:.1%} ({r[1]:.1%} to {r[2]:.1%})")


def _main(args: argparse.Namespace) -> int:
    compare(args.dirs, args.out, last=args.last, window=args.window, first=args.first)
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``srmr compare``."""
    p = sub.add_parser("compare", help="overlay the learning curves of results directories and print a table")
    p.add_argument("dirs", nargs="+", metavar="DIR", help="results directories of srmr learn or srmr run")
    p.add_argument("--out", default="compare.png", help="the PNG to write (default: compare.png)")
    p.add_argument("--last", type=int, default=1000, metavar="E",
                   help="the table's reward is the mean over the last E episodes (default: 1000)")
    p.add_argument("--window", type=int, metavar="W",
                   help="smoothing window in episodes (default: 5%% of the longest, at most 1000)")
    p.add_argument("--first", type=int, metavar="E",
                   help="compare the first E episodes of every directory (default: all of them)")
    p.set_defaults(func=_main)
