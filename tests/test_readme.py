"""README.md's code runs as written: each ```python block as a script of its own; Quick start: two lines."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()
BLOCKS = re.findall(r"^```python\n(.*?)^```", README, re.S | re.M)

#: a phrase of each block -> what its output must be (a README block without an entry here fails)
OUTPUT = {
    "srmr.run_actors": r"displacement \d+\.\d{3} ± \d+\.\d{3} \(s\.e\., 10 runs\), stuck \d+/10\n"
                       r"10 episodes over Zenoh in \d+ s, [1-9]\d* messages recorded\n",
    "world.parallel_env": r"centre of mass moved [+-]\d+\.\d\d cells east\n",
}


@pytest.mark.procs
@pytest.mark.parametrize("block", BLOCKS, ids=[f"block-{k}" for k in range(len(BLOCKS))])
def test_every_python_block_runs_as_a_script_and_prints_what_it_says(tmp_path, block):
    (tmp_path / "block.py").write_text(block)
    p = subprocess.run([sys.executable, "block.py"], cwd=tmp_path, capture_output=True, text=True,
                       timeout=300)
    assert p.returncode == 0, p.stderr[-3000:]
    expected = [pattern for phrase, pattern in OUTPUT.items() if phrase in block]
    assert len(expected) == 1, "give this README block's expected output in OUTPUT"
    assert re.search(expected[0] + r"\Z", p.stdout), p.stdout
    if "srmr.run_actors" in block:  # the results directory srmr run writes, under a run of its own
        saved = json.loads((tmp_path / "results" / "api-run" / "config.json").read_text())
        assert saved["engine"] == "actors" and saved["run_id"] == saved["options"]["run"] != "srmr"
        assert saved["endpoint"] != "tcp/127.0.0.1:7447" and saved["config"]["episodes"] == 10
        assert (tmp_path / "results" / "api-run" / "learning_curve.png").is_file()


def test_the_quick_start_is_two_command_lines_and_python_blocks_follow():
    block = re.search(r"^## Quick start\n\n```\n(.*?)^```", README, re.S | re.M)
    assert block is not None, "README.md has no Quick start block"
    lines = block[1].strip().splitlines()
    assert len(lines) == 2 and all(line.startswith("python3 -m venv .venv && ") for line in lines), lines
    assert BLOCKS, "README.md has no python block"
