"""How one simulated vehicle is built: its airframe, the world it flies in, and what its autopilot does not know.

The same setup builds a vehicle for a lockstep run and for a live fleet, so a scenario's
mismatch and disturbances fly the same way in both.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from mavfleet.autopilot.plugins import LEVELS as PLUGIN_LEVELS
from mavfleet.logs.geodesy import GeodeticPoint
from mavfleet.sitl.airframe import load_airframe
from mavfleet.sitl.disturbance import Disturbance
from mavfleet.sitl.physics_rate import DEFAULT_PHYSICS_RATE_HZ, check_physics_rate
from mavfleet.sitl.quadrotor import QuadrotorSim
from mavfleet.sitl.sensors import NoiseConfig
from mavfleet.sitl.vehicle import SimVehicle
from mavfleet.sitl.wind import WindConfig

SEEDS_PER_RUN = 1000  # vehicle sysids and the run's other generators stay below it


def vehicle_seed(run_seed: int, sysid: int) -> int:
    """The seed of vehicle `sysid`'s generators in a run seeded `run_seed`, in lockstep and live fleets alike:
    run_seed * 1000 + sysid, so the same run seed gives every vehicle the same noise wherever it flies."""
    return run_seed * SEEDS_PER_RUN + sysid


@dataclass(frozen=True)
class VehicleSetup:
    """airframe: a shipped name or a folder; mass_scale: the true mass over the airframe's (> 0);
    disturbances: forces timed from arming (mavfleet.sitl.disturbance); plugins: controllers of the
    user's in place of levels of the cascade; physics_rate_hz: JSBSim steps per second, a multiple of the
    autopilot's control rate (IMU_GYRO_RATEMAX, 250 Hz by default); params: (name, value) of the autopilot's
    parameters the scenario sets (over the airframe's)."""

    airframe: str = "quad_x"
    noise: NoiseConfig = field(default_factory=NoiseConfig)
    wind: WindConfig = field(default_factory=WindConfig)
    mass_scale: float = 1.0
    disturbances: tuple[Disturbance, ...] = ()
    plugins: tuple[tuple[str, str], ...] = ()  # (level, "module:Class"): user controllers (autopilot.plugins)
    physics_rate_hz: int = DEFAULT_PHYSICS_RATE_HZ
    params: tuple[tuple[str, float], ...] = ()

    def __post_init__(self) -> None:
        load_airframe(self.airframe)  # a bad name fails here, naming the file
        if not self.mass_scale > 0:
            raise ValueError(f"mass_scale must be > 0, got {self.mass_scale!r}")
        check_physics_rate(self.physics_rate_hz)
        for level, _spec in self.plugins:
            if level not in PLUGIN_LEVELS:
                raise ValueError(f"plugins.{level}: not a level ({', '.join(PLUGIN_LEVELS)})")

    def _physics(self, home: GeodeticPoint, seed: int) -> dict[str, Any]:
        """QuadrotorSim's keywords for this vehicle at `home`, seeded `seed`: what its physics and sensors are."""
        return {"home": home, "wind": self.wind, "noise": self.noise, "seed": seed,
                "physics_rate_hz": self.physics_rate_hz, "mass_scale": self.mass_scale}  # fmt: skip

    def physics(self, home: GeodeticPoint, seed: int) -> QuadrotorSim:
        """The vehicle's physics and sensors alone, for an external flight controller (mavfleet.sitl.hil):
        the plug-ins and disturbances, which need our autopilot, are not part of it."""
        return QuadrotorSim(self.airframe, **self._physics(home, seed))

    def build(
        self, home: GeodeticPoint, seed: int, params: dict[str, float] | None = None, outer_loop_phase: int = 0
    ) -> SimVehicle:
        """The vehicle with our autopilot: the same physics, and the autopilot's parameters (the setup's, then
        `params` over them), plug-ins, phase."""
        params = {**dict(self.params), **(params or {})} or None
        return SimVehicle(self.airframe, params=params, trace=False, disturbances=self.disturbances,
                          outer_loop_phase=outer_loop_phase, plugins=dict(self.plugins),
                          **self._physics(home, seed))  # fmt: skip
