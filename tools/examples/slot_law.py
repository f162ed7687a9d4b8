"""A formation law of its own: fly to the slot with a proportional pull, and step away from anyone too close."""

import math
from dataclasses import dataclass

from mavfleet.formation.law import Command, Law


@dataclass(frozen=True)
class SlotSettings:
    """gain_1_s: pull toward the slot (1/s). keep_out_m: neighbours closer push away (m). v_max_m_s: speed bound."""

    gain_1_s: float = 1.0
    keep_out_m: float = 2.0
    v_max_m_s: float = 3.0


class SlotLaw(Law):
    Settings = SlotSettings  # the scenario's [law] table (or a vehicle's law_settings) fills it

    def step(self, t_s, own, neighbours, reference):
        s, me = self.settings, self.agent
        if reference is not None:  # my leader is V0: my slot is V0's position plus slot_m
            (n, e, _), (vn, ve, _) = reference.sample(t_s)
            goal = (n + me.slot_m[0], e + me.slot_m[1])
        else:  # my slot is my leader's position less my offset d = q_leader - q_me
            lead = neighbours[me.leader].state
            goal, vn, ve = (lead.x_m - me.offset_m[0], lead.y_m - me.offset_m[1]), lead.vx_m_s, lead.vy_m_s
        vn, ve = vn + s.gain_1_s * (goal[0] - own.x_m), ve + s.gain_1_s * (goal[1] - own.y_m)
        for other in neighbours.values():  # everyone I hear: step away from those within keep_out_m
            dn, de = own.x_m - other.state.x_m, own.y_m - other.state.y_m
            d = math.hypot(dn, de)
            if 0 < d < s.keep_out_m:
                vn, ve = vn + s.gain_1_s * (s.keep_out_m - d) * dn / d, ve + s.gain_1_s * (s.keep_out_m - d) * de / d
        scale = min(1.0, s.v_max_m_s / max(math.hypot(vn, ve), 1e-9))
        return Command((vn * scale, ve * scale), estimated_error_m=(goal[0] - own.x_m, goal[1] - own.y_m))
