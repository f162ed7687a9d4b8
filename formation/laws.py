"""Formation laws by name: the shipped ones, or any class a user names as `module:Class`.

    choice = law_choice("consensus", {"gain_1_s": 0.8})          # a LawError names a bad key or value
    law = choice.build(Agent(2, 1, (2.0, 2.0), (-2.0, -2.0)))    # a FormationLaw (formation.law)

A law is a class with the FormationLaw contract (formation/law.py): its `Settings` dataclass is
built from its settings table (`table`: "mpc" for the ND-MPC laws, "consensus", "law" for a user's).
Shipped laws:

- holonomic: the paper's ND-MPC on eq. (13) (formation.mpc_laws);
- unicycle: the paper's ND-MPC on eqs. (3)-(12);
- separation: the holonomic ND-MPC with keep-out constraints between vehicles (formation.separation_mpc);
- consensus: first-order consensus on slot offsets (formation.consensus).
"""

from __future__ import annotations

import importlib
import os
import sys
from dataclasses import dataclass, fields, is_dataclass
from typing import Any

from mavfleet.formation.law import Agent, FormationLaw

SHIPPED = {
    "holonomic": "mavfleet.formation.mpc_laws:HolonomicMpcLaw",
    "unicycle": "mavfleet.formation.mpc_laws:UnicycleMpcLaw",
    "separation": "mavfleet.formation.separation_mpc:SeparationMpcLaw",
    "consensus": "mavfleet.formation.consensus:ConsensusLaw",
}
DEFAULT_LAW = "holonomic"


class LawError(ValueError):
    """A law that cannot be loaded or configured: the message names it, the key and why."""


@dataclass(frozen=True)
class LawChoice:
    """A law and its settings, as a scenario chose them: `name` as written, the class and its Settings."""

    name: str
    cls: type
    settings: Any

    def build(self, agent: Agent) -> FormationLaw:
        """The law for one agent; what its constructor raises becomes a LawError naming the law."""
        try:
            return self.cls(agent, self.settings)
        except Exception as exc:  # noqa: BLE001 - a user's constructor may raise anything: it names the law
            raise LawError(f"law {self.name}: building it for vehicle {agent.id} raised "
                           f"{type(exc).__name__}: {exc}") from None  # fmt: skip


def import_named(spec: str, key: str, from_cwd: bool = True, shown: str | None = None) -> object:
    """What `module:name` names, imported from the current folder (`from_cwd`) or the installed packages; a
    LawError naming `key` and the value (`shown`, else spec) when it cannot be imported or has no such name."""
    module_name, sep, attr = spec.partition(":")
    shown = spec if shown is None else shown
    if not sep or not module_name or not attr:
        raise LawError(f"{key} = {shown!r}: expected module:name")
    here = os.getcwd()
    if from_cwd and "" not in sys.path and here not in sys.path:
        sys.path.insert(0, here)  # a module in the current folder imports as under `python -m`
    try:
        module = importlib.import_module(module_name)
    except Exception as exc:  # noqa: BLE001 - an import error in the user's module is theirs to read
        raise LawError(f"{key} = {shown!r}: cannot import {module_name}: {type(exc).__name__}: {exc}") from None
    return getattr(module, attr, None)


def law_class(name: str, key: str = "law") -> type:
    """The class a law's name gives: a shipped name, or `module:Class` imported from the current folder or
    the installed packages (errors name `key`)."""
    spec = SHIPPED.get(name, name)
    module_name, sep, class_name = str(spec).partition(":")
    if not sep or not module_name or not class_name:
        raise LawError(f"{key} = {name!r}: not a shipped law ({', '.join(SHIPPED)}) nor module:Class")
    cls = import_named(str(spec), key, from_cwd=name not in SHIPPED, shown=name)
    if not isinstance(cls, type) or not callable(getattr(cls, "step", None)):
        raise LawError(f"{key} = {name!r}: {module_name} has no class {class_name} with step()")
    if not is_dataclass(getattr(cls, "Settings", None)):
        raise LawError(f"{key} = {name!r}: {class_name}.Settings must be a dataclass (its settings table's keys)")
    return cls


def law_choice(name: str, table: dict[str, Any], where: str | None = None, key: str = "law") -> LawChoice:
    """The law `name` (named `key` in errors) with its settings from `table` (keys named `where.KEY`, by
    default the law's table)."""
    cls = law_class(name, key)
    where = where or cls.table
    known = {f.name for f in fields(cls.Settings) if f.init}
    for key in table:
        if key not in known:
            raise LawError(f"{where}.{key}: unknown key for law {name!r} (known: {', '.join(sorted(known)) or 'none'})")
    try:
        settings = cls.Settings(**table)
    except (TypeError, ValueError) as exc:
        text = str(exc)
        raise LawError(text if text.startswith(f"{where}.") or cls.table == where else f"{where}: {text}") from None
    return LawChoice(name, cls, settings)
