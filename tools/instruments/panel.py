"""One vehicle's instrument data, from MAVLink telemetry: what the panel draws, each field checked.

HEARTBEAT gives the flight mode (PX4's custom mode by its MAVLink name, e.g. AUTO.LOITER; another autopilot's custom
mode number) and whether the vehicle is armed; ATTITUDE gives roll and pitch (rad) and yaw; VFR_HUD the heading
(deg), climb (m/s) and altitude; ALTITUDE the AMSL and relative altitudes (m); GLOBAL_POSITION_INT the same from
the position (mm, cdeg, cm/s) when ALTITUDE is not streamed. A field that is NaN or out of its range is invalid
(NaN here), and so is everything once its message is STALE_S old: the instrument that needs it then shows its
flag.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as M

from mavfleet.autopilot.mavlink.px4 import mode_from_custom

NAN = math.nan
STALE_S = 2.0
STANDARD_HPA = 1013.25


@dataclass
class PanelState:
    """roll, pitch: rad (right wing down, nose up positive); heading_deg 0..360 true; altitudes m (AMSL and
    above home); climb_m_s up positive; baro_hpa the altimeter setting (Kollsman window)."""

    roll_rad: float = NAN
    pitch_rad: float = NAN
    heading_deg: float = NAN
    alt_amsl_m: float = NAN
    alt_rel_m: float = NAN
    climb_m_s: float = NAN
    baro_hpa: float = STANDARD_HPA
    mode: str = ""  # the flight mode's name; "" until a heartbeat came, or once it is stale
    armed: bool | None = None  # None: not known (no fresh heartbeat)


def _within(x: float, lo: float, hi: float) -> float:
    return float(x) if isinstance(x, (int, float)) and math.isfinite(x) and lo <= x <= hi else NAN


class VehicleTelemetry:
    """The latest valid value of each field, with the wall time it came (for staleness)."""

    def __init__(self, sysid: int) -> None:
        self.sysid = sysid
        self.state = PanelState()
        self.updated_at: dict[str, float] = {}  # message type -> wall s
        self.version = 0  # bumped on every message: the page redraws only what changed

    def take(self, msg, now_s: float) -> None:
        kind = msg.get_type()
        s = self.state
        if kind == "HEARTBEAT":
            s.mode = mode_name(msg.autopilot, msg.custom_mode)
            s.armed = bool(msg.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
        elif kind == "ATTITUDE":
            s.roll_rad = _within(msg.roll, -math.pi, math.pi)
            s.pitch_rad = _within(msg.pitch, -math.pi / 2, math.pi / 2)
        elif kind == "VFR_HUD":
            s.heading_deg = _within(msg.heading, 0, 360) % 360  # NaN stays NaN
            s.climb_m_s = _within(msg.climb, -100.0, 100.0)
            if "ALTITUDE" not in self.updated_at:
                s.alt_amsl_m = _within(msg.alt, -500.0, 20000.0)
        elif kind == "ALTITUDE":
            s.alt_amsl_m = _within(msg.altitude_amsl, -500.0, 20000.0)
            s.alt_rel_m = _within(msg.altitude_relative, -1000.0, 20000.0)
        elif kind == "GLOBAL_POSITION_INT":
            if "ALTITUDE" not in self.updated_at:
                s.alt_amsl_m = _within(msg.alt * 1e-3, -500.0, 20000.0)
                s.alt_rel_m = _within(msg.relative_alt * 1e-3, -1000.0, 20000.0)
            if "VFR_HUD" not in self.updated_at:
                s.heading_deg = NAN if msg.hdg == 65535 else _within(msg.hdg * 0.01, 0, 360) % 360  # 65535: unknown
                s.climb_m_s = _within(-msg.vz * 0.01, -100.0, 100.0)
        else:
            return
        self.updated_at[kind] = now_s
        self.version += 1

    def current(self, now_s: float) -> PanelState:
        """The state with every field whose messages are all stale made invalid."""
        fresh = {k for k, t in self.updated_at.items() if now_s - t < STALE_S}
        s = self.state
        attitude = "ATTITUDE" in fresh
        heading = fresh & {"VFR_HUD", "GLOBAL_POSITION_INT"}
        altitude = fresh & {"ALTITUDE", "VFR_HUD", "GLOBAL_POSITION_INT"}
        return PanelState(
            s.roll_rad if attitude else NAN,
            s.pitch_rad if attitude else NAN,
            s.heading_deg if heading else NAN,
            s.alt_amsl_m if altitude else NAN,
            s.alt_rel_m if fresh & {"ALTITUDE", "GLOBAL_POSITION_INT"} else NAN,
            s.climb_m_s if heading else NAN,
            s.baro_hpa,
            s.mode if "HEARTBEAT" in fresh else "",
            s.armed if "HEARTBEAT" in fresh else None,
        )


def mode_name(autopilot: int, custom_mode: int) -> str:
    """A HEARTBEAT's mode as a ground station names it: PX4's by its MAVLink name (main mode in bits 16-23, sub
    mode in 24-31: autopilot.modes), any other autopilot's custom mode as its number."""
    if autopilot == M.MAV_AUTOPILOT_PX4:
        mode = mode_from_custom((custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF)
        if mode is not None:
            return mode.label
    return f"mode {custom_mode}"


def status_line(s: PanelState) -> str:
    """The panel's title line after the vehicle: its flight mode and whether it is armed, as a ground station's
    toolbar says them."""
    if s.armed is None:
        return "no heartbeat"
    return f"{s.mode} · {'ARMED' if s.armed else 'disarmed'}"
