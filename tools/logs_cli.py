"""`mavfleet logs`: look at, replay, plot, export, analyze and recover recorded MCAP logs.

Every sub-command reads any recording this project writes (`mavfleet sitl --record`,
`mavfleet formation --record`, `mavfleet run --record`), whole or cut off. A damaged or cut
file is read up to its last good record, with one warning on stderr saying what was lost, and
exit status 0; a file with nothing readable exits 3. Bad input (a missing file, not MCAP, an
unknown vehicle, --start after --end, an unwritable output, a port in use) is one line on stderr
and exit status 2, and nothing is left half written.

Times given to --start and --end are log times in seconds (simulation time since boot), as
`mavfleet logs info` shows them.
"""

from __future__ import annotations

import argparse
import json
import sys
import threading
from pathlib import Path

from mavfleet.logs.export import ExportError, Selection, copy_mcap, recorded_frames, write_csv, write_tlog
from mavfleet.logs.info import format_summary, summarize
from mavfleet.logs.reader import LogReader, ReadReport
from mavfleet.tools.formation_cli import int_list

NOTHING_READABLE = 3


def _vehicle_ids(text: str) -> frozenset[int]:
    ids = frozenset(int_list(text))
    if not ids:
        raise argparse.ArgumentTypeError("expected at least one vehicle id")
    return ids


def _selection_arguments(ap: argparse.ArgumentParser) -> None:
    ap.add_argument("--vehicles", type=_vehicle_ids, default=None, help="only these sysids, e.g. 1,2")
    ap.add_argument("--start", type=float, default=None, metavar="T", help="from log time T (s since boot)")
    ap.add_argument("--end", type=float, default=None, metavar="T", help="up to log time T (s since boot)")


def _selection(args: argparse.Namespace) -> Selection:
    return Selection(args.vehicles, args.start, args.end)


def _warn(report: ReadReport) -> int:
    """The one warning for a damaged or cut file; the exit status its state calls for."""
    text = report.warning()
    if text:
        print(f"warning: {text}", file=sys.stderr)
    return NOTHING_READABLE if report.messages == 0 else 0


# -- info ---------------------------------------------------------------------------------------
def info(args: argparse.Namespace) -> int:
    s = summarize(args.file)
    if args.json:
        print(json.dumps(s.as_dict(), indent=2))
    else:
        print(format_summary(s, full_metadata=args.metadata))
    return _warn(s.report) if s.report.messages == 0 else 0  # info shows the losses itself


# -- replay -------------------------------------------------------------------------------------
def replay(args: argparse.Namespace) -> int:
    from mavfleet.logs.replay import open_targets
    from mavfleet.logs.replay import replay as send

    if args.speed < 0:
        raise ExportError(f"--speed {args.speed:g}: must be >= 0 (0: as fast as possible)")
    frames, report = recorded_frames(args.file, _selection(args), link=args.link)
    if args.signing_key:
        from mavfleet.autopilot.mavlink.signing import read_key_file
        from mavfleet.logs.replay import sign_frames

        frames = sign_frames(frames, read_key_file(args.signing_key))
    status = _warn(report)
    if not frames:
        print(f"mavfleet logs replay: {args.file}: no MAVLink frames in the selection", file=sys.stderr)
        return status or NOTHING_READABLE
    targets = open_targets(args.to or ["udpout:127.0.0.1:14550"])
    vehicles = sorted({f.sysid for f in frames})
    speed = "as fast as possible" if args.speed == 0 else f"{args.speed:g}x"
    print(
        f"replaying {len(frames)} frames of vehicles {', '.join(map(str, vehicles))} to "
        f"{', '.join(args.to or ['udpout:127.0.0.1:14550'])} at {speed}; a replay never answers commands",
        flush=True,
    )
    tty = sys.stderr.isatty()

    def progress(t_s: float, duration_s: float, stats) -> None:
        if tty:
            print(
                f"\r  log {t_s:7.1f} / {duration_s:.1f} s  {speed}  {stats.frames} frames ",
                end="",
                file=sys.stderr,
                flush=True,
            )

    stop = threading.Event()
    try:
        stats = send(frames, targets, args.speed, args.loop, progress, stop)
    except KeyboardInterrupt:
        stop.set()
        print("\nstopped (Ctrl-C)", file=sys.stderr)
        return status
    finally:
        for t in targets:
            t.close()
    if tty:
        print(file=sys.stderr)
    print(f"sent {stats.frames} frames in {stats.passes} pass(es); lateness p99 {stats.lateness_p99_ms():.2f} ms")
    return status


# -- plot ---------------------------------------------------------------------------------------
def plot(args: argparse.Namespace) -> int:
    from mavfleet.tools.log_plot import plot_log

    out = Path(args.out) if args.out else Path(args.file).with_suffix("").with_name(Path(args.file).stem + "_plots")
    written, report = plot_log(args.file, out, _selection(args), args.scenario, args.set)
    status = _warn(report)
    for p in written:
        print(p)
    return status


# -- export -------------------------------------------------------------------------------------
def export(args: argparse.Namespace) -> int:
    if args.ulog:
        _export_ulog(args)
        return 0
    sel = _selection(args)
    types = set(args.types.split(",")) if args.types else None
    if args.tlog:
        n, report = write_tlog(args.file, args.tlog, sel, types, args.with_incoming, args.epoch, args.link)
        print(f"{args.tlog}: {n} frames")
    elif args.csv:
        files, report = write_csv(args.file, args.csv, sel, types)
        print(f"{args.csv}: {len(files)} CSV files")
    else:
        if types:
            raise ExportError("--types applies to --tlog and --csv, not --mcap")
        n, report = copy_mcap(args.file, args.mcap, epoch=args.epoch, keep=_keep(sel, args.file))
        print(f"{args.mcap}: {n} messages" + (" on the wall clock of the run (--epoch)" if args.epoch else ""))
    return _warn(report)


def _keep(sel: Selection, path: str):
    if sel.vehicles is not None:
        sel.check_vehicles(set(summarize(path).vehicles), Path(path))
    return lambda topic, t_ns: sel.vehicle_ok(topic) and sel.time_ok(t_ns)


# -- recover ------------------------------------------------------------------------------------
def recover(args: argparse.Namespace) -> int:
    if Path(args.output).resolve() == Path(args.input).resolve():
        raise ExportError(f"{args.output}: recover writes a new file; give another name than the input")
    n, report = copy_mcap(args.input, args.output)
    lost = report.warning()
    print(
        f"{args.output}: {n} messages, complete and indexed" + (" (see the warning for what was lost)" if lost else "")
    )
    return _warn(report)


# -- analyze ------------------------------------------------------------------------------------
def analyze(args: argparse.Namespace) -> int:
    from mavfleet.tools.formation_run import figures_from_logs, format_figures, settings
    from mavfleet.tools.scenario import load_scenario, scenario_from_metadata, with_overrides

    if args.fleet:  # the pair form: mavfleet logs analyze SCENARIO --fleet F --formation G
        scenario = load_scenario(args.path, args.set)
        fleet, formation = args.fleet, args.formation
    else:
        fleet, formation = args.path, args.formation or args.path
        if args.scenario:
            scenario = load_scenario(args.scenario, args.set)
        else:
            meta = LogReader(fleet).read_metadata().get("mavfleet", {})
            scenario = scenario_from_metadata(meta, fleet)
            scenario = with_overrides(scenario, args.set)
    reports: list[ReadReport] = []
    found = figures_from_logs(scenario, fleet, formation, reports)
    rows = found.followers
    if args.json:
        print(
            json.dumps(
                {
                    "scenario": scenario.name,
                    "source": scenario.source,
                    "settings": settings(scenario).__dict__,
                    "vehicles": [_row(r) for r in rows],
                    "slots": [_row(r) for r in found.slots],
                    "separation": found.separation.__dict__,
                },
                indent=2,
            )
        )
    else:
        print(format_figures(scenario, found))
    covered = max((float(r.t_s[-1]) for r in rows if r.t_s is not None and len(r.t_s)), default=0.0)
    if covered < scenario.formation.duration_s - 0.1:
        print(f"warning: the log covers mission time 0-{covered:.1f} s of {scenario.formation.duration_s:.0f} s: "
              "the figures are over that part", file=sys.stderr)  # fmt: skip
    return _warn(reports[0]) if reports else 0


def compare(args: argparse.Namespace) -> int:
    from mavfleet.tools.logs_compare import CompareError, comparison_json, format_comparison, load_run, plot_comparison

    if not 2 <= len(args.files) <= 26:
        raise CompareError(f"compare takes 2 to 26 runs, got {len(args.files)}")
    runs = [load_run(path, chr(ord("A") + k)) for k, path in enumerate(args.files)]
    print(json.dumps(comparison_json(runs), indent=2) if args.json else format_comparison(runs))
    if args.plot:
        for path in plot_comparison(runs, args.plot):
            print(path)
    return 0


def _row(r) -> dict:
    def stats(s) -> dict:
        return {
            "name": s.name,
            "start_s": s.start_s,
            "end_s": s.end_s,
            "max_x_m": s.max_x_m,
            "rms_x_m": s.rms_x_m,
            "max_y_m": s.max_y_m,
            "rms_y_m": s.rms_y_m,
            "samples": s.samples,
        }

    return {"vehicle": r.vehicle, "leader": r.leader, "whole": stats(r.whole), "phases": [stats(p) for p in r.phases]}


# -- the parser ---------------------------------------------------------------------------------
def _export_ulog(args: argparse.Namespace) -> None:
    from mavfleet.tools.ulog_export import write_ulogs  # pymavlink and the airframes: only when asked

    other = [o for o, on in (("--types", args.types), ("--epoch", args.epoch), ("--with-incoming", args.with_incoming),
                             ("--link", args.link), ("--start", args.start is not None),
                             ("--end", args.end is not None)) if on]  # fmt: skip
    if other:
        raise ExportError(f"{', '.join(other)}: not with --ulog, which writes each vehicle's whole flight")
    for path, missing in write_ulogs(args.file, args.ulog, args.vehicles):
        lacks = f"; no {', '.join(missing)} (not in the recording)" if missing else ""
        print(f"{path}{lacks}")


def register(sub) -> None:  # argparse subparsers
    logs = sub.add_parser(
        "logs",
        help="look at, replay, plot, export, analyze and recover MCAP logs",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    cmds = logs.add_subparsers(dest="logs_command", required=True)

    p = cmds.add_parser("info", help="vehicles, duration, channels with counts and rates, metadata, completeness")
    p.add_argument("file")
    p.add_argument("--json", action="store_true", help="the same as JSON")
    p.add_argument("--metadata", action="store_true", help="print long metadata (the scenario's text) whole")
    p.set_defaults(run=info)

    p = cmds.add_parser(
        "replay",
        help="send the recorded MAVLink frames again on their schedule (never answers)",
        description="Re-send every vehicle's recorded outgoing frames with their recorded timing, "
        "each under its own sysid. A replay never answers commands: what arrives is dropped.",
    )
    p.add_argument("file")
    p.add_argument(
        "--to",
        action="append",
        default=[],
        metavar="URL",
        help="udpout:HOST:PORT (default udpout:127.0.0.1:14550), udpin:, tcpin:, tcp:; repeatable",
    )
    p.add_argument("--speed", type=float, default=1.0, help="times real time; 0: as fast as possible")
    p.add_argument("--loop", action="store_true", help="start again at the end, until Ctrl-C")
    p.add_argument("--link", default=None, help="which recorded link to send (default gcs, else api, else tcp)")
    p.add_argument(
        "--signing-key",
        default=None,
        metavar="FILE",
        help="sign every frame with this 32-byte MAVLink 2 key, for a ground station that requires it",
    )
    _selection_arguments(p)
    p.set_defaults(run=replay)

    p = cmds.add_parser("plot", help="PNG figures: tracks, formation error, altitude, attitude, rates, rotors")
    p.add_argument("file")
    p.add_argument("--out", default=None, metavar="DIR", help="where the PNGs go (default FILE_plots/)")
    p.add_argument("--scenario", default=None, help="the scenario flown (default: the one the log holds)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    _selection_arguments(p)
    p.set_defaults(run=plot)

    p = cmds.add_parser("export", help="a tlog (MAVExplorer, mavlogdump.py), CSV tables, or an MCAP on the epoch")
    p.add_argument("file")
    out = p.add_mutually_exclusive_group(required=True)
    out.add_argument("--tlog", metavar="OUT.tlog", help="the vehicles' frames as a tlog")
    out.add_argument("--csv", metavar="DIR", help="one CSV per vehicle and message type or channel")
    out.add_argument("--mcap", metavar="OUT.mcap", help="a copy (with --epoch: log times on the wall clock)")
    out.add_argument("--ulog", metavar="DIR", help="one PX4 ULog per vehicle (Flight Review, pyulog, PlotJuggler)")
    p.add_argument("--types", default=None, help="comma separated MAVLink names (ATTITUDE) or channels (state)")
    p.add_argument("--epoch", action="store_true", help="times from the run's wall-clock start (tlog, mcap)")
    p.add_argument("--with-incoming", action="store_true", help="tlog: also the frames the vehicles received")
    p.add_argument("--link", default=None, help="which recorded link (default gcs, else api, else tcp)")
    _selection_arguments(p)
    p.set_defaults(run=export)

    p = cmds.add_parser(
        "analyze",
        help="Table 2 (eq. 24, ground truth) of a recorded formation flight",
        description="mavfleet logs analyze RUN.mcap | FLEET.mcap --scenario S | "
        "SCENARIO --fleet FLEET.mcap --formation FORMATION.mcap",
    )
    p.add_argument("path", help="a recorded run (or, with --fleet, the scenario)")
    p.add_argument("--scenario", default=None, help="the scenario flown (default: the one the log holds)")
    p.add_argument("--fleet", default=None, metavar="FLEET.mcap", help="mavfleet sitl --record (ground truth)")
    p.add_argument("--formation", default=None, metavar="FORMATION.mcap", help="mavfleet formation --record")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--json", action="store_true", help="the figures as JSON, for scripts")
    p.set_defaults(run=analyze)

    p = cmds.add_parser("compare", help="runs side by side: the settings that differ, their Table 2 rows and the "
                        "differences")  # fmt: skip
    p.add_argument("files", nargs="+", metavar="RUN.mcap", help="two or more recordings of `mavfleet run --record`")
    p.add_argument("--json", action="store_true", help="the comparison as JSON")
    p.add_argument("--plot", default=None, metavar="DIR", help="each vehicle's formation error, a line per run")
    p.set_defaults(run=compare)

    p = cmds.add_parser("recover", help="a complete, indexed copy of what a cut or damaged log holds")
    p.add_argument("input")
    p.add_argument("output")
    p.set_defaults(run=recover)
