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


def _demo_throat_one_view():
    """The demo case with the throat clicked in one photograph only (as ``run --auto`` leaves it)."""
    from facelift.io.case import load_case

    case = load_case(DEMO)
    pts = {v: dict(p) for v, p in case.points_2d.items()}
    first = next(v for v in sorted(pts) if "throat" in pts[v])
    for v in pts:
        if v != first:
            pts[v].pop("throat", None)
    return dataclasses.replace(case, points_2d=pts)


def test_level_cps_reads_the_auto_key_and_is_none_by_default():
    from facelift.surgery import pipeline as pl

    case = _demo_throat_one_view()
    assert pl.CP_CONVEX_LEVEL is False and pl._level_cps(case) is None  # clicked runs: nothing changes
    m = pl._level_cps(dataclasses.replace(case, raw={**case.raw, pl.ONE_VIEW_LEVEL_KEY: ["throat"]}))
    assert m.dtype == bool and m.sum() == 1 and list(case.template.cp_names)[int(np.flatnonzero(m)[0])] == "throat"


def test_throat_at_the_convex_level_moves_only_the_throat_onto_the_hulls_level():
    import igl

    from facelift.surgery import pipeline as pl
    from facelift.surgery.triangulate import convex_level

    case = _demo_throat_one_view()
    base = pl.triangulate_case(case)
    lev = pl.triangulate_case(dataclasses.replace(case, raw={**case.raw, pl.ONE_VIEW_LEVEL_KEY: ["throat"]}))
    i = base.names.index("throat")
    assert base.source[i] == lev.source[i] == "one_view_hull"
    others = [k for k in range(len(base.names)) if k != i]
    np.testing.assert_array_equal(lev.X[others], base.X[others])
    # the throat stays on its ray (the same click) and now lies the anchors' convex level deep inside the hull
    cam = case.cameras[next(v for v in case.points_2d if "throat" in case.points_2d[v])]
    uv = np.asarray(next(p["throat"] for p in case.points_2d.values() if "throat" in p), float)
    for X in (base.X[i], lev.X[i]):
        assert np.linalg.norm(cam.project(X[None])[0] - uv) < 0.05
    body = case.body
    anchors = [k for k, s in enumerate(base.source) if s == "triangulated"]
    S = igl.signed_distance(np.ascontiguousarray(base.X[anchors]), np.asarray(body.V, float),
                            np.asarray(body.F, np.int64), sign_type=igl.SIGNED_DISTANCE_TYPE_PSEUDONORMAL)[0]
    t = pl._tightness(case.template)[0][case.template.cp_vertex]
    rows = [list(case.template.cp_names).index(base.names[k]) for k in anchors]
    L, _ = convex_level(-S, t[rows], stat=pl.CP_CONVEX_STAT)
    S_t = igl.signed_distance(np.ascontiguousarray(lev.X[[i]]), np.asarray(body.V, float), np.asarray(body.F, np.int64),
                              sign_type=igl.SIGNED_DISTANCE_TYPE_PSEUDONORMAL)[0][0]
    assert 0 < L < 0.01
    assert abs(-S_t - L) < 2e-4, (-S_t, L)
    assert np.linalg.norm(lev.X[i] - base.X[i]) > 2e-3  # 5.5 mm on the demo


def test_auto_case_levels_the_throat_only_when_the_user_did_not_click_it():
    from facelift.detection.detect import AUTO_CONVEX_LEVEL_CPS, auto_case
    from facelift.io.case import load_case
    from facelift.surgery.pipeline import ONE_VIEW_LEVEL_KEY

    assert AUTO_CONVEX_LEVEL_CPS == ("throat",)
    case = load_case(DEMO)
    bare = dataclasses.replace(case, points_2d={})
    auto, _ = auto_case(bare)
    assert auto.raw[ONE_VIEW_LEVEL_KEY] == ["throat"]
    v = next(iter(case.points_2d))
    mine = dataclasses.replace(case, points_2d={v: {"throat": case.points_2d[v]["throat"]}})
    auto2, _ = auto_case(mine)
    assert ONE_VIEW_LEVEL_KEY not in auto2.raw  # the user's click is placed as clicks are
    auto3, _ = auto_case(bare, convex_level_cps=())
    assert ONE_VIEW_LEVEL_KEY not in auto3.raw


def test_convex_level_as_a_ceiling_bounds_the_depth_from_behind_within_the_first_passage():
    import trimesh

    from facelift.surgery.triangulate import _on_convex_level

    box = trimesh.creation.box(extents=(0.1, 0.1, 0.1))
    box.apply_translation((0.0, 0.0, 1.0))
    hull = SimpleNamespace(V=np.asarray(box.vertices, float), F=np.asarray(box.faces, np.int64))
    n = 3
    O, D = np.zeros((n, 3)), np.tile([0.0, 0.0, 1.0], (n, 1))
    entry, exit_ = np.full(n, 0.95), np.full(n, 1.05)
    A = np.eye(4, 3)
    args = (O, D, entry, exit_, hull, A, A, np.full(4, 0.002), np.zeros(4), np.zeros(n))
    lam = np.array([0.97, 0.951, 1.2])  # deeper than the level, shallower, beyond the first passage (a hand's)
    sd = np.full(n, 0.004)
    placed, _ = _on_convex_level(lam, sd, *args, stat="q3")
    np.testing.assert_allclose(placed, 0.952, atol=2e-4)  # the level replaces every depth: 2 mm inside the box
    ceil, s2 = _on_convex_level(lam, sd, *args, stat="q3", ceiling=True)
    np.testing.assert_allclose(ceil[0], 0.952, atol=2e-4)
    assert ceil[1] == lam[1] and ceil[2] == lam[2] and s2[1] == sd[1] and s2[2] == sd[2]
