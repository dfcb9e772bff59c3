"""h-throat (issue 11, the surface under the chin): the mask's depth under the chin fused with the visual hull's
own looseness (``chin_fuse``, :func:`facelift.surgery.deform.under_chin_weight`)."""

import numpy as np
import pytest
import trimesh

from facelift.surgery.deform import _smoothstep, midline_weight, pyramids_hull_warp, under_chin_weight
from conftest import band_sphere_case

UP = np.array([0.0, 0.0, 1.0])


def _sphere(radius=0.08, level=3):
    s = trimesh.creation.icosphere(level)
    return np.asarray(s.vertices) * radius, np.asarray(s.faces, np.int64)


def test_under_chin_weight_known_answers():
    """Full weight where the surface faces down below the point, none above it or where it faces up or sideways
    beyond the normal's range; the ramp below the point is a smoothstep."""
    V, F = _sphere()
    w = under_chin_weight(V, F, (np.zeros(3), UP, 0.01), normal=(0.3, 0.7))
    z = V[:, 2] / 0.08  # the unit normal's up component on a sphere
    assert np.all(w[z > 0] == 0.0)  # above the point (and facing up)
    assert np.all(w[z < -0.75] > 0.99)  # facing down, more than 1 cm below
    assert np.all(w[(z < 0) & (-z < 0.25)] < 1e-9)  # facing sideways: -n.up < lo
    # below a point 5 cm under the centre only the cap beneath it counts, fading over the ramp
    w2 = under_chin_weight(V, F, (np.array([0.0, 0.0, -0.05]), UP, 0.02), normal=(-1.0, -0.999))
    h = (-0.05 - V[:, 2]) / 0.02
    assert np.allclose(w2, _smoothstep(np.clip(h, 0, 1)), atol=1e-9)


def test_chin_fuse_moves_a_too_deep_underside_out_to_the_offset():
    """A mask sphere 5 mm inside a spherical hull, offset 1 mm: the part facing down is fused to the hull's offset
    (k = 1: all the way, less the excess fade), the rest is left where the pyramids put it."""
    u, F, B, bases, hV, hF, kw = band_sphere_case()
    kw = {k: v for k, v in kw.items() if not k.startswith("looseness")}
    V = u * 0.075
    used = np.unique(F)
    base = pyramids_hull_warp(V, F, B, bases, B, bases, hV, hF, **kw)
    on = pyramids_hull_warp(V, F, B, bases, B, bases, hV, hF, chin_fuse=1.0, chin_below=(np.zeros(3), UP, 0.01),
                            chin_normal=(0.3, 0.7), chin_max_excess=0.03, **kw)
    r0, r1 = np.linalg.norm(base, axis=1), np.linalg.norm(on, axis=1)
    assert np.allclose(r0[used], 0.075)  # inside the hull: the clamp leaves it
    z = u[:, 2]
    bottom = np.intersect1d(used, np.flatnonzero(z < -0.9))
    e = 0.080 - 0.075 - 0.001
    want = 0.075 + (1 - _smoothstep(e / 0.03)) * e
    assert np.median(np.abs(r1[bottom] - want)) < 2e-4
    top = np.intersect1d(used, np.flatnonzero(z > 0.0))
    assert np.array_equal(on[top], base[top])
    # half the gain, half the move
    half = pyramids_hull_warp(V, F, B, bases, B, bases, hV, hF, chin_fuse=0.5, chin_below=(np.zeros(3), UP, 0.01),
                              chin_normal=(0.3, 0.7), chin_max_excess=0.03, **kw)
    assert np.median(np.abs(np.linalg.norm(half, axis=1)[bottom] - (0.075 + 0.5 * (want - 0.075)))) < 2e-4


def test_chin_fuse_off_or_pointwise_changes_nothing():
    u, F, B, bases, hV, hF, kw = band_sphere_case()
    V = u * 0.075
    base = pyramids_hull_warp(V, F, B, bases, B, bases, hV, hF, **kw)
    off = pyramids_hull_warp(V, F, B, bases, B, bases, hV, hF, chin_fuse=0.0, chin_below=(np.zeros(3), UP, 0.01), **kw)
    assert np.array_equal(base, off)
    # point by point (no faces, as Deformation.warp calls it) the chin's part is not applied
    kw1 = {k: v for k, v in kw.items() if not k.startswith("looseness")}
    pw = pyramids_hull_warp(V, np.zeros((0, 3), np.int64), B, bases, B, bases, hV, hF, chin_fuse=1.0,
                            chin_below=(np.zeros(3), UP, 0.01), **kw1)
    assert np.array_equal(pw, pyramids_hull_warp(V, np.zeros((0, 3), np.int64), B, bases, B, bases, hV, hF, **kw1))


def test_the_band_gives_way_to_the_chin():
    """Where the chin's weight is full, the looseness band's fusion does not add its own move on top (one fusion
    per point): the bottom ends where the chin's fusion alone takes it."""
    u, F, B, bases, hV, hF, kw = band_sphere_case()
    V = u * 0.075
    used = np.unique(F)
    chin = dict(chin_fuse=1.0, chin_below=(np.zeros(3), UP, 0.01), chin_normal=(0.3, 0.7), chin_max_excess=0.03)
    both = pyramids_hull_warp(V, F, B, bases, B, bases, hV, hF, looseness_fuse=0.5, **chin, **kw)
    kw1 = {k: v for k, v in kw.items() if not k.startswith("looseness")}
    alone = pyramids_hull_warp(V, F, B, bases, B, bases, hV, hF, **chin, **kw1)
    bottom = np.intersect1d(used, np.flatnonzero(u[:, 2] < -0.9))
    assert np.median(np.abs(np.linalg.norm(both, axis=1)[bottom] - np.linalg.norm(alone, axis=1)[bottom])) < 2e-4


def test_midline_weight_known_answers():
    V = np.array([[0.0, 0, 0], [0.01, 0.3, -0.2], [-0.02, 0, 0], [0.04, 0, 0], [-0.05, 1, 1]])
    w = midline_weight(V, np.array([1.0, 0, 0]), np.zeros(3), 0.04)
    assert np.allclose(w, [1.0, 1 - _smoothstep(0.25), 0.5, 0.0, 0.0])


def test_the_pipeline_passes_the_chin_options(monkeypatch):
    """``pipeline.run`` gives the deformer :data:`pipeline.CHIN_OPTIONS`, the chin CP and the person's up, and the
    template's midline from its jaw CPs; ``deform_options={"chin_fuse": 0}`` turns it off; ``--deform pyramids``
    (the paper) never sees it."""
    from facelift.io.case import load_case
    from facelift.surgery import deform as dm
    from facelift.surgery import pipeline as pl
    from conftest import DEMO

    class Stop(Exception):
        pass

    seen = {}

    def spy(*args, **kw):
        seen.clear()
        seen.update(kw)
        raise Stop

    monkeypatch.setattr(dm, "pyramids_hull_warp", spy)
    case = load_case(DEMO)
    with pytest.raises(Stop):
        pl.run(case, silhouette=False, stereo=False, cp_reread=False)
    assert {k: seen[k] for k in pl.CHIN_OPTIONS} == pl.CHIN_OPTIONS
    point, up, ramp = seen["chin_below"]
    assert ramp == pl.CHIN_RAMP and abs(np.linalg.norm(up) - 1) < 1e-12 and point.shape == (3,)
    T = case.template
    axis, centre, width = seen["chin_lateral"]
    jl, jr = T.cp_positions()[T.cp_names.index("jaw_l")], T.cp_positions()[T.cp_names.index("jaw_r")]
    assert np.allclose(axis, (jl - jr) / np.linalg.norm(jl - jr)) and np.allclose(centre, (jl + jr) / 2)
    assert width == pytest.approx(pl.CHIN_LATERAL * 0.5 * np.linalg.norm(jl - jr))
    with pytest.raises(Stop):
        pl.run(case, silhouette=False, stereo=False, cp_reread=False, deform_options={"chin_fuse": 0.0})
    assert seen["chin_fuse"] == 0.0 and "chin_below" not in seen and "chin_lateral" not in seen
    called = []

    def spy_paper(*args, **kw):
        called.append(kw)
        raise Stop

    monkeypatch.setattr(dm, "pyramid_warp", spy_paper)
    with pytest.raises(Stop):
        pl.run(case, deform="pyramids", silhouette=False, stereo=False, cp_reread=False)
    assert called == [{}]
