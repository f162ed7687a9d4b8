"""The same-run baseline of the benchmarks: bare JSBSim stepping one of our airframes, nothing else.

    speed = bare_jsbsim("quad_x", 30.0)                  # simulated seconds per wall second
    speed = bare_jsbsim_in_turn("quad_x", 64, 2.0)       # of each of 64 models stepped in turn

The airframe's model as the vehicles load it, at the physics rate they run (1 kHz), hovering on constant
rotor commands in a Python loop of fdm.run() alone: what JSBSim itself allows on this machine at this moment.
One model alone runs from the CPU's caches. A fleet worker steps its vehicles in turn, a control period of
physics each, and 64 models do not fit in a core's caches: each of 64 stepped so ran 31 % slower than one
alone (21.9 against 15.1 us a control period, on the development machine), so a fleet's bare limit is the
second figure's.
"""

from __future__ import annotations

import statistics
import time

import jsbsim

from mavfleet.sitl import load_airframe
from mavfleet.sitl.physics_rate import DEFAULT_PHYSICS_RATE_HZ
from mavfleet.sitl.quadrotor import _silence_jsbsim

PHYSICS_RATE_HZ = DEFAULT_PHYSICS_RATE_HZ  # the vehicles' own default
CONTROL_RATE_HZ = 250  # a fleet vehicle's control rate: it steps its physics this often


def bare_jsbsim(airframe: str, sim_seconds: float, physics_rate_hz: int = PHYSICS_RATE_HZ) -> float:
    """Simulated seconds per wall second of JSBSim alone, hovering on constant commands."""
    run = _hovering_model(airframe, physics_rate_hz).run
    steps = round(sim_seconds * physics_rate_hz)
    t0 = time.perf_counter()
    for _ in range(steps):
        run()
    return sim_seconds / (time.perf_counter() - t0)


def bare_jsbsim_in_turn(
    airframe: str, models: int, sim_seconds: float, blocks: int = 5, physics_rate_hz: int = PHYSICS_RATE_HZ
) -> float:
    """Simulated seconds per wall second of each of `models` JSBSim models, hovering on constant commands, stepped
    in turn a control period each (physics_rate_hz / 250 steps, as sitl.quadrotor.QuadrotorSim.advance): the median
    of `blocks` blocks of sim_seconds."""
    fdms = [_hovering_model(airframe, physics_rate_hz) for _ in range(models)]
    turns = round(sim_seconds * CONTROL_RATE_HZ)
    steps = physics_rate_hz // CONTROL_RATE_HZ
    return statistics.median(sim_seconds / step_in_turn(fdms, turns, steps) for _ in range(blocks))


def step_in_turn(fdms: list[jsbsim.FGFDMExec], turns: int, steps: int) -> float:
    """Wall seconds taken to step each model `steps` physics steps in turn, `turns` times over: as a fleet worker
    steps its vehicles, a control period each."""
    runs = [fdm.run for fdm in fdms]
    t0 = time.perf_counter()
    for _ in range(turns):
        for run in runs:
            for _ in range(steps):
                run()
    return time.perf_counter() - t0


def _hovering_model(airframe: str, physics_rate_hz: int) -> jsbsim.FGFDMExec:
    """The airframe's model 10 ft above the ground, its rotors at the hover command."""
    af = load_airframe(airframe)
    _silence_jsbsim()
    folder = af.folder
    fdm = jsbsim.FGFDMExec(str(folder.parent))
    fdm.set_debug_level(0)
    fdm.set_dt(1.0 / physics_rate_hz)
    fdm.load_model_with_paths(folder.name, str(folder.parent), str(folder.parent), str(folder))
    fdm["ic/h-agl-ft"] = 10.0
    fdm.run_ic()
    for i in range(len(af.rotors)):
        fdm[f"rotors/rotor-{i + 1}/cmd-norm"] = af.hover_command
    return fdm
