"""Silhouette proposals (issue 13): a point is moved onto a mask's outline along its normal; known answers."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from facelift.detection import mapping as mp
from facelift.detection.detect import (
    PhotoDetection,
    outline_points,
    silhouette_proposals,
    snap_to_outline,
)
from facelift.surgery.template import load_template


@dataclasses.dataclass(frozen=True)
class _Case:  # what silhouette_from_placement reads of a case
    cameras: dict
    points_2d: dict = dataclasses.field(default_factory=dict)
    template: object = None


def _disc(h=200, w=240, c=(120.0, 100.0), r=60.0):
    v, u = np.mgrid[0:h, 0:w]
    return (u - c[0]) ** 2 + (v - c[1]) ** 2 <= r * r


def test_outline_of_a_disc_lies_on_its_circle():
    P = outline_points(_disc())
    d = np.linalg.norm(P - [120.0, 100.0], axis=1)
    assert len(P) > 300 and np.all(np.abs(d - 60.0) <= 1.0)
    assert outline_points(np.zeros((20, 20), bool)).shape == (0, 2)


@pytest.mark.parametrize("theta", [0.3, 1.9, 3.5, 5.2])
def test_a_point_off_the_outline_is_snapped_onto_it_along_the_normal(theta):
    c, r = np.array([120.0, 100.0]), 60.0
    n = np.array([np.cos(theta), np.sin(theta)])
    uv = np.stack([c + (r + 8.0) * n, c + (r - 6.0) * n, c + (r + 30.0) * n])  # outside, inside, too far
    snapped, dist = snap_to_outline(uv, outline_points(_disc()), max_px=12.0)
    want = c + r * n  # the circle's normal through a point is its radius
    # the outline is the mask's boundary pixels: within a pixel's diagonal and the half pixel inside
    assert np.linalg.norm(snapped[0] - want) <= 2.0 and np.linalg.norm(snapped[1] - want) <= 2.0
    assert abs(dist[0] - 8.0) <= 2.0 and abs(dist[1] - 6.0) <= 2.0
    assert np.array_equal(snapped[2], uv[2]) and dist[2] > 12.0  # beyond max_px: unchanged
    same, inf = snap_to_outline(uv, np.zeros((0, 2)), max_px=12.0)
    assert np.array_equal(same, uv) and np.all(np.isinf(inf))


def test_only_unsure_visible_midline_cps_near_the_outline_are_proposed():
    m = mp.load_map(load_template("makehuman"))
    names = list(m.names)
    c, r = np.array([120.0, 100.0]), 60.0
    k = len(names)
    ang = np.linspace(0.0, 2 * np.pi, k, endpoint=False)
    uv = c + (r + 5.0) * np.stack([np.cos(ang), np.sin(ang)], axis=1)  # every CP 5 px outside the disc
    conf = np.full(k, 0.1)
    sure, far = names.index("nose_tip"), names.index("chin")
    conf[sure] = 0.9  # the model is sure: kept as it is
    uv[far] = c + (r + 40.0) * np.array([np.cos(ang[far]), np.sin(ang[far])])  # too far from the outline
    ph = PhotoDetection("cam", True, yaw_deg=60.0, face_width_px=100.0, uv=uv, confidence=conf,
                        proposed=np.ones(k, bool), expected_px=np.full(k, 10.0), runs=2)
    got = silhouette_proposals(ph, _disc(), m, confidence=0.5, max_px=0.1)  # 10 px
    vis = mp.visibility(60.0, m)
    want = {n for i, n in enumerate(names) if mp.side(n) == 0 and m.detectable[i] and vis[i] >= 0.5
            and i not in (sure, far)}
    assert want and set(got) == want  # no side CP, not the sure one, not the far one
    for p, cc, moved in got.values():
        assert abs(np.linalg.norm(p - c) - r) <= 1.0 and abs(moved - 5.0) <= 2.0 and cc == 0.5
    assert silhouette_proposals(PhotoDetection("cam", False), _disc(), m, confidence=0.5) == {}


def test_placed_midline_cps_are_snapped_onto_the_turned_photographs_outline(monkeypatch):
    """``silhouette_from_placement``: the pipeline's placement (stubbed) projected, moved onto the outline."""
    from types import SimpleNamespace

    from facelift.detection.detect import silhouette_from_placement
    from facelift.geometry.cameras import look_at
    from facelift.surgery import pipeline

    a = np.radians(60)
    cam = look_at("turned", 0.8 * np.array([np.sin(a), 0, np.cos(a)]), [0, 0, 0], [0, 1, 0],
                  f=2000, width=1024, height=1024)
    front = look_at("front", [0, 0, 0.8], [0, 0, 0], [0, 1, 0], f=2000, width=1024, height=1024)
    names = ("nose_tip", "chin", "cheek_l")
    X = np.array([[0.0, 0.0, 0.1], [0.0, -0.08, 0.08], [0.05, -0.02, 0.07]])
    monkeypatch.setattr(pipeline, "triangulate_case", lambda case: SimpleNamespace(names=names, X=X))
    uv = cam.project(X)
    c = uv[0] + np.array([-66.0, 0.0])  # a disc whose edge passes 6 px right of the nose tip's projection
    person = _disc(1024, 1024, c=tuple(c), r=60.0)
    case = _Case(cameras={"turned": cam, "front": front})
    photos = {"turned": PhotoDetection("turned", True, yaw_deg=58.0, face_width_px=400.0),
              "front": PhotoDetection("front", True, yaw_deg=2.0, face_width_px=400.0)}
    given = {"front": {"chin": [500.0, 600.0]}, "turned": {"chin": [1.0, 2.0]}}
    f0 = front.project(X[:1])[0] + np.array([-66.0, 0.0])
    near_front = _disc(1024, 1024, c=tuple(f0), r=60.0)  # the nose tip 6 px off its outline too, but a frontal view
    pts, added = silhouette_from_placement(case, given, photos, {"turned": person, "front": near_front},
                                           confidence=0.4, max_px=0.025)  # 10 px
    assert [(r["camera"], r["cp"]) for r in added] == [("turned", "nose_tip")]  # not a side CP, not a view < 45 deg
    assert np.linalg.norm(np.subtract(pts["turned"]["nose_tip"], uv[0] + [-6.0, 0.0])) <= 2.0  # along the normal
    assert abs(added[0]["moved_px"] - 6.0) <= 2.0 and added[0]["confidence"] == 0.4
    assert pts["turned"]["chin"] == [1.0, 2.0] and "nose_tip" not in given["turned"]  # a proposal kept; input unchanged
