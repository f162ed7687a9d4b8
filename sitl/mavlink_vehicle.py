"""A simulated vehicle with its MAVLink endpoint: SimVehicle + MavlinkEndpoint on given links."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

from mavfleet.autopilot.events import Severity
from mavfleet.autopilot.mathutil import euler_from_quat
from mavfleet.autopilot.mavlink import Link, MavlinkEndpoint, UdpLink
from mavfleet.autopilot.mavlink.signing import SigningStore
from mavfleet.sitl.records import Record
from mavfleet.sitl.vehicle import SimVehicle


class MavlinkVehicle:
    """Steps the physics and autopilot, then lets the endpoint read and answer its links.

    With `record` set, every frame, event and the control-rate state go to record(...) (sitl.records).
    """

    def __init__(
        self,
        vehicle: SimVehicle,
        sysid: int,
        links: list[Link],
        record: Callable[[Record], None] | None = None,
        signing_store: SigningStore | None = None,
        signing_key: bytes | None = None,
        strict_handlers: bool = False,
    ):
        """strict_handlers: an exception in the endpoint's message handlers propagates (MavlinkEndpoint)."""
        self.vehicle = vehicle
        self.strict_handlers = strict_handlers
        self.record = record
        self._signing = (signing_store, signing_key)
        self._euler_sp: tuple = (None, None)  # the last attitude setpoint and its euler angles (state_fields)
        self.endpoint = self._endpoint(sysid, links)
        self.endpoint.update(vehicle.sim.time_us)

    def _endpoint(self, sysid: int, links: list[Link]) -> MavlinkEndpoint:
        v = self.vehicle
        store, key = self._signing
        return MavlinkEndpoint(v.autopilot, sysid, links, truth=v.sim.truth,
                               on_frame=self._on_frame if self.record else None,
                               on_text=self._on_text if self.record else None,
                               signing_store=store, signing_key=key,
                               strict_handlers=self.strict_handlers)  # fmt: skip

    @property
    def sysid(self) -> int:
        return self.endpoint.sysid

    def tick(self) -> None:
        self.vehicle.control()
        self.vehicle.step_physics()
        self.end_tick()

    def end_tick(self) -> None:
        """After the physics (SimVehicle.end_tick): the endpoint reads and answers its links, the state is recorded."""
        self.vehicle.end_tick()
        if self.vehicle.autopilot is not self.endpoint.autopilot:  # it rebooted: a fresh endpoint, the same links
            self.endpoint = self._endpoint(self.endpoint.sysid, self.endpoint.links)
        self.endpoint.update(self.vehicle.sim.time_us)
        if self.record is not None:
            self.record(("state", self.vehicle.sim.time_us, self.sysid, self.state_fields()))

    def fail(self, error: BaseException) -> str:
        """The vehicle stops for good: an EMERGENCY STATUSTEXT on every link and an error event in the log.

        Returns the line for the terminal. The links stay open until close(), so the text goes out.
        """
        text = f"Vehicle stopped: internal error: {type(error).__name__}: {error}"
        try:
            self.endpoint.statustext(Severity.EMERGENCY, text[:200])
        except Exception:  # noqa: BLE001 - a broken endpoint must not hide the first error
            if self.record is not None:
                self.record(("event", self.vehicle.sim.time_us, self.sysid, int(Severity.EMERGENCY), text))
        return f"vehicle {self.sysid} stopped at t={self.vehicle.sim.time_us / 1e6:.3f} s: {text}"

    def state(self) -> dict:
        """Ground truth, rotor commands, armed and mode (logs.schemas.VEHICLE_STATE)."""
        v = self.vehicle
        t = v.sim.truth()
        status = v.autopilot.status
        return {
            "time_us": t.time_us,
            "position_ned_m": list(t.position_ned_m),
            "velocity_ned_m_s": list(t.velocity_ned_m_s),
            "euler_rad": list(t.euler_rad),
            "rates_frd_rad_s": list(t.rates_frd_rad_s),
            "lat_deg": t.lat_deg,
            "lon_deg": t.lon_deg,
            "alt_m": t.alt_m,
            "rotor_rpm": list(t.rotor_rpm),
            "rotor_commands": list(status.commands),
            "on_ground": t.on_ground,
            "armed": v.armed,
            "mode": v.mode.label,
            "euler_sp_rad": _finite(euler_from_quat(status.attitude.quaternion)) if status.attitude else None,
            "rates_sp_frd_rad_s": _finite(status.rates_sp),
            "velocity_sp_ned_m_s": _finite(status.trajectory.velocity_ned_m_s) if status.trajectory else None,
        }

    def state_fields(self) -> tuple:
        """state() as the log records it: logs.state_codec.encode_fields' arguments, straight from the truth."""
        v = self.vehicle
        t = v.sim.truth()
        status = v.autopilot.status
        att, traj = status.attitude, status.trajectory
        if att is not self._euler_sp[0]:  # the attitude setpoint changes at the outer loop's rate, not every tick
            self._euler_sp = (att, euler_from_quat(att.quaternion) if att else None)
        return (t.time_us, t.position_ned_m, t.velocity_ned_m_s, t.euler_rad, t.rates_frd_rad_s, t.lat_deg, t.lon_deg,
                t.alt_m, t.rotor_rpm, status.commands, t.on_ground, v.armed, v.mode.label, self._euler_sp[1],
                status.rates_sp, traj.velocity_ned_m_s if traj else None)  # fmt: skip

    def _on_frame(self, direction: str, link: Link, data: bytes) -> None:
        self.record(("frame", self.vehicle.sim.time_us, self.sysid, link.name, direction, bytes(data)))

    def _on_text(self, severity: int, text: str) -> None:
        self.record(("event", self.vehicle.sim.time_us, self.sysid, severity, text))

    # -- what a fleet worker asks of any vehicle it steps (sitl.hil.HilVehicle answers the same) ---
    @property
    def physics(self):  # sitl.quadrotor.QuadrotorSim
        return self.vehicle.sim

    def crash(self, what: str) -> None:
        """An impact the world detected: the autopilot's failure detector stops the motors."""
        self.vehicle.crash(what)

    @property
    def control_rate_hz(self) -> int:
        return int(self.vehicle.params["IMU_GYRO_RATEMAX"])

    @property
    def dropped(self) -> int:
        """Frames received and dropped (malformed, foreign, unsigned)."""
        return self.endpoint.stats.dropped

    @property
    def refused(self) -> int:
        return self.endpoint.stats.refused

    @property
    def flying(self) -> bool:
        return self.vehicle.armed and not self.vehicle.landed

    def udp_links(self) -> list:
        """The vehicle's UDP sockets (links.UdpLink), under any fault injection wrapped around them."""
        links = [getattr(link, "link", link) for link in self.endpoint.links]
        return [link for link in links if isinstance(link, UdpLink)]

    def close(self) -> None:
        self.endpoint.signing.close()  # the signing timestamp persists
        for link in self.endpoint.links:
            link.close()


def tick_all(vehicles: Sequence, tick_other: Callable[[object], object] = lambda v: v.tick()) -> dict:
    """One control period of every vehicle, part by part: the sensors of all the MavlinkVehicles, then their
    estimators, then the rest of their flight software, then their physics, then each vehicle's end of tick
    (endpoint and record) in the order given. A vehicle of another kind (sitl.hil.HilVehicle, whose controls
    come over its link) runs whole, as tick_other(v), in that last pass; so the frames leave in the order of
    `vehicles`, as if each had ticked whole in turn.

    Each vehicle's own parts run in its order and nothing in one vehicle's flight software reads another's
    state, so every vehicle flies as it would ticked whole. Running each part for the whole worker keeps
    JSBSim's code and ours each in the CPU caches, and so do the sensors and the estimator in passes of their
    own, not inside the flight software's (`python -m mavfleet.tools.bench.tick` measures a vehicle-tick).

    Returns the vehicles that raised, with their exception; each is left out of the rest of the tick, the
    others tick on (a fleet worker flies them on; a lockstep run raises).
    """
    failed: dict = {}
    ours = [(v, v.vehicle) for v in vehicles if isinstance(v, MavlinkVehicle)]
    for part in _SIM_PARTS:  # called as SimVehicle's functions, without a wrapper each
        for v, sim in ours:
            if not failed or v not in failed:
                try:
                    part(sim)
                except Exception as exc:  # noqa: BLE001 - the caller decides what a vehicle's fault does
                    failed[v] = exc
    for v in vehicles:
        if not failed or v not in failed:
            try:
                v.end_tick() if isinstance(v, MavlinkVehicle) else tick_other(v)
            except Exception as exc:  # noqa: BLE001
                failed[v] = exc
    return failed


# a control period's parts of a SimVehicle, in order; MavlinkVehicle.end_tick follows
_SIM_PARTS = (SimVehicle.sense, SimVehicle.run_estimator, SimVehicle.fly, SimVehicle.step_physics)


def _finite(values) -> list[float | None]:
    """JSON has no NaN: a free axis of a setpoint is null."""
    return [x if math.isfinite(x) else None for x in values]
