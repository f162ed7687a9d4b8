"""The world: actors, the vehicles' collision shapes, and the contacts between them.

    world = World(actors, origin, ground_down_m=0.1)
    world.add_vehicle(sysid, sim, on_crash=vehicle.crash)
    every control tick: world.step(time_us); then the vehicles step (their physics calls the contacts)

Frames and units: the shared NED frame of the scenario (origin `origin`, m), ground the plane
down = ground_down_m (where the vehicles' JSBSim ground lies); forces N, moments N m.

Each control tick a broad phase (bounding spheres, refreshed at 10 Hz with a margin no vehicle or
actor can cross in that time) finds which vehicles may touch something. Only those get a contact
hook, which runs before each of their physics steps: FCL (GJK/EPA on the exact shapes) gives the
penetration depth, normal and point; the contact is a spring-damper along the normal (stiffness,
damping) with Coulomb friction (regularised by the same damping below the sliding limit), applied
to JSBSim as a force at the CG and a moment about it, and to a dynamic actor equally and
oppositely. Another vehicle counts at its last control tick's pose. A contact whose closing speed
at onset exceeds crash_speed_m_s is a crash: an event in the log and `on_crash`, which for our
autopilot is its failure detector (motors stopped, disarmed). Dynamic actors integrate at the
physics rate, with gravity, their contacts with the ground (closed form: the box's corners, the
ellipsoid's lowest point, the capsule's end spheres) and the vehicles' pushes.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import fcl
import numpy as np

from mavfleet.autopilot.events import Severity
from mavfleet.autopilot.jit import jit, jittable
from mavfleet.autopilot.mathutil import GRAVITY
from mavfleet.logs.geodesy import GeodeticPoint, LocalTangentPlane
from mavfleet.sitl.quadrotor import QuadrotorSim
from mavfleet.sitl.world.actors import ActorSpec, BodyState, kinematic_state, parse_actor
from mavfleet.sitl.world.shapes import SHAPES, Shape, rotation_from_euler

REFRESH_US = 100_000  # the broad phase's period
MIN_TICK_S = 0.004  # the first call's horizon for the close set (later calls use the period since the last)
MARGIN_SPEED_M_S = 3.0  # beyond a body's own speed: what it could gain within a refresh (30 m/s^2, 3 g)
DOWN = np.array([0.0, 0.0, 1.0])
SLEEP_SPEED = 0.01  # m/s and rad/s: below both, a grounded dynamic actor with nothing near it sleeps
ANGULAR_DAMPING = 0.02  # per second, on dynamic actors: air and the unmodelled, so a tumble dies out


@dataclass(frozen=True)
class ContactParams:
    """The contact model ([world] in a scenario): stiffness N/m, damping N s/m, Coulomb friction
    coefficient, and the closing speed (m/s) above which a contact is a crash (PX4 lands at 0.7)."""

    stiffness_n_m: float = 3000.0
    damping_n_s_m: float = 60.0
    friction: float = 0.5
    crash_speed_m_s: float = 0.8

    def __post_init__(self) -> None:
        for name in ("stiffness_n_m", "damping_n_s_m", "friction", "crash_speed_m_s"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v > 0):
                raise ValueError(f"world.{name} = {v!r}: must be a number > 0")


@jittable
def contact_force(
    depth: float, normal: np.ndarray, v_rel: np.ndarray, stiffness: float, damping: float, friction: float
) -> tuple[np.ndarray, float]:
    """The force (N, shared frame) on body A from a contact with B: depth (m) along `normal` (unit, A to B),
    v_rel the velocity of A's contact point less B's (m/s); stiffness N/m, damping N s/m, Coulomb friction.
    Returns it and the closing speed (m/s, > 0 when A moves into B)."""
    closing = v_rel[0] * normal[0] + v_rel[1] * normal[1] + v_rel[2] * normal[2]
    push = stiffness * depth + damping * closing
    if push <= 0.0:  # separating faster than the spring pushes: no pull
        return np.zeros(3), closing
    slide = v_rel - closing * normal
    speed = math.sqrt(slide[0] ** 2 + slide[1] ** 2 + slide[2] ** 2)
    force = -push * normal
    if speed > 1e-9:
        force = force - min(friction * push, damping * speed) * slide / speed
    return force, closing


@dataclass(frozen=True)
class WorldSpec:
    """What a world is built from: its actors, the shared frame's origin and the contact model."""

    actors: tuple[ActorSpec, ...]
    origin: GeodeticPoint
    contact: ContactParams = ContactParams()


def parse_world(actors: Sequence[dict], table: dict, origin: GeodeticPoint) -> WorldSpec:
    """[[actor]] tables and the [world] table (the contact model's keys) as a WorldSpec; errors name the key."""
    keys = {f for f in ContactParams.__dataclass_fields__}
    for key in table:
        if key not in keys:
            raise ValueError(f"world.{key}: unknown key (known: {', '.join(sorted(keys))})")
    specs = tuple(parse_actor(row, f"actor[{i}].") for i, row in enumerate(actors))
    names = [a.name for a in specs]
    for i, name in enumerate(names):
        if name in names[:i]:
            raise ValueError(f"actor[{i}].name = {name!r}: another actor has that name")
    return WorldSpec(specs, origin, ContactParams(**table))


CONTACT_REQUEST = fcl.CollisionRequest(num_max_contacts=1, enable_contact=True)  # the deepest contact, with its point
CONTACT_QUIET_US = 500_000  # a contact that resumes within this of its end is the same contact (one event)


@dataclass
class ContactEvent:
    time_us: int
    sysid: int
    other: str
    closing_m_s: float
    crash: bool


class Body:
    """A shape with a pose: a plain (position, speed) for the broad phase, and in FCL when it may touch."""

    def __init__(self, name: str, shape: Shape) -> None:
        self.name = name
        self.shape = shape
        self.radius = shape.bounding_radius_m
        self.fcl = fcl.CollisionObject(shape.fcl_geometry(), fcl.Transform())
        self.state = BodyState(np.zeros(3), np.zeros(3), np.eye(3))

    def place(self, state: BodyState) -> None:
        self.state = state
        self.fcl.setTransform(fcl.Transform(state.rotation, state.position))

    def reach(self, state: BodyState, horizon_s: float) -> tuple[float, ...]:
        """The axis-aligned box the body can sweep within horizon_s: low N, E, D then high N, E, D (shared, m)."""
        v = state.velocity
        grow = (math.sqrt(float(v @ v)) + MARGIN_SPEED_M_S) * horizon_s
        half = self.shape.aabb_half_m(state.rotation)
        p = state.position
        hn, he, hd = float(half[0]) + grow, float(half[1]) + grow, float(half[2]) + grow
        pn, pe, pd = float(p[0]), float(p[1]), float(p[2])
        return (pn - hn, pe - he, pd - hd, pn + hn, pe + he, pd + hd)

    def point_velocity(self, point: np.ndarray) -> np.ndarray:
        s = self.state
        return s.velocity + _cross(s.omega, point - s.position)


class Actor(Body):
    def __init__(self, spec: ActorSpec) -> None:
        super().__init__(spec.name, spec.shape)
        self.spec = spec
        self._static_reach: dict[float, tuple[float, ...]] = {}
        self.dynamic = spec.kind == "dynamic"
        self.moving = spec.kind == "kinematic"
        self.place(kinematic_state(spec, 0.0))
        self.impulse = np.zeros(3)  # N s from the vehicles since the last step (dynamic actors)
        self.angular_impulse = np.zeros(3)  # N m s about the CG
        if self.dynamic:
            self.mass = float(spec.mass_kg)
            self.inertia = np.array(spec.shape.inertia_kg_m2(self.mass))

    def at(self, time_us: int) -> BodyState:
        """Its state at time_us, for the broad phase."""
        return kinematic_state(self.spec, time_us * 1e-6) if self.moving else self.state

    def reach(self, state: BodyState, horizon_s: float) -> tuple[float, ...]:
        if self.spec.kind != "static":
            return super().reach(state, horizon_s)
        box = self._static_reach.get(horizon_s)  # a static actor's box never changes
        if box is None:
            box = self._static_reach[horizon_s] = super().reach(state, horizon_s)
        return box


class VehicleBody(Body):
    def __init__(self, sysid: int, sim: QuadrotorSim, plane: LocalTangentPlane, on_crash) -> None:
        super().__init__(f"vehicle {sysid}", Shape("ellipsoid", sim.airframe.collision_radii_m))
        self.sysid, self.sim, self.plane, self.on_crash = sysid, sim, plane, on_crash
        self.candidates: list[Body] = []  # what it may reach before the broad phase's next refresh
        self.close: list[Body] = []  # what it may touch within this control tick
        self.last_touch_us: dict[str, int] = {}
        self.touching: set[str] = set()
        self.crashed = False

    def at(self, time_us: int) -> BodyState:
        """Its state at its last control tick (time_us is that tick's)."""
        t = self.sim.truth()
        rotation = rotation_from_euler(*t.euler_rad)
        return BodyState(np.array(self.plane.to_ned(t.lat_deg, t.lon_deg, t.alt_m)), np.array(t.velocity_ned_m_s),
                         rotation, rotation @ np.array(t.rates_frd_rad_s))  # fmt: skip

    def place_at_tick(self) -> None:
        self.place(self.at(self.sim.time_us))

    def state_now(self) -> BodyState:
        """The vehicle after its last physics step, in the shared frame."""
        lat, lon, alt, vel, euler, rates = self.sim.state_now()
        rotation = rotation_from_euler(*euler)
        position = np.array(self.plane.to_ned(lat, lon, alt))
        return BodyState(position, np.array(vel), rotation, rotation @ np.array(rates))


class World:
    def __init__(
        self,
        actors: Sequence[ActorSpec],
        origin: GeodeticPoint,
        ground_down_m: float,
        params: ContactParams | None = None,
        record: Callable[[tuple], None] | None = None,
    ) -> None:
        """record: as a vehicle's (sitl.records.Record): the contact events, per vehicle."""
        names = [a.name for a in actors]
        if len(set(names)) != len(names):
            raise ValueError(f"actor names must be unique, got {names}")
        self.params = params or ContactParams()
        self.plane = LocalTangentPlane(origin)
        self.ground_down_m = ground_down_m
        self.actors = [Actor(a) for a in actors]
        self.vehicles: list[VehicleBody] = []
        self.events: list[ContactEvent] = []
        self.record = record
        self.time_us = 0
        self._next_refresh_us = 0

    @classmethod
    def for_fleet(cls, spec: WorldSpec, vehicles: Sequence, record=None) -> World:
        """The world of a fleet's vehicles (anything with sysid, physics and crash: MavlinkVehicle, HilVehicle),
        its ground where the first one's JSBSim ground lies (each vehicle's CG boots at down 0)."""
        world = cls(spec.actors, spec.origin, vehicles[0].physics.airframe.gear_depth_m, spec.contact, record)
        for v in vehicles:
            world.add_vehicle(v.sysid, v.physics, v.crash)
        return world

    def add_vehicle(self, sysid: int, sim: QuadrotorSim, on_crash: Callable[[str], None] | None = None) -> None:
        """A vehicle that can touch the actors and the other vehicles; on_crash(text) when it crashes."""
        v = VehicleBody(sysid, sim, self.plane, on_crash)
        v.place_at_tick()
        self.vehicles.append(v)

    # -- stepping ------------------------------------------------------------------------------
    def step(self, time_us: int) -> None:
        """Move the actors to time_us (dynamic ones under what pushed them since the last call) and arm the
        contact hooks of the vehicles that may touch something before the next call."""
        dt_s = (time_us - self.time_us) * 1e-6
        self.time_us = time_us
        for a in self.actors:
            if a.dynamic and not self._asleep(a):
                self._integrate(a, dt_s)
        if time_us >= self._next_refresh_us:
            self._next_refresh_us = time_us + REFRESH_US
            self._broad_phase(time_us)
        tick_s = max(dt_s, MIN_TICK_S)  # the coming period, taken to be the last one: the close set lasts it
        placed: dict[int, BodyState] = {}
        for v in self.vehicles:
            close: list[Body] = []
            if v.candidates:
                mine = placed.setdefault(id(v), v.at(time_us))
                box = v.reach(mine, tick_s)
                for b in v.candidates:
                    state = placed.get(id(b))
                    if state is None:
                        state = placed[id(b)] = b.at(time_us)
                    if _overlap(box, b.reach(state, tick_s)):
                        close.append(b)
            if close:
                for b in close:
                    if b.state is not placed[id(b)]:
                        b.place(placed[id(b)])
                v.close = close
                v.sim.contact_hook = lambda v=v: self._contacts(v)
            elif v.sim.contact_hook is not None:
                v.sim.contact_hook = None
                v.sim.set_contact((0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
                v.touching.clear()

    def _broad_phase(self, time_us: int) -> None:
        """Each vehicle's candidates: the bodies whose boxes it could reach before the next refresh."""
        horizon = REFRESH_US * 1e-6
        boxes = [(b, b.reach(b.at(time_us), horizon)) for b in (*self.actors, *self.vehicles)]
        for v in self.vehicles:
            mine = next(box for b, box in boxes if b is v)
            v.candidates = [b for b, box in boxes if b is not v and _overlap(mine, box)]

    # -- contacts --------------------------------------------------------------------------------
    def _contacts(self, v: VehicleBody) -> None:
        """Before one physics step of v: the contact force and moment from everything it touches now."""
        v.place(v.state_now())
        dt_s = 1.0 / v.sim.physics_rate_hz
        p = self.params
        force, moment = np.zeros(3), np.zeros(3)
        for other in v.close:
            result = fcl.CollisionResult()
            if not fcl.collide(v.fcl, other.fcl, CONTACT_REQUEST, result):
                v.touching.discard(other.name)
                continue
            c = result.contacts[0]
            point, normal = np.asarray(c.pos), np.asarray(c.normal)
            v_rel = v.point_velocity(point) - other.point_velocity(point)
            f, closing = contact_force(c.penetration_depth, normal, v_rel, p.stiffness_n_m, p.damping_n_s_m, p.friction)
            if other.name not in v.touching:
                v.touching.add(other.name)
                self._onset(v, other.name, closing)
            v.last_touch_us[other.name] = v.sim.time_us
            force += f
            moment += _cross(point - v.state.position, f)
            if isinstance(other, Actor) and other.dynamic:
                other.impulse -= f * dt_s
                other.angular_impulse -= _cross(point - other.state.position, f) * dt_s
        body_moment = v.state.rotation.T @ moment
        v.sim.set_contact((float(force[0]), float(force[1]), float(force[2])),
                          (float(body_moment[0]), float(body_moment[1]), float(body_moment[2])))  # fmt: skip

    def _onset(self, v: VehicleBody, other: str, closing: float) -> None:
        """A contact begins: a crash if fast enough, else an event unless it only resumes one just ended."""
        crash = closing > self.params.crash_speed_m_s and not v.crashed
        resumed = v.sim.time_us - v.last_touch_us.get(other, -(10**12)) < CONTACT_QUIET_US
        if resumed and not crash:
            return
        self.events.append(ContactEvent(v.sim.time_us, v.sysid, other, float(closing), bool(crash)))
        severity = Severity.CRITICAL if crash else Severity.WARNING
        text = f"World: contact with {other} at {max(closing, 0.0):.2f} m/s" + (" (crash)" if crash else "")
        if self.record is not None:
            self.record(("event", v.sim.time_us, v.sysid, int(severity), text))
        if crash:
            v.crashed = True
            if v.on_crash is not None:
                v.on_crash(f"impact with {other} at {closing:.1f} m/s")

    # -- dynamic actors ------------------------------------------------------------------------------
    def _asleep(self, a: Actor) -> bool:
        """A dynamic actor at rest on the ground with nothing pushing it is not integrated (physics engines
        call it sleeping); a push, or a vehicle among its neighbours, wakes it."""
        s = a.state
        if float(s.velocity @ s.velocity) > SLEEP_SPEED**2 or float(s.omega @ s.omega) > SLEEP_SPEED**2:
            return False
        if a.impulse.any() or a.angular_impulse.any() or any(a in v.candidates for v in self.vehicles):
            return False
        points = ground_points(SHAPES.index(a.shape.kind), np.array(a.shape.size_m), s.rotation)
        return s.position[2] + float(points[:, 2].max()) >= self.ground_down_m

    def _integrate(self, a: Actor, dt_s: float) -> None:
        """Advance a free rigid body by dt_s in 1 ms steps: gravity, the ground, the vehicles' pushes."""
        if dt_s <= 0:
            return
        n = max(1, round(dt_s * 1000))
        s, p = a.state, self.params
        position, velocity, rotation, omega = s.position.copy(), s.velocity.copy(), s.rotation.copy(), s.omega.copy()
        rigid_body_steps(position, velocity, rotation, omega, a.inertia, a.mass, a.impulse / dt_s,
                         a.angular_impulse / dt_s, SHAPES.index(a.shape.kind), np.array(a.shape.size_m),
                         self.ground_down_m, p.stiffness_n_m, p.damping_n_s_m, p.friction, n, dt_s / n)  # fmt: skip
        a.impulse, a.angular_impulse = np.zeros(3), np.zeros(3)
        a.place(BodyState(position, velocity, rotation, omega))


def _overlap(a: tuple[float, ...], b: tuple[float, ...]) -> bool:
    """Two boxes (low N, E, D, high N, E, D) overlap."""
    return a[0] <= b[3] and b[0] <= a[3] and a[1] <= b[4] and b[1] <= a[4] and a[2] <= b[5] and b[2] <= a[5]


@jittable
def ground_points(kind: int, size: np.ndarray, rotation: np.ndarray) -> np.ndarray:
    """Points of a shape (rows, relative to its centre, shared frame) whose depth below the ground is its
    contact with it: a box's eight corners, an ellipsoid's lowest point, the lowest point of each of a
    capsule's end spheres (so that a resting box or capsule stands on more than one point). kind indexes
    SHAPES; size is Shape.size_m; rotation body->NED."""
    if kind == 0:  # box: the eight corners
        out = np.empty((8, 3))
        k = 0
        for sx in (-0.5, 0.5):
            for sy in (-0.5, 0.5):
                for sz in (-0.5, 0.5):
                    out[k] = _apply(rotation, np.array([sx * size[0], sy * size[1], sz * size[2]]))
                    k += 1
        return out
    if kind == 1:  # ellipsoid: its lowest point, R A^2 R^T d / |A R^T d| for d = down
        scaled = size * rotation[2]  # A R^T d: the third row of R
        out = np.empty((1, 3))
        out[0] = _apply(rotation, size * scaled / max(math.sqrt(_dot(scaled, scaled)), 1e-12))
        return out
    out = np.empty((2, 3))  # capsule: the lowest point of each end sphere
    for k in range(2):
        out[k] = _apply(rotation, np.array([0.0, 0.0, (k - 0.5) * size[2]]))
        out[k, 2] += size[0]
    return out


@jit
def rigid_body_steps(position, velocity, rotation, omega, inertia, mass, push, twist, kind, size, ground_down,
                     stiffness, damping, friction, n, h):  # fmt: skip
    """n steps of h s of a free rigid body, in place: position, velocity (shared NED m, m/s), rotation
    body->NED, omega (NED rad/s); principal inertia (kg m^2, body), mass kg; push (N) and twist (N m)
    from outside; gravity and the ground (spring-damper and friction at its ground points)."""
    down = np.array([0.0, 0.0, 1.0])
    for _ in range(n):
        force = push + mass * GRAVITY * down
        torque = twist.copy()
        for r in ground_points(kind, size, rotation):
            depth = position[2] + r[2] - ground_down
            if depth > 0.0:
                fg, _ = contact_force(depth, down, velocity + _cross(omega, r), stiffness, damping, friction)
                force += fg
                torque += _cross(r, fg)
        velocity += force / mass * h
        position += velocity * h
        # Euler's equations in the body frame: I w_dot = tau - w x I w
        w_body, tau_body = _apply_t(rotation, omega), _apply_t(rotation, torque)
        w_dot = (tau_body - _cross(w_body, inertia * w_body)) / inertia
        omega += _apply(rotation, w_dot) * h
        omega *= 1.0 - ANGULAR_DAMPING * h
        rotation[:] = _turned(rotation, omega * h)


@jittable
def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a x b for 3-vectors (numpy's np.cross is slow on arrays this small)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


@jittable
def _dot(a: np.ndarray, b: np.ndarray) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


@jittable
def _apply(m: np.ndarray, v: np.ndarray) -> np.ndarray:
    """m @ v for a 3x3 m (numba's matrix product needs SciPy's BLAS)."""
    return np.array([_dot(m[0], v), _dot(m[1], v), _dot(m[2], v)])


@jittable
def _apply_t(m: np.ndarray, v: np.ndarray) -> np.ndarray:
    """m.T @ v for a 3x3 m."""
    return m[0] * v[0] + m[1] * v[1] + m[2] * v[2]


@jittable
def _turned(rotation: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """rotation turned by the rotation vector `angle` (shared frame, rad; Rodrigues), re-orthonormalised."""
    theta = math.sqrt(_dot(angle, angle))
    if theta < 1e-12:
        return rotation
    k = angle / theta
    out = np.empty((3, 3))
    s, c = math.sin(theta), math.cos(theta)
    for j in range(3):  # each column (a body axis in the shared frame) turned about k
        col = rotation[:, j].copy()
        col = col * c + _cross(k, col) * s + k * _dot(k, col) * (1.0 - c)
        out[:, j] = col
    x = out[:, 0] / math.sqrt(_dot(out[:, 0], out[:, 0]))  # Gram-Schmidt on the columns
    y = out[:, 1] - _dot(x, out[:, 1]) * x
    y = y / math.sqrt(_dot(y, y))
    out[:, 0], out[:, 1], out[:, 2] = x, y, _cross(x, y)
    return out
