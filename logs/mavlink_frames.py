"""MAVLink frames inside a recorded datagram: where each starts and ends, its ids (no CRC check).

A recorded `/vehicleN/mavlink/LINK/out` message is one datagram or TCP chunk as it travelled,
which may hold several frames. Layouts from the MAVLink serialization spec
(https://mavlink.io/en/guide/serialization.html): v2 is STX 0xFD, len, incompat, compat, seq,
sysid, compid, msgid (3 bytes LE), payload, CRC (2), signature (13, if incompat bit 0); v1 is
STX 0xFE, len, seq, sysid, compid, msgid, payload, CRC (2).
"""

from __future__ import annotations

import struct
import time
from dataclasses import dataclass

STX_V2 = 0xFD
STX_V1 = 0xFE
SIGNED = 0x01
SIGNATURE_LEN = 13
# a v2 header: magic, length, incompat, compat, seq, sysid, compid, msgid (low 16 bits, high 8)
HEADER_V2 = struct.Struct("<BBBBBBBHB")
SIGNING_EPOCH_S = 1420070400.0  # 2015-01-01 UTC: https://mavlink.io/en/guide/message_signing.html
INVALID_SIGNATURE = "Invalid signature"  # pymavlink's BAD_DATA reason for a frame the signing refused
IFLAG_SIGNED = 0x01  # a MAVLink 2 frame's incompat_flags bit: the frame carries a signature


def signing_timestamp_now() -> int:
    """The MAVLink 2 signing timestamp of now: 10 us units since 2015-01-01 UTC."""
    return int((time.time() - SIGNING_EPOCH_S) * 1e5)


@dataclass(frozen=True, slots=True)
class Frame:
    data: bytes  # the whole frame, header to checksum (and signature)
    sysid: int
    compid: int
    msgid: int


def v2_frame_size(data: bytes, i: int) -> int:
    """The size of the MAVLink 2 frame whose magic is at data[i], as its header gives it: the payload and the
    12 bytes around it, and the signature if the frame is signed (data[i + 2] must exist)."""
    return 12 + data[i + 1] + (SIGNATURE_LEN if data[i + 2] & SIGNED else 0)


def split_frames(data: bytes) -> list[Frame]:
    """Every whole frame in `data`, in order; bytes that start no frame and a cut last frame are skipped."""
    frames = []
    i, n = 0, len(data)
    while i < n:
        stx = data[i]
        if stx == STX_V2 and i + 10 <= n:
            size = v2_frame_size(data, i)
            if i + size > n:
                break
            msgid = data[i + 7] | data[i + 8] << 8 | data[i + 9] << 16
            frames.append(Frame(bytes(data[i : i + size]), data[i + 5], data[i + 6], msgid))
            i += size
        elif stx == STX_V1 and i + 6 <= n:
            size = 8 + data[i + 1]
            if i + size > n:
                break
            frames.append(Frame(bytes(data[i : i + size]), data[i + 3], data[i + 4], data[i + 5]))
            i += size
        else:
            i += 1
    return frames
