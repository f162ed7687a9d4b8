"""Argument types the command lines share: a value refused by argparse itself names its option."""

from __future__ import annotations

import argparse
import math


def positive_seconds(text: str) -> float:
    """A duration or timeout option (s): a positive, finite number."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number of seconds") from None
    if not 0 < value < math.inf:
        raise argparse.ArgumentTypeError(f"{text}: must be a positive number of seconds")
    return value
