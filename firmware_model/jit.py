"""One switch for compiling the firmware's step functions (and the plant's, which imports
this): numba's ``njit`` with its on-disk cache, or the plain function.

The firmware is written as functions over fixed-layout numpy arrays (named index
constants, no objects), which is the subset of Python numba compiles and the shape it
would have in C (a struct of doubles and ints).  ``NUMBA_DISABLE_JIT=1`` (numba's own
switch) makes ``njit`` return the function unchanged, so the very same source runs as
Python: that is the readable reference, and tests compare the two forms.

Not jitclass: a jitclass cannot be cached, so every process would recompile it (seconds).
Callers coerce arguments to float/int/bool before a call: a compiled function called
with new argument types compiles a new specialisation, which must never happen inside a
real-time loop.

Cache staleness: numba keys a cached function on its own file's time stamp only, so a
compiled caller would keep running an old copy of a callee edited in another file.
``njit`` therefore keeps, beside each function's cache index, a stamp of the files of
every compiled function it calls (found by name in its globals, recursively) and
flushes its cache when that stamp changed.

Where the cache lives: the user's cache directory, ``$XDG_CACHE_HOME/sma-hil/numba``
(default ``~/.cache/sma-hil/numba``), never beside the source: numba's own first choice,
``__pycache__`` in the package, would write into an installed package (site-packages)
whenever that is writable.  ``NUMBA_CACHE_DIR``, when the user sets it, wins.  When the
home is not writable, a directory of this user's own is used instead:
``$XDG_RUNTIME_DIR/sma-hil-numba`` or ``<$TMPDIR or /tmp>/sma-hil-numba-<uid>``.  Each
is created 0700 and used only if it is a real directory owned by the user with no group
or other permission bits, in a parent no other user can change.  A cache is code that
is loaded and run, so a directory another user could write into is never used; if none
can be had, the functions are compiled without a cache (a slower start) after a
one-line notice on stderr.
"""
from __future__ import annotations

import hashlib
import importlib
import os
import sys
import types

try:
    import numba
except ImportError:  # pragma: no cover - numba is a declared dependency
    numba = None


def _load_numba_without_scipy_blas() -> None:
    """Import numba's array library (which its first compile or cache load does anyway)
    with scipy's BLAS hidden.  At import, numba.np.arraymath probes for
    ``scipy.linalg.cython_blas``, which imports scipy.linalg and numpy.f2py: ~200 ms of
    every command's start-up, for a flag that only picks how a compiled np.correlate /
    np.convolve is computed (none here).  np.dot and np.linalg still find the BLAS when
    they compile: the probe is hidden only for this import."""
    if numba is None or "numba.np.arraymath" in sys.modules or "scipy.linalg" in sys.modules:
        return
    sys.modules["scipy.linalg.cython_blas"] = None       # import raises ImportError
    try:
        importlib.import_module("numba.np.arraymath")
    finally:
        del sys.modules["scipy.linalg.cython_blas"]


_FALLBACK = {"placed": False, "tried": False, "notice": False}


def safe_parent(path: str) -> bool:
    """Only this user (or root) can add, remove or rename entries of ``path``."""
    try:
        st = os.stat(path)
    except OSError:
        return False
    mode = st.st_mode & 0o7777
    return st.st_uid in (os.geteuid(), 0) and (not mode & 0o022 or bool(mode & 0o1000))


def own_dir(base: str, name: str) -> str | None:
    """``base/name``, created 0700 if missing, when it is a real directory of this user's
    with no group or other bits in a parent only this user (or root) can change; else
    None.  No ``stat`` module here: O_DIRECTORY | O_NOFOLLOW makes the open itself the
    "a real directory, not a link" check."""
    if not safe_parent(base):
        return None
    path = os.path.join(base, name)
    try:
        os.mkdir(path, 0o700)
    except FileExistsError:
        pass
    except OSError:
        return None
    try:
        fd = os.open(path, os.O_RDONLY | os.O_DIRECTORY | os.O_NOFOLLOW | os.O_CLOEXEC)
    except OSError:
        return None
    try:
        st = os.fstat(fd)
        return path if st.st_uid == os.geteuid() and not st.st_mode & 0o077 else None
    finally:
        os.close(fd)


def user_cache_dir() -> str | None:
    """``$XDG_CACHE_HOME/sma-hil/numba`` (default ``~/.cache``), this user's own, or None."""
    base = os.environ.get("XDG_CACHE_HOME") or ""
    if not os.path.isabs(base):
        home = os.path.expanduser("~")
        if not os.path.isabs(home):
            return None
        base = os.path.join(home, ".cache")
        try:
            os.makedirs(base, 0o700, exist_ok=True)
        except OSError:
            return None
    top = own_dir(base, "sma-hil")
    return None if top is None else own_dir(top, "numba")


def private_cache_dir() -> str | None:
    """A directory for numba's cache that only this user can write (created 0700) when
    the home has none, or None."""
    uid = os.geteuid()
    xdg = os.environ.get("XDG_RUNTIME_DIR")
    places = [(xdg, "sma-hil-numba")] if xdg and os.path.isabs(xdg) else []
    places.append((os.environ.get("TMPDIR") or "/tmp", f"sma-hil-numba-{uid}"))
    for base, name in places:
        path = own_dir(base, name)
        if path is not None:
            return path
    return None


def _place_cache() -> None:
    """Point numba's cache at this user's cache directory (once; NUMBA_CACHE_DIR set by
    the user wins)."""
    if _FALLBACK["placed"]:
        return
    _FALLBACK["placed"] = True
    if not numba.config.CACHE_DIR:
        place = user_cache_dir() or private_cache_dir()
        if place is not None:
            numba.config.CACHE_DIR = place


def _with_cache(fn, options):
    """``numba.njit(cache=True)``, or None when numba has no place for the cache."""
    try:
        return numba.njit(cache=True, **options)(fn)
    except RuntimeError as err:
        if "no locator available" not in str(err):
            raise
    return None


def _cached(fn):
    """``numba.njit(cache=True, ...)(fn)``; when numba finds no place for the cache, in
    :func:`private_cache_dir`, else uncached (once said on stderr)."""
    options = dict(nogil=True, _nrt=False)
    _place_cache()
    compiled = _with_cache(fn, options)
    if compiled is not None:
        return compiled
    if not _FALLBACK["tried"]:
        _FALLBACK["tried"] = True
        place = private_cache_dir()
        if place is not None:
            numba.config.CACHE_DIR = place
    if numba.config.CACHE_DIR:
        compiled = _with_cache(fn, options)
        if compiled is not None:
            return compiled
    if not _FALLBACK["notice"]:
        _FALLBACK["notice"] = True
        print("sma-hil: numba has nowhere to cache compiled code (the source tree, your home "
              "and a private temporary directory are not writable): compiling without a "
              "cache, a slower start", file=sys.stderr)
    return numba.njit(cache=False, **options)(fn)


def _enabled() -> bool:
    return numba is not None and not numba.config.DISABLE_JIT


def _deps(fn) -> frozenset[str]:
    """Source files of ``fn`` and of the compiled functions it calls, recursively: the
    names its code (and its nested code) uses that resolve, in its globals or in a module
    there, to something ``njit`` made; and this file (the compiler's options)."""
    out, codes = {fn.__code__.co_filename, __file__}, [fn.__code__]
    names: set[str] = set()
    while codes:
        code = codes.pop()
        names.update(code.co_names)
        codes.extend(c for c in code.co_consts if hasattr(c, "co_names"))
    for name in names:
        obj = fn.__globals__.get(name)
        if isinstance(obj, types.ModuleType):
            for attr in names:
                out |= getattr(getattr(obj, attr, None), "_jit_deps", frozenset())
        else:
            out |= getattr(obj, "_jit_deps", frozenset())
    return frozenset(out)


def _stamp(files) -> str:
    h = hashlib.sha1()
    for path in sorted(files):
        try:
            st = os.stat(path)
            h.update(f"{path}:{st.st_mtime_ns}:{st.st_size};".encode())
        except OSError:
            h.update(f"{path}:?;".encode())
    return h.hexdigest()


def _flush_if_stale(dispatcher, deps) -> None:
    cache = getattr(dispatcher, "_cache", None)
    path = getattr(getattr(cache, "_cache_file", None), "_index_path", None)
    if path is None:              # numba's internals moved: no check (and no harm)
        return
    stamp, side = _stamp(deps), path + ".deps"
    try:
        with open(side) as f:
            if f.read() == stamp:
                return
    except OSError:
        pass
    try:
        cache.flush()
        with open(side, "w") as f:
            f.write(stamp)
    except OSError:               # a read-only cache: numba itself does not write either
        pass


def njit(fn):
    """``numba.njit(cache=True, nogil=True, _nrt=False)`` or, without the compiler, ``fn``
    itself.

    ``_nrt=False``: compiled firmware and physics allocate nothing (their memory is fixed
    at construction, as on a microcontroller), so they need no reference counting of
    arrays either.  With it, numba increments and decrements an array's count (atomic,
    a few ns each) around calls and branches it cannot prove safe, per array and per
    call: measured, that was most of the cost of a KP commit (50-100 ns of 60-110).
    A function that does allocate fails to compile, saying so."""
    if not _enabled():
        return fn
    _load_numba_without_scipy_blas()
    deps = _deps(fn)
    dispatcher = _cached(fn)
    dispatcher._jit_deps = deps
    _flush_if_stale(dispatcher, deps)
    return dispatcher


def overload(stub):
    """``@overload(stub)`` on a factory ``(argument types) -> implementation``: compiled
    callers of the Python function ``stub`` run that implementation instead (numba's
    ``overload``), e.g. on a tuple of state arrays where Python passes an object.  Under
    ``NUMBA_DISABLE_JIT=1`` nothing is registered: Python callers always run ``stub``."""
    def register(factory):
        if _enabled():
            from numba.extending import overload as numba_overload
            numba_overload(stub, jit_options={"_nrt": False})(factory)
            stub._jit_deps = _deps(factory)
        return factory
    return register


def py(fn):
    """The Python form of a compiled function: for a caller in Python that runs it so
    often, on so little work, that a compiled call's dispatch (~0.3 us) costs more."""
    return getattr(fn, "py_func", fn)


def entry_point(fn, *args):
    """``fn(*args)`` once, then the machine code it ran, to be called without numba's
    per-call dispatch; ``fn`` itself when it is not compiled (or numba's internals moved).

    Why: a 1 kHz loop runs each compiled call after a millisecond asleep, on cold caches,
    where the dispatch (typing every argument, looking up the specialisation) costs more
    than the call's work.  One run of ``python -m hil.benchmarks.bridge_cost dispatch``, cold
    p50: report_in 16.0 -> 9.5 us, command_out 18.1 -> 10.6 us (hot: 0.39 -> 0.16 and
    0.60 -> 0.44 us).

    The entry point converts each argument to the type it was compiled for and checks
    nothing else: an array of another dtype or layout would be read as if it were the
    right one.  So callers pass it only arguments of the types given here: the same
    state arrays every call, scalars, and buffers checked by type (``type(x) is
    bytearray``) before the call.  ``args`` are used for one real call: give copies of
    state that must not change."""
    fn(*args)
    if not _enabled() or not hasattr(fn, "overloads"):
        return fn
    try:
        return fn.overloads[tuple(fn.typeof_pyval(a) for a in args)].entry_point
    except (AttributeError, KeyError, TypeError):
        return fn
