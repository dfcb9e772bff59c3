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
    up = D._case_up(small)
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
