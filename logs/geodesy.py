"""Geodetic origin and the local NED tangent plane around it (WGS84)."""

from __future__ import annotations

import math
from dataclasses import dataclass

WGS84_A = 6378137.0  # m, semi-major axis
WGS84_E2 = 6.69437999014e-3  # first eccentricity squared


@dataclass(frozen=True)
class GeodeticPoint:
    """A WGS84 position: latitude and longitude in degrees, altitude above mean sea level in m."""

    lat_deg: float
    lon_deg: float
    alt_m: float

    def __post_init__(self) -> None:
        for name in ("lat_deg", "lon_deg", "alt_m"):
            value = getattr(self, name)
            if not math.isfinite(value):
                raise ValueError(f"home.{name} must be finite, got {value!r}")
        if not -90.0 < self.lat_deg < 90.0:
            raise ValueError(f"home.lat_deg must be in (-90, 90), got {self.lat_deg!r}")
        if not -180.0 <= self.lon_deg <= 180.0:
            raise ValueError(f"home.lon_deg must be in [-180, 180], got {self.lon_deg!r}")

    def astuple(self) -> tuple[float, float, float]:
        return (self.lat_deg, self.lon_deg, self.alt_m)

    @classmethod
    def parse(cls, text: str) -> GeodeticPoint:
        """Parse "LAT,LON,ALT" (degrees, degrees, metres AMSL)."""
        parts = text.split(",")
        if len(parts) != 3:
            raise ValueError(f"home must be LAT,LON,ALT, got {text!r}")
        try:
            lat, lon, alt = (float(p) for p in parts)
        except ValueError:
            raise ValueError(f"home must be three numbers LAT,LON,ALT, got {text!r}") from None
        return cls(lat, lon, alt)


PX4_DEFAULT_HOME = GeodeticPoint(47.397742, 8.545594, 488.0)  # PX4 SITL's default home (Zurich)
DEG_TO_RAD = math.pi / 180.0


class LocalTangentPlane:
    """Maps small NED offsets (m) around an origin to geodetic coordinates and back.

    Uses the WGS84 meridian and prime-vertical radii at the origin: exact to millimetres
    within a few kilometres, which is the scale a SITL fleet flies at.
    """

    def __init__(self, origin: GeodeticPoint) -> None:
        self.origin = origin
        lat = math.radians(origin.lat_deg)
        s = math.sin(lat)
        w = math.sqrt(1.0 - WGS84_E2 * s * s)
        self._r_north = WGS84_A * (1.0 - WGS84_E2) / (w * w * w) + origin.alt_m  # m per rad lat
        self._r_east = (WGS84_A / w + origin.alt_m) * math.cos(lat)  # m per rad lon

    def to_geodetic(self, north_m: float, east_m: float, down_m: float) -> GeodeticPoint:
        return GeodeticPoint(*self.to_lat_lon_alt(north_m, east_m, down_m))

    def to_lat_lon_alt(self, north_m: float, east_m: float, down_m: float) -> tuple[float, float, float]:
        """to_geodetic's latitude, longitude (degrees) and altitude AMSL (m) as they are, unchecked (telemetry's, at
        its rates: a GeodeticPoint checks its values when it is made)."""
        o = self.origin
        return (
            o.lat_deg + math.degrees(north_m / self._r_north),
            o.lon_deg + math.degrees(east_m / self._r_east),
            o.alt_m - down_m,
        )

    def to_ned(self, lat_deg, lon_deg, alt_m):
        """NED (m) of a geodetic point; floats or numpy arrays alike (x * pi/180 is what math.radians does)."""
        o = self.origin
        return (
            (lat_deg - o.lat_deg) * DEG_TO_RAD * self._r_north,
            (lon_deg - o.lon_deg) * DEG_TO_RAD * self._r_east,
            o.alt_m - alt_m,
        )
