"""The checks every floor's spec uses on what a scenario or a command line gives it: numbers and known keys."""

from __future__ import annotations

import math
from collections.abc import Iterable


def is_number(value: object) -> bool:
    """A finite int or float, and not a bool (TOML's `true` is no number here)."""
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def check_known_keys(table: dict, known: Iterable[str], where: str, context: str = "") -> None:
    """Raise ValueError naming the first key of `table` not in `known` (`where` prefixes it: "sim."; `context`
    follows "unknown key": " for model 'unicycle'")."""
    known = set(known)
    for key in table:
        if key not in known:
            raise ValueError(f"{where}{key}: unknown key{context} (known: {', '.join(sorted(known))})")
