"""`mavfleet logs export RUN.mcap --ulog DIR`: PX4 ULogs of a real lockstep flight, read back with pyulog."""

from __future__ import annotations

import contextlib
import io
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as M
from pyulog import ULog

from mavfleet.autopilot.params import ParameterStore
from mavfleet.logs.frame_decoder import parse_buffer
from mavfleet.logs.reader import LogReader
from mavfleet.logs.state_codec import decode_state
from mavfleet.sitl.airframe import autopilot_defaults
from mavfleet.tools.cli import main
from mavfleet.tools.ulog_export import FORMATS, INTERVAL_US

TINY = Path(__file__).parents[1] / "scenarios" / "tiny.toml"
# what PX4 Flight Review's default page plots (plot_app/configured_plots.py): its topics
FLIGHT_REVIEW = ("vehicle_local_position", "vehicle_local_position_setpoint", "vehicle_attitude",
                 "vehicle_attitude_setpoint", "vehicle_rates_setpoint", "vehicle_angular_velocity", "actuator_motors",
                 "vehicle_status", "sensor_combined", "vehicle_gps_position", "battery_status",
                 "vehicle_global_position")  # fmt: skip


@pytest.fixture(scope="module")
def exported(tmp_path_factory) -> tuple[Path, Path]:
    """The tiny mission recorded in lockstep, and the folder its ULogs are exported to."""
    folder = tmp_path_factory.mktemp("ulog")
    log = folder / "run.mcap"
    with contextlib.redirect_stdout(io.StringIO()):
        assert main(["run", str(TINY), "--record", str(log), "--quiet"]) == 0
        assert main(["logs", "export", str(log), "--ulog", str(folder / "ulog")]) == 0
    return log, folder / "ulog"


def test_every_vehicle_gets_a_ulog_with_px4s_topics_and_fields(exported) -> None:
    _, out = exported
    assert sorted(p.name for p in out.iterdir()) == ["vehicle1.ulg", "vehicle2.ulg"]
    u = ULog(str(out / "vehicle2.ulg"))
    names = {d.name for d in u.data_list}
    assert set(FLIGHT_REVIEW) <= names
    assert {"vehicle_local_position_groundtruth", "vehicle_attitude_groundtruth", "trajectory_setpoint",
            "vehicle_land_detected"} <= names  # fmt: skip
    for d in u.data_list:  # each topic's fields under PX4's names, arrays as pyulog spells them (q[0] ...)
        expected = []
        for kind, name in FORMATS[d.name]:
            n = int(kind.partition("[")[2].rstrip("]") or 0)
            expected += [f"{name}[{k}]" for k in range(n)] if n else [name]
        assert list(d.data) == expected, d.name
        assert np.all(np.diff(d.data["timestamp"].astype(np.int64)) >= 0), d.name  # us since boot, in order
    assert u.msg_info_dict["sys_name"] == "PX4" and "mavfleet_missing" not in u.msg_info_dict


def test_the_values_are_the_recordings_within_float32(exported) -> None:
    log, out = exported
    u = ULog(str(out / "vehicle1.ulg"))
    truth = {}
    sent = []
    parser = M.MAVLink(None)
    for m in LogReader(log).messages():
        if m.topic == "/vehicle1/state":
            truth[m.log_time_ns // 1000] = decode_state(m.data)
        elif m.topic == "/vehicle1/mavlink/api/out":
            sent += [msg for msg in parse_buffer(m.data, parser) if msg.get_type() == "LOCAL_POSITION_NED"]
    gt = u.get_dataset("vehicle_local_position_groundtruth").data
    assert len(gt["timestamp"]) > 100
    for k in range(0, len(gt["timestamp"]), 97):
        s = truth[int(gt["timestamp"][k])]
        assert [gt["x"][k], gt["y"][k], gt["z"][k]] == pytest.approx(s["position_ned_m"], rel=1e-6, abs=1e-5)
    # PX4 SITL's logger interval for it: 20 ms (logged_topics.cpp), of the recording's 4 ms
    assert set(np.diff(gt["timestamp"].astype(np.int64))) == {INTERVAL_US["vehicle_local_position_groundtruth"]}
    est = u.get_dataset("vehicle_local_position").data
    assert len(est["x"]) == len(sent)
    assert est["x"] == pytest.approx([f.x for f in sent], rel=1e-6, abs=1e-6)
    assert est["vz"] == pytest.approx([f.vz for f in sent], rel=1e-6, abs=1e-6)
    status = u.get_dataset("vehicle_status").data
    assert 14 in status["nav_state"] and 2 in status["arming_state"]  # OFFBOARD (NAVIGATION_STATE_OFFBOARD), armed
    motors = u.get_dataset("actuator_motors").data
    assert all(math.isnan(x) for x in motors["control[4]"])  # a quad: the other eight outputs unused
    texts = [m.message for m in u.logged_messages]
    assert "Armed by external command" in texts and chr(u.logged_messages[0].log_level) in "01234567"


def test_the_parameters_are_the_airframes_with_px4s_types(exported) -> None:
    _, out = exported
    params = ULog(str(out / "vehicle1.ulg")).initial_parameters
    store = ParameterStore(None, autopilot_defaults("quad_x"))
    assert len(params) == len(store)
    for p in store:
        assert params[p.name] == pytest.approx(store[p.name], rel=1e-6), p.name
        assert isinstance(params[p.name], int) == p.is_int, p.name  # int32_t or float, as PX4 types them


def test_pyulogs_own_tools_read_them(exported) -> None:
    _, out = exported
    path = str(out / "vehicle1.ulg")
    tools = Path(sys.executable).parent  # pyulog's commands, installed beside this Python
    info = subprocess.run([tools / "ulog_info", path], capture_output=True, text=True, timeout=120)
    assert info.returncode == 0 and "vehicle_local_position" in info.stdout, info.stderr
    params = subprocess.run([tools / "ulog_params", path], capture_output=True, text=True, timeout=120)
    assert params.returncode == 0 and "MPC_XY_VEL_MAX" in params.stdout, params.stderr


def test_bad_input_is_named_and_nothing_is_half_written(exported, tmp_path, capsys) -> None:
    log, _ = exported
    assert main(["logs", "export", str(tmp_path / "none.mcap"), "--ulog", str(tmp_path / "a")]) == 2
    assert "none.mcap: no such log" in capsys.readouterr().err
    assert main(["logs", "export", str(log), "--ulog", str(tmp_path / "b"), "--vehicles", "7"]) == 2
    assert "--vehicles 7: not in" in capsys.readouterr().err and not list((tmp_path / "b").glob("*.ulg"))
    assert main(["logs", "export", str(log), "--ulog", str(tmp_path / "c"), "--start", "5"]) == 2
    assert "--start: not with --ulog" in capsys.readouterr().err
    assert main(["logs", "export", str(log), "--ulog", str(tmp_path / "d"), "--vehicles", "2"]) == 0
    assert [p.name for p in (tmp_path / "d").iterdir()] == ["vehicle2.ulg"]
