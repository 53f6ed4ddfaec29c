"""--config FILE, --force and srmr compare, as a user runs them (subprocesses with timeouts)."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
import uuid
from pathlib import Path

import numpy as np
import pytest

from srmr_actors.transport.config import free_port

SRMR = [sys.executable, "-m", "tools.cli"]
ROOT = Path(__file__).resolve().parents[1]


def srmr(*args, timeout=240):
    return subprocess.run([*SRMR, *map(str, args)], cwd=ROOT, capture_output=True, text=True, timeout=timeout)


def _net():
    return ["--run-id", f"c{uuid.uuid4().hex[:10]}", "--endpoint", f"tcp/127.0.0.1:{free_port()}"]


def _theta(out: Path) -> np.ndarray:
    with np.load(out / "policy.npz") as z:
        return z["theta"].copy()


def test_run_with_a_previous_runs_config_json_reproduces_its_theta(tmp_path):
    first, again = tmp_path / "run", tmp_path / "again"
    p = srmr("run", "--shape", "3x2", "--episodes", "4", "--steps", "10", "--rounds", "2", "--seed", "5",
             "--alpha", "0.05", "--procs", "2", "--quiet", "--out", first, *_net())
    assert p.returncode == 0, p.stderr
    p = srmr("run", "--config", first / "config.json", "--out", again, "--quiet", *_net())
    assert p.returncode == 0, p.stderr
    saved = [json.loads((d / "config.json").read_text()) for d in (first, again)]
    assert saved[0]["config"] == saved[1]["config"] and saved[1]["config"]["seed"] == 5
    assert saved[0]["options"]["run"] != saved[1]["options"]["run"]  # a fresh run id, not the old one's
    assert np.abs(_theta(first)).sum() > 0 and np.array_equal(_theta(first), _theta(again))


def test_flags_beside_a_config_win_and_toml_sets_the_same_fields(tmp_path):
    base = tmp_path / "base"
    assert srmr("learn", "--shape", "3x2", "--episodes", "40", "--seed", "3", "--learner", "agree-all",
                "--out", base, "--quiet").returncode == 0
    same, other = tmp_path / "same", tmp_path / "other"
    assert srmr("learn", "--config", base / "config.json", "--out", same, "--quiet").returncode == 0
    assert np.array_equal(_theta(base), _theta(same))
    assert srmr("learn", "--config", base / "config.json", "--seed", "4", "--out", other, "--quiet").returncode == 0
    cfg = json.loads((other / "config.json").read_text())["config"]
    assert (cfg["seed"], cfg["learner"], cfg["episodes"]) == (4, "agree-all", 40)
    assert not np.array_equal(_theta(base), _theta(other))
    toml = tmp_path / "c.toml"
    toml.write_text('episodes = 30\nsupport-rule = "no-overhang"\n[config]\nshape = "3x2"\nsupport = "1hop"\n')
    out = tmp_path / "toml"
    p = srmr("learn", "--config", toml, "--episodes", "20", "--out", out, "--quiet")
    assert p.returncode == 0, p.stderr
    cfg = json.loads((out / "config.json").read_text())["config"]
    assert (cfg["episodes"], cfg["shape"], cfg["support"], cfg["support_rule"]) == (20, "3x2", "1hop", "no-overhang")
    assert len(list(csv.DictReader((out / "metrics.csv").open()))) == 20


@pytest.mark.parametrize("text, message", [
    ("episodes = 10\nfoo = 1\n", "unknown settings ['foo']"),
    ("episodes = \n", "not TOML"),
    ("[elsewhere]\nepisodes = 1\n", "unknown tables"),
    ("loss = 0.1\n", "srmr learn takes no loss"),
])
def test_a_bad_config_file_is_refused_with_one_line_and_writes_nothing(tmp_path, text, message):
    toml = tmp_path / "bad.toml"
    toml.write_text(text)
    p = srmr("learn", "--config", toml, "--out", tmp_path / "x")
    assert p.returncode == 2 and message in p.stderr and "Traceback" not in p.stderr
    assert not (tmp_path / "x").exists()


def test_a_directory_holding_another_run_is_refused_unless_force_empties_it(tmp_path):
    out = tmp_path / "r"
    assert srmr("learn", "--shape", "3x2", "--episodes", "30", "--out", out, "--quiet").returncode == 0
    (out / "eval.gif").write_bytes(b"GIF89a old")
    before = (out / "metrics.csv").read_text()
    p = srmr("learn", "--shape", "3x2", "--episodes", "10", "--out", out, "--quiet")
    assert p.returncode == 2 and "holds another run" in p.stderr and "--force" in p.stderr
    assert (out / "metrics.csv").read_text() == before and (out / "eval.gif").exists()
    p = srmr("learn", "--shape", "3x2", "--episodes", "10", "--out", out, "--quiet", "--force")
    assert p.returncode == 0, p.stderr
    assert not (out / "eval.gif").exists() and len((out / "metrics.csv").read_text().splitlines()) == 11


def test_compare_overlays_trials_with_their_standard_error_and_prints_a_table(tmp_path):
    trials, single = tmp_path / "trials", tmp_path / "single"
    assert srmr("learn", "--shape", "3x2", "--episodes", "60", "--learner", "centralized", "--trials", "3", "--procs",
                "1", "--out", trials, "--quiet").returncode == 0
    assert srmr("learn", "--shape", "3x2", "--episodes", "40", "--learner", "local", "--out", single,
                "--quiet").returncode == 0
    png = tmp_path / "cmp.png"
    p = srmr("compare", trials, single, "--out", png, "--last", "20")
    assert p.returncode == 0, p.stderr
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    rows = {line.split()[0]: line.split() for line in p.stdout.splitlines() if line.startswith(str(tmp_path))}
    per_trial = [np.mean([float(r["reward"]) for r in csv.DictReader(f.open())][-20:])
                 for f in sorted(trials.glob("trials/trial-*/metrics.csv"))]
    row = rows[str(trials)]
    assert row[1:7] == ["centralized", "3x2", "sequential", "3", "60", "0-2"]  # srmr learn's seeds seed..seed+N-1
    assert float(row[7]) == pytest.approx(np.mean(per_trial), abs=1e-3)
    assert float(row[9]) == pytest.approx(np.std(per_trial, ddof=1) / np.sqrt(3), abs=1e-3)
    assert rows[str(single)][1:7] == ["local", "3x2", "sequential", "1", "40", "0"]
    kept = tmp_path / "mean-only"  # the repository keeps a 10-trial control's mean curve, not its trials/
    kept.mkdir()
    for name in ("metrics.csv", "config.json", "summary.json"):
        (kept / name).write_text((trials / name).read_text())
    p = srmr("compare", kept, "--out", png, "--last", "20")
    row = next(line for line in p.stdout.splitlines() if line.startswith(str(kept)))
    assert p.returncode == 0 and row.split()[4:7] == ["3", "60", "0-2"], p.stdout  # three trials, not one
    assert float(row.split()[7]) == pytest.approx(np.mean(per_trial), abs=1e-3)  # their mean, exactly
    assert "±" not in row and "not kept" in row  # no standard error made up from one curve
    actor_trial = tmp_path / "experiment-run"  # an experiment's run over Zenoh: its config is in trial.json
    actor_trial.mkdir()
    (actor_trial / "metrics.csv").write_text((single / "metrics.csv").read_text())
    config = json.loads((single / "config.json").read_text())["config"]
    (actor_trial / "trial.json").write_text(json.dumps({"config": {**config, "activation": "snapshot"}}))
    p = srmr("compare", single, actor_trial, "--out", png)
    rows = {line.split()[0]: line.split() for line in p.stdout.splitlines() if line.startswith(str(tmp_path))}
    assert p.returncode == 0 and rows[str(actor_trial)][1:6] == ["local", "3x2", "snapshot", "1", "40"], p.stdout
    p = srmr("compare", trials, tmp_path / "nothing", "--out", png)
    assert p.returncode == 2 and "holds no metrics.csv" in p.stderr
    p = srmr("compare", trials, single, "--out", png, "--first", "30", "--last", "10")  # the same first episodes
    assert p.returncode == 0, p.stderr
    rows = {line.split()[0]: line.split() for line in p.stdout.splitlines() if line.startswith(str(tmp_path))}
    first = np.mean([float(r["reward"]) for r in csv.DictReader((single / "metrics.csv").open())][20:30])
    assert rows[str(single)][5] == "30" and rows[str(trials)][5] == "30"
    assert float(rows[str(single)][7]) == pytest.approx(first, abs=1e-3)
    p = srmr("compare", trials, "--out", png, "--first", "0")
    assert p.returncode == 2 and "--first 0" in p.stderr and len(p.stderr.strip().splitlines()) == 1


def test_compare_names_the_settings_that_differ_and_the_window_it_averaged(tmp_path, capsys, monkeypatch):
    import tools.compare
    from srmr_actors.config import RunConfig
    from tools.compare import compare
    from tools.results import write_config, write_csv

    runs = {"a": (RunConfig(seed=1), 200), "b": (RunConfig(alpha=0.01, seed=2), 200),
            "c": (RunConfig(learner="centralized", episodes=50), 50)}
    for name, (cfg, episodes) in runs.items():
        (tmp_path / name).mkdir()
        write_config(tmp_path / name, cfg, seed=cfg.seed)
        write_csv(tmp_path / name / "metrics.csv", {"episode": np.arange(1, episodes + 1),
                                                     "reward": np.arange(episodes) % 7.0})
    legends = []  # the figure's legend: the curves' labels as plot_curves receives them
    plot = tools.compare.plot_curves
    monkeypatch.setattr(tools.compare, "plot_curves",
                        lambda out, curves, **kw: legends.append(list(curves)) or plot(out, curves, **kw))
    compare([tmp_path / "a", tmp_path / "b"], tmp_path / "ab.png")
    ab = capsys.readouterr().out
    compare([tmp_path / "a", tmp_path / "c"], tmp_path / "ac.png", last=100)
    ac = capsys.readouterr().out
    assert ab.splitlines()[:3] == ["settings that differ (seeds aside): alpha",  # not the seeds: the table has them
                                   f"  {tmp_path / 'a'}: alpha=0.002", f"  {tmp_path / 'b'}: alpha=0.01"]
    assert "reward over the last 200 episodes" in ab and "1000" not in ab  # 200-episode runs: the last 200
    assert legends[0] == ["a: alpha=0.002", "b: alpha=0.01"]  # the folders both sit in left out
    assert ac.splitlines()[0] == "settings that differ (seeds aside): episodes, learner, theta_rounds"
    assert "the last E episodes (E: at most 100, on each row)" in ac
    rows = {line.split()[0]: line for line in ac.splitlines() if line.startswith(str(tmp_path))}
    assert rows[str(tmp_path / "a")].endswith(f"{np.mean(np.arange(100, 200) % 7.0):+.3f} (E = 100)")
    assert rows[str(tmp_path / "c")].endswith(f"{np.mean(np.arange(50) % 7.0):+.3f} (E = 50)")
    gathered = tmp_path / "ab" / "trials"  # runs gathered as trials, with no config of their own: theirs
    gathered.mkdir(parents=True)
    for k, name in enumerate("ab"):
        (gathered / f"trial-00{k}").symlink_to(tmp_path / name)
    compare([tmp_path / "ab", tmp_path / "c"], tmp_path / "abc.png")
    abc = capsys.readouterr().out
    assert abc.splitlines()[:2] == ["settings that differ (seeds aside): alpha, episodes, learner, theta_rounds",
                                    f"  {tmp_path / 'ab'}: alpha=varies, episodes=200, learner=agree-all, theta_rounds=1"]
    rows = {line.split()[0]: line.split() for line in abc.splitlines() if line.startswith(str(tmp_path))}
    assert rows[str(tmp_path / "ab")][1:7] == ["agree-all", "5x3", "sequential", "2", "200", "1,2"]


def test_learn_run_world_modules_and_the_api_share_every_default_and_its_help():
    from dataclasses import fields

    from srmr_actors.config import RunConfig
    from tools.cli import build_parser

    commands = build_parser()._subparsers._group_actions[0].choices
    flags = {name: {a.dest: a for a in commands[name]._actions} for name in ("learn", "run", "world", "modules")}
    for field in fields(RunConfig):
        given = [(a.default, a.help) for command in flags.values() if (a := command.get(field.name))]
        assert len(set(given)) == 1 and given[0][0] == RunConfig.__dataclass_fields__[field.name].default, given
    assert (RunConfig().learner, RunConfig().episodes) == ("agree-all", 200)  # the quick start's run
    assert "(default: agree-all)" in flags["run"]["learner"].help and "(default: 200)" in flags["learn"]["episodes"].help


def test_agree_and_run_read_actor_options_from_a_config_and_flags_still_win(tmp_path):
    from tools.cli import build_parser
    from tools.config_file import apply_config_file
    from tools.flags import config_from_args, options_from_args

    toml = tmp_path / "a.toml"
    toml.write_text('rounds = 7\nmode = "async"\n[options]\ndelay = "exp:2ms"\nloss = 0.1\nfree-tick = 0.005\n')
    parser = build_parser()
    for argv in (["agree", "--config", str(toml), "--loss", "0.2"], ["run", "--config", str(toml), "--loss", "0.2"]):
        args = apply_config_file(parser, argv, parser.parse_args(argv))
        cfg, opts = config_from_args(args), options_from_args(args)
        assert (cfg.rounds, cfg.mode, opts.delay, opts.loss) == (7, "async", "exp:2ms", 0.2)
        assert opts.free_tick == 0.005  # an ActorOptions field no flag sets


def test_compare_reads_a_zenoh_runs_shim_as_its_agreements_delay_and_loss(tmp_path, capsys):
    """A run over Zenoh beside its twin: the shim's delay and loss are what its agreement met, so with
    the same delay and loss only the engine and the round time (real, not a setting) differ."""
    from srmr_actors.config import RunConfig
    from tools.compare import compare
    from tools.results import write_config, write_csv

    (tmp_path / "zenoh").mkdir()
    (tmp_path / "zenoh" / "config.json").write_text(json.dumps(
        {"config": RunConfig(mode="async").to_dict(), "engine": "actors", "options": {"delay": "exp:1ms", "loss": 0.1}}))
    (tmp_path / "twin").mkdir()
    write_config(tmp_path / "twin", RunConfig(mode="async", agree_delay="exp:1ms", agree_loss=0.1), engine="in-process")
    for name in ("zenoh", "twin"):
        write_csv(tmp_path / name / "metrics.csv", {"episode": np.arange(1, 51), "reward": np.arange(50) % 5.0})
    compare([tmp_path / "zenoh", tmp_path / "twin"], tmp_path / "zt.png")
    assert capsys.readouterr().out.splitlines()[:3] == [
        "settings that differ (seeds aside): round_time, engine",
        f"  {tmp_path / 'zenoh'}: round_time=real, engine=actors",
        f"  {tmp_path / 'twin'}: round_time=1ms, engine=in-process"]
