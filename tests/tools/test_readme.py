"""Every code block of every README (the front page and each package's) is run, so no README can rot.

Python blocks run as they are written (the MAVSDK one against a real fleet, on ports of the
test's own; the log-reading one on a recording it makes). Shell blocks: every `mavfleet` command is
parsed by the real command line and its scenario loaded; the quick start's main job runs for real;
other programs must be known ones.
"""

from __future__ import annotations

import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

from mavfleet.tools.cli import build_parser
from mavfleet.tools.scenario import load_scenario
from tests.interop.conftest import fleet_process

REPO = Path(__file__).resolve().parents[2]
READMES = [REPO / "README.md", *(REPO / package / "README.md" for package in ("logs", "autopilot", "formation",
                                                                              "sitl", "tools"))]  # fmt: skip
BLOCK = re.compile(r"^```(\w*)\n(.*?)^```", re.S | re.M)
# programs a shell block may start besides mavfleet: set-up steps and third-party clients
OTHER_PROGRAMS = {"python3.11", "pip", "mavproxy.py", "chromium"}
MAVSDK_PORT = 14540
TEST_INSTANCE = 12  # the README's MAVSDK snippet is pointed at instance 12's API port instead


def blocks(language: str) -> list[str]:
    """The blocks of that language in every README, the front page's first."""
    return [body for readme in READMES for lang, body in BLOCK.findall(readme.read_text()) if lang == language]


def shell_commands() -> list[list[str]]:
    """Every command of every sh block (lines split at &&, comments dropped)."""
    out = []
    for body in blocks("sh"):
        for line in body.splitlines():
            for part in line.split("&&"):
                words = shlex.split(part, comments=True)
                if words:
                    out.append(words)
    return out


def test_the_readmes_have_the_blocks_this_test_runs() -> None:
    assert all(readme.exists() for readme in READMES)
    assert len(blocks("python")) == 4 and len(blocks("sh")) >= 7


@pytest.mark.parametrize("words", shell_commands(), ids=lambda w: " ".join(w)[:60])
def test_every_shell_command_is_a_real_command(words: list[str]) -> None:
    program = Path(words[0]).name
    if program != "mavfleet":
        assert program in OTHER_PROGRAMS or words[:2] == [".venv/bin/python", "-m"], f"unknown program {words}"
        return
    args = build_parser().parse_args(words[1:])  # exits (fails the test) on an unknown option
    scenario = getattr(args, "scenario", None)
    if scenario is not None:
        load_scenario(scenario, getattr(args, "set", []))


def test_the_quick_start_main_job_prints_table_2(tmp_path: Path) -> None:
    main_job = next(w for w in shell_commands() if Path(w[0]).name == "mavfleet")
    assert main_job[1:] == ["run", "paper"], "the quick start's first line should fly the paper mission"
    done = subprocess.run(
        [sys.executable, "-m", "mavfleet.tools.cli", *main_job[1:]], cwd=tmp_path, capture_output=True, text=True
    )
    assert done.returncode == 0, done.stderr
    for row in ("     V1     V0  3.80  3.80  0.10  20", "     V2     V1  3.80  3.80  0.10  20", "T12 hold GROUND"):
        assert row in done.stdout, done.stdout
    assert "message stream sha256" in done.stdout


def test_the_simvehicle_example_flies_and_lands(capsys: pytest.CaptureFixture[str]) -> None:
    code = next(b for b in blocks("python") if "SimVehicle" in b)
    namespace: dict = {}
    exec(compile(code, "README.md (SimVehicle example)", "exec"), namespace)
    v = namespace["v"]
    assert not v.armed and v.landed
    north, east, _ = v.truth_local()
    assert abs(north - 10.0) < 0.5 and abs(east) < 0.5  # landed at the mission's waypoint (10, 0)
    assert "Estimator" in capsys.readouterr().out  # the printed event log


def test_the_mavsdk_example_arms_and_takes_off(tmp_path: Path) -> None:
    code = next(b for b in blocks("python") if "mavsdk" in b)
    port = MAVSDK_PORT + TEST_INSTANCE
    assert f"udpin://0.0.0.0:{MAVSDK_PORT}" in code
    code = code.replace(f"udpin://0.0.0.0:{MAVSDK_PORT}", f"udpin://0.0.0.0:{port}")
    check = """
end = time.monotonic() + 20
while not (telemetry.armed() and telemetry.in_air()) and time.monotonic() < end:
    time.sleep(0.1)
print("armed", telemetry.armed(), "in_air", telemetry.in_air())
"""
    with fleet_process(tmp_path, "--count", "1", "--first-instance", str(TEST_INSTANCE), speed=2.0):
        done = subprocess.run([sys.executable, "-c", code + check], capture_output=True, text=True, timeout=90)
    assert done.returncode == 0, done.stderr
    assert "armed True in_air True" in done.stdout, done.stdout + done.stderr


def test_the_log_reading_example_reads_a_recording(tmp_path: Path) -> None:
    code = next(b for b in blocks("python") if "read_messages" in b)
    short = REPO / "tests" / "scenarios" / "short.toml"
    recorded = subprocess.run([sys.executable, "-m", "mavfleet.tools.cli", "run", str(short), "--record",
                               "fleet.mcap", "--quiet"], cwd=tmp_path, capture_output=True, text=True)  # fmt: skip
    assert recorded.returncode == 0, recorded.stderr
    done = subprocess.run([sys.executable, "-c", code + "\nprint('state', state['time_us'] > 0)"], cwd=tmp_path,
                          capture_output=True, text=True, timeout=120)  # fmt: skip
    assert done.returncode == 0, done.stderr
    lines = done.stdout.splitlines()
    assert "state True" in lines and any(line.endswith(" HEARTBEAT") for line in lines), done.stdout[-500:]


def test_the_front_pages_law_is_the_shipped_example_and_flies_a_formation() -> None:
    from mavfleet.tools.examples import slot_law
    from mavfleet.tools.formation_run import run_lockstep

    code = next(b for b in blocks("python") if "class SlotLaw" in b)
    assert code == Path(slot_law.__file__).read_text(), "the README's law must be tools/examples/slot_law.py as is"
    law = 'formation.law="mavfleet.tools.examples.slot_law:SlotLaw"'
    result = run_lockstep(load_scenario(REPO / "tests" / "scenarios" / "short.toml", [law]), strict_handlers=True)
    assert any(line == "vehicle 2: landed and disarmed" for line in result.log)
    for row in result.followers:  # a P law without the MPC's model of the lag: it keeps the formation, each
        w = row.whole  # vehicle well within the 2 m between them (0.11-0.14 m RMS, 0.41-0.50 m at worst, seed 1)
        assert w.rms_x_m < 0.25 and w.rms_y_m < 0.25 and w.max_x_m < 1.0 and w.max_y_m < 1.0, (row.vehicle, w)


INLINE_CALL = re.compile(r"`(mavfleet(?:\.\w+)+\([^`]*\))`")


def inline_calls() -> list[str]:
    """Every call a README writes inline with literal arguments (a signature with names is not a call)."""
    import ast

    out = []
    for readme in READMES:
        for text in INLINE_CALL.findall(readme.read_text()):
            call = ast.parse(text, mode="eval").body
            if all(isinstance(a, ast.Constant) for a in [*call.args, *(k.value for k in call.keywords)]):
                out.append(text)
    return out


@pytest.mark.parametrize("text", inline_calls())
def test_every_inline_call_runs_as_written(text: str) -> None:
    import importlib

    dotted, _, _ = text.partition("(")
    module, _, name = dotted.rpartition(".")
    namespace = {"target": getattr(importlib.import_module(module), name)}
    eval("target(" + text.partition("(")[2], namespace)  # noqa: S307 (the README's own text)
