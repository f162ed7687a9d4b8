"""Scenario files: a TOML file read once and handed out by floor, each part checked by the floor that owns it.

    scenario = load_scenario("paper", overrides=["mpc.horizon=10"])
    scenario.formation     # mavfleet.formation.spec.FormationSpec: vehicles, who hears whom, laws, reference, daemon
    scenario.simulation    # mavfleet.sitl.simulation_spec.SimulationSpec: the simulated vehicles and their world

Every error names the file, the key and the value (`ScenarioError: paper.toml: mpc.horizon = 0: ...`),
and everything is checked before anything flies. A [[vehicle]] row holds keys of both floors: each
floor is given its own (id and start_ned_m go to both), and a key neither knows is refused.
"""

from __future__ import annotations

import json
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from mavfleet.formation import scenarios as shipped
from mavfleet.formation.spec import VEHICLE_KEYS as FORMATION_VEHICLE_KEYS
from mavfleet.formation.spec import FormationSpec, formation_spec, law_tables
from mavfleet.logs.geodesy import PX4_DEFAULT_HOME, GeodeticPoint
from mavfleet.logs.spec_checks import check_known_keys
from mavfleet.sitl.simulation_spec import VEHICLE_KEYS as SIM_VEHICLE_KEYS
from mavfleet.sitl.simulation_spec import SimulationSpec, simulation_spec

TOP_KEYS = {"name", "frame", "vehicle", "formation", "reference", "sim", "daemon", "disturbance", "actor", "world"}
# the settings tables of the shipped laws and of a user's: a scenario may carry several, formation.law picks
LAW_TABLES = {"mpc", "consensus", "law"}


class ScenarioError(ValueError):
    """A scenario that cannot fly; the message names the file, the key and the value."""


@dataclass(frozen=True)
class Scenario:
    """A scenario file, parsed: its formation and its simulated world, and what it was read from."""

    name: str
    formation: FormationSpec
    simulation: SimulationSpec
    source: str = "<scenario>"
    overrides: tuple[str, ...] = ()  # the --set strings applied to the file
    toml_text: str = field(default="", repr=False, compare=False)  # the file as read, for the log's metadata


def _origin(frame: dict) -> GeodeticPoint:
    check_known_keys(frame, {"origin"}, "frame.")
    if "origin" not in frame:
        return PX4_DEFAULT_HOME
    o = frame["origin"]
    if not isinstance(o, list) or len(o) != 3:
        raise ValueError(f"frame.origin = {o!r}: must be [lat deg, lon deg, alt m AMSL]")
    return GeodeticPoint(*(float(c) for c in o))


def _vehicle_rows(rows: object) -> tuple[list[dict], list[dict]]:
    """[[vehicle]] rows split into the formation's keys and the simulator's; a key neither knows is refused."""
    if not isinstance(rows, list) or not all(isinstance(r, dict) for r in rows):
        raise ValueError("vehicle: must be [[vehicle]] tables")
    seen: dict[object, int] = {}
    for i, row in enumerate(rows):
        check_known_keys(row, FORMATION_VEHICLE_KEYS | SIM_VEHICLE_KEYS, f"vehicle[{i}].")
        if "id" in row and row["id"] in seen:
            raise ValueError(f"vehicle[{i}].id = {row['id']!r}: vehicle[{seen[row['id']]}] has that id already "
                             "(each vehicle's id is its sysid)")  # fmt: skip
        seen.setdefault(row.get("id"), i)
    formation = [{k: v for k, v in row.items() if k in FORMATION_VEHICLE_KEYS} for row in rows]
    sim = [{k: v for k, v in row.items() if k in SIM_VEHICLE_KEYS} for row in rows]
    return formation, sim


def _set(data: dict, override: str) -> None:
    """Apply one `--set key.path=value` to the parsed TOML (value parsed as TOML, else a string)."""
    if "=" not in override:
        raise ValueError(f"--set {override!r}: must be KEY=VALUE, e.g. mpc.horizon=10")
    path, text = override.split("=", 1)
    try:
        value = tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        value = text
    keys = path.strip().split(".")
    node = data
    for k in keys[:-1]:
        node = node.setdefault(k, {})
        if not isinstance(node, dict):
            raise ValueError(f"--set {override!r}: {k} is not a table")
    node[keys[-1]] = value


def parse_scenario(
    data: dict, source: str = "<scenario>", overrides: list[str] | tuple[str, ...] = (), text: str = ""
) -> Scenario:
    """A scenario from its parsed TOML, `overrides` (--set strings) applied first."""
    try:
        for o in overrides:
            _set(data, o)
        origin = _origin(data.get("frame", {}))
        formation_rows, sim_rows = _vehicle_rows(data.get("vehicle", []))
        formation = formation_spec(formation_rows, data, origin)
        check_known_keys(data, TOP_KEYS | LAW_TABLES | law_tables(formation), "")
        simulation = simulation_spec(
            sim_rows, data.get("sim", {}), data.get("disturbance", []), data.get("actor", []), data.get("world"), origin
        )
    except (TypeError, ValueError) as exc:
        raise ScenarioError(f"{source}: {exc}") from None
    return Scenario(str(data.get("name", Path(source).stem)), formation, simulation, source, tuple(overrides), text)


def bundled_scenarios() -> dict[str, Path]:
    """The scenarios shipped with mavfleet (mavfleet.formation.scenarios), by short name: name -> file."""
    return {p.stem: p for p in sorted(Path(shipped.__file__).parent.glob("*.toml"))}


def scenario_summary(path: Path) -> str:
    """The first line of a scenario file's leading comment (what `mavfleet run --list` shows)."""
    for line in path.read_text().splitlines():
        if line.startswith("#"):
            return line.lstrip("# ").strip()
        if line.strip():
            break
    return ""


def load_scenario(path: str | Path, overrides: list[str] | tuple[str, ...] = ()) -> Scenario:
    """Read and check a scenario file; `overrides` are `key.path=value` strings (the CLI's --set).

    A bare name ("paper") that is not a file names a shipped scenario (bundled_scenarios()), from
    any folder.
    """
    path = Path(path)
    bundled = bundled_scenarios().get(path.name)
    if not path.exists() and path.suffix == "" and bundled is not None:
        path = bundled
    try:
        text = path.read_text()
        data = tomllib.loads(text)
    except FileNotFoundError:
        raise ScenarioError(f"{path}: no such scenario file") from None
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{path}: not valid TOML: {exc}") from None
    except UnicodeDecodeError as exc:
        raise ScenarioError(f"{path}: not a scenario file: not UTF-8 text (byte {exc.start}: {exc.reason})") from None
    except IsADirectoryError:
        raise ScenarioError(f"{path}: is a folder, not a scenario file") from None
    return parse_scenario(data, str(path), overrides, text)


def scenario_metadata(scenario: Scenario) -> dict[str, str]:
    """The scenario as a log's metadata holds it: the file's text and the overrides, so the log stands alone."""
    return {
        "scenario": scenario.source,
        "scenario_name": scenario.name,
        "scenario_toml": scenario.toml_text,
        "scenario_overrides": json.dumps(list(scenario.overrides)),
        "seed": str(scenario.simulation.sim.seed),
    }


def scenario_from_metadata(meta: dict[str, str], where: str) -> Scenario:
    """The scenario a log was flown with (scenario_metadata), or a ScenarioError naming `where`."""
    text = meta.get("scenario_toml")
    if not text:
        raise ScenarioError(f"{where}: the log holds no scenario (recorded before logs kept it?): give --scenario")
    try:
        data = tomllib.loads(text)
        overrides = json.loads(meta.get("scenario_overrides", "[]"))
    except (tomllib.TOMLDecodeError, json.JSONDecodeError) as exc:
        raise ScenarioError(f"{where}: the scenario in the log's metadata does not parse: {exc}") from None
    return parse_scenario(data, f"{meta.get('scenario', '?')} (as recorded in {where})", overrides, text)


def with_overrides(scenario: Scenario, overrides: list[str] | tuple[str, ...]) -> Scenario:
    """The scenario with more --set overrides, applied to its file's text after its own."""
    if not overrides:
        return scenario
    data = tomllib.loads(scenario.toml_text)
    return parse_scenario(data, scenario.source, [*scenario.overrides, *overrides], scenario.toml_text)
