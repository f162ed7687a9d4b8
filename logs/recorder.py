"""The MCAP recorder: raw MAVLink frames, ground truth and events of any number of vehicles.

    rec = McapRecorder("fleet.mcap")
    rec.frame(time_us, sysid, "api", "out", data)
    rec.state(time_us, sysid, state_dict)
    rec.event(time_us, sysid, severity, text)
    rec.close()

Chunks are zstd-compressed and flushed to the file at least once a second of log time, so
a process killed without warning leaves a file readable up to its last second. Log times
are simulation time (ns since boot); no wall clock reaches the file.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

from mcap.writer import CompressionType, Writer

from mavfleet.logs import schemas

FLUSH_PERIOD_NS = 1_000_000_000
POSE_PERIOD_US = 20_000  # pose and location at 50 Hz; the full state goes at the control rate


class McapRecorder:
    def __init__(self, path: str | Path, metadata: dict[str, str] | None = None) -> None:
        self.path = Path(path)
        try:
            self._file = self.path.open("wb")
        except OSError as exc:
            raise OSError(exc.errno, f"cannot write the log {self.path}: {exc.strerror}") from None
        self._writer = Writer(self._file, chunk_size=512 * 1024, compression=CompressionType.ZSTD)
        self._writer.start(profile="", library="mavfleet")
        self._schema_ids = {
            t: self._writer.register_schema(t, "jsonschema", schemas.schema_bytes(t)) for t in schemas.SCHEMAS
        }
        self._channels: dict[str, int] = {}
        self._seq: dict[int, int] = {}
        self._last_flush_ns = 0
        self._last_pose_us: dict[int, int] = {}
        self.messages = 0
        if metadata:
            self._writer.add_metadata("mavfleet", {k: str(v) for k, v in metadata.items()})

    def _channel(self, topic: str, encoding: str, schema: str | None) -> int:
        cid = self._channels.get(topic)
        if cid is None:
            sid = self._schema_ids[schema] if schema else 0
            cid = self._channels[topic] = self._writer.register_channel(topic, encoding, sid)
        return cid

    def _write(self, channel: int, time_us: int, data: bytes) -> None:
        t_ns = time_us * 1000
        seq = self._seq.get(channel, 0)
        self._seq[channel] = seq + 1
        self._writer.add_message(channel, log_time=t_ns, data=data, publish_time=t_ns, sequence=seq)
        self.messages += 1
        if t_ns - self._last_flush_ns >= FLUSH_PERIOD_NS:
            self._last_flush_ns = t_ns
            self._writer.flush()

    # -- what is recorded ---------------------------------------------------------------------
    def frame(self, time_us: int, sysid: int, link: str, direction: str, data: bytes) -> None:
        """One raw MAVLink datagram (or TCP chunk) in or out of a vehicle's link."""
        cid = self._channel(schemas.frame_topic(sysid, link, direction), schemas.FRAME_ENCODING, None)
        self._write(cid, time_us, data)

    def state(self, time_us: int, sysid: int, state: dict) -> None:
        """Ground truth and rotor commands (see schemas.VEHICLE_STATE); also pose and location at 50 Hz."""
        cid = self._channel(schemas.state_topic(sysid), "json", "mavfleet.VehicleState")
        self._write(cid, time_us, json.dumps(state, allow_nan=False, default=_finite).encode())
        if time_us - self._last_pose_us.get(sysid, -POSE_PERIOD_US) < POSE_PERIOD_US:
            return
        self._last_pose_us[sysid] = time_us
        stamp = {"sec": time_us // 1_000_000, "nsec": (time_us % 1_000_000) * 1000}
        location = {
            "timestamp": stamp,
            "frame_id": f"vehicle{sysid}",
            "latitude": state["lat_deg"],
            "longitude": state["lon_deg"],
            "altitude": state["alt_m"],
            "position_covariance": [0.0] * 9,
            "position_covariance_type": 0,
        }
        cid = self._channel(schemas.location_topic(sysid), "json", "foxglove.LocationFix")
        self._write(cid, time_us, json.dumps(location).encode())
        roll, pitch, yaw = state["euler_rad"]
        w, x, y, z = _quat(roll, pitch, yaw)
        n, e, d = state["position_ned_m"]
        pose = {
            "timestamp": stamp,
            "frame_id": f"vehicle{sysid}_home_ned",
            "pose": {"position": {"x": n, "y": e, "z": d}, "orientation": {"x": x, "y": y, "z": z, "w": w}},
        }
        cid = self._channel(schemas.pose_topic(sysid), "json", "foxglove.PoseInFrame")
        self._write(cid, time_us, json.dumps(pose).encode())

    def event(self, time_us: int, sysid: int, severity: int, text: str) -> None:
        """An event (arming, mode change, failsafe, refusal) with its MAVLink severity."""
        log = {
            "timestamp": {"sec": time_us // 1_000_000, "nsec": (time_us % 1_000_000) * 1000},
            "level": schemas.LOG_LEVEL.get(severity, 2),
            "message": text,
            "name": f"vehicle{sysid}",
            "file": "",
            "line": 0,
        }
        cid = self._channel(schemas.events_topic(sysid), "json", "foxglove.Log")
        self._write(cid, time_us, json.dumps(log).encode())

    def formation(self, time_us: int, sysid: int, tick: dict) -> None:
        """One formation agent tick (schemas.FORMATION_TICK)."""
        cid = self._channel(schemas.formation_topic(sysid), "json", "mavfleet.FormationTick")
        self._write(cid, time_us, json.dumps(tick, allow_nan=False, default=_finite).encode())

    def close(self) -> None:
        self._writer.finish()
        self._file.close()


def _finite(value):
    raise TypeError(f"not JSON serialisable: {value!r}")


def _quat(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )
