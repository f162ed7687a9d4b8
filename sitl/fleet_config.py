"""A live fleet's configuration: how many vehicles, their ports and identities, how each is built, what is
recorded. Checked on construction: a FleetConfigError names the setting (the field) and the value, and a
front end names its own options in their place (SettingError.worded)."""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field, replace
from pathlib import Path

from mavfleet.autopilot.params import ParameterStore
from mavfleet.autopilot.plugins import load as load_plugin
from mavfleet.logs.geodesy import PX4_DEFAULT_HOME, GeodeticPoint, LocalTangentPlane
from mavfleet.logs.live_view import LiveViewError, LiveViewSettings
from mavfleet.logs.ports import API_MOVED_REMOTE_BASE, API_REMOTE_BASE, GCS_PORT, api_remote_port, instance_sysid
from mavfleet.logs.recorder import LogExistsError, check_new_log
from mavfleet.logs.spec_checks import Setting as S
from mavfleet.logs.spec_checks import SettingError
from mavfleet.sitl.airframe import load_airframe
from mavfleet.sitl.hil import CONTROLLER_TIMEOUT_S, SENSOR_RATE_HZ
from mavfleet.sitl.link_faults import LinkFaults
from mavfleet.sitl.physics_rate import physics_rate_problem
from mavfleet.sitl.simulator_ports import PROTOCOLS, port_rule
from mavfleet.sitl.vehicle_setup import VehicleSetup, vehicle_seed
from mavfleet.sitl.world import WorldSpec

REPORT_PERIOD_S = 10.0
API_MOVED_LOCAL_BASE = 24580  # an API link's local port when 14580+i is another vehicle's API port


class FleetConfigError(SettingError):
    """A fleet setting that cannot work; its message names FleetConfig's fields (SettingError)."""


@dataclass(frozen=True)
class FleetConfig:
    """A live fleet. Instance i has sysid i + 1 and PX4 SITL's ports (api_ports, gcs_ports).

    count: vehicles; airframe: every vehicle's, unless `setups` gives each its own; speed: times real time;
    spacing_m: the distance between vehicles standing in a row eastwards from `home` (m), unless
    `layout_ned_m` places each (N, E m from home); first_instance: the first vehicle's instance; host: the
    address every link binds and sends to. api_remote_base, api_local_base: instance i's API link sends
    from api_local_base + i to api_remote_base + i (UDP), or from api_moved_local_base + i when that
    local port is another vehicle's API port, or to api_moved_remote_base + i when that remote port is the
    GCS port (logs.ports.api_remote_port); gcs_remote_port, gcs_local_base: its GCS link sends from
    gcs_local_base + i to gcs_remote_port; tcp_base: also serve a TCP link on tcp_base + i (None: none);
    frame_per_datagram: send every UDP frame in a datagram of its own, as PX4 does. seed: the run's seed
    (vehicle_seed); workers: worker processes (0: one per core, at most one per vehicle); record: the MCAP
    file to record to (None: none), record_overwrite: whether it may replace a file, record_metadata: more
    for its metadata (a scenario's); foxglove: serve the recording's channels live to Foxglove viewers there
    (logs.live_view; None: no live view); report_period_s: how often each worker reports its pace (s); params:
    parameters every autopilot boots with; inject_faults: (sysid, simulated s) at which that vehicle's
    physics diverges (fault-isolation tests); signing_key: MAVLink 2 signing on every vehicle from boot
    (32 bytes); state_dir: where each instance keeps what persists (None: the user's state folder);
    link_faults: frames lost and delayed on every link, seeded; takeoff_m: arm and take off to this height
    (m) as soon as each vehicle can (benchmarks); plugins: (level, "module:Class") controllers of the user's
    on every vehicle (autopilot.plugins); hil: "px4", "table1" or "ardupilot": the vehicles in hil_sysids (all when
    empty) have no autopilot of ours and serve that simulator protocol on its port for instance i (hil_port:
    sitl.simulator_ports, from hil_base, None: the protocol's own, 4560 or 9002); hil_timeout_s:
    a silent external controller is lost after this (wall s); world: actors the vehicles can touch (then
    one worker flies them all); physics_rate_hz: every vehicle's JSBSim steps per second (None: its
    setup's); strict_handlers: an exception in a vehicle's MAVLink handlers stops it (MavlinkEndpoint);
    seed_ids: the id each vehicle's noise is seeded by, in instance order (a scenario's vehicle ids, so a
    scenario flies the same noise on any instances, as in lockstep; empty: each vehicle's sysid).
    """

    count: int = 1
    airframe: str = "quad_x"
    speed: float = 1.0
    spacing_m: float = 3.0
    home: GeodeticPoint = PX4_DEFAULT_HOME
    first_instance: int = 0
    host: str = "127.0.0.1"
    api_remote_base: int = API_REMOTE_BASE
    api_local_base: int = 14580
    api_moved_local_base: int = API_MOVED_LOCAL_BASE
    api_moved_remote_base: int = API_MOVED_REMOTE_BASE
    gcs_remote_port: int = GCS_PORT
    gcs_local_base: int = 18570
    tcp_base: int | None = None
    frame_per_datagram: bool = False
    seed: int = 0
    workers: int = 0
    record: str | None = None
    report_period_s: float = REPORT_PERIOD_S
    params: dict[str, float] = field(default_factory=dict)
    layout_ned_m: tuple[tuple[float, float], ...] = ()
    setups: tuple[VehicleSetup, ...] = ()
    record_metadata: dict[str, str] = field(default_factory=dict)
    inject_faults: tuple[tuple[int, float], ...] = ()
    record_overwrite: bool = False
    signing_key: bytes | None = None
    state_dir: str | None = None
    link_faults: LinkFaults | None = None
    takeoff_m: float | None = None
    plugins: tuple[tuple[str, str], ...] = ()
    hil: str | None = None
    hil_base: int | None = None
    hil_sysids: tuple[int, ...] = ()
    hil_timeout_s: float = CONTROLLER_TIMEOUT_S
    world: WorldSpec | None = None
    physics_rate_hz: int | None = None
    strict_handlers: bool = False
    seed_ids: tuple[int, ...] = ()
    foxglove: LiveViewSettings | None = None

    def __post_init__(self) -> None:
        if not 1 <= self.count <= 254:
            raise FleetConfigError(S("count"), f" must be in [1, 254], got {self.count}")
        if not 0 <= self.first_instance <= 254 - self.count:
            raise FleetConfigError(S("first_instance"), f" must leave sysids within 1..255, got {self.first_instance}")
        if not (math.isfinite(self.speed) and 0.05 <= self.speed <= 100.0):
            raise FleetConfigError(S("speed"), f" must be in [0.05, 100], got {self.speed}")
        if not (math.isfinite(self.spacing_m) and 0.5 <= self.spacing_m <= 1000.0):
            raise FleetConfigError(S("spacing_m"), f" must be in [0.5, 1000] m, got {self.spacing_m}")
        if self.layout_ned_m and len(self.layout_ned_m) != self.count:
            raise FleetConfigError(
                f"the layout places {len(self.layout_ned_m)} vehicles, ", S("count"), f" is {self.count}"
            )
        if self.seed_ids and len(self.seed_ids) != self.count:
            raise FleetConfigError(S("seed_ids"), f" gives {len(self.seed_ids)} ids for {self.count} vehicles")
        if self.setups and len(self.setups) != self.count:
            raise FleetConfigError(f"{len(self.setups)} vehicle setups for ", S("count"), f" {self.count}")
        self._check_ports()
        sysids = {self.sysid(i) for i in self.instances()}
        for sysid, t_s in self.inject_faults:
            if sysid not in sysids or not (math.isfinite(t_s) and t_s >= 0):
                raise FleetConfigError(
                    S("inject_faults"), f" {sysid}@{t_s:g}: needs a sysid of this fleet and a time >= 0 s"
                )
        load_airframe(self.airframe)  # fail early on a bad airframe name
        if self.physics_rate_hz is not None:
            self._check_physics_rate()
        for level, spec in self.plugins:  # and on a plug-in that cannot load, before anything flies
            load_plugin(level, spec, ParameterStore(self.params))
        if self.hil:
            self._check_hil()
        if self.record is not None:
            _check_writable(self.record, self.record_overwrite)
        if self.foxglove is not None:
            try:
                self.foxglove.check_free()
            except LiveViewError as exc:
                raise FleetConfigError(S("foxglove"), f" {str(exc).removeprefix('--foxglove ')}") from None

    @property
    def recorded(self) -> bool:
        """Whether a recording process runs: for the log, the live view or both."""
        return self.record is not None or self.foxglove is not None

    def _check_hil(self) -> None:
        """A simulator port serves the simulator protocol alone: what belongs to our autopilot's MAVLink is refused."""
        if self.hil not in PROTOCOLS:
            raise FleetConfigError(S("hil"), f" {self.hil!r}: expected one of {', '.join(PROTOCOLS)}")
        sysids = [self.sysid(i) for i in self.instances()]
        unknown = sorted(set(self.hil_sysids) - set(sysids))
        if unknown:
            raise FleetConfigError(
                S("hil_sysids"), f" {unknown[0]}: not a vehicle of this fleet (sysids {sysids[0]}..{sysids[-1]})"
            )
        everyone = all(self.is_hil(i) for i in self.instances())
        params = self.params or None if everyone else None  # parameters are for the autopilots a mixed fleet has
        for name, value in (("signing_key", self.signing_key), ("tcp_base", self.tcp_base), ("params", params)):
            if value is not None:
                raise FleetConfigError(S("hil"), ": ", S(name), " is not supported with an external flight controller")
        if int(self.params.get("IMU_GYRO_RATEMAX", SENSOR_RATE_HZ)) != SENSOR_RATE_HZ:
            raise FleetConfigError(S("hil"), f": the fleet's autopilots must run at IMU_GYRO_RATEMAX={SENSOR_RATE_HZ}, "
                                   "the simulator port's sensor rate")  # fmt: skip
        if self.link_faults is not None and self.link_faults.active:
            raise FleetConfigError(
                S("hil"), ": ", S("link_faults"), " are not supported with an external flight controller"
            )

    def _check_physics_rate(self) -> None:
        rate = self.physics_rate_hz
        control = int(ParameterStore(self.params)["IMU_GYRO_RATEMAX"])
        bad = physics_rate_problem(rate, control)
        if bad:
            raise FleetConfigError(S("physics_rate_hz"), f" {rate!r}: {bad}")

    def is_hil(self, instance: int) -> bool:
        """This instance serves the simulator port (hil) rather than flying our autopilot."""
        return self.hil is not None and (not self.hil_sysids or self.sysid(instance) in self.hil_sysids)

    def _check_ports(self) -> None:
        """Every port the fleet opens or sends to in 1..65535, named by its option."""
        last = self.first_instance + self.count - 1
        ranges = ["api_local_base", "api_remote_base", "gcs_local_base"]
        if any(self.api_ports(i)[0] != self.api_local_base + i for i in self.instances()):
            ranges.append("api_moved_local_base")
        if any(self.api_ports(i)[1] != self.api_remote_base + i for i in self.instances()):
            ranges.append("api_moved_remote_base")
        if self.tcp_base is not None:
            ranges.append("tcp_base")
        for name in ranges:
            base = getattr(self, name)
            if not (isinstance(base, int) and base + self.first_instance >= 1 and base + last <= 65535):
                ports = f"{base + self.first_instance}..{base + last}"
                raise FleetConfigError(S(name), f" {base}: the fleet's ports {ports} must lie in 1..65535")
        if self.hil in PROTOCOLS:
            if not (self.hil_base is None or type(self.hil_base) is int):
                raise FleetConfigError(S("hil_base"), f" {self.hil_base!r}: must be a port number")
            first, end = self.hil_port(self.first_instance), self.hil_port(last)
            if not (first >= 1 and end <= 65535):
                raise FleetConfigError(S("hil_base"), f" {self.hil_base}: the fleet's simulator ports {first}..{end} "
                                       "must lie in 1..65535")  # fmt: skip
        if not 1 <= self.gcs_remote_port <= 65535:
            raise FleetConfigError(S("gcs_remote_port"), f" {self.gcs_remote_port} must lie in 1..65535")

    def hil_port(self, instance: int) -> int:
        """The instance's simulator port (its protocol's rule: sitl.simulator_ports)."""
        return port_rule(self.hil).port(instance, self.hil_base)

    def instances(self) -> list[int]:
        return list(range(self.first_instance, self.first_instance + self.count))

    def sysid(self, instance: int) -> int:
        return instance_sysid(instance)

    def vehicle_seed(self, instance: int) -> int:
        """The seed of the instance's vehicle (sitl.vehicle_setup.vehicle_seed of its seed id, or of its sysid)."""
        k = instance - self.first_instance
        return vehicle_seed(self.seed, self.seed_ids[k] if self.seed_ids else self.sysid(instance))

    def vehicle_home(self, instance: int) -> GeodeticPoint:
        """Vehicles stand in a row eastwards, `spacing` apart (or where the layout puts them), each its home there."""
        k = instance - self.first_instance
        north, east = self.layout_ned_m[k] if self.layout_ned_m else (0.0, k * self.spacing_m)
        return LocalTangentPlane(self.home).to_geodetic(north, east, 0.0)

    def setup(self, instance: int) -> VehicleSetup:
        """How the instance's vehicle is built: its own setup, or the fleet's airframe in still air."""
        setup = self.setups[instance - self.first_instance] if self.setups else VehicleSetup(self.airframe)
        if self.plugins:
            setup = replace(setup, plugins=tuple(sorted({**dict(setup.plugins), **dict(self.plugins)}.items())))
        if self.physics_rate_hz is not None:
            setup = replace(setup, physics_rate_hz=self.physics_rate_hz)
        return setup

    def api_ports(self, instance: int) -> tuple[int, int]:
        """(local, remote) UDP ports of the instance's API link: from api_local_base + i to api_remote_base + i.

        With the default bases the local port of instance i is the API port of instance i + 40: in a fleet of
        more than 40 vehicles instance i's link would take instance i + 40's telemetry, and neither a MAVSDK
        nor the formation daemon could listen on i + 40's port. PX4 SITL avoids the overlap by sending every
        instance from 10 on to 14549 (ROMFS/px4fmu_common/init.d-posix/px4-rc.mavlink); we keep a port per
        vehicle, as the daemon's one client per link needs, and such an instance sends from
        api_moved_local_base + i instead. The remote port that would be the GCS port moves too (api_remote_port)."""
        local = self.api_local_base + instance
        if local in {self._api_remote(i) for i in self.instances()}:
            local = self.api_moved_local_base + instance
        return local, self._api_remote(instance)

    def _api_remote(self, instance: int) -> int:
        return api_remote_port(instance, self.api_remote_base, self.gcs_remote_port, self.api_moved_remote_base)

    def gcs_ports(self, instance: int) -> tuple[int, int]:
        return self.gcs_local_base + instance, self.gcs_remote_port

    def worker_count(self) -> int:
        if self.world is not None:
            return 1  # the vehicles touch one another only within one process's world
        n = self.workers or (os.cpu_count() or 1)
        return max(1, min(n, self.count))


def _check_writable(path: str, overwrite: bool = False) -> None:
    """Fail before anything starts if the log cannot be written, or would overwrite a file it should not."""
    target = Path(path)
    try:
        check_new_log(target, overwrite)
    except LogExistsError as exc:
        raise FleetConfigError(S("record"), " " + exc.advice(""), S("record_overwrite")) from None
    except ValueError as exc:
        raise FleetConfigError(S("record"), f" {exc}") from None
    if not target.parent.is_dir():
        raise FleetConfigError(S("record"), f" {path}: not a file in an existing folder")
    if not os.access(target.parent, os.W_OK) or (target.exists() and not os.access(target, os.W_OK)):
        raise FleetConfigError(S("record"), f" {path}: not writable")
