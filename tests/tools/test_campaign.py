"""`mavfleet sweep` as a campaign: grids over any --set key, seeds, a results file that --resume goes on with,
failed runs recorded, a Dask cluster giving the same runs as local processes, Table 3 as heat maps."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
import time
from pathlib import Path

import pytest

from mavfleet.tools.formation_cli import Progress
from mavfleet.tools.sweep import Axis, parse_axis, parse_seeds, plan, run_campaign, solver_verdict

TINY = Path(__file__).parents[1] / "scenarios" / "tiny.toml"  # a 15 s mission: the plumbing of campaigns


def sweep(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "mavfleet.tools.cli", "sweep", *args], capture_output=True,
                          text=True, timeout=timeout)  # fmt: skip


def runs_of(path: Path) -> list[dict]:
    lines = path.read_text().splitlines()
    assert lines[0].startswith("# mavfleet sweep fingerprint=")
    return [r for r in csv.DictReader(lines[1:]) if r["kind"] == "run"]


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--grid", "mpc.horizn=10,20"], "grid point 1 (mpc.horizn=10): .*mpc.horizn: unknown key"),
        (["--grid", "mpc.horizon=10,zero"], "grid point 2 (mpc.horizon=zero): .*mpc.horizon = 'zero'"),
        (["--grid", "mpc.mu="], "--grid 'mpc.mu=': no values: the grid would be empty"),
        (["--seeds", "5-1"], "--seeds '5-1': the range 5-1 is empty"),
        (["--out", "results.txt"], "--out results.txt: must end in .csv or .json"),
        (["--resume"], "--resume needs --out"),
        (["--grid", "mpc.mu=0.1", "--mu", "0.5"], "--grid: a key is swept twice"),
        (["--scheduler-timeout", "0"], "--scheduler-timeout 0: must be a positive number of seconds"),
    ],
)
def test_bad_campaigns_are_refused_before_anything_flies(args: list[str], message: str) -> None:
    t0 = time.monotonic()
    done = sweep(str(TINY), *args)
    assert done.returncode == 2, done.stdout + done.stderr
    assert pytest.approx(0, abs=30) == time.monotonic() - t0 and "runs (" not in done.stdout  # nothing flew
    import re

    assert re.search(re.escape(message).replace(r"\.\*", ".*"), done.stderr), done.stderr


def test_axes_and_seeds_parse_as_documented() -> None:
    assert parse_axis("mpc.rho_x+mpc.rho_y=0.5, 3.8") == Axis(("mpc.rho_x", "mpc.rho_y"), ("0.5", "3.8"))
    assert parse_seeds("1-3,7") == [1, 2, 3, 7]
    specs = plan(str(TINY), [], (parse_axis("mpc.horizon=10,20"), parse_axis("mpc.mu=0.1,0.5")), [1, 2])
    assert [(s.number, s.point, s.seed) for s in specs][:3] == [
        (1, (("mpc.horizon", "10"), ("mpc.mu", "0.1")), 1),
        (1, (("mpc.horizon", "10"), ("mpc.mu", "0.1")), 2),
        (2, (("mpc.horizon", "10"), ("mpc.mu", "0.5")), 1),
    ]  # the product in the order given, every point for every seed
    assert specs[2].settings() == ["mpc.horizon=10", "mpc.mu=0.5", "sim.seed=1"]


def test_results_file_resumes_where_it_stopped_and_refuses_another_campaigns(tmp_path: Path) -> None:
    out = tmp_path / "results.csv"
    first = sweep(str(TINY), "--grid", "mpc.mu=0.1", "--seeds", "1", "--jobs", "1", "--out", str(out))
    assert first.returncode == 0, first.stderr
    (one,) = runs_of(out)
    assert one["status"] == "ok" and one["seed"] == "1" and len(one["sha256"]) == 64
    assert float(one["V2_rms_x_m"]) < 0.05 and float(one["wall_s"]) > 0
    again = sweep(str(TINY), "--grid", "mpc.mu=0.1", "--seeds", "1-2", "--jobs", "1", "--out", str(out))
    assert again.returncode == 2 and "exists; --resume to go on with it" in again.stderr
    resumed = sweep(str(TINY), "--grid", "mpc.mu=0.1", "--seeds", "1-2", "--jobs", "1", "--out", str(out),
                    "--resume")  # fmt: skip
    assert resumed.returncode == 0 and "2 runs (1 points x 2 seeds)" in resumed.stdout
    assert "1 already in" in resumed.stdout and resumed.stdout.count("run 1/1 runs") == 1  # seed 2 alone flew
    rows = runs_of(out)
    assert [r["seed"] for r in rows] == ["1", "2"] and rows[0] == one  # the first run kept as it was
    aggregate = [r for r in csv.DictReader(out.read_text().splitlines()[1:]) if r["kind"] in ("median", "p95")]
    assert [r["kind"] for r in aggregate] == ["median", "p95"] and aggregate[0]["seed"] == "2"  # over 2 runs
    complete = sweep(str(TINY), "--grid", "mpc.mu=0.1", "--seeds", "1-2", "--jobs", "2", "--out", str(out),
                     "--resume")  # fmt: skip
    assert complete.returncode == 0, complete.stderr  # every run is in the file: its table, nothing flown
    assert "nothing left to fly: all 2 runs" in complete.stdout and "run 1/" not in complete.stdout
    assert runs_of(out) == rows
    other = sweep(str(TINY), "--grid", "mpc.mu=0.1", "--set", "mpc.horizon=12", "--out", str(out), "--resume")
    assert other.returncode == 2 and "holds a campaign of" in other.stderr and "other --set" in other.stderr


def test_a_failing_run_is_a_failed_row_and_the_campaign_goes_on(tmp_path: Path) -> None:
    broken = tmp_path / "broken.toml"
    plugin = 'plugins = {attitude = "no_such_module:Attitude"}'  # loads at the run: the check on load passes
    broken.write_text(TINY.read_text().replace("[[vehicle]]\nid = 2", f"[[vehicle]]\nid = 2\n{plugin}", 1))
    assert "no_such_module" in broken.read_text()
    out = tmp_path / "results.json"
    done = sweep(str(broken), "--grid", "mpc.mu=0.1,0.5", "--jobs", "2", "--out", str(out))
    assert done.returncode == 2, done.stderr  # the exit status: how many runs failed
    assert "2 of 2 runs failed" in done.stderr
    runs = json.loads(out.read_text())["runs"]
    assert [r["status"] for r in runs] == ["failed", "failed"]
    assert all("no_such_module" in r["error"] for r in runs)


def test_a_run_whose_solver_keeps_failing_counts_as_failed() -> None:
    assert solver_verdict(0, 3600) == "" and solver_verdict(360, 3600) == ""
    assert solver_verdict(361, 3600) == "the MPC failed on 361 of 3600 ticks (more than 10%)"


@pytest.mark.slow
def test_a_dask_cluster_flies_the_same_runs_as_local_processes() -> None:
    from distributed import LocalCluster

    specs = plan(str(TINY), [], (parse_axis("mpc.mu=0.1,0.5"),), [1, 2])
    local = {(r["number"], r["seed"]): r["sha256"] for r in run_campaign(specs, jobs=2)}
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        remote = {
            (r["number"], r["seed"]): r["sha256"] for r in run_campaign(specs, scheduler=cluster.scheduler_address)
        }
    assert len(local) == 4 and remote == local  # the same message stream, run for run


def test_an_unreachable_scheduler_is_a_clear_error_within_its_timeout() -> None:
    t0 = time.monotonic()
    done = sweep(str(TINY), "--grid", "mpc.mu=0.1", "--scheduler", "tcp://127.0.0.1:9", "--scheduler-timeout", "2")
    assert done.returncode == 2 and "no Dask scheduler answered within 2 s" in done.stderr, done.stderr
    assert 2 <= time.monotonic() - t0 < 17  # 2 s of waiting, plus the start of Python and the scenario check


def test_table3_heat_maps_per_horizon(tmp_path: Path) -> None:
    done = sweep(str(TINY), "--rho", "1.5,3.8", "--mu", "0.1,0.5", "--horizon", "10", "--jobs", "2", "--plot",
                 str(tmp_path / "plots"))  # fmt: skip
    assert done.returncode == 0, done.stderr
    pngs = sorted(p.name for p in (tmp_path / "plots").iterdir())
    assert pngs == ["table3_V1_h10.png", "table3_V2_h10.png"]
    assert (tmp_path / "plots" / "table3_V2_h10.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_progress_is_a_bar_on_a_terminal_and_lines_elsewhere(capsys) -> None:
    row = {"number": 3, "mpc.mu": "0.5", "seed": 2, "status": "ok", "V2_rms_x_m": 0.03, "V2_rms_y_m": 0.028,
           "wall_s": 8.2}  # fmt: skip
    bar = Progress(4, tty=True)
    bar.update(row)
    bar.finish()
    plain = Progress(4, tty=False)
    plain.update({**row, "status": "failed", "error": "RunError: did not finish"})
    out = capsys.readouterr().out
    assert "\r[" + "#" * 8 in out and "1/4 runs, ETA" in out and "V2 RMS x 0.030 y 0.028" in out
    assert "run 1/4 runs" in out and "FAILED RunError: did not finish" in out
