"""Full-body photographs (trial 16: three 3000 x 4000 studio views, the face 150 px high, "no face found in any
photograph" although MediaPipe finds it in a crop): when the landmark model finds no face in a whole photograph,
it is run again on the crop of the body's head (``detect.head_box``)."""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np
import pytest
from PIL import Image

from facelift.detection import detect as D
from facelift.detection.mapping import load_map
from facelift.geometry.cameras import Camera
from facelift.io.case import load_case
from conftest import DEMO

ZOOM = 6  # the demo's 1024 px face photographs shrunk 6 x onto a full-body camera's canvas
W, H = 2400, 3200
AT = {"face_left_30": (900, 700), "face_right_30": (1100, 650)}


def _zoomed_out(case, name):
    """A camera with the demo camera's pose and 1/ZOOM its focal length on a W x H canvas, and its photograph:
    the demo's, shrunk, on the backdrop's colour (what a full-body view of the same head shows)."""
    cam = case.cameras[name]
    rgb = np.array(Image.open(cam.image).convert("RGB"))
    small = np.array(Image.fromarray(rgb).resize((rgb.shape[1] // ZOOM, rgb.shape[0] // ZOOM), Image.BILINEAR))
    ox, oy = AT[name]
    canvas = np.empty((H, W, 3), np.uint8)
    canvas[:] = rgb[4, 4]
    canvas[oy:oy + small.shape[0], ox:ox + small.shape[1]] = small
    K = np.array(cam.K, float)
    K[0, 0] /= ZOOM
    K[1, 1] /= ZOOM
    K[0, 2] = (K[0, 2] + 0.5) / ZOOM - 0.5 + ox
    K[1, 2] = (K[1, 2] + 0.5) / ZOOM - 0.5 + oy
    return Camera(name, K, cam.R, cam.t, W, H), canvas


@pytest.fixture(scope="module")
def full_body():
    warnings.simplefilter("ignore")
    case = load_case(DEMO)
    views = {n: _zoomed_out(case, n) for n in AT}
    small = dataclasses.replace(case, cameras={n: c for n, (c, _) in views.items()})
    return case, small, {n: img for n, (_, img) in views.items()}


def test_head_box_holds_the_face_clicks(full_body):
    case, small, _ = full_body
    up = D.head_ups(small)[0]
    for n, cam in small.cameras.items():
        box = D.head_box(small.body.V, up, cam)
        assert box is not None
        x0, y0, x1, y1 = box
        assert x1 - x0 == pytest.approx(y1 - y0, abs=2) and (x1 - x0) < 0.2 * W  # a square, far smaller than the photo
        uv = np.array(list(case.points_2d[n].values()))
        uv = (uv + 0.5) / ZOOM - 0.5 + AT[n]
        assert (uv[:, 0] > x0).all() and (uv[:, 0] < x1).all() and (uv[:, 1] > y0).all() and (uv[:, 1] < y1).all()
    assert D.head_box(small.body.V, None, small.cameras["face_left_30"]) is None
    c = small.cameras["face_left_30"]
    turn = np.diag([-1.0, 1.0, -1.0])  # the same camera centre, looking the other way: the head is behind it
    assert D.head_box(small.body.V, up, Camera("b", c.K, turn @ c.R, turn @ c.t, W, H)) is None


def test_a_full_body_view_is_detected_in_the_head_crop(full_body):
    case, small, photos = full_body
    lmap = load_map(case.template)
    n = "face_left_30"
    assert not D.detect_photo(photos[n], lmap, camera=n).found  # the whole photograph: the model finds no face
    det = D.detect_case(small, photos=photos, reproject=False)
    assert det.no_face == ()
    assert set(det.head_crop) == set(AT)
    for v in AT:  # the proposals land on the demo's clicks, shrunk (1 px clicks on a 1024 px face: ~0.2 px here)
        common = [cp for cp in det.points_2d[v] if cp in case.points_2d[v]]
        assert len(common) >= 20
        got = np.array([det.points_2d[v][cp] for cp in common])
        ref = (np.array([case.points_2d[v][cp] for cp in common]) + 0.5) / ZOOM - 0.5 + AT[v]
        assert np.median(np.linalg.norm(got - ref, axis=1)) < 2.0
    assert det.to_json()["flagged"]["head_crop"] == det.head_crop


def _inside(uv, box):
    x0, y0, x1, y1 = box
    return bool((uv[:, 0] > x0).all() and (uv[:, 0] < x1).all() and (uv[:, 1] > y0).all() and (uv[:, 1] < y1).all())


def _face_uv(case, small, n):
    return (np.array(list(case.points_2d[n].values())) + 0.5) / ZOOM - 0.5 + AT[n]


def test_hands_held_above_the_head_are_passed_over(full_body):
    """Two forearms from the shoulders to 0.45 m above the crown, 0.15 m either side of the head's axis (review;
    within the axis filter's reach): the top window holds the hands, a window lower down the face."""
    case, small, _ = full_body
    up = D.head_ups(small)[0]
    V = small.body.V
    top = V[np.argmax(V @ up)]
    side = np.cross(up, small.cameras["face_left_30"].R[2])
    side /= np.linalg.norm(side)
    s = np.linspace(-0.30, 0.45, 300)[:, None]
    arms = np.vstack([top + k * 0.15 * side + s * up for k in (-1, 1)])
    Va = np.vstack([V, arms])
    n = "face_left_30"
    cam = small.cameras[n]
    boxes = [D.head_box(Va, up, cam, drop=k) for k in D.HEAD_CROP_DROPS_M]
    assert not _inside(_face_uv(case, small, n), boxes[0])  # the top window: the hands
    assert any(b is not None and _inside(_face_uv(case, small, n), b) for b in boxes[1:])


def test_a_rolled_rig_tries_both_ends_of_the_body(full_body):
    """Portrait photographs calibrated on sideways pixels: the cameras' up is horizontal; the body's long axis is
    tried both ways (review: the crop sat on the body's side)."""
    case, small, _ = full_body
    roll = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    rolled = dataclasses.replace(small, cameras={n: Camera(n, c.K, roll @ c.R, roll @ c.t, W, H)
                                                 for n, c in small.cameras.items()})
    ups = D.head_ups(rolled)
    assert len(ups) == 2 and abs(float(ups[0] @ ups[1]) + 1) < 1e-9
    assert abs(float(ups[0] @ D.head_ups(small)[0])) > 0.99  # the body's axis, either way
    assert len(D.head_ups(small)) == 1


def test_the_ideal_image_of_a_box_is_that_part_of_the_whole():
    from facelift.geometry.cameras import look_at

    cam = look_at("c", [0, 0, -1.0], [0, 0, 0], [0, -1, 0], f=300.0, width=200, height=160,
                  dist=[0.9, -0.35, 0.001, -0.001, 0.02, 1.15, -0.2, 0.05])
    rgb = np.random.default_rng(0).integers(0, 255, (160, 200, 3), dtype=np.uint8)
    box = (30, 20, 150, 120)
    assert np.array_equal(D.ideal_photo(rgb, cam, box), D.ideal_photo(rgb, cam)[20:120, 30:150])
    plain = look_at("p", [0, 0, -1.0], [0, 0, 0], [0, -1, 0], f=300.0, width=200, height=160)
    assert np.array_equal(D.ideal_photo(rgb, plain, box), rgb[20:120, 30:150])
