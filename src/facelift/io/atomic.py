"""Atomic output: a failed or killed run never leaves a half-written result, nor destroys anything.

Files are written to a temporary name beside the target and renamed over it.
Result folders (``facelift run``, ``synth``, ``template export``, ``eval``)
go through :func:`staged_dir`, which is safe by construction:

* **Only facelift outputs are replaced.**  Every output folder holds a marker
  file :data:`MARKER` (``.facelift-output``: format, version and command).
  OUTDIR may be a new path, an empty folder, or a folder holding the marker;
  anything else (a file, a symbolic link, a foreign folder, the current
  folder or one of its ancestors, a folder holding an input of the run) is
  refused with :class:`~facelift.errors.OutputError` (exit code 2) by
  :func:`check_output_dir`, which commands call before any work.
* **One atomic step.**  The result is written into ``OUTROOT/.facelift-tmp-
  PID-XXXX/`` and then swapped with OUTDIR by ``renameat2(RENAME_EXCHANGE)``
  (Linux >= 3.15, through ctypes), so at no instant is OUTDIR missing or
  mixed; a new OUTDIR appears by ``renameat2(RENAME_NOREPLACE)``.  Where the
  call is unavailable (another OS, a file system without it) the fallback is
  a journal naming OUTDIR, then two renames (OUTDIR -> ``.facelift-old-PID-
  XXXX``, staged -> OUTDIR): a kill between them leaves OUTDIR missing for an
  instant, and the next run puts the old result back.
* **Leftovers are cleaned.**  A killed run leaves a ``.facelift-tmp-PID-*`` or
  ``.facelift-old-PID-*`` folder; the next run writing into the same parent
  removes those whose PID is dead (and restores an old result whose OUTDIR is
  missing).

Fault injection for tests: ``FACELIFT_FAULT=STEP`` ends the process with
``os._exit(99)`` at a named step (``staged``, ``written``, ``swap``,
``swapped``; fallback only: ``journal``, ``between``), ``FACELIFT_FAULT=STEP:raise`` raises instead;
``FACELIFT_NO_RENAMEAT2=1`` forces the fallback.
"""

from __future__ import annotations

import ctypes
import errno
import json
import os
import shutil
import sys
import tempfile
from contextlib import contextmanager
from pathlib import Path

from facelift.errors import OutputError

__all__ = ["atomic_write_bytes", "atomic_write_text", "atomic_write_json", "staged_dir", "to_jsonable",
           "check_output_dir", "check_path", "clean_leftovers", "MARKER", "FAULT_EXIT"]

#: the marker file every facelift output folder holds
MARKER = ".facelift-output"
TMP_PREFIX = ".facelift-tmp-"
OLD_PREFIX = ".facelift-old-"
#: exit status of a process killed by fault injection
FAULT_EXIT = 99
#: limits of Linux (and most Unix) file systems
NAME_MAX = 255
PATH_MAX = 4096


def _umask() -> int:
    m = os.umask(0)
    os.umask(m)
    return m


def _fault(step: str) -> None:
    """Fault injection: die (or raise) at ``step`` when ``FACELIFT_FAULT`` names it."""
    spec = os.environ.get("FACELIFT_FAULT")
    if not spec:
        return
    name, _, how = spec.partition(":")
    if name != step:
        return
    if how == "raise":
        raise RuntimeError(f"fault injected at step '{step}'")
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(FAULT_EXIT)


def atomic_write_bytes(path, data: bytes) -> Path:
    """Write ``data`` to a temporary file beside ``path`` then rename it over ``path``.

    The file's data reach the disk (``fsync``) before it is renamed; inside a :func:`staged_dir` of this
    process, before the staged folder is swapped in instead, on the folder's own thread while the run goes on
    (:class:`_Syncer`): nothing of the folder is visible before every file it holds is on disk, as before.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name[:200]}.", suffix=".tmp", dir=path.parent)
    os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; give the file ordinary permissions
    syncer = _syncer_of(path)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            if syncer is None:
                os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    if syncer is not None:
        syncer.add(path)
    return path


class _Syncer:
    """The ``fsync`` of the files :func:`atomic_write_bytes` writes into one staged folder, on a thread of their
    own (``fsync`` waits for the disk without the interpreter's lock): the run renders its figures meanwhile
    instead of waiting for each file (about 15 ms each, 0.15 s of a ``facelift run`` with its report, measured).
    :meth:`finish` waits for them all (and raises the first error) before the folder is swapped in.

    Only the process that made it uses it: a forked child writing into the folder (the rig and the viewer)
    syncs its files itself, and never touches the parent's thread or its locks.
    """

    def __init__(self, root: Path):
        self.root = os.path.abspath(root)
        self.pid = os.getpid()
        self._pool = None
        self._jobs = []

    def owns(self, path: Path) -> bool:
        d = os.path.dirname(os.path.abspath(path))
        return os.getpid() == self.pid and (d == self.root or d.startswith(self.root + os.sep))

    def add(self, path: Path) -> None:
        if self._pool is None:
            from concurrent.futures import ThreadPoolExecutor

            self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="facelift-fsync")
        self._jobs.append(self._pool.submit(_fsync_file, os.fspath(path)))

    def finish(self, *, errors: bool = True) -> None:
        """Wait for every ``fsync``; the first error is raised (the folder is then not swapped in) unless not
        ``errors`` (the folder is being removed for another reason)."""
        jobs, self._jobs = self._jobs, []
        try:
            for j in jobs:
                e = j.exception()
                if e is not None and errors:
                    raise e
        finally:
            if self._pool is not None:
                self._pool.shutdown(wait=True)
                self._pool = None


#: the staged folders of this process being written (:func:`staged_dir`), innermost last
_SYNCERS: list[_Syncer] = []


def _syncer_of(path: Path) -> _Syncer | None:
    for s in reversed(_SYNCERS):
        if s.owns(path):
            return s
    return None


def _fsync_file(path: str) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def atomic_write_text(path, text: str) -> Path:
    return atomic_write_bytes(path, text.encode("utf-8"))


def to_jsonable(obj):
    """numpy scalars/arrays and Paths -> plain JSON types (recursively)."""
    import numpy as np

    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, (np.bool_,)):
        return bool(obj)
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.floating):
        f = float(obj)
        return f if np.isfinite(f) else None
    if isinstance(obj, float):
        return obj if obj == obj and obj not in (float("inf"), float("-inf")) else None
    if isinstance(obj, Path):
        return str(obj)
    return obj


def atomic_write_json(path, obj, *, indent: int = 2) -> Path:
    return atomic_write_text(path, json.dumps(to_jsonable(obj), indent=indent, sort_keys=False) + "\n")


# ---------------------------------------------------------------- paths

def check_path(path, label: str) -> None:
    """Raise :class:`OutputError` (an input error) if ``path`` is longer than the file system allows.

    ``label`` names the path in the message (``"case.json: body"``).
    """
    s = os.fsencode(os.fspath(path))
    if len(s) >= PATH_MAX:
        raise OutputError(f"{label}: the path is {len(s)} bytes long (the limit is {PATH_MAX - 1})")
    for part in s.split(b"/"):
        if len(part) > NAME_MAX:
            raise OutputError(f"{label}: a path component is {len(part)} bytes long (the limit is {NAME_MAX}): "
                              f"'{os.fsdecode(part[:40])}...'")


def _is_marked(d: Path) -> bool:
    m = d / MARKER
    return m.is_file() and not m.is_symlink()


def _is_legacy_result(d: Path) -> bool:
    """A result folder of facelift <= 0.2 (before the marker): a report.json that says so."""
    try:
        return json.loads((d / "report.json").read_text(encoding="utf-8")).get("facelift_report") == 1
    except (OSError, ValueError, AttributeError):
        return False


def check_output_dir(path, *, inputs=(), label: str = "output", accept_legacy: bool = False) -> Path:
    """Check that ``path`` may receive a facelift output folder; return it as an absolute path.

    The rules (each refusal is an :class:`OutputError`, exit code 2, raised
    before any work):

    * not empty, not longer than the file system allows;
    * not a symbolic link, not a file, not the current folder nor one of its
      ancestors, not ``/``;
    * a new path, an empty folder, or a folder holding :data:`MARKER`
      (``accept_legacy``: also a pre-marker result folder with a report.json);
    * neither ``path`` nor a folder inside it may be or hold one of ``inputs``
      (resolved through symbolic links): the marker does not override this;
    * its nearest existing ancestor is a writable folder.

    Parameters
    ----------
    inputs : paths the run reads (the case file, its body, photos, template);
        ``(label, path)`` pairs name them in the message.
    """
    raw = os.fspath(path)
    if not str(raw).strip():
        raise OutputError(f"{label}: empty output path")
    check_path(raw, f"{label} '{str(raw)[:60]}'")
    p = Path(os.path.abspath(raw))  # lexical; the parent is resolved below
    shown = str(raw)
    if Path(raw).name in ("", ".", ".."):
        p = Path(raw).resolve()
    try:
        parent = p.parent.resolve()
    except (OSError, RuntimeError) as e:
        raise OutputError(f"{label} '{shown}': cannot resolve its folder ({e})") from None
    final = parent / p.name if p.name else parent
    if os.path.islink(final):
        raise OutputError(f"{label} '{shown}': is a symbolic link (to '{os.readlink(final)}'); give the folder itself")
    cwd = Path.cwd().resolve()
    if final == cwd or final in cwd.parents or final == Path(final.anchor):
        raise OutputError(f"{label} '{shown}': is the current folder or holds it; facelift replaces OUTDIR as a whole, "
                          "so give a new folder (e.g. -o out)")
    if final.exists() and not final.is_dir():
        raise OutputError(f"{label} '{shown}': is a file, not a folder; refusing to replace it")
    for item in inputs:
        what, ip = item if isinstance(item, tuple) else ("input", item)
        if ip is None:
            continue
        try:
            r = Path(ip).resolve()
        except (OSError, RuntimeError):
            continue
        if r == final or final in r.parents:
            raise OutputError(f"{label} '{shown}': holds {what} '{ip}'; the result would replace it, write it elsewhere")
    if final.is_dir():
        try:
            empty = not any(final.iterdir())
        except OSError as e:
            raise OutputError(f"{label} '{shown}': cannot list the folder ({e.strerror})") from None
        if not (empty or _is_marked(final) or (accept_legacy and _is_legacy_result(final))):
            raise OutputError(f"{label} '{shown}': exists, is not empty and holds no {MARKER} (not a facelift output); "
                              "refusing to replace it: give a new folder")
    anc = final.parent
    while not anc.exists() and anc != anc.parent:
        anc = anc.parent
    if not anc.is_dir():
        raise OutputError(f"{label} '{shown}': '{anc}' is a file, not a folder")
    if not os.access(anc, os.W_OK | os.X_OK):
        raise OutputError(f"{label} '{shown}': the folder '{anc}' is not writable")
    return final


# ---------------------------------------------------------------- renames

_AT_FDCWD = -100
_RENAME_NOREPLACE = 1
_RENAME_EXCHANGE = 2
_libc = None


def _renameat2(src: Path, dst: Path, flags: int) -> bool:
    """``renameat2(src, dst, flags)``; False if the OS or file system lacks it (then fall back)."""
    global _libc
    if os.environ.get("FACELIFT_NO_RENAMEAT2") or not sys.platform.startswith("linux"):
        return False
    if _libc is None:
        try:
            _libc = ctypes.CDLL(None, use_errno=True)
        except OSError:
            _libc = False
    fn = getattr(_libc, "renameat2", None) if _libc else None
    if fn is None:
        return False
    fn.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    fn.restype = ctypes.c_int
    if fn(_AT_FDCWD, os.fsencode(src), _AT_FDCWD, os.fsencode(dst), flags) == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.EINVAL, errno.ENOSYS, errno.ENOTSUP, errno.EOPNOTSUPP):
        return False
    raise OSError(err, os.strerror(err), str(dst))


def _fsync_dir(d: Path) -> None:
    try:
        fd = os.open(d, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    except OSError:
        return True
    return True


def clean_leftovers(parent) -> list[Path]:
    """Remove the staging and old folders of dead facelift runs in ``parent``; return what was removed.

    A leftover is a folder named ``.facelift-tmp-PID-*`` (a partial result,
    or after the swap the replaced one) or ``.facelift-old-PID-*`` (fallback
    renames only; it holds the marker and the name of its target) whose PID
    is no longer alive.  An old result whose target is missing (the kill
    fell between the fallback's two renames) is put back instead of removed.
    Folders of live runs, and anything not named so, are never touched.
    """
    parent = Path(parent)
    done = []
    try:
        entries = list(os.scandir(parent))
    except OSError:
        return done
    for e in entries:
        if not (e.name.startswith(TMP_PREFIX) or e.name.startswith(OLD_PREFIX)):
            continue
        if e.is_symlink() or not e.is_dir():
            continue
        rest = e.name[len(TMP_PREFIX if e.name.startswith(TMP_PREFIX) else OLD_PREFIX):]
        try:
            pid = int(rest.split("-", 1)[0])
        except ValueError:
            continue
        if pid == os.getpid() or _pid_alive(pid):
            continue
        d = Path(e.path)
        if e.name.startswith(OLD_PREFIX):
            journal = parent / (e.name + _JOURNAL)
            target = _journal_target(journal)
            if target and not os.path.lexists(parent / target) and _is_marked(d):
                os.rename(d, parent / target)  # the kill fell between the fallback's two renames
            else:
                shutil.rmtree(d, ignore_errors=True)
            _unlink(journal)
            done.append(d)
            continue
        shutil.rmtree(d, ignore_errors=True)
        done.append(d)
    for e in entries:  # journals whose run died before its first rename
        if e.name.startswith(OLD_PREFIX) and e.name.endswith(_JOURNAL) and os.path.exists(e.path):
            try:
                pid = int(e.name[len(OLD_PREFIX):].split("-", 1)[0])
            except ValueError:
                continue
            if pid != os.getpid() and not _pid_alive(pid) and not os.path.lexists(e.path[: -len(_JOURNAL)]):
                _unlink(Path(e.path))
                done.append(Path(e.path))
    return done


_JOURNAL = ".target"


def _journal_target(journal: Path) -> str | None:
    try:
        name = journal.read_text(encoding="utf-8").strip()
    except OSError:
        return None
    return name if name and "/" not in name and name not in (".", "..") else None


def _unlink(p: Path) -> None:
    try:
        os.unlink(p)
    except OSError:
        pass


def _marker_text(command: str | None) -> str:
    from facelift import __version__

    return json.dumps({"facelift_output": 1, "version": __version__, "command": command or "facelift"}) + "\n"


def _swap_in(tmp: Path, final: Path, *, accept_legacy: bool) -> None:
    """Make ``tmp`` appear as ``final`` in one rename; remove what ``final`` held."""
    for _attempt in range(3):
        if not os.path.lexists(final):
            _fault("swap")
            try:
                if _renameat2(tmp, final, _RENAME_NOREPLACE):
                    return
            except FileExistsError:
                continue  # another run made it in the meantime: replace it
            except OSError as e:
                if e.errno != errno.EEXIST:
                    raise
                continue
            os.rename(tmp, final)  # fallback: atomic too (replaces at most an empty folder)
            return
        if os.path.islink(final) or not final.is_dir() or not (
                _is_marked(final) or (accept_legacy and _is_legacy_result(final)) or not any(final.iterdir())):
            raise OutputError(f"output '{final}': changed while facelift ran and is no longer a facelift output; "
                              "the new result was discarded")
        _fault("swap")
        if _renameat2(tmp, final, _RENAME_EXCHANGE):
            _fault("swapped")
            _fsync_dir(final.parent)
            shutil.rmtree(tmp, ignore_errors=True)  # tmp now holds the previous result
            return
        # fallback: two renames; a journal beside them names the target first, so
        # that a kill between them can be undone by the next run
        fd, journal = tempfile.mkstemp(prefix=f"{OLD_PREFIX}{os.getpid()}-", suffix=_JOURNAL, dir=final.parent)
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(final.name + "\n")
            f.flush()
            os.fsync(f.fileno())
        old = Path(journal[: -len(_JOURNAL)])
        _fault("journal")
        os.rename(final, old)
        _fault("between")
        os.rename(tmp, final)
        _fault("swapped")
        shutil.rmtree(old, ignore_errors=True)
        os.unlink(journal)
        return
    raise OutputError(f"output '{final}': other runs keep replacing it; the new result was discarded")


@contextmanager
def staged_dir(final, *, command: str | None = None, inputs=(), accept_legacy: bool = False):
    """Yield an empty staging folder beside ``final``; on success it becomes ``final`` in one rename.

    ``final`` is checked by :func:`check_output_dir` (with ``inputs``); the
    staging folder receives the marker (naming ``command``) just before the
    swap.  On an exception the staging folder is removed and ``final`` is
    untouched; after a kill the next run removes it (:func:`clean_leftovers`).
    """
    final = check_output_dir(final, inputs=inputs, accept_legacy=accept_legacy)
    final.parent.mkdir(parents=True, exist_ok=True)
    clean_leftovers(final.parent)
    tmp = Path(tempfile.mkdtemp(prefix=f"{TMP_PREFIX}{os.getpid()}-", dir=final.parent))
    os.chmod(tmp, 0o777 & ~_umask())
    syncer = _Syncer(tmp)
    _SYNCERS.append(syncer)
    try:
        try:
            _fault("staged")
            yield tmp
            _fault("written")
            atomic_write_text(tmp / MARKER, _marker_text(command))
        except BaseException:
            _SYNCERS.remove(syncer)
            syncer.finish(errors=False)
            raise
        _SYNCERS.remove(syncer)
        syncer.finish()  # every file on disk (or its error raised) before the folder is swapped in
        _fsync_dir(tmp)
        _swap_in(tmp, final, accept_legacy=accept_legacy)
        _fsync_dir(final.parent)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)  # the new result, or after the swap the old one
        raise
