"""What a live fleet's processes tell its supervisor, one class per kind of message (on a multiprocessing queue)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class WorkerReady:
    """The worker's vehicles are built and their ports open."""

    worker: int
    sysids: tuple[int, ...]


@dataclass(frozen=True)
class WorkerFailed:
    """The worker could not start its vehicles (a port in use, a bad setup): the fleet stops."""

    worker: int
    error: str


@dataclass(frozen=True)
class VehicleFault:
    """A vehicle stopped on an internal error (its physics diverged, a handler raised): the others fly on."""

    worker: int
    sysid: int
    line: str


@dataclass(frozen=True)
class VehicleNote:
    """What a vehicle said that its user should read (a simulator port's controller lost, connected)."""

    worker: int
    sysid: int
    text: str


@dataclass(frozen=True)
class WorkerProgress:
    """A worker's pace over its last report window: simulated and wall seconds, the speed it achieved (times
    real time), its control loop's worst and 99th-percentile lateness and its period (ms), the frames its
    vehicles dropped and the commands they refused, how many are armed and off the ground, and the CPU time
    its process used (s)."""

    worker: int
    sysids: tuple[int, ...]
    sim_s: float
    wall_s: float
    speed: float
    worst_lateness_ms: float
    p99_lateness_ms: float
    control_period_ms: float
    dropped: int
    refused: int
    flying: int
    cpu_s: float = 0.0

    def cpu_ms_per_vehicle(self) -> float:
        """CPU time each of its vehicles cost per simulated second over the window (ms)."""
        return 1e3 * self.cpu_s / (len(self.sysids) * self.sim_s) if self.sim_s > 0 and self.sysids else 0.0

    def line(self, speed: float) -> str:
        """The report line, against the speed asked for."""
        return (f"[worker {self.worker}] sysid {','.join(map(str, self.sysids))}: {self.speed:.2f}x real time "
                f"(target {speed:g}x), control-loop lateness worst {self.worst_lateness_ms:.2f} ms, "
                f"p99 {self.p99_lateness_ms:.2f} ms (period {self.control_period_ms:.2f} ms); "
                f"dropped frames {self.dropped}, refused {self.refused}")  # fmt: skip


@dataclass(frozen=True)
class RecordingFailed:
    """The recording process could not write the log (a full disk): the fleet flies on unrecorded."""

    text: str


WorkerReport = WorkerReady | WorkerFailed | VehicleFault | VehicleNote | WorkerProgress | RecordingFailed
