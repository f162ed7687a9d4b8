"""A signed fleet (`mavfleet sitl --signing-key`): a signed mavutil client flies it, unsigned MAVSDK cannot
arm it (MAVSDK has no signing), and a restart keeps a key set by SETUP_SIGNING."""

from __future__ import annotations

import time
from pathlib import Path

from mavsdk import ComponentType, Configuration, Mavsdk
from mavsdk.plugins.action import Action, ActionError
from pymavlink.dialects.v20 import common as M

from tests.interop.conftest import fleet_process, mavutil_connection

KEY = bytes(range(32))


def signed_client(url: str):
    """Signing set up after the first heartbeat: mavutil replaces its MAVLink object when it first sees
    MAVLink 2, and the signing state with it (as MAVProxy's `signing setup` comes after connecting)."""
    m = mavutil_connection(url)
    assert m.wait_heartbeat(timeout=10) is not None
    m.setup_signing(KEY, sign_outgoing=True)
    return m


def command_ack(m, command: int, timeout: float = 5.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        ack = m.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.5)
        if ack is not None and ack.command == command:
            return ack
    return None


def test_a_signed_client_flies_and_unsigned_mavsdk_cannot_arm(tmp_path: Path) -> None:
    key_file = tmp_path / "key.hex"
    key_file.write_text(KEY.hex())
    with fleet_process(tmp_path / "fleet", "--first-instance", "60", "--signing-key", str(key_file),
                       "--state-dir", str(tmp_path / "state")):  # fmt: skip
        mavsdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
        mavsdk.add_any_connection("udpin://0.0.0.0:14600")  # instance 60's API link
        system = mavsdk.first_autopilot(15.0)
        assert system is not None  # it hears the signed vehicle
        try:
            Action(system).arm()
            armed_by_mavsdk = True
        except ActionError:
            armed_by_mavsdk = False
        mavsdk.destroy()
        assert not armed_by_mavsdk, "an unsigned MAVSDK arm was accepted on a signed vehicle"

        m = signed_client("udpin:127.0.0.1:14600")
        try:
            hb = m.recv_match(type="HEARTBEAT", blocking=True, timeout=10)
            assert hb is not None and hb.get_srcSystem() == 61 and hb.get_msgbuf()[2] & 1  # signed
            assert m.mav.signing.goodsig_count > 0  # and the signatures check out with the key
            m.target_system, m.target_component = 61, 1
            m.mav.command_long_send(61, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
            assert command_ack(m, M.MAV_CMD_COMPONENT_ARM_DISARM).result == M.MAV_RESULT_ACCEPTED
            m.mav.command_long_send(61, 1, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, float("nan"), float("nan"),
                                    float("nan"), float("nan"))  # fmt: skip
            assert command_ack(m, M.MAV_CMD_NAV_TAKEOFF).result == M.MAV_RESULT_ACCEPTED
            deadline = time.monotonic() + 20
            up = False
            while time.monotonic() < deadline and not up:
                pos = m.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=1)
                up = pos is not None and pos.z < -1.5
            assert up, "the signed take-off did not climb"
            status = m.recv_match(type="SYS_STATUS", blocking=True, timeout=5)
            assert status.errors_count3 >= 1  # MAVSDK's unsigned commands, dropped and counted
        finally:
            m.close()


def test_a_key_left_by_an_earlier_run_is_said_by_the_fleet_and_the_daemon(tmp_path: Path) -> None:
    """A key SETUP_SIGNING saved in an instance's state folder makes that vehicle drop unsigned frames on the next
    boot: the fleet's table says which vehicle signs and where its key lies, and a daemon without the key says the
    vehicle requires signing (it would otherwise fail to set up offboard after 30 s, naming nothing)."""
    from mavfleet.autopilot.mavlink.signing import SigningStore, timestamp_now
    from tests.interop.test_formation_live import SHORT, daemon

    state = tmp_path / "state"
    saved = state / "instance62" / "mavlink-signing-key.bin"
    SigningStore(saved).save(KEY, timestamp_now())
    with fleet_process(tmp_path / "fleet", "--scenario", str(SHORT), "--first-instance", "62", "--state-dir",
                       str(state)) as fleet:  # fmt: skip
        proc = daemon(str(SHORT), "--first-instance", "62", "--connect-timeout", "20")
        out, _ = proc.communicate(timeout=60)
        table = fleet.output()
    rows = {line.split()[0]: line for line in table.splitlines() if line.strip().startswith(("62 ", "63 "))}
    assert rows["62"].endswith("signing: saved") and rows["63"].endswith("signing: off"), table
    assert "signing: sysid 63 keep a key an earlier SETUP_SIGNING saved and drop unsigned frames" in table, table
    assert f"or delete {saved} to fly unsigned" in table, table
    assert proc.returncode == 2, out
    assert "vehicle 1 (udpin://0.0.0.0:14602): requires MAVLink signing: it signs its frames and drops unsigned" in out
