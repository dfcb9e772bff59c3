"""A staged folder's files are fsynced on their own thread, all of them before the folder is swapped in (issue 12)."""

import os
import threading

import pytest

from facelift.io import atomic


def _record_fsyncs(monkeypatch):
    seen = []  # (path, thread name, whether the folder was swapped in yet)
    swapped = []
    real_fsync, real_swap = os.fsync, atomic._swap_in

    def fsync(fd):
        try:
            path = os.readlink(f"/proc/self/fd/{fd}")
        except OSError:
            path = "?"
        seen.append((path, threading.current_thread().name, bool(swapped)))
        return real_fsync(fd)

    def swap(tmp, final, **kw):
        swapped.append(True)
        return real_swap(tmp, final, **kw)

    monkeypatch.setattr(os, "fsync", fsync)
    monkeypatch.setattr(atomic, "_swap_in", swap)
    return seen


@pytest.mark.skipif(not os.path.isdir("/proc/self/fd"), reason="needs /proc")
def test_every_file_is_on_disk_before_the_swap_and_off_the_main_thread(tmp_path, monkeypatch):
    seen = _record_fsyncs(monkeypatch)
    out = tmp_path / "out"
    with atomic.staged_dir(out, command="test") as tmp:
        for k in range(5):
            atomic.atomic_write_bytes(tmp / f"f{k}.bin", os.urandom(1000 + k))
        atomic.atomic_write_json(tmp / "report.json", {"a": 1})
        assert atomic._syncer_of(tmp / "f0.bin") is not None
    assert atomic._SYNCERS == []
    files = {str(out / f"f{k}.bin") for k in range(5)} | {str(out / "report.json"), str(out / atomic.MARKER)}
    # each file fsynced once, by the folder's thread, before the swap (the paths read now name the moved folder)
    by_name = {os.path.basename(p): (t, after) for p, t, after in seen if os.path.basename(p) in
               {os.path.basename(f) for f in files}}
    assert set(by_name) == {os.path.basename(f) for f in files}
    assert all(t.startswith("facelift-fsync") and not after for t, after in by_name.values()), by_name
    assert all((out / os.path.basename(f)).is_file() for f in files)


def test_a_write_outside_a_staged_folder_syncs_itself(tmp_path, monkeypatch):
    calls = []
    real = os.fsync
    monkeypatch.setattr(os, "fsync", lambda fd: (calls.append(threading.current_thread().name), real(fd)))
    atomic.atomic_write_bytes(tmp_path / "x.bin", b"abc")
    assert calls == [threading.current_thread().name]


def test_a_forked_child_syncs_its_own_files(tmp_path, monkeypatch):
    with atomic.staged_dir(tmp_path / "out") as tmp:
        s = atomic._syncer_of(tmp / "a.bin")
        assert s is not None and atomic._syncer_of(tmp / "sub" / "a.bin") is s
        assert atomic._syncer_of(tmp.parent / (tmp.name + "x") / "a.bin") is None  # a sibling is not inside
        pid = os.getpid()
        monkeypatch.setattr(os, "getpid", lambda: pid + 1)  # as in a child made by fork
        assert atomic._syncer_of(tmp / "a.bin") is None
        monkeypatch.undo()


def test_an_fsync_error_leaves_the_output_untouched(tmp_path, monkeypatch):
    out = tmp_path / "out"
    with atomic.staged_dir(out, command="first") as tmp:
        atomic.atomic_write_bytes(tmp / "old.bin", b"old")

    def failing(path):
        raise OSError(5, "Input/output error")

    monkeypatch.setattr(atomic, "_fsync_file", failing)
    with pytest.raises(OSError, match="Input/output"):
        with atomic.staged_dir(out, command="second") as tmp:
            atomic.atomic_write_bytes(tmp / "new.bin", b"new")
    assert (out / "old.bin").read_bytes() == b"old" and not (out / "new.bin").exists()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(atomic.TMP_PREFIX)]
    assert atomic._SYNCERS == []
