"""A function run in a forked copy of this process while the caller goes on: the second core's share of a run.

``facelift run`` is one Python process, and most of it holds the interpreter (imports, numba's
dispatch, the numpy glue of every stage): on a 2-core machine one core idles through the surgery
and the report.  :func:`fork_call` hands a pure function to a child made by ``os.fork`` (the child
shares the parent's memory copy-on-write: no pickling of the arguments, no imports, no numba cache
loads) and returns a :class:`Forked`; :meth:`Forked.result` reads the pickled return value back.

The rules that keep it safe (POSIX ``fork`` in a process with threads):

- the child touches no stdio (another thread may have held a stream's lock at the fork): its
  warnings are recorded and re-issued by the parent, in the parent's filters;
- it leaves by ``os._exit`` (no atexit handlers, no flush of buffers copied from the parent);
- whatever goes wrong in the child (an exception, a crash, a signal, no answer within
  :data:`RESULT_TIMEOUT_S` of being asked), :meth:`Forked.result` runs the function itself, in the parent: the caller sees the serial run's result, warnings and
  errors exactly, only later;
- :meth:`Forked.cancel` (and a ``with`` block left by an exception) kills and reaps the child.

Whether it pays is the machine's business: :func:`spare_core` says whether a second core is
likely idle (measured in ``benchmarks/results/speed.md``, "Issue 12, the run, second pass": at a
load average of about 1 on 2 cores forking saved 0.5-1 s of a 4-5 s run; with no core free it
costs the fork and the copy-on-write faults).
"""

from __future__ import annotations

import os
import pickle
import select
import signal
import time
import warnings

__all__ = ["RESULT_TIMEOUT_S", "Forked", "fork_call", "spare_core", "usable_cpus"]

#: how long :meth:`Forked.result` waits for the child once asked (seconds): a child that has not answered by
#: then is taken to be stuck (a lock another thread of the parent held at the fork) and is killed, and the
#: function runs in the parent.  The work handed to children (the report's photo figures, the rig and the
#: viewer) takes about a second on the demo.
RESULT_TIMEOUT_S = 120.0


def usable_cpus() -> int:
    """The CPUs this process may run on (its affinity mask where the OS has one)."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def spare_core(*, load: float | None = None, cpus: int | None = None) -> bool:
    """Whether a forked child would likely find an idle core: ``fork`` exists, 2 or more usable CPUs,
    and the 1-minute load average (``load``, default ``os.getloadavg()``) below ``cpus - 0.5``."""
    if not hasattr(os, "fork"):
        return False
    cpus = usable_cpus() if cpus is None else int(cpus)
    if cpus < 2:
        return False
    if load is None:
        try:
            load = os.getloadavg()[0]
        except (AttributeError, OSError):
            return False
    return load < cpus - 0.5


class Forked:
    """The handle of :func:`fork_call`: :meth:`result` (once), :meth:`cancel`; a context manager that
    cancels on the way out of an exception."""

    def __init__(self, fn, args, kwargs, pid: int | None, fd: int | None):
        self._call = (fn, args, kwargs)
        self.pid, self._fd = pid, fd
        self._owner = os.getpid()  # (a copy of this handle in another forked child must not touch the child)
        self._done = False
        #: how the value was got: "child", or "parent" (no child, or it failed: the function ran here)
        self.source = None

    def result(self):
        """The function's return value (its warnings re-issued here); runs it here if the child failed."""
        if self._done:
            raise RuntimeError("Forked.result() called twice")
        self._done = True
        got = self._collect()
        fn, args, kwargs = self._call
        self._call = None
        if got is None:
            self.source = "parent"
            return fn(*args, **kwargs)
        value, recorded = got
        self.source = "child"
        for w in recorded:
            warnings.warn_explicit(w[0], w[1], w[2], w[3])
        return value

    def _collect(self):
        """``(value, warnings)`` from the child, or None when there is none or it did not finish well."""
        if self.pid is None:
            return None
        chunks = []
        finished = False
        deadline = time.monotonic() + RESULT_TIMEOUT_S
        poller = select.poll()
        poller.register(self._fd, select.POLLIN | select.POLLHUP)
        try:
            while True:
                left = deadline - time.monotonic()
                if left <= 0 or not poller.poll(max(1, int(left * 1000))):
                    break  # stuck (e.g. a lock another thread held at the fork): the parent does the work
                b = os.read(self._fd, 1 << 20)
                if not b:
                    finished = True
                    break
                chunks.append(b)
        finally:  # also on an exception here (Ctrl-C): a child not finished is killed, never waited for
            os.close(self._fd)
            if not finished:
                try:
                    os.kill(self.pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
            _, status = os.waitpid(self.pid, 0)
            self.pid = None
        if not finished or status != 0 or not chunks:
            return None
        try:
            ok, value, recorded = pickle.loads(b"".join(chunks))
        except Exception:
            return None
        return (value, recorded) if ok else None

    def cancel(self) -> None:
        """Kill and reap the child (nothing is returned; :meth:`result` may not be called after)."""
        self._done = True
        self._call = None
        if self.pid is not None and self._owner == os.getpid():
            try:
                os.kill(self.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            os.close(self._fd)
            os.waitpid(self.pid, 0)
            self.pid = None

    def __del__(self):  # a handle dropped unused: its child is not left blocked on a full pipe
        if getattr(self, "pid", None) is not None and getattr(self, "_owner", None) == os.getpid():
            try:
                self.cancel()
            except OSError:
                pass

    def __enter__(self):
        return self

    def __exit__(self, et, ev, tb):
        if et is not None or not self._done:
            self.cancel()
        return False


def fork_call(fn, *args, background: bool = True, nice: int = 0, **kwargs) -> Forked:
    """Start ``fn(*args, **kwargs)`` in a forked child (``background`` and ``os.fork`` there), return its handle.

    ``fn`` must be pure as seen from the parent: it may write files of its own, but what it changes in
    memory stays in the child; its return value must pickle.  Without ``background`` (or without
    ``fork``), :meth:`Forked.result` simply calls it.  ``nice``: the child's niceness increment
    (``os.nice``), for work wanted later than the parent's own threads' (it then runs in their gaps).
    """
    if not background or not hasattr(os, "fork"):
        return Forked(fn, args, kwargs, None, None)
    r, w = os.pipe()
    with warnings.catch_warnings():  # Python >= 3.12 warns of fork() with threads running: the rules above are why
        warnings.filterwarnings("ignore", message=r".*fork\(\) may lead to deadlocks", category=DeprecationWarning)
        pid = os.fork()
    if pid == 0:  # the child
        code = 1
        try:
            os.close(r)
            if nice:
                os.nice(nice)
            try:
                with warnings.catch_warnings(record=True) as rec:
                    warnings.simplefilter("always")
                    value = fn(*args, **kwargs)
                recorded = [(x.message, x.category, x.filename, x.lineno) for x in rec]
                data = pickle.dumps((True, value, recorded), protocol=pickle.HIGHEST_PROTOCOL)
            except BaseException:  # the parent runs it again and meets the error itself
                data = pickle.dumps((False, None, []))
            view = memoryview(data)
            while view:
                view = view[os.write(w, view):]
            code = 0
        finally:
            os._exit(code)
    os.close(w)
    return Forked(fn, args, kwargs, pid, r)
