"""A live SITL fleet: simulated vehicles, each behind its own MAVLink endpoint, paced by the wall clock.

Instance i has sysid i+1 and, as PX4 SITL, an API link from UDP 14580+i to 127.0.0.1:14540+i
(MAVSDK `udpin://0.0.0.0:14540+i`; from 24580+i in a fleet that also holds instance i+40, see
FleetConfig.api_ports) and a GCS link from 18570+i to 127.0.0.1:14550 (QGroundControl, MAVProxy).
Vehicles run in worker processes (one per core by default), each paced by the wall clock at `speed`
times real time on a shared start instant (FleetStart: set once every worker has built its vehicles), so
the workers do not drift apart. Every 10 s each worker reports the speed it achieved and its worst
control-loop lateness.
"""

from __future__ import annotations

import contextlib
import gc
import logging
import math
import multiprocessing as mp
import os
import queue
import signal
import sys
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

from mavfleet.autopilot.autopilot import compile_for_flight
from mavfleet.autopilot.mavlink import Link, TcpServerLink, UdpLink
from mavfleet.autopilot.mavlink.links import LinkError, ReadinessPoller
from mavfleet.autopilot.mavlink.signing import SigningStore
from mavfleet.autopilot.params import ParameterStore
from mavfleet.autopilot.plugins import load as load_plugin
from mavfleet.logs.geodesy import PX4_DEFAULT_HOME, GeodeticPoint, LocalTangentPlane
from mavfleet.logs.recorder import McapRecorder, channel_block, check_new_log, run_metadata
from mavfleet.sitl.airframe import load_airframe
from mavfleet.sitl.hil import CONTROLLER_TIMEOUT_S, HIL_PORT_BASE, PROTOCOLS, SENSOR_RATE_HZ, HilConfig, HilVehicle
from mavfleet.sitl.link_faults import ImpairedLink, LinkFaults
from mavfleet.sitl.mavlink_vehicle import MavlinkVehicle, tick_all, write_record
from mavfleet.sitl.physics_rate import DEFAULT_PHYSICS_RATE_HZ, physics_rate_problem
from mavfleet.sitl.vehicle import CommandRefused
from mavfleet.sitl.vehicle_setup import VehicleSetup, vehicle_seed
from mavfleet.sitl.world import World, WorldSpec
from mavfleet.sitl.world.scene import WorldScene

log = logging.getLogger(__name__)
REPORT_PERIOD_S = 10.0
BEHIND = 0.98  # a worker whose report window ran slower than this share of --speed cannot keep up
API_MOVED_LOCAL_BASE = 24580  # an API link's local port when 14580+i is another vehicle's API port


@dataclass(frozen=True)
class FleetConfig:
    count: int = 1
    airframe: str = "quad_x"
    speed: float = 1.0
    spacing_m: float = 3.0
    home: GeodeticPoint = PX4_DEFAULT_HOME
    first_instance: int = 0
    host: str = "127.0.0.1"
    api_remote_base: int = 14540
    api_local_base: int = 14580
    api_moved_local_base: int = API_MOVED_LOCAL_BASE
    gcs_remote_port: int = 14550
    gcs_local_base: int = 18570
    tcp_base: int | None = None  # also serve tcpin on tcp_base + i
    frame_per_datagram: bool = False  # --frame-per-datagram: every UDP frame a datagram alone, as PX4 sends them
    seed: int = 0
    workers: int = 0  # 0: one per core, at most one per vehicle
    record: str | None = None
    report_period_s: float = REPORT_PERIOD_S
    params: dict[str, float] = field(default_factory=dict)
    layout_ned_m: tuple[tuple[float, float], ...] = ()  # where each vehicle stands (N, E m from home); else a row
    setups: tuple[VehicleSetup, ...] = ()  # one per vehicle (airframe, noise, wind, mass, disturbances); else default
    record_metadata: dict[str, str] = field(default_factory=dict)  # more for the log's metadata (the scenario)
    inject_faults: tuple[tuple[int, float], ...] = ()  # (sysid, sim s): that vehicle's physics diverges then
    record_overwrite: bool = False  # --force: an existing log may be overwritten
    signing_key: bytes | None = None  # --signing-key: MAVLink 2 signing on every vehicle from boot
    state_dir: str | None = None  # where each instance keeps what persists (the signing key); None: the default
    link_faults: LinkFaults | None = None  # --link-loss/-latency-ms/-jitter-ms: frames lost and delayed, seeded
    takeoff_m: float | None = None  # arm and take off to this height as soon as each vehicle can (benchmarks)
    plugins: tuple[tuple[str, str], ...] = ()  # --plugin LEVEL=module:Class on every vehicle (autopilot.plugins)
    hil: str | None = None  # --hil px4|table1: no autopilot; instance i serves that protocol on TCP hil_base + i
    hil_base: int = HIL_PORT_BASE
    hil_sysids: tuple[
        int, ...
    ] = ()  # --hil-sysid: which vehicles serve --hil (the others fly our autopilot); all if empty
    hil_timeout_s: float = CONTROLLER_TIMEOUT_S  # --hil-timeout: a silent controller is lost after this
    world: WorldSpec | None = None  # actors the vehicles can touch (a scenario's); then one worker flies all
    physics_rate_hz: int | None = None  # --physics-rate: every vehicle's JSBSim steps per second; None: its setup's
    strict_handlers: bool = False  # an exception in a vehicle's MAVLink handlers stops it (MavlinkEndpoint)

    def __post_init__(self) -> None:
        if not 1 <= self.count <= 254:
            raise ValueError(f"--count must be in [1, 254], got {self.count}")
        if not 0 <= self.first_instance <= 254 - self.count:
            raise ValueError(f"--first-instance must leave sysids within 1..255, got {self.first_instance}")
        if not (math.isfinite(self.speed) and 0.05 <= self.speed <= 100.0):
            raise ValueError(f"--speed must be in [0.05, 100], got {self.speed}")
        if not (math.isfinite(self.spacing_m) and 0.5 <= self.spacing_m <= 1000.0):
            raise ValueError(f"--spacing must be in [0.5, 1000] m, got {self.spacing_m}")
        if self.layout_ned_m and len(self.layout_ned_m) != self.count:
            raise ValueError(f"the layout places {len(self.layout_ned_m)} vehicles, --count is {self.count}")
        if self.setups and len(self.setups) != self.count:
            raise ValueError(f"{len(self.setups)} vehicle setups for --count {self.count}")
        self._check_ports()
        sysids = {self.sysid(i) for i in self.instances()}
        for sysid, t_s in self.inject_faults:
            if sysid not in sysids or not (math.isfinite(t_s) and t_s >= 0):
                raise ValueError(f"--inject-fault {sysid}@{t_s:g}: needs a sysid of this fleet and a time >= 0 s")
        load_airframe(self.airframe)  # fail early on a bad airframe name
        if self.physics_rate_hz is not None:
            self._check_physics_rate()
        for level, spec in self.plugins:  # and on a plug-in that cannot load, before anything flies
            load_plugin(level, spec, ParameterStore(self.params))
        if self.hil:
            self._check_hil()
        if self.record is not None:
            _check_writable(self.record, self.record_overwrite)

    def _check_hil(self) -> None:
        """--hil serves the simulator protocol alone: what belongs to our autopilot's MAVLink is refused."""
        if self.hil not in PROTOCOLS:
            raise ValueError(f"--hil {self.hil!r}: expected one of {', '.join(PROTOCOLS)}")
        sysids = [self.sysid(i) for i in self.instances()]
        unknown = sorted(set(self.hil_sysids) - set(sysids))
        if unknown:
            raise ValueError(
                f"--hil-sysid {unknown[0]}: not a vehicle of this fleet (sysids {sysids[0]}..{sysids[-1]})"
            )
        everyone = all(self.is_hil(i) for i in self.instances())
        params = self.params or None if everyone else None  # parameters are for the autopilots a mixed fleet has
        for option, value in (("--signing-key", self.signing_key), ("--tcp", self.tcp_base),
                              ("--param", params)):  # fmt: skip
            if value is not None:
                raise ValueError(f"--hil: {option} is not supported with an external flight controller")
        if int(self.params.get("IMU_GYRO_RATEMAX", SENSOR_RATE_HZ)) != SENSOR_RATE_HZ:
            raise ValueError(f"--hil: the fleet's autopilots must run at IMU_GYRO_RATEMAX={SENSOR_RATE_HZ}, the "
                             "simulator port's sensor rate")  # fmt: skip
        if self.link_faults is not None and self.link_faults.active:
            raise ValueError(
                "--hil: --link-loss/--link-latency-ms are not supported with an external flight controller"
            )

    def _check_physics_rate(self) -> None:
        rate = self.physics_rate_hz
        control = int(ParameterStore(self.params)["IMU_GYRO_RATEMAX"])
        bad = physics_rate_problem(rate, control)
        if bad:
            raise ValueError(f"--physics-rate {rate!r}: {bad}")

    def is_hil(self, instance: int) -> bool:
        """This instance serves the simulator port (--hil) rather than flying our autopilot."""
        return self.hil is not None and (not self.hil_sysids or self.sysid(instance) in self.hil_sysids)

    def _check_ports(self) -> None:
        """Every port the fleet opens or sends to in 1..65535, named by its option."""
        last = self.first_instance + self.count - 1
        ranges = [("API local port base", self.api_local_base), ("API remote port base", self.api_remote_base),
                  ("GCS local port base", self.gcs_local_base)]  # fmt: skip
        if any(self.api_ports(i)[0] != self.api_local_base + i for i in self.instances()):
            ranges.append(("moved API local port base", self.api_moved_local_base))
        if self.tcp_base is not None:
            ranges.append(("--tcp", self.tcp_base))
        if self.hil:
            ranges.append(("simulator port base", self.hil_base))
        for option, base in ranges:
            if not (isinstance(base, int) and base + self.first_instance >= 1 and base + last <= 65535):
                raise ValueError(f"{option} {base}: the fleet's ports {base + self.first_instance}..{base + last} "
                                 "must lie in 1..65535")  # fmt: skip
        if not 1 <= self.gcs_remote_port <= 65535:
            raise ValueError(f"GCS port {self.gcs_remote_port} must lie in 1..65535")

    def instances(self) -> list[int]:
        return list(range(self.first_instance, self.first_instance + self.count))

    def sysid(self, instance: int) -> int:
        return instance + 1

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

        With the default bases the local port of instance i is the API port of instance i + 40, so in a fleet
        of more than 40 vehicles instance i's link took instance i + 40's telemetry (parsing it cost the
        receiving vehicles of a 64-vehicle worker 7 us a tick), and neither a MAVSDK nor the formation daemon
        could listen on i + 40's port. PX4 SITL avoids the overlap by sending every instance from 10 on to 14549
        (ROMFS/px4fmu_common/init.d-posix/px4-rc.mavlink); we keep a port per vehicle, as the daemon's one client
        per link needs, and such an instance sends from api_moved_local_base + i instead."""
        local = self.api_local_base + instance
        if self.first_instance <= local - self.api_remote_base < self.first_instance + self.count:
            local = self.api_moved_local_base + instance
        return local, self.api_remote_base + instance

    def gcs_ports(self, instance: int) -> tuple[int, int]:
        return self.gcs_local_base + instance, self.gcs_remote_port

    def worker_count(self) -> int:
        if self.world is not None:
            return 1  # the vehicles touch one another only within one process's world
        n = self.workers or (os.cpu_count() or 1)
        return max(1, min(n, self.count))


def _check_writable(path: str, overwrite: bool = False) -> None:
    """Fail before anything starts if the log cannot be written, or would overwrite a file without --force."""
    target = Path(path)
    check_new_log(target, overwrite)
    if not target.parent.is_dir():
        raise ValueError(f"--record {path}: not a file in an existing folder")
    if not os.access(target.parent, os.W_OK) or (target.exists() and not os.access(target, os.W_OK)):
        raise ValueError(f"--record {path}: not writable")


def open_links(cfg: FleetConfig, instance: int) -> list[Link]:
    """The instance's links; a port in use raises LinkError naming it (and closes the others)."""
    links: list[Link] = []
    try:
        api_local, api_remote = cfg.api_ports(instance)
        coalesce = not cfg.frame_per_datagram
        links.append(UdpLink((cfg.host, api_local), (cfg.host, api_remote), name="api", coalesce=coalesce))
        gcs_local, gcs_remote = cfg.gcs_ports(instance)
        links.append(
            UdpLink((cfg.host, gcs_local), (cfg.host, gcs_remote), name="gcs", follow_sender=True, coalesce=coalesce)
        )
        if cfg.tcp_base is not None:
            links.append(TcpServerLink((cfg.host, cfg.tcp_base + instance), name="tcp"))
    except LinkError:
        for link in links:
            link.close()
        raise
    return links


def state_dir(cfg: FleetConfig, instance: int) -> Path:
    """An instance's own folder for what persists across restarts, as PX4 SITL's rootfs/<instance>."""
    base = (
        Path(cfg.state_dir) if cfg.state_dir else Path(os.environ.get("XDG_STATE_HOME", Path.home() / ".local/state"))
    )
    return (base if cfg.state_dir else base / "mavfleet") / f"instance{instance}"


def _notify(reports: mp.Queue, worker: int, sysid: int):
    def note(severity: int, text: str) -> None:
        reports.put(WorkerReport(worker, [sysid], 0, 0, 0, 0, 0, 0, 0, 0, notes=[f"vehicle {sysid}: {text}"]))

    return note


def build_hil_vehicle(cfg: FleetConfig, instance: int, on_event=None, record=None) -> HilVehicle:
    """A vehicle for an external flight controller (sitl.hil): physics and sensors on TCP hil_base + i."""
    sim = cfg.setup(instance).physics(cfg.vehicle_home(instance), vehicle_seed(cfg.seed, cfg.sysid(instance)))
    link = TcpServerLink((cfg.host, cfg.hil_base + instance), name="hil")
    return HilVehicle(sim, cfg.sysid(instance), link, HilConfig(cfg.hil_timeout_s), on_event=on_event,
                      protocol=cfg.hil, record=record)  # fmt: skip


def build_vehicle(cfg: FleetConfig, instance: int, record=None) -> MavlinkVehicle:
    seed = vehicle_seed(cfg.seed, cfg.sysid(instance))
    # each vehicle's 50 Hz loop on its own tick: a worker's ticks then cost the same, not 5x every fifth
    sim = cfg.setup(instance).build(cfg.vehicle_home(instance), seed, cfg.params or None, outer_loop_phase=instance)
    store = SigningStore(state_dir(cfg, instance) / "mavlink-signing-key.bin")
    links = open_links(cfg, instance)
    if cfg.link_faults is not None and cfg.link_faults.active:
        links = [ImpairedLink(link, cfg.link_faults, seed + 7919 * (k + 1), _sim_clock(sim))
                 for k, link in enumerate(links)]  # fmt: skip
    return MavlinkVehicle(sim, cfg.sysid(instance), links, record=record, signing_store=store,
                          signing_key=cfg.signing_key, strict_handlers=cfg.strict_handlers)  # fmt: skip


def _sim_clock(sim):
    return lambda: sim.sim.time_us


START_MARGIN_S = 0.05  # from the last worker's ready to the first tick: time for every worker to wake


class FleetStart:
    """The fleet's first tick, in time.monotonic() seconds (one clock for every process on the host): set once,
    by the parent, when every worker has built its vehicles and opened their ports. The workers then start
    together and as soon as the slowest of them can, not after a fixed delay a slow host may overrun."""

    def __init__(self, ctx) -> None:
        self._at = ctx.Value("d", 0.0, lock=False)
        self._set = ctx.Event()

    def is_set(self) -> bool:
        return self._set.is_set()

    def set(self, at_s: float) -> None:
        self._at.value = at_s
        self._set.set()

    def wait(self, stop: mp.synchronize.Event, parent_pid: int) -> float | None:
        """The start instant once it is set; None if `stop` is set first or the parent died."""
        while not self._set.wait(0.1):
            if stop.is_set() or os.getppid() != parent_pid:
                return None
        return self._at.value


@dataclass
class WorkerReport:
    worker: int
    sysids: list[int]
    sim_s: float
    wall_s: float
    speed: float
    worst_lateness_ms: float
    p99_lateness_ms: float
    control_period_ms: float
    dropped: int
    refused: int
    error: str | None = None  # the worker could not start its vehicles: the fleet stops
    ready: bool = False  # the worker's vehicles are built and their ports open
    faults: list[str] = field(default_factory=list)  # vehicles stopped on an internal error: the others fly on
    flying: int = 0  # vehicles armed and off the ground at the report
    notes: list[str] = field(default_factory=list)  # what the vehicles said (a simulator's controller lost)


def run_worker(
    worker: int,
    cfg: FleetConfig,
    instances: list[int],
    start: FleetStart,
    stop: mp.synchronize.Event,
    reports: mp.Queue,
    duration_s: float | None = None,
    records: mp.Queue | None = None,
    recorder_died: mp.synchronize.Event | None = None,
) -> None:
    """Build this worker's vehicles, say they are ready and step them in real time from `start` until `stop`
    (or duration_s); with `records`, hand their log's chunks to the recording process there until
    `recorder_died`."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent owns Ctrl-C and shuts us down
    parent = os.getppid()
    vehicles: list[MavlinkVehicle] = []
    recording = None if records is None else WorkerRecording(worker, cfg, records, recorder_died)
    record = None if recording is None else recording.batch.append
    try:
        for i in instances:
            if cfg.is_hil(i):
                vehicles.append(build_hil_vehicle(cfg, i, _notify(reports, worker, cfg.sysid(i)), record))
            else:
                vehicles.append(build_vehicle(cfg, i, record))
    except (LinkError, ValueError, RuntimeError) as exc:
        for v in vehicles:
            v.close()
        reports.put(WorkerReport(worker, [], 0, 0, 0, 0, 0, 0, 0, 0, error=str(exc)))
        if records is not None:
            records.put(None)  # a recorder, if one ever starts, must not wait for this worker
        return
    if any(isinstance(v, MavlinkVehicle) for v in vehicles):
        compile_for_flight()  # now, not a second into the flight with the clock running (a 0.2 s stall)
    reports.put(WorkerReport(worker, [v.sysid for v in vehicles], 0, 0, 0, 0, 0, 0, 0, 0, ready=True))
    world = World.for_fleet(cfg.world, vehicles, record) if cfg.world else None
    scene = WorldScene(world) if world is not None and record is not None else None
    poller = ReadinessPoller([link for v in vehicles for link in v.udp_links()])
    rate = vehicles[0].control_rate_hz
    tick_wall = 1.0 / rate / cfg.speed
    faults = {sysid: round(t_s * rate) for sysid, t_s in cfg.inject_faults}
    failed: list[MavlinkVehicle] = []
    gc.collect()
    gc.freeze()  # the vehicles live as long as the worker: keep them out of the collector's full passes
    latenesses: list[float] = []
    k = 0
    try:
        start_wall = start.wait(stop, parent)
        if start_wall is None:
            return
        last_report_wall, last_report_k = start_wall, 0
        while time.monotonic() < start_wall:
            time.sleep(0.001)
        while not stop.is_set():
            poller.poll()
            if world is not None:
                world.step(vehicles[0].physics.time_us)
                if scene is not None:
                    scene.record(record)
            if cfg.takeoff_m is not None and k % rate == 0:
                for v in vehicles:
                    _take_off_when_ready(v, cfg.takeoff_m)
            for v in vehicles:
                if faults.get(v.sysid) == k:
                    v.physics.inject_divergence()
            for v, exc in tick_all(vehicles).items():  # one vehicle's fault stops it alone; the others fly on
                line = v.fail(exc)
                failed.append(v)
                reports.put(WorkerReport(worker, [v.sysid], 0, 0, 0, 0, 0, 0, 0, 0, faults=[line]))
            if failed:
                vehicles = [v for v in vehicles if v not in failed]
                for v in failed:
                    v.close()
                failed.clear()
                if not vehicles:
                    break
            k += 1
            if recording is not None:
                recording.write()
            target = start_wall + k * tick_wall
            now = time.monotonic()
            latenesses.append(max(0.0, now - target))
            if now < target:
                time.sleep(target - now)
            elif now - target > 1.0:  # hopelessly behind (suspended?): restart the schedule
                start_wall = now - k * tick_wall
            if now - last_report_wall >= cfg.report_period_s:
                reports.put(
                    _report(worker, vehicles, k, last_report_k, rate, now - last_report_wall, latenesses, tick_wall)
                )
                last_report_wall, last_report_k = now, k
                latenesses = []
            if k % rate == 0 and os.getppid() != parent:
                break  # the fleet's parent died (killed): do not run on as an orphan
            if duration_s is not None and k >= duration_s * rate:
                break
    finally:
        poller.close()
        for v in vehicles + failed:
            v.close()
        if recording is not None:
            recording.close()


class WorkerRecording:
    """A fleet worker's part of the log: it builds and compresses its own chunks, and the recording process
    only appends them to the file (run_recorder).

    The vehicles' records gather in `batch` during a tick and are written after it, all of them together,
    not as each vehicle makes them: the recorder's code then runs warm, which made recording cost 30 %
    less per vehicle-tick. Every tick, not every 25 as before: 25 ticks of a 64-vehicle worker's records
    were one 10 ms write, two and a half control periods late, and writing each tick's costs no more
    (83.2 against 83.0 us a recorded vehicle-tick, 32 vehicles in one process, medians of five).
    If the recording process dies (`died`, set by the fleet's parent), they are discarded from then on
    and the worker exits without waiting on chunks nobody will read.
    """

    def __init__(self, worker: int, cfg: FleetConfig, records: mp.Queue, died: mp.synchronize.Event | None) -> None:
        self.batch: list = []
        self._records = records
        self._died = died
        self._lost = False
        ids = channel_block(worker + 1, cfg.worker_count())
        self._recorder = McapRecorder(None, frame_origin=cfg.home, send=records.put, channel_ids=ids)

    def write(self) -> None:
        """The records of the last ticks into the worker's chunk (handed on when full or a second old)."""
        if not self._lost and self._died is not None and self._died.is_set():
            self._lost = True
            # a process killed while reading a queue may hold its lock for good: what the queue holds is lost
            self._records.cancel_join_thread()
        if self._lost:
            self.batch.clear()
            return
        for record in self.batch:
            write_record(self._recorder, record)
        self.batch.clear()

    def close(self) -> None:
        """The last records and chunk, and the end of this worker's part."""
        self.write()
        if not self._lost:
            self._recorder.close()
            self._records.put(None)


def _take_off_when_ready(v: MavlinkVehicle | HilVehicle, height_m: float) -> None:
    """Arm and take off once the vehicle allows it (its estimator converged); a flying one is left alone."""
    if not isinstance(v, MavlinkVehicle):
        return  # a simulator port's controller decides
    sim = v.vehicle
    if sim.armed:
        return
    try:
        sim.arm()
        sim.takeoff(height_m)
    except CommandRefused:
        pass  # not ready yet: asked again in a second


def behind_schedule(r: WorkerReport, speed: float) -> str:
    """What the fleet says, once, when a worker ran slower than `speed` over a report window (a worker that only
    catches up after a stall runs faster): its core cannot step that many vehicles at that speed."""
    return (f"mavfleet sitl: worker {r.worker} runs behind its schedule ({r.speed:.2f}x real time, {speed:g}x asked; "
            f"p99 lateness {r.p99_lateness_ms:.0f} ms): its vehicles fly slower than --speed asks; fewer vehicles a "
            "core, a lower --speed or a lower --physics-rate (500) lets it keep up")  # fmt: skip


def _report(worker, vehicles, k, k0, rate, wall, latenesses, tick_wall) -> WorkerReport:
    sim = (k - k0) / rate
    ordered = sorted(latenesses) or [0.0]
    p99 = ordered[min(len(ordered) - 1, int(0.99 * len(ordered)))]
    return WorkerReport(
        worker,
        [v.sysid for v in vehicles],
        sim,
        wall,
        sim / wall if wall > 0 else 0.0,
        ordered[-1] * 1e3,
        p99 * 1e3,
        tick_wall * 1e3,
        sum(v.dropped for v in vehicles),
        sum(v.refused for v in vehicles),
        flying=sum(1 for v in vehicles if v.flying),
    )


RECORDER_WRITE_FAILED = 1
INTERRUPTED = 130  # Ctrl-C, as a shell reports a SIGINT; SIGTERM is a requested stop: 0


def run_recorder(
    path: str,
    records: mp.Queue,
    writers: int,
    metadata: dict[str, str],
    origin: GeodeticPoint | None = None,
    overwrite: bool = False,
) -> None:
    """Append every worker's chunks (logs.recorder.WorkerChunk) to one MCAP file until each worker said it is done.

    `origin` is the shared frame's: the fleet's home, where the vehicles' layout is measured from.
    A write error (a full disk) stops the recording with one line on stderr and exit status 1, but
    the queue is still drained to the end, so the workers never block on it and the fleet flies on.
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    parent = os.getppid()
    failed = False
    done = 0
    last_us = 0

    def stop_recording(exc: OSError) -> None:
        print(f"mavfleet sitl: error: recording stopped at log time {last_us / 1e6:.1f} s: cannot write {path}: "
              f"{exc.strerror or exc}; the fleet flies on unrecorded", file=sys.stderr, flush=True)  # fmt: skip

    recorder: McapRecorder | None = None
    try:
        recorder = McapRecorder(path, metadata, origin, overwrite=overwrite, channel_ids=channel_block(0, writers))
    except OSError as exc:
        stop_recording(exc)
        failed = True
    while done < writers:
        try:
            item = records.get(timeout=0.5)
        except queue.Empty:
            if os.getppid() != parent:
                break
            continue
        if item is None:
            done += 1
            continue
        if recorder is None:
            continue  # recording stopped: drain only
        try:
            recorder.add_chunk(item)
            last_us = max(last_us, item.end_us)
        except OSError as exc:
            stop_recording(exc)
            recorder.abandon()
            recorder, failed = None, True
    if recorder is not None:
        try:
            recorder.close()
        except OSError as exc:
            print(f"mavfleet sitl: error: cannot finish {path}: {exc.strerror or exc}", file=sys.stderr, flush=True)
            failed = True
    if failed:
        sys.exit(RECORDER_WRITE_FAILED)


def print_table(cfg: FleetConfig, out=sys.stdout) -> None:
    airframes = sorted({cfg.setup(i).airframe for i in cfg.instances()})
    rates = sorted({cfg.setup(i).physics_rate_hz for i in cfg.instances()})
    physics = "" if rates == [DEFAULT_PHYSICS_RATE_HZ] else f", physics at {'/'.join(map(str, rates))} Hz"
    print(f"mavfleet sitl: {cfg.count} x {'/'.join(airframes)} at {cfg.speed:g}x real time{physics}", file=out)
    print(f"{'inst':>4} {'sysid':>5} {'API (MAVSDK)':>22} {'GCS (QGC/MAVProxy)':>22}  home lat, lon, alt", file=out)
    for i in cfg.instances():
        if cfg.is_hil(i):
            h = cfg.vehicle_home(i)
            port = f"simulator ({cfg.hil}) on tcp {cfg.host}:{cfg.hil_base + i}"
            print(f"{i:>4} {cfg.sysid(i):>5} {port:>45}  {h.lat_deg:.7f}, {h.lon_deg:.7f}, {h.alt_m:.1f}", file=out)
            continue
        a_local, a_remote = cfg.api_ports(i)
        g_local, g_remote = cfg.gcs_ports(i)
        h = cfg.vehicle_home(i)
        api = f"{a_local} -> {a_remote}"
        gcs = f"{g_local} -> {g_remote}"
        tcp = f"  tcpin {cfg.tcp_base + i}" if cfg.tcp_base is not None else ""
        if len(airframes) > 1:
            tcp += f"  {cfg.setup(i).airframe}"
        print(
            f"{i:>4} {cfg.sysid(i):>5} {api:>22} {gcs:>22}  {h.lat_deg:.7f}, {h.lon_deg:.7f}, {h.alt_m:.1f}{tcp}",
            file=out,
        )
    hil = [i for i in cfg.instances() if cfg.is_hil(i)]
    if hil:
        print(f"connect each flight controller to its simulator port (PX4 SITL: PX4_SIM_MODEL=none_iris ... "
              f"px4 -i {hil[0]} for tcp {cfg.hil_base + hil[0]})", file=out)  # fmt: skip
    if len(hil) < cfg.count:
        print(f"connect MAVSDK to udpin://0.0.0.0:{cfg.api_remote_base + cfg.first_instance}, "
              f"QGroundControl/MAVProxy to udp 14550", file=out)  # fmt: skip
    if cfg.world is not None:
        print(f"world: {len(cfg.world.actors)} actors; one worker flies every vehicle, so that they can touch",
              file=out)  # fmt: skip
    print("Ctrl-C stops", file=out, flush=True)


def run_fleet(cfg: FleetConfig, duration_s: float | None = None, out=sys.stdout) -> int:
    """Run until SIGINT/SIGTERM (or duration_s of simulation time); 0 on a clean stop."""
    ctx = mp.get_context("spawn")
    stop = ctx.Event()
    reports: mp.Queue = ctx.Queue()
    instances = cfg.instances()
    n = cfg.worker_count()
    groups = [instances[w::n] for w in range(n)]
    start = FleetStart(ctx)
    records = ctx.Queue() if cfg.record else None
    recorder_died = ctx.Event() if cfg.record else None
    procs = [
        ctx.Process(
            target=run_worker,
            args=(w, cfg, g, start, stop, reports, duration_s, records, recorder_died),
            name=f"fleet-worker-{w}",
        )
        for w, g in enumerate(groups)
    ]
    recorder = None
    if cfg.record:
        meta = run_metadata("mavfleet sitl", {**cfg.record_metadata, "count": cfg.count, "airframe": cfg.airframe,
                            "speed": cfg.speed, "seed": cfg.seed, "first_instance": cfg.first_instance,
                            "physics_rate_hz": cfg.physics_rate_hz})  # fmt: skip
        recorder = ctx.Process(
            target=run_recorder,
            args=(cfg.record, records, n, meta, cfg.home, cfg.record_overwrite),
            name="fleet-recorder",
        )
    print_table(cfg, out)
    stopping = {"signal": None}

    def on_signal(signum, frame):
        stopping["signal"] = signum
        stop.set()

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    status = 0
    # worker: its vehicle count; the recorder opens its file only once every worker has its ports (a port in use
    # touches no file)
    ready: dict[int, int] = {}
    running_at: float | None = None  # when the fleet's first tick is due, until it has been said
    dead: set[str] = set()  # the workers that died
    vehicle_failed = log_failed = False
    behind_said = False  # a worker ran slower than --speed: said once
    try:
        for p in procs:
            p.start()
        while any(p.is_alive() for p in procs):
            status = _report_dead_workers(cfg, procs, groups, dead) or status
            if _recorder_died(cfg, recorder, recorder_died, procs):
                status, log_failed = status or 1, True
            # a worker that ended with 0 before its ready said why (an error): the fleet does not start
            if not start.is_set() and status != 2 and all(w in ready or p.exitcode not in (None, 0)
                                                          for w, p in enumerate(procs)):  # fmt: skip
                running_at = time.monotonic() + START_MARGIN_S
                start.set(running_at)
            if running_at is not None and time.monotonic() >= running_at:
                if status != 2 and ready:
                    print(f"mavfleet sitl: {sum(ready.values())} vehicles running", file=out, flush=True)
                running_at = None  # said, or not to be said: the loop goes back to its 0.2 s wait
            try:
                wait_s = 0.2 if running_at is None else min(0.2, max(0.001, running_at - time.monotonic()))
                r: WorkerReport = reports.get(timeout=wait_s)
            except queue.Empty:
                continue
            if r.ready:
                ready[r.worker] = len(r.sysids)
                if len(ready) == len(procs) and recorder is not None and status != 2:
                    recorder.start()
                continue
            if r.error:
                print(f"mavfleet sitl: error: {r.error}", file=sys.stderr, flush=True)
                status = 2
                stop.set()
                continue
            if r.notes:
                for line in r.notes:
                    print(f"mavfleet sitl: {line}", file=out, flush=True)
                continue
            if r.faults:
                for line in r.faults:
                    print(f"mavfleet sitl: error: {line}; the other vehicles fly on", file=sys.stderr, flush=True)
                status, vehicle_failed = status or 1, True
                continue
            print(
                f"[worker {r.worker}] sysid {','.join(map(str, r.sysids))}: {r.speed:.2f}x real time "
                f"(target {cfg.speed:g}x), control-loop lateness worst {r.worst_lateness_ms:.2f} ms, "
                f"p99 {r.p99_lateness_ms:.2f} ms (period {r.control_period_ms:.2f} ms); "
                f"dropped frames {r.dropped}, refused {r.refused}",
                file=out,
                flush=True,
            )
            if not behind_said and r.speed < BEHIND * cfg.speed:
                behind_said = True
                print(behind_schedule(r, cfg.speed), file=out, flush=True)
        status = _report_dead_workers(cfg, procs, groups, dead) or status
    finally:
        if _recorder_died(cfg, recorder, recorder_died, procs):
            status, log_failed = status or 1, True
        stop.set()
        if records is not None and (recorder is None or recorder.pid is None):
            _drain_until_exit(records, procs)  # no recorder started: the workers' chunks must not block their exit
        for p in procs:
            p.join(timeout=10)
            if p.is_alive():
                p.terminate()
        if recorder is not None and recorder.pid is not None:
            recorder.join(timeout=30)
            if recorder.is_alive():
                recorder.terminate()
                recorder.join()
            if recorder.exitcode == 0:
                print(f"mavfleet sitl: log written to {cfg.record}", file=out, flush=True)
            elif not recorder_died.is_set():
                print(f"mavfleet sitl: error: the log {cfg.record} is incomplete (the recorder ended with "
                      f"exit code {recorder.exitcode})", file=sys.stderr, flush=True)  # fmt: skip
                status = status or 1
            log_failed = recorder.exitcode != 0
        for s, h in old.items():
            signal.signal(s, h)
    if status != 2:
        why = f" ({signal.Signals(stopping['signal']).name})" if stopping["signal"] else ""
        failures = [what for what, failed in (("a vehicle ended in error", vehicle_failed or dead),
                                              ("the log is incomplete", log_failed)) if failed]  # fmt: skip
        print(f"mavfleet sitl: stopped{why}" + (": " + " and ".join(failures) if failures else ""), file=out,
              flush=True)  # fmt: skip
    if status == 0 and stopping["signal"] == signal.SIGINT:
        return INTERRUPTED
    return status


def _recorder_died(cfg: FleetConfig, recorder, died: mp.synchronize.Event | None, procs) -> bool:
    """True the first time the recording process is seen to have ended while a worker flies (killed, crashed:
    it ends by itself only once every worker is done): it is said on stderr, and `died` tells the workers to
    drop their chunks and fly on unrecorded."""
    if recorder is None or recorder.pid is None or recorder.exitcode is None or died.is_set():
        return False
    if not any(p.is_alive() for p in procs):
        return False
    died.set()
    print(f"mavfleet sitl: error: the recorder died (exit code {recorder.exitcode}); {cfg.record} ends where it "
          f"stopped (`mavfleet logs recover` indexes it); the fleet flies on unrecorded", file=sys.stderr,
          flush=True)  # fmt: skip
    return True


def _drain_until_exit(records: mp.Queue, procs, limit_s: float = 10.0) -> None:
    deadline = time.monotonic() + limit_s
    while any(p.is_alive() for p in procs) and time.monotonic() < deadline:
        with contextlib.suppress(queue.Empty):
            records.get(timeout=0.1)


def _report_dead_workers(cfg: FleetConfig, procs, groups, reported: set[str]) -> int:
    """Say once of each worker that died (killed, crashed) which vehicles went with it; 1 if any did."""
    status = 0
    for p, group in zip(procs, groups, strict=True):
        if p.exitcode not in (0, None) and p.name not in reported:
            reported.add(p.name)
            ids = ",".join(str(cfg.sysid(i)) for i in group)
            print(f"mavfleet sitl: error: worker {p.name} (sysid {ids}) died with exit code {p.exitcode}",
                  file=sys.stderr, flush=True)  # fmt: skip
            status = 1
    return status


__all__ = ["FleetConfig", "WorkerReport", "run_fleet", "run_worker"]
