"""The MCAP writer: files mcap's own reader takes whole (CRCs, summary, indexes), chunks built in other
processes appended to one file, and the recorder's 50 Hz pose and location in protobuf."""

from __future__ import annotations

import math
import multiprocessing as mp

import pytest
from mcap.reader import make_reader
from mcap.records import Channel, Schema

from mavfleet.logs import LogReader
from mavfleet.logs.geodesy import GeodeticPoint
from mavfleet.logs.mcap_chunks import CHUNK_SIZE, ChunkBuilder, McapFile, chunk_messages
from mavfleet.logs.recorder import McapRecorder, WorkerChunk, channel_block
from mavfleet.logs.schemas import home_frame
from mavfleet.logs.state_codec import decode_state, encode_fields, pose_fields

HOME = GeodeticPoint(47.397742, 8.545594, 488.0)


def _state(time_us: int, x: float, rotors: int = 4) -> bytes:
    return encode_fields(time_us, (x, 2.0, -5.0), (0.1, 0.2, 0.3), (0.01, -0.02, 1.5), (0.0, 0.0, 0.0),
                         47.397742 + x * 1e-7, 8.545594, 493.0, (5600.0,) * rotors, (0.6,) * rotors, False, True,
                         "OFFBOARD", (0.0, 0.0, 1.5), None, (1.0, math.nan, 0.0))  # fmt: skip


def test_a_file_of_out_of_order_chunks_reads_whole_in_mcap_with_crcs_summary_and_indexes(tmp_path) -> None:
    path = tmp_path / "a.mcap"
    with path.open("wb") as stream:
        out = McapFile(stream)
        out.add_schema(Schema(id=1, name="s", encoding="jsonschema", data=b"{}"))
        out.add_metadata("run", {"seed": "1"})
        a, b = ChunkBuilder(), ChunkBuilder()
        a.add_channel(Channel(id=1, schema_id=1, topic="/a", message_encoding="json", metadata={}))
        b.add_channel(Channel(id=9, schema_id=0, topic="/b", message_encoding="mavlink", metadata={}))
        sent = []
        for i in range(2000):
            a.add_message(1, i * 1000, b'{"i": %d}' % i, i)
            b.add_message(9, 2_000_000 - i * 1000, bytes([i % 256]) * 5, i)  # times run backwards
            sent += [("/a", i * 1000), ("/b", 2_000_000 - i * 1000)]
            if i % 500 == 499:
                out.add_chunk(a.finish())
        out.add_chunk(b.finish())
        assert a.finish() is None  # nothing since the last chunk
        out.finish()
    with path.open("rb") as f:
        reader = make_reader(f, validate_crcs=True)
        summary = reader.get_summary()
        assert summary.statistics.message_count == 4000 and summary.statistics.channel_message_counts == {
            1: 2000,
            9: 2000,
        }
        assert len(summary.chunk_indexes) == 5 and set(summary.channels) == {1, 9}
        got = [(c.topic, m.log_time) for _, c, m in reader.iter_messages(log_time_order=True)]
        assert got == sorted(sent, key=lambda x: x[1]) or sorted(got) == sorted(sent)
        assert [m.log_time for _, _, m in reader.iter_messages(log_time_order=True)] == sorted(t for _, t in sent)
        window = [m.log_time for _, _, m in reader.iter_messages(starting_at=500_000, ending_before=600_000)]
        assert len(window) == 200 and all(500_000 <= t < 600_000 for t in window)
        assert [m.metadata for m in reader.iter_metadata()] == [{"seed": "1"}]
    log = LogReader(path)
    assert sum(1 for _ in log.messages()) == 4000 and log.report.complete


def _worker(index: int, writers: int, queue) -> None:
    rec = McapRecorder(None, frame_origin=HOME, send=queue.put, channel_ids=channel_block(index + 1, writers))
    for k in range(600):  # 2.4 s at 250 Hz: chunks at every second of log time, and the last at close
        t_us = k * 4000
        rec.state(t_us, 10 + index, _state(t_us, 0.01 * k))
        rec.frame(t_us, 10 + index, "api", "out", b"\xfd\x09frame")
    rec.close()
    queue.put(None)


def test_chunks_from_two_worker_processes_make_one_file_with_one_transform_channel(tmp_path) -> None:
    ctx = mp.get_context("spawn")
    queue = ctx.Queue()
    procs = [ctx.Process(target=_worker, args=(i, 2, queue)) for i in range(2)]
    for p in procs:
        p.start()
    rec = McapRecorder(tmp_path / "fleet.mcap", {"count": 2}, HOME, channel_ids=channel_block(0, 2))
    done = chunks = 0
    while done < 2:
        item = queue.get(timeout=60)
        if item is None:
            done += 1
            continue
        assert isinstance(item, WorkerChunk)
        chunks += item.chunk is not None
        rec.add_chunk(item)
    rec.close()
    for p in procs:
        p.join(10)
    assert chunks >= 6  # three per worker: at 1 s and 2 s of log time, and the last
    with (tmp_path / "fleet.mcap").open("rb") as f:
        summary = make_reader(f, validate_crcs=True).get_summary()
    topics = [c.topic for c in summary.channels.values()]
    assert len(topics) == len(set(topics)), topics  # one channel per topic, /tf included
    counts = {summary.channels[cid].topic: n for cid, n in summary.statistics.channel_message_counts.items()}
    for sysid in (10, 11):
        assert counts[f"/vehicle{sysid}/state"] == 600 and counts[f"/vehicle{sysid}/mavlink/api/out"] == 600
        assert counts[f"/vehicle{sysid}/pose"] == 120 and counts[f"/vehicle{sysid}/location"] == 120  # 50 Hz
    assert counts["/tf"] == 2 * 3  # 1 Hz per vehicle: at 0, 1 and 2 s
    log = LogReader(tmp_path / "fleet.mcap")
    states = [m.decode() for m in log.messages(lambda t: t == "/vehicle11/state")]
    assert [s["time_us"] for s in states] == [k * 4000 for k in range(600)]
    assert log.metadata["mavfleet"]["count"] == "2"


def test_a_worker_hands_on_a_chunk_when_it_is_full_before_its_second_is_up(tmp_path) -> None:
    """A large fleet makes more than CHUNK_SIZE of records within a second of log time: its chunks are
    handed on at that size, so a worker's memory stays bounded, and every message reaches the file."""
    sent: list[WorkerChunk] = []
    rec = McapRecorder(None, send=sent.append, channel_ids=channel_block(1, 1))
    data = bytes(range(256)) * 20  # 5120 bytes a message
    count = 3 * CHUNK_SIZE // len(data)
    for k in range(count):  # all within 0.3 s of log time, less than a flush period
        rec.raw("/bulk", "raw", 1000 + k * 300_000 // count, data)
    full = list(sent)
    rec.close()
    assert len(full) >= 2, "no chunk was handed on before the flush period"
    assert all(c.chunk.uncompressed_size <= CHUNK_SIZE + len(data) + 64 for c in full)
    out = McapRecorder(tmp_path / "bulk.mcap", channel_ids=channel_block(0, 1))
    for item in sent:
        out.add_chunk(item)
    out.close()
    with (tmp_path / "bulk.mcap").open("rb") as f:
        reader = make_reader(f, validate_crcs=True)
        got = [m.data for _, _, m in reader.iter_messages()]
    assert len(got) == count and all(d == data for d in got)


def test_the_50_hz_pose_and_location_decode_as_their_json_records_did(tmp_path) -> None:
    rec = McapRecorder(tmp_path / "p.mcap")
    data = _state(1_234_567, 0.125)
    rec.state(1_234_567, 3, data)
    rec.close()
    got = {m.topic: m for m in LogReader(tmp_path / "p.mcap").messages()}
    assert got["/vehicle3/pose"].encoding == "protobuf" and got["/vehicle3/pose"].schema == "foxglove.PoseInFrame"
    s = decode_state(data)
    stamp = {"sec": 1, "nsec": 234_567_000}
    location = {"timestamp": stamp, "frame_id": "vehicle3", "latitude": s["lat_deg"], "longitude": s["lon_deg"],
                "altitude": s["alt_m"], "position_covariance": [0.0] * 9, "position_covariance_type": 0}  # fmt: skip
    assert got["/vehicle3/location"].decode() == location
    roll, pitch, yaw = s["euler_rad"]
    cr, sr, cp, sp, cy, sy = (math.cos(roll / 2), math.sin(roll / 2), math.cos(pitch / 2), math.sin(pitch / 2),
                              math.cos(yaw / 2), math.sin(yaw / 2))  # fmt: skip
    q = {"x": sr * cp * cy - cr * sp * sy, "y": cr * sp * cy + sr * cp * sy, "z": cr * cp * sy - sr * sp * cy,
         "w": cr * cp * cy + sr * sp * sy}  # fmt: skip
    n, e, d = s["position_ned_m"]
    pose = {
        "timestamp": stamp,
        "frame_id": home_frame(3),
        "pose": {"position": {"x": n, "y": e, "z": d}, "orientation": q},
    }
    assert got["/vehicle3/pose"].decode() == pose


@pytest.mark.parametrize("rotors", [4, 6])
def test_pose_fields_read_what_the_full_decode_reads(rotors: int) -> None:
    data = _state(42, 0.3, rotors)
    s = decode_state(data)
    assert pose_fields(data) == (
        tuple(s["position_ned_m"]),
        tuple(s["euler_rad"]),
        s["lat_deg"],
        s["lon_deg"],
        s["alt_m"],
    )


def test_a_log_that_cannot_be_written_is_an_error_at_once(tmp_path) -> None:
    with pytest.raises(OSError, match="No space left on device"):
        McapRecorder("/dev/full", overwrite=True)
    with pytest.raises(ValueError, match="not both"):
        McapRecorder(tmp_path / "x.mcap", send=print)


def test_a_finished_chunks_messages_read_back_in_order_as_written() -> None:
    import zstandard

    builder = ChunkBuilder()
    builder.add_channel(Channel(id=3, schema_id=0, topic="/a", message_encoding="json", metadata={}))
    builder.add_channel(Channel(id=9, schema_id=0, topic="/b", message_encoding="json", metadata={}))
    written = [(3 if k % 3 else 9, 1000 * k, f'{{"k": {k}}}'.encode() * (k % 4)) for k in range(50)]
    for seq, (cid, t_ns, data) in enumerate(written):
        builder.add_message(cid, t_ns, data, seq)
    chunk = builder.finish()
    assert list(chunk_messages(chunk, zstandard.ZstdDecompressor())) == written  # empty messages too
