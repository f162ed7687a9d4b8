"""Wind: a steady mean wind plus Dryden turbulence, both from JSBSim's atmosphere model."""

from __future__ import annotations

import math
from dataclasses import dataclass

from mavfleet.sitl.units import M_TO_FT

# JSBSim's atmosphere/turb-type: 3 is the MIL-F-8785C / MIL-HDBK-1797 Dryden model.
_TURB_MILSPEC_DRYDEN = 3
_TURB_NONE = 0


@dataclass(frozen=True)
class WindConfig:
    """Wind for one run.

    mean_ned_m_s: velocity of the air mass in NED (m/s); (0, 5, 0) is air moving east, i.e. a
        west wind of 5 m/s.
    turbulence_m_s: the wind speed at 6 m (20 ft) that sets the Dryden low-altitude turbulence
        intensity (sigma ~ 0.1 of it horizontally); 0 turns turbulence off.
    """

    mean_ned_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    turbulence_m_s: float = 0.0

    def __post_init__(self) -> None:
        if len(self.mean_ned_m_s) != 3 or not all(math.isfinite(v) for v in self.mean_ned_m_s):
            raise ValueError(f"wind.mean_ned_m_s must be three finite numbers, got {self.mean_ned_m_s!r}")
        if not math.isfinite(self.turbulence_m_s) or not 0.0 <= self.turbulence_m_s <= 30.0:
            raise ValueError(f"wind.turbulence_m_s must be in [0, 30] m/s, got {self.turbulence_m_s!r}")

    @classmethod
    def steady(cls, north_m_s: float = 0.0, east_m_s: float = 0.0, gusts_m_s: float = 0.0) -> WindConfig:
        return cls((north_m_s, east_m_s, 0.0), gusts_m_s)

    def apply(self, fdm) -> None:  # a jsbsim.FGFDMExec
        """Write the wind into a JSBSim instance (feet per second)."""
        n, e, d = self.mean_ned_m_s
        fdm["atmosphere/wind-north-fps"] = n * M_TO_FT
        fdm["atmosphere/wind-east-fps"] = e * M_TO_FT
        fdm["atmosphere/wind-down-fps"] = d * M_TO_FT
        if self.turbulence_m_s > 0.0:
            fdm["atmosphere/turb-type"] = _TURB_MILSPEC_DRYDEN
            fdm["atmosphere/turbulence/milspec/windspeed_at_20ft_AGL-fps"] = self.turbulence_m_s * M_TO_FT
            fdm["atmosphere/turbulence/milspec/severity"] = 3
        else:
            fdm["atmosphere/turb-type"] = _TURB_NONE
