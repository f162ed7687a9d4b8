"""The commander's failsafes, each after PX4's: position loss, the attitude failure detector, the geofence, data
link loss, manual control loss, offboard loss and the battery. Each watches the vehicle every tick, says once
what it saw (PX4's words), and acts through the commander's one mode switch (Commander.failsafe_to). When one
acts, it is announced as PX4's failsafe framework announces it (failsafe/framework.cpp, FailsafeBase::notifyUser:
the failsafe event with its action and cause, and the text "Failsafe activated"); a text of ours that PX4 does
not send goes to the log only.

The actions are PX4's parameter values (autopilot.failsafe_actions, after PX4's
src/modules/commander/failsafe/failsafe.h).
"""

from __future__ import annotations

import math
from typing import Protocol

from mavfleet.autopilot.estimator import Estimate
from mavfleet.autopilot.events import EventLogLevel, FailsafeAction, FailsafeCause, Px4Event, Severity
from mavfleet.autopilot.failsafe_actions import GeofenceAction, LinkLossAction, LowBatteryAction, OffboardLossAction
from mavfleet.autopilot.geofence import Geofence
from mavfleet.autopilot.mathutil import Vec3
from mavfleet.autopilot.modes import FlightMode
from mavfleet.autopilot.params import ParameterStore


class FailsafeHost(Protocol):
    """What the failsafes read of their commander and how they act through it (Commander implements it)."""

    params: ParameterStore
    armed: bool
    mode: FlightMode
    home: Vec3 | None
    offboard_time_s: float  # when the last offboard setpoint came (s)
    failsafe: str | None  # the failsafe in effect
    intended: FlightMode  # the user's intended mode

    @property
    def landed(self) -> bool: ...

    def report(self, severity: Severity, text: str, internal: bool = False, px4: Px4Event | None = None) -> None: ...

    def failsafe_to(self, mode: FlightMode, why: str) -> None: ...

    def switch_mode(self, mode: FlightMode, why: str) -> None: ...

    def disarm_now(self, text: str) -> None: ...

    def resume_intended(self, why: str) -> None: ...

    def sticks_fresh(self) -> bool: ...


# the mode each link-loss action flies (NAV_DLL_ACT, NAV_RCL_ACT)
LINK_LOSS_MODE = {LinkLossAction.HOLD: FlightMode.AUTO_LOITER, LinkLossAction.RETURN: FlightMode.AUTO_RTL,
                  LinkLossAction.LAND: FlightMode.AUTO_LAND}  # fmt: skip
OFFBOARD_LOSS_MODE = {OffboardLossAction.POSITION: FlightMode.POSCTL, OffboardLossAction.RETURN: FlightMode.AUTO_RTL,
                      OffboardLossAction.LAND: FlightMode.AUTO_LAND,
                      OffboardLossAction.HOLD: FlightMode.AUTO_LOITER}  # fmt: skip
RC_LOSS_AS_OFFBOARD_LOSS = {LinkLossAction.HOLD: OffboardLossAction.HOLD,
                            LinkLossAction.RETURN: OffboardLossAction.RETURN,
                            LinkLossAction.LAND: OffboardLossAction.LAND}  # fmt: skip
GEOFENCE_MODE = {GeofenceAction.HOLD: FlightMode.AUTO_LOITER, GeofenceAction.RETURN: FlightMode.AUTO_RTL,
                 GeofenceAction.LAND: FlightMode.AUTO_LAND}  # fmt: skip
# the framework's action for each mode a failsafe flies (failsafe/framework.cpp, modeFromAction the other way)
MODE_ACTION = {FlightMode.AUTO_LOITER: FailsafeAction.HOLD, FlightMode.AUTO_RTL: FailsafeAction.RTL,
               FlightMode.AUTO_LAND: FailsafeAction.LAND,
               FlightMode.POSCTL: FailsafeAction.FALLBACK_POSCTRL}  # fmt: skip
# a critical battery's COM_LOW_BAT_ACT in the air: the mode it flies
BATTERY_CRITICAL_MODE = {
    LowBatteryAction.LAND: FlightMode.AUTO_LAND,
    LowBatteryAction.RETURN_OR_LAND: FlightMode.AUTO_RTL,
}
# the battery warnings' own events (notifyUser, action Warn): name, log level
BATTERY_WARNING_EVENT = {
    FailsafeCause.LOW_BATTERY_LEVEL: ("commander_failsafe_enter_low_bat", EventLogLevel.WARNING),
    FailsafeCause.CRITICAL_BATTERY_LEVEL: ("commander_failsafe_enter_crit_bat_warn", EventLogLevel.CRITICAL),
    FailsafeCause.EMERGENCY_BATTERY_LEVEL: ("commander_failsafe_enter_crit_low_bat_warn", EventLogLevel.EMERGENCY),
}


def failsafe_event(action: FailsafeAction, cause: FailsafeCause, intended: FlightMode) -> Px4Event:
    """The event PX4 sends when a failsafe acts at once (FailsafeBase::notifyUser without a delayed Hold), with
    the user's intended mode as its custom_mode."""
    mode, critical, warning = intended.custom_mode, EventLogLevel.CRITICAL, EventLogLevel.WARNING
    if cause is FailsafeCause.GENERIC:
        if action is FailsafeAction.WARN:
            return Px4Event("commander_failsafe_enter_generic_warn", (mode,), warning)
        return Px4Event("commander_failsafe_enter_generic", (mode, action), critical, warning)
    if action is FailsafeAction.WARN:
        if cause in BATTERY_WARNING_EVENT:
            name, level = BATTERY_WARNING_EVENT[cause]
            return Px4Event(name, (), level, EventLogLevel.INFO)
        return Px4Event("commander_failsafe_enter_warn", (mode, cause), warning)
    return Px4Event("commander_failsafe_enter", (mode, action, cause), critical, warning)


class Failsafes:
    """The failsafes of one commander and what each has seen."""

    def __init__(self, commander: FailsafeHost) -> None:
        self.commander = commander
        self.params = commander.params
        self.geofence = Geofence()
        self.battery_level = 0  # 0 fine, 1 low, 2 critical, 3 emergency: each announced once
        self._breached = False
        self._position_lost = False
        self._tilt_since_s: float | None = None
        self._gcs_seen_s: float | None = None  # the last ground-station heartbeat
        self._link_lost = False
        self._offboard_fallback: OffboardLossAction | None = None  # the offboard-loss action in effect

    def check(self, est: Estimate, landed: bool, t: float) -> None:
        """Every failsafe that watches the vehicle each tick, at simulation time t (s)."""
        self._check_position(est, landed)
        self._check_attitude(est, landed, t)
        self._check_geofence(est, landed)
        self._check_data_link(landed, t)
        self._check_manual_loss(landed)
        self._check_offboard(t)

    def _check_position(self, est: Estimate, landed: bool) -> None:
        """No local position in the air: descend level (PX4's Descend), said once; back when it returns."""
        c = self.commander
        if est.position_valid or not c.armed or landed:
            if self._position_lost and est.position_valid:
                self._position_lost = False
                c.report(Severity.NOTICE, "Local position regained")
            return
        if not self._position_lost:
            self._position_lost = True
            c.report(Severity.CRITICAL, "Failsafe: no local position, descending", internal=True)
            self._activated(FailsafeAction.DESCEND)
            if c.mode is FlightMode.AUTO_LAND:
                c.failsafe = "position loss"
            else:
                c.failsafe_to(FlightMode.AUTO_LAND, "position loss")

    def _check_attitude(self, est: Estimate, landed: bool, t: float) -> None:
        """PX4's failure detector: roll or pitch beyond FD_FAIL_R/P for FD_FAIL_*_TTRI stops the motors."""
        c = self.commander
        if not c.armed or landed:
            self._tilt_since_s = None
            return
        roll, pitch, _ = est.euler()
        p = self.params
        over_r, over_p = abs(math.degrees(roll)) > p["FD_FAIL_R"], abs(math.degrees(pitch)) > p["FD_FAIL_P"]
        if not (over_r or over_p):
            self._tilt_since_s = None
            return
        if self._tilt_since_s is None:
            self._tilt_since_s = t
        if t - self._tilt_since_s >= min(
            p["FD_FAIL_R_TTRI"] if over_r else 99.0, p["FD_FAIL_P_TTRI"] if over_p else 99.0
        ):
            c.report(Severity.EMERGENCY, "Critical failure detected: attitude failure, motors stopped")
            c.disarm_now("Disarmed by the failure detector")

    def set_geofence(self, fence: Geofence) -> None:
        self.geofence = fence
        self._breached = False

    def outside(self, p: Vec3) -> str | None:
        """Why the local point p (NED m) is outside the fence or PX4's GF_MAX_HOR_DIST / GF_MAX_VER_DIST from home
        (src/modules/navigator/geofence.cpp), None inside."""
        n, e, d = p
        why = self.geofence.breach((n, e))
        home = self.commander.home or (0.0, 0.0, 0.0)
        hor, ver = self.params["GF_MAX_HOR_DIST"], self.params["GF_MAX_VER_DIST"]
        if why is None and hor > 0 and math.hypot(n - home[0], e - home[1]) > hor:
            why = f"more than GF_MAX_HOR_DIST {hor:g} m from home"
        if why is None and ver > 0 and home[2] - d > ver:
            why = f"higher than GF_MAX_VER_DIST {ver:g} m above home"
        return why

    def _check_geofence(self, est: Estimate, landed: bool) -> None:
        """A breach of the fence or of GF_MAX_HOR/VER_DIST triggers GF_ACTION once, until back inside."""
        c = self.commander
        if not c.armed or landed or not est.position_valid:
            return
        why = self.outside(est.position_ned_m)
        if why is None:
            self._breached = False
            return
        if self._breached:
            return
        self._breached = True
        action = GeofenceAction(int(self.params["GF_ACTION"]))
        if action is GeofenceAction.NONE:
            return
        c.report(Severity.CRITICAL, f"Geofence violated: {why}")
        if action in GEOFENCE_MODE:
            self._activated(MODE_ACTION[GEOFENCE_MODE[action]])
            c.failsafe_to(GEOFENCE_MODE[action], "geofence")
        elif action is GeofenceAction.WARNING:
            self._activated(FailsafeAction.WARN)
        elif action is GeofenceAction.TERMINATE:
            self._activated(FailsafeAction.TERMINATE)
            c.report(Severity.EMERGENCY, "Flight termination: geofence")
            c.disarm_now("Disarmed: flight termination")

    def gcs_heartbeat(self, t: float) -> None:
        """A ground station's HEARTBEAT arrived at t (s): the data-link failsafe watches only once one has."""
        self._gcs_seen_s = t
        if self._link_lost:
            self._link_lost = False
            self.commander.report(Severity.INFO, "Data link regained")

    def _check_data_link(self, landed: bool, t: float) -> None:
        """PX4's data-link loss: no GCS heartbeat for COM_DL_LOSS_T in the air -> NAV_DLL_ACT, said once."""
        c = self.commander
        action = LinkLossAction(int(self.params["NAV_DLL_ACT"]))
        if self._gcs_seen_s is None or self._link_lost or action is LinkLossAction.DISABLED or not c.armed or landed:
            return
        if t - self._gcs_seen_s <= self.params["COM_DL_LOSS_T"]:
            return
        self._link_lost = True
        c.report(Severity.CRITICAL, "Connection to ground station lost")  # Commander.cpp's, before the failsafe's
        self._activated(MODE_ACTION[LINK_LOSS_MODE[action]], FailsafeCause.GCS_CONNECTION_LOSS)
        c.failsafe_to(LINK_LOSS_MODE[action], "data link loss")

    def _check_manual_loss(self, landed: bool) -> None:
        """PX4's RC loss in a manual mode: no MANUAL_CONTROL for COM_RC_LOSS_T -> NAV_RCL_ACT, said once."""
        c = self.commander
        if c.mode is not FlightMode.POSCTL or not c.armed or c.sticks_fresh():
            return
        action = LinkLossAction.DISABLED if landed else LinkLossAction(int(self.params["NAV_RCL_ACT"]))
        c.report(Severity.CRITICAL, "Manual control lost", internal=True)
        mode = LINK_LOSS_MODE.get(action, FlightMode.AUTO_LOITER)  # disabled (or on the ground): hold, since
        self._activated(MODE_ACTION[mode], FailsafeCause.MANUAL_CONTROL_LOSS)  # without sticks POSCTL cannot go on
        c.failsafe_to(mode, "manual control loss")

    def _check_offboard(self, t: float) -> None:
        """PX4's offboard loss (src/modules/commander/failsafe/failsafe.cpp, checkModeFallback, and framework.cpp):
        no setpoint for COM_OF_LOSS_T while the user's mode is Offboard falls back as COM_OBL_RC_ACT says, saying
        "Failsafe activated"; the fallback lasts while the stream is lost, and the vehicle flies Offboard again
        when the setpoints come back (its clear condition is WhenConditionClears)."""
        c = self.commander
        lost = t - c.offboard_time_s > self.params["COM_OF_LOSS_T"]
        if not c.armed or c.intended is not FlightMode.OFFBOARD:
            self._offboard_fallback = None
            return
        if lost and self._offboard_fallback is None:
            action = self._offboard_loss_action()
            self._offboard_fallback = action
            if action is OffboardLossAction.DISARM:
                self._activated(FailsafeAction.DISARM)
                c.disarm_now("Disarmed by failsafe")
            elif action is OffboardLossAction.TERMINATE:
                self._activated(FailsafeAction.TERMINATE)
                c.report(Severity.EMERGENCY, "Flight termination: offboard loss")
                c.disarm_now("Disarmed by lockdown")
            else:
                self._activated(MODE_ACTION[OFFBOARD_LOSS_MODE[action]])
                c.failsafe_to(OFFBOARD_LOSS_MODE[action], "offboard loss")
        elif not lost and self._offboard_fallback is not None:
            self._offboard_fallback = None
            if c.failsafe == "offboard loss":
                c.resume_intended("offboard setpoints back")

    def _offboard_loss_action(self) -> OffboardLossAction:
        """COM_OBL_RC_ACT resolved as PX4's checkModeFallback and getSelectedAction do: a manual-control fallback
        without manual control becomes NAV_RCL_ACT's action (disabled: the intended mode cannot run, so Return);
        Altitude and Stabilized, which this vehicle does not fly, fall through PX4's chain to Hold."""
        p = self.params
        action = OffboardLossAction(int(p["COM_OBL_RC_ACT"]))
        if action > OffboardLossAction.STABILIZED:
            return action
        if not self.commander.sticks_fresh():
            return RC_LOSS_AS_OFFBOARD_LOSS.get(LinkLossAction(int(p["NAV_RCL_ACT"])), OffboardLossAction.RETURN)
        return OffboardLossAction.POSITION if action is OffboardLossAction.POSITION else OffboardLossAction.HOLD

    def observe_battery(self, remaining: float) -> None:
        """Low, critical and emergency battery (BAT_LOW_THR, BAT_CRIT_THR, BAT_EMERGEN_THR), each announced
        once with PX4's words; at critical COM_LOW_BAT_ACT acts."""
        c, p = self.commander, self.params
        level = 3 if remaining <= p["BAT_EMERGEN_THR"] else 2 if remaining <= p["BAT_CRIT_THR"] else (
            1 if remaining <= p["BAT_LOW_THR"] else 0)  # fmt: skip
        if level <= self.battery_level:
            return
        self.battery_level = level
        action = LowBatteryAction(int(p["COM_LOW_BAT_ACT"]))
        flying = c.armed and not c.landed
        if level == 1:
            c.report(Severity.WARNING, "Low battery level! Return advised", internal=True)
            self._activated(FailsafeAction.WARN, FailsafeCause.LOW_BATTERY_LEVEL)
        elif level == 2:
            then = {LowBatteryAction.LAND: " Landing", LowBatteryAction.RETURN_OR_LAND: " Returning"}.get(action, "")
            c.report(Severity.CRITICAL, "Critical battery level!" + then, internal=True)
            mode = BATTERY_CRITICAL_MODE.get(action) if flying else None
            self._activated(MODE_ACTION[mode] if mode else FailsafeAction.WARN, FailsafeCause.CRITICAL_BATTERY_LEVEL)
            if mode:
                c.failsafe_to(mode, "battery critical")
        else:
            c.report(Severity.EMERGENCY, "Emergency battery level! Landing immediately", internal=True)
            lands = flying and action in (LowBatteryAction.LAND, LowBatteryAction.RETURN_OR_LAND)
            self._activated(
                FailsafeAction.LAND if lands else FailsafeAction.WARN, FailsafeCause.EMERGENCY_BATTERY_LEVEL
            )
            if lands:
                c.failsafe_to(FlightMode.AUTO_LAND, "battery emergency")

    def _activated(self, action: FailsafeAction, cause: FailsafeCause = FailsafeCause.GENERIC) -> None:
        """Say that a failsafe acts, as PX4's FailsafeBase::notifyUser: its event, then "Failsafe activated"."""
        c = self.commander
        c.report(Severity.CRITICAL, "Failsafe activated", px4=failsafe_event(action, cause, c.intended))
