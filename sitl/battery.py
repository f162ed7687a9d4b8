"""A LiPo flight battery drained by the rotors' electric power.

Power per rotor from momentum theory, P = T^1.5 / sqrt(2 rho A) / (FM * eta), with figure
of merit FM = 0.6 and motor+ESC efficiency eta = 0.8 (typical of small multirotor props);
avionics draw 3 W. Open-circuit cell voltage falls linearly from 4.2 V (full) to 3.5 V
(empty); the sag under load is current times internal resistance.
"""

from __future__ import annotations

import math

from mavfleet.autopilot.hal import BatterySample
from mavfleet.sitl.airframe import Airframe

FIGURE_OF_MERIT = 0.6
DRIVE_EFFICIENCY = 0.8
AVIONICS_W = 3.0
CELL_FULL_V, CELL_EMPTY_V = 4.2, 3.5
CELL_RESISTANCE_OHM = 0.008
AIR_DENSITY = 1.225  # kg/m^3, sea level; altitude effects are below this model's accuracy


class Battery:
    def __init__(self, airframe: Airframe) -> None:
        self.cells = airframe.battery.cells
        self.capacity_mah = airframe.battery.capacity_mah
        self.consumed_mah = 0.0
        self.current_a = 0.0
        self._k = [r.k_n_per_rpm2 for r in airframe.rotors]
        self._inv_sqrt_2rhoA = [
            1.0 / math.sqrt(2 * AIR_DENSITY * math.pi * (r.diameter_m / 2) ** 2) for r in airframe.rotors
        ]

    @property
    def remaining(self) -> float:
        """State of charge, 0..1."""
        return max(0.0, 1.0 - self.consumed_mah / self.capacity_mah)

    @property
    def voltage_v(self) -> float:
        cell = CELL_EMPTY_V + (CELL_FULL_V - CELL_EMPTY_V) * self.remaining
        return self.cells * (cell - self.current_a * CELL_RESISTANCE_OHM)

    def drain(self, rotor_rpm: tuple[float, ...], dt_s: float) -> None:
        """Draw the power the rotors need at these speeds for dt_s seconds."""
        power = AVIONICS_W
        for k, c, rpm in zip(self._k, self._inv_sqrt_2rhoA, rotor_rpm, strict=True):
            thrust = k * rpm * rpm
            power += thrust * math.sqrt(thrust) * c / (FIGURE_OF_MERIT * DRIVE_EFFICIENCY)
        open_circuit = self.cells * (CELL_EMPTY_V + (CELL_FULL_V - CELL_EMPTY_V) * self.remaining)
        self.current_a = power / open_circuit
        self.consumed_mah += self.current_a * dt_s / 3.6

    def sample(self, time_us: int) -> BatterySample:
        return BatterySample(time_us, self.voltage_v, self.current_a, self.remaining, self.consumed_mah, self.cells)
