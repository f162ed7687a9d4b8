"""Controller plug-ins: a user class in place of one level of the cascade, with the built-in as the failsafe.

A plug-in is named `module:Class` per level (`SimVehicle(plugins={"attitude": "mypkg.ctl:Geometric"})`,
`mavfleet sitl --plugin attitude=mypkg.ctl:Geometric`). The class is built with the vehicle's
ParameterStore (or with no argument) and has one method, `update(setpoint, estimate, dt)`:

- `position`: TrajectorySetpoint (NED m, m/s, m/s^2; NaN on a free axis) -> velocity setpoint
  (NED m/s), three floats;
- `velocity`: TrajectorySetpoint with the velocity to fly (position NaN; the acceleration
  feed-forward and yaw of the trajectory) -> AttitudeSetpoint (quaternion body FRD to NED,
  collective thrust 0..1, yaw-rate feed-forward rad/s);
- `attitude`: AttitudeSetpoint -> body rate setpoint (rad/s, FRD), three floats;
- `rate`: body rate setpoint (rad/s, FRD) -> torque, PX4-normalised (FRD), three floats;
- `mixer`: (thrust 0..1, torque) -> one motor output (0..1) per rotor.

`estimate` is the estimator's Estimate (NED from the local origin, body FRD), `dt` the level's period (s):
the MPC_LOOP_HZ period for position and velocity, the IMU_GYRO_RATEMAX period for the others.

A plug-in that raises, returns something else (a wrong length, a NaN, an output outside its range) or
takes longer than its level's period (wall time) is dropped for good: a CRITICAL event (STATUSTEXT)
names it and why, and the built-in controller of that level takes over from the next tick. The vehicle
flies on; nothing a plug-in does stops the process.
"""

from __future__ import annotations

import importlib
import math
import time
from collections.abc import Callable
from dataclasses import dataclass

from mavfleet.autopilot.params import ParameterStore
from mavfleet.autopilot.setpoints import AttitudeSetpoint

LEVELS = ("position", "velocity", "attitude", "rate", "mixer")


class PluginError(ValueError):
    """A plug-in could not be loaded: the message names the level, the spec and why."""


@dataclass
class _Loaded:
    spec: str
    instance: object


class Plugins:
    """The vehicle's plug-ins by level; `call` runs one, or says (None) that the built-in must."""

    def __init__(self, specs: dict[str, str], params: ParameterStore, report: Callable[[str], None]) -> None:
        self._report = report
        self._active: dict[str, _Loaded] = {}
        for level, spec in (specs or {}).items():
            self._active[level] = _Loaded(spec, load(level, spec, params))

    def __contains__(self, level: str) -> bool:
        return level in self._active

    def call(self, level: str, setpoint, estimate, dt: float, rotors: int = 4):
        """The plug-in's output, checked; None if the level has none (any more): the built-in flies it."""
        plugin = self._active.get(level)
        if plugin is None:
            return None
        t0 = time.perf_counter()
        try:
            out = plugin.instance.update(setpoint, estimate, dt)
            problem = _check(level, out, rotors)
        except Exception as exc:  # noqa: BLE001 - whatever a user's code raises, the vehicle flies on
            problem = f"raised {type(exc).__name__}: {exc}"
            out = None
        elapsed = time.perf_counter() - t0
        if problem is None and elapsed > dt:
            problem = f"took {elapsed * 1e3:.1f} ms, over its {dt * 1e3:.1f} ms period"
        if problem is not None:
            del self._active[level]
            self._report(f"Plug-in {level} ({plugin.spec}) {problem}: built-in {level} control takes over")
            return None
        return out


def load(level: str, spec: str, params: ParameterStore):
    """Import `module:Class` and build it with the parameters (or with nothing)."""
    if level not in LEVELS:
        raise PluginError(f"plug-in level {level!r}: expected one of {', '.join(LEVELS)}")
    module_name, sep, class_name = str(spec).partition(":")
    if not sep or not module_name or not class_name:
        raise PluginError(f"plug-in {level}={spec!r}: expected module:Class")
    try:
        module = importlib.import_module(module_name)
    except Exception as exc:  # noqa: BLE001 - an import error in the user's module is theirs to read
        raise PluginError(f"plug-in {level}={spec}: cannot import {module_name}: {type(exc).__name__}: {exc}") from None
    cls = getattr(module, class_name, None)
    if cls is None or not callable(getattr(cls, "update", None)):
        raise PluginError(f"plug-in {level}={spec}: {module_name} has no class {class_name} with update()")
    try:
        try:
            return cls(params)
        except TypeError:
            return cls()
    except Exception as exc:  # noqa: BLE001
        raise PluginError(f"plug-in {level}={spec}: building it raised {type(exc).__name__}: {exc}") from None


def _check(level: str, out, rotors: int) -> str | None:
    """Why the output is not what the level must return, or None."""
    if level == "velocity":
        if not isinstance(out, AttitudeSetpoint):
            return f"returned {type(out).__name__}, not an AttitudeSetpoint"
        values = [*out.quaternion, out.thrust]
        if not all(math.isfinite(v) for v in values):
            return "returned a non-finite attitude setpoint"
        if not 0.0 <= out.thrust <= 1.0 or abs(math.sqrt(sum(q * q for q in out.quaternion)) - 1.0) > 1e-3:
            return "returned a thrust outside 0..1 or a quaternion that is not a unit one"
        return None
    expected = rotors if level == "mixer" else 3
    try:
        values = [float(v) for v in out]
    except (TypeError, ValueError):
        return f"returned {type(out).__name__}, not {expected} numbers"
    if len(values) != expected:
        return f"returned {len(values)} values, not {expected}"
    if not all(math.isfinite(v) for v in values):
        return "returned a NaN or an infinity"
    if level == "mixer" and not all(0.0 <= v <= 1.0 for v in values):
        return "returned a motor output outside 0..1"
    return None
