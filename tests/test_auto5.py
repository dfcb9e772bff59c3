"""Issue 13, h-auto5: ``detect --write`` keeps the detections' pixel sd (``points_2d_sd_px``) so a later ``run``
weighs them as ``run --auto`` does; a click (a moved or new point) never keeps a detection's sd."""

from __future__ import annotations

import dataclasses
import json
import shutil
from types import SimpleNamespace

import numpy as np
import pytest

from facelift.detection.detect import kept_sd_px, write_points, written_sd_px
from facelift.surgery.triangulate import MEDIAN_TO_SD_2D

from conftest import DEMO


def test_kept_sd_px_keeps_unmoved_detections_adds_new_ones_and_drops_moved_or_bad():
    old = {"v0": {"a": [10.0, 20.0], "b": [30.0, 40.0], "c": [1.0, 1.0]}, "v1": {"a": [5.0, 5.0]}}
    new = {"v0": {"a": [10.0, 20.0], "b": [31.0, 40.0]}, "v1": {"a": [5.0, 5.0], "d": [7.0, 7.0]}}
    old_sd = {"v0": {"a": 4.0, "b": 4.0, "c": 4.0}, "v1": {"a": "x"}, "v9": {"a": 1.0}}
    out = kept_sd_px(old, new, old_sd, {"v1": {"d": 6.0, "e": 3.0}, "v0": {"z": -1.0}})
    # a: unmoved, kept; b: moved (a click now), dropped; c: deleted; v1.a: not a number; d: new; e: no point
    assert out == {"v0": {"a": 4.0}, "v1": {"d": 6.0}}
    assert kept_sd_px(old, new, None, None) == {}
    assert kept_sd_px({}, {}, ["not", "a", "mapping"], None) == {}


def test_written_sd_px_covers_only_the_detections_merge_points_writes():
    e = np.array([MEDIAN_TO_SD_2D * 5.0, MEDIAN_TO_SD_2D * 8.0])
    det = SimpleNamespace(points_2d={"v0": {"a": [1, 2], "b": [3, 4]}}, photos={"v0": SimpleNamespace(expected_px=e)})
    clicks = {"v0": {"a": [9, 9]}}
    assert written_sd_px(det, ["a", "b"], clicks) == {"v0": {"b": pytest.approx(8.0)}}
    assert written_sd_px(det, ["a", "b"], clicks, overwrite=True) == {"v0": {"a": pytest.approx(5.0),
                                                                             "b": pytest.approx(8.0)}}


def test_write_points_keeps_the_sd_until_the_point_is_moved(tmp_path):
    p = tmp_path / "case.json"
    p.write_text(json.dumps({"units": "m", "points_2d": {}, "z": 1}))
    write_points(p, {"v0": {"a": [1.0, 2.0], "b": [3.0, 4.0]}}, sd_px={"v0": {"a": 5.0, "b": 6.0}})
    doc = json.loads(p.read_text())
    assert doc["points_2d_sd_px"] == {"v0": {"a": 5.0, "b": 6.0}} and doc["z"] == 1
    # the annotation page's save: b moved by the user, a untouched
    write_points(p, {"v0": {"a": [1.0, 2.0], "b": [3.5, 4.0]}})
    assert json.loads(p.read_text())["points_2d_sd_px"] == {"v0": {"a": 5.0}}
    write_points(p, {"v0": {"b": [3.5, 4.0]}})  # a deleted: no sd left, the field goes
    assert "points_2d_sd_px" not in json.loads(p.read_text())


def test_detect_write_then_run_reads_the_detections_sd(tmp_path, capsys):
    from facelift.cli import main
    from facelift.io.case import load_case
    from facelift.surgery.pipeline import triangulate_case

    d = tmp_path / "demo"
    d.mkdir()
    shutil.copy(DEMO.parent / "body.ply", d)
    shutil.copytree(DEMO.parent / "photos", d / "photos")
    doc = json.loads(DEMO.read_text())
    doc["points_2d"] = {"face_left_30": {"nose_tip": doc["points_2d"]["face_left_30"]["nose_tip"]}}  # one user click
    case = d / "case.json"
    case.write_text(json.dumps(doc, indent=2))
    assert main(["detect", str(case), "--write"]) == 0
    new = json.loads(case.read_text())
    sd = new["points_2d_sd_px"]
    assert "nose_tip" not in sd["face_left_30"]  # the user's click keeps the click noise
    n = sum(len(p) for p in new["points_2d"].values())
    m = sum(len(p) for p in sd.values())
    assert m >= 0.8 * (n - 1)
    # the map's held-out medians on 1024 px photographs: a few pixels, more at 60 degrees
    vals = np.array([x for p in sd.values() for x in p.values()])
    assert np.all((vals > 0.5) & (vals < 40.0))
    loaded = load_case(case)
    tri = triangulate_case(loaded)
    bare = triangulate_case(dataclasses.replace(loaded, raw={**loaded.raw, "points_2d_sd_px": {}}))
    np.testing.assert_array_equal(tri.X, bare.X)  # report-only: the positions are the same
    assert not np.allclose(tri.sigma_mm, bare.sigma_mm)
