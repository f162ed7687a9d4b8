"""ArduPilot's JSON simulator interface: ArduPilot SITL (`--model JSON`) flies one of our simulated vehicles.

What is read and sent follows ArduPilot's libraries/SITL/SIM_JSON.cpp, SIM_JSON.h and
libraries/SITL/examples/JSON/readme.md:

- the physics listens on UDP 9002 + 10 i for ArduPilot SITL instance i (libraries/AP_HAL_SITL/SITL_cmdline.cpp:
  SIM_OUT_PORT 9002, and `-I i` adds 10 i to every port) and answers to the address each packet came from;
- ArduPilot sends a binary servo packet per frame, little-endian: uint16 magic (18458 with 16 channels, 29569
  with 32 when SERVO_32_ENABLE = 1), uint16 frame_rate (Hz, its SIM_RATE_HZ), uint32 frame_count, uint16 pwm[16
  or 32] (us); it then waits for the answer (lockstep: ArduPilot's clock advances by the answer's timestamp);
- the answer is one line of compact JSON, preceded and ended by "\\n" (SIM_JSON's parser takes the text between
  the last two newlines and reads a vector with sscanf("[%f, %f, %f]") right after `"key":`, so there is no space
  after a colon): timestamp (s, physics time), imu.gyro (rad/s, body FRD), imu.accel_body (m/s^2, body FRD, the
  specific force: -9.81 on z at rest), position (m, NED from the vehicle's home), velocity (m/s, NED) and attitude
  (roll, pitch, yaw, rad). The state is the ground truth, the IMU averaged over the frame's physics steps: ArduPilot
  simulates its own sensors (GPS, barometer, compass, noise) from it, with its SIM_ parameters;
- frame counts, as ArduPilot's C++ example (libraries/SITL/examples/JSON/C++/libAP_JSON.cpp) handles them: the
  same count again is ArduPilot re-sending after a lost answer (it re-sends every second without an answer): the
  answer is sent again, the physics does not step; a count lower than the last is ArduPilot restarted: said, and
  flown on; a jump is frames lost on the way: counted, and the physics steps one frame.

PWM to rotor command: ArduCopter's quad X motors 1..4 (SERVO1..4_FUNCTION = 33..36, Motor1..4) are front right,
rear left, front left and rear right (libraries/AP_Motors/AP_MotorsMatrix.cpp, MOTOR_FRAME_TYPE_X), the airframes'
rotor-1..4 in that order; a command is (pwm - 1000) / 1000 clamped to 0..1 (MOT_PWM_MIN 1000, MOT_PWM_MAX 2000,
`ardupilot_defaults`), 0 us (no pulse) is a stopped motor.

Physics steps: each frame is 1 / frame_rate s; the physics steps whole periods of its own (1 / physics_rate_hz),
the rest carried to the next frame. With SIM_RATE_HZ equal to the physics rate (1000 Hz by default here; ArduPilot
4.5's default is 1200) every frame is one physics step; otherwise some frames step none (their answer repeats the
timestamp, and ArduPilot's clock waits) and a line says which SIM_RATE_HZ to set.

Bad input is dropped and counted (`JsonStats`), with a line on the terminal for the first of each kind: a packet of
another length or magic or with a frame rate of 0 is not answered; a packet whose motor pulses lie outside
0 or 500..2200 us (SERVOn_MIN and SERVOn_MAX's ranges) is answered with the physics stepped on the last good
commands. A controller silent for `controller_timeout_s` (wall) once it has started is lost: the motors cut, the
physics runs on a control period per tick; its next packet resumes the lockstep.
"""

from __future__ import annotations

import math
import select
import socket
import struct
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from mavfleet.autopilot.events import Severity
from mavfleet.autopilot.mavlink.links import _bound
from mavfleet.sitl.airframe import Airframe
from mavfleet.sitl.hil import LOCKSTEP_POLL_S, HilConfig
from mavfleet.sitl.physics_rate import DEFAULT_PHYSICS_RATE_HZ
from mavfleet.sitl.quadrotor import QuadrotorSim, TruthState
from mavfleet.sitl.records import external_state_fields

JSON_PORT_BASE = 9002  # ArduPilot SITL's SIM_OUT_PORT
ARDUPILOT_MAVLINK_TCP_BASE = 5760  # and its BASE_PORT: SERIAL0's MAVLink on TCP
INSTANCE_PORT_STRIDE = 10  # `-I i` adds 10 i to each of ArduPilot SITL's ports
MAGIC_16, MAGIC_32 = 18458, 29569
PACKETS = {MAGIC_16: struct.Struct("<HHI16H"), MAGIC_32: struct.Struct("<HHI32H")}  # SIM_JSON.h servo_packet_16/32
PACKET_SIZES = {p.size: magic for magic, p in PACKETS.items()}
PWM_MIN_US, PWM_MAX_US = 1000, 2000  # MOT_PWM_MIN, MOT_PWM_MAX: command 0 and 1
SPIN_ARM, SPIN_MIN = 0.05, 0.08  # MOT_SPIN_ARM, MOT_SPIN_MIN: ArduCopter's defaults are 0.10 and 0.15
PWM_VALID_US = (500, 2200)  # SERVOn_MIN's lowest and SERVOn_MAX's highest; 0 is no pulse
CONTROL_RATE_HZ = 250  # the fleet's tick: the physics advances a control period per tick, in frames
REPORT_EVERY = 1000  # after the first, every this many of a kind of bad packet gets a line


@dataclass
class JsonStats:
    packets: int = 0  # servo packets accepted
    bad_packets: int = 0  # another length or magic, or a frame rate of 0: not answered
    bad_pwm: int = 0  # a motor pulse outside 0 or 500..2200 us: answered on the last good commands
    duplicates: int = 0  # the last frame count again (ArduPilot re-sent): answered again, not stepped
    missed_frames: int = 0  # frame counts skipped
    restarts: int = 0  # a frame count below the last: ArduPilot restarted
    frames: int = 0  # frames stepped and answered
    steps: int = 0  # control periods simulated
    lost: int = 0  # times the controller was lost
    events: list[tuple[int, int, str]] = field(default_factory=list)  # (time_us, severity, text)


@dataclass(frozen=True, slots=True)
class ServoPacket:
    magic: int
    frame_rate_hz: int
    frame_count: int
    pwm_us: tuple[int, ...]


def parse_servo_packet(data: bytes) -> ServoPacket | str:
    """The packet, or why it is not one (a line for the terminal)."""
    magic = PACKET_SIZES.get(len(data))
    if magic is None:
        return f"a packet of {len(data)} bytes (a servo packet has 40, or 72 with SERVO_32_ENABLE)"
    fields = PACKETS[magic].unpack(data)
    if fields[0] != magic:
        return f"magic {fields[0]} in a {len(data)}-byte packet (expected {magic})"
    if fields[1] == 0:
        return "frame rate 0 Hz"
    return ServoPacket(fields[0], fields[1], fields[2], fields[3:])


def servo_packet(frame_count: int, pwm_us: list[int], frame_rate_hz: int = 1000) -> bytes:
    """The packet ArduPilot sends (16 channels, 32 if more are given): for controllers and tests of ours."""
    magic = MAGIC_32 if len(pwm_us) > 16 else MAGIC_16
    n = 32 if magic == MAGIC_32 else 16
    return PACKETS[magic].pack(magic, frame_rate_hz, frame_count, *pwm_us, *([0] * (n - len(pwm_us))))


def pwm_problem(pwm_us: tuple[int, ...]) -> int | None:
    """The first motor pulse outside 0 or PWM_VALID_US, or None."""
    low, high = PWM_VALID_US
    for p in pwm_us:
        if p and not low <= p <= high:
            return p
    return None


def rotor_commands(pwm_us: tuple[int, ...]) -> list[float]:
    """Motor pulses (us) as rotor commands 0..1: MOT_PWM_MIN is 0, MOT_PWM_MAX is 1, no pulse is 0."""
    span = PWM_MAX_US - PWM_MIN_US
    return [min(1.0, max(0.0, (p - PWM_MIN_US) / span)) if p else 0.0 for p in pwm_us]


# the answer's text, compact as json.dumps(separators=(",", ":")) writes it: the time to the microsecond (the physics
# clock's unit), the vectors to 9 significant digits (what a float32, SIM_JSON's Vector3f, holds); a format costs a
# third of json.dumps's, once a frame
_STATE = ('\n{"timestamp":%.6f,"imu":{"gyro":[%.9g,%.9g,%.9g],"accel_body":[%.9g,%.9g,%.9g]},"position":[%.9g,%.9g,'
          '%.9g],"velocity":[%.9g,%.9g,%.9g],"attitude":[%.9g,%.9g,%.9g]}\n')  # fmt: skip


def state_json(truth: TruthState) -> bytes:
    """The answer to a frame: the state after it, one line of compact JSON between newlines (the physics never holds
    a NaN, which JSON has no text for)."""
    values = (truth.time_us / 1e6, *truth.rates_frd_rad_s, *truth.accel_frd_m_s2, *truth.position_ned_m,
              *truth.velocity_ned_m_s, *truth.euler_rad)  # fmt: skip
    return (_STATE % values).encode()


def ardupilot_defaults(airframe: Airframe, physics_rate_hz: int = DEFAULT_PHYSICS_RATE_HZ) -> dict[str, float]:
    """ArduCopter's parameters for this frame, as a .parm file sets them (sim_vehicle.py --add-param-file, MAVProxy
    `param load`): a quad X (FRAME_CLASS 1, FRAME_TYPE 1) on SERVO1..4 as Motor1..4; the PWM range `rotor_commands`
    maps; MOT_THST_EXPO 1, since the rotors' thrust goes as the command squared (thrust ~ rpm^2, rpm = command x
    rpm_max); small spin-up outputs (a simulated rotor has no stall to keep clear of); MOT_THST_HOVER the throttle
    that hovers; and the simulator's rate (SIM_RATE_HZ) equal to the physics'."""
    if len(airframe.rotors) != 4:
        raise ValueError(f"airframe {airframe.name}: {len(airframe.rotors)} rotors; only a quad X is mapped")
    # ArduPilot's motor output is MOT_SPIN_MIN + (MOT_SPIN_MAX - MOT_SPIN_MIN) sqrt(throttle) with MOT_THST_EXPO 1
    # (libraries/AP_Motors/AP_MotorsMulticopter.cpp, thrust_to_actuator), MOT_SPIN_MAX 1 here (our rotors saturate at
    # command 1, not before): the throttle that gives the hover command
    spin_min = SPIN_MIN
    hover = ((airframe.hover_command - spin_min) / (1.0 - spin_min)) ** 2
    out: dict[str, float] = {"FRAME_CLASS": 1, "FRAME_TYPE": 1}
    out.update({f"SERVO{k}_FUNCTION": 32 + k for k in range(1, 5)})
    out.update(MOT_PWM_TYPE=0, MOT_PWM_MIN=PWM_MIN_US, MOT_PWM_MAX=PWM_MAX_US, MOT_THST_EXPO=1.0)
    out.update(MOT_THST_HOVER=round(hover, 3), MOT_SPIN_ARM=SPIN_ARM, MOT_SPIN_MIN=spin_min, MOT_SPIN_MAX=1.0)
    out.update(SIM_RATE_HZ=physics_rate_hz)
    return out


class ArduPilotJsonVehicle:
    """One vehicle's physics behind ArduPilot's JSON interface on a UDP port; ticked as a fleet ticks its vehicles."""

    control_rate_hz = CONTROL_RATE_HZ
    refused = 0  # there is no command to refuse on the simulator port

    def __init__(
        self,
        sim: QuadrotorSim,
        sysid: int,
        local: tuple[str, int],
        config: HilConfig | None = None,
        clock: Callable[[], float] = time.monotonic,
        on_event: Callable[[int, str], None] | None = None,
        record: Callable[[tuple], None] | None = None,
        tick_budget_s: float = 0.001,
    ) -> None:
        """local: the UDP address to listen on; config: the simulator ports' (sitl.hil.HilConfig: ArduPilot is lost
        after its controller_timeout_s without a servo packet, once it has started); record: as
        sitl.mavlink_vehicle.MavlinkVehicle's (the state at every control period, the packets in and the answers out,
        the events); tick_budget_s: in a live fleet, how long a tick waits for ArduPilot's next packet before the
        worker moves on (wall s)."""
        self.sim = sim
        self.sysid = sysid
        self.config = config or HilConfig()
        self.stats = JsonStats()
        self.record = record
        self.tick_budget_s = tick_budget_s
        self._clock = clock
        self._on_event = on_event
        self._sock = _bound(socket.SOCK_DGRAM, local, "ardupilot json")
        self._sock.setblocking(False)
        self.local = self._sock.getsockname()
        self._peer: tuple[str, int] | None = None
        self._last_count: int | None = None
        self._answer = b""
        self._owed_us = 0.0  # frame time not yet stepped (us): the rest of a frame shorter than a physics period
        self._rate_told: int | None = None
        self._period_us = 1_000_000 // CONTROL_RATE_HZ
        self._target_us = sim.time_us + self._period_us  # the end of the control period being served
        self._heard_wall = clock()
        self._done_between_ticks = False  # a live fleet's wait completed a control period since the last tick
        self.commands = [0.0] * len(sim.airframe.rotors)
        self.armed = False
        self.lost = False
        self.crashed = False

    @property
    def started(self) -> bool:
        """ArduPilot's first packet came: the physics follows its frames."""
        return self._peer is not None

    # -- what a fleet worker asks of any vehicle it steps (as sitl.mavlink_vehicle.MavlinkVehicle) ---
    @property
    def physics(self) -> QuadrotorSim:
        return self.sim

    @property
    def dropped(self) -> int:
        return self.stats.bad_packets + self.stats.bad_pwm

    @property
    def flying(self) -> bool:
        return self.armed and not self.sim.truth().on_ground

    def udp_links(self) -> list:
        return []  # the port's socket is read here, not by the worker's MAVLink poller

    @property
    def port_socket(self) -> socket.socket:
        """The port's socket, for a live fleet to wait on between its ticks (serve_waiting)."""
        return self._sock

    def tick(self) -> bool:
        """A live fleet's tick: serve ArduPilot's frames until the physics has stepped one control period, waiting
        for packets up to tick_budget_s; True if the period was completed. Between ticks the fleet answers the
        frames that come (serve_waiting), so the tick finds most of its period flown."""
        self._done_between_ticks = False
        while not self.started:
            if not self._read_one():
                return False
        return self._serve(time.perf_counter() + self.tick_budget_s)

    def serve_waiting(self) -> None:
        """The frames that came, answered without waiting for more: the control period being served, and the next
        one at most (the vehicle never runs more than a period ahead of its fleet's ticks)."""
        if not self._done_between_ticks and self._serve(0.0):
            self._done_between_ticks = True

    def step_in_lockstep(self, connect_timeout_s: float) -> None:
        """Serve frames until the physics has stepped one control period (ArduPilot's packets, or the controller
        lost and the period flown unflown). Raises TimeoutError if ArduPilot has not started within connect_timeout_s
        (wall s)."""
        started = time.monotonic()
        while not self._serve(math.inf if self.started else time.perf_counter() + 0.05):
            if not self.started and time.monotonic() - started > connect_timeout_s:
                host, port = self.local
                raise TimeoutError(f"vehicle {self.sysid}: no ArduPilot SITL sent to the JSON port udp {host}:{port} "
                                   f"within {connect_timeout_s:g} s (sim_vehicle.py --model JSON)")  # fmt: skip

    def _serve(self, deadline_wall: float) -> bool:
        """Frames until the control period is complete (True) or time.perf_counter() passes deadline_wall (False)."""
        poll_until = time.perf_counter() + LOCKSTEP_POLL_S
        while True:
            if self.sim.time_us >= self._target_us:
                self._period_done()
                return True
            if self._read_one():
                poll_until = time.perf_counter() + LOCKSTEP_POLL_S
                continue
            if self.started and not self.lost and self._clock() - self._heard_wall >= self.config.controller_timeout_s:
                self._lose()
            if self.lost:  # the period flown unflown, on the physics' own clock
                periods = (self._target_us - self.sim.time_us) // self.sim.physics_dt_us
                self.sim.step_n([0.0] * len(self.commands), periods)
                continue
            now = time.perf_counter()
            if now >= deadline_wall:
                return False
            if now < poll_until:
                continue
            select.select([self._sock], [], [], min(0.002, max(0.0, deadline_wall - now)))

    def _period_done(self) -> None:
        self.stats.steps += 1
        self._target_us += self._period_us
        if self.record is not None:
            t = self.sim.truth()
            self.record(("state", t.time_us, self.sysid, self._state_record(t)))

    # -- receiving --------------------------------------------------------------------------------
    def _read_one(self) -> bool:
        """The next packet waiting, answered; True if one came. One at a time: a control period's frames stop at its
        end, and what came after waits for the next period."""
        try:
            data, peer = self._sock.recvfrom(512)
        except (BlockingIOError, InterruptedError):
            return False
        except OSError:  # an ICMP error from a peer gone away: nothing to read
            return False
        if self.record is not None:
            self.record(("raw", self.sim.time_us, f"/vehicle{self.sysid}/ardupilot/servo", "ardupilot.servo", data))
        packet = parse_servo_packet(data)
        if isinstance(packet, str):
            self.stats.bad_packets += 1
            self._bad("bad_packets", f"JSON port: dropped {packet}")
        else:
            self._frame(packet, peer)
        return True

    def _frame(self, packet: ServoPacket, peer: tuple[str, int]) -> None:
        self._heard_wall = self._clock()
        if self._peer is None:
            self._event(Severity.INFO, f"JSON port: ArduPilot connected from {peer[0]}:{peer[1]} "
                        f"({packet.frame_rate_hz} Hz frames)")  # fmt: skip
        self._peer = peer
        if self.lost:
            self.lost = False
            self._event(Severity.INFO, "JSON port: ArduPilot regained, lockstep resumes")
        last = self._last_count
        if last is not None and packet.frame_count == last:
            self.stats.duplicates += 1  # ArduPilot had no answer and sent the frame again
            self._send(self._answer)
            return
        if last is not None and packet.frame_count < last:
            self.stats.restarts += 1
            self._event(Severity.WARNING, f"JSON port: ArduPilot restarted (frame {packet.frame_count} after {last})")
        elif last is not None and packet.frame_count > last + 1:
            self.stats.missed_frames += packet.frame_count - last - 1
        self._last_count = packet.frame_count
        self.stats.packets += 1
        motors = packet.pwm_us[: len(self.commands)]
        bad = pwm_problem(motors)
        if bad is not None:
            self.stats.bad_pwm += 1
            self._bad("bad_pwm", f"JSON port: motor pulse {bad} us outside 0 or {PWM_VALID_US[0]}..{PWM_VALID_US[1]} "
                      "us: the frame flown on the last good commands")  # fmt: skip
        else:
            self.commands = rotor_commands(motors)
            self.armed = any(c > 0.0 for c in self.commands)
        self._step_frame(packet.frame_rate_hz)
        self._answer = state_json(self.sim.truth())
        self.stats.frames += 1
        self._send(self._answer)

    def _step_frame(self, frame_rate_hz: int) -> None:
        """One frame of ArduPilot's: the physics periods it covers, within the control period being served."""
        dt_us = self.sim.physics_dt_us
        self._owed_us += 1e6 / frame_rate_hz
        n = min(int(self._owed_us // dt_us), (self._target_us - self.sim.time_us) // dt_us)
        if frame_rate_hz * dt_us != 1_000_000 and self._rate_told != frame_rate_hz:
            self._rate_told = frame_rate_hz
            self._event(Severity.NOTICE, f"JSON port: ArduPilot's frames are {frame_rate_hz} Hz, the physics steps "
                        f"at {self.sim.physics_rate_hz} Hz: set SIM_RATE_HZ {self.sim.physics_rate_hz} for a "
                        "physics step a frame")  # fmt: skip
        if n <= 0:
            return
        self._owed_us -= n * dt_us
        flown = not self.crashed
        self.sim.step_n(self.commands if flown else [0.0] * len(self.commands), n)

    def _lose(self) -> None:
        self.lost = True
        self.stats.lost += 1
        timeout = self.config.controller_timeout_s
        self._event(Severity.CRITICAL, f"JSON port: ArduPilot lost (no servo packet for {timeout:g} s), motors cut")

    def _bad(self, kind: str, text: str) -> None:
        count = getattr(self.stats, kind)
        if count == 1 or count % REPORT_EVERY == 0:
            self._event(Severity.WARNING, f"{text} ({count} so far)")

    def _event(self, severity: Severity, text: str) -> None:
        self.stats.events.append((self.sim.time_us, int(severity), text))
        if self.record is not None:
            self.record(("event", self.sim.time_us, self.sysid, int(severity), text))
        if self._on_event is not None:
            self._on_event(int(severity), text)

    # -- sending ----------------------------------------------------------------------------------
    def _send(self, data: bytes) -> None:
        if self._peer is None or not data:
            return
        try:
            self._sock.sendto(data, self._peer)
        except OSError:
            return  # ArduPilot's port gone: it re-sends its frame when it comes back
        if self.record is not None:
            self.record(("raw", self.sim.time_us, f"/vehicle{self.sysid}/ardupilot/state", "json", data))

    def _state_record(self, t: TruthState) -> tuple:
        mode = "ArduPilot JSON (lost)" if self.lost else "ArduPilot JSON"
        return external_state_fields(t, self.commands, self.armed, mode)

    # -- the worker's other questions ----------------------------------------------------------------
    def crash(self, what: str) -> None:
        """An impact the world detected: the motors stop for good, whatever ArduPilot sends."""
        if not self.crashed:
            self.crashed = True
            self._event(Severity.CRITICAL, f"Simulator: crash ({what}), motors stopped")

    def fail(self, error: BaseException) -> str:
        text = f"Simulator stopped: internal error: {type(error).__name__}: {error}"
        self._event(Severity.EMERGENCY, text)
        return f"vehicle {self.sysid} stopped at t={self.sim.time_us / 1e6:.3f} s: {text}"

    def close(self) -> None:
        self._sock.close()
