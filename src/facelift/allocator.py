"""glibc's ``malloc`` told to keep the memory a run frees for its next arrays (issue 12).

glibc serves every allocation above its mmap threshold (128 kB, raised dynamically up to 32 MB) with a
fresh ``mmap`` and gives it back with ``munmap`` when freed, and trims the heap's top beyond 128 kB.  A
run allocates and frees arrays of the body's size hundreds of times (``V[F]`` gathers, masks, sorts):
each new one is new pages, and every first touch of a page is a page fault in which the kernel zeroes
it; on this machine's virtual machine the faults cost as much as the arithmetic (1.14M triangles: 89k
minor faults, 1.6-3.6 s of system time in a surgery of 4-6 s; ``benchmarks/results/speed.md``, eleventh
pass).  With the thresholds raised (:func:`tune_malloc`, ``mallopt(3)``) freed blocks stay in the heap
and the next array reuses pages already mapped: the same computation, the same bytes, fewer faults.

The price: a one-shot process's freed memory is not handed back to the system before it exits, and its peak
(the high-water mark) grows a little: at 1.14M triangles 760 -> 790 MB for ``run --no-report`` (the surgery
alone 590 -> 590 MB), on the demo about 10 MB (:data:`MMAP_THRESHOLD`).  So it is ``facelift run``'s choice
(its own process: :func:`facelift.cli.cmd_run`) and the benchmarks', not the library's: ``import facelift``
changes nothing, nor do the long-lived servers of ``annotate`` and ``view``.  ``FACELIFT_MALLOC=default`` (or ``0``) keeps glibc's defaults; other C libraries are left alone.
"""

from __future__ import annotations

import os
import sys

__all__ = ["MMAP_THRESHOLD", "TRIM_THRESHOLD", "TOP_PAD", "tune_malloc"]

#: allocations below this many bytes come from the heap, not a fresh ``mmap`` (glibc: 128 kB, dynamic to 32 MB).
#: Measured on ``facelift run --no-report`` at 1.14M triangles (minor faults, peak resident memory): glibc's
#: defaults 130-139k, 760 MB; 64 MB 119k, 814 MB; 256 MB 109k, 788-792 MB; 1 GB 102k, 889-891 MB
MMAP_THRESHOLD = 256 << 20
#: free memory at the heap's top kept up to this many bytes before it is given back (glibc: 128 kB)
TRIM_THRESHOLD = 256 << 20
#: extra bytes asked of the system each time the heap grows (glibc: 128 kB): fewer ``brk`` calls
TOP_PAD = 64 << 20

# mallopt(3) parameter numbers (glibc's malloc.h)
_M_TRIM_THRESHOLD, _M_TOP_PAD, _M_MMAP_THRESHOLD = -1, -2, -3

_done: bool | None = None


def tune_malloc(*, environ=None) -> bool:
    """Raise glibc's mmap and trim thresholds (:data:`MMAP_THRESHOLD`, :data:`TRIM_THRESHOLD`, :data:`TOP_PAD`)
    for this process; whether they are now in force.

    Once per process (later calls return the first answer).  False, changing nothing: on a C library other
    than glibc, without ``ctypes``, or with ``FACELIFT_MALLOC`` set to ``default``, ``0``, ``off`` or ``no``.
    """
    global _done
    if _done is not None:
        return _done
    env = os.environ if environ is None else environ
    if str(env.get("FACELIFT_MALLOC", "")).strip().lower() in ("default", "0", "off", "no", "false"):
        _done = False
        return _done
    _done = _set_thresholds()
    return _done


def _set_thresholds() -> bool:
    if not sys.platform.startswith("linux"):
        return False
    try:
        import ctypes

        libc = ctypes.CDLL(None)
        libc.gnu_get_libc_version  # noqa: B018  (glibc only: musl's mallopt does nothing)
        mallopt = libc.mallopt
    except (ImportError, OSError, AttributeError):
        return False
    mallopt.argtypes = (ctypes.c_int, ctypes.c_int)
    mallopt.restype = ctypes.c_int
    ok = True
    for param, value in ((_M_MMAP_THRESHOLD, MMAP_THRESHOLD), (_M_TRIM_THRESHOLD, TRIM_THRESHOLD),
                         (_M_TOP_PAD, TOP_PAD)):
        ok = mallopt(param, value) == 1 and ok
    return ok
