"""Formations of many vehicles: separation in a head-on swap, and what a formation costs as it grows.

    python -m mavfleet.tools.bench.swarm [--part swap|scale|live|all] [--seeds 1-10] [--jobs 2]

swap (lockstep, seeds): `swap8` flown by the separation-aware ND-MPC and by plain holonomic ND-MPC
on the same seeds. Targets for the separation law: no pair closer than 1.0 m (true positions) on
any seed, and every vehicle within 0.3 m of its slot after the swap (SETTLED_S until the descent);
plain ND-MPC's closest approach is printed beside it (the reason for the law).

scale (lockstep): the paper run, `grid16` and `grid64`, each once, in this order and in one
process; the cost of each is its wall time per vehicle per simulated second. Target: grid16's
and grid64's within 1.2x of the paper run's (the daemon's cost grows linearly with the vehicles).

live (wall clock, 1x): `mavfleet sitl --scenario S` and `mavfleet formation S` in two processes,
for grid16 and for the first 32 vehicles of grid64, both recorded; the figures come from the
recordings' ground truth (`mavfleet logs analyze`). Targets: every agent's period met at the 99th
percentile (its lateness: the age of each velocity setpoint when it reaches its vehicle, from the
telemetry the agent ticked on to the command's arrival, on the vehicle's clock), each vehicle's
RMS against its slot within 1.5x of the same scenario flown in lockstep, and the fleet holding 1x (the
median of its workers' report windows at 0.95x real time or faster; a fleet the host cannot keep at 1x
runs slower, every vehicle together, and says so). Each flight prints what 1x needs of the host: the CPU
time the fleet and the daemon used per simulated second, in cores, with each vehicle's and each agent's
share. A missed flight's recordings are kept (the path is printed) with its three worst vehicles named.

Every part prints its figures beside its target and the same-run baseline; exit 1 on a miss.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import re
import resource
import subprocess
import sys
import tempfile
import time
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from mcap.reader import make_reader

from mavfleet.logs.analysis import IGNORE_X_Y, SET_POSITION_TARGET_LOCAL_NED
from mavfleet.tools.bench.formation import seed_range
from mavfleet.tools.formation_run import RunResult, run_lockstep
from mavfleet.tools.scenario import bundled_scenarios, load_scenario
from mavfleet.tools.sweep import ignore_sigint

MIN_DISTANCE_M = 1.0
SLOT_M = 0.3
SETTLED_S = (20.0, 40.0)  # swap8: the swap is over 10 s after the climb, until the descent starts
SCALE_RATIO = 1.2
LIVE_RATIO = 1.5
LIVE_VEHICLES = 32
HOLDS_SPEED = 0.95  # a live fleet holds 1x when its workers' median report window ran at least this fast
CONNECT_TIMEOUT_S = 120.0  # the daemon starts with the fleet, which builds its vehicles first (slower on a cold cache)


def swap_figures(job: tuple[str, int]) -> tuple[str, int, float, str, float]:
    """One swap8 flight: (law, seed, closest approach m, between whom, the worst slot error after the swap m)."""
    law, seed = job
    r = run_lockstep(load_scenario("swap8", [f'formation.law="{law}"', f"sim.seed={seed}"]))
    worst = 0.0
    for row in r.slots:
        settled = (row.t_s >= SETTLED_S[0]) & (row.t_s <= SETTLED_S[1])
        worst = max(worst, float(np.abs(row.error_ne_m[settled]).max()))
    pair = f"V{r.separation.pair[0]}-V{r.separation.pair[1]}"
    return law, seed, r.separation.distance_m, pair, worst


def swap(seeds: list[int], jobs: int) -> bool:
    laws = ("separation", "holonomic")
    work = [(law, s) for law in laws for s in seeds]
    print(f"swap8, seeds {seeds[0]}-{seeds[-1]}: closest approach (true positions) and the worst slot error "
          f"{SETTLED_S[0]:.0f}-{SETTLED_S[1]:.0f} s")  # fmt: skip
    found: dict[str, list[tuple[float, float]]] = {law: [] for law in laws}
    with mp.get_context("spawn").Pool(max(1, min(jobs, len(work))), initializer=ignore_sigint) as pool:
        for law, seed, distance, pair, worst in pool.imap(swap_figures, work):
            found[law].append((distance, worst))
            print(f"  {law:>10} seed {seed:>2}: closest {distance:.3f} m ({pair}), slot error after the swap "
                  f"{worst:.3f} m", flush=True)  # fmt: skip
    kept, plain = np.asarray(found["separation"]), np.asarray(found["holonomic"])
    ok_distance = kept[:, 0].min() > MIN_DISTANCE_M
    ok_slot = kept[:, 1].max() <= SLOT_M
    print(f"separation law: closest over the seeds {kept[:, 0].min():.3f} m (median {np.median(kept[:, 0]):.3f}), "
          f"target > {MIN_DISTANCE_M} m: {'met' if ok_distance else 'MISSED'}; plain holonomic ND-MPC (baseline): "
          f"closest {plain[:, 0].min():.3f} m (median {np.median(plain[:, 0]):.3f})")  # fmt: skip
    print(f"separation law: worst slot error after the swap {kept[:, 1].max():.3f} m, target <= {SLOT_M} m: "
          f"{'met' if ok_slot else 'MISSED'} (plain: {plain[:, 1].max():.3f} m)")  # fmt: skip
    return bool(ok_distance and ok_slot)


def cost(result: RunResult) -> float:
    """Wall seconds per vehicle per simulated second."""
    return result.wall_s / (len(result.scenario.formation.vehicles) * result.sim_s)


def scale() -> bool:
    base = run_lockstep(load_scenario("paper"))
    print(f"paper (baseline): {len(base.scenario.formation.vehicles)} vehicles, {base.sim_s:.0f} s simulated in "
          f"{base.wall_s:.1f} s: {cost(base) * 1e3:.2f} ms per vehicle per simulated s", flush=True)  # fmt: skip
    ok = True
    for name in ("grid16", "grid64"):
        r = run_lockstep(load_scenario(name))
        ratio = cost(r) / cost(base)
        met = ratio <= SCALE_RATIO
        ok &= met
        worst = max(max(f.whole.rms_x_m, f.whole.rms_y_m) for f in r.slots)
        print(f"{name}: {len(r.scenario.formation.vehicles)} vehicles, {r.sim_s:.0f} s simulated in {r.wall_s:.1f} s "
              f"({r.speed:.2f}x): {cost(r) * 1e3:.2f} ms per vehicle per simulated s, {ratio:.2f}x the paper's, "
              f"target <= {SCALE_RATIO}x: {'met' if met else 'MISSED'}; worst slot RMS {worst:.3f} m, "
              f"{r.solver_failures} solver failures, {r.separation.line()}", flush=True)  # fmt: skip
    return ok


def first_vehicles(name: str, count: int, folder: Path) -> Path:
    """A shipped scenario with only its first `count` vehicles, written to `folder`."""
    text = bundled_scenarios()[name].read_text()
    head, *rows = text.split("[[vehicle]]")
    last = rows[-1].split("\n[", 1)
    rows[-1] = last[0]
    tail = "\n[" + last[1]
    path = folder / f"{name}_first{count}.toml"
    head = head.replace(f'name = "{name}"', f'name = "{name}, its first {count}"', 1)
    path.write_text(head + "".join("[[vehicle]]" + r for r in rows[:count]) + tail)
    tomllib.loads(path.read_text())
    return path


def mavfleet(*args: str) -> list[str]:
    return [sys.executable, "-m", "mavfleet.tools.cli", *args]


def setpoint_latency_ms(fleet_log: Path, vehicles: list[int], t0_us: int, t1_us: int) -> np.ndarray:
    """Each velocity setpoint's age when it reached its vehicle (ms) during the mission: its arrival on the
    vehicle's clock less the vehicle time it carries, that of the telemetry the agent ticked on (the daemon
    stamps its setpoints so). An agent meets its period when this stays below it."""
    from pymavlink.dialects.v20 import common as mavlink

    from mavfleet.logs.frame_decoder import parse_buffer
    from mavfleet.logs.mavlink_frames import split_frames
    from mavfleet.logs.reader import read_messages

    parser = mavlink.MAVLink(None)
    parser.robust_parsing = True
    prefixes = tuple(f"/vehicle{v}/mavlink/" for v in vehicles)
    ages = []
    for m in read_messages(fleet_log, topics=lambda t: t.startswith(prefixes) and t.endswith("/in")):
        if not t0_us * 1000 <= m.log_time_ns <= t1_us * 1000:
            continue
        for frame in split_frames(m.data):
            if frame.msgid != SET_POSITION_TARGET_LOCAL_NED:
                continue
            for msg in parse_buffer(frame.data, parser):
                if msg.get_type() == "SET_POSITION_TARGET_LOCAL_NED" and msg.type_mask & IGNORE_X_Y == IGNORE_X_Y:
                    ages.append(m.log_time_ns * 1e-6 - msg.time_boot_ms)
    return np.asarray(ages)


@dataclass
class LiveFlight:
    """One live flight's figures, and what it cost the host."""

    ages_ms: np.ndarray  # every velocity setpoint's age at its vehicle (ms)
    rms_m: dict[int, float]  # each vehicle's slot RMS, the worse axis (m)
    wall_s: float  # the whole flight, the fleet's start to its stop (s)
    said: str  # what the daemon printed
    fleet_cpu_s: float  # CPU time of `mavfleet sitl`, its workers and recorder, their start-up included (s)
    daemon_cpu_s: float  # CPU time of `mavfleet formation`, its start-up included (s)
    sim_s: float  # the simulated time the fleet ran (its recording's last message, s)

    def cores_at_1x(self) -> float:
        """The cores the fleet and the daemon together keep busy per simulated second: what 1x needs."""
        return (self.fleet_cpu_s + self.daemon_cpu_s) / self.sim_s


def children_cpu_s() -> float:
    """User and system CPU time of this process's waited-for children and theirs (s)."""
    used = resource.getrusage(resource.RUSAGE_CHILDREN)
    return used.ru_utime + used.ru_stime


def live_flight(scenario: str, folder: Path) -> LiveFlight:
    """Fly `scenario` live at 1x and measure what it cost. What the fleet printed is kept in the folder
    (sitl.txt) beside the recordings."""
    from mavfleet.logs.analysis import mission_start_us
    from mavfleet.tools.formation_run import figures_from_logs

    fleet_log, formation_log = folder / "fleet.mcap", folder / "formation.mcap"
    for f in (fleet_log, formation_log):
        f.unlink(missing_ok=True)
    t0, cpu0 = time.perf_counter(), children_cpu_s()
    with open(folder / "sitl.txt", "w") as said_by_fleet:
        sitl = subprocess.Popen(mavfleet("sitl", "--scenario", scenario, "--record", str(fleet_log)),
                                stdout=said_by_fleet, stderr=subprocess.STDOUT, text=True)  # fmt: skip
        try:
            done = subprocess.run(mavfleet("formation", scenario, "--record", str(formation_log),
                                           "--connect-timeout", str(CONNECT_TIMEOUT_S)),
                                  capture_output=True, text=True, timeout=1800)  # fmt: skip
            cpu1 = children_cpu_s()  # the daemon's: the fleet is not waited for yet
        finally:
            sitl.terminate()
            sitl.wait(timeout=60)
    wall, cpu2 = time.perf_counter() - t0, children_cpu_s()
    if done.returncode != 0:
        raise RuntimeError(f"mavfleet formation {scenario} failed: {done.stdout[-2000:]} {done.stderr[-2000:]}")
    loaded = load_scenario(scenario)
    start_us = mission_start_us(formation_log, loaded.formation.root)
    end_us = start_us + round(loaded.formation.duration_s * 1e6)
    ages = setpoint_latency_ms(fleet_log, [v.id for v in loaded.formation.vehicles], start_us, end_us)
    found = figures_from_logs(loaded, fleet_log, formation_log)
    rms = {f.vehicle: max(f.whole.rms_x_m, f.whole.rms_y_m) for f in found.slots}
    with open(fleet_log, "rb") as f:
        sim_s = make_reader(f).get_summary().statistics.message_end_time * 1e-9
    return LiveFlight(ages, rms, wall, done.stdout, cpu2 - cpu1, cpu1 - cpu0, sim_s)


def fleet_speeds(said_by_fleet: str) -> np.ndarray:
    """The speed (times real time) of every worker's report window, from what `mavfleet sitl` printed."""
    return np.asarray([float(m) for m in re.findall(r"^\[worker \d+\] .*?: ([\d.]+)x real time", said_by_fleet, re.M)])


EVENTS = ("lost", "left OFFBOARD", "holding", "law ", "disarmed during")  # what a failed flight's daemon said


def keep(folder: Path, name: str) -> Path:
    """The missed flight's recordings (fleet.mcap, formation.mcap) and what the fleet said (sitl.txt), moved out
    of the temporary folder to study."""
    kept = Path(tempfile.mkdtemp(prefix=f"mavfleet-swarm-{name.split(',')[0]}-"))
    for log in ("fleet.mcap", "formation.mcap", "sitl.txt"):
        (folder / log).rename(kept / log)
    return kept


def live() -> bool:
    ok = True
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        for scenario in (str(bundled_scenarios()["grid16"]), str(first_vehicles("grid64", LIVE_VEHICLES, folder))):
            loaded = load_scenario(scenario)
            n, period_ms = len(loaded.formation.vehicles), getattr(loaded.formation.law.settings, "ts_s", 0.1) * 1e3
            lockstep = run_lockstep(loaded)
            base = {f.vehicle: max(f.whole.rms_x_m, f.whole.rms_y_m) for f in lockstep.slots}
            try:
                flight = live_flight(scenario, folder)
            except RuntimeError as exc:  # the daemon lost vehicles, or failed: no figure, a miss
                ok = False
                print(f"{loaded.name} live, {n} vehicles: MISSED, {exc}")
                print(f"  its recordings are kept: {keep(folder, loaded.name)}", flush=True)
                continue
            ages, rms, wall, said = flight.ages_ms, flight.rms_m, flight.wall_s, flight.said
            p50, p99, worst = np.median(ages), np.percentile(ages, 99), ages.max()
            ratio = max(rms[v] / base[v] for v in base)
            speeds = fleet_speeds((folder / "sitl.txt").read_text())
            speed = float(np.median(speeds)) if len(speeds) else 0.0
            met_period, met_error, met_speed = p99 < period_ms, ratio <= LIVE_RATIO, speed >= HOLDS_SPEED
            ok &= met_period and met_error and met_speed
            print(f"{loaded.name} live: the fleet ran at {speed:.2f}x real time (median of {len(speeds)} worker "
                  f"reports; slowest {speeds.min() if len(speeds) else 0.0:.2f}x), holds 1x (median >= "
                  f"{HOLDS_SPEED}x): {'met' if met_speed else 'MISSED'}")  # fmt: skip
            cores, per_vehicle = flight.cores_at_1x(), flight.fleet_cpu_s / (n * flight.sim_s)
            print(f"  what 1x needs: {cores:.2f} cores of this host's {os.cpu_count()} ({flight.fleet_cpu_s:.0f} s CPU "
                  f"for the fleet, {flight.daemon_cpu_s:.0f} s for the daemon, over {flight.sim_s:.0f} s simulated): "
                  f"{per_vehicle * 1e3:.0f} ms CPU per vehicle and {flight.daemon_cpu_s / (n * flight.sim_s) * 1e3:.0f}"
                  f" ms per agent per simulated second")  # fmt: skip
            print(f"{loaded.name} live, {n} vehicles ({wall:.0f} s wall for {loaded.formation.duration_s:.0f} s of "
                  f"mission): {len(ages)} setpoints, their age at the vehicle (the agents' lateness) p50 {p50:.1f} "
                  f"ms, p99 {p99:.1f} ms, worst {worst:.1f} ms; period "
                  f"{period_ms:.0f} ms met at p99: {'met' if met_period else 'MISSED'}; slot RMS worst "
                  f"{max(rms.values()):.3f} m live against {max(base.values()):.3f} m in lockstep (baseline), "
                  f"worst vehicle {ratio:.2f}x, target <= {LIVE_RATIO}x: {'met' if met_error else 'MISSED'}",
                  flush=True)  # fmt: skip
            if not (met_period and met_error and met_speed):
                events = [line for line in said.splitlines() if any(e in line for e in EVENTS)]
                print("  the daemon said:", *events[:20], sep="\n    ")
                worst3 = sorted(rms, key=lambda v: rms[v] / base[v], reverse=True)[:3]
                print("  worst vehicles:", ", ".join(f"{v}: {rms[v]:.3f} m ({rms[v] / base[v]:.1f}x)" for v in worst3))
                print(f"  its recordings are kept: {keep(folder, loaded.name)}", flush=True)
    return ok


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m mavfleet.tools.bench.swarm", description=__doc__.split("\n")[0])
    ap.add_argument("--part", choices=("swap", "scale", "live", "all"), default="all")
    ap.add_argument("--seeds", type=seed_range, default=seed_range("1-10"))
    ap.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    args = ap.parse_args(argv)
    ok = True
    if args.part in ("swap", "all"):
        ok &= swap(args.seeds, args.jobs)
    if args.part in ("scale", "all"):
        ok &= scale()
    if args.part in ("live", "all"):
        ok &= live()
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
