"""The tick bench's counts: one vehicle-tick's Python bytecodes split by module, its machine instructions, and its
cache misses."""

import shutil
import sys

import pytest

from mavfleet.autopilot.mavlink.links import ReadinessPoller
from mavfleet.sitl.fleet_config import FleetConfig
from mavfleet.sitl.fleet_vehicles import build_vehicle
from mavfleet.tools.bench.cache_misses import _misses, cache_options
from mavfleet.tools.bench.fleet import gcs_sink
from mavfleet.tools.bench.hover import run
from mavfleet.tools.bench.instructions import count_instructions
from mavfleet.tools.bench.tick import count_bytecodes


def test_the_bytecode_count_is_a_vehicle_ticks_python_split_by_module_and_leaves_no_trace_behind() -> None:
    sink = gcs_sink()
    cfg = FleetConfig(count=2, first_instance=230, gcs_remote_port=sink.getsockname()[1], strict_handlers=True)
    fleet = [build_vehicle(cfg, i) for i in cfg.instances()]
    poller = ReadinessPoller([link for v in fleet for link in v.udp_links()])
    try:
        run(fleet, poller, 0.2)
        ops, calls, by_module = count_bytecodes(fleet, poller, 0.1)
        again, _, _ = count_bytecodes(fleet, poller, 0.1)
    finally:
        poller.close()
        for v in fleet:
            v.close()
        sink.close()
    assert sys.gettrace() is None
    names = [name for name, _ in by_module]
    assert {"mavfleet.sitl.quadrotor", "mavfleet.autopilot.autopilot", "mavfleet.sitl.sensors"} <= set(names[:10]), (
        names
    )  # with the telemetry and its frames
    assert sum(n for _, n in by_module) == pytest.approx(ops)
    assert 500 < ops < 20_000 and 10 < calls < ops / 5
    assert again == pytest.approx(ops, rel=0.2)  # the same vehicles a moment later: about the same count


@pytest.mark.slow  # two runs under callgrind, about 2 minutes
@pytest.mark.skipif(shutil.which("valgrind") is None, reason="needs valgrind")
def test_the_instruction_count_repeats_and_holds_the_physics_steps() -> None:
    first = count_instructions(vehicles=1, ticks=50)
    again = count_instructions(vehicles=1, ticks=50)
    assert first is not None and again is not None and first.vehicle_ticks == 50
    assert again.per_vehicle_tick == pytest.approx(first.per_vehicle_tick, rel=1e-3)
    # four physics steps of 20-80k instructions each, and the flight software and the endpoint on top
    assert 80e3 < first.jsbsim_per_vehicle_tick < 320e3
    assert 1.3 < first.over_jsbsim < 4.0


def test_the_cache_simulation_takes_this_hosts_caches_and_reads_the_misses_of_the_ticks_and_of_jsbsim(
    tmp_path,
) -> None:
    caches = [(1, "Data", "32K", 8), (1, "Instruction", "32K", 8), (2, "Unified", "1024K", 16),
              (3, "Unified", "32768K", 11)]  # fmt: skip
    for index, (level, kind, size, ways) in enumerate(caches):
        folder = tmp_path / f"index{index}"
        folder.mkdir()
        for name, value in (("level", level), ("type", kind), ("size", size), ("ways_of_associativity", ways),
                            ("coherency_line_size", 64)):  # fmt: skip
            (folder / name).write_text(f"{value}\n")
    # one core's L2 is the last level simulated, not the L3 the cores share
    assert cache_options(tmp_path) == ["--D1=32768,8,64", "--I1=32768,8,64", "--LL=1048576,16,64"]
    assert cache_options(tmp_path / "missing") == ["--D1=49152,12,64", "--I1=65536,8,64", "--LL=2097152,16,64"]
    annotated = """Events shown:     Ir D1mr DLmr DLmw
--------------------------------------------------------------------------------
1,000,000 (100.0%) 9,000 (100.0%) 3,200 (100.0%) 1,600 (100.0%)  PROGRAM TOTALS
  600,000 (60.00%) 5,000 (55.56%) 2,000 (62.50%)   800 (50.00%)  ???:JSBSim::FGFDMExec::Run() [_jsbsim.so]
  100,000 (10.00%) 1,000 (11.11%)   100 ( 3.12%)    50 ( 3.12%)  ???:JSBSim::FGFDMExec::Run() [a child]
"""
    assert _misses(annotated) == ((3200, 1600), (2000, 800))
