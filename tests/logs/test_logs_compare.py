"""`mavfleet logs compare`: two real lockstep runs that differ in one setting, side by side."""

from __future__ import annotations

import contextlib
import io
import json
from pathlib import Path

import pytest

from mavfleet.tools.cli import main

TINY = Path(__file__).parents[1] / "scenarios" / "tiny.toml"


@pytest.fixture(scope="module")
def two_runs(tmp_path_factory) -> tuple[Path, Path]:
    folder = tmp_path_factory.mktemp("compare")
    a, b = folder / "a.mcap", folder / "b.mcap"
    with contextlib.redirect_stdout(io.StringIO()):
        assert main(["run", str(TINY), "--record", str(a), "--quiet"]) == 0
        assert main(["run", str(TINY), "--set", "mpc.mu=0.5", "--record", str(b), "--quiet"]) == 0
    return a, b


def _analyzed(capsys, path: Path) -> dict[int, dict]:
    assert main(["logs", "analyze", str(path), "--json"]) == 0
    return {v["vehicle"]: v["whole"] for v in json.loads(capsys.readouterr().out)["vehicles"]}


def test_compare_names_the_setting_that_differs_and_puts_table_2_side_by_side(two_runs, capsys) -> None:
    a, b = two_runs
    rows_a, rows_b = _analyzed(capsys, a), _analyzed(capsys, b)
    assert main(["logs", "compare", str(a), str(b), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["differences"]["mpc.mu"] == {"A": None, "B": "0.5"}  # set in B only
    assert doc["differences"]["flown.mu"]["B"] == "0.5" and doc["differences"]["flown.mu"]["A"] != "0.5"
    assert set(doc["differences"]) == {"mpc.mu", "flown.mu"}  # nothing else differs: same scenario, same seed
    for vehicle in (1, 2):  # each run's rows are what `logs analyze` gives it
        assert doc["vehicles"][str(vehicle)]["A"]["rms_x_m"] == pytest.approx(rows_a[vehicle]["rms_x_m"])
        assert doc["vehicles"][str(vehicle)]["B"]["rms_y_m"] == pytest.approx(rows_b[vehicle]["rms_y_m"])
    assert main(["logs", "compare", str(a), str(b)]) == 0
    text = capsys.readouterr().out
    assert "mpc.mu" in text and "(unset)" in text and "B-A" in text
    d = rows_b[2]["rms_x_m"] - rows_a[2]["rms_x_m"]
    assert f"{d:+7.3f}" in text  # the difference printed is B's less A's


def test_compare_plots_each_vehicles_error_and_the_tracks_a_line_per_run(two_runs, tmp_path, capsys) -> None:
    a, b = two_runs
    assert main(["logs", "compare", str(a), str(b), "--plot", str(tmp_path / "plots")]) == 0
    pngs = sorted(p.name for p in (tmp_path / "plots").iterdir())
    assert pngs == ["formation_error_V1.png", "formation_error_V2.png", "tracks.png"]
    assert all((tmp_path / "plots" / p).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for p in pngs)


def test_compare_refuses_what_it_cannot_compare(two_runs, tmp_path, capsys) -> None:
    a, _ = two_runs
    assert main(["logs", "compare", str(a)]) == 2
    assert "compare takes 2 to 26 runs, got 1" in capsys.readouterr().err
    assert main(["logs", "compare", str(a), str(tmp_path / "gone.mcap")]) == 2
    assert "gone.mcap: no such log" in capsys.readouterr().err


def test_a_sweeps_recordings_are_named_by_point_and_seed_and_compare(tmp_path, capsys) -> None:
    rec = tmp_path / "runs"
    with contextlib.redirect_stdout(io.StringIO()):
        code = main(["sweep", str(TINY), "--grid", "mpc.mu=0.1,0.5", "--jobs", "2", "--record-dir", str(rec),
                     "--out", str(tmp_path / "results.json")])  # fmt: skip
    assert code == 0
    names = sorted(p.name for p in rec.iterdir())
    assert names == ["point001_mpc.mu=0.1_seed1.mcap", "point002_mpc.mu=0.5_seed1.mcap"]
    runs = json.loads((tmp_path / "results.json").read_text())["runs"]
    assert sorted(Path(r["record"]).name for r in runs) == names  # each row says where its run is recorded
    capsys.readouterr()
    assert main(["logs", "compare", *(str(rec / n) for n in names), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["differences"]["mpc.mu"] == {"A": "0.1", "B": "0.5"}
