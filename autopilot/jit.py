"""Numba's `njit` for the loops that run at the control rate, with its cache in the user's cache folder.

The jitted functions are the only implementation: plain Python that numba compiles (NUMBA_DISABLE_JIT=1
runs them as Python, for a debugger or coverage). Compiled code is cached per user (XDG_CACHE_HOME,
~/.cache/mavfleet/numba/<stamp>), never in site-packages; MAVFLEET_NUMBA_CACHE overrides the folder.

numba drops a cached function when its own file changes, not when a function it calls from another file
does ("Cache invalidation fails to recognize changes in symbols defined in a different file", numba's
notes on caching): the cascade in control/inner_loop.py would fly an edited rate law from rate.py as it
was before the edit. So the folder is named by a hash of every source that jitted code is built from
(`source_stamp`): the autopilot's, and for a package of a higher floor that registers jitted code of its
own (`register_jit_sources`: the world's rigid bodies) the autopilot's and that package's. An edit
anywhere there compiles afresh, once. Folders of older sources stay behind (a few MB each); deleting
~/.cache/mavfleet/numba is always safe.
"""

from __future__ import annotations

import functools
import hashlib
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import numba
import numba.core.typing.templates

AUTOPILOT = Path(__file__).resolve().parent
_sources: list[Path] = [AUTOPILOT]  # the autopilot, then each package that registered jitted code of its own


def register_jit_sources(folder: Path) -> None:
    """Say that jitted functions under `folder` (a package of a higher floor: the world's rigid bodies) are
    built from its sources and the autopilot's: their cache folder is then named by both (cache_dir). Call it
    before the package's first jitted function is defined."""
    folder = Path(folder).resolve()
    if folder not in _sources:
        _sources.append(folder)


@functools.cache
def source_stamp(folders: tuple[Path, ...]) -> str:
    """A short hash of the names and contents of the Python files under these folders."""
    digest = hashlib.sha256()
    for folder in folders:
        for path in sorted(folder.rglob("*.py")):
            digest.update(path.relative_to(folder).as_posix().encode() + b"\0" + path.read_bytes())
    return digest.hexdigest()[:16]


def jit_sources(source_file: str | Path) -> tuple[Path, ...]:
    """The folders a jitted function defined in `source_file` is built from: the autopilot's, and the registered
    package it lies in."""
    where = Path(source_file).resolve()
    own = [f for f in _sources[1:] if where.is_relative_to(f)]
    return (AUTOPILOT, *own[:1])


def cache_dir(source_file: str | Path = __file__) -> str:
    """The cache folder of jitted functions defined in `source_file`: MAVFLEET_NUMBA_CACHE or NUMBA_CACHE_DIR when
    set, else ~/.cache/mavfleet/numba/<the stamp of jit_sources(source_file)>."""
    explicit = os.environ.get("MAVFLEET_NUMBA_CACHE") or os.environ.get("NUMBA_CACHE_DIR")
    if explicit:
        return explicit
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return str(base / "mavfleet" / "numba" / source_stamp(jit_sources(source_file)))


def _cached_njit(fn, **options):
    """numba.njit(cache=True) with fn's cache in cache_dir(fn's file): numba reads the folder when it decorates."""
    numba.config.CACHE_DIR = cache_dir(fn.__code__.co_filename)
    return numba.njit(cache=True, nogil=True, no_cfunc_wrapper=True, **options)(fn)


def jit(fn):
    """Compile fn in nopython mode on its first call (cached across runs); errors stay Python errors."""
    return _cached_njit(fn)


def jit_inline(fn):
    """jit, and inlined into jitted callers at numba's own level: a caller then compiles it as part of itself,
    not as a function of its own beside (one compile less on a cold cache for each such call)."""
    return _cached_njit(fn, inline="always")


def direct(fn):
    """fn, a jitted function, called past numba's dispatcher while it has been compiled for one signature
    only: numba then types each call's arguments no more, which is much of a small law's call.

    Past the dispatcher an argument is unboxed as the signature says. A float (or a tuple of floats) takes
    an int as the float it equals, which is what the dispatcher's compile for the int computes too; a list,
    or a tuple of another length, fails to unbox before any compiled code runs (TypeError). An int would take
    a float truncated: so a call with anything but an int where the signature has one goes through the
    dispatcher, and a signature with an int inside a tuple is not called past it. After such a call fn is
    called through the dispatcher, which compiles fn for each new set of types. The arrays passed must keep
    their dtype and layout, which unboxing does not check: our own state arrays. Plain Python
    (NUMBA_DISABLE_JIT=1) is called as it is."""
    entry = None  # the compiled code, once fn has been compiled and may be called past the dispatcher
    int_args: tuple[int, ...] = ()  # the positions the signature has an int at
    first = True

    @functools.wraps(fn)
    def direct_call(*args):
        nonlocal entry, int_args, first
        if entry is not None:
            for i in int_args:
                if type(args[i]) is not int:
                    break
            else:
                try:
                    return entry(*args)
                except TypeError:  # an argument did not unbox
                    pass
            entry = None
            return fn(*args)
        out = fn(*args)
        if first:
            first = False
            entry, int_args = _entry_point(fn)
        return out

    return direct_call


# a helper whose lock is older than this is taken for dead (killed before it could remove it)
STALE_LOCK_S = 120.0


def compile_ahead(warm_up: str) -> None:
    """Have a helper process run `warm_up` ("package.module:function", a function that calls jitted functions
    with the argument types of a flight) unless this cache folder has had it run; return at once.

    On a cold cache the helper compiles on another core what this process needs only later, and caches it:
    the process loads it then instead of compiling (numba writes a cache entry to a temporary file and renames
    it, so a half-written one is never read). Called before the helper is done, the function compiles here as
    without a helper. One helper a folder at a time (a lock file); a marker file says it has run."""
    if numba.config.DISABLE_JIT:
        return
    folder = Path(cache_dir())  # the autopilot's laws, which a warm-up compiles
    lock, done = helper_files(folder, warm_up)
    try:
        if done.exists():
            return
        folder.mkdir(parents=True, exist_ok=True)
        if lock.exists() and time.time() - lock.stat().st_mtime > STALE_LOCK_S:
            lock.unlink(missing_ok=True)
        os.close(os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY))
    except FileExistsError:
        return  # another process's helper is at it
    except OSError:
        return  # no cache folder to write to: numba compiles here, uncached, as it would without a helper
    try:
        helper = subprocess.Popen([sys.executable, "-m", "mavfleet.autopilot.compile_ahead", warm_up, str(folder)],
                                  stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                  start_new_session=True)  # fmt: skip
    except OSError:
        lock.unlink(missing_ok=True)
        return
    # reaped when it exits, not left a zombie until this process's next subprocess (the thread waits in waitpid)
    threading.Thread(target=helper.wait, name="compile-ahead reaper", daemon=True).start()


def helper_files(folder: Path, warm_up: str) -> tuple[Path, Path]:
    """The lock a compile_ahead helper holds while it runs `warm_up`, and the marker it leaves when done. Both are
    named by where this package is too: numba keeps its entries per source file path, so another install of the
    same sources, which shares the cache folder, has compiled nothing for this one."""
    where = hashlib.sha256(str(Path(__file__).resolve().parent).encode()).hexdigest()[:12]
    name = f"{warm_up.replace(':', '.')}.{where}"
    return folder / f"{name}.lock", folder / f"{name}.done"


def _entry_point(fn) -> tuple:
    """fn's compiled code and the positions of its int arguments, when fn has one signature and it has no int
    inside a tuple; else (None, ())."""
    overloads = getattr(fn, "overloads", None)
    if not overloads or len(overloads) != 1:
        return None, ()
    ((signature, compiled),) = overloads.items()
    int_args = tuple(i for i, t in enumerate(signature) if isinstance(t, numba.types.Integer))
    if any(isinstance(t, numba.types.BaseTuple) and _has_int(t) for t in signature):
        return None, ()
    return compiled.entry_point, int_args


def _has_int(t) -> bool:
    if isinstance(t, numba.types.BaseTuple):
        return any(_has_int(e) for e in t)
    return isinstance(t, numba.types.Integer)


def jittable(fn):
    """Leave fn plain Python for Python callers, and let jitted code call it compiled (inlined by LLVM).

    Jitted code types fn as `fn.compiled`, a jitted function of its own, so each signature is compiled once
    for all its callers (a numba overload is compiled again for each caller that calls it), which keeps a cold
    cache's compile short (`python -m mavfleet.tools.bench.paper` measures it).
    It has no Python wrapper (only compiled code calls it) and no cache entry of its own: the jitted callers
    it is linked into are cached whole, so a warm run compiles nothing."""
    fn.compiled = numba.njit(nogil=True, no_cpython_wrapper=True, no_cfunc_wrapper=True)(fn)  # typed by a weakref
    numba.core.typing.templates.infer_global(fn, numba.types.Dispatcher(fn.compiled))
    return fn
