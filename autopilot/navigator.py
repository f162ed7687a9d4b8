"""Auto modes as tasks that turn the estimate into trajectory setpoints (PX4's navigator).

Each task is told the time (s) and the estimate at the position-loop rate and answers with a
TrajectorySetpoint; `done` says it finished, `landing` that it wants the land detector.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

from mavfleet.autopilot.estimator import Estimate
from mavfleet.autopilot.mathutil import NAN, Vec3, yaw_from_quat
from mavfleet.autopilot.mission import ItemKind, MissionItem
from mavfleet.autopilot.params import ParameterStore
from mavfleet.autopilot.setpoints import TrajectorySetpoint
from mavfleet.autopilot.trajectory import LineTrajectory


def stop_point(est: Estimate, accel_m_s2: float) -> Vec3:
    """Where the vehicle comes to rest braking at accel_m_s2 from its current velocity."""
    p, v = est.position_ned_m, est.velocity_ned_m_s
    return tuple(p[i] + v[i] * abs(v[i]) / (2 * accel_m_s2) for i in range(3))  # type: ignore[return-value]


def line(params: ParameterStore, start: Vec3, end: Vec3, t0: float, cruise: float | None = None) -> LineTrajectory:
    """A trajectory whose speed and acceleration respect the horizontal and vertical limits."""
    d = [end[i] - start[i] for i in range(3)]
    length = math.sqrt(sum(c * c for c in d)) or 1.0
    h_frac, v_frac = math.hypot(d[0], d[1]) / length, abs(d[2]) / length
    up = min(params["MPC_Z_V_AUTO_UP"], params["MPC_Z_VEL_MAX_UP"])
    down = min(params["MPC_Z_V_AUTO_DN"], params["MPC_Z_VEL_MAX_DN"])
    z_speed = up if d[2] < 0 else down
    z_acc = params["MPC_ACC_UP_MAX"] if d[2] < 0 else params["MPC_ACC_DOWN_MAX"]
    speed = min(
        (cruise or params["MPC_XY_CRUISE"]) / h_frac if h_frac > 1e-6 else math.inf,
        z_speed / v_frac if v_frac > 1e-6 else math.inf,
    )
    acc = min(
        params["MPC_ACC_HOR"] / h_frac if h_frac > 1e-6 else math.inf,
        z_acc / v_frac if v_frac > 1e-6 else math.inf,
    )
    return LineTrajectory(start, end, speed, acc, t0)


class Task:
    done = False
    landing = False

    def update(self, est: Estimate, t: float) -> TrajectorySetpoint:
        raise NotImplementedError


class HoldTask(Task):
    """Hold a point (AUTO.LOITER, POSCTL without sticks)."""

    def __init__(self, point: Vec3, yaw: float) -> None:
        self.setpoint = TrajectorySetpoint.hold(point, yaw)  # frozen, the same every tick: built once

    def update(self, est: Estimate, t: float) -> TrajectorySetpoint:
        return self.setpoint


class LineTask(Task):
    """Fly a line and stop at its end; done once there, slow and within the acceptance radius."""

    def __init__(self, traj: LineTrajectory, yaw: float, params: ParameterStore, acceptance_m: float = NAN) -> None:
        self.traj, self.yaw, self.params = traj, yaw, params
        self.acceptance = params["NAV_ACC_RAD"] if math.isnan(acceptance_m) else acceptance_m

    @property
    def end(self) -> Vec3:
        return self.traj.end

    def update(self, est: Estimate, t: float) -> TrajectorySetpoint:
        pos, vel, acc = self.traj.sample(t)
        if self.traj.done(t) and not self.done:
            e, v = est.position_ned_m, est.velocity_ned_m_s
            h_err = math.hypot(e[0] - pos[0], e[1] - pos[1])
            speed = math.sqrt(v[0] ** 2 + v[1] ** 2 + v[2] ** 2)
            self.done = (
                h_err <= self.acceptance
                and abs(e[2] - pos[2]) <= self.params["NAV_MC_ALT_RAD"]
                and speed <= self.params["NAV_ACC_SPEED"]
            )
        return TrajectorySetpoint(pos, vel, acc, self.yaw)


class LandTask(Task):
    """Descend over a point until the land detector says landed."""

    landing = True

    def __init__(self, xy: tuple[float, float], yaw: float, home_z: float, params: ParameterStore) -> None:
        self.xy, self.yaw, self.home_z, self.params = xy, yaw, home_z, params

    def update(self, est: Estimate, t: float) -> TrajectorySetpoint:
        height = self.home_z - est.position_ned_m[2]
        p = self.params
        fast = min(p["MPC_Z_V_AUTO_DN"], p["MPC_Z_VEL_MAX_DN"])
        speed = fast if height > p["MPC_LAND_ALT1"] else p["MPC_LAND_SPEED"]
        return TrajectorySetpoint((self.xy[0], self.xy[1], NAN), (0.0, 0.0, speed), yaw_rad=self.yaw)


@dataclass
class Sticks:
    """MANUAL_CONTROL as PX4 reads it: pitch x (forward +), roll y (right +), yaw r in [-1, 1],
    throttle z in [0, 1] (0.5: hold altitude in POSCTL), and when they came (s)."""

    x: float
    y: float
    z: float
    r: float
    time_s: float


class ManualPositionTask(Task):
    """POSCTL as PX4 flies it: sticks command velocity in the heading frame (MPC_VEL_MANUAL forward and
    sideways, MPC_Z_VEL_MAX_UP/DN up and down, MPC_MAN_Y_MAX yaw rate); a centred pair of sticks
    (MPC_HOLD_DZ) holds the position where they were released, the throttle centred holds altitude."""

    def __init__(self, est: Estimate, params: ParameterStore, sticks: Callable[[], Sticks | None]) -> None:
        self.params, self.sticks = params, sticks
        p = est.position_ned_m
        self.hold_xy: tuple[float, float] | None = (p[0], p[1])
        self.hold_z: float | None = p[2]
        self.yaw = yaw_from_quat(est.quaternion)
        self._t: float | None = None

    def update(self, est: Estimate, t: float) -> TrajectorySetpoint:
        dt = 0.0 if self._t is None else t - self._t
        self._t = t
        s, p = self.sticks(), self.params
        dz = p["MPC_HOLD_DZ"]
        x, y, z, r = (s.x, s.y, s.z, s.r) if s is not None else (0.0, 0.0, 0.5, 0.0)
        x, y, r = (_dead(v, dz) for v in (x, y, r))
        climb = _dead(2.0 * z - 1.0, dz)
        pos, vel = list(est.position_ned_m), [0.0, 0.0, 0.0]
        if x or y:
            c, sn = math.cos(self.yaw), math.sin(self.yaw)
            v = p["MPC_VEL_MANUAL"]
            vel[0], vel[1] = v * (c * x - sn * y), v * (sn * x + c * y)
            pos[0] = pos[1] = NAN
            self.hold_xy = None
        else:
            if self.hold_xy is None:
                self.hold_xy = stop_point(est, p["MPC_ACC_HOR"])[:2]
            pos[0], pos[1] = self.hold_xy
        if climb:
            vel[2] = -climb * (p["MPC_Z_VEL_MAX_UP"] if climb > 0 else p["MPC_Z_VEL_MAX_DN"])
            pos[2] = NAN
            self.hold_z = None
        else:
            if self.hold_z is None:
                self.hold_z = est.position_ned_m[2]
            pos[2] = self.hold_z
        yawspeed = r * math.radians(p["MPC_MAN_Y_MAX"])
        self.yaw = _wrap(self.yaw + yawspeed * dt) if r else self.yaw
        return TrajectorySetpoint(tuple(pos), tuple(vel), yaw_rad=self.yaw, yawspeed_rad_s=yawspeed)  # type: ignore[arg-type]


def _dead(v: float, zone: float) -> float:
    """PX4's stick deadzone: 0 inside it, rescaled to reach 1 at full deflection outside."""
    if abs(v) <= zone:
        return 0.0
    return math.copysign((abs(v) - zone) / (1.0 - zone), v)


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


@dataclass
class Reached:
    index: int
    time_s: float


class SequenceTask(Task):
    """Tasks one after the other; the last one stays active."""

    def __init__(self, tasks: list[Task]) -> None:
        self.tasks = tasks
        self.i = 0

    @property
    def current(self) -> Task:
        return self.tasks[self.i]

    @property
    def landing(self) -> bool:  # type: ignore[override]
        return self.current.landing

    def update(self, est: Estimate, t: float) -> TrajectorySetpoint:
        sp = self.current.update(est, t)
        if self.current.done and self.i + 1 < len(self.tasks):
            self.i += 1
            self._start_next(est, t)
        self.done = self.i == len(self.tasks) - 1 and self.current.done
        return sp

    def _start_next(self, est: Estimate, t: float) -> None:
        task = self.current
        if isinstance(task, _Deferred):
            self.tasks[self.i] = task.build(est, t)


class _Deferred(Task):
    """A task built only when it starts (its start point is where the previous one ended)."""

    def __init__(self, build) -> None:  # callable(est, t) -> Task
        self.build = build


def takeoff_task(est: Estimate, t: float, params: ParameterStore, home_z: float, altitude_m: float) -> Task:
    p = est.position_ned_m
    yaw = yaw_from_quat(est.quaternion)
    start = (p[0], p[1], p[2])
    end = (p[0], p[1], home_z - altitude_m)
    speed = params["MPC_TKO_SPEED"]
    traj = LineTrajectory(start, end, speed, params["MPC_ACC_UP_MAX"] * 0.5, t)
    return LineTask(traj, yaw, params)  # holds the end point once there


def return_height_m(params: ParameterStore, distance_m: float, height_m: float) -> float:
    """The height above the destination RTL returns at, as PX4's RTL::computeReturnAltitude (src/modules/
    navigator/rtl.cpp) for a multicopter: within RTL_MIN_DIST of the destination only as high as the cone of
    RTL_CONE_ANG asks (at least 2 NAV_ACC_RAD, or 2 distances within NAV_ACC_RAD), else RTL_RETURN_ALT; never
    below the height the vehicle is at (distance_m, height_m: where the vehicle is, m)."""
    top = params["RTL_RETURN_ALT"]
    cone = params["RTL_CONE_ANG"]
    if cone <= 0:
        return max(height_m, top)
    acc = params["NAV_ACC_RAD"]
    h = top
    if distance_m <= acc:
        h = 2.0 * distance_m
    else:
        if distance_m <= params["RTL_MIN_DIST"]:
            h = min(distance_m / math.tan(math.radians(min(89.0, max(1.0, cone)))), h)
        h = max(h, 2.0 * acc)
    return height_m if h < height_m else min(h, top)  # PX4's constrain(h, height, top)


def rtl_task(est: Estimate, t: float, params: ParameterStore, home: Vec3, rally: list[Vec3] | None = None) -> Task:
    """PX4's RTL (src/modules/navigator/rtl_direct.cpp): climb to the return height (return_height_m) above the
    nearest of home and the rally points, fly there, descend to RTL_DESCEND_ALT above it, land."""
    p = est.position_ned_m
    yaw = yaw_from_quat(est.quaternion)
    dest, return_z = rtl_return(p, params, home, rally)
    descend_z = max(return_z, dest[2] - params["RTL_DESCEND_ALT"])
    climb_end = (p[0], p[1], return_z)
    over_dest = (dest[0], dest[1], return_z)
    low = (dest[0], dest[1], descend_z)
    return SequenceTask(
        [
            LineTask(line(params, p, climb_end, t), yaw, params),
            _Deferred(lambda e, t2: LineTask(line(params, e.position_ned_m, over_dest, t2), yaw, params)),
            _Deferred(lambda e, t2: LineTask(line(params, e.position_ned_m, low, t2), yaw, params)),
            LandTask((dest[0], dest[1]), yaw, dest[2], params),
        ]
    )


def rtl_return(p: Vec3, params: ParameterStore, home: Vec3, rally: list[Vec3] | None) -> tuple[Vec3, float]:
    """Where RTL from p goes, the nearest of home and the rally points (PX4's RTL_TYPE 0), and the down
    coordinate it returns at (m)."""
    dest = min([home, *(rally or [])], key=lambda q: math.hypot(q[0] - p[0], q[1] - p[1]))
    return dest, dest[2] - return_height_m(params, math.hypot(dest[0] - p[0], dest[1] - p[1]), dest[2] - p[2])


def land_at_task(est: Estimate, t: float, params: ParameterStore, xy: tuple[float, float], yaw: float,
                 ground_z: float, cruise: float | None = None) -> Task:  # fmt: skip
    """A mission LAND as PX4 flies it: to the point at the current altitude and cruise speed, then down."""
    p = est.position_ned_m
    if math.isnan(xy[0]) or math.hypot(xy[0] - p[0], xy[1] - p[1]) < params["NAV_ACC_RAD"]:
        here = (p[0], p[1]) if math.isnan(xy[0]) else xy
        return LandTask(here, yaw, ground_z, params)
    over = (xy[0], xy[1], p[2])
    return SequenceTask([LineTask(line(params, p, over, t, cruise), yaw, params), LandTask(xy, yaw, ground_z, params)])


class _Forever(Task):
    """A task that never completes (NAV_LOITER_UNLIM: the mission waits here until told otherwise)."""

    def __init__(self, task: Task) -> None:
        self.task = task

    def update(self, est: Estimate, t: float) -> TrajectorySetpoint:
        return self.task.update(est, t)


@dataclass
class MissionProgress:
    current: int = 0
    reached: list[Reached] = field(default_factory=list)
    finished: bool = False


class MissionTask(Task):
    """Fly mission items in order; each waypoint is reached at rest, then held for hold_s."""

    def __init__(
        self,
        items: list[MissionItem],
        params: ParameterStore,
        home: Vec3,
        start_index: int = 0,
        rally: list[Vec3] | None = None,
    ) -> None:
        self.items, self.params, self.home, self.rally = items, params, home, rally or []
        self._jumps: dict[int, int] = {}  # JUMP item -> jumps made
        self.progress = MissionProgress(current=start_index)
        self.said_end = False  # the commander has said the mission finished
        self.cruise: float | None = None
        self._task: Task | None = None
        self._hold_until: float | None = None
        self._yaw = NAN

    @property
    def landing(self) -> bool:  # type: ignore[override]
        return self._task is not None and self._task.landing

    def update(self, est: Estimate, t: float) -> TrajectorySetpoint:
        if math.isnan(self._yaw):
            self._yaw = yaw_from_quat(est.quaternion)
        if self._task is None:
            self._task = self._start_item(est, t)
        sp = self._task.update(est, t)
        if self._task.done and not self.progress.finished:
            self._item_done(est, t)
        return sp

    def jump_to(self, index: int) -> None:
        """Continue with item `index` (MISSION_SET_CURRENT)."""
        self.progress.current = index
        self._task = None
        self._hold_until = None

    def _start_item(self, est: Estimate, t: float) -> Task:
        prog = self.progress
        while prog.current < len(self.items) and self.items[prog.current].kind in (ItemKind.CHANGE_SPEED,
                                                                                   ItemKind.JUMP):  # fmt: skip
            item = self.items[prog.current]
            if item.kind is ItemKind.CHANGE_SPEED:
                self.cruise = item.speed_m_s
                prog.current += 1
                continue
            done = self._jumps.get(prog.current, 0)
            if done < item.repeat:
                self._jumps[prog.current] = done + 1
                prog.current = item.jump_index
            else:
                prog.current += 1
        here = est.position_ned_m
        if prog.current >= len(self.items):
            prog.finished = True
            self.done = True
            return HoldTask(stop_point(est, self.params["MPC_ACC_HOR"]), self._yaw)
        item = self.items[prog.current]
        if not math.isnan(item.yaw_rad):
            self._yaw = item.yaw_rad
        target = tuple(here[i] if math.isnan(item.position_ned_m[i]) else item.position_ned_m[i] for i in range(3))
        if item.kind is ItemKind.DELAY:
            return LineTask(line(self.params, here, here, t), self._yaw, self.params)  # reached at once, then held
        if item.kind in (ItemKind.WAYPOINT, ItemKind.LOITER_TIME):
            return LineTask(
                line(self.params, here, target, t, self.cruise),
                self._yaw,
                self.params,
                item.acceptance_m,
            )
        if item.kind is ItemKind.TAKEOFF:
            z = target[2] if not math.isnan(item.position_ned_m[2]) else self.home[2] - self.params["MIS_TAKEOFF_ALT"]
            return LineTask(line(self.params, here, (here[0], here[1], z), t), self._yaw, self.params)
        if item.kind is ItemKind.LAND:
            xy = (item.position_ned_m[0], item.position_ned_m[1])
            return land_at_task(est, t, self.params, xy, self._yaw, self.home[2], self.cruise)
        if item.kind is ItemKind.LOITER_UNLIM:
            return _Forever(LineTask(line(self.params, here, target, t, self.cruise), self._yaw, self.params))
        return rtl_task(est, t, self.params, self.home, self.rally)

    def _item_done(self, est: Estimate, t: float) -> None:
        item = self.items[self.progress.current]
        if self._hold_until is None:
            self.progress.reached.append(Reached(self.progress.current, t))
            self._hold_until = t + item.hold_s
        if t >= self._hold_until:
            self._hold_until = None
            self.progress.current += 1
            self._task = self._start_item(est, t)
