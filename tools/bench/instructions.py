"""Machine instructions per vehicle-tick, counted by valgrind's callgrind: a figure the host's load does not move.

    python -m mavfleet.tools.bench.tick --instructions      # after the timed figures
    counted = count_instructions(vehicles=2, ticks=250)     # None without valgrind

A child process builds `vehicles` fleet vehicles as the tick bench does (tools.bench.hover: MAVLink endpoints on
UDP, flying at 5 m), then runs `ticks` control ticks of the worker's loop (one poll, then tick_all) inside
sys.call_tracing, the only place callgrind collects (--toggle-collect=sys_call_tracing: nothing else calls it; the
functools.reduce used before also toggled collection wherever else it ran, as typing's evaluation of `X | Y`
annotations does). From callgrind's totals: the instructions per vehicle-tick in all, and those inside JSBSim's
FGFDMExec::Run (the physics steps themselves, what bare JSBSim would execute for the same states). On this
project's noisy 2-core host the timed tick moves by 10-20 % within an hour; these counts repeat to the instruction
run after run (hashes and noise are seeded), so a change's effect can be read from one run before and one after.
Started another way (from the tick bench rather than alone, or after another edit), the same flight has counted up
to 0.3 % more or less, nearly all of it in the strncmp of JSBSim's property lookups by name, whose count follows
where the heap put the strings: compare counts taken the same way. An instruction is not a microsecond: the
interpreter's code runs at fewer instructions a cycle than JSBSim's, so time a change as well.
Needs `valgrind` (and a libpython with its symbols, so that callgrind finds the marker); about 2 minutes.
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
from collections.abc import Callable
from dataclasses import dataclass

from mavfleet.tools.bench.hover import hovering_fleet, run

JSBSIM_RUN = "JSBSim::FGFDMExec::Run()"
MARKER = "sys_call_tracing"  # the C function of sys.call_tracing, inside which the child runs the ticks
FIRST_INSTANCE = 200  # ports of its own, clear of the tick bench's and of the tests'


@dataclass(frozen=True)
class InstructionCount:
    vehicle_ticks: int
    per_vehicle_tick: float  # all instructions collected, per vehicle-tick
    jsbsim_per_vehicle_tick: float  # inside FGFDMExec::Run

    @property
    def over_jsbsim(self) -> float:
        """All over JSBSim's own: the vehicle-tick's cost as a multiple of its bare physics."""
        return self.per_vehicle_tick / self.jsbsim_per_vehicle_tick


def count_instructions(vehicles: int = 2, ticks: int = 250) -> InstructionCount | None:
    """The counts of `ticks` control ticks of `vehicles` flying vehicles; None if valgrind is not installed.
    Raises RuntimeError if the child fails or callgrind collected nothing (no marker symbol)."""
    if shutil.which("valgrind") is None or shutil.which("callgrind_annotate") is None:
        return None
    with tempfile.TemporaryDirectory() as tmp:
        out = os.path.join(tmp, "callgrind.out")
        child = [sys.executable, "-m", "mavfleet.tools.bench.instructions", "--child", str(vehicles), str(ticks)]
        cmd = ["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}", f"--toggle-collect={MARKER}"]
        done = subprocess.run(cmd + child, capture_output=True, text=True, env={**os.environ, "PYTHONHASHSEED": "0"})
        if done.returncode != 0:
            raise RuntimeError(f"the callgrind child failed ({done.returncode}): {done.stderr[-2000:]}")
        annotated = subprocess.run(["callgrind_annotate", "--inclusive=yes", out], capture_output=True, text=True)
    total, jsbsim = _totals(annotated.stdout)
    if total == 0:
        raise RuntimeError(f"callgrind collected nothing: this libpython has no symbol {MARKER} to toggle on")
    n = vehicles * ticks
    return InstructionCount(n, total / n, jsbsim / n)


def _totals(annotated: str) -> tuple[int, int]:
    """The program total and FGFDMExec::Run's inclusive count from callgrind_annotate --inclusive=yes output."""
    total = jsbsim = 0
    for line in annotated.splitlines():
        m = re.match(r"\s*([\d,]+)\s", line)
        if m is None:
            continue
        if "PROGRAM TOTALS" in line:
            total = int(m.group(1).replace(",", ""))
        elif JSBSIM_RUN in line and not jsbsim:
            jsbsim = int(m.group(1).replace(",", ""))
    return total, jsbsim


def _child(vehicles: int, ticks: int) -> None:
    fleet, poller, close = hovering_fleet(vehicles, FIRST_INSTANCE)
    try:
        seconds = ticks / fleet[0].control_rate_hz
        sys.call_tracing(run, (fleet, poller, seconds))  # callgrind collects inside this only (no tracer is set)
    finally:
        close()


def child_main(argv: list[str] | None, doc: str, child: Callable[[int, int], None], tick_flag: str) -> int:
    """A counter's command line: `--child VEHICLES TICKS` runs child(vehicles, ticks) (the process valgrind
    runs); without it, it says which flag of the tick bench runs the counter."""
    ap = argparse.ArgumentParser(description=doc, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--child", nargs=2, type=int, metavar=("VEHICLES", "TICKS"), help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        child(*args.child)
        return 0
    ap.error(f"run it through the tick bench: python -m mavfleet.tools.bench.tick {tick_flag}")
    return 2


def main(argv: list[str] | None = None) -> int:
    return child_main(argv, __doc__, _child, "--instructions")


if __name__ == "__main__":
    raise SystemExit(main())
