"""Hostile MAVLink input, seeded: what the fuzz test and the fuzz soak throw at every port.

    gen = FuzzInput(seed=1, target_sysid=1)
    for data, kind in gen.take(10_000): sock.sendto(data, port)

The mix, one kind per datagram (or TCP chunk), drawn uniformly:

- random bytes (1-300);
- a valid frame cut short;
- a valid frame with a bad CRC;
- a MAVLink 1 frame;
- a valid MAVLink 2 header whose length says 255 and whose payload is short or absurd;
- every message id of the common dialect with a random payload and a correct CRC (so it decodes,
  and its handler sees random field values), half of them addressed to the target;
- a flood of valid requests a ground station sends (parameters, messages, missions lists, pings),
  none of which may move a hovering vehicle.
"""

from __future__ import annotations

import random
import struct
from collections.abc import Iterator

from pymavlink.dialects.v20 import common as M

KINDS = ("random", "truncated", "bad_crc", "mavlink1", "absurd_length", "random_payload", "request_flood")
SAFE_COMMANDS = (  # answered, none moves the vehicle (nor stops its heartbeat)
    M.MAV_CMD_REQUEST_MESSAGE,
    M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
    M.MAV_CMD_REQUEST_PROTOCOL_VERSION,
    M.MAV_CMD_GET_HOME_POSITION,
)
# ids whose random payload could legitimately move or reconfigure the vehicle when addressed to it:
# they are sent, but addressed to another system (the endpoint must still parse and drop them)
STATEFUL = {
    M.MAVLINK_MSG_ID_COMMAND_LONG, M.MAVLINK_MSG_ID_COMMAND_INT, M.MAVLINK_MSG_ID_SET_MODE,
    M.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED, M.MAVLINK_MSG_ID_SET_POSITION_TARGET_GLOBAL_INT,
    M.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET, M.MAVLINK_MSG_ID_SETUP_SIGNING, M.MAVLINK_MSG_ID_PARAM_SET,
    M.MAVLINK_MSG_ID_MANUAL_CONTROL, M.MAVLINK_MSG_ID_MISSION_SET_CURRENT, M.MAVLINK_MSG_ID_SET_GPS_GLOBAL_ORIGIN,
    M.MAVLINK_MSG_ID_MISSION_CLEAR_ALL, M.MAVLINK_MSG_ID_MISSION_COUNT, M.MAVLINK_MSG_ID_MISSION_ITEM_INT,
    M.MAVLINK_MSG_ID_MISSION_ITEM, M.MAVLINK_MSG_ID_RC_CHANNELS_OVERRIDE, M.MAVLINK_MSG_ID_SET_HOME_POSITION,
}  # fmt: skip


class FuzzInput:
    def __init__(self, seed: int, target_sysid: int = 1, source_sysid: int = 200) -> None:
        self.rng = random.Random(seed)
        self.target = target_sysid
        self.mav = M.MAVLink(None, srcSystem=source_sysid, srcComponent=190)
        self.ids = sorted(M.mavlink_map)

    def take(self, n: int) -> Iterator[tuple[bytes, str]]:
        for _ in range(n):
            kind = self.rng.choice(KINDS)
            yield getattr(self, kind)(), kind

    # -- the kinds ------------------------------------------------------------------------------------
    def random(self) -> bytes:
        return self.rng.randbytes(self.rng.randint(1, 300))

    def _valid(self) -> bytes:
        return self.request_flood()

    def truncated(self) -> bytes:
        frame = self._valid()
        return frame[: self.rng.randint(1, len(frame) - 1)]

    def bad_crc(self) -> bytes:
        frame = bytearray(self._valid())
        frame[-1] ^= 1 + self.rng.randrange(255)
        return bytes(frame)

    def mavlink1(self) -> bytes:
        msg = M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3)
        self.mav.seq = (self.mav.seq + 1) % 256
        return bytes(msg.pack(self.mav, force_mavlink1=True))

    def absurd_length(self) -> bytes:
        header = bytes([0xFD, 255, self.rng.randrange(256), 0, self.rng.randrange(256), 200, 190])
        msgid = struct.pack("<I", self.rng.choice(self.ids))[:3]
        return header + msgid + self.rng.randbytes(self.rng.randint(0, 400))

    def random_payload(self) -> bytes:
        """Any message id, random field bytes, a correct CRC: it decodes, with nonsense inside."""
        msgid = self.rng.choice(self.ids)
        cls = M.mavlink_map[msgid]
        payload = bytearray(self.rng.randbytes(self.rng.randint(1, cls.unpacker.size)))
        offset = _field_offset(cls, "target_system")
        if offset is not None:  # address it: to us half the time, unless its random content could fly the vehicle
            if offset < len(payload):
                to_us = msgid not in STATEFUL and self.rng.random() < 0.5
                payload[offset] = self.target if to_us else (self.target + 1 + self.rng.randrange(200)) % 256 or 2
        elif msgid in STATEFUL:
            return self.random()
        return _frame(msgid, bytes(payload), cls.crc_extra, self.rng.randrange(256))

    def request_flood(self) -> bytes:
        r = self.rng.random()
        t = self.target
        if r < 0.3:
            what = float(self.rng.choice(self.ids))
            msg = M.MAVLink_command_long_message(t, 1, self.rng.choice(SAFE_COMMANDS), 0, what, 0, 0, 0, 0, 0, 0)
        elif r < 0.5:
            msg = M.MAVLink_param_request_read_message(t, 1, b"MPC_XY_VEL_MAX", -1)
        elif r < 0.6:
            msg = M.MAVLink_param_request_read_message(t, 1, b"", self.rng.randrange(-1, 400))
        elif r < 0.7:
            msg = M.MAVLink_mission_request_list_message(t, 1, self.rng.choice((0, 1, 2)))
        elif r < 0.8:
            msg = M.MAVLink_ping_message(self.rng.randrange(2**63), self.rng.randrange(2**32), 0, 0)
        elif r < 0.9:
            msg = M.MAVLink_timesync_message(0, self.rng.randrange(2**62))
        else:
            msg = M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3)
        self.mav.seq = (self.mav.seq + 1) % 256
        return bytes(msg.pack(self.mav))


def _field_offset(cls, name: str) -> int | None:
    """Byte offset of a field in the wire payload (the fields in wire order, pymavlink's ordered_fieldnames)."""
    offset = 0
    chars = bytes(cls.native_format)[1:]  # one struct character per field, after the byte order
    for i, f in enumerate(cls.ordered_fieldnames):
        if f == name:
            return offset
        offset += struct.calcsize("<" + chr(chars[i])) * max(1, cls.array_lengths[i])
    return None


def _frame(msgid: int, payload: bytes, crc_extra: int, seq: int) -> bytes:
    from pymavlink.generator.mavcrc import x25crc

    header = struct.pack("<BBBBBBB", len(payload), 0, 0, seq, 200, 190, msgid & 0xFF) + struct.pack("<H", msgid >> 8)
    crc = x25crc(header + payload)
    crc.accumulate(bytes([crc_extra]))
    return b"\xfd" + header + payload + struct.pack("<H", crc.crc)
