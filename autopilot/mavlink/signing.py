"""MAVLink 2 message signing, as PX4 does it (src/modules/mavlink/mavlink_sign_control.cpp).

A vehicle holds one 32-byte secret key. Without one, everything is accepted and nothing is
signed. With one, every frame it sends is signed, and an incoming frame that is unsigned,
wrongly signed or replayed (a timestamp not newer than the last of its stream, or a new stream
more than a minute behind: pymavlink's `check_signature`, from the signing spec
https://mavlink.io/en/guide/message_signing.html) is dropped and counted, except HEARTBEAT and
RADIO_STATUS.

The key is set by SETUP_SIGNING: accepted unsigned only while no key is set; once one is, a
change must come signed with it (everything unsigned is dropped before it reaches a handler),
and is refused while armed. An all-zero key with timestamp 0 clears it. The key and the
timestamp persist in a per-instance file (32 bytes of key, then the timestamp as a little-endian
uint64, PX4's layout), so a restarted vehicle keeps both.
"""

from __future__ import annotations

import contextlib
import os
import struct
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink

from mavfleet.autopilot.events import Severity
from mavfleet.logs.mavlink_frames import signing_timestamp_now
from mavfleet.logs.spec_checks import Setting as S
from mavfleet.logs.spec_checks import SettingError

M = mavlink
KEY_LEN = 32
UNSIGNED_OK = frozenset({M.MAVLINK_MSG_ID_HEARTBEAT, M.MAVLINK_MSG_ID_RADIO_STATUS})


timestamp_now = signing_timestamp_now


def read_key_file(path: str | Path) -> bytes:
    """A 32-byte key from a file holding either the 32 bytes or 64 hex characters; ValueError naming it."""
    try:
        raw = Path(path).read_bytes()
    except OSError as exc:
        raise SettingError(S("signing_key"), f" {path}: cannot read it: {exc.strerror}") from None
    text = raw.strip()
    key = None
    if len(text) == 2 * KEY_LEN:
        with contextlib.suppress(UnicodeDecodeError, ValueError):
            key = bytes.fromhex(text.decode("ascii"))
    if key is None and len(raw) == KEY_LEN:
        key = raw
    if key == bytes(KEY_LEN):
        raise SettingError(S("signing_key"), f" {path}: an all-zero key means no key in MAVLink (SETUP_SIGNING clears "
                           "signing with it): give a random one, e.g. `head -c 32 /dev/urandom > key`")  # fmt: skip
    if key is not None:
        return key
    raise SettingError(S("signing_key"), f" {path}: must hold a 32-byte key, as 32 raw bytes or 64 hex characters")


def allow_unsigned(mav: mavlink.MAVLink, msg_id: int) -> bool:
    return msg_id in UNSIGNED_OK


class SigningStore:
    """One vehicle's key and timestamp on disk (or nowhere, with no path)."""

    def __init__(self, path: str | Path | None) -> None:
        self.path = Path(path) if path is not None else None

    def load(self) -> tuple[bytes, int] | None:
        if self.path is None or not self.path.exists():
            return None
        data = self.path.read_bytes()
        if len(data) != KEY_LEN + 8:
            return None
        return data[:KEY_LEN], struct.unpack("<Q", data[KEY_LEN:])[0]

    def save(self, key: bytes, timestamp: int) -> None:
        if self.path is None:
            return
        self.path.parent.mkdir(parents=True, exist_ok=True)
        tmp = self.path.with_suffix(".tmp")
        tmp.write_bytes(key + struct.pack("<Q", timestamp))
        os.chmod(tmp, 0o600)
        os.replace(tmp, self.path)

    def clear(self) -> None:
        if self.path is not None and self.path.exists():
            self.path.unlink()


class SigningService:
    """SETUP_SIGNING, and the key every link of the endpoint signs and checks with."""

    def __init__(self, ctx, store: SigningStore, key: bytes | None = None) -> None:
        self.ctx = ctx  # the endpoint: links, statustext, vehicle
        self.store = store
        self.key: bytes | None = None
        self.timestamp = timestamp_now()
        saved = store.load()
        if key is not None:
            self._set(key, max(self.timestamp, saved[1] if saved else 0))
        elif saved is not None:
            self._set(saved[0], max(self.timestamp, saved[1]))

    def handlers(self) -> dict:
        return {"SETUP_SIGNING": self.setup_signing}

    @property
    def active(self) -> bool:
        return self.key is not None

    def setup_signing(self, link, msg) -> None:
        key = bytes(msg.secret_key)
        clear = key == bytes(KEY_LEN) and msg.initial_timestamp == 0
        if self.active and self.ctx.vehicle.armed:
            self.ctx.refuse("Signing change denied while armed")
            return
        if clear:
            if self.active:
                self.key = None
                self.store.clear()
                self.ctx.apply_signing(None, 0)
                self.ctx.statustext(Severity.NOTICE, "Signing disabled")
            return
        self._set(key, max(msg.initial_timestamp, timestamp_now()))
        self.ctx.statustext(Severity.NOTICE, "Signing enabled")

    def _set(self, key: bytes, timestamp: int) -> None:
        self.key, self.timestamp = key, timestamp
        self.store.save(key, timestamp)
        self.ctx.apply_signing(key, timestamp)

    def keep_time(self, signing: mavlink.MAVLinkSigning | None) -> None:
        """Move the shared signing timestamp up to the clock (it only counts frames otherwise); persist it."""
        if signing is None or self.key is None:
            return
        now = timestamp_now()
        if now > signing.timestamp:
            signing.timestamp = now
        self.timestamp = signing.timestamp

    def close(self) -> None:
        if self.key is not None:
            self.store.save(self.key, self.timestamp)
