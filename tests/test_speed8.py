"""Issue 12, twelfth pass: numba's cached kernels loaded without its compiler's set-up
(:mod:`facelift.kernel_cache`) run the same machine code, so give the same answers bit for bit; a kernel
missing from the cache still compiles; the opt-out and an unknown numba leave numba alone."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src"

#: a fresh process: (install or not), then facelift kernels on an icosphere with a bow-tie and a crossing,
#: a new kernel compiled after the loads; prints what it saw as one JSON line
CHILD = r"""
import hashlib, json, os, sys
import numpy as np
if sys.argv[1] == "1":
    from facelift.kernel_cache import install
    ok = install()
else:
    ok = False
import numba
from numba.core import base, caching
refreshes = []
_refresh = base.BaseContext.refresh
def counted(self):
    refreshes.append(1)
    return _refresh(self)
base.BaseContext.refresh = counted
from facelift.geometry import topology as T
from facelift.geometry.intersections import self_intersections
import trimesh
ico = trimesh.creation.icosphere(subdivisions=3)
V = np.asarray(ico.vertices, dtype=np.float64)
F = np.asarray(ico.faces, dtype=np.int64)
V2 = np.vstack([V, V + [1.5, 0.2, 0.1]])      # two spheres overlapping: crossing faces
F2 = np.vstack([F, F + len(V)])
F3 = np.vstack([F, F + len(V)]); F3[F3 == len(V)] = 0  # a shared vertex: a bow-tie
h = hashlib.sha1()
for a in (T.corner_fans(F3), T.fans_per_vertex(F3, 2 * len(V)), self_intersections(V2, F2)):
    h.update(np.ascontiguousarray(a).tobytes())
from facelift.surgery import neighbours, silhouette
rng = np.random.default_rng(5)
uv = rng.uniform(0, 60, (40, 3)); z = rng.uniform(1, 2, 40); Ft = rng.integers(0, 40, (30, 3))
bbox, inv, start, items = silhouette._face_grid(uv, z, Ft, 0.0, 0.0, 64, 48, 8)
gw, gh = 8, 6  # the cells a face's pixel box covers, counted in numpy: start must be their running sum
count = np.zeros(gw * gh + 1, np.int64)
for f in np.flatnonzero(bbox[:, 0] <= bbox[:, 1]):
    for gy in range(bbox[f, 2] // 8, bbox[f, 3] // 8 + 1):
        count[gy * gw + bbox[f, 0] // 8 + 1:gy * gw + bbox[f, 1] // 8 + 2] += 1
grid_ok = bool(np.array_equal(start, np.cumsum(count)) and len(items) == start[-1] and count.sum() > 0)
P, A = rng.normal(size=(50, 3)), rng.normal(size=(80, 3))
i, j = neighbours.radius_pairs(P, A, 0.7)
want = [(a, b) for a in range(50) for b in range(80) if np.sum((P[a] - A[b]) ** 2) <= 0.7 * 0.7]
pairs_ok = (sorted(zip(i.tolist(), j.tolist())) == want and len(want) > 0
            and len(neighbours._fill_kernel.signatures) > 0)  # (the kernel's, not the k-d tree's)
h.update(np.ascontiguousarray(start).tobytes()); h.update(np.ascontiguousarray(items).tobytes())
arraymath = "numba.np.arraymath" in sys.modules  # numpy's reductions' lowering (and numba.np.linalg)
refreshed = len(refreshes)  # the target context's refreshes during the loads
@numba.njit  # not cached: compiled here, after the loads (the compiler refreshes the context itself)
def fresh(x):
    s = 0.0
    for v in x:
        s += v * v
    return s
val = fresh(np.arange(5.0))
compile_refreshed = len(refreshes) - refreshed
print(json.dumps({"installed": ok, "sha1": h.hexdigest(), "refreshed": refreshed, "fresh": val, "compile_refreshed": compile_refreshed,
                  "grid_ok": grid_ok, "pairs_ok": pairs_ok, "arraymath": arraymath,
                  "patched": caching.Cache.load_overload.__module__ == "facelift.kernel_cache"}))
"""


def _child(flag: str, **env) -> dict:
    e = {k: v for k, v in os.environ.items() if k != "FACELIFT_NUMBA_LOADS"}
    e.update(PYTHONPATH=str(SRC), **env)
    out = subprocess.run([sys.executable, "-c", CHILD, flag], env=e, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    return json.loads(out.stdout.strip().splitlines()[-1])


@pytest.fixture(scope="module")
def runs():
    """numba's own loads (which also compiles and caches any kernel missing), then the fast loads."""
    return _child("0"), _child("1")


def test_fast_loads_give_the_same_answers_and_skip_the_refresh(runs):
    plain, fast = runs
    assert fast["installed"] and fast["patched"] and not plain["patched"]
    assert fast["sha1"] == plain["sha1"]
    assert fast["refreshed"] == 0  # the kernels came from the cache without the context's refresh
    assert plain["refreshed"] >= 3  # (numba's own loads refresh, one each: the check above can fail)
    assert fast["fresh"] == plain["fresh"] == 30.0  # a kernel not in the cache still compiles,
    assert fast["compile_refreshed"] >= 1  # and its compiler refreshes the context as before
    assert fast["grid_ok"] and plain["grid_ok"]  # _face_grid's prefix sums are np.cumsum's
    assert fast["pairs_ok"] and plain["pairs_ok"]  # _fill_kernel's pairs are the brute force's
    assert not fast["arraymath"]  # the kernels of the demo's path load without numba.np.arraymath


def test_opt_out_leaves_numba_alone():
    got = _child("1", FACELIFT_NUMBA_LOADS="numba")
    assert not got["installed"] and not got["patched"] and got["refreshed"] >= 3


def test_install_once_and_unknown_numba_left_alone(monkeypatch):
    import numba

    from facelift import kernel_cache

    monkeypatch.setattr(kernel_cache, "_state", None)
    monkeypatch.setattr(numba, "__version__", "0.99.0")
    assert kernel_cache._patch() is False  # not the numba this was written against: nothing replaced
    assert kernel_cache.install(environ={"FACELIFT_NUMBA_LOADS": "off"}) is False
    assert kernel_cache.install() is False  # once per process: the first answer
    assert not kernel_cache.installed()


@pytest.mark.skipif(not hasattr(os, "fork"), reason="no fork: nothing runs beside the run")
def test_a_failing_child_fails_the_save_and_leaves_no_output(demo_result, tmp_path, monkeypatch):
    """The rig's forked child fails, the parent runs its work again and meets the error itself: save_result
    raises it (the command's exit code), and neither the output folder nor its staging folder is left."""
    import facelift.background as bg
    from facelift import api
    from facelift.errors import SurgeryError

    if bg.usable_cpus() < 2:
        pytest.skip("one CPU: nothing is forked")
    calls = []

    def broken(res, tmp):
        calls.append(os.getpid())  # (the child's call is in the child's memory: only the parent's is seen)
        raise SurgeryError("the rig broke")

    monkeypatch.setattr(api, "_rig_and_viewer", broken)
    monkeypatch.setenv("FACELIFT_BACKGROUND", "1")
    out = tmp_path / "out"
    with pytest.raises(SurgeryError, match="the rig broke"):
        api.save_result(demo_result, out)
    assert calls == [os.getpid()]  # it was forked (the parent ran it once more, after the child's failure)
    assert list(tmp_path.iterdir()) == []  # no output, no half-written staging folder
