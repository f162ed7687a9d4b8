"""Closed-loop formation figures over seeds, in lockstep: the paper mission and its disturbed twin.

    python -m mavfleet.tools.bench.formation [--seeds 1-10] [--jobs 2] [--scenario paper|paper_disturbed] [--set K=V]
    python -m mavfleet.tools.bench.formation --laws holonomic,unicycle,separation,consensus
    python -m mavfleet.tools.bench.formation --identification

For every seed it flies the scenario and prints each vehicle's Table 2 figures (ground truth,
eq. 24) beside its estimate floor: the RMS of the difference between the two vehicles'
position-estimate errors (V1's own against V0), the part of the error that no controller acting
on the vehicles' estimates can remove. Where the scenario kicks V1, it also prints, for the 5 s
after the kick, V1's peak deviation from V0 and V2's peak error against V1 (V2 follows the real
V1 if the second is well below the first), and the least peak error any follower limited to the
scenario's a_max (eq. 17), reacting one agent period late, could keep (`reach_bound`). Then the median and
95th percentile over the seeds against the targets:

    paper            95th percentile of V2's max <= 0.12 m and RMS <= 0.03 m per axis
    paper_disturbed  V2's max <= 0.25 m and RMS <= 0.05 m (95th percentile), and during the kick
                     V2's peak error against V1 <= half of V1's peak deviation from V0 (every seed)

With --laws, each law flies the scenario over the seeds (`formation.law`), and each prints its
Table 2 rows (median and 95th percentile over the seeds) beside the first law's; the target is that
every law flies every seed to the end with no solver failure (and the first law's targets above).

With --identification: the paper mission (the default vehicle: the baseline), then `paper_slow_v2`
(V2's velocity loop about twice as slow) with the fixed lag and with each vehicle's response identified
(mpc.identify_response); the target is V2's 95th-percentile RMS (the worse axis) with identification
within IDENTIFIED_RATIO of the default vehicle's.

Exits 1 when a target is missed.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import sys

import numpy as np

from mavfleet.tools.formation_run import RunResult, run_lockstep
from mavfleet.tools.scenario import load_scenario
from mavfleet.tools.sweep import ignore_sigint

TARGETS = {"paper": (0.12, 0.03), "paper_disturbed": (0.25, 0.05)}  # V2 (max, RMS) m, 95th percentile
KICK_RATIO = 0.5
KICK_WINDOW_S = 5.0
KICK_ONSET_M_S2 = 10.0  # a 3 N s kick over 0.1 s gives the 1.4 kg V1 ~21 m/s^2; its own flight stays below 5
FIGURES = ("max_x", "max_y", "rms_x", "rms_y", "floor_x", "floor_y")
IDENTIFIED_RATIO = 1.25


def seed_range(text: str) -> list[int]:
    """'1-10' or '1,3,5' -> seeds."""
    out: list[int] = []
    for part in text.split(","):
        a, sep, b = part.partition("-")
        out.extend(range(int(a), int(b) + 1) if sep else [int(a)])
    return out


def fly(job: tuple[str, list[str], int]) -> tuple[int, dict[int, dict[str, float]]]:
    """One seed's figures per vehicle; key 0: the kick's figures, key -1: the run's solver failures."""
    scenario_name, overrides, seed = job
    scenario = load_scenario(scenario_name, [*overrides, f"sim.seed={seed}"])
    result = run_lockstep(scenario)
    rows: dict[int, dict[str, float]] = {-1: {"solver_failures": float(result.solver_failures)}}
    for f in result.followers:
        fx, fy = result.estimate_floor(f)
        w = f.whole
        rows[f.vehicle] = dict(zip(FIGURES, (w.max_x_m, w.max_y_m, w.rms_x_m, w.rms_y_m, fx, fy), strict=True))
    kicks = [d for d in scenario.simulation.disturbances if d.vehicle == 1]
    if kicks:
        rows[0] = kick_figures(result, kicks[0].start_s)
    return seed, rows


def kick_figures(result: RunResult, armed_after_s: float) -> dict[str, float]:
    """V1's peak deviation from V0 and V2's peak error against V1 in the KICK_WINDOW_S after the kick.

    The kick is timed from V1's arming; the mission started at the first sample after it, so the
    window opens a second early to be sure to hold it.
    """
    v1, v2 = result.followers[0], result.followers[1]
    t = v1.t_s
    window = (t >= armed_after_s - 1.0) & (t <= armed_after_s + KICK_WINDOW_S)
    dev1 = float(np.linalg.norm(v1.error_ne_m[window], axis=1).max())
    err2 = float(np.linalg.norm(v2.error_ne_m[window], axis=1).max())
    # where V2 would be had V1 not moved: V0 less both offsets; how far the kick took V2 from there
    reference = np.asarray([result.scenario.formation.reference.sample(s)[0][:2] for s in t[window]])
    nominal = reference - np.asarray(result.scenario.formation.vehicle(2).offset_m)
    dev2 = float(np.linalg.norm(nominal - result.tracks[2][window, :2], axis=1).max())
    rest = ~window & (t >= 0) & (t <= result.scenario.formation.duration_s)  # the mission without the kick's window
    rms_rest = np.sqrt(np.mean(v2.error_ne_m[rest] ** 2, axis=0))
    mpc = result.scenario.formation.law.settings
    bound = reach_bound(t[window], v1.error_ne_m[window], mpc.a_max_m_s2, mpc.ts_s)
    return {"v1_peak": dev1, "v2_peak": err2, "ratio": err2 / dev1, "v2_followed": dev2 / dev1,
            "v2_rms_rest": float(rms_rest.max()), "bound_peak": bound, "bound_ratio": bound / dev1}  # fmt: skip


def reach_bound(t_s: np.ndarray, deviation_ne_m: np.ndarray, a_max_m_s2: float, latency_s: float) -> float:
    """The least peak error (m) any follower could keep against the kicked leader.

    The follower is at rest in its slot when the kick starts and learns of it `latency_s` later
    (one agent period); from then on, at `a_max_m_s2` (eq. 17), it can be at most
    a (t - t_kick - latency)^2 / 2 from its slot, so its error is at least the leader's deviation
    less that. The kick starts 20 ms (one sample) before the leader's acceleration first exceeds
    KICK_ONSET_M_S2, which gives the follower the benefit of the doubt.
    """
    v = np.gradient(deviation_ne_m, t_s, axis=0)
    a = np.linalg.norm(np.gradient(v, t_s, axis=0), axis=1)
    i = int(np.argmax(a > KICK_ONSET_M_S2))
    onset = t_s[i] - 0.02
    dev = np.linalg.norm(deviation_ne_m - deviation_ne_m[max(i - 2, 0)], axis=1)
    reach = 0.5 * a_max_m_s2 * np.clip(t_s - onset - latency_s, 0.0, None) ** 2
    return float(np.max(dev - reach))


def campaign(scenario: str, overrides: list[str], seeds: list[int], jobs: int) -> dict[int, dict[int, dict]]:
    """Every seed flown, its rows printed as they come: seed -> fly()'s rows."""
    results: dict[int, dict[int, dict[str, float]]] = {}
    head = "  ".join(f"{f:>7}" for f in FIGURES)
    print(f"{scenario} {' '.join(overrides)}: {len(seeds)} seeds, errors in m (ground truth, eq. 24)")
    print(f"{'seed':>4} {'veh':>4}  {head}", flush=True)
    work = [(scenario, overrides, s) for s in seeds]
    with mp.get_context("spawn").Pool(max(1, min(jobs, len(work))), initializer=ignore_sigint) as pool:
        for seed, rows in pool.imap(fly, work):
            results[seed] = rows
            for vid, r in rows.items():
                if vid > 0:
                    print(f"{seed:>4} {'V' + str(vid):>4}  " + "  ".join(f"{r[f]:7.3f}" for f in FIGURES), flush=True)
            if 0 in rows:
                k = rows[0]
                print(f"{seed:>4} kick: V1 peak deviation from V0 {k['v1_peak']:.3f} m, V2 peak error against V1 "
                      f"{k['v2_peak']:.3f} m, ratio {k['ratio']:.2f}; V2 went {k['v2_followed']:.0%} of V1's way; "
                      f"V2 RMS outside the kick's window {k['v2_rms_rest']:.3f} m; the best any follower "
                      f"at a_max could do: peak {k['bound_peak']:.3f} m, ratio {k['bound_ratio']:.2f}",
                      flush=True)  # fmt: skip
    return results


def seed_statistics(results: dict[int, dict[int, dict]], vid: int) -> tuple[np.ndarray, np.ndarray]:
    """A vehicle's FIGURES over the seeds: (median, 95th percentile)."""
    table = np.asarray([[results[s][vid][f] for f in FIGURES] for s in sorted(results)])
    return np.median(table, axis=0), np.percentile(table, 95, axis=0)


def compare_laws(args: argparse.Namespace) -> int:
    """Each law over the seeds; its Table 2 rows beside the first law's."""
    laws = args.laws.split(",")
    by_law = {law: campaign(args.scenario, [*args.set, f'formation.law="{law}"'], args.seeds, args.jobs)
              for law in laws}  # fmt: skip
    ok = True
    print(f"\n{args.scenario}, seeds {args.seeds[0]}-{args.seeds[-1]}: each law's Table 2 rows (m, ground truth)")
    print(f"{'law':>11} {'veh':>4} {'stat':>4}  " + "  ".join(f"{f:>7}" for f in FIGURES[:4]) + "  solver failures")
    vehicles = sorted(v for v in next(iter(by_law[laws[0]].values())) if v > 0)
    for vid in vehicles:
        for law in laws:
            median, p95 = seed_statistics(by_law[law], vid)
            failures = sum(rows[-1]["solver_failures"] for rows in by_law[law].values())
            for name, row in (("med", median), ("p95", p95)):
                print(f"{law:>11} {'V' + str(vid):>4} {name:>4}  " + "  ".join(f"{x:7.3f}" for x in row[:4])
                      + (f"  {failures:.0f}" if name == "med" else ""))  # fmt: skip
    for law in laws:
        failures = sum(rows[-1]["solver_failures"] for rows in by_law[law].values())
        met = failures == 0
        ok &= met
        print(f"{law}: {len(by_law[law])} of {len(args.seeds)} seeds flown to the end, {failures:.0f} solver "
              f"failures, target 0: {'met' if met else 'MISSED'}")  # fmt: skip
    return 0 if ok else 1


def compare_identification(args: argparse.Namespace) -> int:
    """V2's RMS: the default vehicle, then the slow one with the fixed lag and with its response identified."""
    flights = {
        "default vehicle (paper)": ("paper", []),
        "slow V2, fixed lag": ("paper_slow_v2", ["mpc.identify_response=false"]),
        "slow V2, identified": ("paper_slow_v2", ["mpc.identify_response=true"]),
    }
    p95_rms = {}
    for name, (scenario, overrides) in flights.items():
        results = campaign(scenario, [*args.set, *overrides], args.seeds, args.jobs)
        median, p95 = seed_statistics(results, 2)
        p95_rms[name] = max(p95[2], p95[3])
        print(f"{name}: V2 RMS median x {median[2]:.4f} y {median[3]:.4f} m, p95 x {p95[2]:.4f} y {p95[3]:.4f} m")
    base, fixed, identified = p95_rms.values()
    met = identified <= IDENTIFIED_RATIO * base
    print(f"V2 p95 RMS (worse axis): default vehicle {base:.4f} m (baseline); slow V2 with the fixed lag {fixed:.4f} m "
          f"({fixed / base:.2f}x), identified {identified:.4f} m ({identified / base:.2f}x), target <= "
          f"{IDENTIFIED_RATIO}x: {'met' if met else 'MISSED'}")  # fmt: skip
    return 0 if met else 1


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m mavfleet.tools.bench.formation", description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=seed_range, default=seed_range("1-10"))
    ap.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--scenario", default="paper")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--laws", default="", metavar="LAW,LAW", help="fly each law (formation.law) and compare them")
    ap.add_argument("--identification", action="store_true", help="the slow V2 with and without identification")
    args = ap.parse_args(argv)
    if args.laws:
        return compare_laws(args)
    if args.identification:
        return compare_identification(args)
    results = campaign(args.scenario, args.set, args.seeds, args.jobs)
    ok = True
    target_max, target_rms = TARGETS.get(args.scenario, TARGETS["paper"])
    for vid in sorted(v for v in next(iter(results.values())) if v > 0):
        median, p95 = seed_statistics(results, vid)
        print(f"{'med':>4} {'V' + str(vid):>4}  " + "  ".join(f"{x:7.3f}" for x in median))
        print(f"{'p95':>4} {'V' + str(vid):>4}  " + "  ".join(f"{x:7.3f}" for x in p95))
        if vid == 2:
            checks = [
                ("p95 max x", p95[0], target_max),
                ("p95 max y", p95[1], target_max),
                ("p95 RMS x", p95[2], target_rms),
                ("p95 RMS y", p95[3], target_rms),
            ]
            for name, value, target in checks:
                met = value <= target
                ok &= met
                print(f"V2 {name}: {value:.4f} m, target <= {target:.2f} m: {'met' if met else 'MISSED'}")
            print(f"V2 estimate floor (p95): x {p95[4]:.3f} y {p95[5]:.3f} m")
    if all(0 in rows for rows in results.values()):
        worst = max(rows[0]["ratio"] for rows in results.values())
        met = worst <= KICK_RATIO
        ok &= met
        print(f"kick: worst V2 peak / V1 peak {worst:.2f}, target <= {KICK_RATIO}: {'met' if met else 'MISSED'}")
        best = min(rows[0]["bound_ratio"] for rows in results.values())
        floor = min(rows[0]["bound_peak"] for rows in results.values())
        print(f"kick: a follower limited to a_max with one period's latency gets at best ratio {best:.2f} "
              f"and peak {floor:.3f} m (every seed); below the target it is out of reach for any law")  # fmt: skip
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
