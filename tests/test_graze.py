"""One-view CPs whose ray grazes the visual hull (trial 15's t15_05: a jaw angle placed 22.8 mm deep without a
word): :func:`graze_length` measures how long a ray runs along the hull before entering it, and place_cps warns
where a CP is held at such a hit."""

import numpy as np
import pytest
import trimesh

from facelift.geometry.mesh import Mesh
from facelift.surgery.triangulate import (GRAZE_TOL_M, GRAZE_WARN_M, graze_length, graze_warnings, hull_intervals,
                                          ray_mesh_hits)


def _box():
    """A 0.2 m cube: its top face at z = 0.1 is a terrace a ray can run along."""
    m = trimesh.creation.box((0.2, 0.2, 0.2))
    return Mesh(np.asarray(m.vertices, float), np.asarray(m.faces, np.int64))


def _down(slope):
    d = np.array([1.0, 0.0, -slope])
    return d / np.linalg.norm(d)


def _entry(hull, O, D):
    return hull_intervals(ray_mesh_hits(O, D, hull.V, hull.F))[0]


def test_a_ray_along_a_terrace_grazes_for_the_terrace_and_a_head_on_ray_does_not():
    hull = _box()
    # 1 mm above the top, coming down 1 mm in 50: within 2 mm of it all the way back (the reach, 40 mm);
    # 5 mm above, coming down 1 in 10: within 2 mm for the last 20 mm; straight down: the tolerance alone
    O = np.array([[-0.09, 0.0, 0.101], [0.0, 0.0, 0.5], [-0.09, 0.0, 0.105]])
    D = np.array([_down(0.02), [0, 0, -1.0], _down(0.1)])
    entry = _entry(hull, O, D)
    g = graze_length(O, D, entry, hull)
    assert g[0] >= 0.04 - 1e-9
    assert g[1] <= GRAZE_TOL_M + 0.0005
    assert abs(g[2] - 0.020) <= 0.001
    assert np.isnan(graze_length(O[:1], D[:1], np.array([np.nan]), hull))[0]


def test_the_distances_asked_beforehand_give_the_same_length():
    from facelift.surgery.triangulate import _hull_query, graze_points

    hull = _box()
    O = np.array([[-0.09, 0.0, 0.104], [0.0, 0.02, 0.5]])
    D = np.array([_down(0.08), [0, 0, -1.0]])
    entry = _entry(hull, O, D)
    (S, _, _), = _hull_query(hull, graze_points(O, D, entry).reshape(-1, 3))
    np.testing.assert_array_equal(graze_length(O, D, entry, hull, distances=S), graze_length(O, D, entry, hull))


def test_the_warning_names_the_cp_the_view_and_the_length():
    w = graze_warnings(["jaw_angle_l", "tragus_l", "jaw_r"], ["a", "b", "c"],
                       np.array([0.017, GRAZE_WARN_M - 0.001, np.nan]))
    assert len(w) == 1
    assert w[0].startswith("CP 'jaw_angle_l': its ray in view 'a' grazes the visual hull (within 2 mm of its surface "
                           "for 17 mm before entering it)")
    assert "click 'jaw_angle_l' in a second photograph" in w[0]


def test_a_warned_cps_sigma_holds_its_stretch_and_the_others_keep_theirs():
    from facelift.surgery.triangulate import graze_sd

    sd = np.array([0.003, 0.003, 0.003, 0.003])
    g = np.array([0.024, GRAZE_WARN_M, np.nan, 0.004])
    out = graze_sd(sd, g)
    assert out[0] == np.sqrt(0.003 ** 2 + 0.024 ** 2 / 3.0)
    np.testing.assert_array_equal(out[1:], sd[1:])  # at the limit, not held, head on: unchanged


def _terrace_case(shift=0.03):
    """A 0.2 m cube as the hull; six anchors on its front face seen by two cameras; one CP on its top face seen by a
    camera whose ray runs 1.5 mm above the top face for 5 cm before landing on it, the template putting it
    ``shift`` in front along that face (so the hull's bound holds it)."""
    from facelift.geometry.cameras import look_at

    X = np.array([[-0.06, -0.05, 0.1], [0.06, -0.05, 0.1], [-0.06, 0.05, 0.1], [0.06, 0.05, 0.1], [0.0, 0.0, 0.1],
                  [0.03, -0.07, 0.1], [0.0, 0.1, 0.05]])
    names = [f"cp{i}" for i in range(len(X))]
    eye = np.array([0.0, 0.1015, 1.0])
    cams = {"graze": look_at("graze", eye, eye + [0.0, -0.0015 / 0.95, -1.0], [0, 1, 0], f=2000, width=1024, height=1024),
            "side": look_at("side", [0.5, 0.2, 0.9], [0.0, 0.0, 0.05], [0, 1, 0], f=2000, width=1024, height=1024)}
    pts = {v: {n: c.project(X[i:i + 1])[0] for i, n in enumerate(names)} for v, c in cams.items()}
    pts["side"].pop("cp6")
    T = X.copy()
    T[6, 2] += shift
    return X, cams, T, names, pts


def test_place_cps_warns_of_a_grazing_ray_and_widens_only_its_reported_sigma(monkeypatch):
    from facelift.surgery import triangulate as tr

    X, cams, T, names, pts = _terrace_case()
    hull = _box()
    tri = tr.place_cps(cams, pts, names, T, hull, predictor="similarity")
    assert tri.source[6] == "one_view_hull"
    assert np.linalg.norm(tri.X[6] - X[6]) < 1e-3  # held at the hull's first hit: the top face, where the CP is
    w = [x for x in tri.warnings if "grazes" in x]
    assert len(w) == 1 and w[0].startswith("CP 'cp6': its ray in view 'graze' grazes the visual hull (within 2 mm "
                                           "of its surface for 40 mm or more before entering it)")
    monkeypatch.setattr(tr, "GRAZE_WARN_M", 1.0)  # the rule off: no warning, the sigma as before
    monkeypatch.setattr(tr.graze_sd, "__defaults__", None)
    monkeypatch.setattr(tr.graze_sd, "__kwdefaults__", {"limit": 1.0})
    monkeypatch.setattr(tr.graze_warnings, "__kwdefaults__", {"limit": 1.0, "tol": tr.GRAZE_TOL_M})
    off = tr.place_cps(cams, pts, names, T, hull, predictor="similarity")
    assert not [x for x in off.warnings if "grazes" in x]
    np.testing.assert_array_equal(tri.X, off.X)  # the placement is not touched
    np.testing.assert_array_equal(tri.trust_sigma_mm, off.trust_sigma_mm)  # nor the seam's trust sd
    assert tri.sigma_mm[6] ** 2 == pytest.approx(off.sigma_mm[6] ** 2 + 1e6 * 0.04 ** 2 / 3.0, rel=1e-6)
    np.testing.assert_array_equal(tri.sigma_mm[:6], off.sigma_mm[:6])


def test_many_cps_clicked_nowhere_are_said_in_one_line():
    from facelift.surgery.triangulate import MANY_PREDICTED, many_predicted_warning

    names = [f"cp{i}" for i in range(10)]
    assert many_predicted_warning(names[: MANY_PREDICTED - 1], 45) == []
    (w,) = many_predicted_warning(names, 45)
    assert w.startswith("10 of the 45 CPs are clicked in no photograph (cp0, cp1, cp2, cp3, cp4, cp5, ...): they are "
                        "placed by the template")
