"""Print the vehicle core's closed-loop figures for both airframes (what tests/sitl/test_flight.py asserts).

python -m mavfleet.tools.bench.flight
"""

from __future__ import annotations

from mavfleet.sitl import WindConfig
from mavfleet.sitl import flight_checks as fc

GUSTY_5MS = WindConfig.steady(north_m_s=3.0, east_m_s=4.0, gusts_m_s=5.0)


def main() -> int:
    for af in ("quad_x", "quad_250"):
        print(f"== {af} (default parameters, default sensor noise)")
        t = fc.takeoff(af)
        over = (t.peak / 5 - 1) * 100
        print(f"takeoff to 5 m: peak {t.peak:.3f} m ({over:+.1f} %), within 0.1 m after {t.settle_s:.2f} s")
        h = fc.hover(af)
        print(f"hover 30 s at 5 m: max horizontal {h.horizontal_m:.3f} m, vertical {h.vertical_m:.3f} m")
        s = fc.position_step(af)
        over = (s.peak / 5 - 1) * 100
        print(f"5 m step: peak {s.peak:.3f} m ({over:+.1f} %), within 0.1 m after {s.settle_s:.2f} s, "
              f"max tilt {s.max_tilt_deg:.1f} deg (limit {s.tilt_limit_deg:.0f})")  # fmt: skip
        y = fc.yaw_step(af)
        dz = y.altitude_disturbance_m
        print(f"90 deg yaw step: within 2 deg after {y.settle_s:.2f} s, altitude disturbance {dz:.3f} m")
        m = fc.square_mission(af)
        print(f"10 m square: reached {m.reached}, speeds {[round(x, 3) for x in m.speeds_m_s]} m/s, "
              f"errors {[round(x, 3) for x in m.errors_m]} m")  # fmt: skip
        g = fc.hover(af, wind=GUSTY_5MS)
        print(f"5 m/s wind + gusts, 30 s: max horizontal {g.horizontal_m:.3f} m, vertical {g.vertical_m:.3f} m, "
              f"mean tilt {g.mean_tilt_deg:.1f} deg")  # fmt: skip
        ld = fc.landing(af)
        print(f"landing: detected {ld.detected}, disarmed {ld.disarmed}, rpm after {ld.rotor_rpm_after:.0f}, "
              f"{ld.distance_m:.3f} m from the land point, "
              f"speed {ld.speed_after_m_s:.3f} m/s")  # fmt: skip
        b = fc.position_step(af, seed=6, distance_m=30.0, params={"MPC_TILTMAX_AIR": 15.0})
        print(f"30 m step with MPC_TILTMAX_AIR=15: max tilt {b.max_tilt_deg:.2f} deg")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
