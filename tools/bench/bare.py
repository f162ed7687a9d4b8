"""The same-run baseline of the benchmarks: bare JSBSim stepping one of our airframes, nothing else.

    speed = bare_jsbsim("quad_x", 30.0)   # simulated seconds per wall second

The airframe's model as the vehicles load it, at the physics rate they run (1 kHz), hovering on constant
rotor commands in a Python loop of fdm.run() alone: what JSBSim itself allows on this machine at this moment.
"""

from __future__ import annotations

import time

import jsbsim

from mavfleet.sitl import load_airframe
from mavfleet.sitl.quadrotor import _silence_jsbsim

PHYSICS_RATE_HZ = 1000


def bare_jsbsim(airframe: str, sim_seconds: float) -> float:
    """Simulated seconds per wall second of JSBSim alone, hovering on constant commands."""
    af = load_airframe(airframe)
    _silence_jsbsim()
    folder = af.folder
    fdm = jsbsim.FGFDMExec(str(folder.parent))
    fdm.set_debug_level(0)
    fdm.set_dt(1.0 / PHYSICS_RATE_HZ)
    fdm.load_model_with_paths(folder.name, str(folder.parent), str(folder.parent), str(folder))
    fdm["ic/h-agl-ft"] = 10.0
    fdm.run_ic()
    for i in range(len(af.rotors)):
        fdm[f"rotors/rotor-{i + 1}/cmd-norm"] = af.hover_command
    steps = round(sim_seconds * PHYSICS_RATE_HZ)
    run = fdm.run
    t0 = time.perf_counter()
    for _ in range(steps):
        run()
    return sim_seconds / (time.perf_counter() - t0)
