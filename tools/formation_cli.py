"""`mavfleet run`, `mavfleet formation` and `mavfleet sweep`: the formation scenarios from the command line."""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from dataclasses import replace
from pathlib import Path

from mavfleet.autopilot.mavlink.signing import read_key_file
from mavfleet.formation.daemon import CONNECT_TIMEOUT_S, FormationError, TickRecord
from mavfleet.formation.live import run_live
from mavfleet.formation.plans import FLYING
from mavfleet.formation.scene import FormationScene
from mavfleet.tools import sweep_plot, sweep_results
from mavfleet.tools.cli_types import add_foxglove_option
from mavfleet.tools.formation_run import format_table, open_recorder, record_tick, run_lockstep
from mavfleet.tools.scenario import (
    Scenario,
    bundled_scenarios,
    load_scenario,
    scenario_summary,
)
from mavfleet.tools.sitl_cli import add_strict_handlers_option
from mavfleet.tools.sweep import (
    FIGURES,
    PAPER_GRID,
    Axis,
    default_jobs,
    fingerprint,
    parse_axis,
    parse_seeds,
    plan,
    results_path,
    run_campaign,
)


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


# -- mavfleet run --------------------------------------------------------------------------------
def add_run_arguments(ap: argparse.ArgumentParser) -> None:
    ap.add_argument("scenario", nargs="?", help="scenario TOML file, or a shipped scenario's name (see --list)")
    ap.add_argument("--list", action="store_true", help="list the shipped scenarios and exit")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override, e.g. mpc.horizon=10")
    ap.add_argument("--record", default=None, metavar="FILE.mcap", help="record frames, truth, agents and events")
    ap.add_argument("--force", action="store_true", help="let --record overwrite a file that exists")
    add_foxglove_option(ap)
    ap.add_argument("--quiet", action="store_true",
                    help="print the results only (Table 2, the slots, the run's summary), not the flight's "
                    "progress")  # fmt: skip
    add_strict_handlers_option(ap)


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
    recorder = open_recorder(args.record, scenario, "run", args.force, args.foxglove, print)
    try:
        result = run_lockstep(
            scenario, recorder, log=None if args.quiet else print, strict_handlers=args.strict_handlers
        )
    except BaseException:
        say_failure(close_recording(recorder), "run")
        raise
    failure = close_recording(recorder)
    if recorder is not None and recorder.live_stats is not None:
        print(recorder.live_stats.line())
    print(format_table(result))
    print(f"message stream sha256 {result.stream_sha256[:16]} (every MAVLink byte the vehicles and the daemon "
          "exchanged: the same scenario and seed give the same digest, bit for bit)")  # fmt: skip
    return say_failure(failure, "run")


RECORDING_FAILED = 1  # the exit status of a flight whose recording could not be written whole (a full disk)


def close_recording(recorder) -> str | None:
    """Close a run's recording (None: there is none); why it could not be written whole, or None."""
    if recorder is None:
        return None
    try:
        recorder.close()
    except OSError as exc:
        return str(exc)
    return None


def say_failure(failure: str | None, command: str) -> int:
    """A recording's failure as the command's last line on stderr; the exit status it gives (0 for none)."""
    if failure is None:
        return 0
    print(f"mavfleet {command}: {failure}", file=sys.stderr)
    return RECORDING_FAILED


# -- mavfleet formation -------------------------------------------------------------------------
def add_formation_arguments(ap: argparse.ArgumentParser) -> None:
    ap.add_argument("scenario", help="scenario TOML file, or a shipped scenario's name (mavfleet run --list)")
    ap.add_argument("--vehicles", default=None, help="MAVLink URLs of the agents' vehicles, comma separated, "
                    "in the order of --agents (default udpin://0.0.0.0:14540+id-1; 24550 for id 11)")  # fmt: skip
    ap.add_argument("--agents", type=int_list, default=None, help="fly only these vehicle ids (others run elsewhere)")
    ap.add_argument("--first-instance", type=int, default=0, metavar="N",
                    help="the fleet's --first-instance: vehicle id k is its instance N + k - 1, sysid N + k, on API "
                    "port 14540 + N + k - 1 (default 0)")  # fmt: skip
    ap.add_argument("--plan-port", type=int, default=14900, help="agents in other processes: UDP plan_port + id")
    ap.add_argument("--connect-timeout", type=float, default=CONNECT_TIMEOUT_S, metavar="S",
                    help=f"give up on a vehicle silent for S seconds (default {CONNECT_TIMEOUT_S:g})")  # fmt: skip
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override, e.g. mpc.horizon=10")
    ap.add_argument("--record", default=None, metavar="FILE.mcap", help="record every agent tick")
    ap.add_argument(
        "--signing-key",
        default=None,
        metavar="FILE",
        help="sign with this 32-byte MAVLink 2 key (32 raw bytes or 64 hex characters), as the vehicles",
    )
    ap.add_argument("--force", action="store_true", help="let --record overwrite a file that exists")
    add_foxglove_option(ap)


def _check_seconds(option: str, value: float) -> None:
    """A timeout option's value (s): refused unless a positive, finite number."""
    if not 0 < value < math.inf:
        raise ValueError(f"{option} {value:g}: must be a positive number of seconds")


def _check_agents(scenario: Scenario, agents: list[int] | None, urls: list[str] | None) -> None:
    """--agents names vehicles of the scenario; --vehicles gives one URL for each of them."""
    everyone = [v.id for v in scenario.formation.vehicles]
    for a in agents or ():
        if a not in everyone:
            raise FormationError(f"--agents: no vehicle {a} in {scenario.source} (ids {everyone})")
    count = len(agents or everyone)
    if urls is not None and len(urls) != count:
        raise FormationError(f"--vehicles gives {len(urls)} URLs for {count} agents ({agents or everyone})")


def formation(args: argparse.Namespace) -> int:
    _check_seconds("--connect-timeout", args.connect_timeout)
    scenario = load_scenario(args.scenario, args.set)
    recorder = open_recorder(args.record, scenario, "formation", args.force, args.foxglove, print, batch_records=1)
    scene = FormationScene(scenario.formation)
    worst: dict[int, list[float]] = {}  # vehicle -> [ticks, max |x|, max |y|] of its estimated error

    def record(t: TickRecord) -> None:
        if recorder is not None:
            record_tick(recorder, scene, t)
        if t.status & FLYING:
            w = worst.setdefault(t.vehicle, [0, 0.0, 0.0])
            w[0] += 1
            w[1], w[2] = max(w[1], abs(t.estimated_error_m[0])), max(w[2], abs(t.estimated_error_m[1]))

    urls = args.vehicles.split(",") if args.vehicles else None
    _check_agents(scenario, args.agents, urls)
    try:
        key = read_key_file(args.signing_key) if args.signing_key else None
        daemon = run_live(scenario.formation, args.agents, urls, args.plan_port, record,
                          log=lambda s: print(s, flush=True), signing_key=key,
                          connect_timeout_s=args.connect_timeout, first_instance=args.first_instance,
                          event=recorder.event if recorder is not None else None)  # fmt: skip
    except BaseException:
        say_failure(close_recording(recorder), "formation")
        raise
    failure = close_recording(recorder)
    if recorder is not None and recorder.live_stats is not None:
        print(recorder.live_stats.line())
    for r in daemon.runners:
        if r.spec.id != scenario.formation.root and r.spec.id in worst:
            n, ex, ey = worst[r.spec.id]
            print(f"vehicle {r.spec.id}: {n} ticks, max |error on the estimates| x {ex:.3f} y {ey:.3f} m, "
                  f"{r.solve_failures} solver failures (ground-truth errors: record the fleet)")  # fmt: skip
        if r.law_fault:
            print(f"vehicle {r.spec.id}: {r.law_fault}")
    lost = [r.spec.id for r in daemon.runners if r.phase == "lost"]
    if lost:
        print(f"mavfleet formation: {len(lost)} of {len(daemon.runners)} vehicles lost during the flight "
              f"({', '.join(map(str, lost))}): exit 1")  # fmt: skip
        say_failure(failure, "formation")
        return 1
    return say_failure(failure, "formation")


# -- mavfleet sweep -----------------------------------------------------------------------------
def add_sweep_arguments(ap: argparse.ArgumentParser) -> None:
    ap.add_argument("scenario", help="scenario TOML file, or a shipped scenario's name")
    ap.add_argument("--grid", action="append", default=[], metavar="KEY=V1,V2,...",
                    help="sweep a --set key (keys that move together joined by +, e.g. mpc.rho_x+mpc.rho_y=0.5,3.8); "
                    "several form their product; none: the paper's grid (h, rho, mu)")  # fmt: skip
    ap.add_argument("--rho", default=None, metavar="V1,V2", help="short for --grid mpc.rho_x+mpc.rho_y=V1,V2")
    ap.add_argument("--mu", default=None, metavar="V1,V2", help="short for --grid mpc.mu=V1,V2")
    ap.add_argument("--horizon", default=None, metavar="H1,H2", help="short for --grid mpc.horizon=H1,H2")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="a setting of every run")
    ap.add_argument("--seeds", default=None, metavar="1-10", help="fly every point for every seed (sim.seed)")
    ap.add_argument("--jobs", type=int, default=None, help="runs at once in local processes (default: the cores)")
    ap.add_argument("--out", default=None, metavar="results.csv|.json", help="one row per run, then the aggregate")
    ap.add_argument("--resume", action="store_true", help="skip the runs --out already holds")
    ap.add_argument("--scheduler", default=os.environ.get("DASK_SCHEDULER_ADDRESS"), metavar="tcp://HOST:8786",
                    help="send the runs to this Dask cluster (default: $DASK_SCHEDULER_ADDRESS)")  # fmt: skip
    ap.add_argument("--scheduler-timeout", type=float, default=10.0, metavar="S",
                    help="seconds to wait for the --scheduler to answer (default: 10)")  # fmt: skip
    ap.add_argument("--plot", default=None, metavar="DIR", help="Table 3 as heat maps into DIR (the plot extra)")
    ap.add_argument("--record-dir", default=None, metavar="DIR", help="record every run into DIR, one MCAP each named "
                    "by its grid point and seed (for logs compare, analyze, plot)")  # fmt: skip


RHO_AXIS = "mpc.rho_x+mpc.rho_y"


def _axes(args: argparse.Namespace) -> tuple[Axis, ...]:
    given = [parse_axis(g) for g in args.grid]
    for key, value in ((RHO_AXIS, args.rho), ("mpc.mu", args.mu), ("mpc.horizon", args.horizon)):
        if value is not None:
            given.append(parse_axis(f"{key}={value}"))
    names = [a.name for a in given]
    if len(set(names)) != len(names):
        raise ValueError(f"--grid: a key is swept twice ({', '.join(names)})")
    return tuple(given) or PAPER_GRID


def sweep(args: argparse.Namespace) -> int:
    axes = _axes(args)
    base = load_scenario(args.scenario, args.set)
    seeds = parse_seeds(args.seeds) if args.seeds else [base.simulation.sim.seed]
    jobs = args.jobs if args.jobs is not None else default_jobs()
    if jobs < 1:
        raise ValueError(f"--jobs {jobs}: must be >= 1")
    _check_seconds("--scheduler-timeout", args.scheduler_timeout)
    if args.resume and not args.out:
        raise ValueError("--resume needs --out (the file whose runs it skips)")
    specs = plan(args.scenario, args.set, axes, seeds)
    if args.record_dir:
        Path(args.record_dir).mkdir(parents=True, exist_ok=True)
        specs = [replace(s, record_dir=args.record_dir) for s in specs]
    names = [a.name for a in axes]
    out = results_path(args.out) if args.out else None
    mark = fingerprint(args.scenario, args.set, axes)
    rows: list[dict] = []
    if out is not None and args.resume:
        rows = [r for r in sweep_results.read(out, mark, base.source) if r.get("status") == "ok"]
        todo = sweep_results.pending(specs, sweep_results.done_keys(rows, names))
    elif out is not None and out.exists():
        raise ValueError(f"--out {out}: exists; --resume to go on with it, or give another file")
    else:
        todo = specs
    if not todo:  # a resumed campaign whose file holds every run: its table, and nothing to fly
        print(f"mavfleet sweep: nothing left to fly: all {len(specs)} runs of {base.source} are in {out}", flush=True)
        print_table(rows, names)
        return 0
    where = f"the Dask cluster at {args.scheduler}" if args.scheduler else f"{min(jobs, len(todo) or 1)} process(es)"
    print(f"mavfleet sweep: {len(specs)} runs ({len(specs) // len(seeds)} points x {len(seeds)} seeds) of "
          f"{base.source}" + (f", {len(specs) - len(todo)} already in {out}" if len(todo) < len(specs) else "")
          + f", on {where}", flush=True)  # fmt: skip
    progress = Progress(len(todo), sys.stdout.isatty())
    failed = 0
    try:
        for row in run_campaign(todo, jobs, args.scheduler, args.scheduler_timeout):
            rows.append(row)
            failed += row["status"] != "ok"
            progress.update(row)
            if out is not None:
                sweep_results.write(out, mark, base.source, names, rows)
    except KeyboardInterrupt:
        progress.finish()
        print(f"mavfleet sweep: interrupted; {len(rows)} runs saved" + (f" in {out} (--resume goes on)" if out else ""),
              file=sys.stderr)  # fmt: skip
        raise
    progress.finish()
    print_table(rows, names)
    if args.plot:
        for path in sweep_plot.plot(rows, names, Path(args.plot)):
            print(f"mavfleet sweep: wrote {path}")
    if failed:
        print(f"mavfleet sweep: {failed} of {len(todo)} runs failed (their rows hold the error)", file=sys.stderr)
    return min(failed, 125)


class Progress:
    """Runs done / total, the time to go and the last run's headline: a bar on a terminal, lines elsewhere."""

    def __init__(self, total: int, tty: bool) -> None:
        self.total, self.tty, self.done = total, tty, 0
        self.start = time.monotonic()

    def update(self, row: dict) -> None:
        self.done += 1
        elapsed = time.monotonic() - self.start
        eta = elapsed / self.done * (self.total - self.done)
        line = f"{self.done}/{self.total} runs, ETA {_clock(eta)}: {headline(row)}"
        if self.tty:
            filled = round(30 * self.done / max(self.total, 1))
            print(f"\r[{'#' * filled}{'.' * (30 - filled)}] {line}"[:160].ljust(160), end="", flush=True)
        else:
            print(f"run {line}", flush=True)

    def finish(self) -> None:
        if self.tty and self.done:
            print()


def headline(row: dict) -> str:
    """The run's point and seed, and its last vehicle's Table 2 RMS (or its error)."""
    point = " ".join(f"{k}={v}" for k, v in row.items() if "." in k)
    if row["status"] != "ok":
        return f"#{row['number']} {point} seed {row['seed']}: FAILED {row['error']}"
    last = max((k for k in row if k.endswith("_rms_x_m")), key=lambda k: int(k[1:].split("_")[0]))
    v = last.split("_")[0]
    return (f"#{row['number']} {point} seed {row['seed']}: {v} RMS x {row[f'{v}_rms_x_m']:.3f} "
            f"y {row[f'{v}_rms_y_m']:.3f} m, {row['wall_s']:.1f} s")  # fmt: skip


def _clock(seconds: float) -> str:
    m, s = divmod(round(seconds), 60)
    return f"{m}:{s:02d}"


def print_table(rows: list[dict], axes: list[str]) -> None:
    """Every run's Table 2 rows, then per point the median and 95th percentile when it has several seeds."""
    width = [max(len(a), 6) for a in axes]
    print(f"{'#':>3} " + " ".join(f"{a:>{w}}" for a, w in zip(axes, width, strict=True)) +
          f" {'seed':>5} {'veh':>4} {'max|err x|':>10} {'RMS x':>7} {'max|err y|':>10} {'RMS y':>7}   "
          "(m, ground truth, eq. 24)")  # fmt: skip
    runs = sorted(rows, key=lambda r: (int(r["number"]), int(r["seed"])))
    stats = {(r["number"], r["kind"]): r for r in sweep_results.aggregate(runs, axes)}
    several = len({r["seed"] for r in runs}) > 1
    for number in sorted({int(r["number"]) for r in runs}):
        group = [r for r in runs if int(r["number"]) == number]
        lines = [(str(r["seed"]), r) for r in group]
        if several:
            lines += [(kind[:3] if kind == "median" else kind, stats[(number, kind)])
                      for kind in ("median", "p95") if (number, kind) in stats]  # fmt: skip
        for label, r in lines:
            if r.get("status", "ok") != "ok":
                print(f"{number:3d} " + " ".join(f"{str(r[a]):>{w}}" for a, w in zip(axes, width, strict=True))
                      + f" {label:>5} FAILED: {r['error']}")  # fmt: skip
                continue
            for v in sorted({int(k[1:].split("_")[0]) for k in r if k.endswith("_rms_x_m")}):
                figures = [float(r[f"V{v}_{n}"]) for n in FIGURES]
                print(f"{number:3d} " + " ".join(f"{str(r[a]):>{w}}" for a, w in zip(axes, width, strict=True))
                      + f" {label:>5} {'V' + str(v):>4} "
                      + " ".join(f"{x:{10 if i % 2 == 0 else 7}.3f}" for i, x in enumerate(figures)))  # fmt: skip


COMMANDS = (
    ("run", "fly a formation scenario in lockstep (one process, simulation time)", add_run_arguments, run),
    ("formation", "fly a formation scenario on live MAVLink vehicles", add_formation_arguments, formation),
    (
        "sweep",
        "a scenario over a grid of settings and seeds (default: the paper's Table 2/3 grid), on every "
        "core or a Dask cluster",
        add_sweep_arguments,
        sweep,
    ),
)


def register(sub) -> None:  # argparse subparsers
    for name, help_text, add_arguments, command in COMMANDS:
        p = sub.add_parser(name, help=help_text)
        add_arguments(p)
        p.set_defaults(run=command)
