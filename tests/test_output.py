"""What the command line prints says what it means: compiling, test seeds, rejected messages."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from tools.run import rejects_line

SRMR = [sys.executable, "-m", "tools.cli"]
ROOT = Path(__file__).resolve().parents[1]


def srmr(*args, timeout=240):
    return subprocess.run([*SRMR, *map(str, args)], cwd=ROOT, capture_output=True, text=True, timeout=timeout)


def test_learn_says_it_compiles_and_evaluate_tests_with_the_protocol_seed(tmp_path):
    out = tmp_path / "r"
    p = srmr("learn", "--shape", "3x2", "--episodes", "30", "--seed", "7", "--out", out)
    assert p.returncode == 0, p.stderr
    assert "compiling (first run only" in p.stderr
    p = srmr("evaluate", out / "policy.npz", "--runs", "3")
    assert p.returncode == 0, p.stderr
    assert "test seed 1000007 (1,000,000 + the learning seed" in p.stdout
    chosen = srmr("evaluate", out / "policy.npz", "--runs", "3", "--seed", "1000007")
    assert chosen.stdout.rsplit(": ", 1)[1] == p.stdout.rsplit(": ", 1)[1]  # the same test runs
    assert "test seed 1000000," in srmr("evaluate", "--gait", "--runs", "2").stdout


def test_rejected_messages_say_whether_they_matter():
    assert rejects_line({"rejects": {"schema": 0}, "module_rejects": {}}).endswith("passed its checks)")
    line = rejects_line({"rejects": {"episode": 2, "run": 0}, "module_rejects": {"episode": 1, "sender": 4}})
    assert line.startswith("rejected messages: 7 (episode 3, sender 4); each was ignored and changed nothing")
    assert "late messages" in line and "world.json" in line
