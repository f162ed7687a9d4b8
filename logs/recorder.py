"""The MCAP recorder: raw MAVLink frames, ground truth and events of any number of vehicles.

    rec = McapRecorder("fleet.mcap")
    rec.frame(time_us, sysid, "api", "out", data)
    rec.state(time_us, sysid, state_dict)
    rec.event(time_us, sysid, severity, text)
    rec.close()

Chunks are zstd-compressed and flushed to the file at least once a second of log time, so
a process killed without warning leaves a file readable up to its last second. Log times
are simulation time (ns since boot); the only wall clock in the file is the run's start, in
the `mavfleet` metadata record (`wall_clock_start_ns`), for `logs export --epoch`.

Given the shared frame's origin, the recorder also writes a foxglove.FrameTransform from the
shared frame to each vehicle's home frame (1 Hz), so Foxglove's 3D panel shows the fleet together.
"""

from __future__ import annotations

import contextlib
import json
import math
import platform
import sys
import time
from importlib import metadata as package_metadata
from pathlib import Path

from mcap.writer import CompressionType, Writer

from mavfleet.logs import schemas, state_codec
from mavfleet.logs.geodesy import GeodeticPoint, LocalTangentPlane
from mavfleet.logs.state_codec import decode_state, encode_state

FLUSH_PERIOD_NS = 1_000_000_000
POSE_PERIOD_US = 20_000  # pose and location at 50 Hz; the full state goes at the control rate
TRANSFORM_PERIOD_US = 1_000_000
VERSIONED = ("mavfleet", "jsbsim", "pymavlink", "casadi", "mcap", "numpy")


def run_metadata(command: str, extra: dict[str, object] | None = None) -> dict[str, str]:
    """What a log says of the run that wrote it: the command, its arguments, versions, wall-clock start."""
    meta = {
        "command": command,
        "argv": json.dumps(sys.argv),
        "wall_clock_start_ns": str(time.time_ns()),
        "wall_clock_start_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "python": platform.python_version(),
    }
    for name in VERSIONED:
        with contextlib.suppress(package_metadata.PackageNotFoundError):
            meta[f"version_{name}"] = package_metadata.version(name)
    meta.update({k: str(v) for k, v in (extra or {}).items() if v is not None})
    return meta


def check_new_log(path: Path, overwrite: bool) -> None:
    """A ValueError naming the file if writing it would destroy one that exists (or it is no file)."""
    if path.is_dir():
        raise ValueError(f"--record {path}: is a folder, not a file")
    if path.exists() and not overwrite:
        raise ValueError(f"--record {path}: the file exists (another run's log?); give a new name, or --force")


class McapRecorder:
    def __init__(
        self,
        path: str | Path,
        metadata: dict[str, str] | None = None,
        frame_origin: GeodeticPoint | None = None,
        overwrite: bool = False,
    ) -> None:
        """`frame_origin`: the shared frame's origin (lat, lon deg, alt m AMSL); without it no transforms.

        A file that exists is never truncated unless `overwrite` (the CLI's --force): it may be
        another fleet's log.
        """
        self.path = Path(path)
        check_new_log(self.path, overwrite)
        try:
            self._file = self.path.open("wb")
        except OSError as exc:
            raise OSError(exc.errno, f"cannot write the log {self.path}: {exc.strerror}") from None
        self._writer = Writer(self._file, chunk_size=512 * 1024, compression=CompressionType.ZSTD)
        self._writer.start(profile="", library="mavfleet")
        self._schema_ids = {
            t: self._writer.register_schema(t, "jsonschema", schemas.schema_bytes(t))
            for t in schemas.SCHEMAS
            if t != state_codec.SCHEMA_NAME
        }
        self._schema_ids[state_codec.SCHEMA_NAME] = self._writer.register_schema(
            state_codec.SCHEMA_NAME, state_codec.ENCODING, state_codec.SCHEMA_DATA
        )
        self._channels: dict[str, int] = {}
        self._seq: dict[int, int] = {}
        self._last_flush_ns = 0
        self._last_pose_us: dict[int, int] = {}
        self._last_transform_us: dict[int, int] = {}
        self._homes: dict[int, tuple[float, float, float]] = {}  # shared-frame NED of each vehicle's home (m)
        self._shared = LocalTangentPlane(frame_origin) if frame_origin is not None else None
        self.messages = 0
        meta = {k: str(v) for k, v in (metadata or {}).items()}
        if frame_origin is not None:
            meta["frame_origin"] = ",".join(repr(x) for x in frame_origin.astuple())
        if meta:
            self._writer.add_metadata("mavfleet", meta)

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
    def raw(self, topic: str, encoding: str, time_us: int, data: bytes) -> None:
        """A message of any encoding on a topic of its own, without a schema (tools and benchmarks)."""
        self._write(self._channel(topic, encoding, None), time_us, data)

    def frame(self, time_us: int, sysid: int, link: str, direction: str, data: bytes) -> None:
        """One raw MAVLink datagram (or TCP chunk) in or out of a vehicle's link."""
        cid = self._channel(schemas.frame_topic(sysid, link, direction), schemas.FRAME_ENCODING, None)
        self._write(cid, time_us, data)

    def state(self, time_us: int, sysid: int, state: bytes | dict) -> None:
        """Ground truth and rotor commands (logs.state_codec: protobuf bytes, or the dict); also pose and
        location at 50 Hz."""
        data = state if isinstance(state, bytes) else encode_state(state)
        cid = self._channel(schemas.state_topic(sysid), state_codec.ENCODING, state_codec.SCHEMA_NAME)
        self._write(cid, time_us, data)
        transform_due = self._shared is not None and (
            time_us - self._last_transform_us.get(sysid, -TRANSFORM_PERIOD_US) >= TRANSFORM_PERIOD_US
        )
        pose_due = time_us - self._last_pose_us.get(sysid, -POSE_PERIOD_US) >= POSE_PERIOD_US
        if not (transform_due or pose_due):
            return
        state = decode_state(data) if isinstance(state, bytes) else state
        if transform_due:
            self._transform(time_us, sysid, state)
        if not pose_due:
            return
        self._last_pose_us[sysid] = time_us
        stamp = schemas.stamp(time_us)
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
            "frame_id": schemas.home_frame(sysid),
            "pose": {"position": {"x": n, "y": e, "z": d}, "orientation": {"x": x, "y": y, "z": z, "w": w}},
        }
        cid = self._channel(schemas.pose_topic(sysid), "json", "foxglove.PoseInFrame")
        self._write(cid, time_us, json.dumps(pose).encode())

    def _transform(self, time_us: int, sysid: int, state: dict) -> None:
        """The shared frame to this vehicle's home frame: where its home lies in the shared frame."""
        if time_us - self._last_transform_us.get(sysid, -TRANSFORM_PERIOD_US) < TRANSFORM_PERIOD_US:
            return
        self._last_transform_us[sysid] = time_us
        home = self._homes.get(sysid)
        if home is None:  # where it is in the shared frame, less where it is from its home
            here = self._shared.to_ned(state["lat_deg"], state["lon_deg"], state["alt_m"])
            home = self._homes[sysid] = tuple(a - b for a, b in zip(here, state["position_ned_m"], strict=True))
        transform = {
            "timestamp": schemas.stamp(time_us),
            "parent_frame_id": schemas.SHARED_FRAME,
            "child_frame_id": schemas.home_frame(sysid),
            "translation": dict(zip("xyz", home, strict=True)),
            "rotation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0},
        }
        cid = self._channel(schemas.TRANSFORMS_TOPIC, "json", "foxglove.FrameTransform")
        self._write(cid, time_us, json.dumps(transform).encode())

    def scene(self, time_us: int, update: dict, topic: str = schemas.SCENE_TOPIC) -> None:
        """A foxglove.SceneUpdate in the shared frame (the reference path and the slots; on WORLD_SCENE_TOPIC
        the world's actors)."""
        cid = self._channel(topic, "json", "foxglove.SceneUpdate")
        self._write(cid, time_us, json.dumps(update, allow_nan=False, default=_finite).encode())

    def event(self, time_us: int, sysid: int, severity: int, text: str) -> None:
        """An event (arming, mode change, failsafe, refusal) with its MAVLink severity."""
        log = {
            "timestamp": schemas.stamp(time_us),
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

    def abandon(self) -> None:
        """Stop after a write error: close the file as it is (readable up to its last whole chunk)."""
        with contextlib.suppress(OSError):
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
