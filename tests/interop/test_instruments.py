"""`mavfleet instruments` in a real browser: headless Chromium (Debian's, driven by Selenium) loads the page
while a lockstep vehicle streams MAVLink to the server over real UDP; the test reads the rendered SVG."""

from __future__ import annotations

import math
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as M

from mavfleet.autopilot.mathutil import quat_from_euler
from mavfleet.autopilot.mavlink import UdpLink
from mavfleet.autopilot.setpoints import AttitudeSetpoint
from mavfleet.sitl.mavlink_vehicle import MavlinkVehicle
from mavfleet.sitl.vehicle import SimVehicle
from mavfleet.tools.instruments.browser import CHROMEDRIVER, CHROMIUM, headless_chromium, installed

MAVLINK_PORT, HTTP_PORT = 14697, 18097  # the server's, clear of a ground station and the other tests
SYSID = 7

HORIZON_ANGLE_JS = """
const line = document.querySelector(`#vehicle${arguments[0]} .horizon-line`);
if (!line) return null;
const m = line.getScreenCTM();
const a = new DOMPoint(line.x1.baseVal.value, line.y1.baseVal.value).matrixTransform(m);
const b = new DOMPoint(line.x2.baseVal.value, line.y2.baseVal.value).matrixTransform(m);
return Math.atan2(-(b.y - a.y), b.x - a.x) * 180 / Math.PI;   // on the screen, counter-clockwise positive
"""


def artifacts() -> Path:
    folder = Path(os.environ.get("MAVFLEET_ARTIFACTS", Path.cwd() / "test-artifacts"))
    folder.mkdir(parents=True, exist_ok=True)
    return folder


@pytest.fixture
def server():
    proc = subprocess.Popen([sys.executable, "-m", "mavfleet.tools.cli", "instruments", "--connect",
                             f"udpin://127.0.0.1:{MAVLINK_PORT}", "--port", str(HTTP_PORT)],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)  # fmt: skip
    line = proc.stdout.readline()
    assert f"http://127.0.0.1:{HTTP_PORT}/" in line, line + proc.stdout.read() if proc.poll() is not None else line
    yield proc
    proc.terminate()
    proc.wait(timeout=10)


@pytest.fixture
def browser():
    if not installed():
        if os.environ.get("MAVFLEET_REQUIRE_BROWSER"):  # .ci/run installs them: missing there is a failure
            pytest.fail(f"{CHROMIUM} or {CHROMEDRIVER} missing: apt-get install chromium chromium-driver")
        pytest.skip("no Chromium: apt-get install chromium chromium-driver (Debian) to run the browser tests")
    driver = headless_chromium(console=True)
    yield driver
    driver.quit()


def rolled_vehicle(roll_deg: float) -> tuple[MavlinkVehicle, SimVehicle]:
    """A vehicle at 5 m, then held at roll_deg in OFFBOARD attitude; its GCS link on the server's port."""
    v = SimVehicle("quad_x", seed=3, trace=False, estimator="truth")
    link = UdpLink(("127.0.0.1", 0), ("127.0.0.1", MAVLINK_PORT), name="gcs", follow_sender=True)
    mv = MavlinkVehicle(v, SYSID, [link], strict_handlers=True)
    return mv, v


def step(mv: MavlinkVehicle, seconds: float, pace: bool = True, each=None) -> None:
    """Lockstep ticks, paced near real time so the page sees a flight, not a burst."""
    for _ in range(round(seconds * 250)):
        if each is not None:
            each()
        mv.tick()
        if pace:
            time.sleep(0.002)


def test_the_page_draws_a_lockstep_vehicle_at_30_deg_roll_and_its_true_altitude(server, browser) -> None:
    mv, v = rolled_vehicle(30.0)
    try:
        browser.get(f"http://127.0.0.1:{HTTP_PORT}/")
        step(mv, 10.0, pace=False)
        v.arm()
        v.takeoff(5.0)
        step(mv, 8.0, pace=False)
        hover = v.autopilot.hover_thrust.hover_thrust
        roll = math.radians(30.0)
        hold = AttitudeSetpoint(quat_from_euler(roll, 0.0, v.sim.truth().euler_rad[2]), hover / math.cos(roll))
        step(mv, 1.5, each=lambda: v.set_offboard(hold))  # the page draws the flight meanwhile
        truth = v.sim.truth()  # lockstep: the vehicle stands still from here while the browser draws
        time.sleep(0.6)
        angle = browser.execute_script(HORIZON_ANGLE_JS, SYSID)
        readout = browser.execute_script(f"return document.querySelector('#vehicle{SYSID} .alt-readout').textContent")
        browser.save_screenshot(str(artifacts() / "instruments_30deg_roll.png"))
        frames = browser.execute_script(f"return window.mavfleetFrames['{SYSID}'].length")
        errors = browser.execute_script("return window.mavfleetErrors")
        state = browser.execute_script(f"return document.querySelector('#vehicle{SYSID} h2 .state').textContent")
        widths = browser.execute_script(f"return [document.querySelector('#vehicle{SYSID}').offsetWidth, "
                                        "document.getElementById('panels').offsetWidth]")  # fmt: skip
    finally:
        mv.close()
    assert state == "OFFBOARD · ARMED", state  # the flight mode and the armed state, from the heartbeat
    assert widths[0] >= 0.95 * widths[1], widths  # one vehicle's panel spans the page
    assert abs(math.degrees(truth.euler_rad[0]) - 30.0) < 1.0  # the vehicle really is at 30 deg
    assert angle == pytest.approx(math.degrees(truth.euler_rad[0]), abs=1.0), angle
    assert float(readout) == pytest.approx(truth.alt_m, abs=0.1), (readout, truth.alt_m)
    assert frames > 20 and errors == []


def test_nan_and_out_of_range_fields_raise_the_invalid_flag_and_never_a_needle(server, browser) -> None:
    browser.get(f"http://127.0.0.1:{HTTP_PORT}/")
    mav = M.MAVLink(None, srcSystem=9, srcComponent=1)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        for _ in range(20):
            for msg in (mav.heartbeat_encode(2, 12, 0, 0, 4),
                        mav.attitude_encode(1000, math.nan, 0.1, 0.0, 0.0, 0.0, 0.0),  # roll NaN
                        mav.vfr_hud_encode(0.0, 0.0, 400, 50, 500.0, 1.0),  # heading 400 deg: out of range
                        mav.altitude_encode(1000, 500.0, 500.0, 12.0, 12.0, 12.0, 1.0)):  # fmt: skip
                sock.sendto(msg.pack(mav), ("127.0.0.1", MAVLINK_PORT))
                mav.seq = (mav.seq + 1) % 256
            time.sleep(0.05)
        time.sleep(0.3)
        q = browser.execute_script
        flags = q("return [...document.querySelectorAll('#vehicle9 .invalid-flag-text')].map(e => e.textContent)")
        horizon_lines = q("return document.querySelectorAll('#vehicle9 .horizon-line').length")
        readout = q("return document.querySelector('#vehicle9 .alt-readout').textContent")
        errors = q("return window.mavfleetErrors")
        console = [e for e in browser.get_log("browser") if e["level"] == "SEVERE"]
        browser.save_screenshot(str(artifacts() / "instruments_invalid.png"))
    finally:
        sock.close()
    assert sorted(flags) == ["ATT", "HDG"]  # the altimeter and the VSI had valid data
    assert horizon_lines == 0 and readout == "500.0"
    assert errors == [] and console == []


def test_a_recorded_flight_replays_into_the_page_and_bad_options_are_refused(tmp_path) -> None:
    import json
    import urllib.request

    from mavfleet.logs.recorder import McapRecorder

    log = tmp_path / "flight.mcap"
    recorder = McapRecorder(log)
    v = SimVehicle("quad_x", seed=5, trace=False)
    link = UdpLink(("127.0.0.1", 0), ("127.0.0.1", 9), name="gcs")  # nobody listens: only the recording counts
    mv = MavlinkVehicle(v, 4, [link], record=recorder.write, strict_handlers=True)
    step(mv, 6.0, pace=False)
    mv.close()
    recorder.close()
    proc = subprocess.Popen([sys.executable, "-m", "mavfleet.tools.cli", "instruments", "--replay", str(log),
                             "--speed", "4", "--port", str(HTTP_PORT)], stdout=subprocess.PIPE, text=True)  # fmt: skip
    try:
        assert "fed by replay of" in proc.stdout.readline()
        time.sleep(1.0)
        with urllib.request.urlopen(f"http://127.0.0.1:{HTTP_PORT}/state.json", timeout=5) as answer:
            state = json.loads(answer.read())
    finally:
        proc.terminate()
        proc.wait(timeout=10)
    assert list(state) == ["4"]
    assert abs(state["4"]["alt_amsl_m"] - v.sim.home.alt_m) < 1.0 and abs(state["4"]["roll_rad"]) < 0.05
    for args, message in ((["--replay", str(tmp_path / "none.mcap")], "no such file"),
                          (["--port", "0"], "--port 0: must be in 1..65535")):  # fmt: skip
        done = subprocess.run([sys.executable, "-m", "mavfleet.tools.cli", "instruments", *args],
                              capture_output=True, text=True, timeout=60)  # fmt: skip
        assert done.returncode == 2 and message in done.stderr, done.stderr
