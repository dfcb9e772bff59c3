"""The ears' height from the frontal outline (issue 13, facelift.detection.ears): known answers, fast."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from facelift.detection import ears
from facelift.detection.detect import PhotoDetection, ears_from_outline
from facelift.geometry.cameras import Camera

FW = 200.0  # face width of the drawn head, pixels


def _head(h=400, w=400, cx=200.0, half=100, ear=(150, 220), ear_out=14, crop=None):
    """A person mask: a head ``2 half`` wide from row 40 down, ears ``ear_out`` px out over rows ``ear``."""
    v, u = np.mgrid[0:h, 0:w]
    m = (np.abs(u - cx) <= half) & (v >= 40)
    if ear is not None:
        m |= (np.abs(u - cx) <= half + ear_out) & (v >= ear[0]) & (v <= ear[1])
    return m


def _photo(cam="face_front", yaw=0.0, n=0):
    return PhotoDetection(cam, True, yaw, FW, np.zeros((n, 2)), np.zeros(n), np.zeros(n, bool))


def _uv(cx=200.0):
    return {"eye_outer_l": (cx + 60, 120.0), "eye_outer_r": (cx - 60, 120.0), "nasion": (cx, 115.0),
            "mouth_corner_l": (cx + 40, 230.0), "mouth_corner_r": (cx - 40, 230.0)}


def test_outline_extent_is_the_outermost_person_pixel_per_row():
    m = _head()
    rows = np.array([10, 100, 150, 220, 221, 500])
    right = ears.outline_extent(m, rows, 200.0, +1)
    left = ears.outline_extent(m, rows, 200.0, -1)
    want = np.array([np.nan, 100.0, 114.0, 114.0, 100.0, np.nan])  # above the head and outside the image: none
    np.testing.assert_array_equal(right, want)
    np.testing.assert_array_equal(left, want)


def test_ear_rows_are_the_rows_before_the_steps_out_and_in():
    m = _head(ear=(150, 220))
    rows = np.arange(60, 260)
    top, bottom = ears.ear_rows(ears.outline_extent(m, rows, 200.0, 1), rows, FW)
    assert (top, bottom) == (149.0, 220.0)  # the last row without the ear above it; the lobe's last row


@pytest.mark.parametrize("kw, why", [({"ear": None}, "no ear"), ({"ear_out": 1}, "step below 0.01 face widths"),
                                     ({"ear": (150, 170)}, "ear 0.1 face widths long"),
                                     ({"ear": (70, 250)}, "ear 0.9 face widths long")])
def test_no_ear_is_read_where_the_outline_shows_none(kw, why):
    m = _head(**kw)
    rows = np.arange(60, 260)
    assert ears.ear_rows(ears.outline_extent(m, rows, 200.0, 1), rows, FW) is None, why


def test_ear_targets_put_each_ear_cp_at_its_fraction_of_the_ear():
    m = _head(ear=(150, 220))
    t = ears.ear_targets(m, _photo(), _uv())
    assert set(t) == {"ear_lobe_l", "ear_lobe_r", "tragus_l", "tragus_r"}
    for cp in ("ear_lobe_l", "ear_lobe_r", "tragus_l", "tragus_r"):  # top 149, bottom 220
        assert t[cp][1] == pytest.approx(149.0 + ears.CP_FRACTION[cp[:-2]] * 71.0)
    assert 215.0 < t["ear_lobe_l"][1] <= 220.0 and 165.0 < t["tragus_l"][1] < 175.0
    # sides follow the face: the subject's left eye at larger u, so the left ear's outline is there
    assert t["ear_lobe_l"][0] == 314.0 and t["ear_lobe_r"][0] == 86.0
    mirrored = {k: v for k, v in _uv().items()}
    mirrored["eye_outer_l"], mirrored["eye_outer_r"] = mirrored["eye_outer_r"], mirrored["eye_outer_l"]
    assert ears.ear_targets(m, _photo(), mirrored)["ear_lobe_l"][0] == 86.0
    # an ear on one side only: that side alone; missing landmarks or no face: nothing
    one = _head(ear=None) | ((np.mgrid[0:400, 0:400][1] >= 300) & (np.mgrid[0:400, 0:400][1] <= 314)
                              & (np.mgrid[0:400, 0:400][0] >= 150) & (np.mgrid[0:400, 0:400][0] <= 220))
    assert set(ears.ear_targets(one, _photo(), _uv())) == {"ear_lobe_l", "tragus_l"}
    assert ears.ear_targets(m, _photo(), {"nasion": (200.0, 115.0)}) == {}
    assert ears.ear_targets(m, PhotoDetection("face_front", False), _uv()) == {}


def _camera(name="front", R=np.eye(3), t=(0.0, 0.0, 0.0)):
    K = np.array([[1000.0, 0.0, 512.0], [0.0, 1000.0, 512.0], [0.0, 0.0, 1.0]])
    return Camera(name=name, K=K, R=np.asarray(R, float), t=np.asarray(t, float), width=1024, height=1024)


def test_a_point_moved_onto_a_row_plane_projects_to_that_row_and_keeps_its_depth():
    cam = _camera()
    X = np.array([[0.1, 0.05, 1.0], [-0.2, -0.1, 2.0]])
    Y = ears.onto_row_plane(X, cam, (700.0, 600.0))
    np.testing.assert_allclose(cam.project(Y)[:, 1], 600.0, atol=1e-9)
    np.testing.assert_allclose(Y[:, [0, 2]], X[:, [0, 2]], atol=1e-12)  # moved along the camera's y axis only
    np.testing.assert_allclose(Y[:, 1], [0.088, 0.176], atol=1e-12)  # y = z (600 - 512) / f
    # a rotated camera: the move is along its own image-down axis, and lands on the row all the same
    c, s = np.cos(0.4), np.sin(0.4)
    rot = _camera(R=[[c, 0, s], [0, 1, 0], [-s, 0, c]] @ np.array([[1, 0, 0], [0, np.cos(0.2), -np.sin(0.2)],
                                                                  [0, np.sin(0.2), np.cos(0.2)]]),
                  t=(0.05, -0.02, 0.3))
    Y = ears.onto_row_plane(X, rot, (100.0, 450.0))
    np.testing.assert_allclose(rot.project(Y)[:, 1], 450.0, atol=1e-9)
    np.testing.assert_allclose(np.cross(Y - X, rot.R[1]), 0.0, atol=1e-12)


@dataclasses.dataclass(frozen=True)
class _Case:  # what ears_from_outline reads of a case
    cameras: dict
    points_2d: dict
    points_3d: dict
    template: object


@dataclasses.dataclass(frozen=True)
class _Template:
    cp_names: tuple


def test_ears_from_outline_moves_only_detected_ear_cps_and_needs_a_frontal_mask(monkeypatch):
    import facelift.surgery.pipeline as pl

    names = ("ear_lobe_l", "tragus_l", "nasion")
    front = _camera("face_front")
    side = _camera("face_left_30", R=[[np.cos(0.5), 0, np.sin(0.5)], [0, 1, 0], [-np.sin(0.5), 0, np.cos(0.5)]],
                   t=(-0.2, 0.0, 0.05))
    X = {"ear_lobe_l": [0.07, 0.02, 1.0], "tragus_l": [0.07, -0.01, 1.0], "nasion": [0.0, -0.03, 0.9]}

    class _Tri:  # the surgery's placement, stubbed: the CPs where they are
        def __init__(self, case):
            self.names = tuple(names)
            self.X = np.array([X[n] for n in names])

    monkeypatch.setattr(pl, "triangulate_case", _Tri)
    pts = {"face_left_30": {n: side.project(np.array([X[n]]))[0].tolist() for n in names}}
    case = _Case({"face_front": front, "face_left_30": side}, {}, {}, _Template(names))
    ph = {"face_front": PhotoDetection("face_front", True, 2.0, FW, np.zeros((3, 2)), np.zeros(3), np.zeros(3, bool)),
          "face_left_30": _photo("face_left_30", 30.0, 3)}
    targets = {"ear_lobe_l": (600.0, 560.0), "tragus_l": (600.0, 520.0)}
    monkeypatch.setattr(ears, "ear_targets", lambda *a, **k: dict(targets))
    out, moved = ears_from_outline(case, pts, ph, lambda v: np.ones((4, 4), bool))
    assert {m["cp"] for m in moved} == {"ear_lobe_l", "tragus_l"} and all(m["frontal"] == "face_front" for m in moved)
    for cp, (_, row) in targets.items():  # the moved point is on its row's plane of the frontal camera
        Y = ears.onto_row_plane(np.array([X[cp]]), front, (0.0, row))
        np.testing.assert_allclose(out["face_left_30"][cp], side.project(Y)[0], atol=0.01)
        assert abs(front.project(Y)[0, 1] - row) < 1e-6
    assert out["face_left_30"]["nasion"] == pts["face_left_30"]["nasion"]
    assert pts["face_left_30"]["ear_lobe_l"] != out["face_left_30"]["ear_lobe_l"]  # the input is not changed...
    assert pts["face_left_30"]["ear_lobe_l"] == side.project(np.array([X["ear_lobe_l"]]))[0].tolist()
    # a user's click is never moved; no usable backdrop, or no frontal photograph: nothing moved
    clicked = dataclasses.replace(case, points_2d={"face_left_30": {"tragus_l": pts["face_left_30"]["tragus_l"]}})
    assert {m["cp"] for m in ears_from_outline(clicked, pts, ph, lambda v: np.ones((4, 4), bool))[1]} == {"ear_lobe_l"}
    assert ears_from_outline(case, pts, ph, lambda v: None) == (pts, [])
    turned = {v: dataclasses.replace(p, yaw_deg=25.0) for v, p in ph.items()}
    assert ears_from_outline(case, pts, turned, lambda v: np.ones((4, 4), bool)) == (pts, [])


def test_auto_case_uses_every_photograph_when_the_kept_ones_cannot_place_the_mask(monkeypatch):
    """The turned photographs are left out unless the others' CPs in two photographs cannot place the mask."""
    from pathlib import Path

    import facelift.detection.detect as D
    from facelift.io.case import load_case

    case = load_case(Path(__file__).resolve().parents[1] / "examples/demo/case.json")
    a, b = "face_left_30", "face_right_30"
    full = {v: {cp: list(map(float, uv)) for cp, uv in p.items()} for v, p in case.points_2d.items() if v in (a, b)}
    few = {a: full[a], b: {cp: full[b][cp] for cp in list(full[b])[:2]}}  # two CPs in both: too few to place
    calls = []

    def fake_detect_case(c, **kw):
        calls.append(kw.get("max_yaw_deg", float("inf")))
        pts = few if np.isfinite(calls[-1]) else full
        ph = {v: _photo(v, 30.0, len(c.template.cp_names)) for v in (a, b, "face_left_60")}
        return D.Detections(points_2d=pts, confidence={v: {cp: 0.9 for cp in p} for v, p in pts.items()}, photos=ph,
                            no_face=(), left_to_placement=(), outliers=[], low_confidence=[],
                            turned=("face_left_60",) if np.isfinite(calls[-1]) else ())

    monkeypatch.setattr(D, "detect_case", fake_detect_case)
    bare = dataclasses.replace(case, points_2d={})
    out, det = D.auto_case(bare)
    assert calls == [D.AUTO_MAX_YAW_DEG, float("inf")] and det.turned == ()
    assert set(out.points_2d[b]) == set(full[b])
    # enough CPs in the kept photographs: the turned one stays out, detection runs once
    few = full
    calls.clear()
    _, det = D.auto_case(bare)
    assert calls == [D.AUTO_MAX_YAW_DEG] and det.turned == ("face_left_60",)


# ---------------------------------------------------------------- the profile CPs' depth (detection.profile)

def _side_camera():
    """A camera at (1, 0, 0) looking along -x: world z is its image u (u = 512 + 1000 z / (1 - x))."""
    return _camera("side", R=[[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]], t=(0.0, 0.0, 1.0))


def test_cone_entry_is_where_the_ray_enters_every_persons_outline():
    from facelift.detection import profile

    cam = _side_camera()
    C, d = np.array([0.0, 0.0, -1.0]), np.array([0.0, 0.0, 1.0])  # the ray (0, 0, -1 + lam)
    u = np.arange(1024)[None, :].repeat(1024, axis=0)
    person = u >= 612  # z >= 0.1 in the side view: the ray enters at lam = 1.1
    lam = profile.cone_entry(C, d, 1.1, [(cam, person)])
    assert abs(lam - 1.1) <= 0.0012  # a pixel (1 mm here) and a step
    deeper = u >= 632  # z >= 0.12: the intersection is entered at the later of the two
    assert abs(profile.cone_entry(C, d, 1.1, [(cam, person), (cam, deeper)]) - 1.12) <= 0.0012
    # a person covering the whole span (a 30-degree view of the midline) says nothing; nothing at all: NaN
    assert abs(profile.cone_entry(C, d, 1.1, [(cam, person), (cam, np.ones_like(person))]) - 1.1) <= 0.0012
    assert np.isnan(profile.cone_entry(C, d, 1.1, [(cam, np.ones_like(person))]))
    assert np.isnan(profile.cone_entry(C, d, 1.1, [(cam, np.zeros_like(person))]))
    assert np.isnan(profile.cone_entry(C, d, 1.5, [(cam, person)]))  # entry outside the searched span


def test_profile_from_outline_gives_each_profile_cp_at_the_entry_plus_its_gap(monkeypatch):
    import facelift.surgery.pipeline as pl
    from facelift.detection import profile
    from facelift.detection.detect import profile_from_outline

    names = ("chin", "nose_tip", "nasion")
    front = _camera("face_front", t=(0.0, 0.0, 1.0))  # centre (0, 0, -1), looking along +z
    X = {"chin": [0.0, 0.0, 0.115], "nose_tip": [0.0, 0.0, 0.08], "nasion": [0.0, 0.0, 0.1]}

    class _Tri:
        def __init__(self, case):
            self.names = tuple(names)
            self.X = np.array([X[n] for n in names])

    monkeypatch.setattr(pl, "triangulate_case", _Tri)
    u = np.arange(1024)[None, :].repeat(1024, axis=0)
    person = u >= 612  # every ray along the optical axis enters the side view's person at z = 0.1
    case = _Case({"face_front": front, "side": _side_camera()}, {}, {}, _Template(names))
    pts = {"face_front": {n: [512.0, 512.0] for n in names}}
    ph = {"face_front": _photo("face_front", 1.0, 3), "side": _photo("side", 70.0, 3)}
    given, moved = profile_from_outline(case, pts, ph, lambda v: person if v == "side" else None)
    assert set(given) == {"chin", "nose_tip"}  # nasion is not a profile CP
    assert abs(given["chin"][2] - (0.1 + 1e-3 * profile.GAP_MM["chin"])) <= 0.0012
    assert abs(given["nose_tip"][2] - 0.1) <= 0.0012 and np.allclose(given["chin"][:2], 0.0)
    assert {m["cp"]: m["moved_mm"] for m in moved}["chin"] == pytest.approx(-15.0 + profile.GAP_MM["chin"], abs=1.3)
    # clicked by the user, no frontal photograph, or no keyed outline: nothing given
    clicked = dataclasses.replace(case, points_2d={"face_front": {"chin": [512.0, 512.0]}})
    assert set(profile_from_outline(clicked, pts, ph, lambda v: person)[0]) == {"nose_tip"}
    turned = {v: dataclasses.replace(p, yaw_deg=30.0) for v, p in ph.items()}
    assert profile_from_outline(case, pts, turned, lambda v: person) == ({}, [])
    assert profile_from_outline(case, pts, ph, lambda v: None) == ({}, [])


def test_only_photographs_far_enough_round_the_face_are_read():
    from facelift.detection import profile

    X, front = np.zeros(3), np.array([0.0, 0.0, -1.0])
    at = lambda deg: np.array([np.sin(np.radians(deg)), 0.0, -np.cos(np.radians(deg))])  # noqa: E731
    assert profile.turned_enough(X, front, at(66.0)) and profile.turned_enough(X, front, at(-90.0))
    assert not profile.turned_enough(X, front, at(59.0)) and not profile.turned_enough(X, front, at(-56.0)) and not profile.turned_enough(X, front, 3.0 * at(30.0))


def test_profile_cps_are_reported_as_such_not_as_the_users_exact_points():
    """Review: `--auto`'s profile CPs went into points_3d and the report called them "given", sigma 0."""
    from types import SimpleNamespace

    from facelift.surgery.pipeline import cp_sources

    case = SimpleNamespace(points_3d={"nose_tip": np.zeros(3), "chin": np.zeros(3)}, points_2d={"a": {"chin": [1, 2]}},
                           raw={"points_3d_sources": {"chin": "profile"}},
                           template=SimpleNamespace(cp_names=["nose_tip", "chin", "eye_l"]))
    tri = SimpleNamespace(table=lambda: [{"cp": "eye_l", "source": "triangulated", "sigma_mm": 0.4, "n_views": 2}])
    out = cp_sources(case, tri)
    assert out["nose_tip"] == {"source": "given", "sigma_mm": 0.0, "n_views": 0}
    assert out["chin"] == {"source": "profile", "sigma_mm": None, "n_views": 1}
    assert out["eye_l"]["source"] == "triangulated"
