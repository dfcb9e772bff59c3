"""End-to-end: the pipeline on the bundled demo case (a synthetic capture with ground truth)."""

import json

import numpy as np
import pytest

from facelift.cli import main
from facelift.io.case import load_case
from facelift.surgery.pipeline import run

from conftest import DEMO


def test_demo_result_is_valid(demo_result):
    c = demo_result.report["checks"]
    assert c["closed"] and c["edge_manifold"] and c["vertex_manifold"] and c["oriented"]
    assert c["self_intersections"] == 0
    assert c["degenerate_faces_area"] == 0
    assert c["euler_characteristic"] == c["expected_euler_characteristic"]
    assert c["components"] == 1
    assert demo_result.ok


def test_landmarks_map_every_cp(demo_result):
    T = demo_result.case.template
    assert set(demo_result.landmarks) == set(T.cp_names)
    idx = np.array([demo_result.landmarks[n] for n in T.cp_names])
    assert len(np.unique(idx)) == len(idx)
    # external CPs sit exactly where the surgery put them; internal ones within a few mm
    d = np.linalg.norm(demo_result.mesh.V[idx] - demo_result.cp_xyz, axis=1)
    assert d[T.cp_external].max() < 1e-9
    assert d.max() < 3e-3


def test_face_kinds_and_counts(demo_result):
    k = demo_result.face_kind
    assert len(k) == demo_result.mesh.n_faces
    assert set(np.unique(k)) <= {0, 1, 2, 3}
    assert (k == 1).sum() > 4000  # the high-definition face is in
    assert demo_result.mesh.n_faces > demo_result.case.body.n_faces  # more detail than the input


def test_face_error_halved(demo_result):
    from facelift.evaluation.evaluate import face_errors
    from facelift.io.meshes import read_mesh

    case = demo_result.case
    gt = read_mesh(DEMO.parent / "ground_truth" / "mesh.ply", drop_unreferenced=False)
    gt = gt.with_(V=gt.V * case.scale)
    e = face_errors(case.template, gt, demo_result.mesh, case.body, cameras=list(case.cameras.values()),
                    n_samples=5000)
    assert e["result"]["mean_mm"] <= 0.5 * e["input"]["mean_mm"], e


def test_cli_run_writes_every_output(demo_output, demo_result):
    """``facelift run DEMO -o out --format obj``: the files, in the case's units, and nothing beside them."""
    assert demo_output.rc == 0
    (case, options), = demo_output.calls
    assert case.path == DEMO.resolve()
    assert {k: options[k] for k in ("deform", "hole_weight", "refine_holes", "seam")} == {
        "deform": "pyramids_hull", "hole_weight": "equilateral", "refine_holes": False, "seam": None}
    out = demo_output.dir
    for f in ("result.ply", "result.obj", "landmarks.json", "report.json", "face_kind.npy", "input_body.ply",
              "report.html", "viewer.html"):
        assert (out / f).is_file(), f
    assert demo_result.summary_line() in demo_output.stdout
    lm = json.loads((out / "landmarks.json").read_text())
    assert lm["facelift_landmarks"] == 1 and len(lm["landmarks"]) == 45
    rep = json.loads((out / "report.json").read_text())
    assert rep["checks"]["valid"] is True
    assert set(rep["timings_s"]) >= {"triangulate", "refine", "snap", "transform", "cut", "bridge", "adapt", "fill", "total"}
    # what was written is the result (the demo is in metres)
    from facelift.io.meshes import read_mesh

    m = read_mesh(out / "result.ply")
    np.testing.assert_allclose(m.V, demo_result.mesh.V, rtol=0, atol=1e-6)  # float32 in the PLY
    assert np.array_equal(m.F, demo_result.mesh.F)
    assert np.array_equal(np.load(out / "face_kind.npy"), demo_result.face_kind)
    for name, entry in lm["landmarks"].items():
        assert entry["vertex"] == demo_result.landmarks[name]
    # no stray temporary folders beside the output
    assert [p.name for p in demo_output.parent.iterdir()] == ["out"]


def test_failed_run_leaves_the_previous_result_untouched(demo_output, demo_result, tmp_path, capsys, monkeypatch):
    """A run that fails while writing (disk full) leaves the earlier result as it was and no partial folder."""
    import shutil

    from facelift import api
    from facelift.io import meshes

    out = tmp_path / "out"
    shutil.copytree(demo_output.dir, out)
    before = {p.name: p.read_bytes() for p in out.iterdir()}

    def boom(*a, **k):
        raise OSError(28, "No space left on device (simulated)")

    monkeypatch.setattr(api, "run", lambda case, **kw: demo_result)  # the surgery is not what is tested
    monkeypatch.setattr(meshes, "atomic_write_bytes", boom)
    rc = main(["run", str(DEMO), "-o", str(out), "--no-report", "-q"])
    assert rc == 3  # the environment: exit 1 only for a result written but invalid
    assert "No space left on device" in capsys.readouterr().err
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert [p.name for p in tmp_path.iterdir()] == ["out"]


def test_result_in_case_units(tmp_path):
    """A case in millimetres gives a result in millimetres."""
    import shutil

    import trimesh

    d = tmp_path / "mm"
    shutil.copytree(DEMO.parent, d, ignore=shutil.ignore_patterns("ground_truth"))
    doc = json.loads((d / "case.json").read_text())
    doc["units"] = "mm"
    for c in doc["cameras"].values():
        c["t"] = [x * 1000 for x in c["t"]]
    (d / "case.json").write_text(json.dumps(doc))
    m = trimesh.load(d / "body.ply", process=False)
    trimesh.Trimesh(m.vertices * 1000, m.faces, process=False).export(d / "body.ply")
    out = tmp_path / "out"
    assert main(["run", str(d / "case.json"), "-o", str(out), "--no-report", "-q"]) == 0
    r = trimesh.load(out / "result.ply", process=False)
    assert 1000 < np.ptp(r.vertices, axis=0).max() < 2500  # a person in mm


def test_cli_report_with_relative_output(demo_output):
    """report.html inlines every figure, also when -o is a relative path (the shared output used ``-o out``)."""
    out = demo_output.dir
    html = (out / "report.html").read_text()
    figs = sorted(p.name for p in out.glob("fig_*.png"))
    assert len(figs) >= 3
    assert html.count("data:image/png;base64,") >= len(figs)
    assert (out / "viewer.html").is_file()
    assert "http://" not in html and "https://" not in html


@pytest.mark.parametrize("seed", [3, 8])
def test_other_subjects_give_valid_results(tmp_path, seed):
    """Two more synthetic subjects (a 59-year-old woman with a wide chin, a 73-year-old woman), end to end."""
    from facelift.evaluation.evaluate import face_errors
    from facelift.io.meshes import read_mesh
    from facelift.capture.synth import synthesize

    synthesize(tmp_path / "c", seed=seed)
    case = load_case(tmp_path / "c" / "case.json")
    res = run(case)
    assert res.ok, res.report["checks"]
    assert res.report["checks"]["self_intersections_new"] == 0
    gt = read_mesh(tmp_path / "c" / "ground_truth" / "mesh.ply", drop_unreferenced=False)
    e = face_errors(case.template, gt.with_(V=gt.V * case.scale), res.mesh, case.body,
                    cameras=list(case.cameras.values()), n_samples=4000)
    assert e["result"]["mean_mm"] <= 0.5 * e["input"]["mean_mm"], e


def test_one_view_cps_get_their_depth_from_a_first_pass_of_the_photo_stages():
    """Issue 11 (``pipeline._reread_depths``): the demo with 8 CPs left clicked in one photograph only.

    Placed from the template and the hull they are 0.5-9 mm off the true CPs (mean 3.4 mm); the first pass
    of the silhouette fit and stereo with them free moves them along their rays to 2.8 mm (7 of 8 nearer).
    They stay on their click's rays and behind the hull's entry; the CPs clicked twice do not move.
    """
    from facelift.surgery import pipeline as P
    from facelift.surgery.triangulate import click_rays, hull_intervals, ray_mesh_hits

    from conftest import demo_one_view

    case, drop = demo_one_view()
    T = case.template
    views = sorted(case.points_2d)
    truth = json.loads((DEMO.parent / "ground_truth" / "cps.json").read_text())["points"]
    X_true = np.array([truth[n] for n in T.cp_names]) * case.scale
    tri, cp, cp2, rep = P.reread_cps(case)
    one = np.array([T.cp_names.index(n) for n in drop])
    assert sorted(P._one_view(case, T, tri)) == sorted(one)
    assert set(rep["moved"]) <= set(drop) and len(rep["moved"]) >= 6
    others = np.setdiff1d(np.arange(len(cp)), one)
    assert np.array_equal(cp2[others], cp[others])
    e0 = np.linalg.norm(cp[one] - X_true[one], axis=1)
    e1 = np.linalg.norm(cp2[one] - X_true[one], axis=1)
    assert e1.mean() < 0.9 * e0.mean(), (e0, e1)  # measured 3.39 -> 2.75 mm
    assert (e1 < e0).sum() >= 6
    O, D, _ = click_rays(case.cameras, case.points_2d, drop, tuple(views))
    lateral = (cp2[one] - O) - np.einsum("ij,ij->i", cp2[one] - O, D)[:, None] * D
    assert np.abs(lateral).max() < 1e-9  # on the rays
    entry, _ = hull_intervals(ray_mesh_hits(O, D, case.body.V, case.body.F))
    assert np.all(np.einsum("ij,ij->i", cp2[one] - O, D) >= entry - 1e-12)


def test_the_reread_follows_the_click_kept_when_a_wrong_one_was_set_aside():
    """Trial 15 (t15_12): a CP clicked in two views, one click 46 px off, is placed from the other click's ray by
    ``place_cps``; the re-read stage took the first view's ray (the wrong click) and moved the CP back onto it,
    14 mm off on the demo (15 mm on t15_12), while the report still named the right view."""
    import dataclasses

    from facelift.surgery import pipeline as P

    case = load_case(DEMO)
    T = case.template
    cp, wrong, right = "mouth_corner_l", "face_left_30", "face_right_30"  # the wrong view sorts first
    pts = {v: {n: p for n, p in c.items() if n != cp or v in (wrong, right)} for v, c in case.points_2d.items()}
    pts[wrong][cp] = [pts[wrong][cp][0] + 38.0, pts[wrong][cp][1] - 27.0]
    case = dataclasses.replace(case, points_2d=pts)
    tri, cp1, cp2, rep = P.reread_cps(case)
    assert any(w.startswith(f"CP '{cp}': click in view '{wrong}' dropped") for w in tri.warnings)
    i = T.cp_names.index(cp)
    for X in (cp1[i], cp2[i]):  # placed, then re-read: both on the kept click's ray, far from the wrong one
        assert np.linalg.norm(case.cameras[right].project(X[None])[0] - pts[right][cp]) < 1e-6
        assert np.linalg.norm(case.cameras[wrong].project(X[None])[0] - pts[wrong][cp]) > 20
    truth = json.loads((DEMO.parent / "ground_truth" / "cps.json").read_text())["points"]
    assert np.linalg.norm(cp2[i] - np.array(truth[cp]) * case.scale) < 0.008  # measured 5.1 mm (14.3 before)


def test_a_seam_cp_moves_along_its_ray_as_the_surface_round_it_moved():
    """``pipeline._moves_near``: the first pass's moves within the radius, along the ray, weighted by their size."""
    from facelift.surgery.pipeline import _moves_near

    g = np.linspace(-0.02, 0.02, 9)
    V = np.array([[x, y, 0.0] for x in g for y in g])  # a 4 cm square of vertices, 5 mm apart
    M = np.zeros_like(V)
    M[np.linalg.norm(V, axis=1) < 0.011] = [0.0, 0.0, 0.002]  # the surface round the centre moved 2 mm along z
    P = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.5, 0.0, 0.0]])
    D = np.array([[0.0, 0.0, -1.0], [np.sqrt(0.5), 0.0, np.sqrt(0.5)], [0.0, 0.0, 1.0]])
    out = _moves_near(V, M, P, D, 0.015)
    assert np.allclose(out, [-0.002, 0.002 * np.sqrt(0.5), 0.0])  # towards the camera / at 45 degrees / nothing near
    assert np.allclose(_moves_near(V, np.zeros_like(V), P, D, 0.015), 0.0)  # nothing moved: the CP stays
