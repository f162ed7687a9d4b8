"""The helper process of jit.compile_ahead: python -m mavfleet.autopilot.compile_ahead MODULE:FUNCTION FOLDER.

Runs the function (which compiles jitted functions into the cache folder the parent's environment names),
then leaves a marker that it has run, and removes the parent's lock either way.
"""

from __future__ import annotations

import importlib
import sys
from pathlib import Path

from mavfleet.autopilot.jit import helper_files


def main(argv: list[str]) -> int:
    warm_up, folder = argv
    lock, done = helper_files(Path(folder), warm_up)
    try:
        module, function = warm_up.split(":")
        getattr(importlib.import_module(module), function)()
        done.touch()
        return 0
    finally:
        lock.unlink(missing_ok=True)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
