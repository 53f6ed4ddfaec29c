"""Paired differences by seed with their 95 % t-interval: what the reports and srmr compare state."""

import math

import numpy as np
import pytest

from srmr_actors.experiments.intervals import paired, t_quantile
from tools.compare import Curves, _paired_lines


def test_the_interval_is_the_t_interval_of_the_per_seed_differences():
    a = {s: v for s, v in enumerate([10.0, 12.0, 9.0, 11.0, 13.0])}
    b = {s: v for s, v in enumerate([9.0, 11.5, 9.5, 10.0, 12.0])}
    d = np.array([a[s] - b[s] for s in a])
    half = 2.776 * d.std(ddof=1) / math.sqrt(5)
    p = paired(a, b)
    assert (p.n, p.mean) == (5, pytest.approx(d.mean()))
    assert (p.low, p.high) == (pytest.approx(d.mean() - half), pytest.approx(d.mean() + half))
    assert p.words().endswith("indistinguishable at n = 5") and p.low < 0 < p.high


def test_only_seeds_both_ran_are_paired_and_the_words_follow_the_interval():
    p = paired({0: 2.0, 1: 3.0, 2: 2.5, 9: 100.0}, {0: 1.0, 1: 1.9, 2: 1.6, 5: -100.0})
    assert p.n == 3 and p.low > 0 and "higher at n = 3" in p.words()
    assert paired({0: 1.0}, {1: 1.0}).n == 0 and paired({0: 1.0}, {0: 0.5}).words().startswith("+0.50 (n = 1")
    assert t_quantile(9) == pytest.approx(2.262) and t_quantile(200) == pytest.approx(1.972, abs=2e-3)


def test_compare_prints_the_paired_difference_when_directories_share_seeds(capsys):
    rng = np.random.default_rng(0)
    base = rng.normal(10, 2, size=(6, 50))
    a = Curves("a", base, {}, 6, tuple(range(6)))
    b = Curves("b", base - 1.0 + rng.normal(0, 0.1, size=(6, 50)), {}, 6, tuple(range(6)))
    other = Curves("c", base, {}, 6, tuple(range(10, 16)))
    _paired_lines([a, b, other], last=20)
    out = capsys.readouterr().out
    assert "b minus a, paired by seed (95 % t-interval): -1.0" in out and "lower at n = 6" in out
    assert "c minus a" not in out  # no seed in common: no pairing claimed
