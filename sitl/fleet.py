"""A live SITL fleet: simulated vehicles, each behind its own MAVLink endpoint, paced by the wall clock.

Instance i has sysid i+1 and, as PX4 SITL, an API link from UDP 14580+i to 127.0.0.1:14540+i
(MAVSDK `udpin://0.0.0.0:14540+i`; from 24580+i in a fleet that also holds instance i+40, and to 24550
for instance 10, whose 14550 is the GCS port: see FleetConfig.api_ports) and a GCS link from 18570+i to
127.0.0.1:14550 (QGroundControl, MAVProxy).
Vehicles run in worker processes (fleet_worker, one per core by default), each paced by the wall clock
at `speed` times real time on one schedule (FleetSchedule: set once every worker has built its vehicles,
moved later for all when one falls behind), so every vehicle's clock shows the same instant; a recording
process (fleet_recorder) writes the log.
This module is the supervisor: it starts them, reads their reports (fleet_reports), says what a user
must know through a FleetOutput, stops them and gives the exit status.
"""

from __future__ import annotations

import contextlib
import math
import multiprocessing as mp
import queue
import signal
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TextIO

from mavfleet.logs.live_view import live_view_line
from mavfleet.logs.recorder import run_metadata
from mavfleet.sitl.fleet_config import FleetConfig
from mavfleet.sitl.fleet_recorder import run_recorder
from mavfleet.sitl.fleet_reports import (
    RecordingFailed,
    VehicleFault,
    VehicleNote,
    WorkerFailed,
    WorkerProgress,
    WorkerReady,
    WorkerReport,
)
from mavfleet.sitl.fleet_vehicles import signing_source, signing_store
from mavfleet.sitl.fleet_worker import FleetSchedule, run_worker
from mavfleet.sitl.physics_rate import DEFAULT_PHYSICS_RATE_HZ
from mavfleet.sitl.simulator_ports import port_rule

BEHIND = 0.98  # a worker whose report window ran slower than this share of the speed asked cannot keep up
START_MARGIN_S = 0.05  # from the last worker's ready to the first tick: time for every worker to wake
INTERRUPTED = 130  # Ctrl-C, as a shell reports a SIGINT; SIGTERM and SIGHUP are requested stops: 0
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)  # the parent's; its workers and recorder ignore them
FAILED_TO_START = 2  # a worker could not start its vehicles
WORKER_JOIN_S = 10.0
RECORDER_JOIN_S = 30.0


@dataclass(frozen=True)
class FleetOutput:
    """Where the supervisor's words go: `say` what a user reads, `warn` what went wrong, `progress` each
    worker's report line."""

    say: Callable[[str], None]
    warn: Callable[[str], None]
    progress: Callable[[str], None]

    @classmethod
    def to_streams(cls, prefix: str, out: TextIO | None = None, err: TextIO | None = None) -> FleetOutput:
        """Lines on `out` (standard output) and `err` (standard error), said and warned ones after `prefix`."""

        def line(stream: Callable[[], TextIO], head: str) -> Callable[[str], None]:
            return lambda text: print(f"{head}{text}", file=stream(), flush=True)

        o, e = (lambda: out or sys.stdout), (lambda: err or sys.stderr)
        return cls(line(o, f"{prefix}: "), line(e, f"{prefix}: error: "), line(o, ""))


def fleet_table(cfg: FleetConfig) -> str:
    """What the fleet is and where to connect: a line per vehicle with its ports and home."""
    airframes = sorted({cfg.setup(i).airframe for i in cfg.instances()})
    rates = sorted({cfg.setup(i).physics_rate_hz for i in cfg.instances()})
    physics = "" if rates == [DEFAULT_PHYSICS_RATE_HZ] else f", physics at {'/'.join(map(str, rates))} Hz"
    signing = {i: signing_source(cfg, i) for i in cfg.instances() if not cfg.is_hil(i)}
    signs = any(signing.values())
    head = f"{'inst':>4} {'sysid':>5} {'API (MAVSDK)':>22} {'GCS (QGC/MAVProxy)':>22}  home lat, lon, alt"
    lines = [f"{cfg.count} x {'/'.join(airframes)} at {cfg.speed:g}x real time{physics}", head]
    for i in cfg.instances():
        h = cfg.vehicle_home(i)
        home = f"{h.lat_deg:.7f}, {h.lon_deg:.7f}, {h.alt_m:.1f}"
        if cfg.is_hil(i):
            port = f"simulator ({cfg.hil}) on {port_rule(cfg.hil).transport} {cfg.host}:{cfg.hil_port(i)}"
            lines.append(f"{i:>4} {cfg.sysid(i):>5} {port:>45}  {home}")
            continue
        (a_local, a_remote), (g_local, g_remote) = cfg.api_ports(i), cfg.gcs_ports(i)
        tcp = f"  tcpin {cfg.tcp_base + i}" if cfg.tcp_base is not None else ""
        if len(airframes) > 1:
            tcp += f"  {cfg.setup(i).airframe}"
        if signs:
            tcp += f"  signing: {signing[i] or 'off'}"
        lines.append(f"{i:>4} {cfg.sysid(i):>5} {f'{a_local} -> {a_remote}':>22} {f'{g_local} -> {g_remote}':>22}  "
                     f"{home}{tcp}")  # fmt: skip
    hil = [i for i in cfg.instances() if cfg.is_hil(i)]
    if hil:
        h = cfg.vehicle_home(hil[0])
        how = port_rule(cfg.hil).controller.format(i=hil[0], port=cfg.hil_port(hil[0]), lat=f"{h.lat_deg:.7f}",
                                                   lon=f"{h.lon_deg:.7f}", alt=f"{h.alt_m:.1f}")  # fmt: skip
        lines.append(f"connect each flight controller to its simulator port ({how})")
    if len(hil) < cfg.count:
        lines.append(f"connect MAVSDK to udpin://0.0.0.0:{cfg.api_remote_base + cfg.first_instance}, "
                     f"QGroundControl/MAVProxy to udp {cfg.gcs_remote_port}")  # fmt: skip
    saved = [i for i, source in signing.items() if source == "saved"]
    if saved:
        where = ", ".join(str(signing_store(cfg, i).path) for i in saved)
        sysids = ", ".join(str(cfg.sysid(i)) for i in saved)
        lines.append(f"signing: sysid {sysids} keep a key an earlier SETUP_SIGNING saved and drop unsigned frames: "
                     f"give clients that key (formation --signing-key), or delete {where} to fly unsigned")  # fmt: skip
    if cfg.world is not None:
        lines.append(f"world: {len(cfg.world.actors)} actors; one worker flies every vehicle, so that they can touch")
    if cfg.foxglove is not None:
        lines.append(live_view_line(cfg.foxglove.address))
    return "\n".join(lines)


def behind_schedule(r: WorkerProgress, speed: float) -> str:
    """What the fleet says, once, when a worker ran slower than `speed` over a report window (a worker that only
    catches up after a stall runs faster): its core cannot step that many vehicles at that speed, and what one
    vehicle costs it, measured over the window, says how many it could."""
    n, cost_ms = len(r.sysids), r.cpu_ms_per_vehicle()
    each, these = ("its vehicle costs", "this one") if n == 1 else (f"each of its {n} vehicles costs", f"these {n}")
    cost = (f"; {each} {cost_ms:.0f} ms of CPU per simulated second: a core keeps about "
            f"{math.floor(1e3 / cost_ms)} at 1x, or {these} at up to {1e3 / (cost_ms * n):.1f}x"
            if cost_ms > 0 else "")  # fmt: skip
    return (f"worker {r.worker} runs behind its schedule ({r.speed:.2f}x real time, {speed:g}x asked; "
            f"p99 lateness {r.p99_lateness_ms:.0f} ms): its vehicles fly slower than the speed asked{cost}; fewer "
            f"vehicles a core, a lower speed or a lower physics rate ({DEFAULT_PHYSICS_RATE_HZ // 2} Hz) lets it "
            "keep up")  # fmt: skip


def run_fleet(cfg: FleetConfig, duration_s: float | None = None, output: FleetOutput | None = None) -> int:
    """Run until SIGINT/SIGTERM (or duration_s of simulation time): 0 on a clean stop, INTERRUPTED after Ctrl-C,
    1 when a vehicle, a worker or the log failed, FAILED_TO_START when a worker could not start."""
    return Supervisor(cfg, duration_s, output or FleetOutput.to_streams("fleet")).run()


def _start_resource_tracker() -> None:
    """multiprocessing's resource tracker, started now with SIGHUP ignored, which it inherits (it ignores SIGINT
    and SIGTERM itself): a hang-up to the whole process group then stops the fleet, not its tracker."""
    from multiprocessing import resource_tracker

    previous = signal.signal(signal.SIGHUP, signal.SIG_IGN)
    try:
        resource_tracker.ensure_running()
    finally:
        signal.signal(signal.SIGHUP, previous)


class Supervisor:
    """The fleet's parent process: its workers and recorder, what they report, and how the fleet ended."""

    def __init__(self, cfg: FleetConfig, duration_s: float | None, output: FleetOutput) -> None:
        self.cfg, self.out = cfg, output
        _start_resource_tracker()
        ctx = mp.get_context("spawn")
        self.stop = ctx.Event()
        self.reports: mp.Queue = ctx.Queue()
        n = cfg.worker_count()
        self.groups = [cfg.instances()[w::n] for w in range(n)]
        self.schedule = FleetSchedule(ctx)
        # one queue a worker: a worker killed while writing holds its queue's lock for good, and only its own
        self.records = [ctx.Queue() for _ in range(n)] if cfg.recorded else None
        self.gone = ctx.Array("b", n, lock=False) if cfg.recorded else None  # workers that died: nothing more comes
        self.recorder_died = ctx.Event() if cfg.recorded else None
        self.procs = [ctx.Process(target=run_worker, name=f"fleet-worker-{w}",
                                  args=(w, cfg, g, self.schedule, self.stop, self.reports, duration_s,
                                        self.records[w] if self.records else None, self.recorder_died))
                      for w, g in enumerate(self.groups)]  # fmt: skip
        self.recorder = None
        if cfg.recorded:
            meta = run_metadata("mavfleet sitl", {**cfg.record_metadata, "count": cfg.count, "airframe": cfg.airframe,
                                "speed": cfg.speed, "seed": cfg.seed, "first_instance": cfg.first_instance,
                                "physics_rate_hz": cfg.physics_rate_hz})  # fmt: skip
            self.recorder = ctx.Process(target=run_recorder, name="fleet-recorder",
                                        args=(cfg.record, self.records, self.gone, meta, cfg.home,
                                              cfg.record_overwrite, self.reports, cfg.foxglove))  # fmt: skip
        self.status = 0
        self.signal: int | None = None
        self.ready: dict[int, int] = {}  # worker: its vehicle count
        self.running_at: float | None = None  # when the fleet's first tick is due, until it has been said
        self.dead: set[str] = set()  # the workers that died
        self.vehicle_failed = self.log_failed = False
        self.behind_said = False  # a worker ran slower than the speed asked: said once

    def run(self) -> int:
        def on_signal(signum, frame):
            self.signal = signum
            self.stop.set()

        old = {s: signal.signal(s, on_signal) for s in STOP_SIGNALS}
        try:
            for p in self.procs:
                p.start()
            while any(p.is_alive() for p in self.procs):
                self._watch()
                self._read_report()
            self._report_dead_workers()
        finally:
            self._shut_down()
            for s, h in old.items():
                signal.signal(s, h)
        return self._exit_status()

    def _fail(self, status: int = 1) -> None:
        self.status = self.status or status

    def _watch(self) -> None:
        """Dead workers and recorder; the start instant once every worker is ready; the line that says it runs."""
        self._report_dead_workers()
        if self._recorder_died():
            self._fail()
            self.log_failed = True
        # a worker that ended with 0 before its ready said why (an error): the fleet does not start
        everyone = all(w in self.ready or p.exitcode not in (None, 0) for w, p in enumerate(self.procs))
        if not self.schedule.is_set() and self.status != FAILED_TO_START and everyone:
            self.running_at = time.monotonic() + START_MARGIN_S
            self.schedule.set(self.running_at)
        if self.running_at is not None and time.monotonic() >= self.running_at:
            if self.status != FAILED_TO_START and self.ready:
                self.out.say(f"{sum(self.ready.values())} vehicles running")
            self.running_at = None  # said, or not to be said: the loop goes back to its 0.2 s wait

    def _read_report(self) -> None:
        now = time.monotonic()
        wait_s = 0.2 if self.running_at is None else min(0.2, max(0.001, self.running_at - now))
        try:
            r: WorkerReport = self.reports.get(timeout=wait_s)
        except queue.Empty:
            return
        self._handle(r)

    def _handle(self, r: WorkerReport) -> None:
        if isinstance(r, WorkerReady):
            self.ready[r.worker] = len(r.sysids)
            if len(self.ready) == len(self.procs) and self.recorder is not None and self.status != FAILED_TO_START:
                self.recorder.start()  # its file opens only once every worker has its ports
        elif isinstance(r, WorkerFailed):
            self.out.warn(r.error)
            self.status = FAILED_TO_START
            self.stop.set()
        elif isinstance(r, VehicleNote):
            self.out.say(f"vehicle {r.sysid}: {r.text}")
        elif isinstance(r, VehicleFault):
            self.out.warn(f"{r.line}; the other vehicles fly on")
            self._fail()
            self.vehicle_failed = True
        elif isinstance(r, RecordingFailed):
            self.out.warn(r.text)
        elif isinstance(r, WorkerProgress):
            self.out.progress(r.line(self.cfg.speed))
            if not self.behind_said and r.speed < BEHIND * self.cfg.speed:
                self.behind_said = True
                self.out.say(behind_schedule(r, self.cfg.speed))

    def _shut_down(self) -> None:
        if self._recorder_died():
            self._fail()
            self.log_failed = True
        self.stop.set()
        if self.records is not None and (self.recorder is None or self.recorder.pid is None):
            self._drain_records()  # no recorder started: the workers' chunks must not block their exit
        for p in self.procs:
            p.join(timeout=WORKER_JOIN_S)
            if p.is_alive():
                p.terminate()
        if self.recorder is not None and self.recorder.pid is not None:
            self._join_recorder()
        self._drain_reports()

    def _join_recorder(self) -> None:
        recorder = self.recorder
        recorder.join(timeout=RECORDER_JOIN_S)
        if recorder.is_alive():
            recorder.terminate()
            recorder.join()
        self._drain_reports()  # what it said of a failed write comes before the verdict on the log
        if self.cfg.record is None:  # the live view's alone
            return
        if recorder.exitcode == 0:
            self.out.say(f"log written to {self.cfg.record}")
        elif not self.recorder_died.is_set():
            self.out.warn(f"the log {self.cfg.record} is incomplete (the recorder ended with exit code "
                          f"{recorder.exitcode})")  # fmt: skip
            self._fail()
        self.log_failed = recorder.exitcode != 0

    def _drain_reports(self) -> None:
        """Handle what is still queued (a worker's last fault, the recorder's last words) before the verdict."""
        while True:
            try:
                self._handle(self.reports.get(timeout=0.05))
            except queue.Empty:
                return

    def _exit_status(self) -> int:
        if self.status != FAILED_TO_START:
            why = f" ({signal.Signals(self.signal).name})" if self.signal else ""
            failures = [what for what, failed in (("a vehicle ended in error", self.vehicle_failed or self.dead),
                                                  ("the log is incomplete", self.log_failed)) if failed]  # fmt: skip
            self.out.say(f"stopped{why}" + (": " + " and ".join(failures) if failures else ""))
        if self.status == 0 and self.signal == signal.SIGINT:
            return INTERRUPTED
        return self.status

    def _recorder_died(self) -> bool:
        """True the first time the recording process is seen to have ended while a worker flies (killed, crashed:
        it ends by itself only once every worker is done) with a log to write: it is said, and recorder_died tells
        the workers to drop their chunks and fly on unrecorded (and without the live view it served)."""
        r = self.recorder
        if r is None or r.pid is None or r.exitcode is None or self.recorder_died.is_set():
            return False
        if not any(p.is_alive() for p in self.procs):
            return False
        self.recorder_died.set()
        if self.cfg.record is None:
            self.out.warn(f"the live view's process ended (exit code {r.exitcode}); the fleet flies on without it")
            return False
        self.out.warn(f"the recorder died (exit code {r.exitcode}); {self.cfg.record} ends where it stopped "
                      "(`mavfleet logs recover` indexes it); the fleet flies on unrecorded")  # fmt: skip
        return True

    def _drain_records(self, limit_s: float = 10.0) -> None:
        deadline = time.monotonic() + limit_s
        while any(p.is_alive() for p in self.procs) and time.monotonic() < deadline:
            for records in self.records:
                with contextlib.suppress(queue.Empty):
                    records.get(timeout=0.02)

    def _report_dead_workers(self) -> None:
        """Say once of each worker that died (killed, crashed) which vehicles went with it."""
        for w, (p, group) in enumerate(zip(self.procs, self.groups, strict=True)):
            if p.exitcode not in (0, None) and p.name not in self.dead:
                self.dead.add(p.name)
                if self.gone is not None:
                    self.gone[w] = 1  # the recorder waits no more for its end, and the survivors are recorded on
                ids = ",".join(str(self.cfg.sysid(i)) for i in group)
                self.out.warn(f"worker {p.name} (sysid {ids}) died with exit code {p.exitcode}")
                self._fail()


__all__ = ["FleetOutput", "fleet_table", "run_fleet"]
