"""`mavfleet sitl --hil`: the fleet serves PX4's simulator protocol; an external controller (the example, a
real TCP client) flies one vehicle while the other instance waits for its own controller."""

from __future__ import annotations

import subprocess
import sys
import time

from mavfleet.tools.examples.px4_protocol_hover import fly

FIRST = 40  # simulator ports 4600.., clear of a PX4 SITL a developer may run on 4560


def test_the_example_flies_a_fleet_vehicle_on_the_simulator_port_and_a_silent_one_is_reported() -> None:
    proc = subprocess.Popen(
        [sys.executable, "-m", "mavfleet.tools.cli", "sitl", "--hil", "--count", "2", "--first-instance", str(FIRST),
         "--speed", "4", "--hil-timeout", "1"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip
    try:
        height = fly("127.0.0.1", 4560 + FIRST, seconds=8.0)  # retries until the fleet listens
        assert 1.6 < height < 2.4, height
        time.sleep(2.0)  # the example is gone: its vehicle's controller is lost after --hil-timeout
    finally:
        proc.terminate()
        out, _ = proc.communicate(timeout=20)
    assert "tcp 127.0.0.1:4600" in out and "tcp 127.0.0.1:4601" in out
    assert "vehicle 41: Simulator: controller (system 1) connected" in out
    assert "vehicle 41: Simulator: controller lost" in out, out
    assert "vehicle 42" not in out.split("Ctrl-C stops", 1)[1]  # nobody connected to it: nothing to say


def test_hil_refuses_what_belongs_to_our_autopilot() -> None:
    done = subprocess.run([sys.executable, "-m", "mavfleet.tools.cli", "sitl", "--hil", "--param", "MPC_XY_P=1"],
                          capture_output=True, text=True, timeout=60)  # fmt: skip
    assert done.returncode == 2 and "--hil: --param is not supported" in done.stderr


def test_the_table1_example_flies_its_square_on_a_fleet_vehicle() -> None:
    from mavfleet.tools.examples.table1_square import fly as fly_square

    proc = subprocess.Popen(
        [sys.executable, "-m", "mavfleet.tools.cli", "sitl", "--hil", "table1", "--first-instance", str(FIRST + 5),
         "--speed", "8"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip
    try:
        misses = fly_square("127.0.0.1", 4560 + FIRST + 5, hold_s=6.0)
    finally:
        proc.terminate()
        proc.communicate(timeout=20)
    assert len(misses) == 5 and max(misses) < 0.5, misses
