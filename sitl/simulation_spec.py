"""The simulated world a scenario flies in, as sitl builds it, checked on construction naming key and value.

    simulation = simulation_spec(vehicle_rows, sim_table, disturbance_rows, actor_rows, world_table, origin)
    setup, seed, home = simulation.setup(1), simulation.seed(1), simulation.home(1)

Per vehicle: its airframe, true mass, wind, autopilot parameters, plug-in controllers, and whether an external flight
controller flies it over the gray-box port (hil). For all: sensor noise and the GPS preset, wind and
turbulence, link loss and delay, the physics rate, disturbances, and the world of actors and its
contact model. A lockstep run (`mavfleet run`) and a live fleet (`mavfleet sitl --scenario`) build
their vehicles from the same spec, so a scenario flies the same vehicles in both.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import Any

from mavfleet.autopilot.params import ParameterError, ParameterStore
from mavfleet.logs.geodesy import PX4_DEFAULT_HOME, GeodeticPoint, LocalTangentPlane
from mavfleet.logs.spec_checks import check_known_keys, check_range, check_vector, is_number
from mavfleet.sitl.disturbance import Disturbance
from mavfleet.sitl.link_faults import LinkFaults
from mavfleet.sitl.physics_rate import DEFAULT_PHYSICS_RATE_HZ, check_physics_rate
from mavfleet.sitl.sensors import GPS_PRESETS, NoiseConfig
from mavfleet.sitl.simulator_ports import port_rule
from mavfleet.sitl.vehicle_setup import VehicleSetup, vehicle_seed
from mavfleet.sitl.wind import WindConfig
from mavfleet.sitl.world import WorldSpec, parse_world

NOISE_MODES = ("default", "none")
DISTURBANCE_KINDS = ("impulse", "force")
HIL_PROTOCOLS = ("px4", "ardupilot")  # the simulator protocols of an external controller with a MAVLink API
# the ranges of the numeric settings without one of their own elsewhere
MAX_SEED = 2**32 - 1
MAX_WIND_M_S = 60.0  # per axis: beyond a hurricane, and beyond what any multicopter flies in
MAX_MASS_SCALE = 5.0  # a vehicle five times its airframe's mass cannot leave the ground
MAX_DISTURBANCE = 1000.0  # N (force) or N s (impulse) per axis: a collision, not a gust
MAX_TIME_S = 86_400.0  # a day of simulated time


@dataclass(frozen=True)
class SimSettings:
    """The [sim] table: what every simulated vehicle shares.

    seed: the run's seed, an integer in [0, 2^32 - 1] (vehicle i's noise draws from seed * 1000 + i); noise:
    "default" sensor noise or "none"; gps: a GPS error preset of mavfleet.sitl.sensors.GPS_PRESETS (a slow walk
    on top of the white noise); wind_ned_m_s: the steady wind (m/s NED, each axis within +-60; a vehicle's own
    replaces it); turbulence_m_s:
    Dryden turbulence, the wind speed at 6 m that sets its intensity (m/s, 0: none); link_loss: the
    probability a frame is lost on each link (setpoints, telemetry, the plan exchange); link_latency_ms
    and link_jitter_ms: each vehicle link's delay both ways and its extra uniform delay (ms);
    physics_rate_hz: JSBSim steps per second (mavfleet.sitl.physics_rate).
    """

    seed: int = 1
    noise: str = "default"
    wind_ned_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    turbulence_m_s: float = 0.0
    gps: str = "default"
    link_loss: float = 0.0
    link_latency_ms: float = 0.0
    link_jitter_ms: float = 0.0
    physics_rate_hz: int = DEFAULT_PHYSICS_RATE_HZ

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
        check_range("sim.seed", self.seed, 0, MAX_SEED, "(vehicle i draws from seed * 1000 + i)", integer=True)
        check_physics_rate(self.physics_rate_hz, name="sim.physics_rate_hz")
        if self.noise not in NOISE_MODES:
            raise ValueError(f"sim.noise = {self.noise!r}: must be 'default' or 'none'")
        check_vector("sim.wind_ned_m_s", self.wind_ned_m_s, MAX_WIND_M_S, "m/s")

    @property
    def link_faults(self) -> LinkFaults:
        """Every vehicle link's loss and delay, in lockstep and live fleets alike."""
        return LinkFaults(self.link_loss, self.link_latency_ms, self.link_jitter_ms)


@dataclass(frozen=True)
class SimVehicleSpec:
    """One simulated vehicle ([[vehicle]]'s simulator keys).

    id: its sysid; start_ned_m: where it stands at boot (N, E m, shared frame); airframe: a shipped
    airframe's name or a folder; mass_scale: its true mass over the airframe's, in (0, 5] (the autopilot knows
    the airframe's); wind_ned_m_s: its own steady wind (m/s NED, each axis within +-60), else sim's; plugins:
    level -> "module:Class", controllers of the user's (mavfleet.autopilot.plugins); hil: "px4" when an external flight
    controller flies it over PX4's simulator protocol (mavfleet.sitl.hil), "ardupilot" over ArduPilot's JSON
    interface (mavfleet.sitl.ardupilot_json), "" for our autopilot; hil_port: that port (0: PX4 SITL instance
    id - 1's, TCP 4560 + id - 1, or ArduPilot SITL instance id - 1's, UDP 9002 + 10 (id - 1)); params: its autopilot's
    parameters (PX4 names, over the airframe's autopilot.toml), e.g. { MPC_XY_VEL_P_ACC = 1.25 }.
    """

    id: int
    start_ned_m: tuple[float, float]
    airframe: str = "quad_x"
    mass_scale: float = 1.0
    wind_ned_m_s: tuple[float, float, float] | None = None
    plugins: dict[str, str] | None = None
    hil: str = ""
    hil_port: int = 0
    params: dict[str, float] | None = None

    def __post_init__(self) -> None:
        if self.params is not None:
            if not isinstance(self.params, dict):
                raise ValueError(f"vehicle {self.id}: params = {self.params!r}: must be a table of NAME = value")
            try:
                ParameterStore(self.params)
            except ParameterError as exc:
                raise ValueError(f"vehicle {self.id}: params: {exc}") from None
        check_range(f"vehicle {self.id}: mass_scale", self.mass_scale, 0, MAX_MASS_SCALE, open_low=True)
        if self.wind_ned_m_s is not None:
            check_vector(f"vehicle {self.id}: wind_ned_m_s", self.wind_ned_m_s, MAX_WIND_M_S, "m/s")
        plugins = self.plugins  # levels and classes are checked where the vehicle is built (autopilot.plugins)
        if plugins is not None and (
            not isinstance(plugins, dict) or not all(isinstance(v, str) for v in plugins.values())
        ):
            raise ValueError(f'vehicle {self.id}: plugins = {plugins!r}: must be a table of level = "module:Class"')
        if self.hil not in ("", *HIL_PROTOCOLS):
            why = " (a Table 1 controller has no MAVLink API to command)" if self.hil == "table1" else ""
            raise ValueError(
                f'vehicle {self.id}: hil = {self.hil!r}: must be "px4" (PX4\'s simulator protocol) or '
                f'"ardupilot" (ArduPilot\'s JSON interface){why}'
            )
        port = self.hil_port
        if not isinstance(port, int) or isinstance(port, bool) or not 0 <= port <= 65535:
            raise ValueError(f"vehicle {self.id}: hil_port = {port!r}: must be a port number (0: the protocol's port "
                             "for instance id - 1)")  # fmt: skip
        if self.hil and self.plugins:
            raise ValueError(f"vehicle {self.id}: plugins: an external flight controller (hil) has no levels of ours")
        if self.hil and self.params:
            raise ValueError(f"vehicle {self.id}: params: an external flight controller (hil) keeps its own parameters "
                             "(set them there)")  # fmt: skip

    @property
    def simulator_port(self) -> int | None:
        """The port an external flight controller uses (its protocol's for instance id - 1), None for ours."""
        if not self.hil:
            return None
        return self.hil_port or port_rule(self.hil).port(self.id - 1)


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
        check_range(f"{where}: start_s", self.start_s, 0, MAX_TIME_S, "s after arming")
        check_range(f"{where}: duration_s", self.duration_s, 0, MAX_TIME_S, "s", open_low=True)
        check_vector(f"{where}: {self.vector_key}", self.vector_ned, MAX_DISTURBANCE,
                     "N s" if self.kind == "impulse" else "N")  # fmt: skip

    @property
    def vector_key(self) -> str:
        """The scenario key its vector is given by."""
        return "impulse_ned_n_s" if self.kind == "impulse" else "force_ned_n"

    @property
    def force_ned_n(self) -> tuple[float, float, float]:
        """The force it applies while it lasts (N)."""
        if self.kind == "impulse":
            return tuple(c / self.duration_s for c in self.vector_ned)  # type: ignore[return-value]
        return self.vector_ned

    def disturbance(self) -> Disturbance:
        return Disturbance(self.start_s, self.duration_s, self.force_ned_n)


@dataclass(frozen=True)
class SimulationSpec:
    """The simulated vehicles and their world; `origin` is the shared frame's geodetic origin."""

    vehicles: tuple[SimVehicleSpec, ...]
    sim: SimSettings = field(default_factory=SimSettings)
    disturbances: tuple[DisturbanceSpec, ...] = ()
    world: WorldSpec | None = None  # the actors and the contact model; None: no actors
    origin: GeodeticPoint = PX4_DEFAULT_HOME

    def __post_init__(self) -> None:
        ids = {v.id for v in self.vehicles}
        hil = {v.id for v in self.vehicles if v.hil}
        for d in self.disturbances:
            if d.vehicle not in ids:
                raise ValueError(f"disturbance: vehicle = {d.vehicle!r}: no such vehicle (have {sorted(ids)})")
            if d.vehicle in hil:
                raise ValueError(f"disturbance: vehicle = {d.vehicle}: its flight controller is external (hil), and "
                                 "disturbances are timed from an arming only our autopilot reports")  # fmt: skip

    def vehicle(self, vehicle_id: int) -> SimVehicleSpec:
        for v in self.vehicles:
            if v.id == vehicle_id:
                return v
        raise KeyError(f"no simulated vehicle {vehicle_id} (ids {[v.id for v in self.vehicles]})")

    def setup(self, vehicle_id: int) -> VehicleSetup:
        """How vehicle `vehicle_id` is built: airframe, noise, wind, mass, disturbances, plug-ins, physics rate."""
        v, sim = self.vehicle(vehicle_id), self.sim
        noise = NoiseConfig.with_gps(sim.gps) if sim.noise == "default" else NoiseConfig.zero()
        wind = WindConfig(v.wind_ned_m_s or sim.wind_ned_m_s, sim.turbulence_m_s)
        disturbances = tuple(d.disturbance() for d in self.disturbances if d.vehicle == v.id)
        plugins = tuple(sorted((v.plugins or {}).items()))
        params = tuple(sorted((v.params or {}).items()))
        try:
            return VehicleSetup(
                v.airframe, noise, wind, v.mass_scale, disturbances, plugins, sim.physics_rate_hz, params
            )
        except ValueError as exc:
            raise ValueError(f"vehicle {v.id}: {exc}") from None

    def seed(self, vehicle_id: int) -> int:
        """Vehicle `vehicle_id`'s noise seed, in lockstep and live alike."""
        return vehicle_seed(self.sim.seed, vehicle_id)

    def home(self, vehicle_id: int) -> GeodeticPoint:
        """Where vehicle `vehicle_id` boots: its start in the shared frame, on the ground."""
        n, e = self.vehicle(vehicle_id).start_ned_m
        return LocalTangentPlane(self.origin).to_geodetic(n, e, 0.0)


# -- the scenario's tables -------------------------------------------------------------------------

VEHICLE_KEYS = {f.name for f in fields(SimVehicleSpec)}
SIM_KEYS = {f.name for f in fields(SimSettings)}
DISTURBANCE_KEYS = {"vehicle", "kind", "start_s", "duration_s", "impulse_ned_n_s", "force_ned_n"}


def simulation_spec(
    vehicle_rows: list[dict],
    sim: dict[str, Any],
    disturbance_rows: list[dict],
    actor_rows: Any = (),
    world: Any = None,
    origin: GeodeticPoint = PX4_DEFAULT_HOME,
) -> SimulationSpec:
    """The simulation from a scenario's tables: [[vehicle]] rows (this floor's keys only, VEHICLE_KEYS), [sim],
    [[disturbance]], [[actor]] and [world]. A ValueError names the key and the value."""
    check_known_keys(sim, SIM_KEYS, "sim.")
    sim = dict(sim)
    if isinstance(sim.get("wind_ned_m_s"), list):
        sim["wind_ned_m_s"] = tuple(sim["wind_ned_m_s"])
    actors = _tables(actor_rows, "actor")
    world_table = _tables([world if world is not None else {}], "world")[0]
    world_spec = parse_world(actors, world_table, origin) if actors or world_table else None
    return SimulationSpec(
        _vehicles(vehicle_rows), SimSettings(**sim), _disturbances(disturbance_rows), world_spec, origin
    )


def _vehicles(rows: list[dict]) -> tuple[SimVehicleSpec, ...]:
    out = []
    for i, row in enumerate(rows):
        check_known_keys(row, VEHICLE_KEYS, f"vehicle[{i}].")
        row = dict(row)
        for key in ("start_ned_m", "wind_ned_m_s"):
            if isinstance(row.get(key), list):
                row[key] = tuple(row[key])
        if "id" not in row or "start_ned_m" not in row:
            raise ValueError(f"vehicle[{i}]: needs id and start_ned_m")
        out.append(SimVehicleSpec(**row))
    return tuple(out)


def _tables(rows: Any, key: str) -> tuple[dict, ...]:
    if not isinstance(rows, list | tuple) or not all(isinstance(r, dict) for r in rows):
        raise ValueError(f"{key}: must be {'[[actor]] tables' if key == 'actor' else 'a table'}")
    return tuple(rows)


def _disturbances(rows: list[dict]) -> tuple[DisturbanceSpec, ...]:
    out = []
    for i, row in enumerate(rows):
        where = f"disturbance[{i}]"
        check_known_keys(row, DISTURBANCE_KEYS, where + ".")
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
