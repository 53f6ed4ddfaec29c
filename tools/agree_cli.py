"""``srmr agree``: agreement alone among module actors over Zenoh, with its convergence (docs/DESIGN.md §4)."""

from __future__ import annotations

import argparse
import csv
import io
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from srmr_actors.actors.launcher import agreement_history, run_actors
from srmr_actors.config import RunConfig
from srmr_actors.learning.agreement import mixing_matrix
from srmr_actors.learning.convergence import Convergence, convergence, second_eigenvalue_modulus
from srmr_actors.transport.options import ActorOptions

from .config_file import add_out_flags
from .flags import add_actor_flags, add_flags, config_from_args, options_from_args
from .results import claim_out, write_atomic, write_config, write_csv

__all__ = ["register", "agree_once", "initial_values", "AgreeRow", "SWEEPS"]

ALL_ALGORITHMS = ("neighbors", "metropolis", "pairwise", "push-sum")
SWEEPS = {"delay": ("0", "500us", "exp:1ms", "exp:2ms", "exp:5ms"), "loss": ("0", "0.05", "0.1", "0.2", "0.3")}


def initial_values(spec: str, n: int, seed: int) -> np.ndarray:
    """random (seeded standard normal), onehot (module 0 holds 1: the mean is 1/N), or V1,V2,..."""
    if spec == "random":
        return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(3,))).normal(size=n)
    if spec == "onehot":
        x = np.zeros(n)
        x[0] = 1.0
        return x
    try:
        x = np.array([float(v) for v in spec.split(",")])
    except ValueError:
        raise ValueError(f"initial values {spec!r}: use random, onehot or a comma list of {n} numbers") from None
    if len(x) != n:
        raise ValueError(f"initial values: {len(x)} given, the shape has {n} modules")
    return x


@dataclass(frozen=True)
class AgreeRow:
    """One line of the printed table."""

    algorithm: str
    mode: str
    setting: str
    rounds: int
    wall_s: float
    messages: int
    max_error: float
    disagreement: float
    time_to_eps: float
    rate: float
    """Measured per-round contraction of the disagreement (geometric mean over the second half)."""
    slem: float
    """|lambda_2| of the round matrix W (nan where W changes per round: pairwise)."""


def agree_once(cfg: RunConfig, opts: ActorOptions, values: np.ndarray, out: Path, eps: float) -> tuple[AgreeRow, Convergence]:
    """One agreement among real module processes; writes agree.csv and convergence.png into ``out``."""
    run_actors(cfg, opts, out, agree_values=values)  # raises RunFailed (one line) if a part failed
    conv = convergence(agreement_history(out), values)
    with (out / "metrics.csv").open() as f:
        messages = sum(int(r["agree_messages"]) for r in csv.DictReader(f))  # per episode
    write_csv(out / "agree.csv", {"round": conv.round, "time_s": conv.time_s, "max_error": conv.max_error,
                                  "disagreement": conv.disagreement, "rms_error": conv.rms_error})
    setting = f"delay={opts.delay} loss={opts.loss}"
    _plot(out / "convergence.png", {f"{cfg.agreement} {cfg.mode}": conv},
          f"{cfg.agreement} ({cfg.mode}) on {cfg.final_shape.name}, {setting}, seed {cfg.seed}")
    row = AgreeRow(cfg.agreement, cfg.mode, setting, int(conv.round[-1]), float(conv.time_s[-1]), messages,
                   float(conv.max_error[-1]), float(conv.disagreement[-1]), conv.time_to(eps),
                   measured_rate(conv.disagreement), _slem(cfg))
    return row, conv


def measured_rate(d: np.ndarray) -> float:
    """Per-round factor by which d shrank over the second half of the rounds (above float noise)."""
    d = d[d > 1e-13]
    half = len(d) // 2
    if len(d) - half < 2:
        return float("nan")
    return float((d[-1] / d[half]) ** (1.0 / (len(d) - 1 - half)))


def _slem(cfg: RunConfig) -> float:
    if cfg.agreement == "pairwise":
        return float("nan")
    return second_eigenvalue_modulus(mixing_matrix(cfg.agreement, np.array(cfg.final_shape.cells)))


def _plot(path: Path, convs: dict[str, Convergence], title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 4), dpi=110)
    for label, c in convs.items():
        a.semilogy(c.round, np.maximum(c.max_error, 1e-17), label=label)
        b.semilogy(c.time_s * 1e3, np.maximum(c.max_error, 1e-17), label=label)
    a.set_xlabel("round")
    b.set_xlabel("wall time (ms)")
    for ax in (a, b):
        ax.set_ylabel("max |x_i - exact mean|")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    plt.close(fig)
    write_atomic(path, buf.getvalue())


def _print(rows: list[AgreeRow]) -> None:
    print(f"{'algorithm':>10} {'mode':>5} {'setting':>24} {'rounds':>6} {'wall s':>7} {'messages':>8} "
          f"{'max error':>10} {'disagree':>10} {'t to eps':>8} {'rate':>6} {'|l2|':>6}")
    for r in rows:
        print(f"{r.algorithm:>10} {r.mode:>5} {r.setting:>24} {r.rounds:>6} {r.wall_s:>7.2f} {r.messages:>8} "
              f"{r.max_error:>10.2e} {r.disagreement:>10.2e} {r.time_to_eps:>8.3f} {r.rate:>6.3f} {r.slem:>6.3f}")


def agree(cfg: RunConfig, opts: ActorOptions, out: Path, *, init: str, eps: float, all_algorithms: bool,
          sweep: str | None, force: bool = False) -> list[AgreeRow]:
    """Run the requested agreements, print the table, write summary.csv and the plots (``out`` is
    refused if it holds another run, unless ``force`` empties it)."""
    out = claim_out(out, force)
    values = initial_values(init, cfg.n_modules, cfg.seed)
    algorithms = ALL_ALGORITHMS if all_algorithms else (cfg.agreement,)
    settings = [(None, None)] if sweep is None else [(sweep, v) for v in SWEEPS[sweep]]
    rows, convs = [], {}
    for alg in algorithms:
        for name, value in settings:
            run_opts = opts.fresh()
            if name == "delay":
                run_opts = run_opts.replace(delay=value)
            elif name == "loss":
                run_opts = run_opts.replace(loss=float(value))
            label = alg if name is None else f"{alg}-{name}-{value}"
            row, conv = agree_once(cfg.replace(agreement=alg), run_opts, values, out / label.replace(":", "_"), eps)
            rows.append(row)
            convs[label] = conv
    _print(rows)
    write_csv(out / "summary.csv", {k: [getattr(r, k) for r in rows] for k in AgreeRow.__dataclass_fields__})
    write_config(out, cfg, options=opts.to_dict(), init=init, initial_values=values.tolist(),
                 exact_mean=float(values.mean()))
    _plot(out / "convergence.png", convs, f"agreement on {cfg.final_shape.name}, {cfg.mode}, init {init}, "
                                          f"seed {cfg.seed}")
    if sweep is not None:
        _plot_sweep(out / f"sweep-{sweep}.png", sweep, rows, eps)
    print(f"results in {out}/ (summary.csv, convergence.png, */agree.csv)")
    return rows


def _plot_sweep(path: Path, sweep: str, rows: list[AgreeRow], eps: float) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 4), dpi=110)
    for alg in dict.fromkeys(r.algorithm for r in rows):
        sel = [r for r in rows if r.algorithm == alg]
        xs = list(range(len(sel)))
        a.semilogy(xs, [max(r.max_error, 1e-17) for r in sel], "o-", label=alg)
        b.plot(xs, [r.time_to_eps for r in sel], "o-", label=alg)
        labels = [r.setting.split()[0 if sweep == "delay" else 1].split("=")[1] for r in sel]
    for ax in (a, b):
        ax.set_xticks(range(len(labels)), labels)
        ax.set_xlabel(sweep)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    a.set_ylabel("final max error")
    b.set_ylabel(f"time to max error < {eps:g} (s)")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    plt.close(fig)
    write_atomic(path, buf.getvalue())


def _main(args: argparse.Namespace) -> int:
    cfg = config_from_args(args).replace(episodes=1, learner="agree-reward", theta_rounds=0)  # agreement alone
    agree(cfg, options_from_args(args), Path(args.out), init=args.init, eps=args.eps,
          all_algorithms=args.all_algorithms, sweep=args.sweep, force=args.force)
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("agree", help="agreement alone among module actors over Zenoh: convergence table and plots")
    add_flags(p, ("shape", "agreement", "rounds", "mode", "staleness", "agree_time", "agree_eps", "seed"),
              rounds=50)
    add_actor_flags(p, ("procs", "round_deadline", "delay", "loss", "per_link", "startup_timeout"),
                    round_deadline=0.2)
    p.add_argument("--init", default="random", help="initial values: random, onehot (to count N) or V1,V2,...")
    p.add_argument("--eps", type=float, default=1e-6, help="error level for 'time to eps' (default: 1e-6)")
    p.add_argument("--all-algorithms", action="store_true", help="run neighbors, metropolis, pairwise, push-sum")
    p.add_argument("--sweep", choices=tuple(SWEEPS), help="run a grid of delays or losses")
    p.add_argument("--out", default="results/agree", help="results directory (default: results/agree)")
    add_out_flags(p)
    p.set_defaults(func=_main)
