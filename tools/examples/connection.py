"""The controller's side of the simulator port (mavfleet.sitl.hil), shared by the examples."""

from __future__ import annotations

import socket
import time

from pymavlink.dialects.v20 import common as M


class SimulatorConnection:
    """The controller's side of the simulator port: a TCP client, retried until the simulator listens."""

    def __init__(self, host: str, port: int, sysid: int = 1, timeout_s: float = 30.0) -> None:
        deadline = time.monotonic() + timeout_s
        while True:
            try:
                self.sock = socket.create_connection((host, port), timeout=1.0)
                break
            except OSError:
                if time.monotonic() > deadline:
                    raise ConnectionError(f"no simulator on tcp {host}:{port} after {timeout_s:g} s") from None
                time.sleep(0.2)
        self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.mav = M.MAVLink(None, srcSystem=sysid, srcComponent=1)
        self.mav.robust_parsing = True
        self._pending: list = []
        self.last: dict[str, object] = {}  # the latest of every other message type (HIL_GPS, HIL_STATE_QUATERNION)

    def send(self, msg) -> None:
        self.sock.sendall(msg.pack(self.mav))
        self.mav.seq = (self.mav.seq + 1) % 256

    def hello(self) -> None:
        """HEARTBEAT, then the HIL_STATE_QUATERNION request PX4 sends (200 Hz)."""
        self.send(self.mav.heartbeat_encode(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, 0, 0, M.MAV_STATE_ACTIVE))
        self.send(self.mav.command_long_encode(0, 0, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                               M.MAVLINK_MSG_ID_HIL_STATE_QUATERNION, 5000, 0, 0, 0, 0, 0))  # fmt: skip

    def next_sensor(self, timeout_s: float = 5.0):
        """The next HIL_SENSOR, or None when the simulator went away."""
        return self.next_message("HIL_SENSOR", timeout_s)

    def next_message(self, kind: str, timeout_s: float = 5.0):
        """The next message of this type (the others are kept in `last`), or None when the simulator went away."""
        self.sock.settimeout(timeout_s)
        while True:
            while self._pending:
                msg = self._pending.pop(0)
                if msg.get_type() == kind:
                    return msg
                self.last[msg.get_type()] = msg
            try:
                data = self.sock.recv(65536)
            except (TimeoutError, OSError):
                return None
            if not data:
                return None
            self._pending.extend(self.mav.parse_buffer(data) or [])

    def actuators(self, time_usec: int, outputs: list[float], armed: bool = True) -> None:
        controls = list(outputs) + [0.0] * (16 - len(outputs))
        mode = (M.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0) | M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        self.send(self.mav.hil_actuator_controls_encode(time_usec, controls, mode, 1))  # flags bit 0: lockstep

    def table1(self, time_usec: int, inputs: list[float]) -> None:
        """Table 1's four inputs (rpm for altitude, pitch, roll, yaw) as DEBUG_FLOAT_ARRAY "table1in"."""
        self.send(self.mav.debug_float_array_encode(time_usec, b"table1in", 0, list(inputs) + [0.0] * 54))

    def close(self) -> None:
        self.sock.close()
