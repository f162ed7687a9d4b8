"""PING and TIMESYNC: answers that tell a client the link's round trip and the vehicle's clock.

The vehicle's clock is simulation time (TIMESYNC tc1 in nanoseconds since boot).
"""

from __future__ import annotations

from mavfleet.autopilot.mavlink.context import Handler, ServiceContext
from mavfleet.autopilot.mavlink.links import Link


class PingService:
    def __init__(self, ctx: ServiceContext) -> None:
        self.ctx = ctx

    def handlers(self) -> dict[str, Handler]:
        return {"PING": self._ping, "TIMESYNC": self._timesync}

    def _ping(self, link: Link, msg) -> None:
        if msg.target_system == 0:  # a request; answers carry the requester as target
            self.ctx.send(
                link, self.ctx.msg.ping_encode(msg.time_usec, msg.seq, msg.get_srcSystem(), msg.get_srcComponent())
            )

    def _timesync(self, link: Link, msg) -> None:
        if msg.tc1 == 0:  # a request: answer with our (simulation) time
            self.ctx.send(link, self.ctx.msg.timesync_encode(self.ctx.time_us * 1000, msg.ts1))
