"""A wrong click along the photographs' epipolar lines (trial 14's c84 and c85w): the right view is dropped.

Three cameras in a row: a click wrong along their epipolar lines leaves every pair exact, so the clicks alone
cannot tell which view is wrong; the rest of the face (the template fitted to the other CPs) can.  Two cameras:
no reprojection error at all; the click the face singles out is set aside and the CP placed from the other.
"""
from __future__ import annotations

import numpy as np
import pytest
import trimesh

from facelift.geometry.cameras import look_at
from facelift.geometry.mesh import Mesh
from facelift.surgery import triangulate as tr
from facelift.surgery.template import load_template


@pytest.fixture(scope="module")
def face():
    """The template's CPs, a person made of them (5 % larger, 1.5 mm of shape noise), a hull around them."""
    t = load_template("makehuman")
    T = t.cp_positions()
    rng = np.random.default_rng(3)
    c = T.mean(0)
    X = c + 1.05 * (T - c) + rng.normal(0, 0.0015, T.shape)
    lo, hi = t.mesh.V.min(0), t.mesh.V.max(0)
    s = trimesh.creation.icosphere(4)
    hull = Mesh(s.vertices * (0.7 * (hi - lo)) + 0.5 * (lo + hi), s.faces)
    return t.cp_names, T, X, hull


def _cams(centre, azimuths):
    out = {}
    for k, az in enumerate(azimuths):
        a = np.radians(az)
        eye = centre + 0.8 * np.array([np.sin(a), 0.0, np.cos(a)])
        name = f"cam{k}_{int(az):+d}"
        out[name] = look_at(name, eye, centre, [0, 1, 0], f=2000, width=1024, height=1024)
    return out


def _clicks(cams, names, X, moved=None):
    pts = {v: {n: [float(u), float(w)] for n, (u, w) in zip(names, cam.project(X))} for v, cam in cams.items()}
    if moved:
        v, n, du, dv = moved
        pts[v][n] = [pts[v][n][0] + du, pts[v][n][1] + dv]
    return pts


def _place(face, cams, pts):
    names, T, X, hull = face
    return tr.place_cps(cams, pts, names, T, hull, template_names=names)


def test_three_views_in_a_row_drop_the_wrong_middle_click(face):
    names, T, X, hull = face
    cams = _cams(X.mean(0), (-30, 0, 30))
    front = "cam1_+0"
    cp = "mouth_corner_l"
    pts = _clicks(cams, names, X, moved=(front, cp, 40.0, 0.0))
    # the clicks alone: leaving out any of the three makes the other two agree; the farthest offset is an outer view
    alone = tr.triangulate_cps(cams, pts, [n for n in names])
    assert cp in alone.ambiguous
    w = [x for x in alone.warnings if x.startswith(f"CP '{cp}'")]
    assert len(w) == 1 and "cannot be told" in w[0] and f"'{front}'" in w[0]
    # with the face: the front click goes, the CP is where the person's is
    tri = _place(face, cams, pts)
    i = tri.names.index(cp)
    w = [x for x in tri.warnings if x.startswith(f"CP '{cp}'")]
    assert len(w) == 1 and f"click in view '{front}' dropped" in w[0] and "rest of the face" in w[0]
    assert np.isnan(tri.errors[i, tri.views.index(front)])
    assert np.linalg.norm(tri.X[i] - X[names.index(cp)]) < 1e-3


def test_an_outer_wrong_click_is_still_the_one_dropped(face):
    names, T, X, hull = face
    cams = _cams(X.mean(0), (-30, 0, 30))
    right = "cam2_+30"
    tri = _place(face, cams, _clicks(cams, names, X, moved=(right, "eye_outer_r", -40.0, 0.0)))
    i = tri.names.index("eye_outer_r")
    assert np.isnan(tri.errors[i, tri.views.index(right)])
    assert np.linalg.norm(tri.X[i] - X[names.index("eye_outer_r")]) < 1e-3


def test_two_views_set_a_wrong_click_aside_when_the_clicks_disagree(face, monkeypatch):
    """Across the epipolar line the reprojection error proves one of the two clicks wrong; the face says which."""
    names, T, X, hull = face
    cams = _cams(X.mean(0), (-30, 30))
    left = "cam0_-30"
    cp = "lip_upper"  # its wrong position bends the template's fit at the lower lip and the chin too: not named
    pts = _clicks(cams, names, X, moved=(left, cp, 0.0, 40.0))
    tri = _place(face, cams, pts)
    i = tri.names.index(cp)
    w = [x for x in tri.warnings if "dropped" in x]
    assert len(w) == 1 and w[0].startswith(f"CP '{cp}': click in view '{left}' dropped") and "alone" in w[0]
    assert tri.source[i] == "one_view_hull" and np.isnan(tri.errors[i, tri.views.index(left)])
    monkeypatch.setattr(tr, "SET_ASIDE_SUSPECTS", False)
    kept = _place(face, cams, pts)
    e_new = np.linalg.norm(tri.X[i] - X[names.index(cp)])
    e_old = np.linalg.norm(kept.X[kept.names.index(cp)] - X[names.index(cp)])
    assert e_old > 0.007 and e_new < 0.4 * e_old, (e_old, e_new)  # the wrong click kept: 8-17 mm off


def test_two_views_only_hint_at_a_click_wrong_along_the_epipolar_line(face, monkeypatch):
    """No reprojection error: the template's prediction alone cannot prove the click wrong (on an uneven rig its own
    error looks the same), so the CP stays triangulated; the hint (off by default) names both clicks."""
    names, T, X, hull = face
    cams = _cams(X.mean(0), (-30, 30))
    left, cp = "cam0_-30", "lip_upper"
    pts = _clicks(cams, names, X, moved=(left, cp, 40.0, 0.0))
    tri = _place(face, cams, pts)
    i = tri.names.index(cp)
    assert tri.source[i] == "triangulated" and not [x for x in tri.warnings if "dropped" in x]
    assert not [x for x in tri.warnings if x.startswith(f"CP '{cp}'")]  # off by default (EPIPOLAR_HINTS)
    monkeypatch.setattr(tr, "EPIPOLAR_HINTS", True)
    hinted = _place(face, cams, pts)
    w = [x for x in hinted.warnings if x.startswith("CP '")and "epipolar" in x]
    assert len(w) == 1 and w[0].startswith(f"CP '{cp}'") and f"'{left}'" in w[0] and "'cam1_+30'" in w[0]
    assert np.allclose(hinted.X, tri.X)  # a hint moves nothing


def test_right_clicks_are_left_alone(face):
    names, T, X, hull = face
    rng = np.random.default_rng(5)
    for az in ((-30, 30), (-45, 0, 45)):
        cams = _cams(X.mean(0), az)
        pts = _clicks(cams, names, X)
        for v in pts:  # 1 px of click noise
            pts[v] = {n: [u + rng.normal(0, 1), w + rng.normal(0, 1)] for n, (u, w) in pts[v].items()}
        tri = _place(face, cams, pts)
        assert not [w for w in tri.warnings if "dropped" in w or "template's face" in w]
        assert set(tri.source) == {"triangulated"}


def test_suspects_need_the_face_to_single_one_out(face):
    """The prior's own error shows in both views alike (the throat's extrapolation): not a click's."""
    names, T, X, hull = face
    cams = _cams(X.mean(0), (-30, 30))
    pts = _clicks(cams, names, X)
    tri = tr.triangulate_cps(cams, pts, list(names))
    prior = {n: tri.X[i] for i, n in enumerate(tri.names)}
    k = tri.names.index("chin")
    prior["chin"] = tri.X[k] + np.array([0.0, 0.0, 0.03])  # 30 mm off in depth: both views see it alike
    assert tr.prior_click_suspects(tri, prior, cams, pts) == []
    prior["chin"] = tri.X[k]
    assert tr.prior_click_suspects(tri, prior, cams, pts) == []


def test_a_one_view_cp_never_lies_between_two_passages_of_the_hull():
    """Trial 14's c87: through the chin, out, into the neck; the template's depth fell in the gap (13 mm off)."""
    hits = [np.array([0.10, 0.12, 0.15, 0.20]), np.array([0.10, 0.12, 0.15, 0.20]), np.array([0.10, 0.12]),
            np.array([0.10, 0.12, 0.15, 0.20]), np.array([0.10, 0.12, 0.15])]
    lam, gap = tr.inside_on_ray(np.array([0.13, 0.14, 0.13, 0.16, 0.13]), hits, np.full(5, 0.003))
    assert np.allclose(lam, [0.153, 0.153, 0.13, 0.16, 0.13]) and gap.tolist() == [True, True, False, False, False]
    lam, gap = tr.inside_on_ray(np.array([0.145]), hits[:1], np.array([0.05]))  # the stand-off capped at half
    assert np.isclose(lam[0], 0.175) and gap[0]
