"""Formation error statistics: the paper's Table 2 row for a follower, over the flight and per phase.

The error is eq. (24): e = p_leader - p_follower - d, horizontal (north, east m), computed from
ground-truth tracks sampled on one clock (mission time, s).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ErrorStats:
    """max |e| and RMS of e along north (x) and east (y), m, over samples between start_s and end_s."""

    name: str
    start_s: float
    end_s: float
    max_x_m: float
    rms_x_m: float
    max_y_m: float
    rms_y_m: float
    samples: int


def error_stats(name: str, t_s: np.ndarray, error_ne_m: np.ndarray, start_s: float, end_s: float) -> ErrorStats:
    keep = (t_s >= start_s) & (t_s <= end_s)
    e = np.asarray(error_ne_m)[keep]
    if not len(e):
        nan = float("nan")
        return ErrorStats(name, start_s, end_s, nan, nan, nan, nan, 0)
    return ErrorStats(
        name,
        start_s,
        end_s,
        float(np.abs(e[:, 0]).max()),
        float(np.sqrt(np.mean(e[:, 0] ** 2))),
        float(np.abs(e[:, 1]).max()),
        float(np.sqrt(np.mean(e[:, 1] ** 2))),
        int(len(e)),
    )


def formation_error(leader_ne_m: np.ndarray, follower_ne_m: np.ndarray, offset_ne_m) -> np.ndarray:
    """Eq. (24) at every sample: leader - follower - d (N x 2, m)."""
    return np.asarray(leader_ne_m)[:, :2] - np.asarray(follower_ne_m)[:, :2] - np.asarray(offset_ne_m)[None, :]


def formation_error_in_follower_frame(leader_ne_m: np.ndarray, follower: np.ndarray, offset_m) -> np.ndarray:
    """Eq. (7) less d: the leader seen from the follower, T(theta_i)(q_j - q_i), minus the desired offset.

    follower holds (north, east, yaw rad) per sample; the offset is in the follower's frame (forward, right).
    """
    f = np.asarray(follower)
    d = np.asarray(leader_ne_m)[:, :2] - f[:, :2]
    c, s = np.cos(f[:, 2]), np.sin(f[:, 2])
    body = np.column_stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]])
    return body - np.asarray(offset_m)[None, :]
