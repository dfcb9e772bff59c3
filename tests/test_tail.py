"""The face error's tail (issue 11's p95, benchmarks/results/tail.md): its breakdown, and the lower face's one-view CPs
put on the visual hull's convex level.  Known answers on spheres and hand-made arrays."""
from __future__ import annotations

import numpy as np
import pytest
import trimesh

from facelift.evaluation import tail
from facelift.geometry.mesh import Mesh
from facelift.surgery import triangulate as tr

R = 0.1
L = 0.003


def _sphere(radius, subdivisions=5):
    s = trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius)
    return Mesh(np.asarray(s.vertices, float), np.asarray(s.faces, np.int64))


@pytest.fixture(scope="module")
def hull():
    return _sphere(R)


def test_above_quantile_keeps_the_samples_past_the_percentile():
    e = np.arange(100, dtype=float)  # p95 (linear) = 94.05
    m = tail.above_quantile(e, 95)
    assert m.sum() == 5 and np.all(np.flatnonzero(m) == np.arange(95, 100))
    assert tail.above_quantile(np.ones(10), 95).sum() == 0  # a flat error has no tail


def test_signed_errors_say_which_side_of_the_truth_the_result_lies():
    rng = np.random.default_rng(0)
    N = rng.normal(size=(200, 3))
    N /= np.linalg.norm(N, axis=1, keepdims=True)
    P = 0.1 * N  # true samples on a sphere of 10 cm, their outward normals N
    big, small = _sphere(0.102, 4), _sphere(0.097, 4)
    s_big = tail.signed_errors(P, N, big.V, big.F)
    s_small = tail.signed_errors(P, N, small.V, small.F)
    assert np.all(s_big > 0) and np.all(s_small < 0)  # a result too fat is outside, too thin inside
    assert np.allclose(s_big, 0.002, atol=1.5e-4) and np.allclose(s_small, -0.003, atol=1.5e-4)


def test_view_cosines_and_incidence_bins():
    P = np.zeros((3, 3))
    N = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    C = np.array([[0.0, 0.0, 2.0], [2.0, 0.0, 2.0]])  # straight above, and at 45 degrees
    seen = np.array([[True, True], [True, True], [False, False]])
    c = tail.view_cosines(P, N, C, seen)
    assert np.allclose(c[0], [1.0, np.sqrt(0.5)]) and np.allclose(c[1], [0.0, np.sqrt(0.5)])
    assert np.all(np.isnan(c[2]))
    assert tail.incidence_bins(c).tolist() == ["frontal/2", "oblique/2", "unseen"]
    assert tail.incidence_bins(np.array([[0.3, np.nan]])).tolist() == ["grazing/1"]


def test_share_by_label_counts_the_tail_against_the_face():
    e = np.array([1.0, 1.0, 1.0, 1.0, 5.0, 6.0, 1.0, 1.0, 1.0, 7.0])
    lab = np.array(["a", "a", "a", "a", "b", "b", "a", "a", "a", "a"])
    t = e > 4
    out = tail.share_by_label(lab, t, e)
    assert out["b"][0] == pytest.approx(2 / 3) and out["b"][1] == pytest.approx(0.2)
    assert out["b"][2] == pytest.approx(5.5) and out["a"][2] == pytest.approx(7.0)
    assert out["a"][3] == pytest.approx(14 / 8)
    assert sum(v[0] for v in out.values()) == pytest.approx(1.0)


def test_convex_level_reads_the_looseness_left_once_the_template_depth_is_taken_off():
    rng = np.random.default_rng(1)
    t = np.concatenate([np.zeros(12), rng.uniform(0.002, 0.01, 12)])  # convex anchors and concave ones
    d = L + t + rng.normal(0, 2e-4, len(t))
    lev, sd = tr.convex_level(d, t)
    assert lev == pytest.approx(L, abs=2e-4) and 0 < sd < 5e-4
    lev3, _ = tr.convex_level(d, t, stat="q3")  # the convex anchors' third quartile: a little deeper
    assert L < lev3 < L + 4e-4
    assert np.isnan(tr.convex_level(np.array([np.nan]), np.array([0.0]))[0])
    with pytest.raises(ValueError, match="stat"):
        tr.convex_level(d, t, stat="mean")


def test_a_convex_one_view_cp_goes_to_the_hulls_level_and_a_concave_one_keeps_its_depth(hull):
    # the person: a sphere of radius R - L inside the hull (looseness L); rays along +z, offset b from the centre
    b = np.array([0.0, 0.05, 0.08, 0.05])
    O = np.stack([b, np.zeros(4), np.full(4, -1.0)], axis=1)
    D = np.tile([0.0, 0.0, 1.0], (4, 1))
    entry, exit_ = tr.hull_intervals(tr.ray_mesh_hits(O, D, hull.V, hull.F))
    skin = 1.0 - np.sqrt((R - L) ** 2 - b ** 2)
    lam0 = skin + np.array([0.008, -0.006, 0.01, 0.004])  # the template's predictions, wrong
    sd0 = np.full(4, 0.004)
    rng = np.random.default_rng(2)
    Ta = rng.normal(size=(10, 3))  # anchors: a similarity of scale 1 (their spread only sets the scale)
    t_anchor = np.zeros(10)
    t_one = np.array([0.0, 0.0, 0.0, 0.006])  # the last CP in a concavity of the template's section
    lam, sd = tr._on_convex_level(lam0, sd0, O, D, entry, exit_, hull, Ta, Ta, np.full(10, L), t_anchor, t_one)
    assert np.allclose(lam[:3], skin[:3], atol=2e-4), 1e3 * (lam - skin)
    assert lam[3] == lam0[3] and sd[3] == sd0[3]
    assert np.all(sd[:3] > 0)
    # not eligible (above the barycenter): unchanged
    lam_e, _ = tr._on_convex_level(lam0, sd0, O, D, entry, exit_, hull, Ta, Ta, np.full(10, L), t_anchor, t_one,
                                   eligible=np.array([True, False, False, False]))
    assert lam_e[0] == pytest.approx(skin[0], abs=2e-4) and np.all(lam_e[1:] == lam0[1:])
    assert np.all(lam0 == skin + np.array([0.008, -0.006, 0.01, 0.004]))  # the input not mutated


def test_the_lower_face_is_below_the_templates_barycenter():
    from facelift.surgery.pipeline import _below_barycenter
    from facelift.surgery.template import load_template

    T = load_template("makehuman")
    below = dict(zip(T.cp_names, _below_barycenter(T)))
    assert all(below[n] for n in ("jaw_l", "jaw_angle_r", "cheekbone_l", "chin", "throat"))
    assert not any(below[n] for n in ("brow_outer_l", "temple_r", "forehead", "eye_outer_l", "nasion"))
