"""The shared leaf: frames and geodesy, MCAP schemas, the recorder, readers and analysis.

Every other floor imports from here, so importing it stays cheap: the MCAP library loads only
when the recorder or a reader is used (the flight software needs geodesy, never mcap).
"""

from __future__ import annotations

import importlib
from typing import Any

_LAZY = {
    "McapRecorder": "mavfleet.logs.recorder",
    "read_messages": "mavfleet.logs.reader",
    "read_recorded": "mavfleet.logs.reader",
    "LogReader": "mavfleet.logs.reader",
}

__all__ = sorted(_LAZY)


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(module), name)
