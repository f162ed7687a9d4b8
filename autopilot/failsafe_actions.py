"""PX4's values of the failsafe action parameters, as enums.

They follow src/modules/commander/failsafe/failsafe.h of PX4-Autopilot: geofence_violation_action
(GF_ACTION), gcs_connection_loss_failsafe_mode (NAV_DLL_ACT and NAV_RCL_ACT), offboard_loss_failsafe_mode
(COM_OBL_RC_ACT) and LowBatteryAction (COM_LOW_BAT_ACT). Our parameters take the values their ranges in
autopilot/params.py allow.
"""

from __future__ import annotations

from enum import IntEnum


class GeofenceAction(IntEnum):
    """GF_ACTION: what a geofence breach does."""

    NONE = 0
    WARNING = 1
    HOLD = 2
    RETURN = 3
    TERMINATE = 4
    LAND = 5


class LinkLossAction(IntEnum):
    """NAV_DLL_ACT (data link) and NAV_RCL_ACT (manual control): what losing the link does."""

    DISABLED = 0
    HOLD = 1
    RETURN = 2
    LAND = 3
    TERMINATE = 5
    DISARM = 6


class LowBatteryAction(IntEnum):
    """COM_LOW_BAT_ACT: what a critical battery does (RETURN_OR_LAND: return at critical, land at emergency)."""

    WARNING = 0
    RETURN = 1  # deprecated in PX4
    LAND = 2
    RETURN_OR_LAND = 3


class OffboardLossAction(IntEnum):
    """COM_OBL_RC_ACT: what losing the offboard setpoint stream does (the first three need manual control; without
    it NAV_RCL_ACT decides, as PX4's Failsafe::checkModeFallback)."""

    POSITION = 0
    ALTITUDE = 1
    STABILIZED = 2
    RETURN = 3
    LAND = 4
    HOLD = 5
    TERMINATE = 6
    DISARM = 7
