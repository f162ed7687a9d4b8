"""Closed-loop manoeuvres of one SITL vehicle and the figures a control engineer reads off them.

Each function flies one manoeuvre (takeoff, hover, steps, yaw, square, wind, landing) in full
physics (default sensor noise unless given) and returns its figures. The tests assert on them
and `python -m mavfleet.tools.bench.flight` prints them for both airframes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mavfleet.autopilot import FlightMode, MissionItem
from mavfleet.sitl.vehicle import SimVehicle
from mavfleet.sitl.wind import WindConfig


def square(side_m: float, altitude_m: float, hold_s: float = 1.0) -> list[MissionItem]:
    """A square of waypoints side_m (m) on a side at altitude_m (m) above home, north first, back to home."""
    z = -altitude_m
    corners = [(side_m, 0.0), (side_m, side_m), (0.0, side_m), (0.0, 0.0)]
    return [MissionItem.waypoint(n, e, z, hold_s=hold_s) for n, e in corners]


def hovering(airframe: str = "quad_x", altitude_m: float = 5.0, settle_s: float = 3.0, **kw) -> SimVehicle:
    """A vehicle that took off and holds altitude_m above home."""
    v = SimVehicle(airframe, **kw)
    v.wait_ready()
    v.arm()
    v.takeoff(altitude_m)
    v.run_until(lambda: v.mode is FlightMode.AUTO_LOITER, timeout_s=30.0)
    v.run(settle_s)
    return v


def window(v: SimVehicle, t_from: float) -> dict[str, np.ndarray]:
    """The trace from simulation time t_from on."""
    a = v.trace.arrays()
    m = a["t"] >= t_from - 1e-9
    return {k: x[m] for k, x in a.items()}


def settling_time(t: np.ndarray, err: np.ndarray, band: float) -> float:
    """First time after which |err| stays within band (inf if it never does)."""
    outside = np.nonzero(np.abs(err) > band)[0]
    if len(outside) == 0:
        return float(t[0])
    if outside[-1] == len(t) - 1:
        return math.inf
    return float(t[outside[-1] + 1])


def stream_position(
    v: SimVehicle, target: tuple[float, float, float], seconds: float, yaw_rad: float = math.nan
) -> None:
    """OFFBOARD position setpoints at 50 Hz for `seconds`."""
    for _ in range(round(seconds * 50)):
        v.set_position_ned(*target, yaw_rad=yaw_rad)
        v.run(0.02)


@dataclass
class Step:
    peak: float  # highest value reached (m)
    settle_s: float  # time to stay within 0.1 m
    max_tilt_deg: float
    tilt_limit_deg: float


def takeoff(airframe: str = "quad_x", seed: int = 3, altitude_m: float = 5.0) -> Step:
    v = SimVehicle(airframe, seed=seed)
    v.wait_ready()
    v.arm()
    t0 = v.time_s
    v.takeoff(altitude_m)
    v.run(12.0)
    w = window(v, t0)
    alt = -w["pos"][:, 2]
    assert v.mode is FlightMode.AUTO_LOITER, v.mode
    return Step(float(alt.max()), settling_time(w["t"], alt - altitude_m, 0.1) - t0,
                float(np.degrees(w["tilt"].max())), v.params["MPC_TILTMAX_AIR"])  # fmt: skip


def position_step(airframe: str = "quad_x", seed: int = 5, distance_m: float = 5.0, **kw) -> Step:
    v = hovering(airframe, seed=seed, **kw)
    start = v.truth_local()
    target = (start[0] + distance_m, start[1], -5.0)
    t0 = v.time_s
    stream_position(v, target, 10.0)
    w = window(v, t0)
    err = np.linalg.norm(w["pos"] - np.array(target), axis=1)
    return Step(float((w["pos"][:, 0] - start[0]).max()), settling_time(w["t"], err, 0.1) - t0,
                float(np.degrees(w["tilt"].max())), v.params["MPC_TILTMAX_AIR"])  # fmt: skip


@dataclass
class Hold:
    horizontal_m: float  # largest horizontal distance from the hold point
    vertical_m: float
    mean_tilt_deg: float


def hover(airframe: str = "quad_x", seed: int = 4, seconds: float = 30.0, wind: WindConfig | None = None) -> Hold:
    v = hovering(airframe, seed=seed, wind=wind, settle_s=5.0 if wind else 3.0)
    hold = v.autopilot.status.trajectory.position_ned_m
    t0 = v.time_s
    v.run(seconds)
    w = window(v, t0)
    p = w["pos"]
    return Hold(float(np.hypot(p[:, 0] - hold[0], p[:, 1] - hold[1]).max()), float(np.abs(p[:, 2] - hold[2]).max()),
                float(np.degrees(w["tilt"]).mean()))  # fmt: skip


@dataclass
class Yaw:
    settle_s: float  # to stay within 2 degrees of the target
    altitude_disturbance_m: float


def yaw_step(airframe: str = "quad_x", seed: int = 9, step_deg: float = 90.0) -> Yaw:
    v = hovering(airframe, seed=seed)
    hold = v.truth_local()
    t0 = v.time_s
    target = math.radians(step_deg)
    stream_position(v, (hold[0], hold[1], -5.0), 5.0, yaw_rad=target)
    w = window(v, t0)
    err = np.degrees(np.angle(np.exp(1j * (w["euler"][:, 2] - target))))
    return Yaw(settling_time(w["t"], err, 2.0) - t0, float(np.abs(w["pos"][:, 2] + 5.0).max()))


@dataclass
class Mission:
    reached: list[int]
    speeds_m_s: list[float]  # true speed when each waypoint counted as reached
    errors_m: list[float]  # true distance to the waypoint then


def square_mission(airframe: str = "quad_x", seed: int = 7, side_m: float = 10.0, **kw) -> Mission:
    """kw: SimVehicle's, e.g. mass_scale or motor_scale: a vehicle that is not what its autopilot believes."""
    v = hovering(airframe, seed=seed, settle_s=1.0, **kw)
    items = square(side_m, 5.0, hold_s=1.0)
    v.fly_mission(items)
    mission = v.autopilot.commander.mission_task
    speeds: list[float] = []
    errors: list[float] = []

    def check() -> bool:
        while len(speeds) < len(mission.progress.reached):
            r = mission.progress.reached[len(speeds)]
            speeds.append(v.truth.speed_m_s)
            errors.append(math.dist(v.truth_local(), items[r.index].position_ned_m))
        return mission.progress.finished

    v.run_until(check, timeout_s=90.0)
    return Mission([r.index for r in mission.progress.reached], speeds, errors)


@dataclass
class Landing:
    detected: bool
    disarmed: bool
    rotor_rpm_after: float
    speed_after_m_s: float
    on_ground: bool
    distance_m: float  # from the point where LAND was commanded


def landing(airframe: str = "quad_x", seed: int = 8) -> Landing:
    v = hovering(airframe, seed=seed)
    point = v.truth_local()
    v.land()
    v.run_until(lambda: not v.armed, timeout_s=30.0)
    texts = [e.text for e in v.autopilot.drain_events()]
    v.run(1.0)
    p = v.truth_local()
    return Landing("Landing detected" in texts, "Disarmed by landing" in texts, max(v.truth.rotor_rpm),
                   v.truth.speed_m_s, v.truth.on_ground, math.hypot(p[0] - point[0], p[1] - point[1]))  # fmt: skip
