"""The numba cache folder follows the package's source, so an edited callee never runs stale code."""

from __future__ import annotations

import shutil

from zerowbc_envs.utils import numba_cache


def test_editing_any_source_file_moves_the_cache_folder(tmp_path):
    package = tmp_path / "pkg"
    shutil.copytree(numba_cache.PACKAGE, package, ignore=shutil.ignore_patterns("__pycache__"))
    before = numba_cache.source_digest(package)
    assert numba_cache.source_digest(package) == before  # stable
    rewards = package / "tasks" / "tracking" / "rewards.py"
    rewards.write_text(rewards.read_text() + "\n# an edit in a file the kernel only calls into\n")
    assert numba_cache.source_digest(package) != before


def test_an_explicit_numba_cache_dir_wins(monkeypatch, tmp_path):
    import numba

    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "mine"))
    monkeypatch.setattr(numba.config, "CACHE_DIR", str(tmp_path / "mine"))
    numba_cache.configure()
    assert numba.config.CACHE_DIR == str(tmp_path / "mine")


def test_old_source_versions_are_pruned(monkeypatch, tmp_path):
    import numba

    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    monkeypatch.setattr(numba.config, "CACHE_DIR", numba.config.CACHE_DIR)
    root = tmp_path / "zerowbc" / "numba"
    for i in range(5):
        (root / f"old{i}").mkdir(parents=True)
    numba_cache.configure()
    kept = sorted(p.name for p in root.iterdir())
    assert numba.config.CACHE_DIR == str(root / numba_cache.source_digest())
    assert len(kept) == numba_cache.KEEP and numba_cache.source_digest() in kept
