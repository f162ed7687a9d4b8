"""A live fleet's worker process: it builds its share of the vehicles, says it is ready, and steps them on the wall
clock from the fleet's start instant, reporting its pace; with a recording, it writes its own part of the log."""

from __future__ import annotations

import gc
import multiprocessing as mp
import os
import select
import signal
import time

from mavfleet.autopilot.autopilot import compile_for_flight
from mavfleet.autopilot.mavlink.links import LinkError, ReadinessPoller
from mavfleet.logs.live_view import LIVE_FLUSH_PERIOD_NS
from mavfleet.logs.recorder import FLUSH_PERIOD_NS, McapRecorder, channel_block
from mavfleet.sitl.ardupilot_json import ArduPilotJsonVehicle
from mavfleet.sitl.fleet_config import FleetConfig
from mavfleet.sitl.fleet_reports import VehicleFault, VehicleNote, WorkerFailed, WorkerProgress, WorkerReady
from mavfleet.sitl.fleet_vehicles import build_hil_vehicle, build_vehicle, take_off_when_ready
from mavfleet.sitl.hil import HilVehicle
from mavfleet.sitl.mavlink_vehicle import MavlinkVehicle, tick_all
from mavfleet.sitl.records import RecordBatch
from mavfleet.sitl.world import World
from mavfleet.sitl.world.scene import WorldScene

RESYNC_AFTER_S = 0.05  # a worker this far behind the fleet's schedule moves the schedule for every worker


class FleetSchedule:
    """The fleet's one schedule: the instant of its first tick, in time.monotonic() seconds (one clock for every
    process on the host), which tick k follows by k control periods.

    The parent sets it once, when every worker has built its vehicles and opened their ports, so the workers
    start together and as soon as the slowest of them can, not after a fixed delay a slow host may overrun.
    A worker that falls more than RESYNC_AFTER_S behind it (a busy or suspended host) moves it later, for every
    worker: the others wait, and every vehicle's simulated clock stays on the same instant. A worker that moved
    only its own schedule would fly its vehicles on a clock that lags the others' for the rest of the run, and
    a formation flown across two workers would be out of step by that lag (0.4 s: 0.8 m at 2 m/s)."""

    def __init__(self, ctx) -> None:
        self._at = ctx.Value("d", 0.0, lock=False)  # read every tick without a lock: one aligned double
        self._moving = ctx.Lock()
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

    def start_s(self) -> float:
        """The first tick's instant as it stands now (monotonic s)."""
        return self._at.value

    def move_to(self, at_s: float) -> None:
        """Start the schedule at `at_s` (monotonic s) if that is later than it stands: a late worker's catch-up."""
        with self._moving:
            if at_s > self._at.value:
                self._at.value = at_s


class WorkerRecording:
    """A fleet worker's part of the log: it builds and compresses its own chunks, and the recording process
    only appends them to the file (fleet_recorder.run_recorder).

    The vehicles' records gather in `batch` during a tick and are written after it (sitl.records). If the
    recording process dies (`died`, set by the fleet's parent), they are discarded from then on and the worker
    exits without waiting on chunks nobody will read.
    """

    def __init__(self, worker: int, cfg: FleetConfig, records: mp.Queue, died: mp.synchronize.Event | None) -> None:
        self._records = records
        self._died = died
        self._lost = False
        ids = channel_block(worker + 1, cfg.worker_count())
        flush_ns = LIVE_FLUSH_PERIOD_NS if cfg.foxglove is not None else FLUSH_PERIOD_NS
        self._recorder = McapRecorder(None, frame_origin=cfg.home, send=records.put, channel_ids=ids,
                                      flush_period_ns=flush_ns)  # fmt: skip
        self.batch = RecordBatch(self._recorder)

    def write(self) -> None:
        """The records of the last ticks into the worker's chunk (handed on when full or a second old)."""
        if not self._lost and self._died is not None and self._died.is_set():
            self._lost = True
            # a process killed while reading a queue may hold its lock for good: what the queue holds is lost
            self._records.cancel_join_thread()
        if self._lost:
            self.batch.discard()
        else:
            self.batch.write()

    def close(self) -> None:
        """The last records and chunk, and the end of this worker's part."""
        self.write()
        if not self._lost:
            self._recorder.close()
            self._records.put(None)


def run_worker(
    worker: int,
    cfg: FleetConfig,
    instances: list[int],
    schedule: FleetSchedule,
    stop: mp.synchronize.Event,
    reports: mp.Queue,
    duration_s: float | None = None,
    records: mp.Queue | None = None,
    recorder_died: mp.synchronize.Event | None = None,
) -> None:
    """Build this worker's vehicles, say they are ready and step them in real time on the fleet's `schedule` until
    `stop` (or duration_s); with `records`, hand their log's chunks to the recording process there until
    `recorder_died`."""
    for s in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):  # the parent owns the stop signals and shuts us down
        signal.signal(s, signal.SIG_IGN)  # (a SIGTERM to the process group, systemd's stop, is a requested stop)
    recording = None if records is None else WorkerRecording(worker, cfg, records, recorder_died)
    vehicles = _build_vehicles(worker, cfg, instances, reports, recording)
    if vehicles is None:
        if records is not None:
            records.put(None)  # a recorder, if one ever starts, must not wait for this worker
        return
    if any(isinstance(v, MavlinkVehicle) for v in vehicles):
        compile_for_flight()  # now, not a second into the flight with the clock running
    reports.put(WorkerReady(worker, tuple(v.sysid for v in vehicles)))
    loop = WorkerLoop(worker, cfg, vehicles, reports, recording)
    gc.collect()
    gc.freeze()  # the vehicles live as long as the worker: keep them out of the collector's full passes
    try:
        if schedule.wait(stop, loop.parent) is not None:
            loop.run(schedule, stop, duration_s)
    finally:
        loop.close()


def _build_vehicles(worker, cfg, instances, reports, recording) -> list[MavlinkVehicle | HilVehicle] | None:
    """The worker's vehicles, or None after a WorkerFailed report when one cannot be built."""
    record = None if recording is None else recording.batch.append
    vehicles: list[MavlinkVehicle | HilVehicle] = []
    try:
        for i in instances:
            sysid = cfg.sysid(i)
            if cfg.is_hil(i):
                note = _note(reports, worker, sysid)
                vehicles.append(build_hil_vehicle(cfg, i, note, record))
            else:
                vehicles.append(build_vehicle(cfg, i, record))
    except (LinkError, ValueError, RuntimeError) as exc:
        for v in vehicles:
            v.close()
        reports.put(WorkerFailed(worker, str(exc)))
        return None
    return vehicles


def _note(reports: mp.Queue, worker: int, sysid: int):
    def note(severity: int, text: str) -> None:
        reports.put(VehicleNote(worker, sysid, text))

    return note


class WorkerLoop:
    """The worker's vehicles stepped at `speed` times real time, each tick on the fleet's schedule."""

    def __init__(self, worker, cfg: FleetConfig, vehicles: list, reports: mp.Queue, recording) -> None:
        self.worker, self.cfg, self.vehicles, self.reports, self.recording = worker, cfg, vehicles, reports, recording
        self.parent = os.getppid()
        self.record = None if recording is None else recording.batch.append
        self.world = World.for_fleet(cfg.world, vehicles, self.record) if cfg.world else None
        self.scene = WorldScene(self.world) if self.world is not None and self.record is not None else None
        self.poller = ReadinessPoller([link for v in vehicles for link in v.udp_links()])
        self.rate = vehicles[0].control_rate_hz
        self.tick_wall_s = 1.0 / self.rate / cfg.speed
        self.faults = {sysid: round(t_s * self.rate) for sysid, t_s in cfg.inject_faults}
        self.failed: list = []
        self.latenesses: list[float] = []
        self.k = 0
        self.schedule: FleetSchedule | None = None  # the fleet's, from run()
        self.window = (0.0, 0)  # the report window's start: wall s, tick
        self.window_cpu_s = 0.0  # this process's CPU time at the window's start (s)

    def run(self, schedule: FleetSchedule, stop: mp.synchronize.Event, duration_s: float | None) -> None:
        """Tick on `schedule` until `stop`, duration_s of simulated time, every vehicle failed, or the parent died."""
        self.schedule = schedule
        start_s = schedule.start_s()
        self.window, self.window_cpu_s = (start_s, 0), time.process_time()
        while time.monotonic() < start_s:
            time.sleep(0.001)
        while not stop.is_set():
            if not self.tick():
                break
            self.pace()
            if self.k % self.rate == 0 and os.getppid() != self.parent:
                break  # the fleet's parent died (killed): do not run on as an orphan
            if duration_s is not None and self.k >= duration_s * self.rate:
                break

    def tick(self) -> bool:
        """One control period of every vehicle; False when none is left flying."""
        self.poller.poll()
        if self.world is not None:
            self.world.step(self.vehicles[0].physics.time_us)
            if self.scene is not None:
                self.scene.record(self.record)
        if self.cfg.takeoff_m is not None and self.k % self.rate == 0:
            for v in self.vehicles:
                take_off_when_ready(v, self.cfg.takeoff_m)
        for v in self.vehicles:
            if self.faults.get(v.sysid) == self.k:
                v.physics.inject_divergence()
        for v, exc in tick_all(self.vehicles).items():  # one vehicle's fault stops it alone; the others fly on
            self.failed.append(v)
            self.reports.put(VehicleFault(self.worker, v.sysid, v.fail(exc)))
        if self.failed:
            self.vehicles = [v for v in self.vehicles if v not in self.failed]
            for v in self.failed:
                v.close()
            self.failed.clear()
        self.k += 1
        if self.recording is not None:
            self.recording.write()
        return bool(self.vehicles)

    def pace(self) -> None:
        """Sleep until the next tick is due on the fleet's schedule, or move the schedule for every worker when this
        one is more than RESYNC_AFTER_S late; report the window's pace when it is over."""
        target = self.schedule.start_s() + self.k * self.tick_wall_s
        now = time.monotonic()
        self.latenesses.append(max(0.0, now - target))
        if now < target:
            self.wait(target - now)
        elif now - target > RESYNC_AFTER_S:
            self.schedule.move_to(now - self.k * self.tick_wall_s)
        if now - self.window[0] >= self.cfg.report_period_s:
            self.reports.put(self.progress(now))
            self.window, self.window_cpu_s, self.latenesses = (now, self.k), time.process_time(), []

    def wait(self, seconds: float) -> None:
        """Sleep `seconds` (wall), answering ArduPilot's frames meanwhile: ArduPilot leads its lockstep and sends the
        next frame as soon as it has the last one's answer, a millisecond apart at real time."""
        ardupilots = {v.port_socket: v for v in self.vehicles if isinstance(v, ArduPilotJsonVehicle) and v.started}
        if not ardupilots:
            time.sleep(seconds)
            return
        end = time.monotonic() + seconds
        while (left := end - time.monotonic()) > 0:
            ready, _, _ = select.select(list(ardupilots), [], [], left)
            for sock in ready:
                ardupilots[sock].serve_waiting()

    def progress(self, now_s: float) -> WorkerProgress:
        """The pace of the window that ends at now_s (wall)."""
        wall = now_s - self.window[0]
        sim = (self.k - self.window[1]) / self.rate
        ordered = sorted(self.latenesses) or [0.0]
        p99 = ordered[min(len(ordered) - 1, int(0.99 * len(ordered)))]
        vs = self.vehicles
        return WorkerProgress(self.worker, tuple(v.sysid for v in vs), sim, wall, sim / wall if wall > 0 else 0.0,
                              ordered[-1] * 1e3, p99 * 1e3, self.tick_wall_s * 1e3, sum(v.dropped for v in vs),
                              sum(v.refused for v in vs), sum(1 for v in vs if v.flying),
                              time.process_time() - self.window_cpu_s)  # fmt: skip

    def close(self) -> None:
        self.poller.close()
        for v in self.vehicles + self.failed:
            v.close()
        if self.recording is not None:
            self.recording.close()
