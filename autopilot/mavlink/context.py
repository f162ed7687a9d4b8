"""What a MAVLink service may use: send, broadcast, refuse with a reason, time, a read-only vehicle view.

Every service of the endpoint (commands, parameters, missions, offboard, telemetry, ping) is
built on one ServiceContext and is handed the one piece of the flight software it acts on (the
commander, the parameter store, the offboard input); it reaches no other service through it.
The endpoint implements the context; services never see the endpoint.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Protocol

from pymavlink.dialects.v20 import common as mavlink

from mavfleet.autopilot.autopilot import Autopilot, ControlStatus
from mavfleet.autopilot.commander import Commander, CommanderStatus
from mavfleet.autopilot.estimator import Estimate
from mavfleet.autopilot.events import Severity
from mavfleet.autopilot.hal import BaroSample, BatterySample, GpsSample, ImuSample, MagSample
from mavfleet.autopilot.imu_status import ImuStatus
from mavfleet.autopilot.mavlink.frames import Payload, PayloadEncoder
from mavfleet.autopilot.mavlink.links import Link
from mavfleet.autopilot.setpoints import TrajectorySetpoint
from mavfleet.logs.geodesy import GeodeticPoint, LocalTangentPlane

Handler = Callable[[Link, mavlink.MAVLink_message], None]


@dataclass
class EndpointStats:
    """Frame counters of one endpoint (SYS_STATUS reports them)."""

    frames_in: int = 0
    frames_out: int = 0
    bad_frames: int = 0  # CRC errors, garbage, truncated
    mavlink1_frames: int = 0
    other_target: int = 0  # addressed to another system or component
    refused: int = 0  # commands and setpoints refused
    handler_errors: int = 0  # messages whose handler raised (a bug: answered FAILED where a command)
    bad_signature: int = 0  # with signing on: unsigned, wrongly signed or replayed frames, dropped

    @property
    def dropped(self) -> int:
        return self.bad_frames + self.mavlink1_frames + self.bad_signature


class VehicleView(CommanderStatus):
    """The vehicle as the MAVLink services read it: state, never a way to change it.

    Positions are in the autopilot's local frame (NED m from its GPS origin), times in
    microseconds since boot.
    """

    def __init__(self, autopilot: Autopilot, truth: Callable[[], object] | None = None) -> None:
        self._ap = autopilot
        self._truth = truth
        self._frame: LocalTangentPlane | None = None
        self._geodetic: tuple[object, tuple[float, float, float] | None] = (None, None)  # (estimate, its lat, lon, alt)

    @property
    def rotor_count(self) -> int:
        return self._ap.rotor_count

    @property
    def commander(self) -> Commander:
        return self._ap.commander

    @property
    def in_failsafe(self) -> bool:
        return self._ap.commander.failsafe is not None

    @property
    def landed(self) -> bool:
        return self._ap.land_detector.landed

    @property
    def landing(self) -> bool:
        task = self._ap.commander.task
        return task is not None and task.landing

    @property
    def preflight_ok(self) -> bool:
        """Whether the vehicle could arm now, in the mode it is in (SYS_STATUS's PREARM_CHECK health, as PX4)."""
        return not self._ap.commander.arming_failures()

    @property
    def manual_control_ok(self) -> bool:
        """Whether manual control (MANUAL_CONTROL, as a joystick or RC) is coming in."""
        return self._ap.commander.sticks_fresh()

    @property
    def estimate(self) -> Estimate | None:
        return self._ap.estimate

    @property
    def last_gps(self) -> GpsSample | None:
        return self._ap.last_gps

    @property
    def last_battery(self) -> BatterySample | None:
        return self._ap.last_battery

    @property
    def last_imu(self) -> ImuSample | None:
        return self._ap.last_imu

    @property
    def last_mag(self) -> MagSample | None:
        return self._ap.last_mag

    @property
    def last_baro(self) -> BaroSample | None:
        return self._ap.last_baro

    @property
    def imu_status(self) -> ImuStatus:
        return self._ap.imu_status

    @property
    def control(self) -> ControlStatus:
        """The cascade's last setpoints and rotor commands."""
        return self._ap.status

    @property
    def gps_test_ratio(self) -> float:
        """The last GPS fix's horizontal innovation over the estimator's gate (> 1: the fix was rejected)."""
        return self._ap.estimator.position.gps_test_ratio

    @property
    def thrust(self) -> float:
        """Collective thrust command, 0..1."""
        return self._ap.status.thrust

    @property
    def trajectory_setpoint(self) -> TrajectorySetpoint | None:
        return self._ap.status.trajectory

    @property
    def origin(self) -> GeodeticPoint | None:
        """The local frame's origin (GPS_GLOBAL_ORIGIN), None before the estimator set it."""
        return self._ap.origin

    def frame(self) -> LocalTangentPlane | None:
        """The local frame's tangent plane, None before the origin is set."""
        origin = self._ap.origin
        if origin is None:
            return None
        frame = self._frame
        if frame is None or (frame.origin is not origin and frame.origin != origin):
            self._frame = frame = LocalTangentPlane(origin)
        return frame

    def estimated_geodetic(self) -> tuple[float, float, float] | None:
        """The estimate's position as latitude, longitude (degrees) and altitude AMSL (m), None before the origin is
        set; computed once per estimate for the messages that carry it."""
        est = self._ap.estimate
        seen, point = self._geodetic
        if seen is not est or est is None:
            frame = self.frame()
            point = frame.to_lat_lon_alt(*est.position_ned_m) if frame is not None and est is not None else None
            self._geodetic = (est, point)
        return point

    def home_local(self) -> tuple[float, float, float]:
        """Home in the local frame: where the vehicle armed, or the origin before that."""
        home = self._ap.commander.home
        return home if home is not None else (0.0, 0.0, 0.0)

    def home_alt_m(self) -> float:
        """Home altitude AMSL (m); 0 before the origin is set."""
        frame = self.frame()
        return frame.to_geodetic(*self.home_local()).alt_m if frame else 0.0

    def truth(self) -> object | None:
        """Ground truth (a sitl TruthState) on simulated vehicles, None on others."""
        return self._truth() if self._truth is not None else None


class ServiceContext(Protocol):
    """The endpoint as a service sees it."""

    sysid: int
    stats: EndpointStats
    vehicle: VehicleView
    msg: PayloadEncoder  # builds messages to send (msg.heartbeat_encode(...)); sending packs them per link

    @property
    def time_us(self) -> int: ...

    @property
    def time_s(self) -> float: ...

    @property
    def time_boot_ms(self) -> int: ...

    @property
    def links(self) -> list[Link]: ...

    def send(self, link: Link, msg: mavlink.MAVLink_message | Payload) -> None:
        """Send one message on one link."""

    def send_all(self, link: Link, msgs: Sequence[mavlink.MAVLink_message | Payload]) -> None:
        """Send each message on one link, in order."""

    def encoder(self, link: Link) -> mavlink.MAVLink:
        """The link's pymavlink encoder: its system and component id, and its sequence number (the next frame's)."""

    def send_packed(self, link: Link, data: bytes, frames: int) -> None:
        """Send frames packed elsewhere (the compiled streams: stream_packer), `frames` whole unsigned frames in
        `data`, numbered from the link's sequence number as it was, which the caller has advanced past them."""

    def broadcast(self, msg: mavlink.MAVLink_message | Payload) -> None:
        """Send one message on every link."""

    def statustext(self, severity: Severity, text: str, is_event: bool = False) -> None:
        """Tell every link (STATUSTEXT, chunked as the message requires; ended with a tab if it is an event's)."""

    def refuse(self, text: str) -> None:
        """Count a refused request and say why (STATUSTEXT WARNING)."""

    def refused(self) -> None:
        """Count a refused request whose reason is told elsewhere."""
