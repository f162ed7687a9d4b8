"""`mavfleet run SCENARIO`: a formation scenario's vehicles and its daemon in one process (its recording in one of
its own: logs.recorder_process).

The scenario is wired into a lockstep fleet (mavfleet.sitl.lockstep): each vehicle's endpoint and
the daemon's client for it are the two ends of an in-memory link carrying the same MAVLink bytes as
the sockets of a live run. One loop steps every vehicle one control period, then lets the daemon
read and answer, as fast as the CPU allows; simulation time is the only clock (the daemon's
timeouts run on it too), so a seed gives one message stream. The Table 2 figures come from ground
truth sampled at 50 Hz (mavfleet.logs.analysis).
"""

from __future__ import annotations

import contextlib
import gc
import math
import signal
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from mavfleet.formation.daemon import FormationDaemon, TickRecord
from mavfleet.formation.plans import LocalPlanBus
from mavfleet.formation.scene import FormationScene
from mavfleet.formation.spec import MIN_SEPARATION_M, FormationSpec
from mavfleet.formation.vehicle_client import MavutilLink, VehicleClient
from mavfleet.logs.analysis import (
    SAMPLE_PERIOD_US,
    FollowerResult,
    Pair,
    Separation,
    Table2Settings,
    closest_approach,
    follower_errors,
    format_rows,
    has_ticks,
    logged_vehicles,
    missing_vehicle,
    mission_start_from_setpoints,
    mission_start_us,
    mission_times,
    resample_track,
    truth_tracks,
)
from mavfleet.logs.geodesy import LocalTangentPlane
from mavfleet.logs.live_view import LiveViewError, LiveViewSettings
from mavfleet.logs.ports import api_remote_port, instance_sysid
from mavfleet.logs.reader import LogReader
from mavfleet.logs.recorder import McapRecorder
from mavfleet.logs.recorder_process import BATCH_RECORDS, RecordingSettings, RunRecorder
from mavfleet.logs.schemas import formation_topic, state_topic
from mavfleet.logs.spec_checks import SettingError
from mavfleet.sitl.ardupilot_json import ARDUPILOT_MAVLINK_TCP_BASE, INSTANCE_PORT_STRIDE
from mavfleet.sitl.lockstep import LockstepFleet, LockstepVehicle
from mavfleet.sitl.vehicle import SimVehicle
from mavfleet.sitl.vehicle_setup import vehicle_seed
from mavfleet.sitl.world.scene import WorldScene
from mavfleet.tools.scenario import Scenario

PLAN_SEED = 999  # the plan exchange's loss draws from its own generator, seeded as a vehicle of this id
END_MARGIN_S = 60.0  # the run fails if the vehicles are not down this long after the mission
PHASES_UP_TO = 4  # formations of more vehicles print the whole flight only


class RunError(RuntimeError):
    pass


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
    estimate_errors: dict[int, np.ndarray] = field(default_factory=dict)  # per vehicle: estimate - truth, N E m
    t_s: np.ndarray | None = None  # mission time of each truth sample (50 Hz)
    tracks: dict[int, np.ndarray] = field(default_factory=dict)  # per vehicle: true north, east (m), yaw (rad)
    slots: list[FollowerResult] = field(default_factory=list)  # each vehicle against its slot (formation frame)
    separation: Separation | None = None  # the closest approach of two vehicles
    mission_start_s: float = 0.0  # the simulation time the mission started at (the vehicles booted, armed)

    def estimate_floor(self, follower: FollowerResult) -> tuple[float, float]:
        """RMS (x, y, m) of the error no controller acting on estimates can remove: the difference of the
        two vehicles' position-estimate errors (the leader's alone against V0), over the mission."""
        t = follower.t_s
        keep = (t >= 0) & (t <= self.scenario.formation.duration_s)
        e = self.estimate_errors[follower.vehicle][keep]
        if follower.leader:
            e = self.estimate_errors[follower.leader][keep] - e
        return float(np.sqrt(np.mean(e[:, 0] ** 2))), float(np.sqrt(np.mean(e[:, 1] ** 2)))

    @property
    def speed(self) -> float:
        return self.sim_s / self.wall_s if self.wall_s > 0 else float("inf")


def lockstep_fleet(scenario: Scenario, record: Callable | None = None, strict_handlers: bool = False) -> LockstepFleet:
    """The scenario's simulated vehicles, each booted where it starts and seeded as in `mavfleet sitl`."""
    sim = scenario.simulation
    specs = [
        LockstepVehicle(v.id, sim.home(v.id), sim.seed(v.id), sim.setup(v.id), v.simulator_port, v.hil or "px4")
        for v in sim.vehicles
    ]
    return LockstepFleet(specs, record, sim.sim.link_faults, world=sim.world, strict_handlers=strict_handlers)


def external_controller_url(protocol: str, vehicle_id: int) -> str:
    """Where the flight controller of a scenario vehicle flown over a simulator port serves MAVLink, when the
    scenario gives no url: PX4 SITL instance id - 1's API port (it sends to UDP 14540 + i), ArduPilot SITL
    instance id - 1's first serial port (TCP 5760 + 10 i, sim_vehicle.py --no-mavproxy; with MAVProxy, give its
    --out as the url)."""
    instance = vehicle_id - 1
    if protocol == "ardupilot":
        return f"tcp://127.0.0.1:{ARDUPILOT_MAVLINK_TCP_BASE + INSTANCE_PORT_STRIDE * instance}"
    return f"udpin://0.0.0.0:{api_remote_port(instance)}"


def open_clients(scenario: Scenario, fleet: LockstepFleet) -> dict[int, VehicleClient]:
    """The daemon's client per vehicle: the in-memory link to ours, the controller's MAVLink API (the
    scenario's url, by default external_controller_url's) for a vehicle an external controller flies."""
    clients = {}
    for v in scenario.formation.vehicles:
        if fleet.is_hil(v.id):
            url = v.url or external_controller_url(scenario.simulation.vehicle(v.id).hil, v.id)
            link = fleet.tap(MavutilLink(url))
        else:
            link, url = fleet.peer_link(v.id), f"memory://vehicle{v.id}"
        clients[v.id] = VehicleClient(link, v.id, url=url)
    return clients


def open_recorder(path: str | Path | None, scenario: Scenario, command: str, force: bool = False,
                  live: LiveViewSettings | None = None, log: Callable[[str], None] | None = None,
                  batch_records: int = BATCH_RECORDS) -> RunRecorder | None:  # fmt: skip
    """The recording of a run's --record and --foxglove (None without either; logs.recorder_process), its metadata
    the scenario's; a file that exists (without force) is a ValueError naming --record, one that cannot be written
    an OSError naming it, a live view that cannot listen a LiveViewError naming --foxglove. `log` hears where the
    live view listens. batch_records: records handed to the recording process together (1 for a live daemon's)."""
    from mavfleet.logs.recorder import LogExistsError, run_metadata
    from mavfleet.tools.scenario import scenario_metadata

    if path is None and live is None:
        return None
    meta = run_metadata(f"mavfleet {command}", scenario_metadata(scenario))
    settings = RecordingSettings(None if path is None else Path(path), meta, scenario.formation.origin, force, live,
                                 batch_records)  # fmt: skip
    try:
        return RunRecorder(settings, log)
    except LiveViewError:
        raise
    except LogExistsError as exc:
        raise ValueError(f"--record {exc.advice('--force')}") from None
    except ValueError as exc:
        raise ValueError(f"--record {exc}") from None


def run_lockstep(
    scenario: Scenario,
    recorder: RunRecorder | McapRecorder | None = None,
    log: Callable[[str], None] | None = None,
    fault: Callable[[float, dict[int, VehicleClient], FormationDaemon], None] | None = None,
    strict_handlers: bool = False,
) -> RunResult:
    """Fly the scenario to the end; the errors come from ground truth sampled at 50 Hz.

    `fault(sim_time_s, clients, daemon)` runs every control period, to break links or state on purpose.
    Ctrl-C raises KeyboardInterrupt between two control periods (sigint_between_ticks). strict_handlers: an
    exception in a vehicle's MAVLink handlers propagates (MavlinkEndpoint).
    """
    with sigint_between_ticks() as check_interrupt:
        return _run_lockstep(scenario, recorder, log, fault, check_interrupt, strict_handlers)


@contextlib.contextmanager
def sigint_between_ticks() -> Iterator[Callable[[], None]]:
    """Within it, SIGINT raises KeyboardInterrupt at the next call of the function it gives, not wherever Python
    is: raised inside a callback from C (numpy asking CasADi's DM.__array__ for an array) it came out as a
    SystemError, a traceback and exit code 1, not the CLI's one line and 130. A second SIGINT before that call
    raises at once. Off the main thread, where signals cannot be handled, SIGINT is left as it is."""
    pending: list[int] = []

    def check() -> None:
        if pending:
            raise KeyboardInterrupt

    def on_sigint(signum, frame) -> None:
        if pending:
            raise KeyboardInterrupt
        pending.append(signum)

    if threading.current_thread() is not threading.main_thread():
        yield check
        return
    old = signal.signal(signal.SIGINT, on_sigint)
    try:
        yield check
    finally:
        signal.signal(signal.SIGINT, old)


def _run_lockstep(scenario, recorder, log, fault, check_interrupt: Callable[[], None], strict_handlers) -> RunResult:
    messages: list[str] = []

    def say(text: str) -> None:
        messages.append(text)
        if log is not None:
            log(text)

    record = recorder.write if recorder is not None else None
    fleet = lockstep_fleet(scenario, record, strict_handlers)
    clients = open_clients(scenario, fleet)
    ticks: list[TickRecord] = []
    scene = FormationScene(scenario.formation)
    world_scene = WorldScene(fleet.world) if fleet.world is not None and record is not None else None

    def on_tick(t: TickRecord) -> None:
        ticks.append(t)
        if recorder is not None:
            record_tick(recorder, scene, t)

    formation, sim = scenario.formation, scenario.simulation.sim
    bus = LocalPlanBus(sim.link_loss, vehicle_seed(sim.seed, PLAN_SEED))
    event = recorder.event if recorder is not None else None
    daemon = FormationDaemon(formation, clients, bus=bus, log=say, record=on_tick, event=event)
    frame = LocalTangentPlane(formation.origin)
    root = next(r for r in daemon.runners if r.spec.id == formation.root)
    t_us: list[int] = []
    tracks: dict[int, list[tuple[float, float, float]]] = {v.id: [] for v in formation.vehicles}  # N, E m, yaw rad
    estimate_errors: dict[int, list[tuple[float, float]]] = {v.id: [] for v in formation.vehicles}
    limit_s = formation.duration_s + END_MARGIN_S + 60.0
    gc.collect()
    gc.freeze()  # the models and solvers built above stay: keep the collector off them
    wall0 = time.perf_counter()
    while not daemon.done:
        check_interrupt()
        now_s = fleet.step()
        if world_scene is not None:
            world_scene.record(record)
        if fault is not None:
            fault(now_s, clients, daemon)
        daemon.poll(now_s)
        if fleet.time_us % SAMPLE_PERIOD_US == 0:  # the instants a recording's 50 Hz truth is written at
            t_us.append(fleet.time_us)
            for vid, track in tracks.items():
                tr = fleet.truth(vid)
                track.append((*frame.to_ned(tr.lat_deg, tr.lon_deg, tr.alt_m)[:2], tr.euler_rad[2]))
                estimate_errors[vid].append(_estimate_error(fleet.vehicle(vid)))
        if now_s > limit_s:
            raise RunError(f"the formation did not finish within {limit_s:.0f} s of simulation time: "
                           + "; ".join(f"vehicle {r.spec.id} {r.phase}" for r in daemon.runners))  # fmt: skip
    wall = time.perf_counter() - wall0
    if root.t0_ms is None:
        raise RunError("the mission never started")
    sampled_s = (np.asarray(t_us) - root.t0_ms * 1000) * 1e-6
    t_mission = mission_times(formation.duration_s)  # resampled as from a recording (figures_from_logs)
    track_arrays = {}
    for i, tr in tracks.items():
        a = np.asarray(tr)
        track_arrays[i] = resample_track(t_mission, sampled_s, a[:, 0], a[:, 1], sampled_s, a[:, 2])
    found = figures(formation, t_mission, track_arrays)
    solve = [ms for r in daemon.runners for ms in r.solve_ms]
    return RunResult(
        scenario, found.followers, fleet.time_s, wall, fleet.stream_sha256, solve,
        sum(r.solve_failures for r in daemon.runners), messages, ticks,
        {i: _resampled(t_mission, sampled_s, np.asarray(e)) for i, e in estimate_errors.items()}, t_mission,
        track_arrays,
        found.slots, found.separation, root.t0_ms / 1000,
    )  # fmt: skip


def record_tick(recorder: RunRecorder | McapRecorder, scene: FormationScene, tick: TickRecord) -> None:
    """One agent tick into the log, and the Foxglove scene it moves (the slots, the path once)."""
    recorder.formation(tick.time_us, tick.vehicle, tick.__dict__)
    update = scene.on_tick(tick)
    if update is not None:
        recorder.scene(tick.time_us, update)


def _resampled(t_s: np.ndarray, sampled_s: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Each column of values (taken at sampled_s) at the times t_s, linear between samples."""
    return np.column_stack([np.interp(t_s, sampled_s, values[:, k]) for k in range(values.shape[1])])


def _estimate_error(vehicle: SimVehicle | None) -> tuple[float, float]:
    """The vehicle's position estimate minus its true position, north and east (m), in its own local frame
    (NaN when an external controller flies it: its estimate is not ours to read)."""
    est = vehicle.estimate if vehicle is not None else None
    if est is None or not est.position_valid:
        return (np.nan, np.nan)
    truth = vehicle.truth_local()
    return (est.position_ned_m[0] - truth[0], est.position_ned_m[1] - truth[1])


def table2(formation: FormationSpec, t_s: np.ndarray, tracks: dict[int, np.ndarray]) -> list[FollowerResult]:
    """Table 2 rows for every vehicle of the formation, over the mission and per phase; V1 against V0.

    tracks: per vehicle, true (north m, east m, yaw rad) at each t_s.
    """
    pairs = [Pair(v.id, v.leader, v.offset_m) for v in formation.order()]
    reference = np.asarray([formation.reference.sample(t)[0][:2] for t in t_s])
    return follower_errors(
        pairs,
        formation.reference.phases(),
        t_s,
        tracks,
        reference,
        formation.duration_s,
        follower_frame=getattr(formation.law.settings, "follower_frame", False),
    )


def slot_table(formation: FormationSpec, t_s: np.ndarray, tracks: dict[int, np.ndarray]) -> list[FollowerResult]:
    """Every vehicle against its slot in the formation's frame (V0 + slot, eq. 24 with V0 as leader)."""
    pairs = [Pair(v.id, 0, tuple(-c for c in formation.slot(v.id))) for v in formation.order()]
    reference = np.asarray([formation.reference.sample(t)[0][:2] for t in t_s])
    return follower_errors(pairs, formation.reference.phases(), t_s, tracks, reference, formation.duration_s)


def separation(formation: FormationSpec, t_s: np.ndarray, tracks: dict[int, np.ndarray]) -> Separation:
    """The closest approach of two vehicles, counted against the law's min_separation_m (else the starts' rule)."""
    limit = getattr(formation.law.settings, "min_separation_m", MIN_SEPARATION_M)
    return closest_approach(t_s, tracks, formation.duration_s, limit)


@dataclass
class Figures:
    """A flight's figures from ground truth: Table 2 (each vehicle against its leader), each vehicle against
    its slot in the formation's frame, and the closest approach of two vehicles."""

    followers: list[FollowerResult]
    slots: list[FollowerResult]
    separation: Separation
    tracks: dict[int, np.ndarray] = field(default_factory=dict)  # vehicle id -> true north, east (m), yaw (rad)


def figures(formation: FormationSpec, t_s: np.ndarray, tracks: dict[int, np.ndarray]) -> Figures:
    return Figures(
        table2(formation, t_s, tracks),
        slot_table(formation, t_s, tracks),
        separation(formation, t_s, tracks),
        tracks,
    )


def errors_from_logs(
    scenario: Scenario, fleet_log: str | Path, formation_log: str | Path | None = None, report: list | None = None
) -> list[FollowerResult]:
    """Table 2 of a flight of the scenario from the fleet's recorded truth (figures_from_logs)."""
    return figures_from_logs(scenario, fleet_log, formation_log, report).followers


def fleet_sysids(scenario: Scenario, fleet_log: str | Path) -> dict[int, int]:
    """Each of the scenario's vehicles' sysid in a fleet's recording. A live fleet stands the scenario's vehicles
    on consecutive instances from the first one its metadata records, the lowest id there (`mavfleet sitl
    --scenario ... --first-instance`: logs.ports.vehicle_instance); a lockstep run's vehicles are their ids."""
    ids = sorted(v.id for v in scenario.formation.vehicles)
    first = LogReader(fleet_log).read_metadata().get("mavfleet", {}).get("first_instance")
    if first is None or not str(first).isdigit():
        return {i: i for i in ids}
    return {i: instance_sysid(int(first) + i - ids[0]) for i in ids}


def mission_start_from_logs(
    scenario: Scenario, fleet_log: str | Path, formation_log: str | Path | None, sysids: dict[int, int] | None = None
) -> int:
    """The root vehicle's time (us) at mission time 0: from the daemon's ticks (`formation_log`, which may be the
    fleet's own file, as `mavfleet run --record` writes), or without them from the setpoints the root vehicle
    received (sysids: fleet_sysids, computed when not given)."""
    root = scenario.formation.root
    if formation_log is not None and has_ticks(formation_log, root):
        return mission_start_us(formation_log, root)
    if formation_log is not None and Path(formation_log).resolve() != Path(fleet_log).resolve():
        agents = ", ".join(map(str, logged_vehicles(formation_log, formation_topic))) or "none"
        raise ValueError(f"{formation_log}: no tick of vehicle {root}, the root of {scenario.source}: the daemon's "
                         f"log has ticks of vehicles {agents} (a daemon of another scenario?)")  # fmt: skip
    sysid = (sysids or fleet_sysids(scenario, fleet_log))[root]
    try:
        return mission_start_from_setpoints(fleet_log, sysid)
    except SettingError:  # no setpoint: name the vehicle if the log does not even hold it
        if sysid not in logged_vehicles(fleet_log, state_topic):
            raise missing_vehicle(fleet_log, sysid, f"the root of {scenario.source}, vehicle {root}") from None
        raise


def figures_from_logs(
    scenario: Scenario, fleet_log: str | Path, formation_log: str | Path | None = None, report: list | None = None
) -> Figures:
    """The figures of a flight of the scenario from the fleet's recorded truth.

    Mission time 0 comes from the daemon's ticks (`formation_log`, which may be the fleet's own file,
    as `mavfleet run --record` writes), or without them from the setpoints the root vehicle received.
    A list as `report` receives the ReadReport of the fleet's log (what a cut file lost); a log that
    ends before the mission does gives the figures over the part it holds.
    """
    formation = scenario.formation
    sysids = fleet_sysids(scenario, fleet_log)
    t0_us = mission_start_from_logs(scenario, fleet_log, formation_log, sysids)
    t = mission_times(formation.duration_s)
    frame = LocalTangentPlane(formation.origin)
    tracks = truth_tracks(fleet_log, frame, [v.id for v in formation.vehicles], t0_us, t, report, sysids)
    covered = np.all([np.isfinite(tr[:, 0]) for tr in tracks.values()], axis=0)  # a cut log ends early
    return figures(formation, t[covered], {i: tr[covered] for i, tr in tracks.items()})


def settings(scenario: Scenario) -> Table2Settings:
    """The columns a Table 2 row is printed with: the law's weights and horizon (NaN for a law without them)."""
    m, nan = scenario.formation.law.settings, math.nan
    return Table2Settings(getattr(m, "rho_x", nan), getattr(m, "rho_y", nan), getattr(m, "mu", nan),
                          getattr(m, "horizon", 0), follower_frame=getattr(m, "follower_frame", False))  # fmt: skip


def format_figures(scenario: Scenario, found: Figures, phases: bool | None = None) -> str:
    """Table 2 (per phase for formations of up to PHASES_UP_TO vehicles, unless `phases` says), each vehicle
    against its slot and the closest approach."""
    if phases is None:
        phases = len(found.followers) <= PHASES_UP_TO
    return (
        format_rows(found.followers, settings(scenario), phases)
        + "\n\n" + format_slots(found.slots) + "\n" + found.separation.line()
    )  # fmt: skip


def format_table(result: RunResult, phases: bool | None = None) -> str:
    """A lockstep run's figures (format_figures), its wall time and solver figures."""
    solve = np.median(result.solve_ms) if result.solve_ms else 0.0
    found = Figures(result.followers, result.slots, result.separation)
    mission_s = result.scenario.formation.duration_s
    after_s = result.sim_s - result.mission_start_s - mission_s
    return (
        format_figures(result.scenario, found, phases)
        + f"\n\n{result.sim_s:.0f} s simulated ({result.mission_start_s:.0f} s to boot, fix GPS and arm, the "
        f"{mission_s:.0f} s mission, {after_s:.0f} s to disarm) in {result.wall_s:.1f} s wall ({result.speed:.1f}x), "
        f"{len(result.solve_ms)} MPC solves, median {solve:.3f} ms, {result.solver_failures} solver failures"
    )


def format_slots(slots: list[FollowerResult]) -> str:
    """Each vehicle's error against its slot in the formation's frame, over the whole flight."""
    lines = [f"{'vehicle':>7} {'max|err x|':>10} {'RMS x':>7} {'max|err y|':>10} {'RMS y':>7}   (m, against its slot)"]
    for f in slots:
        w = f.whole
        lines.append(f"{'V' + str(f.vehicle):>7} {w.max_x_m:10.3f} {w.rms_x_m:7.3f} {w.max_y_m:10.3f} {w.rms_y_m:7.3f}")
    return "\n".join(lines)
