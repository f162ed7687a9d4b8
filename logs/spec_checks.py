"""The checks every floor's spec uses on what a scenario or a command line gives it: numbers, known keys, and
the error that names a setting so that a front end can put its own name (a command-line option) there."""

from __future__ import annotations

import math
from collections.abc import Iterable


def is_number(value: object) -> bool:
    """A finite int or float, and not a bool (TOML's `true` is no number here)."""
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def check_range(
    name: str, value: object, lo: float, hi: float, unit: str = "", integer: bool = False, open_low: bool = False
) -> None:
    """Raise ValueError naming `name` and `value` unless value is a number in [lo, hi] ((lo, hi] with open_low;
    an integer with `integer`): every numeric setting has a range, so an absurd finite value (1e308 m/s of
    wind, a horizon of 1e8 samples) is refused at load, not met in flight."""
    ok = is_number(value) and (not integer or isinstance(value, int)) and (lo < value if open_low else lo <= value)
    if not (ok and value <= hi):
        kind = "an integer" if integer else "a number"
        low, high = (f"{int(lo)}", f"{int(hi)}") if integer else (f"{lo:g}", f"{hi:g}")
        bounds = f"({low}, {high}]" if open_low else f"[{low}, {high}]"
        raise ValueError(f"{name} = {value!r}: must be {kind} in {bounds}" + (f" {unit}" if unit else ""))


def check_vector(name: str, value: object, limit: float, unit: str) -> None:
    """Raise ValueError naming `name` unless value is three numbers [N, E, D] each within +-limit."""
    ok = isinstance(value, list | tuple) and len(value) == 3 and all(is_number(c) and abs(c) <= limit for c in value)
    if not ok:
        raise ValueError(f"{name} = {value!r}: must be three numbers [N, E, D], each in [-{limit:g}, {limit:g}] {unit}")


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
