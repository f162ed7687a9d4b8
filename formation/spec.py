"""What the formation daemon flies: the vehicles, their leader tree and who hears whom, the laws and their
settings, the reference and the daemon's own settings.

    spec = formation_spec(vehicle_rows, tables, origin)    # tables: the scenario's, by name

Built from a scenario's tables (mavfleet.tools.scenario reads the file) and checked on construction,
each error naming the key and the value: the leader tree (no cycle, no missing leader), the laws
(`[formation] law`, or a vehicle's `law`, with the law's settings table) and whether the reference and
the starting positions can be flown within their bounds.

A vehicle's slot is given relative to its leader (`leader`, `offset_m`: d = q_leader - q_self) or in
the formation's frame (`slot_m`: q_self - q_V0, N E m, the leader then being V0). It hears its leader,
the vehicles it names (`neighbours`) and those within `[formation] comm_range_m`.
Positions are NED metres in the scenario's shared frame, whose origin is `origin`; times are seconds
of mission time (0 = take-off starts). Nothing here knows of a simulator: the same spec flies real
PX4 or ArduPilot vehicles.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from typing import Any

from mavfleet.formation.law import Agent
from mavfleet.formation.laws import DEFAULT_LAW, LawChoice, law_choice, law_class
from mavfleet.formation.reference import Leg, Reference
from mavfleet.logs.geodesy import PX4_DEFAULT_HOME, GeodeticPoint
from mavfleet.logs.ports import api_remote_port, instance_sysid, vehicle_instance
from mavfleet.logs.spec_checks import check_known_keys, is_number

MIN_SEPARATION_M = 1.0


@dataclass(frozen=True)
class VehicleSpec:
    """One vehicle of the formation. `offset_m` is the desired d = q_leader - q_self (N, E m); leader 0 is V0.

    start_ned_m: where it stands before take-off (N, E m, shared frame); url: where the daemon listens for
    it (a pymavlink URL; empty: the fleet's API port of id - 1, logs.ports); neighbours: the vehicles it hears
    besides its leader (ids).
    """

    id: int
    leader: int
    offset_m: tuple[float, float]
    start_ned_m: tuple[float, float]
    url: str = ""
    neighbours: tuple[int, ...] = ()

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
        for n in self.neighbours:
            if not isinstance(n, int) or isinstance(n, bool) or n == self.id:
                raise ValueError(
                    f"vehicle {self.id}: neighbours = {list(self.neighbours)!r}: must be other vehicles' ids"
                )

    def connection_url(self, first_instance: int = 0) -> str:
        """Where the daemon listens for this vehicle: its `url`, or the API port of the fleet instance it flies as
        (id - 1, shifted by the fleet's --first-instance: logs.ports.vehicle_instance)."""
        return self.url or f"udpin://0.0.0.0:{api_remote_port(vehicle_instance(self.id, first_instance))}"

    def sysid(self, first_instance: int = 0) -> int:
        """The vehicle's MAVLink system id in a fleet started with this --first-instance: its id when 0."""
        return instance_sysid(vehicle_instance(self.id, first_instance))


@dataclass(frozen=True)
class DaemonSettings:
    """leader_timeout_s: a leader (or a neighbour) silent this long (s) is lost: a vehicle's followers hold
    position, and a neighbour is no longer heard."""

    leader_timeout_s: float = 1.0

    def __post_init__(self) -> None:
        t = self.leader_timeout_s
        if not (is_number(t) and t > 0):
            raise ValueError(f"daemon.leader_timeout_s = {t!r}: must be a number of seconds > 0")


@dataclass(frozen=True)
class FormationSpec:
    """The formation: vehicles, the law every vehicle flies (`vehicle_laws`: those that fly another), the
    reference V0 flies, the shared frame's geodetic origin, the daemon's settings and the range (m) within
    which vehicles hear each other besides their leader and their `neighbours` (0: none)."""

    vehicles: tuple[VehicleSpec, ...]
    law: LawChoice
    reference: Reference
    origin: GeodeticPoint = PX4_DEFAULT_HOME
    daemon: DaemonSettings = field(default_factory=DaemonSettings)
    vehicle_laws: dict[int, LawChoice] = field(default_factory=dict)
    comm_range_m: float = 0.0

    def __post_init__(self) -> None:
        check_tree(self.vehicles)
        ids = {v.id for v in self.vehicles}
        for v in self.vehicles:
            for n in v.neighbours:
                if n not in ids:
                    raise ValueError(f"vehicle {v.id}: neighbours: no vehicle {n} (ids {sorted(ids)})")
        if not (is_number(self.comm_range_m) and self.comm_range_m >= 0):
            raise ValueError(f"formation.comm_range_m = {self.comm_range_m!r}: must be a distance >= 0 (m)")
        check_feasible(self)

    def law_of(self, vehicle_id: int) -> LawChoice:
        return self.vehicle_laws.get(vehicle_id, self.law)

    @property
    def root(self) -> int:
        """The vehicle that starts the mission: the first that follows V0."""
        return min(v.id for v in self.vehicles if v.leader == 0)

    def slot(self, vehicle_id: int) -> tuple[float, float]:
        """A vehicle's slot in the formation's frame: q - q_V0 (N, E m), down its leader tree."""
        v = self.vehicle(vehicle_id)
        base = (0.0, 0.0) if v.leader == 0 else self.slot(v.leader)
        return (base[0] - v.offset_m[0], base[1] - v.offset_m[1])

    def agent(self, vehicle_id: int) -> Agent:
        """Who vehicle `vehicle_id` is to its law."""
        v = self.vehicle(vehicle_id)
        slots = {u.id: self.slot(u.id) for u in self.vehicles}
        return Agent(v.id, v.leader, v.offset_m, slots[v.id], slots)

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
    bounds = [(c.cls.table, c.settings.v_max_m_s) for c in (s.law, *s.vehicle_laws.values())
              if hasattr(c.settings, "v_max_m_s")]  # fmt: skip
    for i, leg in enumerate(ref.legs):
        start = ref.start if i == 0 else ref.legs[i - 1].to_ned_m
        speed = math.dist(start, leg.to_ned_m) / (leg.arrive_s - leg.depart_s - ref.blend_s)
        for table, v_max in bounds:
            if speed > v_max:
                raise ValueError(
                    f"reference.leg[{i}]: speed {speed:.2f} m/s exceeds {table}.v_max_m_s = {v_max}: infeasible"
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

VEHICLE_KEYS = {f.name for f in fields(VehicleSpec)} | {"slot_m", "law", "law_settings"}
DAEMON_KEYS = {f.name for f in fields(DaemonSettings)}
FORMATION_KEYS = {"law", "comm_range_m"}
REFERENCE_KEYS = {"start_ned_m", "waypoints", "leg", "end_s", "blend_s"}
LEG_KEYS = {"to", "depart_s", "arrive_s", "name"}
MOVED = {"daemon.leader_filter_gain": "mpc.leader_filter_gain (the ND-MPC law's observer of its leader)"}


def formation_spec(
    vehicle_rows: list[dict], tables: dict[str, Any], origin: GeodeticPoint = PX4_DEFAULT_HOME
) -> FormationSpec:
    """The formation from a scenario: [[vehicle]] rows (this floor's keys only, VEHICLE_KEYS) and its tables
    by name ([formation], [reference], [daemon] and the laws' settings tables). A ValueError names the key
    and the value."""
    daemon = dict(tables.get("daemon", {}))
    for old, new in MOVED.items():
        if old.split(".")[1] in daemon:
            raise ValueError(f"{old}: moved to {new}")
    check_known_keys(daemon, DAEMON_KEYS, "daemon.")
    formation = tables.get("formation", {})
    check_known_keys(formation, FORMATION_KEYS, "formation.")
    law = _scenario_law(formation, tables)
    vehicles, vehicle_laws = _vehicles(vehicle_rows, law, tables)
    return FormationSpec(
        vehicles, law, _reference(tables.get("reference", {})), origin, DaemonSettings(**daemon), vehicle_laws,
        formation.get("comm_range_m", 0.0),
    )  # fmt: skip


def law_tables(spec: FormationSpec) -> set[str]:
    """The scenario tables the formation's laws read their settings from."""
    return {c.cls.table for c in (spec.law, *spec.vehicle_laws.values())}


def _scenario_law(formation: dict, tables: dict[str, Any]) -> LawChoice:
    """[formation] law (or, without it, mpc.model: the ND-MPC law it names) with its settings table."""
    mpc = dict(tables.get("mpc", {}))
    model = mpc.pop("model", None)
    name = formation.get("law", model or DEFAULT_LAW)
    if not isinstance(name, str):
        raise ValueError(f"formation.law = {name!r}: must be a law's name or module:Class")
    key = "formation.law" if "law" in formation else "mpc.model"
    cls = law_class(name, key)
    if cls.table == "mpc":
        if model is not None and model != name:
            raise ValueError(f"mpc.model = {model!r}: formation.law = {name!r} names another law (drop mpc.model)")
        return law_choice(name, mpc, key=key)
    return law_choice(name, dict(tables.get(cls.table, {})), key=key)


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


def _vehicles(rows: list[dict], law: LawChoice, tables: dict[str, Any]):
    """The vehicles, and the laws of those that fly their own (`law`, `law_settings` over the law's table)."""
    out, laws = [], {}
    for i, row in enumerate(rows):
        check_known_keys(row, VEHICLE_KEYS, f"vehicle[{i}].")
        row = dict(row)
        name, own = row.pop("law", None), row.pop("law_settings", None)
        for key in ("offset_m", "start_ned_m", "slot_m", "neighbours"):
            if key in row:
                row[key] = tuple(row[key]) if isinstance(row[key], list) else row[key]
        if "slot_m" in row:
            slot = row.pop("slot_m")
            if "offset_m" in row or row.get("leader", 0) != 0:
                raise ValueError(f"vehicle[{i}].slot_m: a slot in the formation's frame has V0 as leader: "
                                 "drop leader and offset_m (or give offset_m from the leader instead)")  # fmt: skip
            if len(slot) != 2 or not all(is_number(c) for c in slot):
                raise ValueError(f"vehicle[{i}].slot_m = {list(slot)!r}: must be two finite numbers [N, E] in m")
            row["leader"], row["offset_m"] = 0, (-float(slot[0]), -float(slot[1]))
        row.setdefault("offset_m", (0.0, 0.0))
        if "start_ned_m" not in row:
            raise ValueError(f"vehicle[{i}].start_ned_m: missing (where the vehicle stands, [N, E] m)")
        if "id" not in row or "leader" not in row:
            raise ValueError(f"vehicle[{i}]: needs id and leader (or slot_m)")
        vehicle = VehicleSpec(**row)
        out.append(vehicle)
        if name is not None or own is not None:
            laws[vehicle.id] = _vehicle_law(i, name or law.name, own, law, tables)
    return tuple(out), laws


def _vehicle_law(i: int, name: str, own: Any, law: LawChoice, tables: dict[str, Any]) -> LawChoice:
    """A vehicle's own law: its settings are the law's table with the vehicle's law_settings over it."""
    if not isinstance(name, str):
        raise ValueError(f"vehicle[{i}].law = {name!r}: must be a law's name or module:Class")
    if own is not None and not isinstance(own, dict):
        raise ValueError(f"vehicle[{i}].law_settings = {own!r}: must be a table of the law's settings")
    table = dict(tables.get(law_class(name, f"vehicle[{i}].law").table, {}))
    table.pop("model", None)
    table.update(own or {})
    return law_choice(name, table, f"vehicle[{i}].law_settings", f"vehicle[{i}].law")
