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
    acts: bool = True  # False: kept for the ground stations and scripts that read and set it; nothing here uses it


def _f(name: str, default: float, lo: float, hi: float, unit: str, desc: str) -> ParamDef:
    return ParamDef(name, default, lo, hi, unit, desc)


def _i(name: str, default: int, lo: int, hi: int, unit: str, desc: str) -> ParamDef:
    return ParamDef(name, default, lo, hi, unit, desc, is_int=True)


def _kept_f(name: str, default: float, lo: float, hi: float, unit: str, desc: str) -> ParamDef:
    """A float PX4 has and a ground station or script reads or sets, which this autopilot keeps and does not use."""
    return ParamDef(name, default, lo, hi, unit, desc, acts=False)


def _kept_i(name: str, default: int, lo: int, hi: int, unit: str, desc: str) -> ParamDef:
    """An integer PX4 has and a ground station or script reads or sets, which this autopilot keeps and does not use."""
    return ParamDef(name, default, lo, hi, unit, desc, is_int=True, acts=False)


INT32_MAX = 2**31 - 1

# PX4's parameters that QGroundControl's vehicle setup and MAVSDK's plugins read or set on a multicopter, kept
# with PX4 v1.15's defaults (src/modules/commander/commander_params.c, src/lib/battery/module.yaml, the rc and
# sensors modules' parameters) or, where PX4 SITL sets its own at boot, with that value
# (ROMFS/px4fmu_common/init.d-posix/rcS: the simulated sensors' calibration ids, COM_RC_IN_MODE 1,
# COM_CPU_MAX -1, BAT1_N_CELLS). Nothing here acts on them: a ground station that reads them finds the vehicle
# set up as PX4 SITL's is (QGroundControl's setup page: airframe, sensors and radio done), a script that sets one
# has it kept and read back, and the README says which they are.
KEPT: tuple[ParamDef, ...] = (
    # the airframe and the sensors' calibration: what QGroundControl's setup page and MAVSDK's Info and
    # Calibration plugins read
    _kept_i("SYS_AUTOSTART", 4001, 0, 9999999, "", "airframe id (4001: PX4's generic quadrotor X)"),
    _kept_i("SYS_AUTOCONFIG", 0, 0, 2, "", "1: reset the parameters to the airframe's at the next boot"),
    _kept_i("SYS_HITL", 0, -1, 2, "", "hardware in the loop: 0 off (this is software in the loop)"),
    _kept_i("CAL_ACC0_ID", 1310988, 0, INT32_MAX, "", "accelerometer 0 device id (PX4 SITL's simulated IMU)"),
    _kept_i("CAL_GYRO0_ID", 1310988, 0, INT32_MAX, "", "gyroscope 0 device id (PX4 SITL's simulated IMU)"),
    _kept_i("CAL_MAG0_ID", 197388, 0, INT32_MAX, "", "magnetometer 0 device id (PX4 SITL's simulated compass)"),
    _kept_i("SENS_BOARD_ROT", 0, -1, 40, "", "board orientation (0: none)"),
    _kept_f("SENS_BOARD_X_OFF", 0.000001, -45.0, 45.0, "deg", "board roll trim (PX4 SITL's level calibration)"),
    _kept_f("SENS_BOARD_Y_OFF", 0.0, -45.0, 45.0, "deg", "board pitch trim"),
    _kept_f("SENS_BOARD_Z_OFF", 0.0, -45.0, 45.0, "deg", "board yaw trim"),
    # the battery (QGroundControl's power page); the airframe sets the cells and the capacity of its pack
    _kept_i("BAT1_N_CELLS", 4, 0, 16, "", "cells in series of battery 1 (the airframe's pack)"),
    _kept_f("BAT1_CAPACITY", -1.0, -1.0, 100000.0, "mAh", "capacity of battery 1 (the airframe's pack; -1 unknown)"),
    _kept_f("BAT1_V_CHARGED", 4.05, 0.0, 5.0, "V", "full cell voltage under a mild load"),
    _kept_f("BAT1_V_EMPTY", 3.6, 0.0, 5.0, "V", "empty cell voltage under a 5C load"),
    _kept_f("BAT1_V_LOAD_DROP", 0.3, 0.07, 0.5, "V", "cell voltage drop at full throttle"),
    _kept_f("BAT1_R_INTERNAL", -1.0, -1.0, 0.2, "Ohm", "cell internal resistance (-1: from BAT1_V_LOAD_DROP)"),
    _kept_i("BAT1_SOURCE", 0, -1, 2, "", "battery 1 data from: -1 disabled, 0 power module, 1 MAVLink, 2 ESCs"),
    # manual control and flight modes (QGroundControl's radio and flight modes pages)
    _kept_i("COM_RC_IN_MODE", 1, 0, 4, "", "stick input: 0 RC, 1 joystick (MANUAL_CONTROL), 2-3 either, 4 none"),
    _kept_i("COM_RC_ARM_HYST", 1000, 100, 1500, "ms", "stick arm and disarm gesture duration"),
    _kept_i("COM_RC_OVERRIDE", 1, 0, 3, "", "stick override of auto (bit 0) and offboard (bit 1) modes"),
    _kept_f("COM_RC_STICK_OV", 30.0, 5.0, 80.0, "%", "stick deflection that overrides"),
    _kept_i("COM_RCL_EXCEPT", 0, 0, 7, "", "modes that ignore manual control loss: bits Mission, Hold, Offboard"),
    _kept_i("COM_DLL_EXCEPT", 0, 0, 7, "", "modes that ignore data link loss: bits Mission, Hold, Offboard"),
    *(
        _kept_i(f"RC_MAP_{axis}", 0, 0, 18, "", f"RC channel of the {axis.lower()} stick (0: none)")
        for axis in ("ROLL", "PITCH", "YAW", "THROTTLE")
    ),  # fmt: skip
    _kept_i("RC_MAP_FLTMODE", 0, 0, 18, "", "RC channel of the flight mode switch (0: none)"),
    *(
        _kept_i(f"COM_FLTMODE{k}", -1, -1, 13, "", f"flight mode of switch position {k} (-1: unassigned)")
        for k in range(1, 7)
    ),  # fmt: skip
    # arming and the commander's checks and actions (commander_params.c)
    _kept_i("COM_ARM_WO_GPS", 1, 0, 2, "", "GPS check failing: 0 deny arming, 1 warn, 2 ignore"),
    _kept_i("COM_ARM_SWISBTN", 0, 0, 1, "", "1: the arm switch is a momentary button"),
    _kept_i("COM_DISARM_MAN", 1, 0, 1, "", "1: disarming by stick in flight in manual thrust modes"),
    _kept_i("COM_ARM_MIS_REQ", 0, 0, 1, "", "1: arming needs a valid mission"),
    _kept_i("COM_ARMABLE", 1, 0, 1, "", "0: arming is refused (maintenance)"),
    _kept_f("COM_ARM_BAT_MIN", -1.0, -1.0, 0.9, "norm", "charge below which arming is refused (-1: BAT_CRIT_THR)"),
    _kept_f("COM_ARM_IMU_ACC", 0.7, 0.1, 1.0, "m/s^2", "accelerometer inconsistency between IMUs that refuses arming"),
    _kept_f("COM_ARM_IMU_GYR", 0.25, 0.02, 0.3, "rad/s", "gyroscope inconsistency between IMUs that refuses arming"),
    _kept_i("COM_ARM_MAG_ANG", 60, -1, 180, "deg", "heading inconsistency between compasses that refuses arming"),
    _kept_i("COM_ARM_MAG_STR", 2, 0, 2, "", "magnetic field strength check: 0 off, 1 deny arming, 2 warn"),
    _kept_i("COM_ARM_CHK_ESCS", 0, 0, 1, "", "1: check the ESCs' telemetry before arming"),
    _kept_i("COM_ARM_SDCARD", 1, 0, 2, "", "SD card check: 0 off, 1 warn, 2 deny arming"),
    _kept_i("COM_ARM_HFLT_CHK", 1, 0, 1, "", "1: hard fault files on the SD card refuse arming"),
    _kept_i("COM_ARM_ODID", 0, 0, 2, "", "Open Drone ID check: 0 off, 1 warn, 2 deny arming"),
    _kept_i("COM_ARM_AUTH_REQ", 0, 0, 1, "", "1: arming needs an authorizer's answer"),
    _kept_i("COM_ARM_AUTH_ID", 10, 0, 255, "", "system id of the arm authorizer"),
    _kept_i("COM_ARM_AUTH_MET", 0, 0, 1, "", "arm authorization: 0 one step, 1 two steps"),
    _kept_f("COM_ARM_AUTH_TO", 1.0, 0.0, 60.0, "s", "arm authorizer timeout"),
    _kept_i("COM_PREARM_MODE", 0, 0, 2, "", "prearmed state: 0 disabled, 1 safety button, 2 always"),
    _kept_i("COM_FORCE_SAFETY", 0, 0, 1, "", "1: safety on at disarm"),
    _kept_i("COM_MOT_TEST_EN", 1, 0, 1, "", "1: ACTUATOR_TEST is accepted"),
    _kept_f("COM_KILL_DISARM", 5.0, 0.0, 30.0, "s", "kill switch engaged this long: disarm"),
    _kept_f("COM_CPU_MAX", -1.0, -1.0, 100.0, "%", "CPU load that refuses arming (-1: no check, as PX4 SITL)"),
    _kept_f("COM_RAM_MAX", 95.0, -1.0, 100.0, "%", "memory use that refuses arming (-1: no check)"),
    _kept_i("COM_POWER_COUNT", 1, 0, 4, "", "redundant power modules expected"),
    _kept_i("COM_PARACHUTE", 0, 0, 1, "", "1: a MAVLink parachute is required"),
    _kept_i("COM_FLT_PROFILE", 0, 0, 300, "", "user flight profile: 0 default, 100 pro, 200 tester, 300 developer"),
    _kept_i("COM_FLIGHT_UUID", 0, 0, INT32_MAX, "", "next flight's id"),
    _kept_i("COM_TAKEOFF_ACT", 0, 0, 1, "", "after a takeoff: 0 Hold, 1 Mission if valid"),
    _kept_i("COM_HOME_EN", 1, 0, 1, "", "1: home is set automatically"),
    _kept_i("COM_HOME_IN_AIR", 0, 0, 1, "", "1: home may be set after takeoff"),
    _kept_i("COM_POSCTL_NAVL", 0, 0, 1, "", "Position mode without a position: 0 Altitude mode, 1 descend"),
    _kept_f("COM_POS_FS_EPH", 5.0, -1.0, 400.0, "m", "horizontal position error that invalidates the position"),
    _kept_f("COM_VEL_FS_EVH", 1.0, 0.0, 100.0, "m/s", "horizontal velocity error that invalidates the velocity"),
    _kept_f("COM_POS_LOW_EPH", -1.0, -1.0, 1000.0, "m", "low position accuracy failsafe threshold (-1: off)"),
    _kept_i("COM_POS_LOW_ACT", 3, 0, 5, "", "on low position accuracy: 0 none, 1 warn, 2 hold, 3 return, 5 land"),
    _kept_f("COM_OBC_LOSS_T", 5.0, 0.0, 60.0, "s", "onboard computer silent this long: warning"),
    _kept_i("COM_HLDL_LOSS_T", 120, 60, 3600, "s", "high latency data link loss time"),
    _kept_i("COM_HLDL_REG_T", 0, 0, 60, "s", "high latency data link regain time"),
    _kept_i("COM_QC_ACT", 0, -1, 2, "", "after a quadchute (VTOL): -1 warn, 0 return, 1 land, 2 hold"),
    _kept_i("COM_IMB_PROP_ACT", 0, -1, 2, "", "on an imbalanced propeller: -1 off, 0 warn, 1 return, 2 land"),
    _kept_i("COM_ACT_FAIL_ACT", 0, 0, 4, "", "on an actuator failure: 0 warn, 1 hold, 2 land, 3 return, 4 terminate"),
    _kept_f("COM_WIND_WARN", -1.0, -1.0, 1000.0, "m/s", "wind speed that warns (-1: off)"),
    _kept_f("COM_WIND_MAX", -1.0, -1.0, 1000.0, "m/s", "wind speed failsafe threshold (-1: off)"),
    _kept_i("COM_WIND_MAX_ACT", 0, 0, 5, "", "on high wind: 0 none, 1 warn, 2 hold, 3 return, 4 terminate, 5 land"),
    _kept_i("COM_FLT_TIME_MAX", -1, -1, INT32_MAX, "s", "flight time after which the vehicle returns (-1: off)"),
    _kept_i("COM_FLTT_LOW_ACT", 3, 0, 3, "", "remaining flight time below the way home: 0 none, 1 warn, 3 return"),
    _kept_f("COM_LKDOWN_TKO", 3.0, -1.0, 5.0, "s", "after takeoff, the failure detector may disarm within this"),
    _kept_i("COM_THROW_EN", 0, 0, 1, "", "1: start by throwing the vehicle"),
    _kept_f("COM_THROW_SPEED", 5.0, 0.0, 100.0, "m/s", "speed a throw must exceed"),
    _kept_i("COM_MODE_ARM_CHK", 0, 0, 1, "", "1: external modes may register while armed"),
)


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
    _f("MPC_TKO_RAMP_T", 3.0, 0.1, 10.0, "s", "takeoff: the climb-speed limit ramps up over this (control.takeoff)"),
    _f("MPC_TILTMAX_LND", 12.0, 0.0, 89.0, "deg", "maximum tilt until the takeoff ramp has ended"),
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
    _f("COM_SPOOLUP_TIME", 1.0, 0.0, 30.0, "s", "after arming the rotors idle this long before a takeoff"),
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
    *KEPT,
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
