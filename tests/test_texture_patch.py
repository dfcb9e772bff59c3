"""The light patch of a feathered one-seam island (benchmarks/results/texture_patch.md): known answers.

A flat grid photographed by two views of constant colour 0.3 (view 0) and
0.6 (view 1); every face takes view 1 but a two-face island that takes view
0, and the seams are feathered (:func:`facelift.texture.bake.seam_feather_weights`).
Levelled (:func:`facelift.texture.colour.blend_levelling`), the texture is
one colour; adding the island's own correction to a blend of the raw views
(the earlier bake) gives it about ``0.6 + (0.6 - 0.3) / 2``.
"""

from __future__ import annotations

import numpy as np
import pytest

from facelift.geometry.cameras import look_at
from facelift.texture import atlas as atlas_mod
from facelift.texture import bake, colour
from facelift.texture.labels import face_adjacency


def _grid(n=8):
    V = np.array([[x, y, 0.0] for y in range(n + 1) for x in range(n + 1)], float)
    F = []
    for y in range(n):
        for x in range(n):
            a = y * (n + 1) + x
            F += [[a, a + 1, a + n + 2], [a, a + n + 2, a + n + 1]]
    return V, np.array(F, np.int64)


@pytest.fixture(scope="module")
def island():
    V, F = _grid()
    C = V[F].mean(axis=1)
    lab = np.ones(len(F), np.int64)
    isl = np.flatnonzero((np.floor(C[:, 0]) == 4) & (np.floor(C[:, 1]) == 4))  # the two faces of one quad
    lab[isl] = 0
    cams = [look_at(f"c{i}", np.array([4.0, 4.0, 20.0]), np.array([4.0, 4.0, 0.0]), np.array([0, 1.0, 0]),
                    f=250, width=128, height=128) for i in range(2)]
    imgs = [np.full((128, 128, 3), 0.3, np.float32), np.full((128, 128, 3), 0.6, np.float32)]
    pairs = face_adjacency(F)
    q = np.ones((len(F), 2))
    w = bake.seam_feather_weights(lab, pairs, q, 2)
    at = atlas_mod.build_atlas(V, F, lab, cams, pairs, size=512)
    return dict(V=V, F=F, lab=lab, isl=isl, cams=cams, imgs=imgs, w=w, at=at)


def _face_colours(img, uv):
    """Atlas colour at each face's centroid."""
    S = img.shape[0]
    c = uv.mean(axis=1)
    return colour.sample_image(img.astype(np.float32) / 255, np.stack([c[:, 0] * S - 0.5, (1 - c[:, 1]) * S - 0.5], 1))


def test_levelled_blend_keeps_the_island_the_colour_of_its_surroundings(island):
    d = island
    g = np.ones((2, 3))
    corr, vcorr, info = colour.blend_levelling(d["V"], d["F"], d["lab"], d["cams"], d["imgs"], g, d["w"])
    assert info["blended_pairs"] > len(d["isl"]) and info["seam_vertices"] == 4
    img, _ = bake.bake(d["V"], d["F"], d["at"], d["lab"], d["cams"], d["imgs"], g, corr, weights=d["w"],
                       view_corr=vcorr)
    col = _face_colours(img, d["at"].uv)
    rest = np.setdiff1d(np.arange(len(d["F"])), d["isl"])
    assert np.abs(col[d["isl"]] - np.median(col[rest], axis=0)).max() < 0.01
    assert np.ptp(col, axis=0).max() < 0.02  # one colour over the whole grid, the band included
    # the earlier bake (the blend plus the face's own correction) overshoots on the island by about 0.15
    old, _ = bake.bake(d["V"], d["F"], d["at"], d["lab"], d["cams"], d["imgs"], g, corr, weights=d["w"])
    oc = _face_colours(old, d["at"].uv)
    assert (oc[d["isl"]] - np.median(col[rest], axis=0)).min() > 0.1


def test_blend_levelling_without_weights_is_seam_levelling(island):
    d = island
    g = np.ones((2, 3))
    a, ia = colour.seam_levelling(d["V"], d["F"], d["lab"], d["cams"], d["imgs"], g)
    b, vb, ib = colour.blend_levelling(d["V"], d["F"], d["lab"], d["cams"], d["imgs"], g, None)
    assert vb is None and np.array_equal(a, b) and ia["seam_vertices"] == ib["seam_vertices"] == 4
    # levelled at the island's four seam vertices: view 0 corrected meets view 1 corrected
    node, nv, nl = colour.corner_nodes(d["F"], d["lab"])
    isl_v = np.unique(d["F"][d["isl"]])
    own = 0.3 + a[d["isl"]].mean(axis=(0, 1))
    assert np.abs(own - 0.6 - a[d["lab"] == 1][np.isin(d["F"][d["lab"] == 1], isl_v)].mean(0)).max() < 0.02
    assert len(isl_v) == 4 and set(nl[np.isin(nv, isl_v)]) == {0, 1}


def test_planar_chart_of_a_closed_piece_is_finite():
    # a closed tetrahedron nobody sees: its faces' area vectors sum to zero (the earlier chart projected along
    # that zero vector: NaN UVs, an IndexError in the bake on trial captures c31 and c43)
    V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], float) * 0.01
    F = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]], np.int64)
    xy = atlas_mod._planar_coords(V, F, np.arange(4), np.zeros(4, np.int64), 1000.0)
    assert np.isfinite(xy).all()
    # along the largest face's normal (1, 1, 1) / sqrt(3): that face keeps its shape (an equilateral triangle)
    e = xy[3] - np.roll(xy[3], 1, axis=0)
    assert np.allclose(np.linalg.norm(e, axis=1), 10 * np.sqrt(2))
    at = atlas_mod.build_atlas(V, F, np.full(4, -1), [], face_adjacency(F), size=256)
    assert np.isfinite(at.uv).all()
