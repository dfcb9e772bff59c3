"""The photo figures tell detected CPs (`run --auto`'s landmark model) from clicked ones (blue circles, the title)."""

from types import SimpleNamespace

import numpy as np

from facelift.geometry.cameras import look_at
from facelift.viz import figures
from facelift.viz.report import _photos_of


def test_the_title_names_what_the_cps_are():
    e = np.zeros(0)
    assert figures._photo_title("cam", 5, e) == "cam: 5 clicked CPs"
    assert figures._photo_title("cam", 5, e, 5) == "cam: 5 detected CPs"
    assert figures._photo_title("cam", 5, e, 3) == "cam: 5 CPs (2 clicked, 3 detected)"


def test_detected_cps_are_drawn_blue_and_the_photos_carry_them():
    cam = look_at("cam", [0.0, 0.0, 1.0], [0, 0, 0], [0, 1, 0], f=800, width=320, height=240)
    pts = {"nose_tip": (160.0, 120.0), "chin": (160.0, 180.0)}

    def blue(detected):
        img = np.asarray(figures.photo_canvas(name="cam", camera=cam, clicked=pts, reprojected={}, width_px=480,
                                              detected=detected).image)[..., :3].astype(int)
        return int(((img[..., 2] > 200) & (img[..., 0] < 80) & (img[..., 1] < 140)).sum())

    assert blue(()) == 0 and blue(("nose_tip",)) > 0 and blue(("nose_tip", "chin")) > blue(("nose_tip",))
    case = SimpleNamespace(cameras={"cam": cam}, points_2d={"cam": pts}, points_3d={}, dir=None,
                           raw={"points_2d_detected": {"cam": ["chin", "not_here"]}})
    (ph,) = _photos_of(SimpleNamespace(case=case, triangulation=None))
    assert ph["detected"] == ("chin",)
    assert figures._photo_signature(ph) != figures._photo_signature({**ph, "detected": ()})  # redrawn, not reused
