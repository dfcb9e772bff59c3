"""Arrays derived from read-only data files, kept on disk between runs: each one-shot ``facelift run`` parses
the same MakeHuman files again otherwise (issue 12: the cost of a run that every run repeats).

An entry is one ``.npz`` (no pickles) named by its kind and the SHA-1 of what it was derived from: the
sources' bytes, the kind's format number and facelift's version (:func:`content_key`).  An edited source has
another key, so a stale entry is never read; an entry that cannot be read, is truncated or whose stored key
differs is rebuilt.  Entries are written atomically (:func:`facelift.io.atomic.atomic_write_bytes`: a
temporary file beside it, renamed over it), so a run killed while writing, or two runs writing at once,
leave either no entry or a whole one.  A folder that cannot be written costs the cache, never the run.

Where: ``FACELIFT_CACHE_DIR``, else ``$XDG_CACHE_HOME/facelift``, else ``~/.cache/facelift``.
``FACELIFT_NO_CACHE=1`` turns the disk cache off (each call builds afresh).

The same idea as the unmerged ``wip/template-cache`` branch (the template's mask cached by content hash);
that one saved 0.04 s of ``place``; the MakeHuman files the rig parses cost about 0.08 s of CPU a run
(``benchmarks/results/speed.md``, eleventh pass).

Example
-------
>>> import numpy as np, tempfile, os
>>> os.environ["FACELIFT_CACHE_DIR"] = tempfile.mkdtemp()
>>> got = cached_arrays("example", content_key(b"some source bytes", version=1), lambda: {"x": np.arange(3)})
>>> got["x"].tolist(), got["x"].flags.writeable
([0, 1, 2], False)
"""

from __future__ import annotations

import hashlib
import io
import os
from collections.abc import Callable
from pathlib import Path

import numpy as np

from facelift.io.atomic import atomic_write_bytes

__all__ = ["cache_dir", "cache_enabled", "content_key", "cache_path", "cached_arrays"]

#: the entry's own copy of its key (an entry renamed or copied by hand under another name is not trusted)
_KEY = "__facelift_cache_key__"


def cache_dir() -> Path:
    """``FACELIFT_CACHE_DIR``, ``$XDG_CACHE_HOME/facelift`` or ``~/.cache/facelift``."""
    d = os.environ.get("FACELIFT_CACHE_DIR")
    if d:
        return Path(d)
    xdg = os.environ.get("XDG_CACHE_HOME")
    return (Path(xdg) if xdg else Path.home() / ".cache") / "facelift"


def cache_enabled() -> bool:
    """False when ``FACELIFT_NO_CACHE`` is ``1``, ``true`` or ``yes``, or when there is no folder for it (no
    ``FACELIFT_CACHE_DIR``, ``XDG_CACHE_HOME`` nor home directory)."""
    if os.environ.get("FACELIFT_NO_CACHE", "").strip().lower() in ("1", "true", "yes"):
        return False
    try:
        cache_dir()
    except (RuntimeError, KeyError, OSError):  # (Path.home(): "Could not determine home directory")
        return False
    return True


def content_key(*sources: bytes | str, version: int, code=()) -> str:
    """SHA-1 (hex) of facelift's version, ``version`` (the kind's format number), the source files of the modules
    that build the entry (``code``: modules or functions; a change to the parser invalidates its entries even where
    nobody bumped ``version``, e.g. two branches sharing one cache folder), and each source's bytes (a ``str`` is
    encoded as UTF-8), each prefixed by its length (so that no two lists of sources collide)."""
    from facelift import __version__

    h = hashlib.sha1(f"facelift {__version__} cache format {int(version)}".encode())
    for obj in code:
        h.update(_module_bytes(obj))
    for s in sources:
        b = s.encode("utf-8") if isinstance(s, str) else bytes(s)
        h.update(len(b).to_bytes(8, "little"))
        h.update(b)
    return h.hexdigest()


def _module_bytes(obj) -> bytes:
    """The source file's bytes of module ``obj`` (or of the module defining function ``obj``); its name if unreadable."""
    import sys

    mod = obj if hasattr(obj, "__file__") and not callable(obj) else sys.modules.get(getattr(obj, "__module__", ""))
    path = getattr(mod, "__file__", None)
    try:
        return Path(path).read_bytes() if path else repr(obj).encode()
    except OSError:
        return repr(obj).encode()


def cache_path(kind: str, key: str) -> Path:
    """The entry of ``kind`` (a file-name-safe word) and ``key``."""
    return cache_dir() / f"{kind}-{key}.npz"


def _read(path: Path, key: str) -> dict[str, np.ndarray] | None:
    try:
        with np.load(path, allow_pickle=False) as z:
            if _KEY not in z.files or str(z[_KEY]) != key:
                return None
            return {n: z[n] for n in z.files if n != _KEY}
    except Exception:  # missing, truncated, not an npz, a pickle: built again
        return None


def _write(path: Path, key: str, arrays: dict[str, np.ndarray]) -> None:
    buf = io.BytesIO()
    np.savez(buf, **{_KEY: np.array(key)}, **arrays)
    try:
        atomic_write_bytes(path, buf.getvalue())
    except OSError:  # a read-only or full disk: the run goes on without the entry
        pass


def cached_arrays(kind: str, key: str, build: Callable[[], dict[str, np.ndarray]], *,
                  names=None) -> dict[str, np.ndarray]:
    """``{name: array}`` (read-only): the entry of ``kind`` and ``key`` if there is a good one, else ``build()``,
    stored for the next run.

    ``build`` returns plain arrays (numbers, booleans or fixed-width strings; no objects): what is stored is
    what a later call returns, value for value and dtype for dtype.  ``names``: the arrays an entry must hold
    (others, or some missing: not a good one, built again).
    """
    if cache_enabled():
        got = _read(cache_path(kind, key), key)
        if got is not None and names is not None and set(got) != set(names):
            got = None
        if got is None:
            got = {n: np.asarray(a) for n, a in build().items()}
            if any(a.dtype == object for a in got.values()):
                raise ValueError(f"cached_arrays: '{kind}' has an object array (not storable without pickles)")
            _write(cache_path(kind, key), key, got)
    else:
        got = {n: np.asarray(a) for n, a in build().items()}
    for a in got.values():
        a.setflags(write=False)
    return got
