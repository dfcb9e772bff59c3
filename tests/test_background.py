"""Work forked beside the run (facelift.background) gives the serial run's values, warnings, errors and files."""

from __future__ import annotations

import os
import time
import warnings

import numpy as np
import pytest

from facelift.background import fork_call, spare_core

needs_fork = pytest.mark.skipif(not hasattr(os, "fork"), reason="no os.fork here")


def _square_sum(a, *, k=1):
    return float((np.asarray(a) ** 2).sum()) * k, os.getpid()


def _warns_then_returns(x):
    warnings.warn(f"careful with {x}", UserWarning)
    return x + 1


def _raises(x):
    raise ValueError(f"bad {x}")


def _dies_in_child(parent):
    if os.getpid() != parent:
        os._exit(3)  # a crash, as far as the parent can tell
    return "ran in the parent"


def _sleeps():
    time.sleep(30)
    return "late"


@needs_fork
def test_the_child_computes_and_the_parent_gets_the_value():
    job = fork_call(_square_sum, [1.0, 2.0, 3.0], k=2)
    value, pid = job.result()
    assert value == 28.0 and pid != os.getpid() and job.source == "child"
    with pytest.raises(RuntimeError, match="twice"):
        job.result()
    serial = fork_call(_square_sum, [1.0, 2.0, 3.0], k=2, background=False)
    assert serial.result() == (28.0, os.getpid()) and serial.source == "parent"


@needs_fork
def test_warnings_come_back_and_failures_are_the_serial_runs():
    job = fork_call(_warns_then_returns, 41)
    with pytest.warns(UserWarning, match="careful with 41"):
        assert job.result() == 42
    assert job.source == "child"
    job = fork_call(_raises, 7)  # the error is met again in the parent, with its own traceback
    with pytest.raises(ValueError, match="bad 7"):
        job.result()
    assert job.source == "parent"
    job = fork_call(_dies_in_child, os.getpid())
    assert job.result() == "ran in the parent" and job.source == "parent"


@needs_fork
def test_cancel_kills_the_child_at_once():
    t = time.perf_counter()
    with pytest.raises(KeyError):
        with fork_call(_sleeps) as job:
            pid = job.pid
            raise KeyError("the run stopped")
    assert time.perf_counter() - t < 5
    with pytest.raises(ChildProcessError):
        os.waitpid(pid, os.WNOHANG)  # reaped: no zombie left


def test_spare_core_needs_two_cpus_and_a_free_one():
    if not hasattr(os, "fork"):
        assert not spare_core(load=0.0, cpus=8)
        return
    assert spare_core(load=0.3, cpus=2) and spare_core(load=1.4, cpus=2)
    assert not spare_core(load=1.6, cpus=2) and not spare_core(load=0.0, cpus=1)
    assert spare_core(load=3.0, cpus=4) and not spare_core(load=3.6, cpus=4)


@needs_fork
def test_forked_report_and_rig_write_the_serial_files(demo_result, tmp_path, monkeypatch):
    """save_result with the rig and the photo figures forked writes the files the serial code writes, byte for byte.

    (The other files are the parent's, the same code either way; rig.npz and the photo figures are compared
    with the serial functions' own output.)
    """
    import json

    import facelift.background as bg
    from facelift import api
    from facelift.viz.figures import photo_figure
    from facelift.viz.report import _photos_of

    if bg.usable_cpus() < 2:
        pytest.skip("one CPU: nothing is forked")
    sources = []
    real = bg.Forked.result

    def result(self):
        v = real(self)
        sources.append(self.source)
        return v

    monkeypatch.setattr(bg.Forked, "result", result)
    monkeypatch.setenv("FACELIFT_BACKGROUND", "0")
    assert api.report_head_start(demo_result.case, demo_result.triangulation) is None
    monkeypatch.setenv("FACELIFT_BACKGROUND", "1")
    head = api.report_head_start(demo_result.case, demo_result.triangulation)
    out = api.save_result(demo_result, tmp_path / "forked", head_start=head)
    assert sources == ["child", "child"]  # the photo figures, the rig
    monkeypatch.setenv("FACELIFT_BACKGROUND", "0")
    assert api._write_rig(demo_result, tmp_path / "rig.npz")
    assert (out / "rig.npz").read_bytes() == (tmp_path / "rig.npz").read_bytes()
    photos = _photos_of(demo_result)
    assert len(photos) == 4
    for ph in photos:
        p = photo_figure(tmp_path / "photo.png", **ph)
        assert (out / f"fig_photo_{ph['name']}.png").read_bytes() == p.read_bytes(), ph["name"]
    figs = json.loads((out / "report.json").read_text())["figures"]
    assert list(figs) == ([f"before_after_{v}" for v in ("front", "threequarter", "side")]
                          + [f"photo_{ph['name']}" for ph in photos] + ["report", "viewer"])


@needs_fork
def test_a_dropped_handle_reaps_its_child():
    import gc

    job = fork_call(_sleeps)
    pid = job.pid
    del job
    gc.collect()
    with pytest.raises(ChildProcessError):
        os.waitpid(pid, os.WNOHANG)


def test_photo_figures_drawn_ahead_are_used_only_for_the_same_inputs(tmp_path):
    """figures(ready=) writes a photo figure drawn ahead only when it was drawn from the photo's own inputs."""
    import trimesh

    from facelift.geometry.cameras import look_at
    from facelift.geometry.mesh import Mesh
    from facelift.viz.figures import figures, photo_figure, photo_figures_ahead

    s = trimesh.creation.icosphere(2, radius=0.1)
    mesh = Mesh(np.asarray(s.vertices), np.asarray(s.faces, np.int64))
    cam = look_at("cam", [0.0, -0.6, 0.0], [0, 0, 0], [0, 0, 1], f=800, width=320, height=240)
    ph = {"name": "cam", "image_path": None, "camera": cam, "clicked": {"a": (150.0, 110.0), "b": (170.0, 130.0)},
          "reprojected": {"a": (151.0, 111.0)}}
    ahead = photo_figures_ahead([ph])
    assert list(ahead) == ["photo_cam"]
    want = photo_figure(tmp_path / "want.png", **ph).read_bytes()
    assert ahead["photo_cam"][1] == want  # the bytes figures() would write
    moved = dict(ph, clicked={"a": (150.0, 110.0), "b": (171.0, 130.0)})
    stale = {"photo_cam": (photo_figures_ahead([moved])["photo_cam"][0], b"not this one")}
    for ready, expect in ((ahead, want), (stale, want)):
        out = figures(tmp_path / "out", before=None, after=mesh, photos=[ph], ready=ready)
        assert out["photo_cam"].read_bytes() == expect

    # a function instead: called once, after the before/after views are written (the child gets that long)
    calls = []

    def later():
        calls.append(sorted(q.name for q in (tmp_path / "late").glob("fig_*.png")))
        return ahead

    out = figures(tmp_path / "late", before=None, after=mesh, photos=[ph], ready=later)
    assert calls == [[f"fig_before_after_{v}.png" for v in ("front", "side", "threequarter")]]
    assert out["photo_cam"].read_bytes() == want
    figures(tmp_path / "none", before=None, after=mesh, photos=[], ready=lambda: calls.append("no photos"))
    assert len(calls) == 1  # (nothing to take from it)


def _hangs_in_child(parent):
    if os.getpid() != parent:
        time.sleep(60)  # stuck, as a lock held at the fork by another thread would leave it
    return "ran in the parent"


@needs_fork
def test_a_stuck_child_is_killed_and_the_parent_does_the_work(monkeypatch):
    import facelift.background as B

    monkeypatch.setattr(B, "RESULT_TIMEOUT_S", 0.5)
    t = time.perf_counter()
    job = fork_call(_hangs_in_child, os.getpid())
    pid = job.pid
    assert job.result() == "ran in the parent" and job.source == "parent"
    assert time.perf_counter() - t < 10
    with pytest.raises(ChildProcessError):
        os.waitpid(pid, os.WNOHANG)  # killed and reaped
