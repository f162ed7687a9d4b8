"""The A/B bench: this tree's fleet vehicle-tick against a git revision's, run side by side on two cores."""

import os
import re
import shutil
from pathlib import Path

import pytest

from mavfleet.tools.bench.ab import Round, combined_ratio, main

REPO = Path(__file__).resolve().parents[2]

needs_two_cpus_and_git = pytest.mark.skipif(
    len(os.sched_getaffinity(0)) < 2 or shutil.which("git") is None or not (REPO / ".git").exists(),
    reason="needs two CPUs and the tests' git checkout",
)


def test_the_rounds_swap_cores_so_a_faster_core_cancels_out() -> None:
    on_the_fast_core = Round([50.0, 60.0, 55.0], [45.0, 54.0, 49.5], base_cpu=1, current_cpu=0)  # 0.9 each block
    on_the_slow_core = Round([45.0, 54.0, 49.5], [50.0, 60.0, 55.0], base_cpu=0, current_cpu=1)  # 1.111...
    assert on_the_fast_core.paired_ratio == pytest.approx(0.9)
    assert combined_ratio([on_the_fast_core, on_the_slow_core]) == pytest.approx(1.0)
    slower = Round([50.0, 50.0, 50.0], [52.0, 53.0, 90.0], base_cpu=0, current_cpu=1)  # one block hit by the host
    assert slower.paired_ratio == pytest.approx(1.06)


@pytest.mark.slow  # a 14 s benchmark run whose speed ratio a loaded host moves past its bounds (2.06 seen)
@needs_two_cpus_and_git
def test_both_trees_fly_side_by_side_and_the_same_code_compares_about_equal(capsys) -> None:
    code = main(["--base", "HEAD", "--repo", str(REPO), "--vehicles", "2", "--blocks", "8", "--block-seconds", "0.2",
                 "--rounds", "2", "--max-ratio", "100"])  # fmt: skip
    out = capsys.readouterr().out
    assert code == 0, out
    rounds = re.findall(r"round \d: base on CPU (\d) +([\d.]+) us per vehicle-tick, current on CPU (\d)", out)
    assert len(rounds) == 2 and rounds[0][0] == rounds[1][2] and rounds[0][2] == rounds[1][0]  # cores swapped
    assert all(20 < float(us) < 2000 for _, us, _ in rounds)
    ratio = float(re.search(r"current / base: ([\d.]+)", out).group(1))
    assert 0.5 < ratio < 2.0  # HEAD against the installed tree of (about) the same code: tiny fleets are noisy


def test_a_revision_that_is_not_one_is_named_in_the_error(capsys) -> None:
    assert main(["--base", "no-such-revision-here", "--repo", str(REPO), "--vehicles", "2"]) == 2
    assert "'no-such-revision-here'" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("option", "said"),
    [(["--vehicles", "65"], "--vehicles must be 1-64"), (["--rounds", "3"], "--rounds must be an even number")],
)
def test_a_fleet_beyond_the_two_instance_ranges_or_rounds_that_favour_a_core_are_refused(option, said, capsys) -> None:
    with pytest.raises(SystemExit) as exc:
        main(option)
    assert exc.value.code == 2
    assert said in capsys.readouterr().err
