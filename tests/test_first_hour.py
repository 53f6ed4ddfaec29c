"""What a new user meets in the first hour: the progress bar while numba compiles, metrics.csv's
per-episode message counts, figures a paper can print, `srmr trace info`'s table, suggestions for a
mistyped flag, and a non-policy file named as such."""

from __future__ import annotations

import csv
import io
import time

import numpy as np
import pytest
from PIL import Image

from srmr_actors.config import RunConfig
from srmr_actors.policy import load_policy
from srmr_actors.trace.info import format_info, trace_info
from srmr_actors.trace.reader import read_trace
from srmr_actors.trace.render import Convergence, convergence_png
from srmr_actors.trace.writer import TraceWriter
from srmr_actors.transport import keys
from srmr_actors.transport.codec import WORLD, Header, encode
from tools import cli
from tools.episode_bar import COMPILING, EpisodeBar
from tools.evaluate import evaluate
from tools.results import plot_curves, smoothing_window


def test_the_bar_says_compiling_until_the_first_episodes_and_counts_its_rate_from_them():
    out = io.StringIO()
    bar = EpisodeBar(total=200, unit="ep", file=out, mininterval=0)
    assert COMPILING in out.getvalue()
    bar.start_t -= 30  # as if compiling took 30 s
    bar.update(1)
    bar.update(1)
    assert bar.format_dict["elapsed"] < 5  # the clock restarted at the first episode
    assert bar.format_dict["initial"] == 1 and bar.n == 2
    assert COMPILING not in out.getvalue().splitlines()[-1].split("\r")[-1]
    bar.close()


def _recorded(monkeypatch, method: str) -> list[dict]:
    """The calls of matplotlib's ``Axes.<method>``: what a figure was labelled."""
    from matplotlib.axes import Axes

    calls: list[dict] = []
    real = getattr(Axes, method)
    monkeypatch.setattr(Axes, method,
                        lambda ax, *a, **kw: calls.append({"args": a, **kw}) or real(ax, *a, **kw))
    return calls


def test_the_learning_curve_is_smoothed_over_a_window_that_grows_with_the_run(tmp_path, monkeypatch):
    assert [smoothing_window(e) for e in (10, 200, 2000, 10**6)] == [1, 10, 100, 1000]
    legends = _recorded(monkeypatch, "legend")
    plot_curves(tmp_path / "c.png", {"agree-all": np.random.default_rng(0).random((1, 200))}, title="t")
    assert legends[-1]["title"] == "curves: trailing mean over 10 episodes"


def test_each_band_has_its_curves_colour_when_a_curve_before_it_has_no_band(tmp_path, monkeypatch):
    from matplotlib.axes import Axes
    from matplotlib.colors import to_rgb

    axes = []
    real = Axes.fill_between
    monkeypatch.setattr(Axes, "fill_between", lambda ax, *a, **kw: axes.append(ax) or real(ax, *a, **kw))
    rng = np.random.default_rng(0)
    plot_curves(tmp_path / "c.png", {"one run": rng.random((1, 200)), "three runs": rng.random((3, 200)),
                                     "two runs": rng.random((2, 200))}, title="t")
    ax = axes[0]
    banded = [line for line in ax.get_lines() if line.get_label().startswith(("three", "two"))]
    assert [to_rgb(line.get_color()) for line in banded] == [to_rgb(band.get_facecolor()[0])
                                                             for band in ax.collections]


def test_the_agreement_plot_is_labelled_by_what_it_shows(monkeypatch):
    ylabels = _recorded(monkeypatch, "set_ylabel")
    conv = Convergence(np.arange(3), np.array([1.0, 0.1, 0.01]), np.array([0.5, 0.05, 0.005]),
                       np.array([3, 3, 3]))
    Image.open(io.BytesIO(convergence_png(conv, "t")))
    assert ylabels[-1]["args"][0].startswith("spread and error of the modules")


def test_an_evaluation_gif_is_at_least_480_pixels_wide(tmp_path, capsys):
    gif = tmp_path / "gait.gif"
    assert evaluate(None, gait=True, runs=1, steps=10, gif=str(gif)) == 0
    assert Image.open(gif).size[0] >= 480


def test_trace_info_is_a_table_by_module_number_with_each_keys_schema(tmp_path):
    run, path = "r", tmp_path / "t.mcap"
    with TraceWriter(path, {"config": RunConfig(shape="11x1").to_json(), "options": "{}"}) as w:
        for seq, mid in enumerate([10, 2, 1, 2]):
            t0 = time.time_ns()
            body = {"obs": 5, "mask": 3, "turn": mid}
            w.add(keys.obs(run, mid), encode(Header(run, 0, seq, WORLD, 0, t0), body), t0)
        w.add(keys.world_ctl(run), encode(Header(run, 0, 0, WORLD, 0, t0), {"cmd": "stop", "reason": "x"}),
              t0)
    table = format_info(trace_info(read_trace(path))).splitlines()
    head = next(i for i, line in enumerate(table) if line.split()[:3] == ["key", "schema", "messages"])
    rows = [line.split()[:3] for line in table[head + 1:head + 5]]
    assert rows == [["srmr/r/world/ctl", "srmr.ctl", "1"], ["srmr/r/m/1/obs", "srmr.obs", "1"],
                    ["srmr/r/m/2/obs", "srmr.obs", "2"], ["srmr/r/m/10/obs", "srmr.obs", "1"]]


@pytest.mark.parametrize("argv, hint", [
    (["learn", "--episode", "3"], "did you mean --episodes?"),  # a prefix is not taken for the flag
    (["learn", "--episdes=3"], "did you mean --episodes?"),
    (["lern"], "did you mean learn?"),
    (["trace", "inf", "x.mcap"], "did you mean info?"),
    (["learn", "--learner", "agree-al"], "did you mean agree-all?"),
])
def test_a_mistyped_flag_or_subcommand_is_refused_with_the_nearest_one(capsys, argv, hint):
    with pytest.raises(SystemExit) as exit_:
        cli.main(argv)
    err = capsys.readouterr().err
    assert exit_.value.code == 2 and len(err.strip().splitlines()) == 1 and hint in err


def test_a_file_that_is_no_npz_is_named_not_a_policy_file_in_our_words(tmp_path):
    path = tmp_path / "metrics.csv"
    path.write_text("episode,reward\n1,0.5\n")
    with pytest.raises(ValueError) as err:
        load_policy(path)
    assert str(err.value) == f"{path}: not an srmr policy file (a .npz written by srmr learn or srmr run)"


@pytest.mark.procs
def test_metrics_message_counts_are_per_episode(tmp_path):
    import srmr

    cfg = RunConfig(shape="3x2", episodes=3, steps=4, learner="agree-all", seed=0)
    srmr.run_actors(cfg, srmr.ActorOptions(procs=1), tmp_path)
    rows = list(csv.DictReader((tmp_path / "metrics.csv").open()))
    rounds = cfg.rounds + cfg.theta_rounds
    # every module: one action a timestep, one value a round, one end-of-episode report
    assert [int(r["module_messages"]) for r in rows] == [cfg.n_modules * (cfg.steps + rounds + 1)] * 3
    assert [int(r["agree_messages"]) for r in rows] == [cfg.n_modules * rounds] * 3
