"""The parameter table a ground station downloads, as PX4 v1.15 SITL's: the names QGroundControl's setup pages and
MAVSDK's plugins read, with PX4's types and PX4 SITL's boot values.

After PX4's ROMFS/px4fmu_common/init.d-posix/rcS (the simulated sensors' calibration ids, SENS_BOARD_X_OFF,
COM_RC_IN_MODE 1, COM_CPU_MAX -1, BAT1_N_CELLS), src/modules/commander/commander_params.c and
src/lib/battery/module.yaml (the defaults), and src/modules/mavlink/mavlink_parameters.cpp (every integer
parameter is an INT32 whose bytes travel in param_value).
"""

from __future__ import annotations

import struct

from pymavlink.dialects.v20 import common as M

from tests.autopilot.test_endpoint import Client

# name: (MAV_PARAM_TYPE, value) as PX4 v1.15 SITL reports it on a multicopter
PX4_SITL = {
    "SYS_AUTOSTART": (M.MAV_PARAM_TYPE_INT32, 4001),
    "CAL_ACC0_ID": (M.MAV_PARAM_TYPE_INT32, 1310988),
    "CAL_GYRO0_ID": (M.MAV_PARAM_TYPE_INT32, 1310988),
    "CAL_MAG0_ID": (M.MAV_PARAM_TYPE_INT32, 197388),
    "SENS_BOARD_X_OFF": (M.MAV_PARAM_TYPE_REAL32, 0.000001),
    "COM_RC_IN_MODE": (M.MAV_PARAM_TYPE_INT32, 1),
    "COM_CPU_MAX": (M.MAV_PARAM_TYPE_REAL32, -1.0),
    "COM_OBL_RC_ACT": (M.MAV_PARAM_TYPE_INT32, 0),
    "COM_OF_LOSS_T": (M.MAV_PARAM_TYPE_REAL32, 1.0),
    "COM_DISARM_LAND": (M.MAV_PARAM_TYPE_REAL32, 2.0),
    "COM_FLTMODE1": (M.MAV_PARAM_TYPE_INT32, -1),
    "RC_MAP_THROTTLE": (M.MAV_PARAM_TYPE_INT32, 0),
    "BAT1_V_CHARGED": (M.MAV_PARAM_TYPE_REAL32, 4.05),
    "BAT1_V_EMPTY": (M.MAV_PARAM_TYPE_REAL32, 3.6),
    "NAV_RCL_ACT": (M.MAV_PARAM_TYPE_INT32, 2),
}


def _value(m) -> float:
    """A PARAM_VALUE's value as PX4 means it: an INT32's bytes in the float field, else the float."""
    if m.param_type == M.MAV_PARAM_TYPE_INT32:
        return struct.unpack("<i", struct.pack("<f", m.param_value))[0]
    return m.param_value


def test_the_downloaded_table_holds_what_ground_stations_read_with_px4_sitls_types_and_values() -> None:
    c = Client().ready()
    enc = M.MAVLink(None, srcSystem=255, srcComponent=190)
    c.peer.send(enc.param_request_list_encode(1, 1).pack(enc))
    got = {}
    for _ in range(2000):
        for m in c.run():
            if m.get_type() == "PARAM_VALUE":
                got[m.param_id] = m
        if got and len(got) == next(iter(got.values())).param_count:
            break
    for name, (ptype, value) in PX4_SITL.items():
        assert name in got, name
        assert got[name].param_type == ptype, name
        assert abs(_value(got[name]) - value) < 1e-6, (name, _value(got[name]))


def test_a_kept_parameter_is_set_and_read_back_as_px4_keeps_it() -> None:
    c = Client().ready()
    enc = M.MAVLink(None, srcSystem=255, srcComponent=190)
    as_float = struct.unpack("<f", struct.pack("<i", 2))[0]
    c.peer.send(enc.param_set_encode(1, 1, b"COM_FLTMODE1", as_float, M.MAV_PARAM_TYPE_INT32).pack(enc))
    answer = c.expect("PARAM_VALUE", ticks=100)
    assert answer.param_id == "COM_FLTMODE1" and _value(answer) == 2
    assert c.vehicle.params["COM_FLTMODE1"] == 2
