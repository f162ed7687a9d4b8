"""The agents' plan exchange over real UDP: good plans arrive as sent (float32), bad datagrams are counted."""

from __future__ import annotations

import socket
import time

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from mavfleet.formation.plans import COMPANION_COMPID, PlanMessage, UdpPlanBus, encode

BASE_PORT = 24900  # clear of the formation daemon's default plan ports (14900 + id)


def plan(agent: int, floats: int = 40) -> PlanMessage:
    state = (1.0, -2.0, 0.5, -5.0, 0.1, 0.2, 0.0, 0.0, 0.0, 0.0)
    return PlanMessage(agent, 1_000_000, 2, 12.5, state, np.arange(floats, dtype=float).reshape(-1, 2) / 7)


@pytest.fixture
def bus():
    b = UdpPlanBus(own=[1], everyone=[1, 2], base_port=BASE_PORT)
    yield b
    b.close()


def received(bus: UdpPlanBus, datagrams: list[bytes]) -> list[PlanMessage]:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as out:
        for data in datagrams:
            out.sendto(data, ("127.0.0.1", BASE_PORT + 1))
    time.sleep(0.05)
    return bus.poll(0.0)


def frames_of(msg: PlanMessage, compid: int = COMPANION_COMPID) -> list[bytes]:
    return encode(msg, mavlink.MAVLink(None, srcSystem=msg.agent, srcComponent=compid))


@pytest.mark.parametrize("floats", [40, 200])  # one frame, and a plan split over four
def test_a_plan_arrives_as_its_float32_values(bus: UdpPlanBus, floats: int) -> None:
    sent = plan(2, floats)
    (got,) = received(bus, frames_of(sent))
    assert (got.agent, got.time_us, got.status, got.mission_time_s) == (2, 1_000_000, 2, 12.5)
    assert got.state == tuple(float(np.float32(v)) for v in sent.state)
    assert np.array_equal(got.plan, sent.plan.astype(np.float32).astype(float))
    assert bus.latest[2] is got and (bus.bad_frames, bus.foreign, bus.malformed) == (0, 0, 0)


def test_garbage_a_cut_frame_another_component_and_a_bad_length_are_counted_and_dropped(bus: UdpPlanBus) -> None:
    good = frames_of(plan(2))[0]
    state = plan(2).state
    odd = mavlink.MAVLink_debug_float_array_message(5, b"fplan0", 2, [2.0, 0.0, *state, 3.0, *[0.0] * 45]).pack(
        mavlink.MAVLink(None, srcSystem=2, srcComponent=COMPANION_COMPID)
    )  # a plan of 3 floats: not pairs
    got = received(bus, [b"\xfd\x09garbage!", good[:-3], frames_of(plan(2), compid=1)[0], odd])
    assert got == [] and 2 not in bus.latest
    assert bus.bad_frames == 2 and bus.foreign == 1 and bus.malformed == 1
    (after,) = received(bus, [good])  # and the bus reads on
    assert after.agent == 2 and bus.bad_frames == 2
