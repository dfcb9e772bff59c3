"""Two and three photographs, clicks only, end to end (issue 9, item 4).

With two photographs at +-30 degrees the side CPs (tragus, temple, jaw angle,
...) are seen by one photograph each; with three at -45, 0, 45 the jaw
angles are.  Such captures are what users have: ``synth`` writes them,
``load_case`` accepts them and the pipeline gives a valid result whose CPs
say where they came from.
"""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest

SMALL = dict(voxel=0.012, image_size=512, n_ring=8, noise=1.0)


@pytest.fixture(scope="module", params=[(-30.0, 30.0), (-45.0, 0.0, 45.0)], ids=["2 photos", "3 photos"])
def few_views(request, tmp_path_factory):
    from facelift.capture.synth import synthesize
    from facelift.io.case import load_case
    from facelift.surgery.pipeline import run

    d = tmp_path_factory.mktemp("views") / "case"
    synthesize(d, seed=2, views=request.param, **SMALL)
    case = load_case(d)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the hull's own self-intersections, reported in the checks
        res = run(case)
    truth = json.loads((d / "ground_truth" / "cps.json").read_text())
    return request.param, d, case, res, truth


def test_synth_writes_the_clicks_it_can_see(few_views):
    views, d, case, _, truth = few_views
    assert len(case.cameras) == len(views)
    seen = {n: sum(n in p for p in case.points_2d.values()) for n in case.template.cp_names}
    assert min(seen.values()) <= 1  # the case synth used to refuse
    hidden = truth["hidden"]
    for cam, clicks in case.points_2d.items():
        assert set(clicks).isdisjoint(hidden[cam])


def test_result_is_valid_and_every_cp_has_a_source(few_views):
    views, _, case, res, _ = few_views
    assert res.ok, res.report["checks"]
    src = res.report["cp_sources"]
    assert list(src) == list(case.template.cp_names)
    seen = {n: sum(n in p for p in case.points_2d.values()) for n in case.template.cp_names}
    for n, row in src.items():
        want = "triangulated" if seen[n] >= 2 else ("one_view_hull" if seen[n] == 1 else "predicted")
        assert row["source"] == want, n
        assert row["n_views"] == seen[n]
        assert row["sigma_mm"] is not None and 0 < row["sigma_mm"] < 20, (n, row)
    assert any(r["source"] == "one_view_hull" for r in src.values())


def test_cp_errors_per_source(few_views):
    views, _, case, res, truth = few_views
    tri = res.triangulation
    X = np.array([truth["points"][n] for n in tri.names])
    err = 1e3 * np.linalg.norm(tri.X - X, axis=1)
    src = np.array(tri.source)
    tri_err, one_err = err[src == "triangulated"], err[src == "one_view_hull"]
    assert np.median(tri_err) < 1.5 and tri_err.max() < 5.0
    # one view + hull: bench_views measures 2.5-3 mm mean, p95 6-7 mm at 8 mm voxels
    assert np.mean(one_err) < 6.0 and one_err.max() < 15.0
    # the placed CP is where its photograph shows it
    ones = [n for n, s in zip(tri.names, tri.source) if s == "one_view_hull"]
    for n in ones:
        (cam,) = [c for c in case.points_2d if n in case.points_2d[c]]
        uv = case.cameras[cam].project(tri.X[tri.names.index(n)][None])[0]
        assert np.linalg.norm(uv - case.points_2d[cam][n]) < 1e-6


def test_face_error_at_most_half_the_hull(few_views):
    from facelift.evaluation.evaluate import face_errors
    from facelift.io.meshes import read_mesh

    views, d, case, res, _ = few_views
    gt = read_mesh(d / "ground_truth" / "mesh.ply", drop_unreferenced=False)
    out = face_errors(case.template, gt, res.mesh, case.body, cameras=list(case.cameras.values()), n_samples=5000)
    assert out["result"]["mean_mm"] <= 0.5 * out["input"]["mean_mm"], out


def test_cli_triangulate_prints_sources(few_views, capsys):
    from facelift.cli import main

    views, d, case, _, _ = few_views
    assert main(["triangulate", str(d)]) == 0
    out = capsys.readouterr().out
    lines = {l.split()[0]: l.split() for l in out.splitlines()[1:] if l and not l.startswith(("sources", "warning"))}
    assert out.splitlines()[0].split()[:3] == ["CP", "source", "views"]
    for n in case.template.cp_names:
        k = sum(n in p for p in case.points_2d.values())
        assert lines[n][1] == ("triangulated" if k >= 2 else "one_view_hull" if k == 1 else "predicted")
    assert main(["triangulate", str(d), "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)["cps"]
    assert {r["source"] for r in rows} <= {"triangulated", "one_view_hull", "predicted"}


def test_unclicked_cps_are_predicted_and_too_few_refused(few_views, tmp_path):
    """Remove every click of two CPs: predicted; keep only three CPs clicked twice: one line naming the rest."""
    from facelift.errors import CaseError
    from facelift.io.case import load_case
    from facelift.surgery.pipeline import triangulate_case

    views, d, case, _, truth = few_views
    doc = json.loads((d / "case.json").read_text())
    doc["body"] = str(d / "body.ply")
    for c in doc["cameras"].values():
        c["image"] = str(d / c["image"])
    for clicks in doc["points_2d"].values():
        clicks.pop("nose_tip", None)
        clicks.pop("tragus_l", None)
    p = tmp_path / "case.json"
    p.write_text(json.dumps(doc))
    tri = triangulate_case(load_case(p))
    i, j = tri.names.index("nose_tip"), tri.names.index("tragus_l")
    assert tri.source[i] == tri.source[j] == "predicted"
    e = [1e3 * np.linalg.norm(tri.X[k] - truth["points"][n]) for k, n in ((i, "nose_tip"), (j, "tragus_l"))]
    assert max(e) < 15.0, e
    twice = [n for n in case.template.cp_names if sum(n in c for c in doc["points_2d"].values()) >= 2]
    keep = twice[:3]
    for cam in list(doc["points_2d"])[1:]:
        doc["points_2d"][cam] = {k: v for k, v in doc["points_2d"][cam].items() if k in keep}
    p.write_text(json.dumps(doc))
    with pytest.raises(CaseError) as e:
        load_case(p)
    msg = str(e.value)
    assert "\n" not in msg and msg.startswith("case.json: points_2d: ")
    assert "3 CP(s)" in msg and "nose_tip" in msg and "clicked in none" in msg


def test_cli_synth_takes_negative_view_angles(monkeypatch):
    """`facelift synth OUT --views -30,30` (argparse alone takes "-30,30" for an option)."""
    from facelift import cli

    seen = {}

    def fake_synth(args):
        seen["views"] = args.views
        return 0

    monkeypatch.setattr(cli, "cmd_synth", fake_synth)
    assert cli.main(["synth", "out", "--views", "-30,30", "--voxel", "0.012"]) == 0
    assert seen["views"] == "-30,30"
