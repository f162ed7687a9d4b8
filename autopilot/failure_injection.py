"""What MAV_CMD_INJECT_FAILURE may ask of this vehicle: MAVLink FAILURE_UNIT -> the FAILURE_TYPEs accepted.

As PX4 SITL: sensor failures (GPS, baro, mag) and a motor off. The flight software only records
the request (Commander.injected_failures); the simulator applies it to the samples and rotors
(mavfleet.sitl.failures), as PX4's simulator module applies the vehicle_command. Gyro and accel
failures are refused: this vehicle has one IMU and nothing to fall back on.
"""

from __future__ import annotations

from pymavlink.dialects.v20 import common as M

INJECTABLE: dict[int, frozenset[int]] = {
    M.FAILURE_UNIT_SENSOR_GPS: frozenset(
        {M.FAILURE_TYPE_OK, M.FAILURE_TYPE_OFF, M.FAILURE_TYPE_STUCK, M.FAILURE_TYPE_WRONG}
    ),
    M.FAILURE_UNIT_SENSOR_BARO: frozenset({M.FAILURE_TYPE_OK, M.FAILURE_TYPE_OFF, M.FAILURE_TYPE_STUCK}),
    M.FAILURE_UNIT_SENSOR_MAG: frozenset({M.FAILURE_TYPE_OK, M.FAILURE_TYPE_OFF, M.FAILURE_TYPE_STUCK}),
    M.FAILURE_UNIT_SYSTEM_MOTOR: frozenset({M.FAILURE_TYPE_OK, M.FAILURE_TYPE_OFF}),
}
