"""The CPs below the ear follow the ear rule (issue 13, facelift.detection.ears.follow_ears): known answers, fast."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from facelift.detection import ears
from facelift.detection.detect import PhotoDetection, ears_from_outline
from facelift.geometry.cameras import Camera

FW = 200.0


def test_followers_move_by_their_fraction_of_their_sides_mean_ear_move():
    before = {"tragus_l": (500.0, 400.0), "ear_lobe_l": (505.0, 460.0), "jaw_angle_l": (510.0, 520.0),
              "neck_l": (515.0, 600.0), "jaw_l": (480.0, 560.0), "temple_l": (490.0, 300.0),
              "tragus_r": (200.0, 400.0), "jaw_angle_r": (210.0, 520.0), "neck_r": (215.0, 600.0)}
    after = dict(before, tragus_l=(502.0, 410.0), ear_lobe_l=(506.0, 480.0))  # mean move (1.5, 15)
    out = ears.follow_ears(before, after)
    assert set(out) == {"jaw_angle_l", "neck_l"}  # the jaw and the temple do not follow; the right ear did not move
    np.testing.assert_allclose(out["jaw_angle_l"], (510.0 + 0.5 * 1.5, 520.0 + 0.5 * 15.0))
    np.testing.assert_allclose(out["neck_l"], (515.0 + 0.5 * 1.5, 600.0 + 0.5 * 15.0))
    own = ears.follow_ears(before, after, follow={"neck": 1.0, "jaw": 0.25})
    np.testing.assert_allclose(own["neck_l"], (516.5, 615.0))
    np.testing.assert_allclose(own["jaw_l"], (480.375, 563.75))
    assert set(ears.follow_ears(before, after, skip={"neck_l"})) == {"jaw_angle_l"}  # a click is never moved
    assert ears.follow_ears(before, after, follow={}) == {}
    assert ears.follow_ears(before, before) == {}  # no ear moved: nothing follows
    one = {k: v for k, v in after.items() if k != "tragus_l"}  # one ear CP is enough: its own move
    np.testing.assert_allclose(ears.follow_ears(before, one)["neck_l"], (515.5, 610.0))


def test_the_inputs_are_not_changed():
    before = {"ear_lobe_r": [10.0, 10.0], "neck_r": [12.0, 40.0]}
    after = {"ear_lobe_r": [10.0, 30.0], "neck_r": [12.0, 40.0]}
    keep = {k: list(v) for k, v in before.items()}, {k: list(v) for k, v in after.items()}
    out = ears.follow_ears(before, after)
    np.testing.assert_allclose(out["neck_r"], (12.0, 50.0))
    assert (before, after) == keep


def _camera(name, R=np.eye(3), t=(0.0, 0.0, 0.0)):
    K = np.array([[1000.0, 0.0, 512.0], [0.0, 1000.0, 512.0], [0.0, 0.0, 1.0]])
    return Camera(name=name, K=K, R=np.asarray(R, float), t=np.asarray(t, float), width=1024, height=1024)


@dataclasses.dataclass(frozen=True)
class _Case:
    cameras: dict
    points_2d: dict
    points_3d: dict
    template: object


@dataclasses.dataclass(frozen=True)
class _Template:
    cp_names: tuple


@pytest.mark.parametrize("clicked", [False, True])
def test_ears_from_outline_moves_the_followers_in_the_photograph_the_ears_moved_in(monkeypatch, clicked):
    import facelift.surgery.pipeline as pl

    names = ("ear_lobe_l", "tragus_l", "jaw_angle_l", "neck_l", "jaw_l", "nasion")
    front = _camera("face_front")
    side = _camera("face_left_30", R=[[np.cos(0.5), 0, np.sin(0.5)], [0, 1, 0], [-np.sin(0.5), 0, np.cos(0.5)]],
                   t=(-0.2, 0.0, 0.05))
    X = {"ear_lobe_l": [0.07, 0.02, 1.0], "tragus_l": [0.07, -0.01, 1.0], "jaw_angle_l": [0.06, 0.05, 1.0],
         "neck_l": [0.05, 0.09, 1.0], "jaw_l": [0.04, 0.07, 0.95], "nasion": [0.0, -0.03, 0.9]}

    class _Tri:  # the surgery's placement, stubbed: the CPs where they are
        def __init__(self, case):
            self.names = tuple(names)
            self.X = np.array([X[n] for n in names])

    monkeypatch.setattr(pl, "triangulate_case", _Tri)
    pts = {"face_left_30": {n: side.project(np.array([X[n]]))[0].tolist() for n in names}}
    clicks = {"face_left_30": {"neck_l": pts["face_left_30"]["neck_l"]}} if clicked else {}
    case = _Case({"face_front": front, "face_left_30": side}, clicks, {}, _Template(names))
    ph = {"face_front": PhotoDetection("face_front", True, 2.0, FW, np.zeros((6, 2)), np.zeros(6), np.zeros(6, bool)),
          "face_left_30": PhotoDetection("face_left_30", True, 30.0, FW, np.zeros((6, 2)), np.zeros(6),
                                         np.zeros(6, bool))}
    monkeypatch.setattr(ears, "ear_targets", lambda *a, **k: {"ear_lobe_l": (600.0, 560.0), "tragus_l": (600.0, 520.0)})
    out, moved = ears_from_outline(case, pts, ph, lambda v: np.ones((4, 4), bool))
    p0, p1 = pts["face_left_30"], out["face_left_30"]
    m = np.mean([np.subtract(p1[c], p0[c]) for c in ("ear_lobe_l", "tragus_l")], axis=0)
    assert np.linalg.norm(m) > 5.0  # the ears did move in the 30-degree photograph
    np.testing.assert_allclose(p1["jaw_angle_l"], np.add(p0["jaw_angle_l"], 0.5 * m), atol=0.01)
    if clicked:
        assert p1["neck_l"] == p0["neck_l"]
    else:
        np.testing.assert_allclose(p1["neck_l"], np.add(p0["neck_l"], 0.5 * m), atol=0.01)
    assert p1["jaw_l"] == p0["jaw_l"] and p1["nasion"] == p0["nasion"]
    want = {"ear_lobe_l", "tragus_l", "jaw_angle_l"} | (set() if clicked else {"neck_l"})
    assert {r["cp"] for r in moved} == want
    assert {r["cp"] for r in moved if r.get("follows") == "ears"} == want - {"ear_lobe_l", "tragus_l"}
    _, none = ears_from_outline(case, pts, ph, lambda v: np.ones((4, 4), bool), follow={})
    assert {r["cp"] for r in none} == {"ear_lobe_l", "tragus_l"}


# --- the forehead CPs' height from the frontal outline (facelift.detection.forehead) ---

from facelift.detection import forehead  # noqa: E402
from facelift.detection.detect import forehead_from_outline  # noqa: E402


def _dome(h=600, w=600, cx=300.0, cy=300.0, r=200.0):
    """A person mask: a disc of radius ``r`` (the skull's outline) over a body below its centre."""
    v, u = np.mgrid[0:h, 0:w]
    return ((u - cx) ** 2 + (v - cy) ** 2 <= r * r) | ((v >= cy) & (np.abs(u - cx) <= r))


def test_crown_row_is_the_first_person_row_of_the_column():
    m = _dome()
    assert forehead.crown_row(m, 300.0) == 100.0
    assert forehead.crown_row(m, 299.6) == 100.0  # rounded to the nearest column
    want = float(np.ceil(300.0 - np.sqrt(200.0 ** 2 - 120.0 ** 2)))  # the disc's first row 120 px off the centre
    assert forehead.crown_row(m, 420.0) == want
    assert forehead.crown_row(m, 550.0) is None and forehead.crown_row(m, -3.0) is None  # no person, outside


def test_forehead_rows_are_the_fractions_of_the_span_from_the_crown_to_the_base():
    m = _dome()
    uv_of = {"nasion": (300.0, 340.0), "brow_mid_l": (380.0, 320.0), "brow_mid_r": (220.0, 320.0)}
    props = {"forehead": (303.0, 150.0), "forehead_l": (380.0, 170.0), "forehead_r": (220.0, 160.0)}
    out = forehead.forehead_rows(m, uv_of, props, 300.0)
    f = {cp: fr for cp, (_, fr) in forehead.FRACTION.items()}
    np.testing.assert_allclose(out["forehead"], (303.0, 100.0 + f["forehead"] * 240.0))  # the nasion's column
    top_side = forehead.crown_row(m, 380.0)
    np.testing.assert_allclose(out["forehead_l"], (380.0, top_side + f["forehead_l"] * (320.0 - top_side)))
    np.testing.assert_allclose(out["forehead_r"], (220.0, top_side + f["forehead_r"] * (320.0 - top_side)))
    # a row farther than MAX_MOVE face widths from the proposal is not used (hair, a hat): 300 px face, 30 px
    far = forehead.forehead_rows(m, uv_of, {"forehead": (300.0, 100.0 + f["forehead"] * 240.0 + 31.0)}, 300.0)
    assert far == {}
    # no base, no crown in the column: left out; own fractions
    assert forehead.forehead_rows(m, {"nasion": (300.0, 340.0)}, {"forehead_l": (380.0, 170.0)}, 300.0) == {}
    assert forehead.forehead_rows(np.zeros_like(m), uv_of, props, 300.0) == {}
    own = forehead.forehead_rows(m, uv_of, {"forehead": (300.0, 200.0)}, 300.0,
                                 fractions={"forehead": ("nasion", 0.5)})
    np.testing.assert_allclose(own["forehead"], (300.0, 220.0))


def test_forehead_from_outline_moves_only_unclicked_frontal_only_proposals():
    names = ("forehead", "forehead_l", "forehead_r", "nasion", "brow_mid_l", "brow_mid_r")
    uv = np.array([[300.0, 150.0], [380.0, 170.0], [220.0, 200.0], [300.0, 340.0], [380.0, 320.0], [220.0, 320.0]])
    front = PhotoDetection("face_front", True, 1.0, 300.0, uv, np.ones(6), np.ones(6, bool))
    side = PhotoDetection("face_left_30", True, 30.0, 300.0, uv, np.ones(6), np.ones(6, bool))
    pts = {"face_front": {n: list(u) for n, u in zip(names, uv)}, "face_left_30": {"forehead_r": [250.0, 210.0]}}
    clicks = {"face_left_30": {"forehead_l": [1.0, 2.0]}}
    case = _Case({}, clicks, {}, _Template(names))
    out, moved = forehead_from_outline(case, pts, {"face_front": front, "face_left_30": side}, lambda v: _dome())
    assert [m["cp"] for m in moved] == ["forehead"]  # forehead_l is clicked, forehead_r has another photograph
    assert out["face_front"]["forehead"][1] == pytest.approx(100.0 + forehead.FRACTION["forehead"][1] * 240.0)
    assert out["face_front"]["forehead_l"] == pts["face_front"]["forehead_l"]
    assert pts["face_front"]["forehead"] == [300.0, 150.0]  # the input is not changed
    assert forehead_from_outline(case, pts, {"face_front": front}, lambda v: None) == (pts, [])
    turned = {"face_left_30": side}  # no frontal photograph: nothing
    assert forehead_from_outline(case, pts, turned, lambda v: _dome()) == (pts, [])
