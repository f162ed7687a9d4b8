"""The one place a formation law is chosen by name: `mpc.model` in a scenario selects its settings and its law.

    settings = law_settings({"model": "unicycle", "horizon": 10})   # names a bad key as mpc.KEY
    law = build_law(settings, offset_m=(2.0, 2.0))                  # a FormationLaw (formation.law)

A law is registered here with its settings class (a frozen dataclass whose fields are the
scenario's keys, each documented with its unit) and its implementation of FormationLaw.
"""

from __future__ import annotations

from dataclasses import fields
from typing import Any

from mavfleet.formation.law import FormationLaw
from mavfleet.formation.mpc_laws import HolonomicMpcLaw, UnicycleMpcLaw
from mavfleet.formation.mpc_settings import HolonomicMpcSettings, MpcSettings, UnicycleMpcSettings

LAWS: dict[str, tuple[type[MpcSettings], type]] = {
    HolonomicMpcSettings.model: (HolonomicMpcSettings, HolonomicMpcLaw),
    UnicycleMpcSettings.model: (UnicycleMpcSettings, UnicycleMpcLaw),
}
DEFAULT_LAW = HolonomicMpcSettings.model


def law_settings(table: dict[str, Any]) -> MpcSettings:
    """The settings of the law a scenario's [mpc] table names (`model`, default holonomic), from its other keys."""
    table = dict(table)
    model = table.pop("model", DEFAULT_LAW)
    if model not in LAWS:
        raise ValueError(f"mpc.model = {model!r}: must be one of {', '.join(LAWS)}")
    settings_class = LAWS[model][0]
    known = {f.name for f in fields(settings_class)}
    for key in table:
        if key not in known:
            raise ValueError(
                f"mpc.{key}: unknown key for model {model!r} (known: {', '.join(sorted(known | {'model'}))})"
            )
    return settings_class(**table)


def build_law(settings: MpcSettings, offset_m: tuple[float, float]) -> FormationLaw:
    """The law its settings belong to, for a vehicle whose offset is d = q_leader - q_self (N, E m)."""
    return LAWS[settings.model][1](offset_m, settings)
