"""The numba cache is cleared when a source the kernels read changes (puma_gym.fast._cache).

numba only watches each cached function's own file; a callee in another file or a frozen
module-level value (the Annex 4 table, a layout size) would otherwise leave stale kernels.
"""

from __future__ import annotations

from pathlib import Path

from puma_gym.fast import _cache


def _fake_cache(d: Path) -> list[Path]:
    files = [d / "_ctrl.mass_and_bias-52.py311.nbi", d / "_ctrl.mass_and_bias-52.py311.1.nbc"]
    for f in files:
        f.write_bytes(b"compiled")
    return files


def test_a_changed_source_clears_the_cache_once(tmp_path: Path) -> None:
    src = tmp_path / "dynamics.py"
    src.write_text("ANNEX4 = (1.0, 2.0)\n")
    cache = tmp_path / "__pycache__"
    cache.mkdir()
    cached = _fake_cache(cache)
    assert _cache.refresh_stale_cache(cache, [src])  # no stamp yet: cleared, stamped
    assert not any(f.exists() for f in cached)
    cached = _fake_cache(cache)  # numba compiles and caches again
    assert not _cache.refresh_stale_cache(cache, [src])  # same sources: kept
    assert all(f.exists() for f in cached)
    src.write_text("ANNEX4 = (1.0, 2.5)\n")  # a frozen global changes in another file
    assert _cache.refresh_stale_cache(cache, [src])
    assert not any(f.exists() for f in cached)
    other = cache / "kept.pyc"  # only numba's index and data files are removed
    other.write_bytes(b"x")
    src.write_text("ANNEX4 = (3.0,)\n")
    _cache.refresh_stale_cache(cache, [src])
    assert other.exists()


def test_the_digest_covers_the_kernels_and_the_modules_they_freeze() -> None:
    names = {(p.parent.name, p.name) for p in _cache.kernel_sources()}
    assert {("fast", "_ctrl.py"), ("fast", "_batch.py"), ("robot", "dynamics.py"),
            ("robot", "params.py"), ("task", "obstacle.py")} <= names
    assert all(p.is_file() for p in _cache.kernel_sources())


def test_a_user_cache_dir_is_left_alone(monkeypatch, tmp_path: Path) -> None:
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path))
    assert not _cache.refresh_stale_cache()
