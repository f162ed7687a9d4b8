"""`mavfleet autopilot`: our autopilot as the flight controller of a PX4-protocol simulator, like `px4 -i N`.

    mavfleet sitl --hil &                      # or Gazebo / jMAVSim with PX4's simulator port
    mavfleet autopilot -i 0                    # connects to TCP 4560, serves MAVLink as PX4 SITL instance 0

Instance N connects to the simulator on TCP 4560+N and serves MAVLink as PX4 SITL instance N does:
sysid N+1, the API link from UDP 14580+N to 14540+N (MAVSDK, the formation daemon) and the GCS link
from UDP 18570+N to 14550 (QGroundControl). The protocol is mavfleet.autopilot.simulator_mavlink.
"""

from __future__ import annotations

import argparse
import math
import sys

from mavfleet.autopilot import Autopilot, ParameterStore
from mavfleet.autopilot.simulator_mavlink import SimulatorLink, connect
from mavfleet.sitl.airframe import autopilot_defaults, load_airframe
from mavfleet.sitl.fleet_config import FleetConfig
from mavfleet.sitl.fleet_vehicles import open_links
from mavfleet.sitl.hil import HIL_PORT_BASE
from mavfleet.sitl.sensors import EARTH_FIELD_NED_GAUSS
from mavfleet.tools.cli_types import positive_seconds
from mavfleet.tools.sitl_cli import add_strict_handlers_option, parse_params, plugin_option

# the magnetic declination of mavfleet's simulated world; another simulator's world may need --declination
WORLD_DECLINATION_DEG = math.degrees(math.atan2(EARTH_FIELD_NED_GAUSS[1], EARTH_FIELD_NED_GAUSS[0]))


def add_arguments(ap: argparse.ArgumentParser) -> None:
    ap.add_argument("-i", "--instance", type=int, default=0, help="instance N: simulator port 4560+N, sysid N+1, "
                    "MAVLink on PX4 SITL's ports for N")  # fmt: skip
    ap.add_argument("--simulator", default=None, metavar="HOST:PORT",
                    help="the simulator's TCP port (default 127.0.0.1:4560+N)")  # fmt: skip
    ap.add_argument("--sysid", type=int, default=None, help="MAVLink system id (default N+1, as PX4's MAV_SYS_ID)")
    ap.add_argument("--airframe", default="quad_x", help="the airframe whose parameters the autopilot flies with")
    ap.add_argument("--param", action="append", default=[], metavar="NAME=VALUE", help="set a parameter at boot")
    ap.add_argument("--plugin", action="append", default=[], type=plugin_option, metavar="LEVEL=module:Class",
                    help="a level of the cascade flown by a class of yours (mavfleet.autopilot.plugins)")  # fmt: skip
    ap.add_argument("--declination", type=float, default=WORLD_DECLINATION_DEG, metavar="DEG",
                    help="magnetic declination of the simulator's world (default: mavfleet's, "
                    f"{WORLD_DECLINATION_DEG:.2f} deg)")  # fmt: skip
    ap.add_argument("--connect-timeout", type=float, default=60.0, metavar="S",
                    help="give up if no simulator listens within this many wall seconds")  # fmt: skip
    add_strict_handlers_option(ap)
    ap.add_argument("--duration", type=positive_seconds, default=None, metavar="S",
                    help="stop after this many simulated seconds (default: until the simulator closes)")  # fmt: skip


def run(args: argparse.Namespace) -> int:
    if not 0 <= args.instance <= 253:
        raise ValueError(f"--instance {args.instance}: must be in 0..253")
    host, port = _address(args.simulator, args.instance)
    sysid = args.instance + 1 if args.sysid is None else args.sysid
    if not 1 <= sysid <= 254:
        raise ValueError(f"--sysid {sysid}: must be in 1..254")
    airframe = load_airframe(args.airframe)
    params = parse_params(args.param)
    defaults = autopilot_defaults(airframe)
    declination = math.radians(args.declination)
    ParameterStore(params, defaults)  # a bad name or value stops here, before anything connects

    plugins = dict(args.plugin)
    Autopilot(ParameterStore(params, defaults), declination, plugins=plugins)  # a plug-in that cannot load stops here

    def boot() -> Autopilot:
        return Autopilot(ParameterStore(params, defaults), declination, plugins=plugins)

    cfg = FleetConfig(count=1, first_instance=args.instance, airframe=args.airframe)
    links = open_links(cfg, args.instance)
    print(f"mavfleet autopilot {args.instance}: waiting for the simulator on tcp {host}:{port}", flush=True)
    try:
        sock = connect(host, port, args.connect_timeout)
    except ConnectionError:
        for link in links:
            link.close()
        raise
    client = SimulatorLink(sock, boot, sysid, links, strict_handlers=args.strict_handlers)
    print(f"mavfleet autopilot {args.instance}: connected; MAVLink as sysid {client.sysid}", flush=True)
    try:
        client.hello()
        client.run(args.duration)
    except OSError as exc:
        print(f"mavfleet autopilot {args.instance}: the simulator went away: {exc}", file=sys.stderr)
    finally:
        client.close()
    s = client.stats
    print(f"mavfleet autopilot {args.instance}: {s.sensors} sensor ticks, {s.gps} GPS fixes, "
          f"{s.bad_frames} bad frames, {s.bad_sensors} bad samples dropped")  # fmt: skip
    return 0


def _address(text: str | None, instance: int) -> tuple[str, int]:
    if text is None:
        return "127.0.0.1", HIL_PORT_BASE + instance
    host, _, port = text.rpartition(":")
    if not host or not port.isdigit() or not 1 <= int(port) <= 65535:
        raise ValueError(f"--simulator {text!r}: expected HOST:PORT")
    return host, int(port)
