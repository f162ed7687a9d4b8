"""`mavfleet sitl`: the command line of a live SITL fleet (mavfleet.sitl.fleet).

`--scenario FILE` stands the vehicles where a formation scenario starts them: the wiring of a
scenario into a fleet happens here, so mavfleet.sitl knows nothing of formation scenarios.
"""

from __future__ import annotations

import argparse

from mavfleet.autopilot.mavlink.signing import read_key_file
from mavfleet.logs.geodesy import PX4_DEFAULT_HOME, GeodeticPoint
from mavfleet.logs.ports import GCS_PORT, instance_sysid, vehicle_instance
from mavfleet.sitl.fleet import FleetOutput, fleet_table, run_fleet
from mavfleet.sitl.fleet_config import FleetConfig
from mavfleet.sitl.hil import CONTROLLER_TIMEOUT_S
from mavfleet.sitl.link_faults import LinkFaults
from mavfleet.sitl.simulator_ports import PROTOCOLS, port_rule
from mavfleet.tools.cli_types import add_foxglove_option, positive_seconds
from mavfleet.tools.scenario import Scenario, load_scenario, scenario_metadata


def add_arguments(ap: argparse.ArgumentParser) -> None:
    ap.add_argument("--count", type=int, default=1, help="number of vehicles")
    ap.add_argument("--airframe", default="quad_x")
    ap.add_argument("--speed", type=float, default=1.0, help="simulation speed, times real time")
    ap.add_argument("--spacing", type=float, default=3.0, help="distance between vehicles in the row (m)")
    ap.add_argument("--home", type=GeodeticPoint.parse, default=PX4_DEFAULT_HOME, help="LAT,LON,ALT of instance 0")
    ap.add_argument("--first-instance", type=int, default=0, help="first instance number (ports and sysids)")
    ap.add_argument("--tcp", type=int, default=None, metavar="PORT", help="also serve tcpin on PORT+i")
    ap.add_argument("--gcs-port", type=int, default=GCS_PORT, metavar="PORT",
                    help=f"every vehicle's GCS link sends to this UDP port (default {GCS_PORT}, where QGroundControl "
                    "and MAVProxy listen)")  # fmt: skip
    ap.add_argument("--frame-per-datagram", action="store_true",
                    help="send every UDP frame in a datagram of its own, as PX4 does (default: the frames of a "
                    "tick share datagrams of up to 1472 bytes, as ArduPilot and MAVProxy send them)")  # fmt: skip
    ap.add_argument("--hil", nargs="?", const="px4", default=None, choices=PROTOCOLS,
                    help="no autopilot of ours: instance i serves PX4's simulator protocol on TCP 4560+i for an "
                    "external flight controller (PX4 SITL, tools/examples), with 'table1' the paper's Table 1 on the "
                    "same port, with 'ardupilot' ArduPilot's JSON interface on UDP 9002+10i (sim_vehicle.py "
                    "--model JSON -I i)")  # fmt: skip
    ap.add_argument("--hil-sysid", type=_ids, default=(), metavar="ID,ID",
                    help="with --hil: only these vehicles serve the simulator port; the others fly our "
                    "autopilot")  # fmt: skip
    ap.add_argument("--hil-timeout", type=float, default=CONTROLLER_TIMEOUT_S, metavar="S",
                    help="with --hil: a controller silent this long (wall s) is lost and the motors cut")  # fmt: skip
    ap.add_argument("--seed", type=int, default=None, help="noise seed (default 0, or the scenario's sim.seed)")
    add_strict_handlers_option(ap)
    ap.add_argument("--physics-rate", type=int, default=None, metavar="HZ",
                    help="JSBSim steps per second, a multiple of the control rate (250 Hz): default 1000, or the "
                    "scenario's sim.physics_rate_hz; 500 steps each vehicle for about two thirds of the cost, "
                    "for larger fleets")  # fmt: skip
    ap.add_argument(
        "--scenario",
        default=None,
        metavar="SCENARIO.toml",
        help="stand the vehicles where a formation scenario starts them (count, home and layout from the file)",
    )
    ap.add_argument("--workers", type=int, default=0, help="worker processes (default: one per core)")
    ap.add_argument("--duration", type=positive_seconds, default=None, help="stop after this many simulated seconds")
    ap.add_argument("--record", default=None, metavar="FILE.mcap", help="record frames, truth and events to MCAP")
    ap.add_argument("--force", action="store_true", help="let --record overwrite a file that exists")
    add_foxglove_option(ap)
    ap.add_argument(
        "--signing-key",
        default=None,
        metavar="FILE",
        help="MAVLink 2 signing from boot with this 32-byte key (32 raw bytes or 64 hex characters)",
    )
    ap.add_argument(
        "--state-dir",
        default=None,
        metavar="DIR",
        help="where each instance keeps what persists, its signing key (default ~/.local/state/mavfleet)",
    )
    ap.add_argument(
        "--link-loss",
        type=float,
        default=None,
        metavar="P",
        help="lose each frame with probability P, both ways (seeded; default 0, or the scenario's)",
    )
    ap.add_argument("--link-latency-ms", type=float, default=None, metavar="MS", help="delay every frame, both ways")
    ap.add_argument("--link-jitter-ms", type=float, default=None, metavar="MS", help="and by up to this much more")
    ap.add_argument("--inject-fault", action="append", default=[], type=_fault, metavar="SYSID@T",
                    help="testing aid: make vehicle SYSID's physics diverge at T s of simulation time; the fleet "
                    "must stop that vehicle alone and exit 1")  # fmt: skip
    ap.add_argument(
        "--param", action="append", default=[], metavar="NAME=VALUE", help="set a parameter on every vehicle"
    )
    ap.add_argument("--plugin", action="append", default=[], type=plugin_option, metavar="LEVEL=module:Class",
                    help="fly a level of the cascade (position, attitude, rate, mixer) with your own class on "
                    "every vehicle; a plug-in that fails hands the level back to the built-in")  # fmt: skip


def add_strict_handlers_option(ap: argparse.ArgumentParser) -> None:
    """--strict-handlers, for every command that builds vehicles of ours."""
    ap.add_argument("--strict-handlers", action="store_true",
                    help="an exception in a MAVLink handler stops the vehicle with its traceback instead of a "
                    "FAILED ack (for developing handlers; the test suite flies so)")  # fmt: skip


def plugin_option(text: str) -> tuple[str, str]:
    """--plugin LEVEL=module:Class as (level, "module:Class")."""
    level, sep, spec = text.partition("=")
    if not sep or not spec:
        raise argparse.ArgumentTypeError(f"expected LEVEL=module:Class, got {text!r}")
    return level, spec


def _ids(text: str) -> tuple[int, ...]:
    try:
        return tuple(int(x) for x in text.split(",") if x.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected sysids like 1,2, got {text!r}") from None


def _fault(text: str) -> tuple[int, float]:
    sysid, sep, t = text.partition("@")
    try:
        if not sep:
            raise ValueError
        return int(sysid), float(t)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected SYSID@SECONDS like 2@5, got {text!r}") from None


def parse_params(items: list[str]) -> dict[str, float]:
    """--param NAME=VALUE options as a dict; a malformed one raises naming it."""
    params = {}
    for item in items:
        name, sep, value = item.partition("=")
        try:
            params[name] = float(value) if sep and name else float("x")
        except ValueError:
            raise ValueError(f"--param must be NAME=VALUE with a number, got {item!r}") from None
    return params


def run(args: argparse.Namespace) -> int:
    params = parse_params(args.param)
    placed = {"count": args.count, "home": args.home, "seed": args.seed or 0}
    faults = LinkFaults()
    if args.scenario:
        scenario = load_scenario(args.scenario)
        placed = scenario_fleet(scenario, args.first_instance)
        placed["seed"] = placed["seed"] if args.seed is None else args.seed
        placed["record_metadata"] = scenario_metadata(scenario)
        faults = scenario.simulation.sim.link_faults
    placed.setdefault("first_instance", args.first_instance)
    hil, hil_sysids = args.hil, tuple(args.hil_sysid)
    scenario_hil = placed.pop("hil_sysids", ())
    scenario_protocol = placed.pop("hil", None)
    if scenario_protocol and hil and hil != scenario_protocol:
        sysids = ", ".join(map(str, scenario_hil))
        raise ValueError(f"--hil {hil}: the scenario's external controllers (sysids {sysids}) speak "
                         f"{scenario_protocol!r} (hil in their [[vehicle]]): leave --hil out, or give --hil "
                         f"{scenario_protocol}")  # fmt: skip
    if scenario_hil and not (args.hil and not hil_sysids):  # --hil alone already serves every vehicle
        hil = hil or scenario_protocol
        hil_sysids = tuple(sorted({*hil_sysids, *scenario_hil}))
    cfg = FleetConfig(
        **placed,
        airframe=args.airframe,
        speed=args.speed,
        spacing_m=args.spacing,
        tcp_base=args.tcp,
        gcs_remote_port=args.gcs_port,
        frame_per_datagram=args.frame_per_datagram,
        plugins=tuple(args.plugin),
        hil=hil,
        hil_sysids=hil_sysids,
        hil_timeout_s=args.hil_timeout,
        workers=args.workers,
        record=args.record,
        record_overwrite=args.force,
        foxglove=args.foxglove,
        inject_faults=tuple(args.inject_fault),
        signing_key=read_key_file(args.signing_key) if args.signing_key else None,
        state_dir=args.state_dir,
        link_faults=LinkFaults(
            faults.loss if args.link_loss is None else args.link_loss,
            faults.latency_ms if args.link_latency_ms is None else args.link_latency_ms,
            faults.jitter_ms if args.link_jitter_ms is None else args.link_jitter_ms,
        ),
        params=params,
        physics_rate_hz=args.physics_rate,
        strict_handlers=args.strict_handlers,
    )
    first, *rest = fleet_table(cfg).split("\n")
    print("\n".join([f"mavfleet sitl: {first}", *rest, "Ctrl-C stops"]), flush=True)
    return run_fleet(cfg, args.duration, FleetOutput.to_streams("mavfleet sitl"))


def scenario_fleet(scenario: Scenario, first_instance: int = 0) -> dict:
    """FleetConfig fields that stand and build a formation scenario's vehicles as lockstep runs do: count, home,
    layout, seed and each vehicle's setup (airframe, mass, wind, turbulence, noise and GPS preset, disturbances),
    which an external controller flies (hil), and the first instance: vehicle id k is instance first_instance +
    k - 1, sysid first_instance + k (logs.ports.vehicle_instance), as the daemon's --first-instance maps them, its
    noise seeded by its id as in lockstep. A fleet's instances are consecutive, so the ids must be too (1, 2, 3
    or 21, 22)."""
    sim = scenario.simulation
    ids = sorted(v.id for v in sim.vehicles)
    if ids != list(range(ids[0], ids[0] + len(ids))):
        raise ValueError(f"--scenario {scenario.source}: vehicle ids {ids}: a fleet's vehicles are consecutive "
                         "instances, so the ids must be consecutive (1, 2, 3 or 21, 22)")  # fmt: skip
    first = vehicle_instance(ids[0], first_instance)
    if not 0 <= first <= 254 - len(ids):
        raise ValueError(f"--scenario {scenario.source}: vehicle ids {ids} with --first-instance {first_instance} "
                         f"would be sysids {first + 1}..{first + len(ids)}, outside MAVLink's 1..254")  # fmt: skip
    vehicles = [sim.vehicle(i) for i in ids]
    protocols = sorted({v.hil for v in vehicles if v.hil})
    if len(protocols) > 1:
        raise ValueError(f"--scenario {scenario.source}: hil = {' and '.join(map(repr, protocols))}: a live fleet "
                         "serves one simulator protocol (mavfleet run flies a mix)")  # fmt: skip
    for v in vehicles:
        if not v.hil:
            continue
        rule = port_rule(v.hil)
        port = rule.port(vehicle_instance(v.id, first_instance))
        if v.hil_port and v.hil_port != port:
            raise ValueError(f"--scenario {scenario.source}: vehicle {v.id}: hil_port = {v.hil_port}: "
                             f"a live fleet serves this vehicle's simulator port on {port} ({rule.base} + "
                             f"{'' if rule.stride == 1 else f'{rule.stride} x '}instance)")  # fmt: skip
    return {
        "first_instance": first,
        "hil": protocols[0] if protocols else None,
        "hil_sysids": tuple(instance_sysid(vehicle_instance(v.id, first_instance)) for v in vehicles if v.hil),
        "count": len(ids),
        "home": sim.origin,
        "layout_ned_m": tuple(v.start_ned_m for v in vehicles),
        "seed": sim.sim.seed,
        "seed_ids": tuple(ids),
        "setups": tuple(sim.setup(i) for i in ids),
        "world": sim.world,
    }
