"""Offboard setpoints: SET_POSITION_TARGET_* and SET_ATTITUDE_TARGET to autopilot setpoints.

PX4's frames and type masks. A setpoint with NaN or infinite values in the fields it uses,
or with absurd magnitudes, is refused (counted, and said at most once a second): the vehicle
keeps its last good setpoint.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from pymavlink.dialects.v20 import common as mavlink

from mavfleet.autopilot.estimator import Estimate
from mavfleet.autopilot.events import Severity
from mavfleet.autopilot.mathutil import NAN, quat_normalize, yaw_from_quat
from mavfleet.autopilot.mavlink.context import Handler, ServiceContext
from mavfleet.autopilot.setpoints import AttitudeSetpoint, RateSetpoint, TrajectorySetpoint
from mavfleet.logs.geodesy import LocalTangentPlane

M = mavlink
REFUSAL_TEXT_PERIOD_S = 1.0  # at most one STATUSTEXT per second for repeated setpoint refusals
MAX_DISTANCE_M = 10_000.0
MAX_SPEED_M_S = 50.0
MAX_ACCEL_M_S2 = 50.0
MAX_YAW_RATE_RAD_S = 10.0
BODY_FRAMES = {M.MAV_FRAME_BODY_NED, M.MAV_FRAME_BODY_OFFSET_NED}
LOCAL_FRAMES = {M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_LOCAL_OFFSET_NED} | BODY_FRAMES


class Refused(ValueError):
    """A setpoint the vehicle will not fly; the message says why."""


def _fields(values: tuple[float, float, float], mask: int, bits: tuple[int, int, int]) -> tuple[float, float, float]:
    """The fields the type mask uses; ignored ones become NaN (our "not set"). A used field must be finite."""
    for v, b in zip(values, bits, strict=True):
        if not mask & b and not math.isfinite(v):
            raise Refused(f"a field the type mask uses is {v!r}")
    return tuple(NAN if mask & b else v for v, b in zip(values, bits, strict=True))  # type: ignore[return-value]


def _check(name: str, values: tuple[float, ...], limit: float) -> None:
    for v in values:
        if math.isnan(v):
            continue
        if math.isinf(v):
            raise Refused(f"{name} is not finite")
        if abs(v) > limit:
            raise Refused(f"{name} {v:g} beyond {limit:g}")


def _target(msg, position: tuple[float, float, float]):
    """Position, velocity, acceleration, yaw and yaw rate of a SET_POSITION_TARGET_*, per type mask, checked."""
    mask = msg.type_mask
    pos = _fields(position, mask, (1, 2, 4))
    vel = _fields((msg.vx, msg.vy, msg.vz), mask, (8, 16, 32))
    acc = _fields((msg.afx, msg.afy, msg.afz), mask, (64, 128, 256))
    yaw, yaw_rate = _fields((msg.yaw, msg.yaw_rate, 0.0), mask, (1024, 2048, 1 << 15))[:2]
    _check("position", pos, MAX_DISTANCE_M)
    _check("velocity", vel, MAX_SPEED_M_S)
    _check("acceleration", acc, MAX_ACCEL_M_S2)
    _check("yaw", (yaw,), 4 * math.pi)
    _check("yaw rate", (yaw_rate,), MAX_YAW_RATE_RAD_S)
    return pos, vel, acc, yaw, yaw_rate


def _rotate_yaw(v: tuple[float, float, float], yaw: float) -> tuple[float, float, float]:
    c, s = math.cos(yaw), math.sin(yaw)
    return (c * v[0] - s * v[1], s * v[0] + c * v[1], v[2])


def local_ned(msg, est: Estimate) -> TrajectorySetpoint:  # SET_POSITION_TARGET_LOCAL_NED
    frame = msg.coordinate_frame
    if frame not in LOCAL_FRAMES:
        raise Refused(f"frame {frame} not supported")
    pos, vel, acc, yaw, yaw_rate = _target(msg, (msg.x, msg.y, msg.z))
    if frame in BODY_FRAMES:
        heading = yaw_from_quat(est.quaternion)
        pos, vel, acc = (_rotate_yaw(v, heading) for v in (pos, vel, acc))
    if frame in (M.MAV_FRAME_LOCAL_OFFSET_NED, M.MAV_FRAME_BODY_NED, M.MAV_FRAME_BODY_OFFSET_NED):
        here = est.position_ned_m
        pos = tuple(here[i] + pos[i] if not math.isnan(pos[i]) else NAN for i in range(3))  # type: ignore[assignment]
    return TrajectorySetpoint(pos, vel, acc, yaw, yaw_rate)


def global_int(msg, est: Estimate, frame: LocalTangentPlane | None, home_z: float) -> TrajectorySetpoint:
    if frame is None:
        raise Refused("no position estimate yet")
    if msg.coordinate_frame not in (M.MAV_FRAME_GLOBAL_INT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT):
        raise Refused(f"frame {msg.coordinate_frame} not supported")
    mask = msg.type_mask
    if not mask & 1 and not -90e7 <= msg.lat_int <= 90e7:
        raise Refused(f"latitude {msg.lat_int / 1e7} invalid")
    if not mask & 2 and not -180e7 <= msg.lon_int <= 180e7:
        raise Refused(f"longitude {msg.lon_int / 1e7} invalid")
    north, east, down = frame.to_ned(msg.lat_int / 1e7, msg.lon_int / 1e7, msg.alt if math.isfinite(msg.alt) else 0.0)
    if msg.coordinate_frame == M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT:
        down = home_z - msg.alt
    pos, vel, acc, yaw, yaw_rate = _target(msg, (north, east, down if math.isfinite(msg.alt) else math.nan))
    return TrajectorySetpoint(pos, vel, acc, yaw, yaw_rate)


def attitude_target(msg) -> AttitudeSetpoint | RateSetpoint:  # SET_ATTITUDE_TARGET
    mask = msg.type_mask
    thrust = msg.thrust
    if not (math.isfinite(thrust) and 0.0 <= thrust <= 1.0):
        raise Refused(f"thrust {thrust!r} outside [0, 1]")
    rates = (
        0.0 if mask & 1 else msg.body_roll_rate,
        0.0 if mask & 2 else msg.body_pitch_rate,
        0.0 if mask & 4 else msg.body_yaw_rate,
    )
    _check("body rate", rates, 4 * math.pi)
    if mask & M.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE:
        return RateSetpoint(rates, thrust)
    q = tuple(msg.q)
    if not all(math.isfinite(c) for c in q) or sum(c * c for c in q) < 0.5:
        raise Refused(f"attitude quaternion {q} invalid")
    return AttitudeSetpoint(quat_normalize(q), thrust, rates[2] if not mask & 4 else 0.0)


OffboardInput = Callable[[TrajectorySetpoint | AttitudeSetpoint | RateSetpoint], None]


class OffboardService:
    """Decodes offboard setpoint messages and hands the good ones to the autopilot's offboard input."""

    def __init__(self, ctx: ServiceContext, set_offboard: OffboardInput) -> None:
        self.ctx = ctx
        self.set_offboard = set_offboard
        self._last_refusal_text_s = -math.inf

    def handlers(self) -> dict[str, Handler]:
        v = self.ctx.vehicle
        return {
            "SET_POSITION_TARGET_LOCAL_NED": lambda link, msg: self._setpoint(lambda: local_ned(msg, self._estimate())),
            "SET_POSITION_TARGET_GLOBAL_INT": lambda link, msg: self._setpoint(
                lambda: global_int(msg, self._estimate(), v.frame(), v.home_local()[2])
            ),
            "SET_ATTITUDE_TARGET": lambda link, msg: self._setpoint(lambda: attitude_target(msg)),
        }

    def _estimate(self) -> Estimate:
        est = self.ctx.vehicle.estimate
        if est is None or not est.position_valid:
            raise Refused("no position estimate yet")
        return est

    def _setpoint(self, decode: Callable[[], TrajectorySetpoint | AttitudeSetpoint | RateSetpoint]) -> None:
        try:
            sp = decode()
        except (Refused, ValueError) as exc:
            self.ctx.refused()
            if self.ctx.time_s - self._last_refusal_text_s >= REFUSAL_TEXT_PERIOD_S:
                self._last_refusal_text_s = self.ctx.time_s
                self.ctx.statustext(Severity.WARNING, f"Offboard setpoint refused: {exc}")
            return
        self.set_offboard(sp)
