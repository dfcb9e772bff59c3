"""pipeline.close_body / body_holes: a body with holes (a volume cropped at the floor, a cleaned scalp) is closed by the
run's first stage, not refused after the work (trial 10: `validate` said ok, `run` failed after 10 s on a 33-edge hole at
the top of the head; a hole at the soles made the result 'INVALID: not closed')."""

import json
import subprocess
import sys

import numpy as np
import pytest
import trimesh

from facelift.geometry.mesh import Mesh, validate
from facelift.surgery.pipeline import body_holes, close_body


def _sphere_with_holes(*caps, stretch=(1.0, 1.0, 1.0)):
    s = trimesh.creation.icosphere(3)
    V, F = np.asarray(s.vertices) * stretch, np.asarray(s.faces, np.int64)
    c = V[F].mean(1)
    keep = np.ones(len(F), bool)
    for axis, above in caps:
        keep &= ~(c[:, axis] * np.sign(above) > abs(above))
    return Mesh(V, F[keep])


def test_a_closed_body_comes_back_as_it_was():
    s = trimesh.creation.icosphere(2)
    m = Mesh(np.asarray(s.vertices), np.asarray(s.faces, np.int64))
    out, found = close_body(m)
    assert out is m and found == [] and body_holes(m) == []


def test_holes_are_closed_in_place_and_follow_the_surface(monkeypatch):
    from facelift.surgery import pipeline

    monkeypatch.setattr(pipeline, "MAX_HOLE_PERIMETER", 5.0)  # these holes are large for the small sphere
    m = _sphere_with_holes((2, 0.8), (1, -0.9))
    found = body_holes(m)
    assert len(found) == 2 and found[0]["boundary_edges"] >= found[1]["boundary_edges"]  # largest first
    out, found2 = close_body(m)
    assert [h["boundary_edges"] for h in found2] == [h["boundary_edges"] for h in found]
    validate(out, require=("nonempty", "manifold", "closed", "oriented"), name="closed")
    n, k = m.n_vertices, m.n_faces
    np.testing.assert_array_equal(out.V[:n], m.V)  # the body's vertices and faces keep their indices
    np.testing.assert_array_equal(out.F[:k], m.F)
    new = out.V[n:]
    assert len(new) > 0  # refined to the rim's edge density (Liepa), not one fan
    r = np.linalg.norm(new, axis=1)
    # the z > 0.8 cap's flat fill lies down to r = 0.8 at its centre; the faired patch bulges towards the sphere
    assert r.min() > 0.86 and r.max() < 1.02
    assert body_holes(out) == []


def test_a_part_missing_is_refused_not_filled():
    """A hole whose rim is longer than the body's extent is a part missing (review: half a body's back was filled)."""
    from facelift.errors import SurgeryError

    m = _sphere_with_holes((2, 0.5))  # the top quarter of the sphere gone: a rim about 1.5 times its extent
    with pytest.raises(SurgeryError, match="a part of the body is missing"):
        close_body(m)


def test_a_patch_that_would_cross_the_body_is_refused_or_unfaired(monkeypatch):
    """After the fairing the patches are tested against the body near them: crossing ones are filled again
    unfaired, and refused if they still cross (review: 35 crossing pairs made by fairing on a 7-hole body)."""
    from facelift.errors import SurgeryError
    from facelift.surgery import pipeline

    monkeypatch.setattr(pipeline, "MAX_HOLE_PERIMETER", 5.0)  # a hole large for the small sphere
    m = _sphere_with_holes((2, 0.8))
    calls = []
    real = pipeline.self_intersections

    def crossing_always(V, F, **k):  # pretend every patch crosses the body
        calls.append(k.get("faces"))
        return np.array([[0, 1]])

    real_confirmed = pipeline.verdict_mod.confirmed_pairs
    monkeypatch.setattr(pipeline, "self_intersections", crossing_always)
    monkeypatch.setattr(pipeline.verdict_mod, "confirmed_pairs", lambda V, F, pairs: (pairs, 0))
    with pytest.raises(SurgeryError, match="without crossing the body's surface"):
        close_body(m)
    # faired, then unfaired (each tested on its patch faces); then the body near the holes scanned once for faces
    # that already cross it (none of the crossed faces is one, or on a rim: nothing to widen over, refused)
    assert len(calls) == 3 and calls[0] is not None and calls[1] is not None
    monkeypatch.setattr(pipeline, "self_intersections", real)
    monkeypatch.setattr(pipeline.verdict_mod, "confirmed_pairs", real_confirmed)
    out, _ = close_body(m)
    validate(out, require=("nonempty", "manifold", "closed", "oriented"), name="closed")


def test_hole_heights_name_where_they_are():
    tall = (1.0, 1.0, 2.0)  # z the longest axis: the height's
    found = body_holes(_sphere_with_holes((2, 1.6), stretch=tall))
    assert len(found) == 1 and found[0]["height"] > 0.85  # (1.59 + 2) / 4: the cap's unused vertices count
    found = body_holes(_sphere_with_holes((1, -0.8), stretch=tall))  # a hole at y < -0.8: halfway up
    assert 0.4 < found[0]["height"] < 0.6


def test_a_case_with_a_holed_body_is_validated_and_run_closed(tmp_path):
    from conftest import write_mini_case

    p = write_mini_case(tmp_path / "c")
    body = trimesh.load(p.parent / "body.ply", process=False)
    V, F = np.asarray(body.vertices), np.asarray(body.faces, np.int64)
    low = V[F].mean(1)[:, 2] < V[:, 2].min() + 0.002  # a small hole at the back of the head, far from the face
    assert 0 < low.sum() < 40
    trimesh.Trimesh(V, F[~low], process=False).export(p.parent / "body.ply")
    py = [sys.executable, "-m", "facelift"]
    r = subprocess.run(py + ["validate", str(p)], capture_output=True, text=True)
    assert r.returncode == 0 and "1 hole that run closes" in r.stdout, r.stdout + r.stderr
    out = tmp_path / "out"
    r = subprocess.run(py + ["run", str(p), "-o", str(out), "--no-report", "-q"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert "1 hole closed by hole filling" in r.stderr
    rep = json.loads((out / "report.json").read_text())
    assert rep["checks"]["valid"] and rep["checks"]["closed"]
    assert len(rep["body_holes_closed"]) == 1 and abs(rep["body_holes_closed"][0]["height"] - 0.5) < 0.2
    assert rep["lengths"] == "m" and "close" in rep["timings_s"]


def test_a_replaced_body_is_counted_again(mini_case):
    """Case.body_boundary_edges is trusted only for the body it was counted on (review: dataclasses.replace kept 0)."""
    import dataclasses

    from facelift.io.case import load_case

    case = load_case(mini_case)
    assert case.body_boundary_edges == 0 and case.body_known_closed()
    b = case.body
    holed = b.with_(F=b.F[10:])
    assert not dataclasses.replace(case, body=holed).body_known_closed()
    assert body_holes(holed)  # and the run's first stage would find the hole


def test_a_hole_height_is_read_along_up_not_the_longest_axis():
    """A body wider than tall (arms spread): the hole at its top is at the top along ``up``, not halfway along x."""
    m = _sphere_with_holes((1, 0.9), stretch=(3.0, 1.0, 1.0))  # a cap cut off the top (y), x the longest axis
    assert body_holes(m)[0]["height"] == pytest.approx(0.5, abs=0.05)  # the old reading: along x
    assert body_holes(m, up=(0, 1, 0))[0]["height"] > 0.9
    assert body_holes(m, up=(0, -1, 0))[0]["height"] < 0.1


def test_cameras_up_reads_upright_cameras_and_refuses_a_muddle():
    from facelift.geometry.cameras import Camera
    from facelift.surgery.pipeline import cameras_up

    def cam(yaw, roll=0.0):  # OpenCV: x right, y down, z forward; world y up; looking at the origin from yaw
        a, r = np.radians(yaw), np.radians(roll)
        z = -np.array([np.sin(a), 0.0, np.cos(a)])
        x = np.cross([0.0, -1.0, 0.0], z)
        y = np.cross(z, x)
        R = np.array([x, y, z])
        Rr = np.array([[np.cos(r), -np.sin(r), 0], [np.sin(r), np.cos(r), 0], [0, 0, 1]])
        return Camera(name=f"c{yaw}", K=np.eye(3), R=Rr @ R, t=np.zeros(3), width=10, height=10)

    up = cameras_up({c.name: c for c in (cam(-40), cam(0), cam(40, roll=10))})
    assert up @ np.array([0.0, 1.0, 0.0]) > 0.99
    assert cameras_up([cam(0, roll=0), cam(30, roll=180)]) is None  # one upright, one upside down: no up
    assert cameras_up([]) is None
