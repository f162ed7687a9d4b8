"""The JIT cache is named by the sources jitted code is built from, so an edit to a control law is flown.

numba notices a change to a cached function's own file only; the cascade compiled in control/inner_loop.py
holds the rate law of control/rate.py, so an edited law would fly as it was (seen before this test: a rate
gain scaled by 1.5 changed nothing until the cache was deleted).
"""

import os
from pathlib import Path

from mavfleet.autopilot import jit


def test_the_stamp_changes_with_any_source_under_the_folders_and_only_with_them(tmp_path) -> None:
    a, b = tmp_path / "a", tmp_path / "b"
    a.mkdir()
    b.mkdir()
    (a / "law.py").write_text("K = 1.0\n")
    (b / "sub").mkdir()
    (b / "sub" / "other.py").write_text("X = 2\n")
    stamp = jit.source_stamp.__wrapped__  # unmemoised: the files change under it here
    first = stamp((a, b))
    assert stamp((a, b)) == first
    (a / "notes.txt").write_text("not a source")
    assert stamp((a, b)) == first
    (a / "law.py").write_text("K = 1.5\n")  # an edited law
    edited = stamp((a, b))
    assert edited != first
    (b / "sub" / "new.py").write_text("")  # a new module, empty
    assert stamp((a, b)) not in (first, edited)


def test_the_autopilots_laws_cache_by_its_sources_and_the_worlds_bodies_by_both(monkeypatch, tmp_path) -> None:
    import mavfleet.sitl.world.world as world
    from mavfleet.autopilot.control import rate

    # what numba uses: the folder its dispatchers were given when they were defined, in this environment
    assert world.rigid_body_steps._cache._cache_path.startswith(jit.cache_dir(world.__file__))
    if not (os.environ.get("MAVFLEET_NUMBA_CACHE") or os.environ.get("NUMBA_CACHE_DIR")):  # one folder for all
        assert not world.rigid_body_steps._cache._cache_path.startswith(jit.cache_dir(rate.__file__) + os.sep)
    monkeypatch.delenv("MAVFLEET_NUMBA_CACHE", raising=False)
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    base = os.path.join(tmp_path, "mavfleet", "numba")
    world_folder = Path(world.__file__).resolve().parent  # registered by mavfleet.sitl.world, not named by jit.py
    assert jit.jit_sources(rate.__file__) == (jit.AUTOPILOT,)
    assert jit.jit_sources(world.__file__) == (jit.AUTOPILOT, world_folder)
    assert jit.cache_dir(rate.__file__) == os.path.join(base, jit.source_stamp((jit.AUTOPILOT,)))
    assert jit.cache_dir(world.__file__) == os.path.join(base, jit.source_stamp((jit.AUTOPILOT, world_folder)))
    monkeypatch.setenv("MAVFLEET_NUMBA_CACHE", str(tmp_path / "mine"))
    assert jit.cache_dir(world.__file__) == str(tmp_path / "mine")
