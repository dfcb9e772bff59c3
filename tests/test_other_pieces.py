"""A body with pieces besides the person's (a prop, a stand, a mesher's speck): carried through untouched, as
before, and now said in one warning (trial 15 found a box beside the body kept silently)."""

import json
import subprocess
import sys

import numpy as np
import pytest
import trimesh

from facelift.io.case import pieces_warning


def _two_spheres(gap):
    a, b = trimesh.creation.icosphere(2), trimesh.creation.icosphere(1)
    V = np.vstack([a.vertices * 0.1, b.vertices * 0.02 + [0.1 + gap + 0.02, 0, 0]])
    F = np.vstack([a.faces, b.faces + len(a.vertices)])
    on = np.r_[np.ones(len(a.faces), bool), np.zeros(len(b.faces), bool)]
    return V, F, on, len(b.faces)


def test_one_body_piece_says_nothing():
    s = trimesh.creation.icosphere(2)
    assert pieces_warning(np.asarray(s.vertices), np.asarray(s.faces), "body") is None


def test_a_second_piece_is_named_with_its_size_and_distance():
    V, F, on, nb = _two_spheres(0.5)
    w = pieces_warning(V, F, "case.json: body 'b.ply'")
    assert w.startswith("case.json: body 'b.ply': 1 separate piece besides the person's")
    assert f"({nb} triangles, 40 mm across; the nearest 500 mm from the person) is kept unchanged" in w


def test_several_pieces_are_counted_in_one_line():
    V, F, on, nb = _two_spheres(0.3)
    c = trimesh.creation.icosphere(0)
    V2 = np.vstack([V, c.vertices * 0.005 + [0, 0.4, 0]])
    F2 = np.vstack([F, c.faces + len(V)])
    w = pieces_warning(V2, F2, "body")
    assert w.startswith("body: 2 separate pieces besides the person's (the largest")
    assert "are kept unchanged" in w and "\n" not in w


def test_a_piece_touching_or_inside_the_person_is_said_to_be_so():
    V, F, on, nb = _two_spheres(0.002)  # 2 mm from the person's surface
    w = pieces_warning(V, F, "body")
    assert "it touches the person's surface): facelift does not join them" in w
    a, b = trimesh.creation.icosphere(2), trimesh.creation.icosphere(1)
    V = np.vstack([a.vertices * 0.1, b.vertices * 0.02])  # a small shell inside the person
    w = pieces_warning(V, np.vstack([a.faces, b.faces + len(a.vertices)]), "body")
    assert "it lies inside the person's surface" in w


def test_pieces_the_loaders_repair_cuts_loose_are_not_named(tmp_path):
    """Folded faces dropped at load can leave a speck (review of session 13): counted on the file as read, so no."""
    from conftest import write_mini_case

    from facelift.io.case import load_case

    p = write_mini_case(tmp_path / "c")
    import warnings

    with warnings.catch_warnings(record=True) as got:
        warnings.simplefilter("always")
        load_case(p)
    assert not [w for w in got if "separate piece" in str(w.message)]


def test_a_run_on_a_body_with_a_prop_warns_and_keeps_it(tmp_path):
    from conftest import write_mini_case

    p = write_mini_case(tmp_path / "c")
    body = trimesh.load(p.parent / "body.ply", process=False)
    V, F = np.asarray(body.vertices), np.asarray(body.faces, np.int64)
    box = trimesh.creation.box((0.2, 0.2, 0.2))
    Vb = box.vertices + [V[:, 0].max() + 0.4, V[:, 1].mean(), 0.0]  # a box beside the head, not touching it
    trimesh.Trimesh(np.vstack([V, Vb]), np.vstack([F, box.faces + len(V)]), process=False).export(p.parent / "body.ply")
    out = tmp_path / "out"
    r = subprocess.run([sys.executable, "-m", "facelift", "run", str(p), "-o", str(out), "--no-report", "-q"],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert "case.json: body 'body.ply': 1 separate piece besides the person's (12 triangles, 200 mm across" in r.stderr, r.stderr
    res = trimesh.load(out / "result.ply", process=False)
    assert len(res.split(only_watertight=False)) == 2  # kept, unchanged
    rep = json.loads((out / "report.json").read_text())
    assert rep["checks"]["valid"]
    # report.json lists every warning the run printed, this one first (review of session 13: only on stderr)
    assert rep["warnings"][0].startswith("case.json: body 'body.ply': 1 separate piece besides the person's")


def test_a_body_too_coarse_round_the_face_is_named_when_the_surgery_fails(monkeypatch):
    from facelift.errors import SurgeryError
    from facelift.io.case import load_case
    from facelift.surgery import pipeline

    from conftest import DEMO

    case = load_case(DEMO)
    V, F = case.body.V, case.body.F
    cp = pipeline.triangulate_case(case).X
    assert pipeline.coarse_body_hint(V, F, cp) is None  # the demo's 8 mm hull: fine
    big = pipeline.coarse_body_hint(V * 3.0, F, cp * 3.0)  # the same faces three times the size round the face
    assert big.startswith("body: too coarse round the face for the surgery (its edges there are a median ")
    assert "decimate it less (edges under 20 mm) or subdivide it first" in big

    def fail(*a, **k):
        raise SurgeryError("the shores overlap")

    monkeypatch.setattr(pipeline, "_surgery", fail)
    monkeypatch.setattr(pipeline, "coarse_body_hint", lambda *a, **k: "body: too coarse (test)")
    with pytest.raises(SurgeryError, match=r"^body: too coarse \(test\) \(the surgery stopped: the shores overlap\)$"):
        pipeline.run(case)
    monkeypatch.setattr(pipeline, "coarse_body_hint", lambda *a, **k: None)
    with pytest.raises(SurgeryError, match=r"^the shores overlap$"):  # a fine body: the surgery's own message
        pipeline.run(case)
