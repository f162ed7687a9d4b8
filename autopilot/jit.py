"""Numba's `njit` for the loops that run at the control rate, with its cache in the user's cache folder.

The jitted functions are the only implementation: plain Python that numba compiles (NUMBA_DISABLE_JIT=1
runs them as Python, for a debugger or coverage). Compiled code is cached per user (XDG_CACHE_HOME,
~/.cache/mavfleet/numba), never in site-packages; MAVFLEET_NUMBA_CACHE overrides the folder.
"""

from __future__ import annotations

import functools
import os
from pathlib import Path


def _cache_dir() -> str:
    explicit = os.environ.get("MAVFLEET_NUMBA_CACHE")
    if explicit:
        return explicit
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return str(base / "mavfleet" / "numba")


os.environ.setdefault("NUMBA_CACHE_DIR", _cache_dir())

import numba  # noqa: E402 - the cache folder must be set before numba reads its configuration
import numba.extending  # noqa: E402

if not numba.config.CACHE_DIR:  # numba was imported before us: point it at our folder all the same
    numba.config.CACHE_DIR = _cache_dir()


def jit(fn):
    """Compile fn in nopython mode on its first call (cached across runs); errors stay Python errors."""
    return numba.njit(cache=True, nogil=True)(fn)


def jit_inline(fn):
    """jit, and inlined into jitted callers at numba's own level: a caller then compiles it as part of itself,
    not as a function of its own beside (one compile less on a cold cache for each such call)."""
    return numba.njit(cache=True, nogil=True, inline="always")(fn)


def jittable(fn):
    """Leave fn plain Python for Python callers, and let jitted code call it (compiled, inlined by LLVM)."""

    @functools.wraps(fn)
    def typer(*args):
        return fn

    numba.extending.overload(fn, jit_options={"cache": True})(typer)
    return fn
