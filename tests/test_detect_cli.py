"""`facelift detect` and `facelift run --auto` on the demo's photographs (the real landmark model, on the CPU)."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
from PIL import Image

from facelift.cli import main

from conftest import DEMO

GT = json.loads((DEMO.parent / "ground_truth" / "cps.json").read_text())


def _copy_demo(tmp_path, *, clicks=True):
    d = tmp_path / "demo"
    d.mkdir()
    shutil.copy(DEMO.parent / "body.ply", d)
    shutil.copytree(DEMO.parent / "photos", d / "photos")
    doc = json.loads(DEMO.read_text())
    if not clicks:
        doc["points_2d"] = {}
    (d / "case.json").write_text(json.dumps(doc, indent=2))
    return d / "case.json"


def test_detect_json_is_close_to_the_truth(capsys):
    assert main(["detect", str(DEMO), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out) >= {"points_2d", "confidence", "flagged"}
    assert set(out["points_2d"]) == set(GT["projections"])
    errs = []
    for cam, pts in out["points_2d"].items():
        assert set(out["confidence"][cam]) == set(pts)
        assert all(0 <= c <= 1 for c in out["confidence"][cam].values())
        assert not set(pts) & set(GT["hidden"][cam]), f"{cam}: hidden CPs proposed"
        assert len(pts) >= 0.85 * (len(GT["projections"][cam]) - len(GT["hidden"][cam]))
        errs += [np.linalg.norm(np.subtract(uv, GT["projections"][cam][cp])) for cp, uv in pts.items()]
    assert np.median(errs) < 8.0


def test_detect_write_keeps_clicks_and_a_backup(tmp_path, capsys):
    case = _copy_demo(tmp_path)
    doc = json.loads(case.read_text())
    doc["points_2d"]["face_left_30"] = {"nose_tip": [400.0, 500.0]}  # the user's (odd) click must survive
    case.write_text(json.dumps(doc, indent=2))
    before = case.read_bytes()
    assert main(["detect", str(case), "--write"]) == 0
    assert "kept" in capsys.readouterr().out
    assert (case.parent / "case.json.bak").read_bytes() == before
    new = json.loads(case.read_text())
    assert new["points_2d"]["face_left_30"]["nose_tip"] == [400.0, 500.0]
    assert len(new["points_2d"]["face_left_30"]) > 20
    # every other field kept, and the detections' pixel sd added (tests/test_auto5.py)
    assert {k: v for k, v in new.items() if k not in ("points_2d", "points_2d_sd_px")} == {
        k: v for k, v in doc.items() if k != "points_2d"}
    assert main(["detect", str(case), "--write", "--overwrite"]) == 0
    uv = json.loads(case.read_text())["points_2d"]["face_left_30"]["nose_tip"]
    assert np.linalg.norm(np.subtract(uv, GT["projections"]["face_left_30"]["nose_tip"])) < 20


def test_bad_min_confidence_is_exit_2(capsys):
    assert main(["detect", str(DEMO), "--min-confidence", "2"]) == 2
    assert "--min-confidence" in capsys.readouterr().err


def test_run_auto_without_a_face_names_the_photograph(tmp_path, capsys):
    case = _copy_demo(tmp_path, clicks=False)
    blank = np.full((1024, 1024, 3), 200, np.uint8)
    Image.fromarray(blank).save(case.parent / "photos" / "face_left_60.png")
    out = tmp_path / "out"
    assert main(["run", str(case), "-o", str(out), "--auto"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "face_left_60" in err[0] and "no face" in err[0]
    assert not out.exists()


def test_detect_on_a_case_without_photos_is_exit_2(tmp_path, capsys):
    case = _copy_demo(tmp_path)
    doc = json.loads(case.read_text())
    for c in doc["cameras"].values():
        c.pop("image")
    case.write_text(json.dumps(doc))
    assert main(["detect", str(case)]) == 2
    assert "no camera has an image" in capsys.readouterr().err


@pytest.mark.slow
def test_run_auto_from_photographs_alone(tmp_path, capsys):
    case = _copy_demo(tmp_path, clicks=False)
    out = tmp_path / "out"
    assert main(["run", str(case), "-o", str(out), "--auto", "--no-report", "-q"]) == 0
    rep = json.loads((out / "report.json").read_text())
    assert rep["detection"]["flagged"]["no_face"] == []
    # the demo's 60-degree photographs are left out (face turned more than 45 degrees, or found by one of the
    # model's two runs only), the 30-degree ones kept
    flagged = rep["detection"]["flagged"]
    assert set(flagged["turned"]) | set(flagged["one_run"]) == {"face_left_60", "face_right_60"}
    left, right = (set(rep["detection"]["points_2d"][n]) for n in ("face_left_30", "face_right_30"))
    assert len(left | right) > 40
    assert len(left & right) >= 15  # triangulated; the unsure ones keep their most confident view (one_view)
    assert all(o["cp"] not in left & right for o in flagged["one_view"])
    assert json.loads(case.read_text())["points_2d"] == {}  # --auto never writes the case


def test_run_auto_keeps_a_photograph_where_no_face_is_found_but_the_person_is(tmp_path, monkeypatch):
    """Trial 11: a 75-degree photograph (no face for the landmark model) stopped `--auto` with exit 2, throwing away
    the outline the profile rule and the silhouette fit use; now it is warned of and kept when a person is keyed in
    it and the other photographs place the mask."""
    import dataclasses
    import warnings

    from facelift.detection import detect as det_mod
    from facelift.io.case import load_case

    real = det_mod.detect_case

    def no_face_at_60(case, **k):  # the model finds no face in face_left_60
        d = real(case, **k)
        pts = {v: p for v, p in d.points_2d.items() if v != "face_left_60"}
        photos = {**d.photos, "face_left_60": det_mod.PhotoDetection("face_left_60", False)}
        return dataclasses.replace(d, points_2d=pts, photos=photos, no_face=("face_left_60",),
                                   confidence={v: c for v, c in d.confidence.items() if v != "face_left_60"})

    monkeypatch.setattr(det_mod, "detect_case", no_face_at_60)
    case = load_case(_copy_demo(tmp_path, clicks=False), require_clicks=False)
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        out, det = det_mod.auto_case(case)
    assert any("face_left_60" in str(x.message) and "no face found" in str(x.message) for x in w)
    assert "face_left_60" in out.cameras and not out.points_2d.get("face_left_60")
