"""The floors of the house: who may import whom, checked on the installed package.

    floor 1  mavfleet.logs        the shared leaf (frames, geodesy, MCAP, analysis)
    floor 2  mavfleet.autopilot   flight software of one vehicle; knows no simulator
             mavfleet.formation   the ND-MPC daemon, a pure MAVLink client
    floor 3  mavfleet.sitl        the simulated world and the SITL vehicle, fleet and lockstep clock
    floor 4  mavfleet.tools       the command line and the benchmarks; nothing imports it but the environments
    floor 5  mavfleet.envs        the learning environments (a front end a program imports, as the CLI is one)
             mavfleet.tools.bench the benchmarks, which measure every floor (envs too)

Every import statement counts, at module level, inside functions and under TYPE_CHECKING.
"""

from __future__ import annotations

import ast
import importlib.util
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
FLOORS = ("logs", "autopilot", "formation", "sitl", "tools", "envs")
MAY_IMPORT = {
    "logs": set(),
    "autopilot": {"logs"},
    "formation": {"logs"},
    "sitl": {"autopilot", "logs"},
    "tools": {"sitl", "formation", "autopilot", "logs"},
    "envs": {"tools", "sitl", "formation", "autopilot", "logs"},
    "bench": {"envs", "tools", "sitl", "formation", "autopilot", "logs"},
}
# third-party libraries a floor must not load: the flight software flies real vehicles one day,
# the daemon must work unchanged against any MAVLink vehicle
MUST_NOT_LOAD = {
    "mavfleet.autopilot": {"jsbsim", "mcap", "casadi", "mavfleet.sitl", "mavfleet.formation", "mavfleet.tools"},
    "mavfleet.formation": {"jsbsim", "mavfleet.sitl", "mavfleet.autopilot", "mavfleet.tools"},
    "mavfleet.logs": {"jsbsim", "casadi", "pymavlink", "mavfleet.sitl", "mavfleet.autopilot", "mavfleet.formation"},
}


def installed_modules() -> dict[str, Path]:
    """Every module of the installed mavfleet package: dotted name -> file."""
    out = {}
    for floor in FLOORS:
        spec = importlib.util.find_spec(f"mavfleet.{floor}")
        assert spec is not None and spec.submodule_search_locations, f"mavfleet.{floor} is not installed"
        root = Path(next(iter(spec.submodule_search_locations)))
        for path in root.rglob("*.py"):
            parts = path.relative_to(root).with_suffix("").parts
            name = ".".join(("mavfleet", floor, *parts))
            out[name.removesuffix(".__init__")] = path
    return out


MODULES = installed_modules()


def imports_of(name: str, path: Path) -> set[str]:
    """The mavfleet modules `name` imports (a `from package import module` counts as the module)."""
    out = set()
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names if a.name.startswith("mavfleet."))
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                base = ".".join(
                    package.split(".")[: len(package.split(".")) - node.level + 1] + ([base] if base else [])
                )
            if not base.startswith("mavfleet"):
                continue
            for a in node.names:
                sub = f"{base}.{a.name}"
                out.add(sub if sub in MODULES else base)
    out.discard(name)
    return out


GRAPH = {name: imports_of(name, path) for name, path in MODULES.items()}


def floor_of(module: str) -> str:
    if module == "mavfleet.tools.bench" or module.startswith("mavfleet.tools.bench."):
        return "bench"
    return module.split(".")[1]


@pytest.mark.parametrize("module", sorted(GRAPH))
def test_a_floor_imports_only_the_floors_below_it(module: str) -> None:
    mine = floor_of(module)
    wrong = sorted(m for m in GRAPH[module] if floor_of(m) != mine and floor_of(m) not in MAY_IMPORT[mine])
    assert not wrong, f"{module} (floor {mine}) imports {wrong}; {mine} may import only {sorted(MAY_IMPORT[mine])}"


def test_no_import_cycles() -> None:
    """No circle of imports anywhere, not even under TYPE_CHECKING or inside a function."""
    state: dict[str, int] = {}  # 1: on the current path, 2: done
    cycles = []

    def visit(m: str, path: list[str]) -> None:
        state[m] = 1
        for n in sorted(GRAPH[m]):
            if state.get(n) == 1:
                cycles.append(" -> ".join([*path[path.index(n) :], n]))
            elif n not in state:
                visit(n, [*path, n])
        state[m] = 2

    for m in sorted(GRAPH):
        if m not in state:
            visit(m, [m])
    assert not cycles, "import cycles: " + "; ".join(cycles)


@pytest.mark.parametrize("package", sorted(MUST_NOT_LOAD))
def test_importing_a_floor_loads_nothing_above_it(package: str) -> None:
    children = sorted(m for m in MODULES if m == package or m.startswith(package + "."))
    code = "import sys\n" + "".join(f"import {m}\n" for m in children) + "print('\\n'.join(sorted(sys.modules)))"
    loaded = set(
        subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    )
    bad = sorted(m for m in loaded if any(m == x or m.startswith(x + ".") for x in MUST_NOT_LOAD[package]))
    assert not bad, f"importing {package} loads {bad}"


def test_every_source_package_is_in_the_wheel() -> None:
    """A sub-package missing from pyproject's list would be missing from the installed package."""
    listed = set(tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    in_tree = {
        ".".join(("mavfleet", *p.parent.relative_to(REPO).parts))
        for floor in FLOORS
        for p in (REPO / floor).rglob("__init__.py")
    }
    assert in_tree == listed, (
        f"pyproject lists {sorted(listed - in_tree)} not in the tree, misses {sorted(in_tree - listed)}"
    )
    for package in in_tree:
        assert package in MODULES, f"{package} is in the tree but not installed"
