"""``srmr bench --actors --json``: the figures' structure from a tiny run (speed is judged by the benchmark)."""

import json
import math

import pytest

from tools.bench_actors import CASES, bench_actors
from tools.cli import main

FIELDS = {"case", "episode_ms", "skeleton_ms", "ratio_skeleton", "critical_path_ms", "ratio", "round_ms",
          "skeleton_round_ms", "round_ratio_skeleton", "round_per_rtt", "msgs_per_s", "episodes_per_s",
          "decision_us"}


def test_json_has_every_field_of_every_case(tmp_path, capsys):
    out = tmp_path / "bench.json"
    bench_actors(episodes=2, big_episodes=1, steps=2, rounds=2, pings=50, json_path=str(out))
    doc = json.loads(out.read_text())
    assert doc["rtt_us"] > 0 and doc["asyncio_rtt_us"] > 0
    assert [c["case"] for c in doc["cases"]] == list(CASES) == ["5x3-sequential", "5x3-snapshot",
                                                                 "10x10-sequential"]
    for c in doc["cases"]:
        assert FIELDS <= set(c)
        for name in FIELDS - {"case"}:
            assert isinstance(c[name], float) and math.isfinite(c[name]) and c[name] > 0, (c["case"], name)
        assert c["ratio_skeleton"] == pytest.approx(c["episode_ms"] / c["skeleton_ms"])
        assert c["episodes_per_s"] == pytest.approx(1e3 / c["episode_ms"])
    assert "5x3-snapshot" in capsys.readouterr().out


def test_json_without_actors_is_refused(tmp_path, capsys):
    out = tmp_path / "bench.json"
    with pytest.raises(SystemExit) as exit_:
        main(["bench", "--json", str(out)])
    assert exit_.value.code == 2
    assert "--actors" in capsys.readouterr().err
    assert not out.exists()
