"""The figures' renderer made on a thread during the surgery (issue 12): the same figures, byte for byte."""

import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

_SCRIPT = r"""
import hashlib, json, sys, threading
from pathlib import Path
import numpy as np, trimesh
from facelift.geometry.mesh import Mesh
from facelift.viz import render
from facelift.viz.figures import figures, prepare_renderer

made = []
init = render.Renderer.__init__
def record(self):
    init(self)
    made.append(threading.current_thread().name)
render.Renderer.__init__ = record

s = trimesh.creation.icosphere(subdivisions=3, radius=0.1)
V, F = np.asarray(s.vertices), np.asarray(s.faces)
before, after = Mesh(V * 0.97, F), Mesh(V * [1.0, 1.1, 1.0], F)
kind = np.zeros(len(F), np.int8)
kind[V[F].mean(1)[:, 1] < -0.05] = 1
if sys.argv[1] == "prepare":
    prepare_renderer()
figs = figures(Path(sys.argv[2]), before=before, after=after, face_kind=kind, up=np.array([0.0, 0.0, 1.0]))
print(json.dumps({"made": made, "main": threading.main_thread().name,
                  "png": {k: hashlib.sha1(p.read_bytes()).hexdigest() for k, p in figs.items()}}))
"""


def _figures(mode, out):
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT / "src"), os.environ.get("PYTHONPATH", "")]))
    r = subprocess.run([sys.executable, "-c", _SCRIPT, mode, str(out)], env=env, cwd=ROOT, capture_output=True,
                       text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    return json.loads(r.stdout.strip().splitlines()[-1])


def test_prepared_renderer_draws_the_same_figures(tmp_path):
    plain = _figures("plain", tmp_path / "plain")
    prepared = _figures("prepare", tmp_path / "prepared")
    assert plain["made"] == [plain["main"]]
    assert prepared["made"] == ["facelift-renderer"]  # made once, on its own thread, used on the main one
    assert len(plain["png"]) == 3 and prepared["png"] == plain["png"]


def test_a_failed_preparation_is_made_again_where_asked(monkeypatch):
    from facelift.viz import render

    calls = []

    def failing(self):
        calls.append(1)
        raise RuntimeError("no EGL here")

    monkeypatch.setattr(render.Renderer, "_instance", None)
    monkeypatch.setattr(render.Renderer, "_pending", None)
    monkeypatch.setattr(render.Renderer, "__init__", failing)
    render.Renderer.prepare()
    try:
        render.Renderer.get()
    except RuntimeError as e:
        assert "no EGL" in str(e)
    else:  # pragma: no cover
        raise AssertionError("get() should raise the renderer's own error")
    assert len(calls) == 2 and render.Renderer._pending is None and render.Renderer._instance is None
