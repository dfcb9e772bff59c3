"""Shared fixtures: a small, fully valid case written to a temporary folder; the demo's result, run once."""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import trimesh

# the derived-array cache (facelift.io.cache) of a test run lives in a folder of its own, not the user's
# ~/.cache/facelift: set before anything imports facelift's loaders; CLI subprocesses inherit it
if "FACELIFT_CACHE_DIR" not in os.environ:
    import atexit
    import shutil

    os.environ["FACELIFT_CACHE_DIR"] = tempfile.mkdtemp(prefix="facelift-test-cache-")
    atexit.register(shutil.rmtree, os.environ["FACELIFT_CACHE_DIR"], True)

from facelift.geometry.cameras import look_at  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
DEMO = ROOT / "examples" / "demo" / "case.json"


def _camera_json(c):
    return {"width": c.width, "height": c.height, "K": c.K.tolist(), "dist": c.dist.tolist(),
            "R": c.R.tolist(), "t": c.t.tolist()}


def write_mini_case(folder: Path, *, units: str = "m", mutate=None, body: str = "hull") -> Path:
    """A case whose CPs are the makehuman template's own CPs, seen by two cameras.

    The body (``body="hull"``) is an ellipsoid around the template's head (1.3 x its bounding
    box): like a visual hull, it contains the person's face.  ``body="ellipsoid"``: an ellipsoid
    of human height that most CPs lie 5-10 cm outside of (not the visual hull of that face:
    ``facelift run`` refuses it, ``load_case`` alone accepts it).  ``mutate(doc)`` may edit the JSON document before it is written.
    """
    from facelift.surgery.template import load_template

    t = load_template("makehuman")
    scale = {"m": 1.0, "dm": 10.0, "cm": 100.0, "mm": 1000.0}[units]
    X = t.cp_positions()
    centre = X.mean(0)
    cams = {}
    for name, az in (("face_left", -30.0), ("face_right", 30.0)):
        a = np.radians(az)
        eye = centre + 0.8 * np.array([np.sin(a), 0.0, np.cos(a)])
        cams[name] = look_at(name, eye, centre, [0, 1, 0], f=2000, width=1024, height=1024)
    s = trimesh.creation.icosphere(3)
    V = s.vertices * [0.25, 0.85, 0.15] + [0, centre[1] - 0.75, 0]
    F = s.faces
    if body == "hull":  # an ellipsoid around the template's head, 1.3 x its bounding box
        lo, hi = t.mesh.V.min(0), t.mesh.V.max(0)
        s = trimesh.creation.icosphere(4)
        V, F = s.vertices * (0.65 * (hi - lo)) + 0.5 * (lo + hi), s.faces
    folder.mkdir(parents=True, exist_ok=True)
    trimesh.Trimesh(V * scale, F, process=False).export(folder / "body.ply")
    doc = {
        "facelift_case": 1,
        "units": units,
        "body": "body.ply",
        "template": "makehuman",
        "cameras": {},
        "points_2d": {},
    }
    for n, c in cams.items():
        cj = _camera_json(c)
        cj["t"] = (np.asarray(cj["t"]) * scale).tolist()
        doc["cameras"][n] = cj
        doc["points_2d"][n] = {cp: c.project(X[i:i + 1])[0].tolist() for i, cp in enumerate(t.cp_names)}
    if mutate is not None:
        mutate(doc)
    p = folder / "case.json"
    p.write_text(json.dumps(doc, indent=1))
    return p


@pytest.fixture
def mini_case(tmp_path):
    return write_mini_case(tmp_path / "case")


@pytest.fixture(scope="session")
def demo_result():
    """The pipeline's result on the demo case (default options), computed once per session.

    Read only: its arrays are made read-only here; copy the report before changing it.
    """
    from facelift.io.case import load_case
    from facelift.surgery.pipeline import run

    res = run(load_case(DEMO))
    for a in (res.face_kind, res.cp_xyz):
        a.flags.writeable = False
    return res


@pytest.fixture(scope="session")
def demo_output(demo_result, tmp_path_factory):
    """One saved output folder of the demo: ``facelift run DEMO -o out --format obj -q`` from its parent folder.

    The command line runs for real (parsing, loading, saving with the report,
    viewer and figures, a relative ``-o``) except the surgery itself, which is
    :func:`demo_result`'s (the same function on the same case with the same
    options; ``calls`` records what the command passed).  Read only: tests
    that write into it copy it first (``shutil.copytree``).

    Returns ``SimpleNamespace(dir, parent, rc, stdout, calls)``.
    """
    import contextlib
    import io
    import os

    from facelift import api
    from facelift.cli import main

    calls = []

    def surgery_done_once(case, **options):
        calls.append((case, options))
        return demo_result

    parent = tmp_path_factory.mktemp("demo_run")
    mp = pytest.MonkeyPatch()
    mp.setattr(api, "run", surgery_done_once)
    cwd = os.getcwd()
    os.chdir(parent)
    out = io.StringIO()
    try:
        with contextlib.redirect_stdout(out):
            rc = main(["run", str(DEMO), "-o", "out", "--format", "obj"])
    finally:
        os.chdir(cwd)
        mp.undo()
    return SimpleNamespace(dir=parent / "out", parent=parent, rc=rc, stdout=out.getvalue(), calls=calls)


def ellipsoid_alpha(cam, axes, *, ss=4):
    """(h, w) coverage of the ellipsoid ``x^2/a^2 + y^2/b^2 + z^2/c^2 <= 1`` seen by ``cam`` (ss x ss supersampled)."""
    o = (np.arange(ss) + 0.5) / ss - 0.5
    ys, xs = np.mgrid[0:cam.height, 0:cam.width].astype(float)
    hit = np.zeros((cam.height, cam.width))
    C = cam.center / axes
    for dy in o:
        for dx in o:
            xn = (xs.ravel() + dx - cam.K[0, 2]) / cam.K[0, 0]  # no lens distortion
            yn = (ys.ravel() + dy - cam.K[1, 2]) / cam.K[1, 1]
            d = np.stack([xn, yn, np.ones_like(xn)], axis=1) @ cam.R / axes  # world ray directions, scaled
            a = np.einsum("ij,ij->i", d, d)
            b = 2 * d @ C
            c = C @ C - 1
            hit += ((b * b - 4 * a * c) >= 0).reshape(hit.shape)
    return hit / ss ** 2


def band_sphere_case():
    """A looseness-band known-answer case (tests/test_neck6.py, test_neck7.py): ``(u, F, B, bases, hV, hF, kw)``, a
    mask sphere open at the top inside a hull sphere of radius 0.08, readings of 2 mm on a seventh of the hull."""
    import trimesh

    m = trimesh.creation.icosahedron()
    B, bases = np.zeros(3), (np.asarray(m.vertices) * 0.1)[np.asarray(m.faces)]
    s = trimesh.creation.icosphere(5)
    hV, hF = np.asarray(s.vertices) * 0.080, np.asarray(s.faces, np.int64)
    s = trimesh.creation.icosphere(3)
    u = np.asarray(s.vertices)
    F = np.asarray(s.faces, np.int64)
    F = F[u[F].mean(axis=1)[:, 2] < 0.6]  # open at the top: the band is measured from that border
    A = hV[::7]
    kw = dict(offset=0.001, cp_falloff=0.0, looseness=(A, np.full(len(A), 0.002)), looseness_band=10.0)
    return u, F, B, bases, hV, hF, kw


def demo_one_view():
    """The demo with 8 CPs left clicked in one photograph only; returns ``(case, the CPs)`` (the re-read's tests)."""
    import dataclasses

    from facelift.io.case import load_case

    case = load_case(DEMO)
    drop = ["jaw_angle_l", "jaw_l", "cheekbone_l", "brow_outer_r", "nose_wing_r", "jaw_r", "jaw_angle_r", "cheekbone_r"]
    views = sorted(case.points_2d)
    pts = {v: dict(p) for v, p in case.points_2d.items()}
    for n in drop:  # each kept in the first photograph that clicked it
        for v in [v for v in views if n in pts[v]][1:]:
            del pts[v][n]
    return dataclasses.replace(case, points_2d=pts), drop
