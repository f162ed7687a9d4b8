"""A formation scenario's simulated world, per vehicle: what `mavfleet run` and `mavfleet sitl --scenario` build.

Both read the same keys through here (airframe, mass_scale, wind, turbulence, GPS preset, noise,
disturbances, physics rate), so a scenario flies the same vehicles in lockstep and in a live fleet.
"""

from __future__ import annotations

from mavfleet.formation.scenario import Scenario, ScenarioError, VehicleSpec
from mavfleet.sitl.disturbance import Disturbance
from mavfleet.sitl.link_faults import LinkFaults
from mavfleet.sitl.sensors import NoiseConfig
from mavfleet.sitl.vehicle_setup import VehicleSetup
from mavfleet.sitl.wind import WindConfig
from mavfleet.sitl.world import WorldSpec, parse_world


def vehicle_setup(scenario: Scenario, vehicle: VehicleSpec) -> VehicleSetup:
    sim = scenario.sim
    noise = NoiseConfig.with_gps(sim.gps) if sim.noise == "default" else NoiseConfig.zero()
    wind = WindConfig(vehicle.wind_ned_m_s or sim.wind_ned_m_s, sim.turbulence_m_s)
    disturbances = tuple(
        Disturbance(d.start_s, d.duration_s, d.force_ned_n) for d in scenario.disturbances if d.vehicle == vehicle.id
    )
    plugins = tuple(sorted((vehicle.plugins or {}).items()))
    try:
        return VehicleSetup(vehicle.airframe, noise, wind, vehicle.mass_scale, disturbances, plugins,
                            sim.physics_rate_hz)  # fmt: skip
    except ValueError as exc:
        raise ValueError(f"vehicle {vehicle.id}: {exc}") from None


def vehicle_seed(scenario: Scenario, vehicle: VehicleSpec) -> int:
    """Vehicle i's noise seed, seed * 1000 + i, in lockstep and live alike."""
    return scenario.sim.seed * 1000 + vehicle.id


def link_faults(scenario: Scenario) -> LinkFaults:
    """The scenario's link loss and delay (sim.link_*), for lockstep and live fleets alike."""
    s = scenario.sim
    return LinkFaults(s.link_loss, s.link_latency_ms, s.link_jitter_ms)


def world_spec(scenario: Scenario) -> WorldSpec | None:
    """The scenario's actors and contact model ([[actor]], [world]), checked; None when it has no actors."""
    if not scenario.actors and not scenario.world:
        return None
    try:
        return parse_world(scenario.actors, scenario.world, scenario.origin)
    except (TypeError, ValueError) as exc:
        raise ScenarioError(f"{scenario.source}: {exc}") from None
