import numpy as np
import pytest

from facelift.geometry.cameras import look_at
from facelift.errors import TriangulationError
from facelift.surgery.triangulate import triangulate_cps


def rig(n, *, dist=False, radius=1.0):
    cams = {}
    for k, az in enumerate(np.linspace(-40, 40, n)):
        a = np.radians(az)
        eye = np.array([np.sin(a), 0.05 * k, np.cos(a)]) * radius
        d = [0.08, -0.02, 0.001, -0.0015, 0.003] if dist and k % 2 == 0 else None
        cams[f"v{k}"] = look_at(f"v{k}", eye, [0, 0, 0], [0, 1, 0], f=1400, width=1024, height=1024, dist=d)
    return cams


def points(c=28, seed=0):
    return np.random.default_rng(seed).normal(size=(c, 3)) * 0.08


def clicks(cams, X, noise=0.0, seed=1):
    rng = np.random.default_rng(seed)
    return {n: {f"cp{i}": c.project(X[i:i + 1])[0] + rng.normal(size=2) * noise for i in range(len(X))}
            for n, c in cams.items()}


@pytest.mark.parametrize("n", [2, 3, 5, 8, 16])
@pytest.mark.parametrize("dist", [False, True])
def test_exact_points_come_back(n, dist):
    cams = rig(n, dist=dist)
    X = points()
    tri = triangulate_cps(cams, clicks(cams, X))
    order = np.argsort([int(s[2:]) for s in tri.names])
    assert np.abs(tri.X[order] - X).max() <= 1e-9 * np.abs(X).max()
    assert np.nanmax(tri.errors) < 1e-6
    assert tri.warnings == []


def test_noise_consistent_with_geometry():
    cams = rig(2)
    X = points(200)
    tri = triangulate_cps(cams, clicks(cams, X, noise=1.0))
    order = np.argsort([int(s[2:]) for s in tri.names])
    err3d = np.linalg.norm(tri.X[order] - X, axis=1)
    # 1 px at f=1400 and 1 m is ~0.7 mm laterally; depth error ~ lateral / sin(angle) with 80 deg baseline
    assert np.median(err3d) < 2e-3
    assert err3d.max() < 8e-3
    # reprojection residuals: 2 views x 2 coords - 3 dof = 1 dof per point -> rms about 1/sqrt(2) px
    assert 0.4 < np.sqrt(np.nanmean(tri.errors ** 2)) < 1.0


def test_more_views_reduce_error():
    X = points(200)
    e = []
    for n in (2, 8):
        cams = rig(n)
        tri = triangulate_cps(cams, clicks(cams, X, noise=1.0))
        order = np.argsort([int(s[2:]) for s in tri.names])
        e.append(np.median(np.linalg.norm(tri.X[order] - X, axis=1)))
    assert e[1] < e[0]


def test_views_may_miss_points():
    cams = rig(4)
    X = points(10)
    pts = clicks(cams, X)
    del pts["v0"]["cp3"], pts["v1"]["cp3"]
    tri = triangulate_cps(cams, pts)
    i = tri.names.index("cp3")
    assert np.sum(~np.isnan(tri.errors[i])) == 2
    assert np.allclose(tri.X[i], X[3], atol=1e-9)


def test_errors_and_warnings():
    cams = rig(2)
    X = points(5)
    pts = clicks(cams, X)
    del pts["v1"]["cp2"]
    with pytest.raises(TriangulationError, match="'cp2' is clicked in 1 view"):
        triangulate_cps(cams, pts, names=[f"cp{i}" for i in range(5)])
    pts = clicks(cams, X)
    pts["v0"]["cp1"] = pts["v0"]["cp1"] + [0.0, 25.0]
    tri = triangulate_cps(cams, pts)
    assert any("cp1" in w and "reprojection error" in w for w in tri.warnings)
    with pytest.raises(TriangulationError, match="unknown camera"):
        triangulate_cps(cams, {"nope": {}})


def test_small_angle_warning_and_behind_camera():
    cams = {"a": look_at("a", [0, 0, 1], [0, 0, 0], [0, 1, 0], f=1000, width=800, height=800),
            "b": look_at("b", [0.01, 0, 1], [0, 0, 0], [0, 1, 0], f=1000, width=800, height=800)}
    X = np.array([[0.0, 0.01, 0.0]])
    tri = triangulate_cps(cams, clicks(cams, X))
    assert any("rays meet" in w for w in tri.warnings)
    # clicks consistent with a point behind both cameras
    Xb = np.array([[0.0, 0.0, 3.0]])
    ca, cb = cams["a"], cams["b"]
    pts = {"a": {"p": ca.K[:2, :2] @ (ca.to_camera(Xb)[0, :2] / ca.to_camera(Xb)[0, 2]) + ca.K[:2, 2]},
           "b": {"p": cb.K[:2, :2] @ (cb.to_camera(Xb)[0, :2] / cb.to_camera(Xb)[0, 2]) + cb.K[:2, 2]}}
    with pytest.raises(TriangulationError, match="behind camera"):
        triangulate_cps(cams, pts)


# ---------------------------------------------------------------- CPs seen once or never

from facelift.surgery.triangulate import (depth_on_ray, fit_template_predictor, hull_intervals, place_cps,
                                          placement_shortfall, ray_mesh_hits)


def sphere(radius=0.1, centre=(0.0, 0.0, 0.0), subdivisions=5):
    import trimesh

    from facelift.geometry.mesh import Mesh

    s = trimesh.creation.icosphere(subdivisions=subdivisions)
    return Mesh(np.asarray(s.vertices) * radius + centre, np.asarray(s.faces))


def test_ray_hits_a_sphere_where_the_algebra_says():
    r, c = 0.1, np.array([0.02, -0.01, 0.03])
    S = sphere(r, c)
    rng = np.random.default_rng(0)
    O = rng.normal(size=(20, 3))
    O = c + 1.5 * O / np.linalg.norm(O, axis=1, keepdims=True)
    w = rng.normal(size=(20, 3))
    aim = c + 0.09 * rng.uniform(size=(20, 1)) * w / np.linalg.norm(w, axis=1, keepdims=True)  # rays through the ball
    D = aim - O
    D /= np.linalg.norm(D, axis=1, keepdims=True)
    entry, exit_ = hull_intervals(ray_mesh_hits(O, D, S.V, S.F))
    b = np.einsum("ij,ij->i", D, O - c)
    disc = np.sqrt(b ** 2 - (np.sum((O - c) ** 2, axis=1) - r ** 2))
    # the icosphere is inscribed in the sphere: within its sagitta (r (1 - cos(edge/2r)), < 0.1 mm here)
    assert np.all(np.abs(entry - (-b - disc)) < 2e-4)
    assert np.all(np.abs(exit_ - (-b + disc)) < 2e-4)
    assert np.all(entry > -b - disc - 1e-12)  # the inscribed mesh is hit behind the true sphere, never in front
    # a ray that passes beside the sphere, and one pointing away from it, miss
    miss = ray_mesh_hits(np.array([[0.0, 0.5, 1.0], [0.0, 0.0, 1.0]]), np.array([[0.0, 0.0, -1.0], [0.0, 0.0, 1.0]]),
                         S.V, S.F)
    assert [len(h) for h in miss] == [0, 0]


def test_depth_on_ray_is_the_truncated_normal():
    from scipy.stats import truncnorm

    lam_pred = np.array([1.00, 1.00, 1.00, 1.00])
    sigma = np.array([0.01, 0.01, 0.01, 0.01])
    entry = np.array([0.90, 1.00, 1.03, np.nan])
    lam, sd = depth_on_ray(lam_pred, sigma, entry)
    # the bound far in front: the prediction; on it: the prediction; behind it: the bound; no hull: the prediction
    assert np.allclose(lam, [1.00, 1.00, 1.03, 1.00])
    for i in range(3):
        a = (entry[i] - lam_pred[i]) / sigma[i]
        assert sd[i] == pytest.approx(truncnorm(a, np.inf, loc=lam_pred[i], scale=sigma[i]).std(), rel=1e-6)
    assert sd[0] == pytest.approx(0.01, rel=1e-6) and sd[3] == pytest.approx(0.01)
    assert sd[1] == pytest.approx(0.01 * np.sqrt(1 - 2 / np.pi), rel=1e-6)
    assert sd[2] < sd[1] < sd[0]


def random_rotation(rng):
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    return q * np.sign(np.linalg.det(q))


@pytest.mark.parametrize("method", ["similarity", "rbf"])
def test_prediction_with_a_known_similarity(method):
    rng = np.random.default_rng(3)
    T = rng.normal(size=(30, 3)) * 0.07
    s, R, t = 1.3, random_rotation(rng), np.array([0.4, -0.2, 1.6])
    X = s * T @ R.T + t
    pred, loo = fit_template_predictor(T[:20], X[:20], method=method)
    assert np.abs(pred(T[20:]) - X[20:]).max() < 1e-9
    assert np.abs(loo).max() < 1e-9
    # with 1 mm noise on the anchors, held-out points come within a few mm, and the leave-one-out
    # residuals measure that noise (their RMS per axis is about the noise, not zero and not far above)
    Xn = X + rng.normal(scale=1e-3, size=X.shape)
    pred, loo = fit_template_predictor(T[:20], Xn[:20], method=method)
    assert np.abs(pred(T[20:]) - X[20:]).max() < 4e-3
    assert 0.7e-3 < np.sqrt(np.mean(loo ** 2)) < 2e-3


def test_rbf_corrects_a_smooth_local_deviation():
    rng = np.random.default_rng(5)
    T = rng.uniform(-0.08, 0.08, size=(40, 3))
    bump = lambda P: np.array([0.0, 0.0, 0.006]) * np.exp(-np.sum((P - [0.04, 0, 0]) ** 2, axis=1) / 0.03 ** 2)[:, None]
    X = T + bump(T)
    q = np.array([[0.045, 0.005, 0.0]])
    e_sim = np.linalg.norm(fit_template_predictor(T, X, method="similarity")[0](q) - (q + bump(q)))
    e_rbf = np.linalg.norm(fit_template_predictor(T, X, method="rbf")[0](q) - (q + bump(q)))
    assert e_rbf < 0.5 * e_sim


def test_placement_shortfall_counts_and_spread():
    from facelift.surgery.template import load_template

    t = load_template("makehuman")
    P = t.cp_positions()
    assert placement_shortfall(P, np.ones(len(P), bool)) is None
    few = np.zeros(len(P), bool)
    few[:3] = True
    assert "3 CP(s)" in placement_shortfall(P, few)
    # the eye corners and lids: a horizontal band, too little spread to place the face
    eyes = np.zeros(len(P), bool)
    eyes[[t.cp_index(n) for n in ("eye_inner_l", "eye_inner_r", "eye_outer_l", "eye_outer_r", "eyelid_upper_l",
                                  "eyelid_upper_r", "eyelid_lower_l", "eyelid_lower_r")]] = True
    assert "too close together or along a line" in placement_shortfall(P, eyes)
    # the midline CPs (forehead ... chin_under) lie in a plane, which is enough (bench_views.py measures it)
    mid = np.zeros(len(P), bool)
    mid[[t.cp_index(n) for n in ("forehead", "nasion", "nose_tip", "subnasale", "lip_upper", "lip_lower",
                                 "chin", "chin_under")]] = True
    assert placement_shortfall(P, mid) is None


def sphere_rig(rng, n_cams=3):
    """A head-sized ball, CPs on its front half, cameras in front of it."""
    r, c = 0.1, np.array([0.0, 0.0, 0.0])
    u = rng.normal(size=(30, 3))
    u[:, 2] = np.abs(u[:, 2]) + 0.5  # the front (+z)
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    X = c + r * u
    cams = {}
    for k, az in enumerate(np.linspace(-35, 35, n_cams)):
        a = np.radians(az)
        cams[f"v{k}"] = look_at(f"v{k}", [0.8 * np.sin(a), 0.0, 0.8 * np.cos(a)], c, [0, 1, 0], f=1500,
                                width=1024, height=1024)
    return X, cams


def test_one_view_and_unseen_cps_on_a_sphere():
    """A similarity maps template CPs exactly onto a ball; the ball is the hull: the answer is known."""
    rng = np.random.default_rng(11)
    X, cams = sphere_rig(rng)
    S = sphere(0.1, subdivisions=6)
    s, R, t = 0.9, random_rotation(rng), np.array([0.1, 0.3, -0.2])
    T = (X - t) @ R / s  # template positions: X = s R T + t exactly
    names = [f"cp{i}" for i in range(len(X))]
    pts = {v: {n: c.project(X[i:i + 1])[0] for i, n in enumerate(names)} for v, c in cams.items()}
    one = names[20:26]
    none = names[26:]
    for n in one:
        for v in ("v1", "v2"):
            pts[v].pop(n)
    for n in none:
        for v in cams:
            pts[v].pop(n)
    tri = place_cps(cams, pts, names, T, S, predictor="similarity")
    assert tri.names == tuple(names)
    src = dict(zip(tri.names, tri.source))
    assert [src[n] for n in names] == ["triangulated"] * 20 + ["one_view_hull"] * 6 + ["predicted"] * 4
    err = np.linalg.norm(tri.X - X, axis=1)
    assert err[:20].max() < 1e-8
    # exact similarity: exact prediction, then onto the inscribed icosphere it lies just outside of (sagitta)
    assert err[26:].max() < 2e-5
    # on the ray at the predicted depth, unless the inscribed icosphere's first hit lies behind it
    # (by its sagitta, 5 um, over the cosine of the ray's incidence)
    assert err[20:26].max() < 1e-4
    assert np.all(tri.sigma_mm[20:] < 1e-3)  # LOO residuals of an exact fit: no uncertainty
    assert np.isnan(tri.errors[20, 1]) and tri.errors[20, 0] < 1e-6
    rows = {r["cp"]: r for r in tri.table()}
    assert rows["cp20"]["source"] == "one_view_hull" and rows["cp29"]["n_views"] == 0


def test_hull_bound_moves_a_prediction_that_lies_in_front_of_the_hull():
    """The template predicts the CPs 2 cm in front of the ball: the one-view CPs go back to the ball's surface."""
    rng = np.random.default_rng(12)
    X, cams = sphere_rig(rng)
    S = sphere(0.1, subdivisions=6)
    names = [f"cp{i}" for i in range(len(X))]
    T = X.copy()
    T[20:] = X[20:] * 1.2  # the template's version of these CPs sticks out of the person
    pts = {v: {n: c.project(X[i:i + 1])[0] for i, n in enumerate(names)} for v, c in cams.items()}
    for n in names[20:]:
        for v in ("v1", "v2"):
            pts[v].pop(n)
    tri = place_cps(cams, pts, names, T, S, predictor="similarity")
    r = np.linalg.norm(tri.X[20:], axis=1)
    assert np.all(np.abs(r - 0.1) < 2e-4)  # on the hull (the icosphere is inscribed: 0.04 mm sagitta)
    assert np.linalg.norm(tri.X[20:] - X[20:], axis=1).max() < 1e-3
    # 2 cm out radially is more than 5 mm along the ray except at grazing incidence: most are reported, by name
    warned = [w.split("'")[1] for w in tri.warnings if "in front of the visual hull" in w]
    assert len(warned) >= 8 and set(warned) <= set(names[20:])


def test_too_few_anchors_names_the_cps():
    rng = np.random.default_rng(13)
    X, cams = sphere_rig(rng)
    names = [f"cp{i}" for i in range(len(X))]
    pts = {v: {n: c.project(X[i:i + 1])[0] for i, n in enumerate(names)} for v, c in cams.items()}
    for n in names[3:]:
        pts["v1"].pop(n)
        pts["v2"].pop(n)
    with pytest.raises(TriangulationError, match=r"3 CP\(s\) have a 3D position .*clicked in one photograph: cp3, cp4"):
        place_cps(cams, pts, names, X, sphere(0.1, subdivisions=3))


def test_given_points_are_anchors():
    """CPs given in 3D (points_3d) anchor the template like triangulated ones."""
    rng = np.random.default_rng(14)
    X, cams = sphere_rig(rng)
    S = sphere(0.1, subdivisions=6)
    names = [f"cp{i}" for i in range(len(X))]
    given = {n: X[i] for i, n in enumerate(names[:10])}
    pts = {"v0": {n: cams["v0"].project(X[i:i + 1])[0] for i, n in enumerate(names) if i >= 10}, "v1": {}, "v2": {}}
    tri = place_cps(cams, pts, names[10:], X, S, given=given, template_names=names, predictor="similarity")
    assert set(tri.source) == {"one_view_hull"}
    assert np.linalg.norm(tri.X - X[10:], axis=1).max() < 1e-4
    with pytest.raises(TriangulationError, match="3 CP"):
        place_cps(cams, pts, names[10:], X, S, given=dict(list(given.items())[:3]), template_names=names)


def test_predictions_outside_the_hull_come_to_its_surface():
    from facelift.surgery.triangulate import into_hull

    S = sphere(0.1, subdivisions=5)
    P = np.array([[0.0, 0.0, 0.15], [0.0, 0.05, 0.0], [0.2, 0.0, 0.0]])
    Q = into_hull(P, S)
    assert np.allclose(Q[1], P[1])  # inside: unchanged
    assert np.linalg.norm(Q[0]) == pytest.approx(0.1, abs=1e-4) and np.allclose(Q[0][:2], 0, atol=1e-3)
    assert np.linalg.norm(Q[2]) == pytest.approx(0.1, abs=1e-4)


def _demo_clicks():
    from facelift.io.case import load_case
    from conftest import DEMO

    case = load_case(DEMO)
    return case.cameras, {v: dict(p) for v, p in case.raw["points_2d"].items()}


def test_a_wrong_click_among_several_views_is_dropped():
    """The reviewer's case: one click of the demo's nose tip moved 268 px in one of its 4 views. It is dropped
    (named in a warning), the CP lands where the other views put it, and no other click is touched."""
    cams, pts = _demo_clicks()
    ref = triangulate_cps(cams, pts)
    pts["face_left_30"]["nose_tip"] = [300.0, 900.0]
    tri = triangulate_cps(cams, pts)
    i, j = tri.names.index("nose_tip"), tri.views.index("face_left_30")
    assert np.isnan(tri.errors[i, j])
    assert [w for w in tri.warnings if "dropped" in w] == [
        w for w in tri.warnings if w.startswith("CP 'nose_tip': click in view 'face_left_30' dropped")]
    assert len([w for w in tri.warnings if "dropped" in w]) == 1
    assert np.linalg.norm(tri.X[i] - ref.X[i]) < 1e-3  # within a millimetre of the clean triangulation
    others = np.arange(len(tri.names)) != i
    assert np.allclose(tri.X[others], ref.X[others])
    # without the drop the wrong click drags the point off (the reviewer measured 91-96 px on the good views)
    raw = triangulate_cps(cams, pts, drop_frac=0)
    assert np.nanmax(raw.errors[i]) > 50 and np.linalg.norm(raw.X[i] - ref.X[i]) > 5e-3


def test_clean_clicks_and_two_views_keep_every_click():
    cams, pts = _demo_clicks()
    assert not [w for w in triangulate_cps(cams, pts).warnings if "dropped" in w]
    two = {v: pts[v] for v in ("face_left_30", "face_right_30")}
    two["face_left_30"] = dict(two["face_left_30"], nose_tip=[300.0, 900.0])
    tri = triangulate_cps(cams, two)
    assert not np.isnan(tri.errors[tri.names.index("nose_tip")]).any()  # two views: it cannot be told which
    assert any(w.startswith("CP 'nose_tip': reprojection error") for w in tri.warnings)


def test_one_view_cps_stand_off_a_loose_hull():
    """A hull 5 mm bigger than the person: one-view CPs end up near the person's ball, not on the hull.

    The anchors (triangulated on the inner ball) measure the looseness, 5 mm; a prediction in front of
    the hull is put ``offset / cos`` behind the ray's entry (:func:`hull_standoff`), i.e. about on the
    inner ball; with ``hull_offset=0`` it stays on the hull, 5 mm out.
    """
    rng = np.random.default_rng(13)
    X, cams = sphere_rig(rng)  # the person: radius 0.1
    S = sphere(0.105, subdivisions=6)  # the visual hull, 5 mm loose
    names = [f"cp{i}" for i in range(len(X))]
    ray = X - cams["v0"].center
    ray /= np.linalg.norm(ray, axis=1, keepdims=True)
    one = np.flatnonzero(np.einsum("ij,ij->i", -ray, X / 0.1) > 0.3)[-8:]  # facing v0, not grazing
    assert len(one) >= 6
    T = X.copy()
    T[one] = X[one] - 0.03 * ray[one]  # predicted 3 cm in front along the ray: the bound decides
    pts = {v: {n: c.project(X[i:i + 1])[0] for i, n in enumerate(names)} for v, c in cams.items()}
    for i in one:
        for v in ("v1", "v2"):
            pts[v].pop(names[i])
    new = place_cps(cams, pts, names, T, S, predictor="similarity")
    old = place_cps(cams, pts, names, T, S, predictor="similarity", hull_offset=0.0)
    assert {new.source[i] for i in one} == {"one_view_hull"}
    r_new = np.linalg.norm(new.X[one], axis=1)
    r_old = np.linalg.norm(old.X[one], axis=1)
    assert np.all(np.abs(r_old - 0.105) < 2e-4)  # the hull alone: on the hull
    assert np.all(np.abs(r_new - 0.1) < 1.5e-3), r_new  # the stand-off: near the person (plane approximation)
    err_new = np.linalg.norm(new.X[one] - X[one], axis=1)
    err_old = np.linalg.norm(old.X[one] - X[one], axis=1)
    assert err_new.max() < 0.5 * err_old.min()


def test_hull_standoff_is_offset_over_cosine_capped():
    """Head-on ray: the offset; oblique: offset / cos; grazing: the 0.3 floor; thin passage: half of it."""
    from facelift.surgery.triangulate import hull_standoff

    S = sphere(0.1, subdivisions=6)
    b = np.array([0.0, 0.06, 0.099])  # impact parameters: cos = sqrt(1 - (b / r)^2) = 1, 0.8, 0.14
    O = np.stack([np.zeros(3) + [0, bi, 1.0] for bi in b])
    D = np.tile([0.0, 0.0, -1.0], (3, 1))
    entry, exit_ = hull_intervals(ray_mesh_hits(O, D, S.V, S.F))
    s = hull_standoff(O, D, entry, exit_, S, 0.002)
    assert abs(s[0] - 0.002) < 2e-5 and abs(s[1] - 0.002 / 0.8) < 5e-5
    assert s[2] <= 0.002 / 0.3 + 1e-9 and s[2] <= 0.5 * (exit_[2] - entry[2]) + 1e-12
    assert np.all(hull_standoff(O, D, entry, exit_, S, 0.0) == 0)
    assert hull_standoff(O[:1] + [1.0, 0, 0], D[:1], np.array([np.nan]), np.array([np.nan]), S, 0.002)[0] == 0


def test_outside_hull_is_the_signed_distance_to_a_sphere():
    """Known answer: points at radius r from the centre of a sphere of radius R lie r - R outside it."""
    import trimesh

    from facelift.geometry.mesh import Mesh
    from facelift.surgery.triangulate import outside_hull

    s = trimesh.creation.icosphere(5, radius=0.1)
    hull = Mesh(np.asarray(s.vertices), np.asarray(s.faces, np.int64))
    u = np.array([[1.0, 0, 0], [0, 1.0, 0], [0, 0, -1.0], [0.6, 0.8, 0]])
    r = np.array([0.05, 0.099, 0.12, 0.2])
    got = outside_hull(u * r[:, None], hull)
    assert np.allclose(got, r - 0.1, atol=2e-4)  # the icosphere's chord error at subdivision 5: < 0.1 mm
    assert outside_hull(np.zeros((0, 3)), hull).shape == (0,)


def test_one_hull_query_gives_each_sets_own_answers():
    """``_hull_query`` asks the hull once for several point sets (issue 12): each set's answer is its own query's."""
    import igl
    import trimesh

    from facelift.geometry.mesh import Mesh
    from facelift.surgery import triangulate as tr

    s = trimesh.creation.icosphere(subdivisions=3, radius=0.1)
    hull = Mesh(np.asarray(s.vertices, float), np.asarray(s.faces, np.int64))
    rng = np.random.default_rng(3)
    sets = [rng.normal(size=(7, 3)) * 0.08, np.zeros((0, 3)), rng.normal(size=(5, 3)) * 0.2]
    got = tr._hull_query(hull, *sets)
    for P, (S, C, N) in zip(sets, got):
        if len(P) == 0:
            assert S.shape == (0,) and C.shape == (0, 3)
            continue
        S0, _, C0, N0 = igl.signed_distance(np.ascontiguousarray(P), hull.V, hull.F,
                                            sign_type=igl.SIGNED_DISTANCE_TYPE_PSEUDONORMAL)
        np.testing.assert_array_equal(S, S0)
        np.testing.assert_array_equal(C, C0)
        np.testing.assert_array_equal(N, np.reshape(N0, (-1, 3)))
    # the stages that take an answer already asked give what they give asking themselves
    P = sets[2]
    np.testing.assert_array_equal(tr.into_hull(P, hull, query=got[2][:2]), tr.into_hull(P, hull))
    assert (np.linalg.norm(tr.into_hull(P, hull), axis=1) <= 0.1 + 1e-9).all()
    O = np.array([[0.0, 0.0, 1.0], [0.05, 0.0, 1.0]])
    D = np.array([[0.0, 0.0, -1.0], [0.0, 0.0, -1.0]])
    entry, exit_ = tr.hull_intervals(tr.ray_mesh_hits(O, D, hull.V, hull.F))
    (_, _, N_e), = tr._hull_query(hull, O + entry[:, None] * D)
    want = tr.hull_standoff(O, D, entry, exit_, hull, 0.004)
    np.testing.assert_array_equal(tr.hull_standoff(O, D, entry, exit_, hull, 0.004, normals=N_e), want)
    assert want[0] == pytest.approx(0.004, rel=0.02) and want[1] > want[0]  # grazing: further in


def test_a_camera_whose_clicks_all_disagree_is_named_and_left_out():
    """The demo with one camera moved 2 cm (a wrong calibration): its clicks lie ~60 px off where the other three put
    the CPs, which agree among themselves; it is named (and only it), and the pipeline leaves it out with a warning.
    Click by click it had outvoted the right camera beside it (8 good clicks dropped, the result invalid)."""
    import dataclasses
    import warnings

    import numpy as np

    from conftest import DEMO
    from facelift.io.case import load_case
    from facelift.surgery.pipeline import consistent_cameras
    from facelift.surgery.triangulate import inconsistent_cameras

    case = load_case(DEMO)
    assert inconsistent_cameras(case.cameras, case.points_2d) == {}
    cam = case.cameras["face_right_30"]
    moved = dataclasses.replace(cam, t=np.asarray(cam.t, float) + [0.02, 0.0, 0.0])
    bad = dataclasses.replace(case, cameras={**case.cameras, "face_right_30": moved})
    found = inconsistent_cameras(bad.cameras, bad.points_2d)
    assert set(found) == {"face_right_30"} and found["face_right_30"][0] > 40 and found["face_right_30"][1] >= 20
    with warnings.catch_warnings(record=True) as told:
        warnings.simplefilter("always")
        kept, left = consistent_cameras(bad)
    assert set(left) == {"face_right_30"} and "face_right_30" not in kept.cameras
    assert "face_right_30" not in kept.points_2d and len(kept.points_2d) == 3
    assert any("camera 'face_right_30'" in str(w.message) and "left out" in str(w.message) for w in told)
    two = dataclasses.replace(bad, cameras={k: v for k, v in bad.cameras.items() if k in ("face_left_30", "face_right_30")},
                              points_2d={k: v for k, v in bad.points_2d.items() if k in ("face_left_30", "face_right_30")})
    assert inconsistent_cameras(two.cameras, two.points_2d) == {}  # two cameras: which one is wrong cannot be told
    keep3 = ("face_left_30", "face_right_30", "face_right_60")  # three: any two agree; the hull tells which is wrong
    three = dataclasses.replace(bad, cameras={k: v for k, v in bad.cameras.items() if k in keep3},
                                points_2d={k: v for k, v in bad.points_2d.items() if k in keep3})
    assert len(inconsistent_cameras(three.cameras, three.points_2d)) >= 2
    assert set(inconsistent_cameras(three.cameras, three.points_2d, hull=three.body)) == {"face_right_30"}


@pytest.mark.filterwarnings("ignore:cameras 'a', 'b'")
def test_a_refused_case_names_cameras_that_disagree(monkeypatch):
    """When the CPs lie off the body and several cameras each disagree with the others (which one is wrong cannot be
    told), the refusal names them instead of blaming the body alone."""
    import pytest

    import facelift.api as api
    import facelift.surgery.triangulate as tr
    from conftest import DEMO
    from facelift.errors import CaseError

    def off_body(case, cp, label):
        raise CaseError(f"{label}: body: 26 of 45 CPs lie more than 10 mm outside the body")

    monkeypatch.setattr(api, "_check_cps", off_body)
    monkeypatch.setattr(tr, "inconsistent_cameras", lambda cams, p2, **kw: {"b": (40.0, 19), "a": (50.0, 19)})
    with pytest.raises(CaseError, match=r"outside the body; or the cameras disagree: each of 'a', 'b'"):
        api.check_case(DEMO)
    monkeypatch.setattr(tr, "inconsistent_cameras", lambda cams, p2, **kw: {})
    with pytest.raises(CaseError, match=r"outside the body$"):
        api.check_case(DEMO)


def test_the_reprojection_warning_follows_the_case_noise_not_a_fixed_3_px():
    """Trial 12: one false '3.3 px: a wrong click?' on 1 px clicks, and most CPs warned of under `run --auto`
    (detections 4-8 px off). The limit is the larger of warn_px and WARN_SIGMAS times the residuals' noise."""
    from facelift.surgery.triangulate import WARN_SIGMAS, reprojection_warn_limit

    cams, X = rig(3), points(45)
    for noise, seed in ((1.0, 3), (6.0, 4)):
        pts = clicks(cams, X, noise=noise, seed=seed)
        clean = triangulate_cps(cams, pts)
        assert not [w for w in clean.warnings if "reprojection error" in w], (noise, clean.warnings)
        pts["v0"]["cp7"] = pts["v0"]["cp7"] + [0.0, 12.0 * noise + 30.0]  # a wrong click among the noise
        tri = triangulate_cps(cams, pts, drop_frac=0)
        assert [w.split(":")[0] for w in tri.warnings if "reprojection error" in w] == ["CP 'cp7'"]
    lim = reprojection_warn_limit(np.full((45, 3), 1.1774 * 4.0), 3.0)
    assert lim == pytest.approx(WARN_SIGMAS * 4.0)
    assert reprojection_warn_limit(np.full((45, 3), 0.2), 3.0) == 3.0  # clean clicks: the floor
    assert reprojection_warn_limit(np.full((3, 2), 50.0), 3.0) == 3.0  # too few residuals to read a noise from
