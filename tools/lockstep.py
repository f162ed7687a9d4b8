"""`mavfleet run SCENARIO`: vehicles, formation daemon and recorder in one process, on one clock.

Each vehicle's endpoint and the daemon's client for it are the two ends of an in-memory link
carrying the same MAVLink bytes as the sockets of a live run. One loop steps every vehicle one
control period, then lets the daemon read and answer, as fast as the CPU allows; simulation
time is the only clock (the daemon's timeouts run on it too), so a seed gives one message stream.
"""

from __future__ import annotations

import gc
import hashlib
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from autopilot.mavlink import MemoryLink
from formation.daemon import FormationDaemon, TickRecord
from formation.scenario import Scenario
from formation.vehicle_client import VehicleClient
from logs.formation_errors import ErrorStats, error_stats, formation_error, formation_error_in_follower_frame
from logs.geodesy import LocalTangentPlane
from sitl import NoiseConfig, WindConfig
from tools.mavlink_vehicle import MavlinkVehicle, write_record
from tools.sim_vehicle import SimVehicle

SAMPLE_EVERY_TICKS = 5  # truth sampled at 50 Hz for the error statistics
END_MARGIN_S = 60.0  # the run fails if the vehicles are not down this long after the mission


class RunError(RuntimeError):
    pass


@dataclass
class FollowerResult:
    """Eq. (24) from ground truth for one vehicle against its leader (V0 = the reference for V1)."""

    vehicle: int
    leader: int
    whole: ErrorStats
    phases: list[ErrorStats]
    t_s: np.ndarray | None = None  # mission time of each sample
    error_ne_m: np.ndarray | None = None  # eq. (24) at each sample


@dataclass
class RunResult:
    scenario: Scenario
    followers: list[FollowerResult]
    sim_s: float
    wall_s: float
    stream_sha256: str
    solve_ms: list[float] = field(default_factory=list)
    solver_failures: int = 0
    log: list[str] = field(default_factory=list)
    ticks: list[TickRecord] = field(default_factory=list)

    @property
    def speed(self) -> float:
        return self.sim_s / self.wall_s if self.wall_s > 0 else float("inf")


def build_vehicles(scenario: Scenario, record=None) -> tuple[list[MavlinkVehicle], dict[int, VehicleClient]]:  # noqa: ANN001
    frame = LocalTangentPlane(scenario.origin)
    noise = NoiseConfig() if scenario.sim.noise == "default" else NoiseConfig.zero()
    wind = WindConfig(mean_ned_m_s=scenario.sim.wind_ned_m_s)
    vehicles, clients = [], {}
    for spec in scenario.vehicles:
        home = frame.to_geodetic(spec.start_ned_m[0], spec.start_ned_m[1], 0.0)
        sim = SimVehicle(spec.airframe, home=home, noise=noise, wind=wind, seed=scenario.sim.seed * 1000 + spec.id,
                         trace=False)  # fmt: skip
        vehicle_end, daemon_end = MemoryLink.pair("api", "daemon")
        vehicles.append(MavlinkVehicle(sim, spec.id, [vehicle_end], record=record))
        clients[spec.id] = VehicleClient(daemon_end, spec.id, url=f"memory://vehicle{spec.id}")
    return vehicles, clients


def _tap(clients: dict[int, VehicleClient]):  # noqa: ANN202 - a hashlib digest
    """SHA-256 of every frame the daemon sends and receives, in order: the run's message stream."""
    digest = hashlib.sha256()
    for c in clients.values():
        c.link = _Tap(c.link, digest)
    return digest


class _Tap:
    def __init__(self, link, digest) -> None:  # noqa: ANN001
        self.link, self.digest = link, digest

    def receive(self) -> list[bytes]:
        data = self.link.receive()
        for d in data:
            self.digest.update(d)
        return data

    def send(self, data: bytes) -> None:
        self.digest.update(data)
        self.link.send(data)


def run_lockstep(
    scenario: Scenario,
    recorder=None,  # noqa: ANN001 - a logs.McapRecorder
    log: Callable[[str], None] | None = None,
    fault: Callable[[float, dict[int, VehicleClient], FormationDaemon], None] | None = None,
) -> RunResult:
    """Fly the scenario to the end; the errors come from ground truth sampled at 50 Hz.

    `fault(sim_time_s, clients, daemon)` runs every control period, to break links or state on purpose.
    """
    messages: list[str] = []

    def say(text: str) -> None:
        messages.append(text)
        if log is not None:
            log(text)

    record = (lambda r: write_record(recorder, r)) if recorder is not None else None
    vehicles, clients = build_vehicles(scenario, record)
    stream = _tap(clients)
    ticks: list[TickRecord] = []

    def on_tick(t: TickRecord) -> None:
        ticks.append(t)
        if recorder is not None:
            recorder.formation(t.time_us, t.vehicle, t.__dict__)

    daemon = FormationDaemon(scenario, clients, log=say, record=on_tick)
    frame = LocalTangentPlane(scenario.origin)
    root = next(r for r in daemon.runners if r.spec.leader == 0)
    t_us: list[int] = []
    tracks: dict[int, list[tuple[float, float, float]]] = {v.sysid: [] for v in vehicles}  # N, E m, yaw rad
    limit_s = scenario.duration_s + END_MARGIN_S + 60.0
    gc.collect()
    gc.freeze()  # the models and solvers built above stay: keep the collector off them
    wall0 = time.perf_counter()
    k = 0
    while not daemon.done:
        for v in vehicles:
            v.tick()
        now_s = vehicles[0].vehicle.sim.time_us * 1e-6
        if fault is not None:
            fault(now_s, clients, daemon)
        daemon.poll(now_s)
        k += 1
        if k % SAMPLE_EVERY_TICKS == 0 and root.t0_ms is not None:
            t_us.append(vehicles[0].vehicle.sim.time_us)
            for v in vehicles:
                tr = v.vehicle.sim.truth()
                tracks[v.sysid].append((*frame.to_ned(tr.lat_deg, tr.lon_deg, tr.alt_m)[:2], tr.euler_rad[2]))
        if now_s > limit_s:
            raise RunError(f"the formation did not finish within {limit_s:.0f} s of simulation time: "
                           + "; ".join(f"vehicle {r.spec.id} {r.phase}" for r in daemon.runners))  # fmt: skip
    wall = time.perf_counter() - wall0
    t_mission = (np.asarray(t_us) - root.t0_ms * 1000) * 1e-6
    results = follower_errors(scenario, t_mission, {i: np.asarray(tr) for i, tr in tracks.items()})
    solve = [ms for r in daemon.runners for ms in r.solve_ms]
    return RunResult(
        scenario, results, vehicles[0].vehicle.sim.time_us * 1e-6, wall, stream.hexdigest(), solve,
        sum(r.solve_failures for r in daemon.runners), messages, ticks,
    )  # fmt: skip


def follower_errors(scenario: Scenario, t_s: np.ndarray, tracks: dict[int, np.ndarray]) -> list[FollowerResult]:
    """Table 2 rows for every vehicle, over the mission [0, end] and per phase; V1 against V0.

    tracks: per vehicle, true (north m, east m, yaw rad) at each t_s.
    """
    phases = scenario.reference.phases()
    out = []
    for spec in scenario.order():
        if spec.leader == 0:
            leader = np.asarray([scenario.reference.sample(t)[0][:2] for t in t_s])
        else:
            leader = tracks[spec.leader]
        if scenario.mpc.model == "unicycle":  # d is set in the follower's frame, eq. (7)
            e = formation_error_in_follower_frame(leader, tracks[spec.id], spec.offset_m)
        else:
            e = formation_error(leader, tracks[spec.id], spec.offset_m)
        whole = error_stats("whole flight", t_s, e, 0.0, scenario.duration_s)
        per_phase = [error_stats(p.name, t_s, e, p.start_s, p.end_s) for p in phases]
        out.append(FollowerResult(spec.id, spec.leader, whole, per_phase, t_s, e))
    return out


def format_rows(scenario: Scenario, followers: list[FollowerResult], phases: bool = True) -> str:
    """The paper's Table 2 row for each vehicle (rho, mu, h, max |error| and RMS along x and y), then per phase."""
    m = scenario.mpc
    what = "eq. 24" if m.model == "holonomic" else "eq. 7 - d, x ahead and y right of the follower"
    lines = [
        f"{'vehicle':>7} {'leader':>6} {'rho_x':>5} {'rho_y':>5} {'mu':>5} {'h':>3} "
        f"{'max|err x|':>10} {'RMS x':>7} {'max|err y|':>10} {'RMS y':>7}   (m, ground truth, {what})"
    ]
    for f in followers:
        w = f.whole
        leader = "V0" if f.leader == 0 else f"V{f.leader}"
        lines.append(
            f"{'V' + str(f.vehicle):>7} {leader:>6} {m.rho_x:5.2f} {m.rho_y:5.2f} {m.mu:5.2f} {m.horizon:3d} "
            f"{w.max_x_m:10.3f} {w.rms_x_m:7.3f} {w.max_y_m:10.3f} {w.rms_y_m:7.3f}"
        )
    if phases:
        for f in followers:
            lines.append(f"\nV{f.vehicle} per phase    {'max|err x|':>10} {'RMS x':>7} {'max|err y|':>10} {'RMS y':>7}")
            for p in f.phases:
                lines.append(
                    f"  {p.name:<15} {p.max_x_m:10.3f} {p.rms_x_m:7.3f} {p.max_y_m:10.3f} {p.rms_y_m:7.3f}"
                    f"   {p.start_s:5.0f}-{p.end_s:<5.0f}s"
                )
    return "\n".join(lines)


def format_table(result: RunResult, phases: bool = True) -> str:
    """format_rows for a lockstep run, with its wall time and solver figures."""
    solve = np.median(result.solve_ms) if result.solve_ms else 0.0
    return (
        format_rows(result.scenario, result.followers, phases)
        + f"\n\n{result.sim_s:.0f} s simulated in {result.wall_s:.1f} s wall ({result.speed:.1f}x), "
        f"{len(result.solve_ms)} MPC solves, median {solve:.3f} ms, {result.solver_failures} solver failures"
    )
