"""Every port fuzzed with 10^4 hostile inputs (the soak, `python -m mavfleet.tools.bench.fuzz`, sends 10^6):
a real hovering vehicle on real loopback sockets, handlers strict, and a formation agent's plan port."""

from __future__ import annotations

import pytest

from mavfleet.tools.bench.fuzz import MAX_DRIFT_M, MAX_GAP_S, fuzz_plan_port, fuzz_vehicle_port

FRAMES = 10_000


@pytest.mark.parametrize(("port", "instance"), [("api", 150), ("gcs", 151), ("tcp", 152)])
def test_a_fuzzed_port_leaves_the_vehicle_hovering_on_time_and_counts_the_drops(port: str, instance: int) -> None:
    r = fuzz_vehicle_port(port, FRAMES, seed=7, instance=instance)  # raises if any handler raised: strict
    assert r.frames == FRAMES
    assert r.worst_gap_s < MAX_GAP_S, f"heartbeat gap {r.worst_gap_s:.2f} s"
    assert r.drift_m < MAX_DRIFT_M, f"hover drift {r.drift_m:.3f} m"
    assert r.dropped > FRAMES // 10, "SYS_STATUS does not count the garbage"
    assert not r.notes, r.notes


def test_the_plan_port_drops_and_counts_garbage_and_takes_a_good_plan_after() -> None:
    r = fuzz_plan_port(FRAMES, seed=7, base_port=15950)
    assert r.dropped > FRAMES // 10 and not r.notes, r.notes
