"""`mavfleet run`, `mavfleet formation` and `mavfleet sweep`: the formation scenarios from the command line."""

from __future__ import annotations

import argparse
import os

import numpy as np

from mavfleet.autopilot.mavlink.signing import read_key_file
from mavfleet.formation.daemon import TickRecord
from mavfleet.formation.live import run_live
from mavfleet.formation.plans import FLYING
from mavfleet.formation.scenario import (
    Scenario,
    bundled_scenarios,
    load_scenario,
    scenario_metadata,
    scenario_summary,
)
from mavfleet.formation.scene import FormationScene
from mavfleet.logs.recorder import McapRecorder, run_metadata
from mavfleet.tools.formation_run import format_table, record_tick, run_lockstep
from mavfleet.tools.sweep import run_grid


def int_list(text: str) -> list[int]:
    try:
        return [int(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected vehicle ids like 2,3, got {text!r}") from None


def _floats(text: str) -> list[float]:
    try:
        return [float(x) for x in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected numbers like 0.5,1.5, got {text!r}") from None


def _recorder(path: str | None, scenario: Scenario, command: str, force: bool = False) -> McapRecorder | None:
    if path is None:
        return None
    meta = run_metadata(f"mavfleet {command}", scenario_metadata(scenario))
    return McapRecorder(path, meta, scenario.origin, overwrite=force)


# -- mavfleet run --------------------------------------------------------------------------------
def add_run_arguments(ap: argparse.ArgumentParser) -> None:
    ap.add_argument("scenario", nargs="?", help="scenario TOML file, or a shipped scenario's name (see --list)")
    ap.add_argument("--list", action="store_true", help="list the shipped scenarios and exit")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override, e.g. mpc.horizon=10")
    ap.add_argument("--record", default=None, metavar="FILE.mcap", help="record frames, truth, agents and events")
    ap.add_argument("--force", action="store_true", help="let --record overwrite a file that exists")
    ap.add_argument("--quiet", action="store_true", help="print only the results")


def list_scenarios() -> str:
    rows = [f"{name:<12} {scenario_summary(path)}" for name, path in bundled_scenarios().items()]
    return "shipped scenarios (mavfleet run NAME, from any folder):\n" + "\n".join(rows)


def run(args: argparse.Namespace) -> int:
    if args.list:
        print(list_scenarios())
        return 0
    if args.scenario is None:
        raise ValueError("give a scenario file or a shipped scenario's name (mavfleet run --list shows them)")
    scenario = load_scenario(args.scenario, args.set)
    recorder = _recorder(args.record, scenario, "run", args.force)
    try:
        result = run_lockstep(scenario, recorder, log=None if args.quiet else print)
    finally:
        if recorder is not None:
            recorder.close()
    print(format_table(result))
    print(f"message stream sha256 {result.stream_sha256[:16]}")
    return 0


# -- mavfleet formation -------------------------------------------------------------------------
def add_formation_arguments(ap: argparse.ArgumentParser) -> None:
    ap.add_argument("scenario", help="scenario TOML file, or a shipped scenario's name (mavfleet run --list)")
    ap.add_argument("--vehicles", default=None, help="MAVLink URLs of the agents' vehicles, comma separated, "
                    "in the order of --agents (default udpin://0.0.0.0:14540+id-1)")  # fmt: skip
    ap.add_argument("--agents", type=int_list, default=None, help="fly only these vehicle ids (others run elsewhere)")
    ap.add_argument("--plan-port", type=int, default=14900, help="agents in other processes: UDP plan_port + id")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override, e.g. mpc.horizon=10")
    ap.add_argument("--record", default=None, metavar="FILE.mcap", help="record every agent tick")
    ap.add_argument(
        "--signing-key",
        default=None,
        metavar="FILE",
        help="sign with this 32-byte MAVLink 2 key (32 raw bytes or 64 hex characters), as the vehicles",
    )
    ap.add_argument("--force", action="store_true", help="let --record overwrite a file that exists")


def formation(args: argparse.Namespace) -> int:
    scenario = load_scenario(args.scenario, args.set)
    recorder = _recorder(args.record, scenario, "formation", args.force)
    scene = FormationScene(scenario)
    worst: dict[int, list[float]] = {}  # vehicle -> [ticks, max |x|, max |y|] of its estimated error

    def record(t: TickRecord) -> None:
        if recorder is not None:
            record_tick(recorder, scene, t)
        if t.status & FLYING:
            w = worst.setdefault(t.vehicle, [0, 0.0, 0.0])
            w[0] += 1
            w[1], w[2] = max(w[1], abs(t.estimated_error_m[0])), max(w[2], abs(t.estimated_error_m[1]))

    urls = args.vehicles.split(",") if args.vehicles else None
    try:
        key = read_key_file(args.signing_key) if args.signing_key else None
        daemon = run_live(scenario, args.agents, urls, args.plan_port, record, log=lambda s: print(s, flush=True),
                          signing_key=key)  # fmt: skip
    finally:
        if recorder is not None:
            recorder.close()
    for r in daemon.runners:
        if r.spec.leader and r.spec.id in worst:
            n, ex, ey = worst[r.spec.id]
            print(f"vehicle {r.spec.id}: {n} ticks, max |error on the estimates| x {ex:.3f} y {ey:.3f} m, "
                  f"{r.solve_failures} solver failures (ground-truth errors: record the fleet)")  # fmt: skip
    return 0


# -- mavfleet sweep -----------------------------------------------------------------------------
def add_sweep_arguments(ap: argparse.ArgumentParser) -> None:
    ap.add_argument("scenario")
    ap.add_argument("--rho", type=_floats, default=[0.5, 1.5, 3.5, 3.8], help="rho_x = rho_y values")
    ap.add_argument("--mu", type=_floats, default=[0.1, 0.5])
    ap.add_argument("--horizon", type=int_list, default=[10, 20])
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--jobs", type=int, default=os.cpu_count() or 1, help="runs in parallel")
    ap.add_argument(
        "--seeds",
        type=_seeds,
        default=None,
        metavar="1-10",
        help="fly every point for every seed, then print the median and 95th percentile of each figure",
    )


def _seeds(text: str) -> list[int]:
    try:
        out: list[int] = []
        for part in text.split(","):
            a, sep, b = part.partition("-")
            out.extend(range(int(a), int(b) + 1) if sep else [int(a)])
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected seeds like 1-10 or 1,4,7, got {text!r}") from None
    if not out:
        raise argparse.ArgumentTypeError(f"no seeds in {text!r}")
    return out


def sweep(args: argparse.Namespace) -> int:
    base = load_scenario(args.scenario, args.set)
    print(f"{'#':>3} {'rho':>5} {'mu':>5} {'h':>3} {'seed':>5} {'veh':>4} {'max|err x|':>10} {'RMS x':>7} "
          f"{'max|err y|':>10} {'RMS y':>7}   (m, ground truth, eq. 24)", flush=True)  # fmt: skip
    seeds = args.seeds or [base.sim.seed]
    collected: dict[tuple[int, int], list] = {}
    for number, m, seed, rows in run_grid(base, args.rho, args.mu, args.horizon, args.jobs, seeds):
        for f in rows:
            w = f.whole
            figures = (w.max_x_m, w.rms_x_m, w.max_y_m, w.rms_y_m)
            print(
                f"{number:3d} {m.rho_x:5.2f} {m.mu:5.2f} {m.horizon:3d} {seed:5d} {'V' + str(f.vehicle):>4} "
                + " ".join(f"{x:{10 if i % 2 == 0 else 7}.3f}" for i, x in enumerate(figures)),
                flush=True,
            )
            point = collected.setdefault((number, f.vehicle), [m, []])
            point[1].append(figures)
            if len(point[1]) == len(seeds) and len(seeds) > 1:
                a = np.asarray(point[1])
                for label, values in (("med", np.median(a, axis=0)), ("p95", np.percentile(a, 95, axis=0))):
                    print(
                        f"{number:3d} {m.rho_x:5.2f} {m.mu:5.2f} {m.horizon:3d} {label:>5} {'V' + str(f.vehicle):>4} "
                        + " ".join(f"{x:{10 if i % 2 == 0 else 7}.3f}" for i, x in enumerate(values)),
                        flush=True,
                    )
    return 0


COMMANDS = (
    ("run", "fly a formation scenario in lockstep (one process, simulation time)", add_run_arguments, run),
    ("formation", "fly a formation scenario on live MAVLink vehicles", add_formation_arguments, formation),
    ("sweep", "the paper's Table 2/3 grid of rho, mu and horizon, in lockstep", add_sweep_arguments, sweep),
)


def register(sub) -> None:  # argparse subparsers
    for name, help_text, add_arguments, command in COMMANDS:
        p = sub.add_parser(name, help=help_text)
        add_arguments(p)
        p.set_defaults(run=command)
