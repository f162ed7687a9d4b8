"""The checks every floor's spec uses on what a scenario or a command line gives it: numbers, known keys, and
the error that names a setting so that a front end can put its own name (a command-line option) there."""

from __future__ import annotations

import math
from collections.abc import Iterable


def is_number(value: object) -> bool:
    """A finite int or float, and not a bool (TOML's `true` is no number here)."""
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


class Setting(str):
    """A setting's name (a spec's field or a function's parameter) within a SettingError's message."""


class SettingError(ValueError):
    """A setting that cannot work: its message names the settings (Setting parts) and the value. str() gives
    the settings' own names; worded(names) a front end's (a command line's options) where it has them."""

    def __init__(self, *parts: str) -> None:
        self.parts = parts
        super().__init__(self.worded({}))

    @property
    def settings(self) -> tuple[str, ...]:
        return tuple(p for p in self.parts if isinstance(p, Setting))

    def worded(self, names: dict[str, str]) -> str:
        return "".join(names.get(p, p) if isinstance(p, Setting) else p for p in self.parts)


def check_known_keys(table: dict, known: Iterable[str], where: str, context: str = "") -> None:
    """Raise ValueError naming the first key of `table` not in `known` (`where` prefixes it: "sim."; `context`
    follows "unknown key": " for model 'unicycle'")."""
    known = set(known)
    for key in table:
        if key not in known:
            raise ValueError(f"{where}{key}: unknown key{context} (known: {', '.join(sorted(known))})")
