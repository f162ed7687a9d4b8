"""Failures injected into a simulated vehicle (MAV_CMD_INJECT_FAILURE), applied where PX4 SITL applies them:
to the sensor samples the autopilot receives and to the rotors, never inside the flight software.

The autopilot's commander validates the command (SYS_FAILURE_EN) and keeps what was asked in
`commander.injected_failures` (unit -> (type, instance)); the simulator reads it each tick, as
PX4's simulator module reads the vehicle_command. Supported, with MAVLink's FAILURE_UNIT/TYPE:
GPS off / stuck / wrong (100 m north), baro off / stuck, mag off / stuck, motor off (instance =
motor, 1-based; 0 = all).
"""

from __future__ import annotations

from dataclasses import replace

from pymavlink.dialects.v20 import common as M

from mavfleet.autopilot.hal import GpsSample, SensorFrame

WRONG_GPS_OFFSET_DEG = 100.0 / 111_320.0  # "wrong": the position 100 m north of the truth


class FailureModel:
    """Applies the commander's injected failures to one vehicle's sensor frames and rotor commands."""

    def __init__(self) -> None:
        # each stuck sensor's sample from the tick it stuck, repeated from then on with the time of now
        self.frozen: dict[str, object] = {}

    def sensors(self, frame: SensorFrame, failures: dict[int, tuple[int, int]]) -> SensorFrame:
        """The frame as the flight software gets it. A caller may skip this while neither `failures` nor `frozen`
        holds anything: the frame is then the same."""
        if not failures:
            self.frozen.clear()
            return frame
        gps = self._sensor(frame.gps, "gps", failures.get(M.FAILURE_UNIT_SENSOR_GPS))
        baro = self._sensor(frame.baro, "baro", failures.get(M.FAILURE_UNIT_SENSOR_BARO))
        mag = self._sensor(frame.mag, "mag", failures.get(M.FAILURE_UNIT_SENSOR_MAG))
        return SensorFrame(frame.imu, baro, mag, gps, frame.battery)

    def _sensor(self, sample, name: str, failure: tuple[int, int] | None):
        kind = failure[0] if failure else M.FAILURE_TYPE_OK
        if kind != M.FAILURE_TYPE_STUCK:
            self.frozen.pop(name, None)
        if sample is None or kind == M.FAILURE_TYPE_OK:
            return sample
        if kind == M.FAILURE_TYPE_OFF:
            return None
        if kind == M.FAILURE_TYPE_STUCK:
            return replace(self.frozen.setdefault(name, sample), time_us=sample.time_us)
        if kind == M.FAILURE_TYPE_WRONG and isinstance(sample, GpsSample):
            return replace(sample, lat_deg=sample.lat_deg + WRONG_GPS_OFFSET_DEG)
        return sample

    @staticmethod
    def motors(commands: list[float], failures: dict[int, tuple[int, int]]) -> list[float]:
        failure = failures.get(M.FAILURE_UNIT_SYSTEM_MOTOR)
        if failure is None or failure[0] != M.FAILURE_TYPE_OFF:
            return commands
        out = list(commands)
        instance = failure[1]
        for i in range(len(out)):
            if instance == 0 or i == instance - 1:
                out[i] = 0.0
        return out
