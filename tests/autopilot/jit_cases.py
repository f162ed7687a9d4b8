"""For the tests that compare a compiled law with its Python: one snippet of cases, run compiled and as plain
Python (NUMBA_DISABLE_JIT=1), each in a process of its own."""

import json
import os
import subprocess
import sys


def compiled_and_python(code: str) -> tuple[list, list]:
    """What the code prints as JSON, run with numba's JIT and without it."""
    return _run(code, {}), _run(code, {"NUMBA_DISABLE_JIT": "1"})


def _run(code: str, env: dict) -> list:
    out = subprocess.run([sys.executable, "-c", code], env={**os.environ, **env}, capture_output=True, text=True,
                         check=True)  # fmt: skip
    return json.loads(out.stdout)
