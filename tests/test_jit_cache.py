"""The JIT cache is named by the sources jitted code is built from, so an edit to a control law is flown.

numba notices a change to a cached function's own file only; the cascade compiled in control/inner_loop.py
holds the rate law of control/rate.py, so an edited law would fly as it was (seen before this test: a rate
gain scaled by 1.5 changed nothing until the cache was deleted).
"""

import os

from mavfleet.autopilot import jit


def test_the_stamp_changes_with_any_source_under_the_folders_and_only_with_them(tmp_path) -> None:
    a, b = tmp_path / "a", tmp_path / "b"
    a.mkdir()
    b.mkdir()
    (a / "law.py").write_text("K = 1.0\n")
    (b / "sub").mkdir()
    (b / "sub" / "other.py").write_text("X = 2\n")
    first = jit.source_stamp([a, b])
    assert jit.source_stamp([a, b]) == first
    (a / "notes.txt").write_text("not a source")
    assert jit.source_stamp([a, b]) == first
    (a / "law.py").write_text("K = 1.5\n")  # an edited law
    edited = jit.source_stamp([a, b])
    assert edited != first
    (b / "sub" / "new.py").write_text("")  # a new module, empty
    assert jit.source_stamp([a, b]) not in (first, edited)


def test_the_default_cache_folder_is_named_by_the_autopilots_and_worlds_sources(monkeypatch, tmp_path) -> None:
    monkeypatch.delenv("MAVFLEET_NUMBA_CACHE", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    folder = jit._cache_dir()
    assert folder == os.path.join(tmp_path, "mavfleet", "numba", jit.source_stamp(jit.JIT_SOURCES))
    assert {p.name for p in jit.JIT_SOURCES} == {"autopilot", "world"}
    assert all((p / "__init__.py").exists() for p in jit.JIT_SOURCES)
    monkeypatch.setenv("MAVFLEET_NUMBA_CACHE", str(tmp_path / "mine"))
    assert jit._cache_dir() == str(tmp_path / "mine")
