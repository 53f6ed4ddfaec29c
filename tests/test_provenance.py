"""A result names the code that produced it: a change to code marks the version dirty, a result under data/ does not."""

from __future__ import annotations

import subprocess

from srmr_actors import provenance


def _git(repo, *args):
    subprocess.run(["git", "-C", str(repo), "-c", "user.name=t", "-c", "user.email=t@t", *args],
                   check=True, capture_output=True, timeout=30)


def test_results_under_data_leave_the_version_clean_and_code_changes_do_not(tmp_path, monkeypatch):
    (tmp_path / "data").mkdir()
    (tmp_path / "data" / "metrics.csv").write_text("episode\n")
    (tmp_path / "engine.py").write_text("x = 1\n")
    _git(tmp_path, "init", "-q")
    _git(tmp_path, "add", ".")
    _git(tmp_path, "commit", "-q", "-m", "first")
    monkeypatch.setattr(provenance, "_ROOT", tmp_path)
    version = provenance.code_version.__wrapped__

    clean = version()
    assert "(git " in clean and not clean.endswith("+dirty)")
    (tmp_path / "data" / "metrics.csv").write_text("episode\n1\n")
    assert version() == clean
    (tmp_path / "engine.py").write_text("x = 2\n")
    assert version().endswith("+dirty)")
