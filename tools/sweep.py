"""Campaigns: a scenario flown in lockstep over a grid of settings and seeds, on every core or a Dask cluster.

    specs = plan("paper", [], PAPER_GRID, seeds=[1, 2])       # every point checked before anything flies
    for row in run_campaign(specs, jobs=2):                    # rows as the runs end (any order)
        ...

A grid axis is one or more `--set` keys moved together and their values (`mpc.rho_x+mpc.rho_y=0.5,3.8`);
several axes form their Cartesian product, in the order given (the paper's: h, then rho, then mu). A
run's row holds the point, the seed, each Table 2 figure per vehicle, the wall time, the solver
failures and the message stream's SHA-256; a run that raises, or whose MPC kept failing (on more than
SOLVER_FAILURE_SHARE of its ticks), is a failed row with its error, and the campaign goes on. Seeds
set `sim.seed`, so a point's runs are the formation issue's Monte Carlo.
"""

from __future__ import annotations

import contextlib
import hashlib
import itertools
import signal
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from mavfleet.tools.scenario import ScenarioError, load_scenario


@dataclass(frozen=True)
class Axis:
    """`--set` keys that take the same value (rho_x and rho_y together), and the values (TOML literals)."""

    keys: tuple[str, ...]
    values: tuple[str, ...]

    @property
    def name(self) -> str:
        return "+".join(self.keys)


PAPER_GRID = (
    Axis(("mpc.horizon",), ("10", "20")),
    Axis(("mpc.rho_x", "mpc.rho_y"), ("0.5", "1.5", "3.5", "3.8")),
    Axis(("mpc.mu",), ("0.1", "0.5")),
)


def parse_axis(text: str) -> Axis:
    """KEY[+KEY...]=V1,V2,... as an Axis; a malformed or empty one raises naming it."""
    keys, sep, values = text.partition("=")
    names = tuple(k.strip() for k in keys.split("+"))
    items = tuple(v.strip() for v in values.split(",") if v.strip())
    if not sep or not all(names):
        raise ValueError(f"--grid {text!r}: expected KEY=V1,V2,... (keys that move together joined by +)")
    if not items:
        raise ValueError(f"--grid {text!r}: no values: the grid would be empty")
    return Axis(names, items)


def parse_seeds(text: str) -> list[int]:
    """1-10, 1,4,7 or a mix; an empty or reversed range raises naming it."""
    out: list[int] = []
    for part in text.split(","):
        a, sep, b = part.strip().partition("-")
        try:
            first, last = int(a), int(b) if sep else int(a)
        except ValueError:
            raise ValueError(f"--seeds {text!r}: expected seeds like 1-10 or 1,4,7") from None
        if last < first:
            raise ValueError(f"--seeds {text!r}: the range {first}-{last} is empty (it runs backwards)")
        out.extend(range(first, last + 1))
    return out


@dataclass(frozen=True)
class RunSpec:
    """One run: the scenario (file or shipped name) with its --set overrides, a grid point and a seed."""

    scenario: str
    overrides: tuple[str, ...]
    point: tuple[tuple[str, str], ...]  # (axis name, value) in the axes' order
    seed: int
    number: int  # the grid point's number, 1.. in the grid's order
    record_dir: str | None = None  # record the run to record_path() in this folder (sweep --record-dir)

    def record_path(self) -> Path | None:
        """point003_mpc.mu=0.5_seed2.mcap: the grid point's number and values, and the seed."""
        if self.record_dir is None:
            return None
        label = "_".join(f"{k}={v}" for k, v in self.point).replace("/", "-").replace(" ", "")
        return Path(self.record_dir) / f"point{self.number:03d}{'_' + label if label else ''}_seed{self.seed}.mcap"

    def settings(self) -> list[str]:
        sets = list(self.overrides)
        for name, value in self.point:
            sets += [f"{key}={value}" for key in name.split("+")]
        return [*sets, f"sim.seed={self.seed}"]

    @property
    def key(self) -> tuple[str, ...]:
        """What identifies the run in a results file: its point's values and its seed."""
        return (*(v for _, v in self.point), str(self.seed))


def plan(scenario: str, overrides: list[str], axes: tuple[Axis, ...], seeds: list[int]) -> list[RunSpec]:
    """Every run of the campaign, each point's scenario loaded once to check it: a key that --set does not
    accept or a value of the wrong type stops it here, naming both, before anything flies."""
    if not seeds:
        raise ValueError("--seeds: no seeds")
    specs = []
    for number, values in enumerate(itertools.product(*(a.values for a in axes)), start=1):
        point = tuple((a.name, v) for a, v in zip(axes, values, strict=True))
        probe = RunSpec(scenario, tuple(overrides), point, seeds[0], number)
        try:
            load_scenario(scenario, probe.settings())
        except ScenarioError as exc:
            raise ScenarioError(f"grid point {number} ({_label(point)}): {exc}") from None
        specs += [RunSpec(scenario, tuple(overrides), point, s, number) for s in seeds]
    return specs


def _label(point: tuple[tuple[str, str], ...]) -> str:
    return ", ".join(f"{k}={v}" for k, v in point)


def fingerprint(scenario: str, overrides: list[str], axes: tuple[Axis, ...]) -> str:
    """What a results file must share to be resumed: the scenario file's text, the overrides, the axes' keys."""
    text = load_scenario(scenario, overrides).toml_text
    h = hashlib.sha256(text.encode())
    h.update("\0".join([*overrides, "|", *(a.name for a in axes)]).encode())
    return h.hexdigest()[:16]


FIGURES = ("max_x_m", "rms_x_m", "max_y_m", "rms_y_m")
SOLVER_FAILURE_SHARE = 0.1  # a run whose MPC failed on more of its ticks than this is a failed run


def fly(spec: RunSpec) -> dict:
    """One lockstep run as a results row (in a worker process or on a Dask worker); never raises."""
    from mavfleet.tools.formation_run import open_recorder, run_lockstep

    row: dict = {"number": spec.number, **dict(spec.point), "seed": spec.seed}
    t0 = time.perf_counter()
    recorder = None
    try:
        scenario = load_scenario(spec.scenario, spec.settings())
        recorder = open_recorder(spec.record_path(), scenario, "sweep")
        result = run_lockstep(scenario, recorder)
        if recorder is not None:
            recorder, closing = None, recorder
            closing.close()  # a recording that could not be written whole fails the run's row
    except Exception as exc:  # noqa: BLE001 - a failed run is a row, and the campaign goes on
        return {**row, "status": "failed", "error": f"{type(exc).__name__}: {exc}",
                "wall_s": round(time.perf_counter() - t0, 3)}  # fmt: skip
    finally:
        if recorder is not None:
            with contextlib.suppress(OSError):  # the run failed already: its row says why
                recorder.close()
    if spec.record_dir is not None:
        row["record"] = str(spec.record_path())
    error = solver_verdict(result.solver_failures, len(result.solve_ms))
    row.update(status="failed" if error else "ok", error=error, wall_s=round(time.perf_counter() - t0, 3),
               solver_failures=result.solver_failures, sha256=result.stream_sha256)  # fmt: skip
    for f in result.followers:
        for name in FIGURES:
            row[f"V{f.vehicle}_{name}"] = round(getattr(f.whole, name), 6)
    for f in result.slots:
        for name in FIGURES:
            row[f"V{f.vehicle}_slot_{name}"] = round(getattr(f.whole, name), 6)
    sep = result.separation
    row.update(min_distance_m=round(sep.distance_m, 6), min_distance_pair=f"V{sep.pair[0]}-V{sep.pair[1]}",
               min_distance_t_s=round(sep.t_s, 2), pairs_below_min_separation=sep.pairs_below)  # fmt: skip
    return row


def solver_verdict(failures: int, ticks: int) -> str:
    """Why a run that finished counts as failed all the same (its MPC kept failing), or "" if it does not."""
    if failures > SOLVER_FAILURE_SHARE * max(ticks, 1):
        return f"the MPC failed on {failures} of {ticks} ticks (more than {SOLVER_FAILURE_SHARE:.0%})"
    return ""


def ignore_sigint() -> None:
    """Workers leave Ctrl-C to the parent, which ends the campaign with one line (no trace from each child)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def run_campaign(
    specs: list[RunSpec], jobs: int = 1, scheduler: str | None = None, scheduler_timeout_s: float = 10.0
) -> Iterator[dict]:
    """Every run's row, as each ends: in this process (jobs 1), in `jobs` local processes, or on the Dask
    cluster at `scheduler` (Client.map with pure=False, as_completed)."""
    if not specs:
        return
    if scheduler:
        yield from _on_dask(specs, scheduler, scheduler_timeout_s)
    elif jobs <= 1:
        for spec in specs:
            yield fly(spec)
    else:
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor, as_completed

        ctx = mp.get_context("spawn")
        with ProcessPoolExecutor(min(jobs, len(specs)), mp_context=ctx, initializer=ignore_sigint) as pool:
            futures = [pool.submit(fly, s) for s in specs]
            try:
                for done in as_completed(futures):
                    yield done.result()
            finally:
                for f in futures:
                    f.cancel()


def connect_scheduler(address: str, timeout_s: float = 10.0):
    """A Dask distributed Client of the cluster at address; a clear error within timeout_s (s) if none answers."""
    try:
        from distributed import Client
    except ImportError:
        raise RuntimeError("--scheduler needs Dask: pip install 'mavfleet[cluster]'") from None
    try:
        return Client(address, timeout=f"{timeout_s}s")
    except (OSError, TimeoutError) as exc:
        raise RuntimeError(f"--scheduler {address}: no Dask scheduler answered within {timeout_s:g} s "
                           f"({type(exc).__name__})") from None  # fmt: skip


def _on_dask(specs: list[RunSpec], address: str, timeout_s: float) -> Iterator[dict]:
    from distributed import as_completed

    client = connect_scheduler(address, timeout_s)
    try:
        futures = client.map(fly, specs, pure=False)  # every run its own task, even with equal arguments
        try:
            for future in as_completed(futures):
                yield future.result()
        finally:
            client.cancel(futures)
    finally:
        client.close()


def default_jobs() -> int:
    import os

    return os.cpu_count() or 1


def results_path(text: str) -> Path:
    path = Path(text)
    if path.suffix not in (".csv", ".json"):
        raise ValueError(f"--out {text}: must end in .csv or .json")
    if not path.parent.is_dir():
        raise ValueError(f"--out {text}: {path.parent} is not a folder")
    return path
