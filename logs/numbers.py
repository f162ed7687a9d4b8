"""The check every floor's spec uses for a number read from a scenario or a command line."""

from __future__ import annotations

import math


def is_number(value: object) -> bool:
    """A finite int or float, and not a bool (TOML's `true` is no number here)."""
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)
