"""`mavfleet airframe`: the parameters that tell another flight controller what our vehicle is.

    mavfleet airframe quad_x --for px4 > quad_x.px4         # param set-default lines (an airframe file, the shell)
    mavfleet airframe quad_x --for ardupilot > quad_x.parm  # NAME VALUE (sim_vehicle.py --add-param-file, param load)

PX4's come from sitl.airframe.autopilot_defaults (the rotor layout measured from the JSBSim frame, the thrust curve,
the battery, the airframe's autopilot.toml); ArduPilot's from sitl.ardupilot_json.ardupilot_defaults (frame class and
type, motor outputs, the PWM range and thrust curve the JSON port maps, the hover throttle, SIM_RATE_HZ).
"""

from __future__ import annotations

import argparse

from mavfleet.sitl.airframe import autopilot_defaults, available_airframes, load_airframe
from mavfleet.sitl.ardupilot_json import ardupilot_defaults
from mavfleet.sitl.physics_rate import DEFAULT_PHYSICS_RATE_HZ, check_physics_rate

AUTOPILOTS = ("px4", "ardupilot")


def add_arguments(ap: argparse.ArgumentParser) -> None:
    ap.add_argument("name", help=f"a shipped airframe ({', '.join(available_airframes())}) or a folder")
    ap.add_argument("--for", dest="autopilot", choices=AUTOPILOTS, default="px4", help="whose parameters (default px4)")
    ap.add_argument("--physics-rate", type=int, default=DEFAULT_PHYSICS_RATE_HZ, metavar="HZ",
                    help="the vehicle's physics rate, for ArduPilot's SIM_RATE_HZ (default "
                    f"{DEFAULT_PHYSICS_RATE_HZ})")  # fmt: skip


def parameter_lines(name: str, autopilot: str, physics_rate_hz: int = DEFAULT_PHYSICS_RATE_HZ) -> list[str]:
    """The airframe's parameters for that autopilot, a line each in its own file format."""
    airframe = load_airframe(name)
    if autopilot == "ardupilot":
        check_physics_rate(physics_rate_hz, name="--physics-rate")
        params = ardupilot_defaults(airframe, physics_rate_hz)
        head = (
            f"# ArduCopter parameters for mavfleet's {airframe.name} on the JSON port (mavfleet sitl --hil ardupilot)"
        )
        return [head, *(f"{k} {_number(v)}" for k, v in params.items())]
    params = autopilot_defaults(airframe)
    head = f"# PX4 parameters for mavfleet's {airframe.name} on the simulator port (mavfleet sitl --hil)"
    return [head, *(f"param set-default {k} {_number(v)}" for k, v in params.items())]


def _number(value: float) -> str:
    return str(int(value)) if float(value).is_integer() else f"{value:g}"


def run(args: argparse.Namespace) -> int:
    print("\n".join(parameter_lines(args.name, args.autopilot, args.physics_rate)))
    return 0
