"""Benchmark: what recording a fleet to MCAP costs, and the state encoding it uses.

    python -m mavfleet.tools.bench.recording [--vehicles 64] [--seconds 10] [--runs 3]

(a) The encoding: one flying vehicle's control-rate state records (250 Hz), encoded and written
    to an MCAP file, as JSON (what the logs used to hold) and as protobuf (logs.state_codec, what
    they hold now): microseconds per record and bytes per record.
(b) The fleet: the unpaced speed of --vehicles flying vehicles recorded (`mavfleet sitl --record`,
    recorder process and all) against the same fleet unrecorded, alternating, median of --runs.
    The fleet's cost is linear in its size, so the speed ratio is the ratio of the vehicle counts
    the two hold at 1x. Target: >= 0.85 (exit 1 if missed).
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from pathlib import Path

from mavfleet.logs.recorder import McapRecorder
from mavfleet.logs.state_codec import decode_state, encode_fields, encode_state
from mavfleet.sitl.fleet_config import FleetConfig
from mavfleet.sitl.fleet_vehicles import build_vehicle
from mavfleet.tools.bench.fleet import gcs_sink, measure

TARGET_RATIO = 0.85


def encoding_costs(ticks: int = 5000) -> dict[str, tuple[float, float]]:
    """(us to encode and write one state record, bytes per record) per encoding."""
    sink = gcs_sink()
    records: list = []
    cfg = FleetConfig(count=1, first_instance=201, gcs_remote_port=sink.getsockname()[1])
    mv = build_vehicle(cfg, 201, records.append)
    try:
        v = mv.vehicle
        for _ in range(250 * 12):
            mv.tick()
        v.arm()
        v.takeoff(5.0)
        for _ in range(250 * 6):
            mv.tick()
        records.clear()
        for _ in range(ticks):
            mv.tick()
    finally:
        mv.close()
        sink.close()
    states = [(r[1], decode_state(encode_fields(*r[3]))) for r in records if r[0] == "state"]  # as the log holds it
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name, encode in (("json", _json), ("protobuf", encode_state)):
            rec = McapRecorder(Path(tmp) / f"{name}.mcap")
            t0 = time.perf_counter()
            size = 0
            for t_us, state in states:
                data = encode(state)
                size += len(data)
                rec.raw("/vehicle1/state", name, t_us, data)
            rec.close()
            out[name] = ((time.perf_counter() - t0) / len(states) * 1e6, size / len(states))
    return out


def _json(state: dict) -> bytes:
    return json.dumps(state, allow_nan=False).encode()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--vehicles", type=int, default=64)
    ap.add_argument("--seconds", type=float, default=10.0, help="wall seconds per measurement")
    ap.add_argument("--runs", type=int, default=3)
    args = ap.parse_args(argv)
    costs = encoding_costs()
    print("recording benchmark: a flying vehicle's state records (250 Hz), encoded and written to MCAP")
    for name, (us, size) in costs.items():
        print(f"  {name:9s} {us:6.1f} us per record, {size:4.0f} bytes")
    print(f"  protobuf / json: {costs['protobuf'][0] / costs['json'][0]:.2f} of the time, "
          f"{costs['protobuf'][1] / costs['json'][1]:.2f} of the bytes")  # fmt: skip
    plain, recorded = [], []
    with tempfile.TemporaryDirectory() as tmp:
        for run in range(args.runs):
            plain.append(min(r.speed for r in measure(args.vehicles, 100.0, args.seconds)))
            log = str(Path(tmp) / f"run{run}.mcap")
            recorded.append(min(r.speed for r in measure(args.vehicles, 100.0, args.seconds, record=log)))
    a, b = statistics.median(plain), statistics.median(recorded)
    ratio = b / a
    met = ratio >= TARGET_RATIO
    runs_a, runs_b = ", ".join(f"{x:.2f}" for x in plain), ", ".join(f"{x:.2f}" for x in recorded)
    print(f"fleet of {args.vehicles} flying, unpaced: unrecorded {a:.2f}x (runs {runs_a}), "
          f"recorded {b:.2f}x (runs {runs_b})")  # fmt: skip
    print(f"recorded / unrecorded vehicle count at 1x: {ratio:.2f}, target >= {TARGET_RATIO}: "
          f"{'met' if met else 'MISSED'}")  # fmt: skip
    return 0 if met else 1


if __name__ == "__main__":
    raise SystemExit(main())
