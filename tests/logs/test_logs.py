"""`mavfleet logs`: info, replay, plot, export, analyze and recover on a real recorded flight.

The recording is a real lockstep formation flight (`mavfleet run --record`): JSBSim vehicles,
their MAVLink endpoints, the daemon and its CasADi solves. Cut and damaged copies are made from
it byte for byte; the tlog is read back by pymavlink's own mavutil and mavlogdump.py; replays go
over real loopback sockets.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import multiprocessing
import random
import shutil
import socket
import subprocess
import sys
import threading
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from mavfleet.logs.export import Selection, recorded_frames
from mavfleet.logs.reader import LogReader
from mavfleet.tools.cli import main
from mavfleet.tools.scenario import bundled_scenarios

SHORT = Path(__file__).parents[1] / "scenarios" / "short.toml"


@pytest.fixture(scope="module")
def run_log(tmp_path_factory) -> Path:
    """`mavfleet run short.toml --record run.mcap --quiet`; what it printed is kept beside, in run.txt."""
    path = tmp_path_factory.mktemp("logs") / "run.mcap"
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        assert main(["run", str(SHORT), "--record", str(path), "--quiet"]) == 0
    path.with_suffix(".txt").write_text(printed.getvalue())
    return path


def cli(capsys, *args: str) -> tuple[int, str, str]:
    code = main(list(args))
    out, err = capsys.readouterr()
    return code, out, err


def cut_copy(src: Path, dst: Path, size: int) -> Path:
    dst.write_bytes(src.read_bytes()[:size])
    return dst


def whole_messages(path: Path) -> list[tuple[str, int, bytes]]:
    return [(m.topic, m.log_time_ns, m.data) for m in LogReader(path).messages()]


# -- info ---------------------------------------------------------------------------------------
def test_info_names_vehicles_channels_rates_metadata_and_completeness(run_log, capsys) -> None:
    code, out, _ = cli(capsys, "logs", "info", str(run_log), "--json")
    assert code == 0
    s = json.loads(out)
    assert s["complete"] and not s["losses"]
    assert s["vehicles"] == [1, 2]
    rates = {c["topic"]: c["rate_hz"] for c in s["channels"]}
    assert rates["/vehicle1/state"] == pytest.approx(250.0, rel=0.01)
    assert rates["/vehicle2/pose"] == pytest.approx(50.0, rel=0.01)
    assert rates["/formation/vehicle2"] == pytest.approx(10.0, rel=0.05)
    assert {"/tf", "/formation/scene", "/vehicle1/mavlink/api/out"} <= rates.keys()
    meta = s["metadata"]["mavfleet"]
    assert meta["command"] == "mavfleet run" and meta["seed"] == "1"
    assert "[[vehicle]]" in meta["scenario_toml"] and int(meta["wall_clock_start_ns"]) > 1.7e18
    assert meta["version_jsbsim"] and meta["version_pymavlink"] and meta["version_casadi"]
    code, out, _ = cli(capsys, "logs", "info", str(run_log))
    assert "complete (summary and indexes present)" in out and "vehicles:  1, 2" in out


# -- cut and damaged files ----------------------------------------------------------------------
@dataclass
class CutOutcome:
    """What the reader and each subcommand made of one cut copy: (exit code, stdout, stderr) per subcommand."""

    size: int
    messages: int
    digest: str  # of the messages read, in order (messages_digest)
    complete: bool
    runs: dict[str, tuple[int, str, str]]


def messages_digest(messages: list[tuple[str, int, bytes]]) -> str:
    h = hashlib.sha256()
    for topic, time_ns, data in messages:
        h.update(f"{topic}\0{time_ns}\0{len(data)}\0".encode())
        h.update(data)
    return h.hexdigest()


def read_cut(src: Path, size: int, work: Path) -> CutOutcome:
    """Cut src at size bytes, read it, and run every `mavfleet logs` subcommand on it (in a pool's process)."""
    cut = cut_copy(src, work / f"cut{size}.mcap", size)
    log = LogReader(cut)
    got = [(m.topic, m.log_time_ns, m.data) for m in log.messages()]
    commands = {
        "info": ["info", str(cut)],
        "export": ["export", str(cut), "--tlog", str(work / f"cut{size}.tlog")],
        "recover": ["recover", str(cut), str(work / f"rec{size}.mcap")],
        "analyze": ["analyze", str(cut)],
    }
    runs = {}
    for name, args in commands.items():
        out, err = io.StringIO(), io.StringIO()
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            code = main(["logs", *args])
        runs[name] = (code, out.getvalue(), err.getvalue())
    return CutOutcome(size, len(got), messages_digest(got), log.report.complete, runs)


@pytest.mark.parametrize("random_cuts", [12, pytest.param(60, marks=pytest.mark.slow)])
def test_every_subcommand_reads_a_file_cut_anywhere_up_to_its_last_good_record(run_log, tmp_path, random_cuts) -> None:
    data_len = run_log.stat().st_size
    full = whole_messages(run_log)
    rng = random.Random(7)
    offsets = sorted({9, 40, 200, data_len - 1, data_len - 30, *rng.sample(range(8, data_len), random_cuts)})
    spawn = multiprocessing.get_context("spawn")  # two cores: the cuts in two processes, each its own files
    with ProcessPoolExecutor(2, mp_context=spawn) as pool:
        outcomes = list(pool.map(read_cut, [run_log] * len(offsets), offsets, [tmp_path] * len(offsets)))
    previous = -1
    for cut in outcomes:
        size, got = cut.size, cut.messages
        assert cut.digest == messages_digest(full[:got]), f"cut at {size}: the messages read are not the file's first"
        assert got >= previous, f"cut at {size}: fewer messages than a shorter cut gave"
        previous = got
        assert not cut.complete
        code, out, err = cut.runs["info"]
        assert code in (0, 3) and "Traceback" not in err
        assert "cut off" in out
        code, out, err = cut.runs["export"]
        assert code == (0 if got else 3), err
        assert err.count("warning:") == 1, err  # said once
        code, out, err = cut.runs["recover"]
        assert code == (0 if got else 3)
        code, out, err = cut.runs["analyze"]
        assert code in (0, 2, 3) and "Traceback" not in err, err
        if code == 0:
            assert "V2     V1" in out
        else:
            assert len(err.strip().splitlines()) <= 3, err


def test_a_damaged_chunk_is_skipped_and_reported_and_the_rest_is_read(run_log, tmp_path, capsys) -> None:
    data = bytearray(run_log.read_bytes())
    data[len(data) // 2] ^= 0xFF
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    log = LogReader(bad)
    got = [(m.topic, m.log_time_ns) for m in log.messages()]
    assert len(log.report.losses) == 1
    loss = log.report.losses[0]
    assert loss.start_ns is not None and loss.end_ns > loss.start_ns
    full = whole_messages(run_log)
    assert 0 < len(full) - len(got) < len(full) // 5
    assert got[-1] == (full[-1][0], full[-1][1]), "the messages after the damaged chunk were not read"
    code, out, err = cli(capsys, "logs", "info", str(bad))
    assert code == 0 and "damaged" in out and "lost:" in out


def test_recover_writes_a_complete_indexed_copy_of_what_a_cut_file_holds(run_log, tmp_path, capsys) -> None:
    cut = cut_copy(run_log, tmp_path / "cut.mcap", int(run_log.stat().st_size * 0.6))
    readable = whole_messages(cut)
    code, out, err = cli(capsys, "logs", "recover", str(cut), str(tmp_path / "whole.mcap"))
    assert code == 0 and "warning:" in err
    whole = LogReader(tmp_path / "whole.mcap")
    assert [(m.topic, m.log_time_ns, m.data) for m in whole.messages()] == readable
    assert whole.report.complete and not whole.report.losses
    with (tmp_path / "whole.mcap").open("rb") as f:  # mcap's indexed reader, through the summary
        reader = make_reader(f)
        assert reader.get_summary().statistics.message_count == len(readable)
        assert sum(1 for _ in reader.iter_messages(log_time_order=True)) == len(readable)
    assert whole.metadata["mavfleet"]["scenario_toml"]
    code, _, err = cli(capsys, "logs", "recover", str(cut), str(cut))
    assert code == 2 and "another name" in err


# -- export ---------------------------------------------------------------------------------------
def test_a_tlog_reads_back_frame_for_frame_in_mavutil_and_mavlogdump(run_log, tmp_path, capsys) -> None:
    from pymavlink import mavutil

    tlog = tmp_path / "run.tlog"
    code, out, err = cli(capsys, "logs", "export", str(run_log), "--tlog", str(tlog))
    assert code == 0, err
    frames, _ = recorded_frames(run_log)
    conn = mavutil.mavlink_connection(str(tlog))
    back = []
    while (msg := conn.recv_msg()) is not None:
        back.append((round(msg._timestamp * 1e6), msg.get_msgbuf()))
    assert len(back) == len(frames) > 1000
    assert back == [(f.time_ns // 1000, f.frame.data) for f in frames]
    assert {f.sysid for f in frames} == {1, 2}
    dump = shutil.which("mavlogdump.py") or str(Path(sys.executable).parent / "mavlogdump.py")
    r = subprocess.run([sys.executable, dump, "--types", "ATTITUDE", "--format", "csv", str(tlog)],
                       capture_output=True, text=True, timeout=120)  # fmt: skip
    assert r.returncode == 0, r.stderr
    attitude = sum(1 for f in frames if f.frame.msgid == 30)
    assert len(r.stdout.strip().splitlines()) == attitude + 1  # the header, then one row a frame


def test_a_filtered_tlog_holds_only_those_types_vehicles_and_times(run_log, tmp_path, capsys) -> None:
    from pymavlink import mavutil

    tlog = tmp_path / "f.tlog"
    code, _, err = cli(capsys, "logs", "export", str(run_log), "--tlog", str(tlog), "--types", "ATTITUDE,HEARTBEAT",
                       "--vehicles", "2", "--start", "10", "--end", "20")  # fmt: skip
    assert code == 0, err
    conn = mavutil.mavlink_connection(str(tlog))
    seen = []
    while (msg := conn.recv_msg()) is not None:
        seen.append((msg.get_type(), msg.get_srcSystem(), msg._timestamp))
    assert {s[0] for s in seen} == {"ATTITUDE", "HEARTBEAT"}
    assert {s[1] for s in seen} == {2}
    assert min(s[2] for s in seen) >= 10.0 and max(s[2] for s in seen) <= 20.0


def test_csv_has_one_table_per_vehicle_and_type_with_time_first(run_log, tmp_path, capsys) -> None:
    out_dir = tmp_path / "csv"
    code, out, err = cli(capsys, "logs", "export", str(run_log), "--csv", str(out_dir), "--vehicles", "1")
    assert code == 0, err
    names = {p.name for p in out_dir.iterdir()}
    assert {"vehicle1_ATTITUDE.csv", "vehicle1_LOCAL_POSITION_NED.csv", "vehicle1_state.csv",
            "formation_vehicle1.csv"} <= names  # fmt: skip
    assert not any(n.startswith("vehicle2") for n in names)
    lines = (out_dir / "vehicle1_ATTITUDE.csv").read_text().splitlines()
    assert lines[0].split(",")[:3] == ["time_s", "time_boot_ms", "roll"]
    frames, _ = recorded_frames(run_log, Selection(frozenset({1})))
    assert len(lines) - 1 == sum(1 for f in frames if f.frame.msgid == 30)
    state_head = (out_dir / "vehicle1_state.csv").read_text().splitlines()[0].split(",")
    assert state_head[0] == "time_s" and "position_ned_m_2" in state_head
    t = [float(x.split(",")[0]) for x in lines[1:]]
    gaps = sorted(b - a for a, b in zip(t, t[1:], strict=False))
    assert t == sorted(t) and abs(gaps[len(gaps) // 2] - 0.01) < 0.002  # ATTITUDE at PX4's 100 Hz of the API link


def test_an_epoch_copy_moves_log_times_to_the_wall_clock_and_keeps_sim_time_inside(run_log, tmp_path, capsys) -> None:
    out = tmp_path / "epoch.mcap"
    code, _, err = cli(capsys, "logs", "export", str(run_log), "--mcap", str(out), "--epoch")
    assert code == 0, err
    start = int(LogReader(run_log).read_metadata()["mavfleet"]["wall_clock_start_ns"])
    a, b = whole_messages(run_log), whole_messages(out)
    assert len(a) == len(b)
    assert all(tb == ta + start and da == db for (_, ta, da), (_, tb, db) in zip(a, b, strict=True))
    with out.open("rb") as f:
        assert make_reader(f).get_summary().statistics.message_start_time == a[0][1] + start


# -- analyze --------------------------------------------------------------------------------------
def test_analyze_gives_one_table_from_one_file_from_the_fleet_alone_and_from_a_pair(run_log, tmp_path, capsys) -> None:
    code, one, err = cli(capsys, "logs", "analyze", str(run_log), "--json")
    assert code == 0, err
    # the fleet's messages alone (what `mavfleet sitl --record` holds), without the daemon's ticks
    from mavfleet.logs.export import copy_mcap

    fleet = tmp_path / "fleet.mcap"
    copy_mcap(run_log, fleet, keep=lambda topic, _t: not topic.startswith("/formation"))
    assert not any(m.topic.startswith("/formation") for m in LogReader(fleet).messages())
    code, alone, err = cli(capsys, "logs", "analyze", str(fleet), "--scenario", str(SHORT), "--json")
    assert code == 0, err
    code, pair, err = cli(capsys, "logs", "analyze", str(SHORT), "--fleet", str(fleet), "--formation", str(run_log),
                          "--json")  # fmt: skip
    assert code == 0, err
    rows = [json.loads(x)["vehicles"] for x in (one, alone, pair)]
    assert rows[0] == rows[1] == rows[2]
    v2 = rows[0][1]
    assert v2["vehicle"] == 2 and v2["whole"]["samples"] > 1000 and 0 < v2["whole"]["rms_x_m"] < 0.1


def test_analyze_of_a_fleet_log_without_a_scenario_asks_for_one(run_log, tmp_path, capsys) -> None:
    from mavfleet.logs.recorder import McapRecorder

    bare = tmp_path / "bare.mcap"
    rec = McapRecorder(bare)
    for m in LogReader(run_log).messages(lambda t: t.endswith("/state")):
        rec.state(m.log_time_ns // 1000, int(m.topic.split("/")[1][7:]), m.data)
    rec.close()
    code, _, err = cli(capsys, "logs", "analyze", str(bare))
    assert code == 2 and "give --scenario" in err


# -- replay -------------------------------------------------------------------------------------
RECEIVER = """
import socket, sys, time
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 23)
s.bind(("127.0.0.1", 0))
print(s.getsockname()[1], flush=True)
s.settimeout(3.0)
with open(sys.argv[1], "wb") as out:
    while True:
        try:
            d = s.recv(65536)
        except TimeoutError:
            break
        out.write(len(d).to_bytes(4, "little") + d)
"""


def udp_receiver(tmp_path: Path) -> tuple[subprocess.Popen, int, Path]:
    """A receiver in its own process (a thread here would starve for the GIL beside the replay's
    pacing loop, and the kernel would drop what it could not take): it keeps every datagram until
    3 s of silence."""
    out = tmp_path / "received.bin"
    proc = subprocess.Popen([sys.executable, "-c", RECEIVER, str(out)], stdout=subprocess.PIPE, text=True)
    port = int(proc.stdout.readline())
    return proc, port, out


def received(proc: subprocess.Popen, out: Path) -> list[bytes]:
    proc.wait(timeout=30)
    data, got, i = out.read_bytes(), [], 0
    while i < len(data):
        n = int.from_bytes(data[i : i + 4], "little")
        got.append(data[i + 4 : i + 4 + n])
        i += 4 + n
    return got


def test_replay_sends_every_vehicles_frames_and_never_answers(run_log, capsys, tmp_path) -> None:
    from pymavlink.dialects.v20 import common as mavlink

    rx, port, rx_file = udp_receiver(tmp_path)
    # a GCS talking to the replay's tcpin target: it must hear only the recording
    tcp = socket.socket()
    tcp.bind(("127.0.0.1", 0))
    tcp_port = tcp.getsockname()[1]
    tcp.close()
    heard = bytearray()

    def gcs() -> None:
        import time

        for _ in range(50):
            try:
                c = socket.create_connection(("127.0.0.1", tcp_port), timeout=0.5)
                break
            except OSError:
                time.sleep(0.05)
        else:
            return
        arm = mavlink.MAVLink_command_long_message(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
        c.sendall(arm.pack(mavlink.MAVLink(None, srcSystem=255)))
        c.settimeout(0.5)
        try:
            while chunk := c.recv(65536):
                heard.extend(chunk)
        except OSError:
            pass
        c.close()

    g = threading.Thread(target=gcs, daemon=True)
    g.start()
    try:
        targets = ["--to", f"udpout:127.0.0.1:{port}", "--to", f"tcpin:127.0.0.1:{tcp_port}"]
        code, out, err = cli(capsys, "logs", "replay", str(run_log), *targets, "--speed", "4", "--start", "2",
                             "--end", "8")  # fmt: skip
    finally:
        g.join(timeout=10)
    got = received(rx, rx_file)
    assert code == 0, err
    frames, _ = recorded_frames(run_log, Selection(start_s=2, end_s=8))
    assert b"".join(got) == b"".join(f.frame.data for f in frames)
    parser = mavlink.MAVLink(None)
    sysids = {m.get_srcSystem() for m in parser.parse_buffer(b"".join(got)) or []}
    assert sysids == {1, 2}
    assert len(heard) > 1000, "the GCS on the tcpin target heard nothing"
    assert bytes(heard) in b"".join(f.frame.data for f in frames)  # a stretch of the recording, no answer in it


def test_replay_keeps_the_recorded_schedule_at_a_speed_up(run_log) -> None:
    from mavfleet.logs.replay import replay

    frames, _ = recorded_frames(run_log, Selection(start_s=5, end_s=9))
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    from mavfleet.logs.replay import open_targets

    targets = open_targets([f"udpout:127.0.0.1:{sock.getsockname()[1]}"])
    import time

    wall0 = time.monotonic()
    stats = replay(frames, targets, speed=8.0)
    wall = time.monotonic() - wall0
    sock.close()
    assert stats.frames == len(frames)
    span = (frames[-1].time_ns - frames[0].time_ns) * 1e-9
    assert wall >= span / 8.0  # paced, not as fast as possible
    # each frame went when log time / 8 said (the bench measures how closely: p99 against 5 ms)
    assert np.median(stats.lateness_s) < 0.05, np.median(stats.lateness_s)


# -- Foxglove -----------------------------------------------------------------------------------
def test_foxglove_channels_validate_against_foxglove_sdks_schemas(run_log) -> None:
    fox = pytest.importorskip("foxglove.messages")
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

    log = LogReader(run_log)
    firsts = {}
    for m in log.messages():
        firsts.setdefault(m.topic, m)
    stored = {ch.topic: log.schemas[ch.schema_id] for ch in log.channels.values() if ch.schema_id}
    checked = set()
    for topic, schema in stored.items():
        name = schema.name
        if not name.startswith("foxglove."):
            continue
        cls = getattr(fox, name.split(".", 1)[1])
        fds = descriptor_pb2.FileDescriptorSet.FromString(cls.get_schema().data)
        messages = {f".{f.package}.{m.name}": m for f in fds.file for m in f.message_type}
        root = messages[f".{name}"]
        if schema.encoding == "protobuf":  # what Foxglove does: the message type from the schema in the file
            ours = descriptor_pb2.FileDescriptorSet.FromString(schema.data)
            pool = descriptor_pool.DescriptorPool()
            for f in ours.file:
                pool.Add(f)
            for f in ours.file:  # the published definitions, field for field
                for m in f.message_type:
                    theirs = messages[f".{f.package}.{m.name}"]
                    fields = [(x.name, x.number, x.type, x.label, x.type_name) for x in m.field]
                    published = [(x.name, x.number, x.type, x.label, x.type_name) for x in theirs.field]
                    assert fields == published, f"{name}: {m.name}"
            decoded = message_factory.GetMessageClass(pool.FindMessageTypeByName(name)).FromString(firsts[topic].data)
            assert decoded.timestamp.seconds * 10**9 + decoded.timestamp.nanos == firsts[topic].log_time_ns, topic
            _check(firsts[topic].decode(), root, messages, f"{topic}")
        else:
            _check(firsts[topic].json(), root, messages, f"{topic}")
            assert set(json.loads(schema.data)["properties"]) == {f.name for f in root.field}, (
                f"{name}: field set differs"
            )
        checked.add(name)
    assert checked == {"foxglove.LocationFix", "foxglove.PoseInFrame", "foxglove.Log", "foxglove.FrameTransform",
                       "foxglove.SceneUpdate"}  # fmt: skip


def _check(value, message, messages, where: str) -> None:
    """A JSON value against a protobuf message as Foxglove's JSON encoding spells it ({sec, nsec} times)."""
    from google.protobuf.descriptor_pb2 import FieldDescriptorProto as F

    if message.name in ("Timestamp", "Duration"):
        assert set(value) == {"sec", "nsec"}, where
        assert all(isinstance(value[k], int) and value[k] >= 0 for k in value), where
        return
    fields = {f.name: f for f in message.field}
    assert set(value) <= fields.keys(), f"{where}: {set(value) - fields.keys()} not in {message.name}"
    for key, v in value.items():
        f = fields[key]
        items = v if f.label == F.LABEL_REPEATED else [v]
        if f.label == F.LABEL_REPEATED:
            assert isinstance(v, list), f"{where}.{key}"
        for item in items:
            if f.type == F.TYPE_MESSAGE:
                _check(item, messages[f.type_name], messages, f"{where}.{key}")
            elif f.type in (F.TYPE_DOUBLE, F.TYPE_FLOAT):
                assert isinstance(item, (int, float)) and not isinstance(item, bool), f"{where}.{key}"
            elif f.type in (F.TYPE_ENUM, F.TYPE_INT32, F.TYPE_UINT32, F.TYPE_FIXED32, F.TYPE_INT64):
                assert isinstance(item, int) and not isinstance(item, bool), f"{where}.{key}"
            elif f.type == F.TYPE_STRING:
                assert isinstance(item, str), f"{where}.{key}"
            elif f.type == F.TYPE_BOOL:
                assert isinstance(item, bool), f"{where}.{key}"


def test_transforms_place_each_home_in_the_shared_frame_and_the_scene_shows_path_and_slots(run_log) -> None:
    from mavfleet.tools.scenario import load_scenario

    scenario = load_scenario(SHORT)
    tf, scenes = {}, []
    for m in LogReader(run_log).messages(lambda t: t in ("/tf", "/formation/scene")):
        if m.topic == "/tf":
            t = m.json()
            tf[t["child_frame_id"]] = t
        else:
            scenes.append(m.json())
    for v in scenario.formation.vehicles:
        t = tf[f"vehicle{v.id}_home_ned"]
        assert t["parent_frame_id"] == "shared_ned"
        assert t["translation"]["x"] == pytest.approx(v.start_ned_m[0], abs=0.05)
        assert t["translation"]["y"] == pytest.approx(v.start_ned_m[1], abs=0.05)
    path = scenes[0]["entities"][0]
    assert path["id"] == "reference" and len(path["lines"][0]["points"]) > 10
    slots = [e for s in scenes for e in s["entities"] if e["id"] == "slots"]
    assert len(slots) > 100 and len(slots[-1]["spheres"]) == len(scenario.formation.vehicles)


# -- plot ---------------------------------------------------------------------------------------
def test_plot_draws_the_papers_and_flight_reviews_figures(run_log, tmp_path, capsys) -> None:
    pytest.importorskip("matplotlib")
    code, out, err = cli(capsys, "logs", "plot", str(run_log), "--out", str(tmp_path / "plots"))
    assert code == 0, err
    names = {Path(line).name for line in out.split()}
    assert names == {"xy.png", "formation_error.png", "altitude.png", "attitude.png", "rates.png", "velocity.png",
                     "rotors.png"}  # fmt: skip
    for n in names:
        assert (tmp_path / "plots" / n).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_plot_without_matplotlib_says_how_to_get_it(run_log, tmp_path, capsys, monkeypatch) -> None:
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # as if the plot extra were not installed
    code, _, err = cli(capsys, "logs", "plot", str(run_log), "--out", str(tmp_path / "p"))
    assert code == 2 and "pip install 'mavfleet[plot]'" in err


# -- bad input ------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["info", "{missing}"], "cannot read it"),
        (["info", "{not_mcap}"], "not an MCAP file"),
        (["export", "{log}", "--tlog", "{out}/x.tlog", "--vehicles", "7"], "no vehicle 7"),
        (["export", "{log}", "--csv", "{out}/csv", "--start", "20", "--end", "10"], "is after --end"),
        (["export", "{log}", "--tlog", "{out}/no/such/dir/x.tlog"], "no such folder"),
        (["export", "{log}", "--tlog", "{out}/x.tlog", "--types", "NOT_A_MESSAGE"], "no MAVLink message"),
        (["replay", "{log}", "--vehicles", "9"], "no vehicle 9"),
        (["replay", "{log}", "--speed", "-1"], "must be >= 0"),
        (["plot", "{log}", "--out", "{out}/plots", "--start", "5", "--end", "1"], "is after --end"),
    ],
)
def test_bad_input_is_one_clear_line_and_writes_nothing(run_log, tmp_path, capsys, args, message) -> None:
    (tmp_path / "not.mcap").write_text("hello")
    fill = {"missing": tmp_path / "none.mcap", "not_mcap": tmp_path / "not.mcap", "log": run_log, "out": tmp_path}
    before = set(tmp_path.rglob("*"))
    code, out, err = cli(capsys, "logs", *[a.format(**fill) for a in args])
    assert code == 2
    assert message in err and len(err.strip().splitlines()) == 1, err
    assert set(tmp_path.rglob("*")) == before  # nothing written, not even half


def test_an_unwritable_output_folder_and_a_port_in_use_are_refused(run_log, tmp_path, capsys) -> None:
    # /proc takes no new files, whoever asks (root included)
    code, _, err = cli(capsys, "logs", "export", str(run_log), "--tlog", "/proc/mavfleet.tlog")
    assert code == 2 and "cannot write" in err, err
    code, _, err = cli(capsys, "logs", "export", str(run_log), "--csv", "/proc/mavfleet_csv")
    assert code == 2 and "cannot make the output folder" in err, err
    busy = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    busy.bind(("127.0.0.1", 0))
    try:
        code, _, err = cli(capsys, "logs", "replay", str(run_log), "--to", f"udpin:127.0.0.1:{busy.getsockname()[1]}")
    finally:
        busy.close()
    assert code == 2 and "port in use" in err, err


def test_a_signed_replay_checks_out_with_the_key_and_keeps_ids_and_sequence(run_log) -> None:
    from pymavlink.dialects.v20 import common as mavlink

    from mavfleet.logs.replay import sign_frames

    key = bytes(range(32))
    frames, _ = recorded_frames(run_log, Selection(start_s=3, end_s=5))
    signed = sign_frames(frames, key)
    assert len(signed) == len(frames)
    plain, checker = mavlink.MAVLink(None), mavlink.MAVLink(None)
    checker.signing.secret_key = key
    for a, b in zip(frames, signed, strict=True):
        (m,) = plain.parse_buffer(a.frame.data)
        (s,) = checker.parse_buffer(b.frame.data)
        assert b.frame.data[2] & 1 and s.get_type() == m.get_type()
        assert (s.get_srcSystem(), s.get_srcComponent(), s.get_seq()) == (m.get_srcSystem(), m.get_srcComponent(),
                                                                          m.get_seq())  # fmt: skip
        assert s.get_payload() == m.get_payload()
    assert checker.signing.goodsig_count == len(frames) and checker.signing.badsig_count == 0


def test_a_log_path_that_is_a_symbolic_link_is_refused_dangling_or_not(tmp_path: Path) -> None:
    from mavfleet.logs.recorder import check_new_log

    (tmp_path / "real.mcap").write_bytes(b"someone's log")
    (tmp_path / "to-real.mcap").symlink_to(tmp_path / "real.mcap")
    (tmp_path / "dangling.mcap").symlink_to(tmp_path / "nowhere.mcap")
    for link in ("to-real.mcap", "dangling.mcap"):
        with pytest.raises(ValueError, match="is a symbolic link"):
            check_new_log(tmp_path / link, overwrite=True)
    assert not (tmp_path / "nowhere.mcap").exists()


def test_a_replay_to_a_host_that_does_not_resolve_fails_naming_it() -> None:
    from mavfleet.logs.replay import open_targets

    with pytest.raises(ValueError, match="nosuchhost.invalid.*resolve"):
        open_targets(["udpout:nosuchhost.invalid:14550"])


def test_analyze_names_a_vehicle_the_log_does_not_hold(run_log, tmp_path, capsys) -> None:
    """A scenario whose ids are not the log's vehicles (here 21 and 22 against the recording's sysids 1 and 2):
    the error names the missing vehicle and what the log holds, not a missing daemon log."""
    text = SHORT.read_text().replace("id = 1\n", "id = 21\n").replace("id = 2\n", "id = 22\n")
    shifted = tmp_path / "short21.toml"
    shifted.write_text(text.replace("leader = 1\n", "leader = 21\n"))
    code, out, err = cli(capsys, "logs", "analyze", str(shifted), "--fleet", str(run_log))
    assert code == 2, (out, err)
    assert "no vehicle with sysid 21 (the root of" in err and "its vehicles are sysids 1, 2" in err, err
    assert "--formation" not in err, err
    code, out, err = cli(capsys, "logs", "analyze", str(shifted), "--fleet", str(run_log), "--formation", str(run_log))
    assert code == 2 and "no vehicle with sysid 21" in err, err


# -- one Table 2 -------------------------------------------------------------------------------------
def test_a_run_and_logs_analyze_of_its_recording_print_the_same_figures(run_log, capsys) -> None:
    """One definition of the mission start, the sampling and V0: `mavfleet run` and `mavfleet logs analyze` on its
    recording agree to the digit (Table 2, the slots, the closest approach; every shipped scenario under -m slow)."""
    ran = run_log.with_suffix(".txt").read_text()
    code, out, err = cli(capsys, "logs", "analyze", str(run_log))
    assert code == 0, err
    figures = out.strip()
    assert "V2     V1" in figures and figures in ran, f"run:\n{ran}\nanalyze:\n{out}"


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(bundled_scenarios()))
def test_every_shipped_scenario_gives_one_table_2_run_or_analyzed(name: str, tmp_path: Path) -> None:
    from mavfleet.logs.recorder import McapRecorder, run_metadata
    from mavfleet.tools.formation_run import Figures, figures_from_logs, format_figures
    from mavfleet.tools.scenario import load_scenario, scenario_metadata
    from tests.strict import run_lockstep

    scenario = load_scenario(bundled_scenarios()[name])
    path = tmp_path / f"{name}.mcap"
    recorder = McapRecorder(path, run_metadata("mavfleet run", scenario_metadata(scenario)), scenario.formation.origin)
    try:
        result = run_lockstep(scenario, recorder)
    finally:
        recorder.close()
    ran = format_figures(scenario, Figures(result.followers, result.slots, result.separation))
    assert format_figures(scenario, figures_from_logs(scenario, path, path)) == ran
