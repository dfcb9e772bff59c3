"""numba's compiled kernels loaded from its on-disk cache without the compiler's set-up (issue 12).

facelift's kernels are ``@numba.njit(cache=True)``: after the first run each is machine code in numba's
cache, and a run only loads it (:meth:`numba.core.caching.Cache.load_overload`).  numba 0.68 does two
things there that a load does not need (measured on the demo's 22 kernels, ``benchmarks/results/speed.md``,
twelfth pass, medians of 5 alternating fresh processes: 0.26 -> 0.13 s of CPU loaded alone, 0.30 -> 0.15 s
inside a whole ``facelift run``):

- it *refreshes the target context* first (``BaseContext.refresh``): imports numba's ~40 implementation
  modules (``numba.cpython.unicode``, ``numba.np.arraymath``, ...) and installs their ~250 typing and lowering
  registries, the work of *compiling* new code (numba's compiler refreshes again itself,
  ``numba.core.compiler.compile_extra``, so a kernel missing from the cache still compiles as before).  Only
  the runtime's initialisation (``rtsys.initialize``: the NRT's C helpers and its small LLVM module, which
  the machine code of array-allocating kernels links to) is needed to run cached code, and it is kept;
- every call into LLVM's C API (a load makes ~250 of them per kernel, walking the module's functions) fires
  two numba events through Python callbacks on llvmlite's lock (``numba.core.base._initialize_llvm_lock_event``),
  for the ``llvm_lock`` timer of the compile statistics.  During a load they are left out (a loaded kernel's
  ``llvm_lock`` time reads 0); llvmlite's lock itself is held for the whole load, so no other thread's LLVM
  calls see the callbacks missing.

The kernels' machine code, and so every result, is the same bit for bit (``tests/test_speed8.py``).  A numba
whose ``Cache.load_overload`` is not the one this was written against (another version) is left alone, as
is ``FACELIFT_NUMBA_LOADS=numba``.  ``facelift run`` installs it (:func:`facelift.cli.cmd_run`, like
:func:`facelift.allocator.tune_malloc`); ``import facelift`` does not patch numba behind a program's back.
"""

from __future__ import annotations

import os

__all__ = ["install", "installed"]

#: numba versions whose ``Cache.load_overload`` this replaces (read from their source: refresh, then
#: ``_load_overload`` inside ``_guard_against_spurious_io_errors``; the one installed here, measured)
NUMBA_VERSIONS = ("0.68",)

_state: bool | None = None


def installed() -> bool:
    """Whether :func:`install` is in force in this process."""
    return bool(_state)


def install(*, environ=None) -> bool:
    """Make numba's cached-kernel loads skip the compiler's set-up (module docstring); whether in force.

    Once per process (later calls return the first answer).  False, changing nothing: numba missing, a
    version not in :data:`NUMBA_VERSIONS`, its cache class not as expected, or ``FACELIFT_NUMBA_LOADS``
    set to ``numba`` (or ``0``, ``off``, ``no``).
    """
    global _state
    if _state is not None:
        return _state
    env = os.environ if environ is None else environ
    if str(env.get("FACELIFT_NUMBA_LOADS", "")).strip().lower() in ("numba", "0", "off", "no", "false"):
        _state = False
        return _state
    _state = _patch()
    return _state


def _patch() -> bool:
    try:
        import numba
        from llvmlite.binding import ffi
        from numba.core import caching
        from numba.core.runtime import nrt
    except ImportError:
        return False
    if ".".join(numba.__version__.split(".")[:2]) not in NUMBA_VERSIONS:
        return False
    cache_cls = caching.Cache
    original = cache_cls.__dict__.get("load_overload")
    lock = getattr(getattr(ffi, "lib", None), "_lock", None)
    if (original is None or not hasattr(cache_cls, "_load_overload")
            or not hasattr(cache_cls, "_guard_against_spurious_io_errors")
            or not hasattr(nrt, "rtsys") or not hasattr(lock, "_cblist") or not hasattr(lock, "_lock")):
        return False

    def load_overload(self, sig, target_context):
        """numba's ``Cache.load_overload`` without the context's refresh and the LLVM-lock events
        (:mod:`facelift.kernel_cache`)."""
        nrt.rtsys.initialize(target_context)  # the runtime the machine code links to (idempotent)
        with lock._lock:  # (re-entrant: this thread's LLVM calls go on; other threads' wait for the load)
            saved, lock._cblist = lock._cblist, []
            try:
                with self._guard_against_spurious_io_errors():
                    return self._load_overload(sig, target_context)
            finally:
                lock._cblist = saved

    load_overload.__wrapped__ = original
    cache_cls.load_overload = load_overload
    return True
