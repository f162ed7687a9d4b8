"""Benchmark: this tree's fleet vehicle-tick against another revision's, side by side on two cores.

    python -m mavfleet.tools.bench.ab [--base HEAD] [--vehicles 64] [--blocks 40] [--rounds 4] [--max-ratio 1.02]

A change that moves a vehicle-tick by 1-3 % cannot be seen by timing one tree after the other here: a
shared host's speed moves by 10-20 % within an hour, and by a few percent from one minute to the next.
This runs both at once instead. A child process of each tree (the mavfleet this Python imports, and
the base revision exported from git to a folder of its own) builds --vehicles hovering vehicles as a
fleet worker does (tools.bench.hover), each pinned to a core of its own; when both are ready they step
their fleets together in --blocks blocks of --block-seconds simulated, so that block i of one runs
beside block i of the other, under the same load from the rest of the host. The ratio of each pair of
blocks, current over base, has its median taken; the next round swaps the trees' cores (a core can be a little
faster than the other, for a while) and their vehicles' instances (whose sysids, ports and seeds make their
flights a little different), and the figure is the geometric mean of the --rounds rounds' medians.
The same tree against itself, 64 vehicles each, on the 2-core development machine: rounds of 1.001 and 0.995
in a quiet hour, of 0.951 and 1.004 in a noisy one (a vCPU slowed for a while, which the pairing does not
cancel: more rounds do); four rounds in that hour, 0.986, 0.983, 0.982 and 1.027: 0.994, in 3 minutes. The
CPU's shared cache and memory are loaded by both, as in a fleet of two workers.

Target: current / base <= --max-ratio (a regression check; 1.02 by default); exit 1 if missed.
"""

from __future__ import annotations

import argparse
import io
import json
import math
import os
import statistics
import subprocess
import sys
import tarfile
import tempfile
from dataclasses import dataclass
from pathlib import Path

# The two fleets' first instance: ports and sysids of their own (sysids <= 254). Instance i's API link sends to
# 14540+i, where instance i-40's API link is bound (14580+i-40) unless both are in one fleet
# (sitl.fleet.FleetConfig.api_ports): the second fleet starts more than 40 past the first's last instance.
FIRST_INSTANCES = (86, 190)
MAX_VEHICLES = min(FIRST_INSTANCES[1] - FIRST_INSTANCES[0] - 40, 254 - FIRST_INSTANCES[1])


class AbError(RuntimeError):
    """The comparison cannot run: the message says why."""


@dataclass(frozen=True)
class Round:
    """One round: each tree's microseconds per vehicle-tick in each block, and the cores they ran on."""

    base_us: list[float]
    current_us: list[float]
    base_cpu: int
    current_cpu: int

    @property
    def paired_ratio(self) -> float:
        """The median over the blocks of current / base, block i against block i."""
        return statistics.median(c / b for b, c in zip(self.base_us, self.current_us, strict=True))


def combined_ratio(rounds: list[Round]) -> float:
    """The geometric mean of the rounds' paired ratios: the core each tree ran on cancels out."""
    return math.exp(statistics.fmean(math.log(r.paired_ratio) for r in rounds))


def export_revision(repo: Path, revision: str, into: Path) -> tuple[Path, str]:
    """The tree of `revision` of the git repository at `repo`, written under `into` so that `import
    mavfleet` finds it first on sys.path: (the folder for PYTHONPATH, the revision's short commit)."""
    try:
        commit = _git(repo, "rev-parse", "--short", "--verify", f"{revision}^{{commit}}").strip()
    except AbError as exc:
        raise AbError(f"--base {revision!r}: not a revision of the repository at {repo} ({exc})") from None
    tree = into / "mavfleet"  # the repository's folders are the package's (DESIGN.md's layout)
    tree.mkdir(parents=True)
    archive = subprocess.run(["git", "-C", str(repo), "archive", "--format=tar", commit], capture_output=True)
    if archive.returncode != 0:
        raise AbError(f"git archive {commit} failed: {archive.stderr.decode(errors='replace').strip()}")
    safe = {"filter": "data"} if hasattr(tarfile, "data_filter") else {}  # Python 3.11.4 and later
    with tarfile.open(fileobj=io.BytesIO(archive.stdout)) as tar:
        tar.extractall(tree, **safe)
    if not (tree / "tools" / "bench" / "hover.py").is_file():
        raise AbError(f"--base {revision!r} ({commit}) has no tools/bench/hover.py: it is older than this benchmark")
    return into, commit


def run_round(base_path: Path, vehicles: int, blocks: int, block_s: float, cpus: tuple[int, int], swap: bool) -> Round:
    """Both trees' children started together, base on cpus[0] and current on cpus[1]: one Round. With swap, each
    flies the other's instances (sysids, ports and seeds), so that a second round cancels them with the cores."""
    first = FIRST_INSTANCES[::-1] if swap else FIRST_INSTANCES
    pythonpath = os.pathsep.join(filter(None, [str(base_path), os.environ.get("PYTHONPATH")]))
    children = [
        _start_child(dict(os.environ, PYTHONPATH=pythonpath), first[0], cpus[0], vehicles, blocks, block_s),
        _start_child(dict(os.environ), first[1], cpus[1], vehicles, blocks, block_s),
    ]
    try:
        for child in children:
            _expect(child, "ready")
        for child in children:  # as close together as two writes go
            child.stdin.write("go\n")
            child.stdin.flush()
        base_us, current_us = (json.loads(_expect(child, "blocks")) for child in children)
    finally:
        for child in children:
            child.kill()
            child.wait()
    return Round(base_us, current_us, cpus[0], cpus[1])


def _start_child(env: dict, first: int, cpu: int, vehicles: int, blocks: int, block_s: float) -> subprocess.Popen:
    args = [sys.executable, "-c", _CHILD, str(vehicles), str(first), str(cpu), str(blocks), str(block_s)]
    return subprocess.Popen(args, env=env, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)


def _expect(child: subprocess.Popen, tag: str) -> str:
    """The rest of the child's next line, which must start with tag; its failure as an AbError."""
    line = child.stdout.readline()
    if not line.startswith(tag):
        child.kill()
        raise AbError(f"a benchmark child ended without {tag!r} (exit {child.wait()}); its error is above")
    return line[len(tag) :].strip()


# A child: pinned to its core, it builds its fleet with its own tree's tools.bench.hover, says "ready", waits
# for "go", steps the blocks and prints their microseconds per vehicle-tick. Only what hover.py has offered
# since it was written, so that older revisions run it too.
_CHILD = """
import json, os, sys
vehicles, first, cpu, blocks = (int(a) for a in sys.argv[1:5])
block_s = float(sys.argv[5])
os.sched_setaffinity(0, {cpu})
from mavfleet.tools.bench.hover import hovering_fleet, run
fleet, poller, close = hovering_fleet(vehicles, first)
run(fleet, poller, block_s)
print("ready", flush=True)
sys.stdin.readline()
times = [run(fleet, poller, block_s) for _ in range(blocks)]
print("blocks", json.dumps(times), flush=True)
close()
"""


def _git(repo: Path, *args: str) -> str:
    done = subprocess.run(["git", "-C", str(repo), *args], capture_output=True, text=True)
    if done.returncode != 0:
        raise AbError(done.stderr.strip() or f"git {' '.join(args)} failed")
    return done.stdout


def _package_folder() -> Path:
    """The folder of the mavfleet this process imports: a checkout (an editable install) or site-packages'."""
    return Path(__file__).resolve().parents[2]


def _default_repo() -> Path:
    """The checkout this package runs from, else the current folder."""
    here = _package_folder()
    return here if (here / ".git").exists() else Path.cwd()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--base", default="HEAD", help="the git revision to compare against (default HEAD)")
    ap.add_argument("--repo", type=Path, default=None, help="its repository (default: this checkout, else .)")
    ap.add_argument("--vehicles", type=int, default=64, help=f"vehicles in each tree's worker (1-{MAX_VEHICLES})")
    ap.add_argument("--blocks", type=int, default=40, help="paired blocks per round")
    ap.add_argument("--rounds", type=int, default=4, help="rounds, an even number: each swaps cores and instances")
    ap.add_argument("--block-seconds", type=float, default=0.4, help="simulated seconds per block")
    ap.add_argument("--max-ratio", type=float, default=1.02, help="the check: current / base at most this")
    args = ap.parse_args(argv)
    if not 1 <= args.vehicles <= MAX_VEHICLES:
        ap.error(f"--vehicles must be 1-{MAX_VEHICLES}, got {args.vehicles}")
    if args.blocks < 1 or not args.block_seconds > 0 or not args.max_ratio > 0:
        ap.error("--blocks must be >= 1, --block-seconds and --max-ratio > 0")
    if args.rounds < 2 or args.rounds % 2:
        ap.error(f"--rounds must be an even number >= 2 (each tree as often on each core), got {args.rounds}")
    cpus = sorted(os.sched_getaffinity(0))
    if len(cpus) < 2:
        print("ab: needs two CPUs, one for each tree; this process may use one", file=sys.stderr)
        return 2
    repo = args.repo or _default_repo()
    with tempfile.TemporaryDirectory(prefix="mavfleet-ab-") as tmp:
        try:
            base_path, commit = export_revision(repo, args.base, Path(tmp))
            rounds = []
            for k in range(args.rounds):  # odd rounds: the cores and the instances swapped
                pair = (cpus[k % 2], cpus[1 - k % 2])
                rounds.append(run_round(base_path, args.vehicles, args.blocks, args.block_seconds, pair, k % 2 == 1))
        except AbError as exc:
            print(f"ab: {exc}", file=sys.stderr)
            return 2
    print(f"A/B benchmark: {args.vehicles} hovering vehicles in each tree's worker, {args.blocks} blocks of "
          f"{args.block_seconds:g} s simulated, side by side")  # fmt: skip
    print(f"  base: {args.base} ({commit}); current: the mavfleet in {_package_folder()}")
    for k, r in enumerate(rounds, 1):
        print(f"  round {k}: base on CPU {r.base_cpu} {statistics.median(r.base_us):6.2f} us per vehicle-tick, "
              f"current on CPU {r.current_cpu} {statistics.median(r.current_us):6.2f} us; "
              f"current / base, paired median {r.paired_ratio:.3f}")  # fmt: skip
    ratio = combined_ratio(rounds)
    met = ratio <= args.max_ratio
    print(f"current / base: {ratio:.3f} (geometric mean of the rounds), target <= {args.max_ratio:g}: "
          f"{'met' if met else 'MISSED'}")  # fmt: skip
    return 0 if met else 1


if __name__ == "__main__":
    raise SystemExit(main())
