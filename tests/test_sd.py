"""Per-CP sigma: the RMS 3D error each placed CP claims (surgery.triangulate, benchmarks/results/sd.md)."""
from types import SimpleNamespace

import numpy as np
import pytest

from facelift.geometry.mesh import Mesh
from facelift.surgery.triangulate import (MEDIAN_TO_SD_2D, OCCLUDED_MIN_M, click_noise_px, click_sd_px, lateral_sd,
                                          occluded_warnings, place_cps, triangulated_radius)

from test_triangulate import random_rotation, sphere, sphere_rig


def test_lateral_sd_is_pixel_sd_times_depth_over_focal():
    assert lateral_sd(2.0, 1.5, 1500.0) == pytest.approx(2e-3)
    np.testing.assert_allclose(lateral_sd(np.array([1.0, 4.0]), np.array([1.0, 0.5]), 1000.0), [1e-3, 2e-3])


def test_two_perpendicular_rays_give_the_known_covariance():
    # rays along z and x through the origin, lateral sd l: information diag(1, 2, 1) / l^2 -> trace Cov = 2.5 l^2
    l = 1e-3
    r = triangulated_radius(np.zeros((1, 3)), np.array([[0.0, 0.0, -1.0], [-1.0, 0.0, 0.0]]),
                            np.array([[True, True]]), np.full((1, 2), l))
    assert r[0] == pytest.approx(np.sqrt(2.5) * l, rel=1e-9)
    # at angle theta the in-plane part is 2 l^2 / sin^2 theta: 30 degrees -> 8 l^2, + l^2 / 2 out of the plane
    th = np.radians(30.0)
    C = np.array([[0.0, 0.0, -1.0], [-np.sin(th), 0.0, -np.cos(th)]])
    r = triangulated_radius(np.zeros((1, 3)), C, np.array([[True, True]]), np.full((1, 2), l))
    assert r[0] == pytest.approx(np.sqrt(8.5) * l, rel=1e-9)
    # one view: no triangulation, NaN; a third view only shrinks it
    assert np.isnan(triangulated_radius(np.zeros((1, 3)), C, np.array([[True, False]]), np.full((1, 2), l))[0])
    C3 = np.vstack([C, [[0.0, -1.0, 0.0]]])
    r3 = triangulated_radius(np.zeros((1, 3)), C3, np.ones((1, 3), bool), np.full((1, 3), l))
    assert r3[0] < r[0]


def test_click_sd_px_takes_the_given_sd_else_the_default():
    S = click_sd_px(["a", "b"], ["v0", "v1"], {"v1": {"a": 7.0, "b": float("nan")}}, 0.5)
    np.testing.assert_array_equal(S, [[0.5, 7.0], [0.5, 0.5]])
    assert MEDIAN_TO_SD_2D == pytest.approx(1.17741, abs=1e-5)  # a 2D normal's median radius, per axis sd


def _one_view_case(rng):
    X, cams = sphere_rig(rng)
    s, R, t = 0.9, random_rotation(rng), np.array([0.1, 0.3, -0.2])
    T = (X - t) @ R / s  # X = s R T + t exactly: the prediction is exact
    names = [f"cp{i}" for i in range(len(X))]
    pts = {v: {n: c.project(X[i:i + 1])[0] for i, n in enumerate(names)} for v, c in cams.items()}
    for n in names[20:]:
        for v in ("v1", "v2"):
            pts[v].pop(n)
    return X, cams, T, names, pts


def test_a_one_view_cps_sigma_holds_its_detections_lateral_sd_and_x_does_not_move():
    rng = np.random.default_rng(11)
    X, cams, T, names, pts = _one_view_case(rng)
    S = sphere(0.1, subdivisions=6)
    base = place_cps(cams, pts, names, T, S, predictor="similarity")
    sd_px = {"v0": {"cp21": 3.0}}
    tri = place_cps(cams, pts, names, T, S, predictor="similarity", points_2d_sd_px=sd_px)
    np.testing.assert_array_equal(tri.X, base.X)  # report-only
    # and the seam's trust rule keeps the sd it was measured with (the depth's alone)
    np.testing.assert_array_equal(tri.trust_sigma_mm, base.trust_sigma_mm)
    i = names.index("cp21")
    z = cams["v0"].depth(tri.X[i:i + 1])[0]
    f = 0.5 * (cams["v0"].K[0, 0] + cams["v0"].K[1, 1])
    # exact clicks and an exact fit: no depth sd, so the radius is the two lateral axes: sqrt(2) 3 px z / f
    assert tri.sigma_mm[i] == pytest.approx(1e3 * np.sqrt(2.0) * 3.0 * z / f, rel=1e-3)
    assert base.sigma_mm[i] < 1e-3
    others = [k for k in range(20, len(names)) if k != i]
    np.testing.assert_allclose(tri.sigma_mm[others], base.sigma_mm[others])


def test_a_one_view_cp_behind_a_hand_is_warned_of():
    rng = np.random.default_rng(11)
    X, cams, T, names, pts = _one_view_case(rng)
    head = sphere(0.1, subdivisions=5)
    cp = names.index("cp22")
    c = cams["v0"].center
    d = (X[cp] - c) / np.linalg.norm(X[cp] - c)
    hand = sphere(0.02, centre=X[cp] - 0.07 * d, subdivisions=3)  # 5-9 cm in front of it on its ray
    both = Mesh(np.vstack([head.V, hand.V]), np.vstack([head.F, hand.F + len(head.V)]))
    tri = place_cps(cams, pts, names, T, both, predictor="similarity")
    clean = place_cps(cams, pts, names, T, head, predictor="similarity")
    def warned(t):
        return {w.split("'")[1]: w for w in t.warnings if "behind the visual hull" in w or "enters it again" in w}

    before = warned(clean)  # CPs clicked on the ball's far side: their rays cross the ball first
    assert "cp22" not in before
    new = {n: w for n, w in warned(tri).items() if n not in before}
    # exactly the one-view CPs whose ray in v0 crosses the hand (cp22, and a neighbour 0.8 degrees off it)
    crossing = set()
    for n in names[20:]:
        k = names.index(n)
        u = (X[k] - c) / np.linalg.norm(X[k] - c)
        h = hand.V.mean(axis=0) - c
        if np.linalg.norm(h - (h @ u) * u) < 0.02:
            crossing.add(n)
    assert "cp22" in crossing and set(new) == crossing, tri.warnings
    assert "'v0'" in new["cp22"] and "90 mm" in new["cp22"]
    assert np.linalg.norm(tri.X[cp] - X[cp]) < 1e-3  # at the (exact) prediction, not on the hand


def test_occluded_warnings_name_only_cps_past_the_limit():
    w = occluded_warnings(["a", "b", "c"], ["v0", "v1", "v2"], np.array([0.05, 0.01, np.nan]), limit=OCCLUDED_MIN_M)
    assert len(w) == 1 and "'a'" in w[0] and "50 mm" in w[0] and "'v0'" in w[0]


def test_auto_case_passes_the_detections_expected_errors_as_per_axis_sd():
    from facelift.detection.detect import detected_sd_px

    det = SimpleNamespace(photos={"v0": SimpleNamespace(expected_px=np.array([MEDIAN_TO_SD_2D * 10.0, np.nan, 4.0])),
                                  "v1": SimpleNamespace(expected_px=np.zeros(0))})
    out = detected_sd_px(det, ["a", "b", "c"], {"v0": ["a", "b"], "v1": ["a"]})
    assert out == {"v0": {"a": pytest.approx(10.0)}, "v1": {}}


def test_triangulate_case_reads_the_cases_detection_sd():
    import dataclasses
    from pathlib import Path

    from facelift.io.case import load_case
    from facelift.surgery.pipeline import triangulate_case

    case = load_case(Path(__file__).resolve().parents[1] / "examples/demo/case.json")
    base = triangulate_case(case)
    cp = "nose_tip"
    raw = {**case.raw, "points_2d_sd_px": {v: {cp: 20.0} for v in case.points_2d}}
    tri = triangulate_case(dataclasses.replace(case, raw=raw))
    np.testing.assert_array_equal(tri.X, base.X)
    i = tri.names.index(cp)
    # every view at 20 px instead of the clicks' measured noise: the radius grows by exactly that ratio
    assert set(base.source) == {"triangulated"}
    noise = click_noise_px(base)
    assert 0.05 < noise < 3.0
    assert tri.sigma_mm[i] == pytest.approx(base.sigma_mm[i] * 20.0 / noise, rel=1e-9)
    others = [k for k, n in enumerate(tri.names) if n != cp]
    np.testing.assert_allclose(tri.sigma_mm[others], base.sigma_mm[others])
    np.testing.assert_array_equal(tri.trust_sigma_mm, base.trust_sigma_mm)


def test_exact_clicks_and_rays_from_one_direction_do_not_crash_the_radius():
    """Review: a zero residual (lateral sd 0) made the information infinite and eigvalsh raised; rays from one
    direction gave 1e150 mm instead of an infinite radius."""
    C = np.array([[0.0, 0.0, -1.0], [-1.0, 0.0, 0.0]])
    r = triangulated_radius(np.zeros((1, 3)), C, np.array([[True, True]]), np.zeros((1, 2)))
    assert np.isfinite(r[0]) and r[0] < 1e-8
    r = triangulated_radius(np.zeros((1, 3)), C, np.array([[True, True]]), np.full((1, 2), 1e-160))
    assert np.isfinite(r[0])
    same = np.array([[0.0, 0.0, -1.0], [0.0, 0.0, -2.0]])  # both cameras on one ray through the point
    assert np.isinf(triangulated_radius(np.zeros((1, 3)), same, np.array([[True, True]]), np.full((1, 2), 1e-3))[0])


def test_the_seam_trust_rule_reads_the_sigma_it_was_tuned_on():
    """Review: geometry is bit-identical because pipeline._seam_sigma reads trust_sigma_mm (the sd before sd.md), not
    the report's radius; nothing else held it."""
    from pathlib import Path

    from facelift.io.case import load_case
    from facelift.surgery.pipeline import _seam_sigma, triangulate_case

    case = load_case(Path(__file__).resolve().parents[1] / "examples/demo/case.json")
    tri = triangulate_case(case)
    s = _seam_sigma(case, tri)
    T = case.template
    row = {n: i for i, n in enumerate(tri.names)}
    got = np.array([s[T.cp_names.index(n)] for n in tri.names])
    np.testing.assert_allclose(got, np.asarray(tri.trust_sigma_mm, float) / 1000.0)
    assert not np.allclose(got, np.asarray(tri.sigma_mm, float) / 1000.0)
    assert len(row) == len(tri.names)
