"""What crosses between agents: each agent's state and optimal plan, as MAVLink DEBUG_FLOAT_ARRAY.

An agent publishes one PlanMessage per tick, from its vehicle's companion-computer component
(sysid = the vehicle's, compid 191), so any MAVLink tool can see the exchange. The floats are
[status, mission time s, x, y, theta, z, vx, vy, vz, ax, ay, az, n, plan...] in the shared
frame (NED m, m/s, m/s^2, rad); a plan that does not fit one message's 58 floats is split over several with the
same time_usec, named fplan0, fplan1, ...

Buses: `LocalPlanBus` for agents in one process (still through the encoded bytes, so the
numbers are the float32 values the network would carry); `UdpPlanBus` between processes,
each agent listening on `base_port + id` and sending every message to every other agent.
"""

from __future__ import annotations

import contextlib
import math
import random
import socket
from dataclasses import dataclass, field

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from mavfleet.logs.frame_decoder import parse_buffer

COMPANION_COMPID = mavlink.MAV_COMP_ID_ONBOARD_COMPUTER
FLOATS_PER_MESSAGE = 58
HEADER = 13
PLAN_BASE_PORT = 14900
MAX_PARTS = 16  # a plan of up to 16 x 58 floats: horizons far beyond any the MPC solves in time

READY = 1  # armed, in OFFBOARD, streaming: may start the mission
FLYING = 2  # the mission runs
HOLDING = 4  # its leader is lost: holding position
DONE = 8  # landed after the mission
LOST = 16  # its own vehicle stopped answering


@dataclass
class PlanMessage:
    """Agent `agent`'s state at `time_us` (its vehicle's clock) and its plan (p x 2) for the next p ticks."""

    agent: int
    time_us: int
    status: int
    mission_time_s: float  # NaN before the mission starts
    state: tuple[float, ...]  # x, y, theta, z, vx, vy, vz, ax, ay, az
    plan: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))

    def floats(self) -> list[float]:
        flat = np.asarray(self.plan, dtype=float).reshape(-1)
        return [float(self.status), self.mission_time_s, *self.state, float(flat.size), *flat]


def encode(msg: PlanMessage, link: mavlink.MAVLink) -> list[bytes]:
    """The message as MAVLink 2 frames (one per 58 floats) packed by `link` (its sysid/compid/sequence)."""
    values = msg.floats()
    frames = []
    for k in range(0, len(values), FLOATS_PER_MESSAGE):
        chunk = values[k : k + FLOATS_PER_MESSAGE]
        chunk += [0.0] * (FLOATS_PER_MESSAGE - len(chunk))
        name = f"fplan{k // FLOATS_PER_MESSAGE}".encode()
        frames.append(mavlink.MAVLink_debug_float_array_message(msg.time_us, name, msg.agent, chunk).pack(link))
    return frames


class PlanDecoder:
    """Reassembles PlanMessages from DEBUG_FLOAT_ARRAY messages; anything else is ignored."""

    def __init__(self) -> None:
        self._parts: dict[int, tuple[int, dict[int, list[float]]]] = {}
        self.malformed = 0

    def add(self, m) -> PlanMessage | None:  # a pymavlink DEBUG_FLOAT_ARRAY
        name = m.name if isinstance(m.name, str) else m.name.decode(errors="replace")
        if not name.startswith("fplan"):
            return None
        try:
            index = int(name[5:])
        except ValueError:
            index = -1
        if not 0 <= index < MAX_PARTS:
            self.malformed += 1
            return None
        time_us, parts = self._parts.get(m.array_id, (m.time_usec, {}))
        if time_us != m.time_usec:
            parts = {}
        parts[index] = list(m.data)
        self._parts[m.array_id] = (m.time_usec, parts)
        if 0 not in parts:
            return None
        raw_n = parts[0][HEADER - 1]
        if not (math.isfinite(raw_n) and 0 <= raw_n <= MAX_PARTS * FLOATS_PER_MESSAGE - HEADER and raw_n % 2 == 0):
            del self._parts[m.array_id]
            self.malformed += 1  # a plan length no agent sends: not a plan
            return None
        n = int(raw_n)
        needed = -(-(HEADER + n) // FLOATS_PER_MESSAGE)
        if any(i not in parts for i in range(needed)):
            return None
        values = [v for i in range(needed) for v in parts[i]][: HEADER + n]
        del self._parts[m.array_id]
        if not all(math.isfinite(v) for v in values[2:]) or n % 2:
            self.malformed += 1
            return None
        return PlanMessage(
            agent=m.array_id,
            time_us=m.time_usec,
            status=int(values[0]),
            mission_time_s=values[1],
            state=tuple(values[2 : HEADER - 1]),
            plan=np.asarray(values[HEADER:], dtype=float).reshape(-1, 2),
        )


class _Bus:
    """Latest message of every agent, with the daemon-clock time it arrived (for timeouts)."""

    def __init__(self) -> None:
        self.latest: dict[int, PlanMessage] = {}
        self.received_at: dict[int, float] = {}
        self._decoder = PlanDecoder()
        self._parser = mavlink.MAVLink(None)
        self._parser.robust_parsing = True
        self._encoders: dict[int, mavlink.MAVLink] = {}
        self.bad_frames = 0  # garbage, bad CRC, truncated
        self.foreign = 0  # DEBUG_FLOAT_ARRAY not from the companion component of the agent it names

    def _frames(self, msg: PlanMessage) -> list[bytes]:
        enc = self._encoders.get(msg.agent)
        if enc is None:
            enc = self._encoders[msg.agent] = mavlink.MAVLink(None, srcSystem=msg.agent, srcComponent=COMPANION_COMPID)
        return encode(msg, enc)

    def _take(self, data: bytes, now_s: float) -> list[PlanMessage]:
        out = []
        try:
            messages = parse_buffer(data, self._parser)
        except mavlink.MAVError:
            self.bad_frames += 1
            return out
        for m in messages:
            if m.get_type() == "BAD_DATA":
                self.bad_frames += 1
                continue
            if m.get_msgId() != mavlink.MAVLINK_MSG_ID_DEBUG_FLOAT_ARRAY:
                continue
            if m.get_srcComponent() != COMPANION_COMPID or m.get_srcSystem() != m.array_id:
                self.foreign += 1  # an agent speaks for itself only
                continue
            plan = self._decoder.add(m)
            if plan is not None:
                self.latest[plan.agent] = plan
                self.received_at[plan.agent] = now_s
                out.append(plan)
        return out

    @property
    def malformed(self) -> int:
        return self._decoder.malformed


class LocalPlanBus(_Bus):
    """Agents in one process: publish() delivers at once, through the encoded bytes.

    With `loss` > 0 each frame is lost with that probability (seeded), as over a lossy radio.
    """

    def __init__(self, loss: float = 0.0, seed: int = 0) -> None:
        super().__init__()
        self.loss = loss
        self._rng = random.Random(seed)
        self.lost = 0

    def publish(self, msg: PlanMessage, now_s: float) -> list[PlanMessage]:
        out = []
        for frame in self._frames(msg):
            if self.loss and self._rng.random() < self.loss:
                self.lost += 1
                continue
            out.extend(self._take(frame, now_s))
        return out

    def poll(self, now_s: float) -> list[PlanMessage]:
        return []

    def close(self) -> None:
        pass


class UdpPlanBus(_Bus):
    """Agents in several processes: agent i listens on UDP base_port + i; each message goes to every other agent."""

    def __init__(self, own: list[int], everyone: list[int], host: str = "127.0.0.1", base_port: int = PLAN_BASE_PORT):
        super().__init__()
        self.peers = [(host, base_port + i) for i in everyone if i not in own]
        self._socks = []
        for i in own:
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            try:
                s.bind((host, base_port + i))
            except OSError as exc:
                s.close()
                raise OSError(
                    f"plan bus: cannot bind UDP {host}:{base_port + i} for agent {i}: {exc.strerror}"
                ) from None
            s.setblocking(False)
            self._socks.append(s)
        self._out = self._socks[0] if self._socks else socket.socket(socket.AF_INET, socket.SOCK_DGRAM)

    def filenos(self) -> list[int]:
        """The descriptors the other processes' plans arrive on (select)."""
        return [s.fileno() for s in self._socks]

    def publish(self, msg: PlanMessage, now_s: float) -> list[PlanMessage]:
        frames = self._frames(msg)
        for peer in self.peers:
            for f in frames:
                with contextlib.suppress(OSError):  # that agent is not up yet; plans go again next tick
                    self._out.sendto(f, peer)
        return [p for f in frames for p in self._take(f, now_s)]

    def poll(self, now_s: float) -> list[PlanMessage]:
        out = []
        for s in self._socks:
            while True:
                try:
                    data = s.recv(65535)
                except (BlockingIOError, InterruptedError, ConnectionRefusedError):
                    break
                out.extend(self._take(data, now_s))
                self._drop_partial()  # a datagram holds whole frames: what is left is a cut one
        return out

    def _drop_partial(self) -> None:
        p = self._parser
        if len(p.buf) > p.buf_index:
            self.bad_frames += 1
        p.buf, p.buf_index, p.have_prefix_error = bytearray(), 0, False
        p.expected_length = mavlink.HEADER_LEN_V1 + 2

    def close(self) -> None:
        for s in self._socks:
            s.close()
        if not self._socks:
            self._out.close()
