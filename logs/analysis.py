"""The paper's Table 2 for a formation flight, from ground truth, and the tracks it needs from MCAP logs.

A row is eq. (24) for one vehicle against its leader (V1 against the virtual V0, the
reference), max |e| and RMS along x (north) and y (east), over the whole mission and per
phase. Tracks are true (north m, east m, yaw rad) in the shared frame, sampled on mission
time (s). Nothing here knows a scenario: the caller says who follows whom, with which offset.

From logs of a live flight:

    mavfleet sitl --scenario paper.toml --record fleet.mcap      # truth of every vehicle
    mavfleet formation paper.toml --record formation.mcap        # agent ticks: when the mission started

mission time 0 is found from the root vehicle's ticks (vehicle clock minus mission time); the
fleet's vehicles share one simulation clock, so their truth tracks align on it.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np

from mavfleet.logs.formation_errors import ErrorStats, error_stats, formation_error, formation_error_in_follower_frame
from mavfleet.logs.frame_decoder import parse_buffer
from mavfleet.logs.geodesy import LocalTangentPlane
from mavfleet.logs.mavlink_frames import split_frames
from mavfleet.logs.reader import read_messages
from mavfleet.logs.recorder import POSE_PERIOD_US
from mavfleet.logs.schemas import formation_topic, location_topic, pose_topic, state_topic
from mavfleet.logs.spec_checks import Setting, SettingError

# The one sampling of a flight's figures, lockstep or from a log: the ground truth at multiples of SAMPLE_PERIOD_US of
# vehicle time (the instants the recorder writes its 50 Hz location and pose at), resampled linearly to mission times
# 0, SAMPLE_PERIOD_S, ... (resample_track)
SAMPLE_PERIOD_US = POSE_PERIOD_US
SAMPLE_PERIOD_S = SAMPLE_PERIOD_US * 1e-6


def mission_times(duration_s: float) -> np.ndarray:
    """The mission times (s) a flight's figures are taken at: 0 to duration_s every SAMPLE_PERIOD_S."""
    return np.arange(0.0, duration_s + 1e-9, SAMPLE_PERIOD_S)


def resample_track(t_s: np.ndarray, t_north_east_s: np.ndarray, north: np.ndarray, east: np.ndarray,
                   t_yaw_s: np.ndarray, yaw: np.ndarray) -> np.ndarray:  # fmt: skip
    """(north m, east m, yaw rad) at the mission times t_s, linear between samples (mission times of the samples
    given); NaN past the last sample (a cut log)."""
    nan = math.nan
    return np.column_stack([np.interp(t_s, t_north_east_s, north, right=nan),
                            np.interp(t_s, t_north_east_s, east, right=nan),
                            np.interp(t_s, t_yaw_s, np.unwrap(yaw), right=nan)])  # fmt: skip


class Phase(Protocol):
    """A named interval of mission time (s)."""

    name: str
    start_s: float
    end_s: float


@dataclass(frozen=True)
class Pair:
    """One row of Table 2: a vehicle, its leader (0: the reference V0) and the desired offset d, m.

    d = q_leader - q_vehicle in the shared frame (north, east), or in the vehicle's own frame
    (forward, right) when the table is computed in the follower's frame (eq. 7).
    """

    vehicle: int
    leader: int
    offset_m: tuple[float, float]


@dataclass(frozen=True)
class Table2Settings:
    """The controller settings a row is printed with, and the frame the error is measured in."""

    rho_x: float
    rho_y: float
    mu: float
    horizon: int
    follower_frame: bool = False  # eq. 7 (unicycle) instead of eq. 24


@dataclass
class FollowerResult:
    """Eq. (24) from ground truth for one vehicle against its leader (V0 = the reference for V1)."""

    vehicle: int
    leader: int
    whole: ErrorStats
    phases: list[ErrorStats]
    t_s: np.ndarray | None = None  # mission time of each sample
    error_ne_m: np.ndarray | None = None  # eq. (24) at each sample


def follower_errors(
    pairs: Iterable[Pair],
    phases: Sequence[Phase],
    t_s: np.ndarray,
    tracks: dict[int, np.ndarray],
    reference_ne_m: np.ndarray,
    duration_s: float,
    follower_frame: bool = False,
) -> list[FollowerResult]:
    """Table 2 rows for every pair, over the mission [0, duration_s] and per phase.

    tracks: per vehicle, true (north m, east m, yaw rad) at each t_s; reference_ne_m: V0's
    (north, east) at each t_s, for the vehicles whose leader is 0.
    """
    out = []
    for pair in pairs:
        leader = reference_ne_m if pair.leader == 0 else tracks[pair.leader]
        if follower_frame:
            e = formation_error_in_follower_frame(leader, tracks[pair.vehicle], pair.offset_m)
        else:
            e = formation_error(leader, tracks[pair.vehicle], pair.offset_m)
        whole = error_stats("whole flight", t_s, e, 0.0, duration_s)
        per_phase = [error_stats(p.name, t_s, e, p.start_s, p.end_s) for p in phases]
        out.append(FollowerResult(pair.vehicle, pair.leader, whole, per_phase, t_s, e))
    return out


@dataclass(frozen=True)
class Separation:
    """The closest two vehicles came over the mission (true horizontal positions): `distance_m` between
    `pair` at mission time `t_s`, and how many pairs came closer than `min_separation_m` at any time."""

    distance_m: float
    t_s: float
    pair: tuple[int, int]
    min_separation_m: float
    pairs_below: int

    def line(self) -> str:
        a, b = self.pair
        return (f"closest approach {self.distance_m:.3f} m, V{a} and V{b} at {self.t_s:.1f} s; "
                f"{self.pairs_below} pairs closer than {self.min_separation_m:g} m")  # fmt: skip


def closest_approach(
    t_s: np.ndarray, tracks: dict[int, np.ndarray], duration_s: float, min_separation_m: float
) -> Separation:
    """The minimum pairwise horizontal distance over mission time [0, duration_s], when and between whom."""
    keep = (t_s >= 0) & (t_s <= duration_s)
    ids = sorted(tracks)
    best, when, pair, below = math.inf, math.nan, (0, 0), 0
    for i, a in enumerate(ids):
        pa = tracks[a][keep, :2]
        for b in ids[i + 1 :]:
            d = np.hypot(*(pa - tracks[b][keep, :2]).T)
            if not len(d) or not np.any(np.isfinite(d)):
                continue
            k = int(np.nanargmin(d))
            below += bool(d[k] < min_separation_m)
            if d[k] < best:
                best, when, pair = float(d[k]), float(t_s[keep][k]), (a, b)
    return Separation(best, when, pair, min_separation_m, below)


def format_rows(followers: list[FollowerResult], settings: Table2Settings, phases: bool = True) -> str:
    """The paper's Table 2 row for each vehicle (rho, mu, h, max |error| and RMS along x and y), then per phase."""
    m = settings
    what = "eq. 7 - d, x ahead and y right of the follower" if m.follower_frame else "eq. 24"
    lines = [
        f"{'vehicle':>7} {'leader':>6} {'rho_x':>5} {'rho_y':>5} {'mu':>5} {'h':>3} "
        f"{'max|err x|':>10} {'RMS x':>7} {'max|err y|':>10} {'RMS y':>7}   (m, ground truth, {what})"
    ]
    for f in followers:
        w = f.whole
        leader = "V0" if f.leader == 0 else f"V{f.leader}"
        lines.append(
            f"{'V' + str(f.vehicle):>7} {leader:>6} {m.rho_x:5.2f} {m.rho_y:5.2f} {m.mu:5.2f} {m.horizon:3d} "
            f"{w.max_x_m:10.3f} {w.rms_x_m:7.3f} {w.max_y_m:10.3f} {w.rms_y_m:7.3f}"
        )
    if phases:
        for f in followers:
            lines.append(f"\nV{f.vehicle} per phase    {'max|err x|':>10} {'RMS x':>7} {'max|err y|':>10} {'RMS y':>7}")
            for p in f.phases:
                lines.append(
                    f"  {p.name:<15} {p.max_x_m:10.3f} {p.rms_x_m:7.3f} {p.max_y_m:10.3f} {p.rms_y_m:7.3f}"
                    f"   {p.start_s:5.0f}-{p.end_s:<5.0f}s"
                )
    return "\n".join(lines)


# -- from logs -----------------------------------------------------------------------------------------
def mission_start_us(formation_log: str | Path, root: int) -> int:
    """Vehicle time (us) of mission time 0, from the root agent's first recorded tick."""
    topic = formation_topic(root)
    for m in read_messages(formation_log, topics=lambda t: t == topic):
        if m.topic == topic:
            tick = m.decode()
            return int(tick["time_us"] - tick["mission_time_s"] * 1e6)
    raise ValueError(f"{formation_log}: no tick of vehicle {root}: did the mission start?")


SET_POSITION_TARGET_LOCAL_NED = 84
IGNORE_X_Y = 0b11  # POSITION_TARGET_TYPEMASK X_IGNORE | Y_IGNORE


def mission_start_from_setpoints(fleet_log: str | Path, root: int) -> int:
    """Vehicle time (us) of mission time 0, from the fleet's log alone: the formation daemon holds its
    root vehicle with position setpoints until the mission starts, then flies it with velocity
    setpoints (x, y ignored) stamped with the vehicle time it started at (formation/daemon.py,
    `_tick_reference`). The first of those, received by the root, gives the start to the millisecond.
    """
    from pymavlink.dialects.v20 import common as mavlink

    parser = mavlink.MAVLink(None)
    parser.robust_parsing = True
    prefix = f"/vehicle{root}/mavlink/"
    for m in read_messages(fleet_log, topics=lambda t: t.startswith(prefix) and t.endswith("/in")):
        for frame in split_frames(m.data):
            if frame.msgid != SET_POSITION_TARGET_LOCAL_NED:
                continue
            for msg in parse_buffer(frame.data, parser):
                if msg.get_type() == "SET_POSITION_TARGET_LOCAL_NED" and msg.type_mask & IGNORE_X_Y == IGNORE_X_Y:
                    return int(msg.time_boot_ms) * 1000
    raise SettingError(
        f"{fleet_log}: vehicle {root} received no velocity setpoint from a formation daemon, so the log does "
        "not say when the mission started: give the daemon's log too (",
        Setting("formation_log"),
        ")",
    )


def logged_vehicles(log: str | Path, topic: Callable[[int], str]) -> list[int]:
    """The vehicles a log has a channel `topic(vehicle)` of (state_topic: a fleet's sysids; formation_topic: a
    daemon's agents), read from its channels alone."""
    prefix, suffix = topic(0).split("0", 1)
    seen: set[str] = set()

    def offered(t: str) -> bool:
        seen.add(t)
        return False

    for _ in read_messages(log, topics=offered):
        pass
    found = (t[len(prefix) : len(t) - len(suffix)] for t in seen if t.startswith(prefix) and t.endswith(suffix))
    return sorted(int(v) for v in found if v.isdigit())


def missing_vehicle(fleet_log: str | Path, sysid: int, which: str) -> ValueError:
    """The error for a vehicle a fleet's log does not hold (`which` says what it is to the caller), naming the
    vehicles the log does hold."""
    held = ", ".join(map(str, logged_vehicles(fleet_log, state_topic))) or "none"
    return ValueError(f"{fleet_log}: no vehicle with sysid {sysid} ({which}) in this log: its vehicles are sysids "
                      f"{held} (a fleet of another scenario?)")  # fmt: skip


def has_ticks(formation_log: str | Path, root: int) -> bool:
    topic = formation_topic(root)
    return any(True for _ in read_messages(formation_log, topics=lambda t: t == topic))


def truth_tracks(
    fleet_log: str | Path,
    frame: LocalTangentPlane,
    vehicles: Iterable[int],
    t0_us: int,
    t_s: np.ndarray,
    report: list | None = None,
    sysids: dict[int, int] | None = None,
) -> dict[int, np.ndarray]:
    """Each vehicle's recorded ground truth as (north m, east m, yaw rad) in `frame`, at mission times t_s; the
    log names vehicle v by its sysid, sysids[v] (v itself when not given: a lockstep run's).

    Where the log ends before t_s does (a cut file), the samples beyond its end are NaN.
    Read from the 50 Hz truth channels (foxglove.LocationFix for the position, foxglove.PoseInFrame for
    the yaw), the rate lockstep runs sample the truth at; logs without them fall back to the full state.
    """
    vehicles = list(vehicles)
    sysid = sysids or {v: v for v in vehicles}
    location = {location_topic(sysid[v]): v for v in vehicles}
    pose = {pose_topic(sysid[v]): v for v in vehicles}
    state = {state_topic(sysid[v]): v for v in vehicles}
    fixes: dict[int, list[tuple[int, float, float]]] = {v: [] for v in vehicles}
    yaws: dict[int, list[tuple[int, float]]] = {v: [] for v in vehicles}
    states: dict[int, list[tuple[int, float, float, float]]] = {v: [] for v in vehicles}
    wanted = location.keys() | pose.keys() | state.keys()
    for m in read_messages(fleet_log, report, topics=lambda t: t in wanted):
        if m.topic in location:
            s = m.decode()
            fixes[location[m.topic]].append((m.log_time_ns, s["latitude"], s["longitude"]))
        elif m.topic in pose:
            q = m.decode()["pose"]["orientation"]
            yaw = math.atan2(2 * (q["w"] * q["z"] + q["x"] * q["y"]), 1 - 2 * (q["y"] ** 2 + q["z"] ** 2))
            yaws[pose[m.topic]].append((m.log_time_ns, yaw))
        elif not fixes[state[m.topic]]:  # only while no 50 Hz channel has been seen
            s = m.decode()
            states[state[m.topic]].append((m.log_time_ns, s["lat_deg"], s["lon_deg"], s["euler_rad"][2]))
    tracks = {}
    for vid in vehicles:
        if fixes[vid] and yaws[vid]:
            f, y = np.asarray(fixes[vid]), np.asarray(yaws[vid])
            tf, lat, lon, ty, yaw = f[:, 0], f[:, 1], f[:, 2], y[:, 0], y[:, 1]
        else:
            a = np.asarray(states[vid]).reshape(-1, 4)
            tf, lat, lon, yaw = a[:, 0], a[:, 1], a[:, 2], a[:, 3]
            ty = tf
        tf, ty = (tf - t0_us * 1000) * 1e-9, (ty - t0_us * 1000) * 1e-9
        if not len(tf):
            raise missing_vehicle(fleet_log, sysid[vid], f"the scenario's vehicle {vid}")
        if tf[0] > t_s[0] or tf[-1] < t_s[0]:
            raise ValueError(f"{fleet_log}: the truth of vehicle {vid} does not cover the start of the mission")
        north, east, _ = frame.to_ned(lat, lon, 0.0)
        tracks[vid] = resample_track(t_s, tf, north, east, ty, yaw)
    return tracks
