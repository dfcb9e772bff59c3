"""The neck band's prior (issue 11): the visual hull's looseness read in the photographs, and what it moves.

Known answers and invariants: a hull 3 mm looser than a photographed ellipsoid reads 3 mm along its
outline (``silhouette.hull_looseness``); the mask's band is held that deep (``pyramids_hull_warp(looseness=)``)
and the body's band beyond the seam too (``deform.band_looseness_pull``): never outwards, nothing beyond the
band, identity with zero looseness.
"""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from facelift.geometry.cameras import look_at
from facelift.surgery import silhouette as S
from facelift.surgery.deform import _outer_band_distance, _smoothstep, band_looseness_pull, pyramids_hull_warp

from conftest import ellipsoid_alpha


def _ellipsoid(axes, sub=5):
    s = trimesh.creation.icosphere(sub)
    return np.asarray(s.vertices) * axes, np.asarray(s.faces, np.int64)


@pytest.fixture(scope="module")
def view():
    cam = look_at("front", [0.0, 0.0, -0.5], [0.0, 0.0, 0.0], [0.0, -1.0, 0.0], f=800.0, width=400, height=400)
    truth = np.array([0.080, 0.100, 0.080])
    return cam, ellipsoid_alpha(cam, truth, ss=3).astype(np.float32), truth


@pytest.mark.parametrize("delta", [0.003, 0.0])
def test_hull_looseness_reads_the_gap_along_the_outline(view, delta):
    cam, alpha, truth = view
    V, F = _ellipsoid(truth + delta)
    box = S.view_box(cam, V, pad=0.01)
    P, N, L = S.hull_looseness(cam, alpha, V, F, box)
    assert len(P) > 100  # the whole rim
    ray = (P - cam.center) / np.linalg.norm(P - cam.center, axis=1, keepdims=True)
    assert np.all(np.abs(np.einsum("ij,ij->i", N, ray)) < 0.1)  # on the contour generator
    assert abs(np.median(L) - delta) < 3e-4  # 0.2 mm a pixel here: within a pixel and a half
    assert np.percentile(np.abs(L - delta), 90) < 6e-4


def test_hull_looseness_keeps_a_person_outside_the_hull_negative(view):
    cam, alpha, truth = view
    V, F = _ellipsoid(truth - 0.002)  # a wrong hull: the person sticks out of it
    P, _, L = S.hull_looseness(cam, alpha, V, F, S.view_box(cam, V, pad=0.01))
    assert len(P) > 100 and abs(np.median(L) + 0.002) < 3e-4


def test_hull_looseness_of_nothing_is_empty(view):
    cam, alpha, _ = view
    P, N, L = S.hull_looseness(cam, alpha, np.zeros((0, 3)), np.zeros((0, 3), np.int64), (0, 0, 400, 400))
    assert P.shape == (0, 3) and N.shape == (0, 3) and L.shape == (0,)


# ---------------------------------------------------------------- the mask's band


@pytest.fixture(scope="module")
def cap():
    """An identity pyramid set (icosahedron, B = 0), a cap of a 9 cm sphere (the mask) outside an 8 cm hull."""
    m = trimesh.creation.icosahedron()
    bases = (np.asarray(m.vertices) * 0.1)[np.asarray(m.faces)]
    s = trimesh.creation.icosphere(4)
    V = np.asarray(s.vertices) * 0.09
    F = np.asarray(s.faces, np.int64)
    keep = (V[F][:, :, 2] > 0.03).all(axis=1)
    F = F[keep]
    used = np.unique(F)
    remap = -np.ones(len(V), np.int64)
    remap[used] = np.arange(len(used))
    hV, hF = _ellipsoid(np.full(3, 0.08), 4)
    return np.zeros(3), bases, V[used], remap[F], hV, hF


def _warp(cap, **kw):
    B, bases, V, F, hV, hF = cap
    return pyramids_hull_warp(V, F, B, bases, B, bases, hV, hF, offset=0.002, cp_falloff=0.0, outward=False, **kw)


def _rim_readings(cap, depth):
    """Readings at the hull right under the cap's border (the seam), ``depth`` each."""
    B, bases, V, F, hV, hF = cap
    rim = V[_outer_band_distance(V, F) == 0]
    A = rim / np.linalg.norm(rim, axis=1, keepdims=True) * 0.08
    return A, np.full(len(A), depth)


def test_band_is_held_deeper_never_outwards_and_nothing_beyond_it(cap):
    B, bases, V, F, hV, hF = cap
    base = _warp(cap)
    out = _warp(cap, looseness=_rim_readings(cap, 0.006), looseness_band=0.02, looseness_width=0.02)
    r0, r = np.linalg.norm(base, axis=1), np.linalg.norm(out, axis=1)
    assert np.all(r <= r0 + 1e-12)  # never outwards of where the plain clamp puts it
    g = _outer_band_distance(V, F)
    far = g >= 0.02
    assert far.sum() > 50
    np.testing.assert_array_equal(out[far], base[far])  # no effect beyond the band
    border = g == 0
    assert np.all(r[border] < r0[border] - 0.002)  # the seam itself held deeper, towards the readings' 6 mm
    assert np.all(r[border] > 0.08 - 0.006 - 1e-3)  # never deeper than the readings (up to the hull's chords)


@pytest.mark.parametrize("readings", ["zero", "shallow", "none"])
def test_band_is_the_plain_clamp_when_the_hull_is_no_looser(cap, readings):
    A, d = _rim_readings(cap, 0.0 if readings == "zero" else 0.001)
    loose = (np.zeros((0, 3)), np.zeros(0)) if readings == "none" else (A, d)
    np.testing.assert_array_equal(_warp(cap, looseness=loose, looseness_band=0.02), _warp(cap))


def test_band_only_below_the_barycenter(cap):
    B, bases, V, F, hV, hF = cap
    base = _warp(cap)
    up = np.array([0.0, 1.0, 0.0])
    out = _warp(cap, looseness=_rim_readings(cap, 0.006), looseness_band=0.02, looseness_below=(up, 0.01))
    above = V @ up > 0.0  # the barycenter B = 0; at and above it the weight is 0
    np.testing.assert_array_equal(out[above], base[above])
    assert np.any(np.linalg.norm(out[~above], axis=1) < np.linalg.norm(base[~above], axis=1) - 1e-3)


# ---------------------------------------------------------------- the body's band beyond the seam


def _plane(n=41, half=0.1):
    x, y = np.meshgrid(np.linspace(-half, half, n), np.linspace(-half, half, n))
    V = np.stack([x.ravel(), y.ravel(), np.zeros(x.size)], axis=1)
    return V, np.tile([0.0, 0.0, 1.0], (len(V), 1))


SEAM = np.array([[-0.2, 0.0, 0.0], [0.2, 0.0, 0.0]])


def test_body_band_known_answer_on_a_plane():
    V, N = _plane()
    depth = np.full(len(V), 0.004)
    D = band_looseness_pull(V, N, np.zeros(len(V)), np.ones(len(V), bool), SEAM, depth, radius=0.05)
    want = -_smoothstep(1.0 - np.abs(V[:, 1]) / 0.05) * 0.004
    np.testing.assert_allclose(D[:, 2], want, atol=1e-15)
    np.testing.assert_array_equal(D[:, :2], 0.0)  # along the normal only
    assert np.all(D[np.abs(V[:, 1]) >= 0.05] == 0.0)  # nothing beyond the band
    assert D[:, 2].min() == pytest.approx(-0.004)  # the full looseness on the seam


def test_body_band_never_outwards_and_identity_at_zero():
    V, N = _plane()
    rng = np.random.default_rng(0)
    depth = rng.uniform(-0.002, 0.006, len(V))  # negative readings count as 0
    inside = rng.uniform(-0.001, 0.005, len(V))
    region = rng.random(len(V)) < 0.7
    D = band_looseness_pull(V, N, inside, region, SEAM, depth, radius=0.05)
    assert np.all(D[:, 2] <= 0.0)  # never outwards
    assert np.all(D[~region] == 0.0)  # only where allowed
    deep = inside >= _smoothstep(1.0 - np.abs(V[:, 1]) / 0.05) * np.maximum(depth, 0)
    assert np.all(D[deep] == 0.0)  # already that deep (the seam pull put it there): unmoved
    # never deeper than the looseness
    assert np.all(np.maximum(inside, 0) - D[:, 2] <= np.maximum(np.maximum(depth, 0), np.maximum(inside, 0)) + 1e-15)
    Z = band_looseness_pull(V, N, inside, region, SEAM, np.zeros(len(V)), radius=0.05)
    np.testing.assert_array_equal(Z, 0.0)  # no looseness: the input body


def test_body_band_below_only_and_bad_radius():
    V, N = _plane()
    up = np.array([0.0, 1.0, 0.0])
    D = band_looseness_pull(V, N, np.zeros(len(V)), np.ones(len(V), bool), SEAM, np.full(len(V), 0.004), radius=0.05,
                            below=(up, 0.01), B=np.zeros(3))
    assert np.all(D[V[:, 1] >= 0] == 0.0) and D[V[:, 1] < -0.01, 2].min() < -0.003
    with pytest.raises(ValueError, match="radius"):
        band_looseness_pull(V, N, np.zeros(len(V)), np.ones(len(V), bool), SEAM, np.zeros(len(V)), radius=0.0)


def test_smooth_normals_plane_sphere_and_a_thin_flap():
    from facelift.surgery.deform import smooth_normals

    x, y = np.meshgrid(np.linspace(-0.05, 0.05, 21), np.linspace(-0.05, 0.05, 21))
    V = np.stack([x.ravel(), y.ravel(), np.zeros(x.size)], axis=1)
    tri = np.array([[i * 21 + j, i * 21 + j + 1, (i + 1) * 21 + j] for i in range(20) for j in range(20)]
                   + [[i * 21 + j + 1, (i + 1) * 21 + j + 1, (i + 1) * 21 + j] for i in range(20) for j in range(20)])
    N, coh = smooth_normals(V, tri, V[[220]], radius=0.015)
    np.testing.assert_allclose(N, [[0.0, 0.0, 1.0]], atol=1e-12)
    assert coh[0] == pytest.approx(1.0)
    sV, sF = _ellipsoid(np.full(3, 0.08), 4)
    N, coh = smooth_normals(sV, sF, sV[:50], radius=0.015)
    assert np.all(np.einsum("ij,ij->i", N, sV[:50] / 0.08) > 0.999) and np.all(coh > 0.95)  # radial
    # a flap: the plane and its reversed copy 2 mm behind (an ear's two sides): no coherent direction
    V2 = np.vstack([V, V - [0.0, 0.0, 0.002]])
    F2 = np.vstack([tri, tri[:, ::-1] + len(V)])
    _, coh = smooth_normals(V2, F2, V[[220]], radius=0.015)
    assert coh[0] < 0.05


def test_body_band_not_across_a_thin_part():
    V, N = _plane()
    coh = np.where(V[:, 0] > 0, 0.05, 1.0)  # the right half: a thin part (smooth_normals' coherence near 0)
    D = band_looseness_pull(V, N, np.zeros(len(V)), np.ones(len(V), bool), SEAM, np.full(len(V), 0.004), radius=0.05,
                            coherence=coh)
    assert np.all(D[V[:, 0] > 0] == 0.0) and D[V[:, 0] < 0, 2].min() == pytest.approx(-0.004)


def test_local_looseness_sparse_kernel_matches_the_dense_one(monkeypatch):
    from facelift.surgery import deform

    rng = np.random.default_rng(3)
    P = rng.uniform(-0.1, 0.1, (3000, 3))
    A = rng.uniform(-0.1, 0.1, (300, 3))
    d = rng.uniform(0.0, 0.006, 300)
    sparse = deform.local_looseness(P, A, d, width=0.02, prior=0.002)  # 900k pairs: the sparse path
    monkeypatch.setattr(deform, "_DENSE_KERNEL", 10 ** 9)
    dense = deform.local_looseness(P, A, d, width=0.02, prior=0.002)
    np.testing.assert_allclose(sparse, dense, rtol=0, atol=5e-6)  # the kernel cut at e^-9: microns


def test_a_swapped_photograph_is_left_out_of_the_readings(tmp_path):
    """The demo with its two 30-degree photographs swapped: the keyed person lies outside the hull's outline at
    about 40 % of the readings in those two (0-2 % in the right ones); they are left out, named, not read as a looser
    hull (their readings pushed the neck band's p90 from 2.9 to 4.8 mm)."""
    import json
    import shutil
    from pathlib import Path

    from facelift.io.case import load_case
    from facelift.io.textured import read_photo
    from facelift.surgery import pipeline as pl

    demo = Path(__file__).resolve().parents[1] / "examples" / "demo"
    d = tmp_path / "swapped"
    shutil.copytree(demo, d, ignore=shutil.ignore_patterns("ground_truth"))
    doc = json.loads((d / "case.json").read_text())
    cams = doc["cameras"]
    cams["face_left_30"]["image"], cams["face_right_30"]["image"] = (cams["face_right_30"]["image"],
                                                                     cams["face_left_30"]["image"])
    (d / "case.json").write_text(json.dumps(doc))
    for path, bad in ((demo / "case.json", set()), (d / "case.json", {"face_left_30", "face_right_30"})):
        case = load_case(path)
        _, cp = pl._triangulate(case)
        A, L, views = pl._hull_looseness(case, cp, read_photo)
        skipped = {n for n, v in views.items() if "skipped" in v}
        assert skipped == bad, views
        assert all(v["negative"] > pl.LOOSENESS_MAX_NEGATIVE for n, v in views.items() if n in bad)
        assert np.percentile(L, 90) < 0.0035  # the right photographs' readings: about 3 mm


def test_the_body_band_is_held_beside_the_seam_cps():
    """``cp_fade``: at a seam CP the body does not move (the mask is held there), between two CPs it does."""
    x = np.linspace(0.0, 0.2, 201)
    V = np.column_stack([x, np.zeros_like(x), np.zeros_like(x)])  # vertices along the seam itself
    N = np.tile([0.0, 0.0, 1.0], (len(V), 1))
    seam = np.array([[0.0, 0, 0], [0.1, 0, 0], [0.2, 0, 0]])
    depth = np.full(len(V), 0.003)
    kw = dict(radius=0.05)
    plain = band_looseness_pull(V, N, np.zeros(len(V)), np.ones(len(V), bool), seam, depth, **kw)
    faded = band_looseness_pull(V, N, np.zeros(len(V)), np.ones(len(V), bool), seam, depth, cp_fade=0.01, **kw)
    at_cp = np.isin(np.round(x, 6), [0.0, 0.1, 0.2])
    assert np.allclose(plain[:, 2], -0.003)  # on the seam: the full depth everywhere, CPs included
    np.testing.assert_allclose(faded[at_cp], 0.0, atol=1e-15)
    mid = np.isin(np.round(x, 6), [0.05, 0.15])
    np.testing.assert_allclose(faded[mid, 2], -0.003)
    assert np.all(np.abs(faded[:, 2]) <= np.abs(plain[:, 2]) + 1e-15)
