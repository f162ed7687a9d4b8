"""A fleet worker ticks its vehicles part by part (sitl.mavlink_vehicle.tick_all): each must fly as if ticked whole."""

from __future__ import annotations

from mavfleet.autopilot.mavlink import MemoryLink
from mavfleet.sitl import SimulationDiverged, WindConfig
from mavfleet.sitl.mavlink_vehicle import MavlinkVehicle, tick_all
from mavfleet.sitl.vehicle import SimVehicle


def _fleet(n: int, record=None) -> tuple[list[MavlinkVehicle], list[MemoryLink]]:
    """Vehicles unlike each other: the two airframes, calm air and a turbulent wind, their own seeds, and from
    the third on every third flying on the ground truth instead of its estimator."""
    vehicles, peers = [], []
    for i in range(n):
        link, peer = MemoryLink.pair("vehicle", "gcs")
        wind = WindConfig.steady(east_m_s=4.0, gusts_m_s=1.0) if i % 2 else None
        sim = SimVehicle(("quad_x", "quad_250")[i % 2], seed=7 * i + 1, wind=wind, trace=False,
                         start_ned_m=(3.0 * i, 0.0, 0.0), outer_loop_phase=i,
                         estimator="truth" if i % 3 == 2 else "ekf")  # fmt: skip
        vehicles.append(MavlinkVehicle(sim, i + 1, [link], record=record, strict_handlers=True))
        peers.append(peer)
    return vehicles, peers


def _take_off(vehicles: list[MavlinkVehicle], tick) -> None:
    for _ in range(250 * 10):
        tick()
    for v in vehicles:
        v.vehicle.arm()
        v.vehicle.takeoff(4.0 + v.sysid)


def test_vehicles_ticked_part_by_part_fly_and_talk_exactly_as_ticked_whole() -> None:
    whole, whole_peers = _fleet(3)
    parts, parts_peers = _fleet(3)

    def tick_whole() -> None:
        for v in whole:
            v.tick()

    def tick_parts() -> None:
        assert tick_all(parts) == {}

    _take_off(whole, tick_whole)
    _take_off(parts, tick_parts)
    heard_whole, heard_parts = [[] for _ in whole], [[] for _ in parts]
    for _ in range(250 * 6):
        tick_whole()
        tick_parts()
        for heard, peers in ((heard_whole, whole_peers), (heard_parts, parts_peers)):
            for h, peer in zip(heard, peers, strict=True):
                h.extend(peer.receive())
    for a, b in zip(whole, parts, strict=True):
        assert a.vehicle.truth == b.vehicle.truth
        assert a.vehicle.autopilot.status == b.vehicle.autopilot.status
        assert b.vehicle.truth.position_ned_m[2] < -3.0  # it flew
    assert heard_whole == heard_parts
    assert all(len(h) > 100 for h in heard_parts)


def test_a_vehicle_that_fails_is_left_out_of_the_rest_of_the_tick_and_the_others_tick_on() -> None:
    vehicles, _ = _fleet(3)
    for _ in range(10):
        assert tick_all(vehicles) == {}
    before = [v.physics.time_us for v in vehicles]
    vehicles[1].physics.inject_divergence()
    failed = tick_all(vehicles)
    assert list(failed) == [vehicles[1]]
    assert isinstance(failed[vehicles[1]], SimulationDiverged)
    assert [v.physics.time_us - t for v, t in zip(vehicles, before, strict=True)][::2] == [4000, 4000]
    survivors = [vehicles[0], vehicles[2]]
    assert tick_all(survivors) == {}
    assert [v.physics.time_us for v in survivors] == [t + 8000 for t in before[::2]]


class _OtherKind:
    """A vehicle that ticks whole (as sitl.hil.HilVehicle): it says when it ticked."""

    def __init__(self, log: list) -> None:
        self.log = log

    def tick(self) -> None:
        self.log.append("other")


def test_another_kind_of_vehicle_ticks_whole_in_the_last_pass_in_the_order_given() -> None:
    log: list = []
    ours, _ = _fleet(2, record=lambda r: log.append(r[2]) if r[0] == "state" else None)
    log.clear()
    assert tick_all([ours[0], _OtherKind(log), ours[1]]) == {}
    assert log == [1, "other", 2]  # the state records of sysid 1 and 2, with the other between them
    log.clear()
    calls: list = []
    assert tick_all([_OtherKind(log), ours[0]], lambda v: calls.append(v)) == {}
    assert len(calls) == 1 and isinstance(calls[0], _OtherKind) and log == [1]
