"""The landmark -> CP map and the multi-view check: pure functions, known answers (no model needed)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from facelift.detection import mapping as mp
from facelift.detection.detect import (PhotoDetection, best_views, consistent_views, merge_points,
                                      reproject_missing, unsure_to_one_view, write_points)
from facelift.errors import TemplateError
from facelift.geometry.cameras import look_at
from facelift.surgery.template import load_template


def test_mirror_names():
    assert mp.mirror_name("eye_inner_l") == "eye_inner_r"
    assert mp.mirror_name("tragus_r") == "tragus_l"
    assert mp.mirror_name("nose_tip") == "nose_tip"


def test_affine_solve_recovers_known_weights():
    rng = np.random.default_rng(0)
    K, n = 6, 200
    w = rng.normal(size=K)
    w /= w.sum()
    G = rng.normal(size=(n, 2, K))
    p = G @ w
    got = mp._solve_affine(G, p, np.ones(n), ridge=0.0)
    np.testing.assert_allclose(got, w, atol=1e-9)
    assert got.sum() == pytest.approx(1.0)
    # a ridge pulls toward the mean weights but keeps the constraint
    r = mp._solve_affine(G, p, np.ones(n), ridge=10.0)
    assert r.sum() == pytest.approx(1.0) and np.linalg.norm(r - 1 / K) < np.linalg.norm(w - 1 / K)


def test_threshold_separates_labels():
    x = np.array([-40, -30, -10, 0, 10, 30, 50.0])
    vis = x >= -10
    assert mp._fit_threshold(x, vis) == -10
    assert mp._fit_threshold(x, np.ones_like(vis)) == -np.inf


def _face(yaw_deg: float) -> np.ndarray:
    """(478, 3) fake landmarks: a random 3D cloud, contour points 234 / 454 at x = -/+ 1, turned by yaw (y axis)."""
    rng = np.random.default_rng(1)
    P = rng.normal(size=(478, 3)) * 0.3
    P[mp.RIGHT_CONTOUR] = [-1, 0, 0]
    P[mp.LEFT_CONTOUR] = [1, 0, 0]
    a = np.radians(yaw_deg)
    # camera on the subject's left (+x) at positive yaw: the left contour point comes nearer (smaller z)
    R = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
    return 200 * P @ R.T + [500, 500, 0]


@pytest.mark.parametrize("yaw", [-60, -20, 0, 35, 60])
def test_yaw_from_the_contour_points(yaw):
    assert float(mp.estimate_yaw(_face(yaw))) == pytest.approx(yaw, abs=1e-9)
    _, s = mp.face_frame(_face(yaw))
    assert float(s) == pytest.approx(400.0)


def test_shipped_map_is_complete_and_affine():
    t = load_template("makehuman")
    m = mp.load_map(t)
    assert m.names == tuple(t.cp_names)
    np.testing.assert_allclose(m.weights.sum(-1), 1.0, atol=1e-3)
    assert m.detectable.sum() >= 0.8 * len(m.names)
    # the map is symmetric by construction (mirrored training samples): left and right thresholds alike
    i, j = m.names.index("eye_outer_l"), m.names.index("eye_outer_r")
    assert abs(m.threshold[i] - m.threshold[j]) < 10


def test_map_is_equivariant_under_similarities():
    """Weights summing to one: moving, scaling and rotating the face in the image moves the CPs alike."""
    m = mp.load_map(load_template("makehuman"))
    L = _face(10.0)
    P, err = mp.map_points(L, m)
    a = np.radians(17)
    R2 = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    L2 = L.copy()
    L2[:, :2] = 1.5 * L[:, :2] @ R2.T + [40, -25]
    L2[:, 2] *= 1.5
    P2, err2 = mp.map_points(L2, m, yaw=float(mp.estimate_yaw(L)))
    np.testing.assert_allclose(P2, 1.5 * P @ R2.T + [40, -25], atol=1e-6)
    np.testing.assert_allclose(err2, 1.5 * err, rtol=1e-9, equal_nan=True)


def test_yaw_bins_interpolate_linearly():
    lo, hi, a = mp._bin_blend(np.array([-70.0, -60.0, -52.5, 0.0, 60.0]), np.asarray(mp.BINS_DEG))
    assert list(lo) == [0, 0, 0, 4, 7] and list(hi) == [1, 1, 1, 5, 8]
    np.testing.assert_allclose(a, [0, 0, 0.5, 0, 1])


def test_a_template_without_a_map_is_refused(tmp_path):
    class T:
        name, path, cp_names = "mine", tmp_path / "template.json", ["a"]

    with pytest.raises(TemplateError, match="no landmark_map.json"):
        mp.load_map(T)
    (tmp_path / "landmark_map.json").write_text(json.dumps({"control_points": {}, "yaw_bins_deg": [0]}))
    with pytest.raises(TemplateError, match="no entry for CP 'a'"):
        mp.load_map(T)


# ------------------------------------------------------------------ multi-view check

def _rig():
    X = np.array([[0.0, 0, 0], [0.03, 0.02, 0.01], [-0.03, 0.01, 0.0]])
    cams = {}
    for az in (-60, -30, 30, 60):
        a = np.radians(az)
        cams[f"c{az}"] = look_at(f"c{az}", 0.8 * np.array([np.sin(a), 0, np.cos(a)]), [0, 0, 0], [0, 1, 0],
                                 f=2000, width=1024, height=1024)
    pts = {v: {f"p{i}": c.project(X[i:i + 1])[0].tolist() for i in range(len(X))} for v, c in cams.items()}
    conf = {v: {p: 0.9 for p in pts[v]} for v in pts}
    return cams, pts, conf


def test_consistent_views_keep_consistent_points():
    cams, pts, conf = _rig()
    kept, out = consistent_views(cams, pts, conf, max_reprojection_px=2.0)
    assert out == [] and kept == pts


def test_a_wrong_view_is_dropped_and_reported():
    cams, pts, conf = _rig()
    pts["c30"]["p1"] = [pts["c30"]["p1"][0] + 40, pts["c30"]["p1"][1]]
    kept, out = consistent_views(cams, pts, conf, max_reprojection_px=2.0)
    assert [(o["camera"], o["cp"]) for o in out] == [("c30", "p1")]
    assert out[0]["error_px"] > 2
    assert "p1" not in kept["c30"] and all("p1" in kept[v] for v in ("c-60", "c-30", "c60"))
    assert "p1" in pts["c30"]  # the input is not changed


def test_two_disagreeing_views_lose_the_less_confident():
    cams, pts, conf = _rig()
    two = {v: pts[v] for v in ("c-30", "c30")}
    two["c-30"]["p0"] = [two["c-30"]["p0"][0], two["c-30"]["p0"][1] + 30]  # across the epipolar lines
    conf["c-30"]["p0"] = 0.2
    kept, out = consistent_views(cams, two, conf, max_reprojection_px=2.0)
    assert [(o["camera"], o["cp"]) for o in out] == [("c-30", "p0")]


def test_per_proposal_limits_keep_a_view_within_its_own_limit():
    cams, pts, conf = _rig()
    pts["c60"]["p1"] = [pts["c60"]["p1"][0] + 12, pts["c60"]["p1"][1]]
    _, out = consistent_views(cams, pts, conf, max_reprojection_px=2.0)
    assert [(o["camera"], o["cp"]) for o in out] == [("c60", "p1")]
    limits = {v: {"p1": 30.0} for v in cams}  # a CP expected to be 15 px off: limit 2 x 15 in every view
    kept, out = consistent_views(cams, pts, conf, max_reprojection_px=2.0, limits=limits)
    assert out == [] and all("p1" in kept[v] for v in cams)
    limits["c60"]["p1"] = 1.0  # now only that view's own limit is exceeded: it goes, the others stay
    kept, out = consistent_views(cams, pts, conf, max_reprojection_px=2.0, limits=limits)
    assert [(o["camera"], o["cp"]) for o in out] == [("c60", "p1")]


def _rig_map(names):
    """A map that only knows ``names`` and their visibility (``*_l``: seen when side * yaw >= 20 degrees)."""
    thr = np.array([20.0 if n.endswith("_l") else -np.inf for n in names])
    c = len(names)
    return mp.LandmarkMap(tuple(names), np.zeros((c, 1), int), np.ones((c, 1, 1)), np.array([0.0]),
                          np.zeros((c, 1)), thr, np.ones(c, bool), {})


def test_reprojection_fills_missing_and_unsure_views_only():
    cams, pts, conf = _rig()
    truth = {v: {p: list(uv) for p, uv in pv.items()} for v, pv in pts.items()}
    photos = {v: PhotoDetection(v, True, yaw_deg=float(v[1:])) for v in cams}
    lmap = _rig_map(["p0", "p1", "p2"])
    del pts["c60"]["p1"], conf["c60"]["p1"]  # gated there: no proposal
    pts["c30"]["p0"] = [pts["c30"]["p0"][0] + 15, pts["c30"]["p0"][1]]  # unsure and off
    conf["c30"]["p0"] = 0.1
    pts["c-30"]["p2"] = [pts["c-30"]["p2"][0] + 3, pts["c-30"]["p2"][1]]  # sure, a little off: kept
    out, oconf, rep = reproject_missing(cams, pts, conf, photos, lmap)
    got = {(r["camera"], r["cp"]): r for r in rep}
    assert set(got) == {("c60", "p1"), ("c30", "p0")}
    np.testing.assert_allclose(out["c60"]["p1"], truth["c60"]["p1"], atol=0.01)
    np.testing.assert_allclose(out["c30"]["p0"], truth["c30"]["p0"], atol=0.01)  # from the three sure views
    assert got[("c60", "p1")]["replaced"] is None and got[("c30", "p0")]["replaced"] == 0.1
    assert oconf["c60"]["p1"] == pytest.approx(0.9) and out["c-30"]["p2"] == pts["c-30"]["p2"]
    assert "p1" not in pts["c60"]  # the inputs are not changed


def test_reprojection_respects_visibility_missing_faces_and_single_views():
    cams, pts, conf = _rig()
    for v in pts:  # p0 renamed to a left CP, visible only from the left (yaw >= 20)
        pts[v]["q_l"], conf[v]["q_l"] = pts[v].pop("p0"), conf[v].pop("p0")
    lmap = _rig_map(["q_l", "p1", "p2"])
    photos = {v: PhotoDetection(v, True, yaw_deg=float(v[1:])) for v in cams}
    photos["c60"] = PhotoDetection("c60", False)  # no face found there
    for v in ("c-60", "c60"):
        del pts[v]["q_l"], pts[v]["p1"]
    for v in ("c-30", "c30"):
        del pts[v]["p2"]
    pts["c60"].pop("p2")  # p2 now in c-60 only: nothing to triangulate it from
    _, _, rep = reproject_missing(cams, pts, conf, photos, lmap)
    # q_l not into c-60 (hidden at yaw -60), nothing into c60 (no face), p2 nowhere (one view)
    assert {(r["camera"], r["cp"]) for r in rep} == {("c-60", "p1")}


def test_unsure_cps_keep_only_their_most_confident_view():
    pts = {v: {"sure": [0.0, 0.0], "unsure": [1.0, 1.0], "half": [2.0, 2.0]} for v in ("x", "y", "z")}
    pts["x"]["alone"] = [3.0, 3.0]
    conf = {"x": {"sure": 0.9, "unsure": 0.2, "half": 0.9, "alone": 0.1},
            "y": {"sure": 0.5, "unsure": 0.3, "half": 0.1},
            "z": {"sure": 0.4, "unsure": 0.1, "half": 0.2}}
    kept, dropped = unsure_to_one_view(pts, conf, min_confidence=0.4)
    assert all("sure" in kept[v] for v in pts)  # three views >= 0.4
    assert [v for v in pts if "unsure" in kept[v]] == ["y"]  # none >= 0.4: its best view only
    assert [v for v in pts if "half" in kept[v]] == ["x"]  # one >= 0.4: not enough to triangulate
    assert "alone" in kept["x"]  # a single view stays
    assert sorted((d["cp"], d["camera"]) for d in dropped) == [("half", "y"), ("half", "z"), ("unsure", "x"),
                                                               ("unsure", "z")]
    assert "unsure" in pts["x"]  # the input is not changed


def test_best_views_drop_weak_views_but_keep_two():
    pts = {v: {"a": [0.0, 0.0], "b": [1.0, 1.0]} for v in ("x", "y", "z")}
    conf = {"x": {"a": 0.9, "b": 0.2}, "y": {"a": 0.3, "b": 0.1}, "z": {"a": 0.8, "b": 0.05}}
    kept, dropped = best_views(pts, conf, relative=0.5)
    assert set(kept["y"]) == {"b"} and set(kept["x"]) == {"a", "b"} and set(kept["z"]) == {"a"}
    assert sorted((d["camera"], d["cp"]) for d in dropped) == [("y", "a"), ("z", "b")]
    assert best_views(pts, conf, relative=0.0) == (pts, []) and "a" in pts["y"]  # the input is not changed


def test_the_crop_fallback_shifts_landmarks_back(monkeypatch):
    from facelift.detection.landmarks import CROP_SCALE, FaceLandmarker

    lm = FaceLandmarker.__new__(FaceLandmarker)  # no model: the two model calls are stubbed
    seen = []

    def mesh(rgb):
        seen.append(rgb.shape)
        return None if rgb.shape[:2] == (600, 800) else np.zeros((478, 3))  # the whole photo: no face

    monkeypatch.setattr(lm, "_mesh_points", mesh, raising=False)
    monkeypatch.setattr(lm, "face_box", lambda rgb: (300.0, 200.0, 100.0, 80.0), raising=False)
    img = np.zeros((600, 800, 3), np.uint8)
    assert lm.landmarks(img, fallback=False) is None and len(seen) == 1
    P = lm.landmarks(img)
    half = 0.5 * CROP_SCALE * 100
    assert len(seen) == 3 and seen[-1] == (150, 150, 3)
    assert np.allclose(P[0], [round(350 - half), round(240 - half), 0.0])


# ------------------------------------------------------------------ merging and writing

def test_merge_keeps_user_clicks_unless_asked():
    clicks = {"a": {"nose_tip": [1.0, 2.0]}}
    det = {"a": {"nose_tip": [5.0, 5.0], "chin": [3.0, 4.0]}, "b": {"chin": [7.0, 8.0]}}
    m, added, kept = merge_points(clicks, det)
    assert m["a"]["nose_tip"] == [1.0, 2.0] and m["a"]["chin"] == [3.0, 4.0] and m["b"]["chin"] == [7.0, 8.0]
    assert (added, kept) == (2, 1)
    m2, added2, kept2 = merge_points(clicks, det, overwrite=True)
    assert m2["a"]["nose_tip"] == [5.0, 5.0] and (added2, kept2) == (3, 0)
    assert clicks == {"a": {"nose_tip": [1.0, 2.0]}}
    # a click no detection meets is kept too, and counted (it once was not)
    more = {"a": {"nose_tip": [1.0, 2.0], "throat": [9.0, 9.0]}, "c": {"chin": [0.0, 1.0]}}
    assert merge_points(more, det)[1:] == (2, 3) and merge_points(more, det, overwrite=True)[1:] == (3, 2)


def test_write_points_keeps_a_backup_and_every_other_field(tmp_path):
    p = tmp_path / "case.json"
    doc = {"facelift_case": 1, "units": "m", "body": "b.ply", "cameras": {"a": {}}, "points_2d": {}, "z": [1, 2]}
    p.write_text(json.dumps(doc))
    old = p.read_bytes()
    path, backup = write_points(p, {"a": {"chin": [1.5, 2.5]}})
    assert backup.read_bytes() == old
    new = json.loads(path.read_text())
    assert new["points_2d"] == {"a": {"chin": [1.5, 2.5]}}
    assert list(new) == list(doc) and {k: v for k, v in new.items() if k != "points_2d"} == \
        {k: v for k, v in doc.items() if k != "points_2d"}
