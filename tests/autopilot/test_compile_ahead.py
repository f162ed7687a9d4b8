"""jit.compile_ahead: on a cold cache a helper process compiles the outer loop's laws (the position loop and the
hover thrust step, control.outer_loop) while the vehicle boots, so `mavfleet run paper` does not wait for them;
a later process loads them from the cache."""

import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

from mavfleet.autopilot.jit import AUTOPILOT, helper_files

WARM_UP = "mavfleet.autopilot.control.outer_loop:compile_for_flight"

_COUNT_COMPILES = """
import sys
from numba.core import event

compiled = []

class Record(event.Listener):
    def on_start(self, ev):
        compiled.append(getattr(ev.data["dispatcher"].py_func, "__name__", "?"))

    def on_end(self, ev):
        pass

event.register("numba:compile", Record())
if sys.argv[1] == "fly":
    from mavfleet.sitl.vehicle import SimVehicle

    v = SimVehicle()
    v.run(2.0)
    v.arm()
    v.takeoff(3.0)
    v.run(8.0)  # spool-up and ramp first (control.takeoff)
    assert v.truth.position_ned_m[2] < -2.0
else:
    from mavfleet.autopilot.control.outer_loop import compile_for_flight

    compiled.clear()
    compile_for_flight()
print(compiled.count("position_to_attitude"), compiled.count("hover_thrust_step"))
"""


def _env(cache) -> dict:
    return {**os.environ, "MAVFLEET_NUMBA_CACHE": str(cache), "NUMBA_CACHE_DIR": str(cache)}


def _compiles_of_the_laws(cache, what: str) -> list[int]:
    """How often the position loop and the hover thrust step were compiled in a process that did `what`."""
    out = subprocess.run([sys.executable, "-c", _COUNT_COMPILES, what], env=_env(cache), capture_output=True,
                         text=True, check=True)  # fmt: skip
    return [int(n) for n in out.stdout.split()[-2:]]


def _wait_for(path, timeout_s: float = 60.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not path.exists():
        assert time.monotonic() < deadline, f"{path.name} did not appear in {timeout_s:g} s"
        time.sleep(0.1)


def test_a_booting_autopilot_has_a_helper_compile_the_outer_loop_for_later_processes(tmp_path) -> None:
    build = "from mavfleet.autopilot.autopilot import Autopilot\nAutopilot()"
    subprocess.run([sys.executable, "-c", build], env=_env(tmp_path), check=True)  # returns at once
    lock, done = helper_files(tmp_path, WARM_UP)
    _wait_for(done)
    assert not lock.exists()
    assert _compiles_of_the_laws(tmp_path, "warm up") == [0, 0]  # loaded, not compiled


@pytest.mark.slow
def test_a_flight_calls_the_outer_loop_with_the_types_the_helper_compiles_for(tmp_path) -> None:
    assert _compiles_of_the_laws(tmp_path, "warm up") == [1, 1]  # compiled for compile_for_flight's types
    assert _compiles_of_the_laws(tmp_path, "fly") == [0, 0]


_MARKER_OF_THIS_INSTALL = """
import sys
from pathlib import Path
import mavfleet.autopilot.jit as jit
from mavfleet.autopilot.control.outer_loop import WARM_UP
print(jit.__file__, jit.helper_files(Path(sys.argv[1]), WARM_UP)[1])
"""


@pytest.mark.slow
def test_another_install_of_the_same_sources_has_a_helper_of_its_own(tmp_path) -> None:
    """numba keeps its entries per source path: what one install's helper compiled is nothing to another install
    of the same sources, though the two share a cache folder (named by the sources' contents)."""
    cache, other = tmp_path / "cache", tmp_path / "other"
    source_root = AUTOPILOT.parent  # the mavfleet package: autopilot, logs, sitl
    for part in ("autopilot", "logs", "sitl/world"):  # what Autopilot imports, and what the cache folder's name reads
        shutil.copytree(source_root / part, other / "mavfleet" / part, ignore=shutil.ignore_patterns("__pycache__"))
    boot = "from mavfleet.autopilot.autopilot import Autopilot\nAutopilot()"
    subprocess.run([sys.executable, "-c", boot], env=_env(cache), check=True)
    _wait_for(helper_files(cache, WARM_UP)[1])
    entries = len(list(cache.rglob("*.nbi")))
    env = {**_env(cache), "PYTHONPATH": str(other)}
    out = subprocess.run([sys.executable, "-c", _MARKER_OF_THIS_INSTALL, str(cache)], env=env, capture_output=True,
                         text=True, check=True).stdout.split()  # fmt: skip
    assert out[0].startswith(str(other))  # that process runs the copy
    subprocess.run([sys.executable, "-c", boot], env=env, check=True)
    _wait_for(Path(out[1]))
    assert len(list(cache.rglob("*.nbi"))) > entries  # the copy's helper compiled for the copy's paths


@pytest.mark.slow
def test_a_helpers_lock_keeps_others_out_until_it_is_stale(tmp_path) -> None:
    from mavfleet.autopilot import jit

    lock, done = helper_files(tmp_path, WARM_UP)
    lock.touch()
    code = f"from mavfleet.autopilot.jit import compile_ahead\ncompile_ahead({WARM_UP!r})"
    subprocess.run([sys.executable, "-c", code], env=_env(tmp_path), check=True)
    assert lock.exists()  # another helper's: left alone, and none started
    old = time.time() - jit.STALE_LOCK_S - 1
    os.utime(lock, (old, old))
    subprocess.run([sys.executable, "-c", code], env=_env(tmp_path), check=True)
    _wait_for(done)
    assert not lock.exists()


def test_no_helper_runs_without_the_jit(tmp_path) -> None:
    code = "from mavfleet.autopilot.control.outer_loop import compile_for_flight\ncompile_for_flight()"
    subprocess.run([sys.executable, "-c", code], env={**_env(tmp_path), "NUMBA_DISABLE_JIT": "1"}, check=True)
    assert not any(tmp_path.iterdir())


def test_a_cache_folder_that_cannot_be_made_starts_no_helper_and_flies_on(tmp_path) -> None:
    blocker = tmp_path / "a file"
    blocker.write_text("")
    code = "from mavfleet.autopilot.control.outer_loop import compile_for_flight\ncompile_for_flight()"
    subprocess.run([sys.executable, "-c", code], env=_env(blocker / "cache"), check=True, capture_output=True)
    assert list(tmp_path.iterdir()) == [blocker]


_ZOMBIES_AFTER_THE_HELPER = """
import os, sys, time
from pathlib import Path
from mavfleet.autopilot.autopilot import Autopilot

Autopilot()
from mavfleet.autopilot.control.outer_loop import WARM_UP
from mavfleet.autopilot.jit import helper_files
lock, done = helper_files(Path(sys.argv[1]), WARM_UP)
deadline = time.monotonic() + 60
while not done.exists() and time.monotonic() < deadline:
    time.sleep(0.1)
time.sleep(1.0)  # the helper exits after it leaves the marker
zombies = 0
for pid in filter(str.isdigit, os.listdir("/proc")):
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        continue
    zombies += int(fields[1]) == os.getpid() and fields[0] == "Z"
print(done.exists(), zombies)
"""


@pytest.mark.skipif(not os.path.isdir("/proc"), reason="reads /proc")
def test_the_helper_is_reaped_when_it_exits(tmp_path) -> None:
    out = subprocess.run([sys.executable, "-c", _ZOMBIES_AFTER_THE_HELPER, str(tmp_path)], env=_env(tmp_path),
                         capture_output=True, text=True, check=True)  # fmt: skip
    assert out.stdout.split() == ["True", "0"]


_WARM_UP_THEN_FLY = """
from mavfleet.autopilot.autopilot import compile_for_flight
from mavfleet.autopilot.control.hover_thrust import hover_thrust_step
from mavfleet.autopilot.control.inner_loop import attitude_to_motors
from mavfleet.autopilot.control.position import position_to_attitude
from mavfleet.autopilot.estimator.pipeline import imu_step
from mavfleet.sitl.flight_checks import hovering

laws = (imu_step, attitude_to_motors, position_to_attitude, hover_thrust_step)
compile_for_flight()
print(*[len(law.overloads) for law in laws])
hovering("quad_x", settle_s=2.0, trace=False)
print(*[len(law.overloads) for law in laws])
"""


def test_the_flight_warm_up_loads_every_law_a_flight_calls_with_the_flights_types() -> None:
    """What a fleet worker runs before it says it is ready: afterwards no law is loaded or compiled in flight (the
    first load, a second after boot, held a live worker's clock 0.2 s), and each has the one signature that lets
    jit.direct call it past numba's dispatcher."""
    out = subprocess.run([sys.executable, "-c", _WARM_UP_THEN_FLY], capture_output=True, text=True, check=True)
    warmed, flown = out.stdout.split("\n")[:2]
    assert warmed == "1 1 1 1"
    assert flown == "1 1 1 1"  # the flight found each law ready, with its own types
