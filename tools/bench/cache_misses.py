"""Memory traffic per vehicle-tick at a worker's size, from valgrind's cache simulation: a figure the host's load
does not move, where the timed tick and the instruction count (tools.bench.instructions) miss it.

    python -m mavfleet.tools.bench.tick --cache-misses      # after the timed figures
    misses = count_cache_misses(vehicles=64, ticks=50)      # None without valgrind

A 64-vehicle worker's tick cost about 11 us a vehicle more than a small worker's for nearly the same instructions
(330.5k against 325.1k): its vehicles' state does not fit in a core's L2 and comes from memory further out every
tick. A change to how that state is laid out shows here first. A child process builds `vehicles` fleet vehicles as
the tick bench does (tools.bench.hover) under callgrind with its instrumentation off, so the warm-up runs at
valgrind's uninstrumented speed; it then switches the instrumentation on (callgrind_control -i on) and runs `ticks`
control ticks inside sys.call_tracing, the only place callgrind collects (tools.bench.instructions.MARKER). The
simulated caches are this host's: its first-level data and instruction caches and, as the last level, one core's
L2, read from /sys (a 2 MB L2, 48 KB L1d and 64 KB L1i where they cannot be read). The figures are the data reads
and writes that miss that last level per vehicle-tick, in all and inside JSBSim's steps (FGFDMExec::Run).
About 5 minutes at 64 vehicles.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from mavfleet.tools.bench.hover import hovering_fleet, run
from mavfleet.tools.bench.instructions import JSBSIM_RUN, MARKER, child_main

FIRST_INSTANCE = 150  # ports of its own, clear of the tick bench's, the instruction counter's and the tests'
# size (bytes), ways, line (bytes), where /sys does not say: the development machine's
DEFAULT_D1, DEFAULT_I1, DEFAULT_LL = (48 * 1024, 12, 64), (64 * 1024, 8, 64), (2048 * 1024, 16, 64)


@dataclass(frozen=True)
class CacheMisses:
    vehicles: int
    vehicle_ticks: int
    reads: float  # data reads that missed the last level, per vehicle-tick
    writes: float  # data writes that missed it
    jsbsim_reads: float  # of which inside JSBSim's steps
    jsbsim_writes: float

    @property
    def jsbsim_share(self) -> float:
        return (self.jsbsim_reads + self.jsbsim_writes) / (self.reads + self.writes)


def count_cache_misses(vehicles: int = 64, ticks: int = 50) -> CacheMisses | None:
    """The last-level misses of `ticks` control ticks of `vehicles` flying vehicles; None without valgrind.
    Raises RuntimeError if the child fails or callgrind collected nothing."""
    if not all(shutil.which(t) for t in ("valgrind", "callgrind_annotate", "callgrind_control")):
        return None
    with tempfile.TemporaryDirectory() as tmp:
        out = os.path.join(tmp, "callgrind.out")
        child = [sys.executable, "-m", "mavfleet.tools.bench.cache_misses", "--child", str(vehicles), str(ticks)]
        cmd = ["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}", f"--toggle-collect={MARKER}",
               "--instr-atstart=no", "--cache-sim=yes", *cache_options()]  # fmt: skip
        done = subprocess.run(cmd + child, capture_output=True, text=True, env={**os.environ, "PYTHONHASHSEED": "0"})
        if done.returncode != 0:
            raise RuntimeError(f"the callgrind child failed ({done.returncode}): {done.stderr[-2000:]}")
        annotated = subprocess.run(["callgrind_annotate", "--inclusive=yes", out], capture_output=True, text=True)
    total, jsbsim = _misses(annotated.stdout)
    if total == (0, 0):
        raise RuntimeError(f"callgrind collected nothing: this libpython has no symbol {MARKER} to toggle on")
    n = vehicles * ticks
    return CacheMisses(vehicles, n, total[0] / n, total[1] / n, jsbsim[0] / n, jsbsim[1] / n)


def cache_options(sysfs: Path = Path("/sys/devices/system/cpu/cpu0/cache")) -> list[str]:
    """valgrind's --D1, --I1 and --LL for this host's L1 data and instruction caches and one core's L2."""
    found: dict[tuple[int, str], tuple[int, int, int]] = {}
    for index in sorted(sysfs.glob("index*")):
        try:
            level = int((index / "level").read_text())
            kind = (index / "type").read_text().strip()
            size = int((index / "size").read_text().strip().removesuffix("K")) * 1024
            ways = int((index / "ways_of_associativity").read_text())
            line = int((index / "coherency_line_size").read_text())
        except (OSError, ValueError):
            continue
        found[(level, kind)] = (size, ways, line)
    d1 = found.get((1, "Data"), DEFAULT_D1)
    i1 = found.get((1, "Instruction"), DEFAULT_I1)
    ll = found.get((2, "Unified"), DEFAULT_LL)
    return [f"--{name}={','.join(map(str, c))}" for name, c in (("D1", d1), ("I1", i1), ("LL", ll))]


def _misses(annotated: str) -> tuple[tuple[int, int], tuple[int, int]]:
    """(DLmr, DLmw) of the program and of FGFDMExec::Run, from callgrind_annotate --inclusive=yes output."""
    events: list[str] = []
    total = jsbsim = (0, 0)
    for line in annotated.splitlines():
        if line.startswith("Events shown:"):
            events = line.split(":", 1)[1].split()
            continue
        numbers = re.findall(r"([\d,]+) \([\s\d.]+%\)", line)
        if not events or len(numbers) != len(events):
            continue
        values = dict(zip(events, (int(x.replace(",", "")) for x in numbers), strict=True))
        pair = (values.get("DLmr", 0), values.get("DLmw", 0))
        if "PROGRAM TOTALS" in line:
            total = pair
        elif JSBSIM_RUN in line and jsbsim == (0, 0):
            jsbsim = pair
    return total, jsbsim


def _child(vehicles: int, ticks: int) -> None:
    fleet, poller, close = hovering_fleet(vehicles, FIRST_INSTANCE)
    try:
        # callgrind takes the command between this process's system calls: poll until it has answered
        switch = subprocess.Popen(["callgrind_control", "-i", "on", str(os.getpid())], stdout=subprocess.DEVNULL)
        while switch.poll() is None:
            time.sleep(0.05)
        run(fleet, poller, 10 / fleet[0].control_rate_hz)  # translated and instrumented, not collected
        sys.call_tracing(run, (fleet, poller, ticks / fleet[0].control_rate_hz))
    finally:
        close()


def main(argv: list[str] | None = None) -> int:
    return child_main(argv, __doc__, _child, "--cache-misses")


if __name__ == "__main__":
    raise SystemExit(main())
