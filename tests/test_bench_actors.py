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
    small = CASES[:3]  # the 1,000-actor case is the same measurement, at a size CI does not need
    bench_actors(episodes=2, big_episodes=1, steps=2, rounds=2, pings=50, json_path=str(out), cases=small)
    doc = json.loads(out.read_text())
    assert doc["rtt_us"] > 0 and doc["asyncio_rtt_us"] > 0
    assert CASES == ("5x3-sequential", "5x3-snapshot", "10x10-sequential", "40x25-snapshot")
    assert [c["case"] for c in doc["cases"]] == list(small)
    for c in doc["cases"]:
        assert FIELDS <= set(c)
        for name in FIELDS - {"case"}:
            assert isinstance(c[name], float) and math.isfinite(c[name]) and c[name] > 0, (c["case"], name)
        assert c["ratio_skeleton"] == pytest.approx(c["episode_ms"] / c["skeleton_ms"])
        assert c["episodes_per_s"] == pytest.approx(1e3 / c["episode_ms"])
    assert "5x3-snapshot" in capsys.readouterr().out


@pytest.mark.parametrize("flags, says", [(["--json", "X"], "--actors"), (["--cases", "5x3-snapshot"], "--actors"),
                                         (["--actors", "--cases", "5x3,40x25-snapshot", "--json", "X"], "use some of")])
def test_json_or_cases_without_actors_and_an_unknown_case_are_refused(tmp_path, capsys, flags, says):
    out = tmp_path / "bench.json"
    with pytest.raises(SystemExit) as exit_:
        main(["bench", *(str(out) if f == "X" else f for f in flags)])
    assert exit_.value.code == 2
    assert says in capsys.readouterr().err
    assert not out.exists()
