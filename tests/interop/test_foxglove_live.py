"""The live view (`--foxglove`): a real WebSocket viewer on Foxglove's protocol subscribes while a lockstep run and a
live fleet fly, decodes what arrives with only the schemas the server advertised, as the Foxglove app does, and
finds it the recording's own messages; a stalled viewer costs the flight nothing; a port in use is refused."""

from __future__ import annotations

import base64
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from mcap.reader import make_reader

from mavfleet.logs.reader import LogReader
from mavfleet.logs.state_codec import decode_state
from mavfleet.tools.bench.foxglove_viewer import Viewer, free_port
from tests.interop.conftest import fleet_process

TINY = Path(__file__).parents[1] / "scenarios" / "tiny.toml"
FIRST = 140  # the live fleet's instances: clear of the other interop tests' blocks


def run_command(*args: str) -> list[str]:
    return [sys.executable, "-m", "mavfleet.tools.cli", "run", str(TINY), *args]


def recorded(path: Path) -> dict[str, dict[int, list[bytes]]]:
    """The recording's messages: topic -> log time (ns) -> the messages of that instant."""
    out: dict[str, dict[int, list[bytes]]] = {}
    for m in LogReader(path).messages():
        out.setdefault(m.topic, {}).setdefault(m.log_time_ns, []).append(m.data)
    return out


def protobuf_class(advertisement: dict):
    """The message class of an advertised protobuf channel, built from the advertisement's FileDescriptorSet alone."""
    assert advertisement["schemaEncoding"] == "protobuf"
    files = descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(advertisement["schema"]))
    pool = descriptor_pool.DescriptorPool()
    for f in files.file:
        pool.Add(f)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(advertisement["schemaName"]))


def test_a_lockstep_run_serves_its_recordings_channels_to_a_viewer_while_it_flies(tmp_path) -> None:
    port, log = free_port(), tmp_path / "run.mcap"
    proc = subprocess.Popen(run_command("--foxglove", f"127.0.0.1:{port}", "--record", str(log)),
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)  # fmt: skip
    viewer = Viewer(port)
    try:
        out, _ = proc.communicate(timeout=300)
    finally:
        viewer.close()
    assert proc.returncode == 0, out
    assert f"live view on ws://127.0.0.1:{port}" in out
    file = recorded(log)
    got = viewer.by_topic()
    # every channel of the recording was advertised, with the file's encodings and schemas
    advertised = {c["topic"]: c for c in viewer.channels.values()}
    assert set(advertised) == set(file)
    with log.open("rb") as f:
        summary = make_reader(f).get_summary()
    for channel in summary.channels.values():
        schema = summary.schemas.get(channel.schema_id)
        assert advertised[channel.topic]["encoding"] == channel.message_encoding
        assert advertised[channel.topic]["schemaName"] == (schema.name if schema else channel.message_encoding)
    # what arrived is the recording's messages, byte for byte at the same log times, to the flight's end
    for topic in ("/vehicle1/state", "/vehicle2/state", "/vehicle1/pose", "/vehicle2/events", "/formation/vehicle2"):
        assert topic in got, sorted(got)
        for r in got[topic]:
            assert r.data in file[topic].get(r.log_time_ns, []), topic
    for v in (1, 2):
        states = got[f"/vehicle{v}/state"]
        assert len(states) > 0.5 * len(file[f"/vehicle{v}/state"])  # subscribed within the flight's first half
        assert states[-1].log_time_ns == max(file[f"/vehicle{v}/state"])  # and on to the end
    # decoded as a viewer decodes it: with the advertised schema only, the truth the file holds
    State = protobuf_class(advertised["/vehicle2/state"])
    last = got["/vehicle2/state"][-1]
    live = State.FromString(last.data)
    truth = decode_state(file["/vehicle2/state"][last.log_time_ns][0])
    assert list(live.position_ned_m) == pytest.approx(truth["position_ned_m"])
    assert live.armed == truth["armed"]


def test_a_live_fleet_is_seen_while_it_flies_and_a_stalled_viewer_does_not_stop_it(tmp_path) -> None:
    port, log = free_port(), tmp_path / "fleet.mcap"
    args = ["--count", "2", "--first-instance", str(FIRST), "--foxglove", f"127.0.0.1:{port}", "--record", str(log)]
    with fleet_process(tmp_path, *args) as fleet:
        stalled = Viewer(port, read=False)  # subscribes to what it first sees, then reads nothing
        viewer = Viewer(port, topics=r"/vehicle\d+/(state|pose)")
        deadline = time.monotonic() + 30
        while len(viewer.by_topic().get(f"/vehicle{FIRST + 2}/state", ())) < 500 and time.monotonic() < deadline:
            time.sleep(0.1)
        assert fleet.proc.poll() is None  # all of it while the fleet flies
        seen = viewer.by_topic()
        out = fleet.output()
        assert f"live view on ws://127.0.0.1:{port}" in out
    viewer.close()
    stalled.close()
    assert fleet.proc.returncode == 0, fleet.output()
    file = recorded(log)
    for sysid in (FIRST + 1, FIRST + 2):
        states = seen[f"/vehicle{sysid}/state"]
        assert len(states) >= 250, (sysid, {t: len(v) for t, v in seen.items()})  # a second of its 250 Hz truth
        assert all(r.data in file[f"/vehicle{sysid}/state"].get(r.log_time_ns, []) for r in states)
        assert f"/vehicle{sysid}/pose" in seen
    # each vehicle's truth went on at its 250 Hz for as long as the fleet flew, the stalled viewer notwithstanding
    for sysid in (FIRST + 1, FIRST + 2):
        times = sorted(file[f"/vehicle{sysid}/state"])
        gaps = [b - a for a, b in zip(times, times[1:], strict=False)]
        assert max(gaps) == 4_000_000  # not one control tick missing from the log


def test_a_port_in_use_is_refused_naming_it_and_nothing_is_written(tmp_path) -> None:
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        log = tmp_path / "run.mcap"
        run = subprocess.run(run_command("--foxglove", f"127.0.0.1:{port}", "--record", str(log)),
                             capture_output=True, text=True, timeout=120)  # fmt: skip
        assert run.returncode == 2
        assert run.stderr.strip().splitlines() == [
            f"mavfleet run: error: --foxglove 127.0.0.1:{port}: cannot listen there: Address already in use"
        ]
        assert not log.exists()
        sitl = subprocess.run([sys.executable, "-m", "mavfleet.tools.cli", "sitl", "--first-instance", str(FIRST),
                               "--foxglove", f"127.0.0.1:{port}"],
                              capture_output=True, text=True, timeout=120)  # fmt: skip
        assert sitl.returncode == 2
        assert f"--foxglove 127.0.0.1:{port}: cannot listen there: Address already in use" in sitl.stderr
    bad = subprocess.run(run_command("--foxglove", "localhost:http"), capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "--foxglove: localhost:http: expected HOST:PORT like 127.0.0.1:8765" in bad.stderr


def test_a_view_whose_port_is_taken_after_the_check_leaves_the_recording_whole(tmp_path) -> None:
    """The recording process cannot serve the view (its port taken since the fleet checked it): it says so, and
    the log is written whole with exit status 0."""
    import multiprocessing as mp

    from mavfleet.logs.live_view import LiveViewSettings
    from mavfleet.logs.recorder import McapRecorder, channel_block
    from mavfleet.sitl.fleet_recorder import run_recorder

    ctx = mp.get_context("spawn")
    records, reports = ctx.Queue(), ctx.Queue()
    worker = McapRecorder(None, send=records.put, channel_ids=channel_block(1, 1))
    for k in range(10):
        worker.raw("/vehicle1/ardupilot/state", "json", 1000 * k, b"{}")
    worker.close()
    records.put(None)
    log = tmp_path / "fleet.mcap"
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        proc = ctx.Process(target=run_recorder, args=(str(log), [records], ctx.Array("b", 1, lock=False), {}, None,
                                                      False, reports, LiveViewSettings(port=port)))  # fmt: skip
        proc.start()
        proc.join(60)
    assert proc.exitcode == 0
    said = reports.get(timeout=5).text
    assert f"127.0.0.1:{port}: cannot listen there" in said and "flies on without the live view" in said
    assert sum(1 for _ in LogReader(log).messages()) == 10
