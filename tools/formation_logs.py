"""Ground-truth formation errors of a live flight, from the fleet's and the daemon's MCAP logs.

    mavfleet sitl --scenario paper.toml --record fleet.mcap      # truth of every vehicle
    mavfleet formation paper.toml --record formation.mcap        # agent ticks: when the mission started

Mission time 0 is found from vehicle 1's ticks (vehicle clock minus mission time); the fleet's
vehicles share one simulation clock, so their truth tracks align on it.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from formation.scenario import Scenario
from logs import read_messages
from logs.geodesy import LocalTangentPlane
from logs.schemas import formation_topic, state_topic
from tools.lockstep import FollowerResult, follower_errors

SAMPLE_PERIOD_S = 0.02


def mission_start_us(formation_log: str | Path, root: int) -> int:
    for m in read_messages(formation_log):
        if m.topic == formation_topic(root):
            tick = m.json()
            return int(tick["time_us"] - tick["mission_time_s"] * 1e6)
    raise ValueError(f"{formation_log}: no tick of vehicle {root}: did the mission start?")


def errors_from_logs(scenario: Scenario, fleet_log: str | Path, formation_log: str | Path) -> list[FollowerResult]:
    root = next(v.id for v in scenario.vehicles if v.leader == 0)
    t0_us = mission_start_us(formation_log, root)
    frame = LocalTangentPlane(scenario.origin)
    topics = {state_topic(v.id): v.id for v in scenario.vehicles}
    raw: dict[int, list[tuple[float, float, float, float]]] = {v.id: [] for v in scenario.vehicles}
    for m in read_messages(fleet_log):
        vid = topics.get(m.topic)
        if vid is not None:
            s = m.json()
            n, e, _ = frame.to_ned(s["lat_deg"], s["lon_deg"], s["alt_m"])
            raw[vid].append(((s["time_us"] - t0_us) * 1e-6, n, e, s["euler_rad"][2]))
    t = np.arange(0.0, scenario.duration_s + 1e-9, SAMPLE_PERIOD_S)
    tracks = {}
    for vid, rows in raw.items():
        a = np.asarray(rows)
        if not len(a) or a[0, 0] > 0 or a[-1, 0] < scenario.duration_s:
            raise ValueError(f"{fleet_log}: the truth of vehicle {vid} does not cover the mission")
        yaw = np.unwrap(a[:, 3])
        tracks[vid] = np.column_stack([np.interp(t, a[:, 0], a[:, k]) for k in (1, 2)] + [np.interp(t, a[:, 0], yaw)])
    return follower_errors(scenario, t, tracks)
