"""The `mavfleet` command line."""

from __future__ import annotations

import argparse
import logging
import sys

from mavfleet.formation.daemon import FormationError
from mavfleet.logs.spec_checks import SettingError
from mavfleet.tools import airframe_cli, autopilot_cli, demo, formation_cli, instruments_cli, logs_cli, sitl_cli
from mavfleet.tools.scenario import ScenarioError

INTERRUPTED = 130  # what a shell reports for a program ended by SIGINT
# the option that sets each setting a library's SettingError names (its field or parameter)
OPTIONS = {
    "count": "--count", "first_instance": "--first-instance", "speed": "--speed", "spacing_m": "--spacing",
    "inject_faults": "--inject-fault", "physics_rate_hz": "--physics-rate", "hil": "--hil",
    "hil_sysids": "--hil-sysid", "signing_key": "--signing-key", "tcp_base": "--tcp", "params": "--param",
    "link_faults": "--link-loss/--link-latency-ms", "record": "--record", "record_overwrite": "--force",
    "foxglove": "--foxglove",
    "api_local_base": "API local port base", "api_remote_base": "API remote port base",
    "gcs_local_base": "GCS local port base", "api_moved_local_base": "moved API local port base",
    "api_moved_remote_base": "moved API remote port base",
    "hil_base": "simulator port base", "gcs_remote_port": "GCS port", "start_s": "--start", "end_s": "--end",
    "types": "--types", "urls": "--to", "formation_log": "--formation",
}  # fmt: skip


def build_parser() -> argparse.ArgumentParser:
    """The whole command line: each sub-command's arguments and the function that runs it."""
    parser = argparse.ArgumentParser(prog="mavfleet", description="MAVLink SITL fleets of quadrotors.")
    parser.add_argument("-v", "--verbose", action="store_true", help="log debug messages")
    sub = parser.add_subparsers(dest="command", required=True)
    demo_parser = sub.add_parser("demo", help="fly one vehicle through takeoff, a square and landing")
    demo.add_arguments(demo_parser)
    demo_parser.set_defaults(run=demo.run)
    sitl_parser = sub.add_parser("sitl", help="run a fleet of SITL vehicles behind MAVLink endpoints")
    sitl_cli.add_arguments(sitl_parser)
    sitl_parser.set_defaults(run=sitl_cli.run)
    autopilot_parser = sub.add_parser("autopilot", help="our autopilot as the flight controller of a "
                                      "PX4-protocol simulator (like px4 -i N)")  # fmt: skip
    autopilot_cli.add_arguments(autopilot_parser)
    autopilot_parser.set_defaults(run=autopilot_cli.run)
    instruments_parser = sub.add_parser("instruments", help="avionics in the browser: a panel per vehicle, "
                                        "from MAVLink or a log")  # fmt: skip
    instruments_cli.add_arguments(instruments_parser)
    instruments_parser.set_defaults(run=instruments_cli.run)
    airframe_parser = sub.add_parser("airframe", help="an airframe's parameters for PX4 or ArduPilot flying it on "
                                     "the simulator port")  # fmt: skip
    airframe_cli.add_arguments(airframe_parser)
    airframe_parser.set_defaults(run=airframe_cli.run)
    formation_cli.register(sub)
    logs_cli.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.WARNING, format="%(levelname)s %(message)s")
    try:
        return args.run(args)
    except KeyboardInterrupt:
        print(f"mavfleet {args.command}: interrupted (Ctrl-C)", file=sys.stderr)
        return INTERRUPTED
    except SettingError as exc:
        print(f"mavfleet {args.command}: error: {exc.worded(OPTIONS)}", file=sys.stderr)
        return 2
    except (ScenarioError, FormationError, ValueError, RuntimeError, TimeoutError, OSError) as exc:
        print(f"mavfleet {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
