"""The stereo refinement's ripples (facelift.surgery.stereo.smooth_displacement, trial 12).

Known answers: a noisy displacement along the normals of a sphere carrying a real bump is
smoothed so that its error to the true bump and its normals' error both fall by half or more,
while the bump keeps most of its height; constants (the thin-plate energy's null space) are
kept exactly; held vertices do not move; a zero length changes nothing; on the textured plane
of tests/test_stereo.py the refinement with the smoothing still finds the 2 mm offset.
"""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from facelift.geometry.mesh import face_normals, vertex_normals
from facelift.surgery import stereo as S

R = 0.05  # a 5 cm sphere: a head's scale
BUMP, WIDTH = 0.0015, 0.008  # a 1.5 mm bump, 8 mm sigma: a real feature (a cheekbone's scale)


@pytest.fixture(scope="module")
def sphere():
    m = trimesh.creation.icosphere(subdivisions=5, radius=R)  # 10242 vertices, ~2.4 mm edges
    V = np.asarray(m.vertices, dtype=np.float64)
    F = np.asarray(m.faces, dtype=np.int64)
    N = vertex_normals(V, F)
    top = np.array([0.0, 0.0, R])
    bump = BUMP * np.exp(-np.sum((V - top) ** 2, axis=1) / (2 * WIDTH ** 2))
    noise = np.random.default_rng(1).normal(0.0, 0.0003, len(V))  # 0.3 mm per vertex: the trial's NCC depths
    return V, F, N, bump, noise


def _normal_error_deg(V, F, D, D_true):
    a = face_normals(V + D, F)
    b = face_normals(V + D_true, F)
    return np.degrees(np.arccos(np.clip(np.einsum("ij,ij->i", a, b), -1, 1)))


def test_noise_is_smoothed_and_the_bump_kept(sphere):
    V, F, N, bump, noise = sphere
    D_true = bump[:, None] * N
    D_noisy = (bump + noise)[:, None] * N
    held = np.zeros(len(V), bool)
    D = S.smooth_displacement(V, F, D_noisy, np.ones(len(V)), held, length=0.003)
    err0 = np.sqrt(np.mean(np.sum((D_noisy - D_true) ** 2, axis=1)))
    err1 = np.sqrt(np.mean(np.sum((D - D_true) ** 2, axis=1)))
    assert err1 < 0.5 * err0, (err0, err1)
    n0 = np.median(_normal_error_deg(V, F, D_noisy, D_true))
    n1 = np.median(_normal_error_deg(V, F, D, D_true))
    assert n1 < 0.5 * n0, (n0, n1)
    peak = int(np.argmax(bump))
    h = float(D[peak] @ N[peak])
    assert 0.85 * BUMP < h < 1.1 * BUMP, h  # the bump keeps its height (it is wider than the length)


def test_finer_than_the_length_is_removed_wider_is_kept(sphere):
    """The filter's scale: a bump of a sigma below the length is flattened more than one above it."""
    V, F, N, _, _ = sphere
    top = np.array([0.0, 0.0, R])
    d2 = np.sum((V - top) ** 2, axis=1)
    kept = []
    for sigma in (0.0015, 0.010):
        b = 0.001 * np.exp(-d2 / (2 * sigma ** 2))
        D = S.smooth_displacement(V, F, b[:, None] * N, np.ones(len(V)), np.zeros(len(V), bool), length=0.003)
        kept.append(float(D[np.argmax(b)] @ N[np.argmax(b)]) / 0.001)
    assert kept[0] < 0.5 < 0.9 < kept[1], kept


def test_constant_is_kept_held_fixed_zero_length_identity(sphere):
    V, F, N, bump, noise = sphere
    const = np.tile([0.001, -0.0005, 0.0002], (len(V), 1))
    out = S.smooth_displacement(V, F, const, np.ones(len(V)), np.zeros(len(V), bool), length=0.004)
    assert np.abs(out - const).max() < 1e-7  # constants cost no thin-plate energy
    D = (bump + noise)[:, None] * N
    held = V[:, 2] < -0.02
    D[held] = 0.0
    out = S.smooth_displacement(V, F, D, np.ones(len(V)), held, length=0.003)
    assert np.array_equal(out[held], D[held])
    assert np.array_equal(S.smooth_displacement(V, F, D, np.ones(len(V)), held, length=0.0), D)


def test_low_confidence_follows_the_neighbours(sphere):
    """A vertex with a wild move and little confidence is pulled to its trusted neighbours' field."""
    V, F, N, bump, _ = sphere
    D = bump[:, None] * N
    wild = int(np.argmax(bump))
    D_bad = D.copy()
    D_bad[wild] += 0.002 * N[wild]
    c = np.ones(len(V))
    c[wild] = 0.01
    out = S.smooth_displacement(V, F, D_bad, c, np.zeros(len(V), bool), length=0.002)
    assert abs(float((out[wild] - D[wild]) @ N[wild])) < 0.0002


def test_refinement_with_the_smoothing_finds_the_plane():
    from test_stereo import PLANE_Z, _grid, _views

    V, F = _grid()
    cp = np.array([np.argmin(np.linalg.norm(V - [0.006, -0.006, 0], axis=1))])
    D, st = S.refine_mask(V, F, cp, _views((-30, 30)), border_margin=0.004, smooth_length=0.003, smooth_noise=None)
    inner = (np.max(np.abs(V[:, :2]), axis=1) <= 0.008) & (np.linalg.norm(V - V[cp], axis=1) > 0.004)
    assert st["smooth_length_mm"] == 3.0
    # within 0.15 mm of the 2 mm offset from 4 mm of the CP on (the CP's fade is not widened by the fit)
    assert np.abs(D[inner, 2] - PLANE_Z).max() < 0.00015
    assert np.all(D[cp] == 0)  # the CP is held
    border = np.max(np.abs(V[:, :2]), axis=1) >= 0.02 - 1e-9
    assert np.all(D[border] == 0)  # the mask's border is held


def test_depth_noise_reads_the_noise_not_the_shape(sphere):
    """iid noise of 0.3 mm on the smooth bump: estimated within 15 %; the bump alone reads far less."""
    V, F, N, bump, noise = sphere
    idx = np.flatnonzero(V[:, 2] > 0)  # the matched half
    est = S.depth_noise(F, len(V), idx, (bump + noise)[idx])
    assert abs(est - 0.0003) < 0.15 * 0.0003, est
    assert S.depth_noise(F, len(V), idx, bump[idx]) < 0.1 * 0.0003
    assert np.isnan(S.depth_noise(F, len(V), idx[:5], bump[idx[:5]]))


def test_the_length_follows_the_noise():
    """The plane's matches are precise (sub-0.05 mm noise), so with a reference of 0.1 mm the length shrinks."""
    from test_stereo import _grid, _views

    V, F = _grid()
    cp = np.array([np.argmin(np.linalg.norm(V - [0.006, -0.006, 0], axis=1))])
    _, st = S.refine_mask(V, F, cp, _views((-30, 30)), border_margin=0.004, smooth_length=0.003, smooth_noise=0.0001)
    noise = st["noise_mm_by_pass"][-1] / 1000
    expect = 0.003 * np.clip(np.sqrt(noise / 0.0001), 0.5, 2.0)
    assert noise < 0.0001
    assert st["smooth_length_mm"] == pytest.approx(1000 * expect, abs=1e-3)
    assert st["smooth_length_mm"] < 3.0
