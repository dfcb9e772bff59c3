"""One-view CPs whose ray grazes the visual hull (trial 15's t15_05: a jaw angle placed 22.8 mm deep without a
word): :func:`graze_length` measures how long a ray runs along the hull before entering it, and place_cps warns
where a CP is held at such a hit."""

import numpy as np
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
    assert out[0] == np.sqrt(0.003 ** 2 + 0.024 ** 2 / 12.0)
    np.testing.assert_array_equal(out[1:], sd[1:])  # at the limit, not held, head on: unchanged
