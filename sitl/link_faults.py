"""Links that lose and delay frames on purpose, seeded: how a formation law copes with a real radio.

    faults = LinkFaults(loss=0.2, latency_ms=50, jitter_ms=20)
    link = ImpairedLink(UdpLink(...), faults, seed=7, clock_us=lambda: sim.time_us)

Both directions: each frame (datagram, or TCP chunk) is dropped with probability `loss`, else
delivered `latency_ms` plus a uniform 0..`jitter_ms` later, on the vehicle's simulation clock (so a
lockstep run is impaired exactly as a live one, and the same seed loses the same frames). Jitter
may reorder frames, as it does on a real network.
"""

from __future__ import annotations

import heapq
import math
import random
from collections.abc import Callable
from dataclasses import dataclass

from mavfleet.autopilot.mavlink import Link


@dataclass(frozen=True)
class LinkFaults:
    loss: float = 0.0  # probability a frame is lost, each direction
    latency_ms: float = 0.0
    jitter_ms: float = 0.0  # extra delay, uniform in [0, jitter_ms]

    def __post_init__(self) -> None:
        for name, high in (("loss", 0.99), ("latency_ms", 10_000.0), ("jitter_ms", 10_000.0)):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) and 0 <= v <= high):
                raise ValueError(f"link_{name} = {v!r}: must be a number in [0, {high:g}]")

    @property
    def active(self) -> bool:
        return self.loss > 0 or self.latency_ms > 0 or self.jitter_ms > 0


class ImpairedLink(Link):
    """A link whose frames are lost and delayed per LinkFaults, both ways."""

    def __init__(self, link: Link, faults: LinkFaults, seed: int, clock_us: Callable[[], int]) -> None:
        self.link, self.faults, self.clock_us = link, faults, clock_us
        self.name = link.name
        self.streams = link.streams
        self.datagrams = getattr(link, "datagrams", True)
        self._rng = random.Random(seed)
        self._inbound: list[tuple[int, int, bytes]] = []
        self._outbound: list[tuple[int, int, bytes]] = []
        self._n = 0
        self.lost = 0

    def _schedule(self, queue: list, data: bytes) -> None:
        if self._rng.random() < self.faults.loss:
            self.lost += 1
            return
        delay_us = round((self.faults.latency_ms + self._rng.uniform(0.0, self.faults.jitter_ms)) * 1000)
        self._n += 1
        heapq.heappush(queue, (self.clock_us() + delay_us, self._n, data))

    def _due(self, queue: list) -> list[bytes]:
        now = self.clock_us()
        out = []
        while queue and queue[0][0] <= now:
            out.append(heapq.heappop(queue)[2])
        return out

    def receive(self) -> list[bytes]:
        for data in self.link.receive():
            self._schedule(self._inbound, data)
        for data in self._due(self._outbound):  # what waited to be sent goes on the vehicle's tick
            self.link.send(data)
        return self._due(self._inbound)

    def send(self, data: bytes) -> None:
        self._schedule(self._outbound, data)
        if not self.faults.latency_ms and not self.faults.jitter_ms:
            for due in self._due(self._outbound):
                self.link.send(due)

    def close(self) -> None:
        self.link.close()

    def fileno(self) -> int:
        return self.link.fileno()
