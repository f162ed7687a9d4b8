"""Autopilot parameters: PX4 names where PX4 has one, with bounds, units and defaults.

As in PX4, the rate loop works in normalised torque and the position loop in normalised thrust
(through the hover thrust), so the autopilot knows neither mass nor inertia: what it knows of the
airframe is in these parameters (CA_ROTOR*, THR_MDL_FAC, MPC_THR_HOVER and the rate gains), and a
shipped airframe sets them in its `autopilot.toml` as a PX4 airframe file does. The velocity-loop
gains are PX4's *_ACC gains (m/s^2 per m/s).
"""

from __future__ import annotations

import difflib
import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass


class ParameterError(ValueError):
    """An unknown parameter name, or a value outside the parameter's bounds."""


@dataclass(frozen=True, slots=True)
class ParamDef:
    name: str
    default: float
    min: float
    max: float
    unit: str
    description: str
    is_int: bool = False


def _f(name: str, default: float, lo: float, hi: float, unit: str, desc: str) -> ParamDef:
    return ParamDef(name, default, lo, hi, unit, desc)


def _i(name: str, default: int, lo: int, hi: int, unit: str, desc: str) -> ParamDef:
    return ParamDef(name, default, lo, hi, unit, desc, is_int=True)


PARAMS: tuple[ParamDef, ...] = (
    # loop rates
    _i(
        "IMU_GYRO_RATEMAX",
        250,
        50,
        1000,
        "Hz",
        "IMU sampling, estimator, attitude and rate loop rate",
    ),
    _i("MPC_LOOP_HZ", 50, 10, 250, "Hz", "position and velocity loop rate"),
    # position / velocity control
    _f("MPC_XY_P", 0.95, 0.0, 2.0, "1/s", "horizontal position gain"),
    _f("MPC_Z_P", 1.0, 0.0, 2.0, "1/s", "vertical position gain"),
    _f("MPC_XY_VEL_P_ACC", 2.5, 0.0, 10.0, "(m/s^2)/(m/s)", "horizontal velocity P"),
    _f("MPC_XY_VEL_I_ACC", 0.4, 0.0, 10.0, "(m/s^2)/m", "horizontal velocity I"),
    _f("MPC_XY_VEL_D_ACC", 0.2, 0.0, 2.0, "(m/s^2)/(m/s^2)", "horizontal velocity D"),
    _f("MPC_Z_VEL_P_ACC", 4.0, 0.0, 15.0, "(m/s^2)/(m/s)", "vertical velocity P"),
    _f("MPC_Z_VEL_I_ACC", 2.0, 0.0, 15.0, "(m/s^2)/m", "vertical velocity I"),
    _f("MPC_Z_VEL_D_ACC", 0.0, 0.0, 2.0, "(m/s^2)/(m/s^2)", "vertical velocity D"),
    _f("MPC_XY_VEL_MAX", 12.0, 0.0, 20.0, "m/s", "horizontal speed limit"),
    _f("MPC_XY_CRUISE", 5.0, 0.5, 20.0, "m/s", "horizontal speed of auto modes (mission, RTL)"),
    _f("MPC_Z_VEL_MAX_UP", 3.0, 0.5, 8.0, "m/s", "climb rate limit"),
    _f("MPC_Z_VEL_MAX_DN", 1.5, 0.5, 4.0, "m/s", "descent rate limit"),
    _f("MPC_Z_V_AUTO_UP", 3.0, 0.5, 8.0, "m/s", "climb rate of the automatic modes (at most MPC_Z_VEL_MAX_UP)"),
    _f("MPC_Z_V_AUTO_DN", 1.5, 0.5, 4.0, "m/s", "descent rate of the automatic modes (at most MPC_Z_VEL_MAX_DN)"),
    _f("MPC_ACC_HOR", 3.0, 0.5, 15.0, "m/s^2", "horizontal acceleration of auto trajectories"),
    _f("MPC_ACC_HOR_MAX", 5.0, 1.0, 15.0, "m/s^2", "horizontal acceleration limit of the velocity loop"),
    _f("MPC_ACC_UP_MAX", 4.0, 0.5, 15.0, "m/s^2", "upward acceleration of auto trajectories"),
    _f("MPC_ACC_DOWN_MAX", 3.0, 0.5, 15.0, "m/s^2", "downward acceleration of auto trajectories"),
    _f("MPC_TILTMAX_AIR", 45.0, 5.0, 89.0, "deg", "maximum tilt in flight"),
    _f(
        "MPC_THR_MIN",
        0.08,
        0.02,
        0.5,
        "norm",
        "minimum collective thrust in flight, fraction of maximum",
    ),
    _f("MPC_THR_MAX", 1.0, 0.5, 1.0, "norm", "maximum collective thrust, fraction of maximum"),
    _f("MPC_YAWRAUTO_MAX", 45.0, 5.0, 360.0, "deg/s", "yaw rate limit of auto modes"),
    _f("MPC_TKO_SPEED", 1.5, 0.5, 5.0, "m/s", "takeoff climb rate"),
    _f("MPC_LAND_SPEED", 0.7, 0.2, 2.0, "m/s", "landing descent rate"),
    _f(
        "MPC_LAND_ALT1",
        5.0,
        0.0,
        50.0,
        "m",
        "height above home below which landing slows to MPC_LAND_SPEED",
    ),
    # attitude control
    _f("MC_ROLL_P", 6.5, 0.0, 12.0, "1/s", "roll angle gain"),
    _f("MC_PITCH_P", 6.5, 0.0, 12.0, "1/s", "pitch angle gain"),
    _f("MC_YAW_P", 2.8, 0.0, 5.0, "1/s", "yaw angle gain"),
    _f(
        "MC_YAW_WEIGHT",
        0.4,
        0.0,
        1.0,
        "",
        "yaw priority against roll and pitch in the attitude error",
    ),
    _f("MC_ROLLRATE_MAX", 220.0, 0.0, 1800.0, "deg/s", "roll rate limit"),
    _f("MC_PITCHRATE_MAX", 220.0, 0.0, 1800.0, "deg/s", "pitch rate limit"),
    _f("MC_YAWRATE_MAX", 200.0, 0.0, 1800.0, "deg/s", "yaw rate limit"),
    # rate control, PX4's units: the output is a torque normalised by the allocation (1 = the torque the
    # mixer gives with its full per-motor range, PX4's ControlAllocationPseudoInverse), so the gains are
    # per airframe; the shipped airframes set theirs in airframes/<name>/autopilot.toml
    _f("MC_ROLLRATE_P", 0.15, 0.01, 0.5, "norm/(rad/s)", "roll rate P"),
    _f("MC_ROLLRATE_I", 0.2, 0.0, 5.0, "norm/rad", "roll rate I"),
    _f("MC_ROLLRATE_D", 0.003, 0.0, 0.1, "norm/(rad/s^2)", "roll rate D"),
    _f("MC_ROLLRATE_K", 1.0, 0.01, 5.0, "", "roll rate gain multiplying P, I and D"),
    _f("MC_ROLLRATE_FF", 0.0, 0.0, 1.0, "norm/(rad/s)", "roll rate feed-forward"),
    _f("MC_PITCHRATE_P", 0.15, 0.01, 0.6, "norm/(rad/s)", "pitch rate P"),
    _f("MC_PITCHRATE_I", 0.2, 0.0, 5.0, "norm/rad", "pitch rate I"),
    _f("MC_PITCHRATE_D", 0.003, 0.0, 0.1, "norm/(rad/s^2)", "pitch rate D"),
    _f("MC_PITCHRATE_K", 1.0, 0.01, 5.0, "", "pitch rate gain multiplying P, I and D"),
    _f("MC_PITCHRATE_FF", 0.0, 0.0, 1.0, "norm/(rad/s)", "pitch rate feed-forward"),
    _f("MC_YAWRATE_P", 0.2, 0.0, 0.6, "norm/(rad/s)", "yaw rate P"),
    _f("MC_YAWRATE_I", 0.1, 0.0, 5.0, "norm/rad", "yaw rate I"),
    _f("MC_YAWRATE_D", 0.0, 0.0, 0.1, "norm/(rad/s^2)", "yaw rate D"),
    _f("MC_YAWRATE_K", 1.0, 0.01, 5.0, "", "yaw rate gain multiplying P, I and D"),
    _f("MC_YAWRATE_FF", 0.0, 0.0, 1.0, "norm/(rad/s)", "yaw rate feed-forward"),
    _f("MC_DTERM_CUTOFF", 30.0, 0.0, 1000.0, "Hz", "low-pass cutoff of the rate loop's D term (0: none)"),
    _f("MC_RR_INT_LIM", 0.3, 0.0, 1.0, "norm", "roll rate integrator limit"),
    _f("MC_PR_INT_LIM", 0.3, 0.0, 1.0, "norm", "pitch rate integrator limit"),
    _f("MC_YR_INT_LIM", 0.3, 0.0, 1.0, "norm", "yaw rate integrator limit"),
    # control allocation and thrust model (PX4's CA_ROTOR*, THR_MDL_FAC); quadrotors only
    _i("CA_ROTOR_COUNT", 4, 4, 4, "", "number of rotors (the mixer flies quadrotors)"),
    *(
        d
        for i, (px, py, km) in enumerate(
            ((0.15, 0.15, 0.05), (-0.15, -0.15, 0.05), (0.15, -0.15, -0.05), (-0.15, 0.15, -0.05))
        )
        for d in (
            _f(f"CA_ROTOR{i}_PX", px, -100.0, 100.0, "m", f"rotor {i + 1}: position forward of the CG"),
            _f(f"CA_ROTOR{i}_PY", py, -100.0, 100.0, "m", f"rotor {i + 1}: position right of the CG"),
            _f(
                f"CA_ROTOR{i}_KM",
                km,
                -1.0,
                1.0,
                "m",
                f"rotor {i + 1}: torque/thrust, + counter-clockwise seen from above",
            ),
            _f(f"CA_ROTOR{i}_CT", 6.5, 0.0, 100.0, "N", f"rotor {i + 1}: thrust at full output"),
        )
    ),
    _f("THR_MDL_FAC", 0.0, 0.0, 1.0, "", "thrust curve: thrust = (1-f) u + f u^2 of the motor output u"),
    _f("MPC_THR_HOVER", 0.5, 0.1, 0.8, "norm", "collective thrust that hovers (the hover thrust estimator's start)"),
    _i("MPC_USE_HTE", 1, 0, 1, "", "1: the position loop uses the hover thrust estimate, 0: MPC_THR_HOVER"),
    _f("HTE_HT_NOISE", 0.0036, 0.0001, 1.0, "norm/s", "hover thrust process noise"),
    _f("HTE_ACC_GATE", 3.0, 1.0, 10.0, "SD", "gate of the acceleration innovation"),
    _f("HTE_HT_ERR_INIT", 0.1, 0.0, 1.0, "norm", "1-sigma initial hover thrust uncertainty"),
    _f("HTE_VXY_THR", 10.0, 1.0, 20.0, "m/s", "no hover thrust fusion above this horizontal speed"),
    _f("HTE_VZ_THR", 2.0, 1.0, 10.0, "m/s", "no hover thrust fusion above this vertical speed"),
    _f("HTE_THR_RANGE", 0.2, 0.01, 0.4, "norm", "the estimate stays within MPC_THR_HOVER +- this"),
    # navigation, commander
    _f("MIS_TAKEOFF_ALT", 2.5, 0.5, 100.0, "m", "takeoff altitude above home"),
    _f("NAV_ACC_RAD", 0.3, 0.05, 20.0, "m", "default waypoint acceptance radius"),
    _f("NAV_MC_ALT_RAD", 0.3, 0.05, 20.0, "m", "waypoint vertical acceptance"),
    _f("NAV_ACC_SPEED", 0.05, 0.01, 5.0, "m/s", "speed below which a waypoint counts as reached"),
    # RTL: PX4's multicopter defaults (ROMFS/px4fmu_common/init.d/rc.mc_defaults over navigator/rtl_params.c)
    _f("RTL_RETURN_ALT", 30.0, 0.0, 150.0, "m", "height above the destination of the way back (see RTL_CONE_ANG)"),
    _f("RTL_DESCEND_ALT", 10.0, 0.0, 100.0, "m", "height above the landing point to descend to before landing"),
    _f("RTL_MIN_DIST", 10.0, 0.5, 100.0, "m", "within this of the destination, the return height follows the cone"),
    _i("RTL_CONE_ANG", 45, 0, 90, "deg", "half angle of the cone over the destination (0: always RTL_RETURN_ALT)"),
    _f("COM_DISARM_LAND", 2.0, 0.0, 20.0, "s", "time after landing before automatic disarm"),
    _f("COM_DISARM_PRFLT", 10.0, 0.0, 60.0, "s", "time after arming without takeoff before automatic disarm"),
    _f("COM_ARM_TILT_MAX", 10.0, 1.0, 90.0, "deg", "arming refused above this tilt"),
    _f("COM_OF_LOSS_T", 1.0, 0.0, 60.0, "s", "offboard setpoint timeout before failsafe"),
    _i(
        "COM_OBL_RC_ACT",
        0,
        0,
        7,
        "",
        "on offboard loss: 0 position, 1 altitude, 2 stabilized (these need manual "
        "control, else NAV_RCL_ACT), 3 return, 4 land, 5 hold, 6 terminate, 7 disarm",
    ),
    _f("MOT_SPIN_IDLE", 0.15, 0.0, 0.4, "norm", "rotor command while armed on the ground"),
    # manual control (MANUAL_CONTROL, as QGroundControl's virtual joystick sends it)
    _f("MPC_VEL_MANUAL", 10.0, 1.0, 20.0, "m/s", "POSCTL: horizontal speed at full stick"),
    _f("MPC_MAN_Y_MAX", 150.0, 0.0, 400.0, "deg/s", "POSCTL: yaw rate at full stick"),
    _f("MPC_HOLD_DZ", 0.1, 0.0, 1.0, "norm", "stick deadzone: inside it, hold"),
    _f("COM_RC_LOSS_T", 0.5, 0.0, 35.0, "s", "no MANUAL_CONTROL this long in a manual mode: manual control lost"),
    _i("NAV_RCL_ACT", 2, 0, 3, "", "on manual control loss: 0 disabled, 1 hold, 2 return, 3 land"),
    # data link (PX4's names and meanings)
    _f("COM_DL_LOSS_T", 10.0, 5.0, 300.0, "s", "no ground-station heartbeat this long: data link lost"),
    _i("NAV_DLL_ACT", 0, 0, 3, "", "on data link loss: 0 disabled, 1 hold, 2 return, 3 land"),
    # geofence (PX4's names and meanings)
    _i("GF_ACTION", 2, 0, 5, "", "on a breach: 0 none, 1 warning, 2 hold, 3 return, 4 terminate, 5 land"),
    _f("GF_MAX_HOR_DIST", 0.0, 0.0, 10000.0, "m", "horizontal distance from home allowed (0: no limit)"),
    _f("GF_MAX_VER_DIST", 0.0, 0.0, 10000.0, "m", "height above home allowed (0: no limit)"),
    # failure injection and detection, battery failsafe (PX4's names and meanings)
    _i("SYS_FAILURE_EN", 0, 0, 1, "", "1: MAV_CMD_INJECT_FAILURE is accepted (simulation only)"),
    _f("FD_FAIL_R", 60.0, 10.0, 180.0, "deg", "roll beyond which the failure detector stops the motors"),
    _f("FD_FAIL_P", 60.0, 10.0, 180.0, "deg", "pitch beyond which the failure detector stops the motors"),
    _f("FD_FAIL_R_TTRI", 0.3, 0.02, 5.0, "s", "how long the roll limit must be exceeded"),
    _f("FD_FAIL_P_TTRI", 0.3, 0.02, 5.0, "s", "how long the pitch limit must be exceeded"),
    _f("BAT_LOW_THR", 0.15, 0.12, 0.5, "norm", "remaining charge at which the battery is low (warning)"),
    _f("BAT_CRIT_THR", 0.07, 0.05, 0.5, "norm", "remaining charge at which the battery is critical"),
    _i("COM_LOW_BAT_ACT", 0, 0, 3, "", "at critical: 0 warning, 2 land, 3 return at critical and land at emergency"),
    _f("BAT_EMERGEN_THR", 0.05, 0.03, 0.5, "norm", "remaining charge at which the battery is an emergency"),
)

_BY_NAME = {p.name: p for p in PARAMS}


class ParameterStore:
    """Current values of every parameter; set() validates and notifies subscribers."""

    def __init__(
        self, overrides: dict[str, float] | None = None, airframe_defaults: dict[str, float] | None = None
    ) -> None:
        """airframe_defaults: what the airframe file sets (PX4's `param set-default`); overrides: the user's."""
        self._values: dict[str, float] = {p.name: p.default for p in PARAMS}
        self._subscribers: list[Callable[[str, float], None]] = []
        for name, value in (airframe_defaults or {}).items():
            self.set(name, value)
        for name, value in (overrides or {}).items():
            self.set(name, value)

    def __getitem__(self, name: str) -> float:
        try:
            return self._values[name]
        except KeyError:
            raise ParameterError(self._unknown(name)) from None

    def __iter__(self) -> Iterator[ParamDef]:
        return iter(PARAMS)

    def __len__(self) -> int:
        return len(PARAMS)

    def definition(self, name: str) -> ParamDef:
        if name not in _BY_NAME:
            raise ParameterError(self._unknown(name))
        return _BY_NAME[name]

    def set(self, name: str, value: float) -> float:
        """Set a parameter; raises ParameterError (nothing changes) for unknown names or bad values."""
        d = self.definition(name)
        try:
            v = float(value)
        except (TypeError, ValueError):
            raise ParameterError(f"{name}: value {value!r} is not a number") from None
        if not math.isfinite(v) or not d.min <= v <= d.max:
            raise ParameterError(f"{name}: value {value!r} outside allowed range [{d.min:g}, {d.max:g}] {d.unit}")
        if d.is_int:
            if v != int(v):
                raise ParameterError(f"{name}: value {value!r} must be an integer in [{d.min:g}, {d.max:g}]")
            v = int(v)
        self._values[name] = v
        for callback in self._subscribers:
            callback(name, v)
        return v

    def subscribe(self, callback: Callable[[str, float], None]) -> None:
        self._subscribers.append(callback)

    def unsubscribe_all(self) -> None:
        """Forget every subscriber (a rebooted autopilot subscribes afresh)."""
        self._subscribers.clear()

    def as_dict(self) -> dict[str, float]:
        return dict(self._values)

    @staticmethod
    def _unknown(name: str) -> str:
        close = difflib.get_close_matches(name, _BY_NAME, n=3)
        hint = f"; did you mean {', '.join(close)}?" if close else ""
        return f"unknown parameter {name!r}{hint}"
