"""MAVLink 2 signing at the endpoint, frame by frame (https://mavlink.io/en/guide/message_signing.html;
PX4's src/modules/mavlink/mavlink_sign_control.cpp): a real vehicle behind in-memory links."""

from __future__ import annotations

import pytest
from pymavlink.dialects.v20 import common as M

from mavfleet.autopilot.mavlink import MavlinkEndpoint
from mavfleet.autopilot.mavlink.signing import SigningStore, read_key_file, timestamp_now
from tests.autopilot.test_endpoint import Client

KEY = bytes(range(32))
OTHER = bytes(range(1, 33))


def signed(client: Client, key: bytes = KEY) -> None:
    s = client.enc.signing
    s.secret_key, s.sign_outgoing, s.timestamp, s.link_id = key, True, timestamp_now(), 3


def arm(client: Client):
    client.send(client.enc.command_long_encode(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0))


def acks(client: Client, ticks: int = 50) -> list:
    return [m for m in client.run(ticks) if m.get_type() == "COMMAND_ACK"]


def keyed_client(tmp_path, key: bytes | None = KEY) -> Client:
    c = Client()
    c.ep = MavlinkEndpoint(c.vehicle.autopilot, 1, [c.link], truth=c.vehicle.sim.truth,
                           signing_store=SigningStore(tmp_path / "key.bin"), signing_key=key,
                           strict_handlers=True)  # fmt: skip
    return c.ready()


def test_with_a_key_unsigned_and_wrongly_signed_commands_are_dropped_and_counted(tmp_path) -> None:
    c = keyed_client(tmp_path)
    arm(c)
    assert not acks(c) and not c.vehicle.armed
    signed(c, OTHER)
    arm(c)
    assert not acks(c) and not c.vehicle.armed
    assert c.ep.stats.bad_signature == 2
    assert c.expect("SYS_STATUS", ticks=300).errors_count3 == 2


def test_a_signed_client_is_answered_with_signed_frames(tmp_path) -> None:
    c = keyed_client(tmp_path)
    c.parser.signing.secret_key = KEY  # the client checks the vehicle's signatures too
    signed(c)
    arm(c)
    ack = [a for a in acks(c) if a.command == M.MAV_CMD_COMPONENT_ARM_DISARM]
    assert ack and ack[0].result == M.MAV_RESULT_ACCEPTED and c.vehicle.armed
    frames = c.run(50)
    assert frames and all(m.get_signed() for m in frames)


def test_heartbeat_and_radio_status_pass_unsigned(tmp_path) -> None:
    c = keyed_client(tmp_path)
    c.send(c.enc.heartbeat_encode(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0))
    c.send(c.enc.radio_status_encode(200, 190, 255, 0, 0, 0, 0))
    c.run(5)
    assert c.ep.stats.bad_signature == 0


def test_a_replayed_signed_command_is_refused(tmp_path) -> None:
    c = keyed_client(tmp_path)
    signed(c)
    frame = c.enc.command_long_encode(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0).pack(c.enc)
    c.peer.send(frame)
    acks(c)
    assert c.vehicle.armed
    c.send(c.enc.command_long_encode(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 0, 0, 0, 0, 0, 0))
    acks(c)
    assert not c.vehicle.armed
    before = c.ep.stats.bad_signature
    c.peer.send(frame)  # the captured arm, sent again: an old timestamp
    assert not acks(c) and not c.vehicle.armed
    assert c.ep.stats.bad_signature == before + 1


def test_setup_signing_unsigned_only_without_a_key_persists_and_clears(tmp_path) -> None:
    c = keyed_client(tmp_path, key=None)
    c.send(c.enc.setup_signing_encode(1, 1, list(KEY), timestamp_now()))
    c.run(5)
    assert c.ep.signing.active and (tmp_path / "key.bin").read_bytes()[:32] == KEY
    # now an unsigned key change is dropped
    c.send(c.enc.setup_signing_encode(1, 1, list(OTHER), timestamp_now()))
    c.run(5)
    assert c.ep.signing.key == KEY and c.ep.stats.bad_signature == 1
    # a restart keeps it: unsigned refused, signed flies
    again = keyed_client(tmp_path, key=None)
    assert again.ep.signing.key == KEY
    arm(again)
    assert not acks(again)
    signed(again)
    arm(again)
    acks(again)
    assert again.vehicle.armed
    # refused while armed, even signed
    again.send(again.enc.setup_signing_encode(1, 1, list(bytes(32)), 0))
    again.run(5)
    assert again.ep.signing.active
    again.send(again.enc.command_long_encode(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 0, 0, 0, 0, 0, 0))
    again.run(20)
    assert not again.vehicle.armed
    again.send(again.enc.setup_signing_encode(1, 1, list(bytes(32)), 0))  # all zero, signed: clears
    again.run(5)
    assert not again.ep.signing.active and not (tmp_path / "key.bin").exists()


def test_key_files_are_32_bytes_or_64_hex_characters(tmp_path) -> None:
    (tmp_path / "raw").write_bytes(KEY)
    (tmp_path / "hex").write_text(KEY.hex() + "\n")
    (tmp_path / "bad").write_text("secret")
    assert read_key_file(tmp_path / "raw") == KEY == read_key_file(tmp_path / "hex")
    with pytest.raises(ValueError, match="32-byte key"):
        read_key_file(tmp_path / "bad")
    with pytest.raises(ValueError, match="cannot read"):
        read_key_file(tmp_path / "none")
    (tmp_path / "zeros").write_text("00" * 32)
    with pytest.raises(ValueError, match="all-zero key means no key"):
        read_key_file(tmp_path / "zeros")
