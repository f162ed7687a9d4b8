"""What the formation daemon flies: the vehicles and their leader tree, the law and its settings, the
reference and the daemon's own settings.

    spec = formation_spec(vehicle_rows, mpc_table, reference_table, daemon_table, origin)

Built from a scenario's tables (mavfleet.tools.scenario reads the file) and checked on construction,
each error naming the key and the value: the leader tree (no cycle, no missing leader), the law's
settings, and whether the reference and the starting positions can be flown within its bounds.
Positions are NED metres in the scenario's shared frame, whose origin is `origin`; times are seconds
of mission time (0 = take-off starts). Nothing here knows of a simulator: the same spec flies real
PX4 or ArduPilot vehicles.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from typing import Any

from mavfleet.formation.laws import law_settings
from mavfleet.formation.mpc_settings import MpcSettings
from mavfleet.formation.reference import Leg, Reference
from mavfleet.logs.geodesy import PX4_DEFAULT_HOME, GeodeticPoint
from mavfleet.logs.spec_checks import check_known_keys, is_number

MIN_SEPARATION_M = 1.0
API_PORT = 14540  # PX4 SITL's API port for instance 0; instance i is API_PORT + i


@dataclass(frozen=True)
class VehicleSpec:
    """One vehicle of the formation. `offset_m` is the desired d = q_leader - q_self (N, E m); leader 0 is V0.

    start_ned_m: where it stands before take-off (N, E m, shared frame); url: where the daemon listens for
    it (a pymavlink URL; empty: PX4 SITL's API port 14540 + id - 1).
    """

    id: int
    leader: int
    offset_m: tuple[float, float]
    start_ned_m: tuple[float, float]
    url: str = ""

    def __post_init__(self) -> None:
        if not isinstance(self.id, int) or isinstance(self.id, bool) or not 1 <= self.id <= 254:
            raise ValueError(f"vehicle.id = {self.id!r}: must be an integer sysid in 1..254")
        if not isinstance(self.leader, int) or self.leader < 0:
            raise ValueError(f"vehicle {self.id}: leader = {self.leader!r}: must be 0 (the reference) or a vehicle id")
        if self.leader == self.id:
            raise ValueError(f"vehicle {self.id}: leader = {self.leader}: a vehicle cannot lead itself")
        for name in ("offset_m", "start_ned_m"):
            value = getattr(self, name)
            if len(value) != 2 or not all(is_number(c) for c in value):
                raise ValueError(f"vehicle {self.id}: {name} = {value!r}: must be two finite numbers [N, E] in m")

    @property
    def connection_url(self) -> str:
        """Where the daemon listens for this vehicle: PX4 SITL's API port 14540 + instance by default."""
        return self.url or f"udpin://0.0.0.0:{API_PORT + self.id - 1}"


@dataclass(frozen=True)
class DaemonSettings:
    """leader_timeout_s: a leader silent this long (s) is lost, and its followers hold position.
    leader_filter_gain: the share of a leader's measured state a follower blends into the leader's plan
    each message (1: the measurement as it is; mavfleet.formation.agent.LeaderObserver)."""

    leader_timeout_s: float = 1.0
    leader_filter_gain: float = 0.2

    def __post_init__(self) -> None:
        t = self.leader_timeout_s
        if not (is_number(t) and t > 0):
            raise ValueError(f"daemon.leader_timeout_s = {t!r}: must be a number of seconds > 0")
        g = self.leader_filter_gain
        if not (is_number(g) and 0 < g <= 1):
            raise ValueError(f"daemon.leader_filter_gain = {g!r}: must be in (0, 1] (1: the measurement as it is)")


@dataclass(frozen=True)
class FormationSpec:
    """The formation: vehicles, the law's settings (mpc.model chooses the law), the reference V0 flies,
    the shared frame's geodetic origin and the daemon's settings."""

    vehicles: tuple[VehicleSpec, ...]
    law: MpcSettings
    reference: Reference
    origin: GeodeticPoint = PX4_DEFAULT_HOME
    daemon: DaemonSettings = field(default_factory=DaemonSettings)

    def __post_init__(self) -> None:
        check_tree(self.vehicles)
        check_feasible(self)

    @property
    def duration_s(self) -> float:
        return self.reference.duration_s

    def vehicle(self, vehicle_id: int) -> VehicleSpec:
        for v in self.vehicles:
            if v.id == vehicle_id:
                return v
        raise KeyError(f"no vehicle {vehicle_id} in the formation (ids {[v.id for v in self.vehicles]})")

    def order(self) -> list[VehicleSpec]:
        """Vehicles with every leader before its followers (the order agents run in one process)."""
        depth = {v.id: tree_depth(self.vehicles, v.id) for v in self.vehicles}
        return sorted(self.vehicles, key=lambda v: (depth[v.id], v.id))


def tree_depth(vehicles: tuple[VehicleSpec, ...], vehicle_id: int) -> int:
    leaders = {v.id: v.leader for v in vehicles}
    depth, here = 0, vehicle_id
    while here != 0:
        here = leaders[here]
        depth += 1
    return depth


def check_tree(vehicles: tuple[VehicleSpec, ...]) -> None:
    """Every leader exists, ids are unique, and following leaders from any vehicle ends at V0."""
    if not vehicles:
        raise ValueError("vehicle: the scenario needs at least one [[vehicle]]")
    ids = [v.id for v in vehicles]
    if len(set(ids)) != len(ids):
        raise ValueError(f"vehicle.id: ids must be unique, got {ids}")
    leaders = {v.id: v.leader for v in vehicles}
    for v in vehicles:
        if v.leader != 0 and v.leader not in leaders:
            raise ValueError(f"vehicle {v.id}: leader = {v.leader}: no such vehicle (ids {ids}; 0 = the reference)")
    for v in vehicles:
        seen, here = [v.id], v.leader
        while here != 0:
            if here in seen:
                chain = " -> ".join(str(i) for i in seen + [here])
                raise ValueError(f"vehicle {v.id}: leader: the tree has a cycle {chain}")
            seen.append(here)
            here = leaders[here]


def check_feasible(s: FormationSpec) -> None:
    """The reference within the speed bound; vehicles apart at the start."""
    ref = s.reference
    for i, leg in enumerate(ref.legs):
        start = ref.start if i == 0 else ref.legs[i - 1].to_ned_m
        speed = math.dist(start, leg.to_ned_m) / (leg.arrive_s - leg.depart_s - ref.blend_s)
        if speed > s.law.v_max_m_s:
            raise ValueError(
                f"reference.leg[{i}]: speed {speed:.2f} m/s exceeds mpc.v_max_m_s = {s.law.v_max_m_s}: infeasible"
            )
    starts = [(v.id, v.start_ned_m) for v in s.vehicles]
    for a in range(len(starts)):
        for b in range(a + 1, len(starts)):
            if math.dist(starts[a][1], starts[b][1]) < MIN_SEPARATION_M:
                raise ValueError(
                    f"vehicle {starts[b][0]}: start_ned_m = {list(starts[b][1])} is within {MIN_SEPARATION_M} m "
                    f"of vehicle {starts[a][0]}: infeasible start"
                )


# -- the scenario's tables -------------------------------------------------------------------------

VEHICLE_KEYS = {f.name for f in fields(VehicleSpec)}
DAEMON_KEYS = {f.name for f in fields(DaemonSettings)}
REFERENCE_KEYS = {"start_ned_m", "waypoints", "leg", "end_s", "blend_s"}
LEG_KEYS = {"to", "depart_s", "arrive_s", "name"}


def formation_spec(
    vehicle_rows: list[dict],
    mpc: dict[str, Any],
    reference: dict[str, Any],
    daemon: dict[str, Any],
    origin: GeodeticPoint = PX4_DEFAULT_HOME,
) -> FormationSpec:
    """The formation from a scenario's tables: [[vehicle]] rows (this floor's keys only, VEHICLE_KEYS), [mpc],
    [reference] and [daemon]. A ValueError names the key and the value."""
    check_known_keys(daemon, DAEMON_KEYS, "daemon.")
    return FormationSpec(
        _vehicles(vehicle_rows), law_settings(mpc), _reference(reference), origin, DaemonSettings(**daemon)
    )


def _point3(value: Any, key: str) -> tuple[float, float, float]:
    if not isinstance(value, list) or len(value) != 3 or not all(is_number(c) for c in value):
        raise ValueError(f"{key} = {value!r}: must be [N, E, D] in m")
    return tuple(float(c) for c in value)  # type: ignore[return-value]


def _reference(table: dict) -> Reference:
    check_known_keys(table, REFERENCE_KEYS, "reference.")
    waypoints = {name: _point3(p, f"reference.waypoints.{name}") for name, p in table.get("waypoints", {}).items()}
    legs = []
    for i, leg in enumerate(table.get("leg", [])):
        check_known_keys(leg, LEG_KEYS, f"reference.leg[{i}].")
        to = leg.get("to")
        if isinstance(to, str):
            if to not in waypoints:
                raise ValueError(f"reference.leg[{i}].to = {to!r}: no such waypoint (have {', '.join(waypoints)})")
            point = waypoints[to]
        else:
            point = _point3(to, f"reference.leg[{i}].to")
        try:
            legs.append(Leg(point, float(leg["depart_s"]), float(leg["arrive_s"]), str(leg.get("name", to))))
        except KeyError as exc:
            raise ValueError(f"reference.leg[{i}].{exc.args[0]}: missing") from None
        except ValueError as exc:
            raise ValueError(f"reference.leg[{i}]: {exc}") from None
    if not legs:
        raise ValueError("reference.leg: the reference needs at least one leg")
    start = _point3(table.get("start_ned_m", [0.0, 0.0, 0.0]), "reference.start_ned_m")
    try:
        return Reference(start, legs, table.get("end_s"), float(table.get("blend_s", 0.0)))
    except ValueError as exc:
        raise ValueError(f"reference.leg: {exc}") from None


def _vehicles(rows: list[dict]) -> tuple[VehicleSpec, ...]:
    out = []
    for i, row in enumerate(rows):
        check_known_keys(row, VEHICLE_KEYS, f"vehicle[{i}].")
        row = dict(row)
        for key in ("offset_m", "start_ned_m"):
            if key in row:
                row[key] = tuple(row[key]) if isinstance(row[key], list) else row[key]
        row.setdefault("offset_m", (0.0, 0.0))
        if "start_ned_m" not in row:
            raise ValueError(f"vehicle[{i}].start_ned_m: missing (where the vehicle stands, [N, E] m)")
        if "id" not in row or "leader" not in row:
            raise ValueError(f"vehicle[{i}]: needs id and leader")
        out.append(VehicleSpec(**row))
    return tuple(out)
