"""Formation scenarios: a TOML file parsed into frozen dataclasses that validate on construction.

    scenario = load_scenario("formation/scenarios/paper.toml", overrides=["mpc.horizon=10"])

Every error names the key and the value (`ScenarioError: paper.toml: mpc.horizon = 0: ...`),
and everything is checked before anything flies: unknown keys, the leader tree (no cycle, no
missing leader), the MPC bounds, and whether the reference and the starting positions can be
flown within them. Positions are NED metres in the scenario's shared frame, whose origin is
`frame.origin`; times are seconds of mission time (0 = take-off starts).
"""

from __future__ import annotations

import json
import math
import tomllib
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

from mavfleet.formation.laws import law_settings
from mavfleet.formation.mpc_settings import MpcSettings
from mavfleet.formation.reference import Leg, Reference
from mavfleet.logs.geodesy import GeodeticPoint
from mavfleet.logs.numbers import is_number

DEFAULT_ORIGIN = GeodeticPoint(47.397742, 8.545594, 488.0)  # PX4 SITL's default home (Zurich)
MIN_SEPARATION_M = 1.0
API_PORT = 14540


class ScenarioError(ValueError):
    """A scenario that cannot fly; the message names the file, the key and the value."""


@dataclass(frozen=True)
class VehicleSpec:
    """One vehicle of the fleet. `offset_m` is the desired d = q_leader - q_self (N, E m); leader 0 is V0."""

    id: int
    leader: int
    offset_m: tuple[float, float]
    start_ned_m: tuple[float, float]
    airframe: str = "quad_x"
    url: str = ""
    mass_scale: float = 1.0  # simulated vehicles: true mass / the airframe's (the autopilot knows the airframe's)
    wind_ned_m_s: tuple[float, float, float] | None = None  # simulated vehicles: this vehicle's wind, else sim's
    plugins: dict[str, str] | None = None  # simulated vehicles: level -> "module:Class" (mavfleet.autopilot.plugins)
    hil: str = ""  # simulated vehicles: "px4": no autopilot of ours; an external one flies it (mavfleet.sitl.hil)
    hil_port: int = 0  # with hil: the simulator's TCP port; 0: 4560 + id - 1, as PX4 SITL instance id - 1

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
        m = self.mass_scale
        if not (is_number(m) and m > 0):
            raise ValueError(f"vehicle {self.id}: mass_scale = {m!r}: must be a number > 0")
        w = self.wind_ned_m_s
        if w is not None and (len(w) != 3 or not all(is_number(c) for c in w)):
            raise ValueError(f"vehicle {self.id}: wind_ned_m_s = {w!r}: must be three finite numbers [N, E, D] m/s")
        plugins = self.plugins  # levels and classes are checked where the vehicle is built (autopilot.plugins)
        if plugins is not None and (
            not isinstance(plugins, dict) or not all(isinstance(v, str) for v in plugins.values())
        ):
            raise ValueError(f'vehicle {self.id}: plugins = {plugins!r}: must be a table of level = "module:Class"')
        self._check_hil()

    def _check_hil(self) -> None:
        if self.hil not in ("", "px4"):
            why = " (a Table 1 controller has no MAVLink API to command)" if self.hil == "table1" else ""
            raise ValueError(f'vehicle {self.id}: hil = {self.hil!r}: must be "px4" (PX4\'s simulator protocol){why}')
        port = self.hil_port
        if not isinstance(port, int) or isinstance(port, bool) or not 0 <= port <= 65535:
            raise ValueError(f"vehicle {self.id}: hil_port = {port!r}: must be a TCP port (0: 4560 + id - 1)")
        if self.hil and self.plugins:
            raise ValueError(f"vehicle {self.id}: plugins: an external flight controller (hil) has no levels of ours")

    @property
    def connection_url(self) -> str:
        """Where the daemon listens for this vehicle: PX4 SITL's API port 14540 + instance by default."""
        return self.url or f"udpin://0.0.0.0:{API_PORT + self.id - 1}"


GPS_PRESETS = ("default", "rtk", "standard")  # mavfleet.sitl.sensors.GPS_PRESETS gives their numbers
DISTURBANCE_KINDS = ("impulse", "force")


@dataclass(frozen=True)
class SimSpec:
    """How simulated vehicles fly the scenario (lockstep runs and `mavfleet sitl --scenario` alike).

    noise "default" or "none"; gps: a GPS error preset (a slow walk on top of the default white noise);
    wind_ned_m_s: the steady wind, m/s NED (a vehicle's own wind_ned_m_s replaces it);
    turbulence_m_s: Dryden turbulence, the wind speed at 6 m that sets its intensity (0: none).
    """

    seed: int = 1
    noise: str = "default"
    wind_ned_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    turbulence_m_s: float = 0.0
    gps: str = "default"
    link_loss: float = 0.0  # each link (setpoints, telemetry) and the plan exchange: probability a frame is lost
    link_latency_ms: float = 0.0  # each vehicle link, both ways
    link_jitter_ms: float = 0.0  # extra delay, uniform in [0, jitter]
    physics_rate_hz: int = 1000  # JSBSim steps per second (mavfleet.sitl's default); fewer: cheaper, coarser

    def __post_init__(self) -> None:
        for name, high in (("link_loss", 0.99), ("link_latency_ms", 10_000.0), ("link_jitter_ms", 10_000.0)):
            v = getattr(self, name)
            if not (is_number(v) and 0 <= v <= high):
                raise ValueError(f"sim.{name} = {v!r}: must be a number in [0, {high:g}]")
        if self.gps not in GPS_PRESETS:
            raise ValueError(f"sim.gps = {self.gps!r}: must be one of {', '.join(GPS_PRESETS)}")
        t = self.turbulence_m_s
        if not (is_number(t) and 0 <= t <= 30):
            raise ValueError(f"sim.turbulence_m_s = {t!r}: must be a number in [0, 30] m/s")
        if not isinstance(self.seed, int) or isinstance(self.seed, bool):
            raise ValueError(f"sim.seed = {self.seed!r}: must be an integer")
        r = self.physics_rate_hz
        if not (isinstance(r, int) and not isinstance(r, bool) and 250 <= r <= 10000 and r % 250 == 0
                and 1_000_000 % r == 0):  # fmt: skip
            raise ValueError(f"sim.physics_rate_hz = {r!r}: must be a multiple of the control rate (250 Hz) up "
                             "to 10000 Hz with a period of whole microseconds: 250, 500, 1000, 2000, ...")  # fmt: skip
        if self.noise not in ("default", "none"):
            raise ValueError(f"sim.noise = {self.noise!r}: must be 'default' or 'none'")
        if len(self.wind_ned_m_s) != 3 or not all(is_number(c) for c in self.wind_ned_m_s):
            raise ValueError(f"sim.wind_ned_m_s = {self.wind_ned_m_s!r}: must be three finite numbers")


@dataclass(frozen=True)
class DisturbanceSpec:
    """A push on one simulated vehicle: an impulse (N s) or a force (N) in local NED, from start_s for
    duration_s, both in seconds after that vehicle armed (the mission starts within a second of arming)."""

    vehicle: int
    kind: str
    start_s: float
    vector_ned: tuple[float, float, float]  # N s for an impulse, N for a force
    duration_s: float = 0.1

    def __post_init__(self) -> None:
        where = f"disturbance (vehicle {self.vehicle})"
        if self.kind not in DISTURBANCE_KINDS:
            raise ValueError(f"{where}: kind = {self.kind!r}: must be one of {', '.join(DISTURBANCE_KINDS)}")
        if not (is_number(self.start_s) and self.start_s >= 0):
            raise ValueError(f"{where}: start_s = {self.start_s!r}: must be a number >= 0 (s after arming)")
        if not (is_number(self.duration_s) and self.duration_s > 0):
            raise ValueError(f"{where}: duration_s = {self.duration_s!r}: must be a number > 0 (s)")
        v = self.vector_ned
        if len(v) != 3 or not all(is_number(c) for c in v):
            key = "impulse_ned_n_s" if self.kind == "impulse" else "force_ned_n"
            raise ValueError(f"{where}: {key} = {v!r}: must be three finite numbers [N, E, D]")

    @property
    def force_ned_n(self) -> tuple[float, float, float]:
        """The force it applies while it lasts (N)."""
        if self.kind == "impulse":
            return tuple(c / self.duration_s for c in self.vector_ned)  # type: ignore[return-value]
        return self.vector_ned


@dataclass(frozen=True)
class Scenario:
    name: str
    vehicles: tuple[VehicleSpec, ...]
    mpc: MpcSettings
    reference: Reference
    sim: SimSpec
    origin: GeodeticPoint = DEFAULT_ORIGIN
    leader_timeout_s: float = 1.0  # a leader silent this long is lost: its followers hold position
    leader_filter_gain: float = 0.2  # a follower's blend of its leader's measured state into its plan (1: raw)
    source: str = "<scenario>"
    disturbances: tuple[DisturbanceSpec, ...] = ()
    overrides: tuple[str, ...] = ()  # the --set strings applied to the file
    # simulated runs: [[actor]] tables and the [world] contact model, read by mavfleet.sitl.world (the daemon
    # flies real vehicles too and knows nothing of a simulated world; `mavfleet run` checks them on load)
    actors: tuple[dict, ...] = ()
    world: dict = field(default_factory=dict)
    toml_text: str = field(default="", repr=False, compare=False)  # the file as read, for the log's metadata

    def __post_init__(self) -> None:
        t = self.leader_timeout_s
        if not (is_number(t) and t > 0):
            raise ValueError(f"daemon.leader_timeout_s = {t!r}: must be a number of seconds > 0")
        g = self.leader_filter_gain
        if not (is_number(g) and 0 < g <= 1):
            raise ValueError(f"daemon.leader_filter_gain = {g!r}: must be in (0, 1] (1: the measurement as it is)")
        ids = {v.id for v in self.vehicles}
        hil = {v.id for v in self.vehicles if v.hil}
        for d in self.disturbances:
            if d.vehicle not in ids:
                raise ValueError(f"disturbance: vehicle = {d.vehicle!r}: no such vehicle (have {sorted(ids)})")
            if d.vehicle in hil:
                raise ValueError(f"disturbance: vehicle = {d.vehicle}: its flight controller is external (hil), and "
                                 "disturbances are timed from an arming only our autopilot reports")  # fmt: skip
        check_tree(self.vehicles)
        check_feasible(self)

    @property
    def duration_s(self) -> float:
        return self.reference.duration_s

    def vehicle(self, vehicle_id: int) -> VehicleSpec:
        for v in self.vehicles:
            if v.id == vehicle_id:
                return v
        raise KeyError(f"no vehicle {vehicle_id} in {self.source}")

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


def check_feasible(s: Scenario) -> None:
    """The reference within the speed bound; vehicles apart; the reference starting where V1 stands."""
    ref = s.reference
    for i, leg in enumerate(ref.legs):
        start = ref.start if i == 0 else ref.legs[i - 1].to_ned_m
        speed = math.dist(start, leg.to_ned_m) / (leg.arrive_s - leg.depart_s - ref.blend_s)
        if speed > s.mpc.v_max_m_s:
            raise ValueError(
                f"reference.leg[{i}]: speed {speed:.2f} m/s exceeds mpc.v_max_m_s = {s.mpc.v_max_m_s}: infeasible"
            )
    starts = [(v.id, v.start_ned_m) for v in s.vehicles]
    for a in range(len(starts)):
        for b in range(a + 1, len(starts)):
            if math.dist(starts[a][1], starts[b][1]) < MIN_SEPARATION_M:
                raise ValueError(
                    f"vehicle {starts[b][0]}: start_ned_m = {list(starts[b][1])} is within {MIN_SEPARATION_M} m "
                    f"of vehicle {starts[a][0]}: infeasible start"
                )


# -- parsing -------------------------------------------------------------------------------------

TOP_KEYS = {"name", "frame", "vehicle", "mpc", "reference", "sim", "daemon", "disturbance", "actor", "world"}
DISTURBANCE_KEYS = {"vehicle", "kind", "start_s", "duration_s", "impulse_ned_n_s", "force_ned_n"}
DAEMON_KEYS = {"leader_timeout_s", "leader_filter_gain"}
VEHICLE_KEYS = {f.name for f in fields(VehicleSpec)}
SIM_KEYS = {f.name for f in fields(SimSpec)}
REFERENCE_KEYS = {"start_ned_m", "waypoints", "leg", "end_s", "blend_s"}
LEG_KEYS = {"to", "depart_s", "arrive_s", "name"}


def _unknown(table: dict, known: set[str], where: str) -> None:
    for key in table:
        if key not in known:
            raise ValueError(f"{where}{key}: unknown key (known: {', '.join(sorted(known))})")


def _point3(value: Any, key: str) -> tuple[float, float, float]:
    if not isinstance(value, list) or len(value) != 3 or not all(is_number(c) for c in value):
        raise ValueError(f"{key} = {value!r}: must be [N, E, D] in m")
    return tuple(float(c) for c in value)  # type: ignore[return-value]


def _reference(table: dict) -> Reference:
    _unknown(table, REFERENCE_KEYS, "reference.")
    waypoints = {name: _point3(p, f"reference.waypoints.{name}") for name, p in table.get("waypoints", {}).items()}
    legs = []
    for i, leg in enumerate(table.get("leg", [])):
        _unknown(leg, LEG_KEYS, f"reference.leg[{i}].")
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
        _unknown(row, VEHICLE_KEYS, f"vehicle[{i}].")
        row = dict(row)
        for key in ("offset_m", "start_ned_m", "wind_ned_m_s"):
            if key in row:
                row[key] = tuple(row[key]) if isinstance(row[key], list) else row[key]
        row.setdefault("offset_m", (0.0, 0.0))
        if "start_ned_m" not in row:
            raise ValueError(f"vehicle[{i}].start_ned_m: missing (where the vehicle stands, [N, E] m)")
        if "id" not in row or "leader" not in row:
            raise ValueError(f"vehicle[{i}]: needs id and leader")
        out.append(VehicleSpec(**row))
    return tuple(out)


def _tables(rows: Any, key: str) -> tuple[dict, ...]:
    if not isinstance(rows, list) or not all(isinstance(r, dict) for r in rows):
        raise ValueError(f"{key}: must be {'[[actor]] tables' if key == 'actor' else 'a table'}")
    return tuple(rows)


def _disturbances(rows: list[dict]) -> tuple[DisturbanceSpec, ...]:
    out = []
    for i, row in enumerate(rows):
        where = f"disturbance[{i}]"
        _unknown(row, DISTURBANCE_KEYS, where + ".")
        for key in ("vehicle", "kind", "start_s"):
            if key not in row:
                raise ValueError(f"{where}.{key}: missing")
        kind = row["kind"]
        key = "impulse_ned_n_s" if kind == "impulse" else "force_ned_n"
        if kind in DISTURBANCE_KINDS and key not in row:
            raise ValueError(f"{where}.{key}: missing (a {kind} needs it)")
        if kind == "force" and "duration_s" not in row:
            raise ValueError(f"{where}.duration_s: missing (how long the force lasts, s)")
        vector = row.get(key, (0.0, 0.0, 0.0))
        vector = tuple(vector) if isinstance(vector, list) else vector
        try:
            spec = DisturbanceSpec(row["vehicle"], kind, row["start_s"], vector, row.get("duration_s", 0.1))
        except ValueError as exc:
            raise ValueError(f"{where}: {exc}") from None
        out.append(spec)
    return tuple(out)


def _set(data: dict, override: str) -> None:
    """Apply one `--set key.path=value` to the parsed TOML (value parsed as TOML, else a string)."""
    if "=" not in override:
        raise ValueError(f"--set {override!r}: must be KEY=VALUE, e.g. mpc.horizon=10")
    path, text = override.split("=", 1)
    try:
        value = tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        value = text
    keys = path.strip().split(".")
    node = data
    for k in keys[:-1]:
        node = node.setdefault(k, {})
        if not isinstance(node, dict):
            raise ValueError(f"--set {override!r}: {k} is not a table")
    node[keys[-1]] = value


def parse_scenario(
    data: dict, source: str = "<scenario>", overrides: list[str] | tuple[str, ...] = (), text: str = ""
) -> Scenario:
    try:
        for o in overrides:
            _set(data, o)
        _unknown(data, TOP_KEYS, "")
        if "wind_ned_m_s" in data.get("sim", {}):
            data["sim"]["wind_ned_m_s"] = tuple(data["sim"]["wind_ned_m_s"])
        _unknown(data.get("sim", {}), SIM_KEYS, "sim.")
        daemon = data.get("daemon", {})
        _unknown(daemon, DAEMON_KEYS, "daemon.")
        frame = data.get("frame", {})
        _unknown(frame, {"origin"}, "frame.")
        origin = DEFAULT_ORIGIN
        if "origin" in frame:
            o = frame["origin"]
            if not isinstance(o, list) or len(o) != 3:
                raise ValueError(f"frame.origin = {o!r}: must be [lat deg, lon deg, alt m AMSL]")
            origin = GeodeticPoint(*(float(c) for c in o))
        scenario = Scenario(
            name=str(data.get("name", Path(source).stem)),
            vehicles=_vehicles(data.get("vehicle", [])),
            mpc=law_settings(data.get("mpc", {})),
            reference=_reference(data.get("reference", {})),
            sim=SimSpec(**data.get("sim", {})),
            origin=origin,
            source=source,
            disturbances=_disturbances(data.get("disturbance", [])),
            overrides=tuple(overrides),
            actors=_tables(data.get("actor", []), "actor"),
            world=_tables([data.get("world", {})], "world")[0],
            toml_text=text,
            **daemon,
        )
    except (TypeError, ValueError) as exc:
        raise ScenarioError(f"{source}: {exc}") from None
    return scenario


def bundled_scenarios() -> dict[str, Path]:
    """The scenarios shipped with mavfleet (mavfleet.formation.scenarios), by short name: name -> file."""
    folder = Path(__file__).parent / "scenarios"
    return {p.stem: p for p in sorted(folder.glob("*.toml"))}


def scenario_summary(path: Path) -> str:
    """The first line of a scenario file's leading comment (what `mavfleet run --list` shows)."""
    for line in path.read_text().splitlines():
        if line.startswith("#"):
            return line.lstrip("# ").strip()
        if line.strip():
            break
    return ""


def load_scenario(path: str | Path, overrides: list[str] | tuple[str, ...] = ()) -> Scenario:
    """Read and validate a scenario file; `overrides` are `key.path=value` strings (the CLI's --set).

    A bare name ("paper") that is not a file names a shipped scenario (bundled_scenarios()), from
    any folder.
    """
    path = Path(path)
    bundled = bundled_scenarios().get(path.name)
    if not path.exists() and path.suffix == "" and bundled is not None:
        path = bundled
    try:
        text = path.read_text()
        data = tomllib.loads(text)
    except FileNotFoundError:
        raise ScenarioError(f"{path}: no such scenario file") from None
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{path}: not valid TOML: {exc}") from None
    return parse_scenario(data, str(path), overrides, text)


def scenario_metadata(scenario: Scenario) -> dict[str, str]:
    """The scenario as a log's metadata holds it: the file's text and the overrides, so the log stands alone."""
    return {
        "scenario": scenario.source,
        "scenario_name": scenario.name,
        "scenario_toml": scenario.toml_text,
        "scenario_overrides": json.dumps(list(scenario.overrides)),
        "seed": str(scenario.sim.seed),
    }


def scenario_from_metadata(meta: dict[str, str], where: str) -> Scenario:
    """The scenario a log was flown with (scenario_metadata), or a ScenarioError naming `where`."""
    text = meta.get("scenario_toml")
    if not text:
        raise ScenarioError(f"{where}: the log holds no scenario (recorded before logs kept it?): give --scenario")
    try:
        data = tomllib.loads(text)
        overrides = json.loads(meta.get("scenario_overrides", "[]"))
    except (tomllib.TOMLDecodeError, json.JSONDecodeError) as exc:
        raise ScenarioError(f"{where}: the scenario in the log's metadata does not parse: {exc}") from None
    return parse_scenario(data, f"{meta.get('scenario', '?')} (as recorded in {where})", overrides, text)


def with_mpc(scenario: Scenario, **changes: Any) -> Scenario:
    """The same scenario with other MPC settings (the sweep's grid)."""
    return replace(scenario, mpc=replace(scenario.mpc, **changes))


def with_overrides(scenario: Scenario, overrides: list[str] | tuple[str, ...]) -> Scenario:
    """The scenario with more --set overrides, applied to its file's text after its own."""
    if not overrides:
        return scenario
    data = tomllib.loads(scenario.toml_text)
    return parse_scenario(data, scenario.source, [*scenario.overrides, *overrides], scenario.toml_text)
