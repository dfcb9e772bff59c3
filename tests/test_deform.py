"""The alternative deformers (facelift.surgery.deform: tps, nricp) with known answers, and
``deform_options`` reaching the deformer through ``pipeline.run``."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from facelift.errors import SurgeryError
from facelift.surgery import deform
from facelift.surgery.deform import DEFORMERS, nricp_warp, tps_warp


def _cps(n=12, seed=0):
    """``n`` control points in general position and 500 points to move, in a face-sized box (metres)."""
    rng = np.random.default_rng(seed)
    return rng.uniform(-0.1, 0.1, size=(n, 3)), rng.uniform(-0.12, 0.12, size=(500, 3))


def _affine(seed=1):
    rng = np.random.default_rng(seed)
    A = np.eye(3) + 0.3 * rng.normal(size=(3, 3))
    return A, rng.normal(scale=0.05, size=3)


# ---------------------------------------------------------------- thin-plate spline


def test_tps_identity_cps_give_the_identity():
    src, P = _cps()
    np.testing.assert_array_equal(tps_warp(P, src, src), P)  # zero displacements: zero weights, exactly


def test_tps_reproduces_an_affine_map_exactly():
    """The affine part of the spline absorbs an affine CP map: no bending, everywhere (not only at the CPs)."""
    src, P = _cps()
    A, b = _affine()
    got = tps_warp(P, src, src @ A.T + b)
    np.testing.assert_allclose(got, P @ A.T + b, rtol=0, atol=1e-12)


def test_tps_interpolates_any_cp_map():
    src, P = _cps()
    dst = src + np.random.default_rng(2).normal(scale=0.01, size=src.shape)
    np.testing.assert_allclose(tps_warp(src, src, dst), dst, rtol=0, atol=1e-12)
    out = tps_warp(P, src, dst)
    assert np.abs(out - P).max() > 1e-3  # it moved the other points too


def test_tps_smoothing_tends_to_the_least_squares_affine_fit():
    """With a huge smoothing the bending weights vanish: what is left is the affine least-squares fit."""
    src, P = _cps()
    dst = src + np.random.default_rng(3).normal(scale=0.01, size=src.shape)
    X = np.hstack([src, np.ones((len(src), 1))])
    coef, *_ = np.linalg.lstsq(X, dst, rcond=None)
    affine = np.hstack([P, np.ones((len(P), 1))]) @ coef
    np.testing.assert_allclose(tps_warp(P, src, dst, smoothing=1e9), affine, rtol=0, atol=1e-7)
    assert np.abs(tps_warp(src, src, dst, smoothing=1e9) - dst).max() > 1e-3  # no longer interpolating


def test_tps_needs_four_cps():
    src, P = _cps(3)
    with pytest.raises(SurgeryError, match="at least 4 control points"):
        tps_warp(P, src, src)


# ---------------------------------------------------------------- non-rigid ICP


def _cap(level=3, polar_deg=50.0):
    """The cap of the unit icosphere around +z: (V, F) with F indexing V, and 7 CPs (pole and a ring)."""
    s = trimesh.creation.icosphere(level)
    V, F = np.asarray(s.vertices), np.asarray(s.faces)
    keep = (V[F][:, :, 2] > np.cos(np.radians(polar_deg))).all(axis=1)
    used = np.unique(F[keep])
    remap = np.full(len(V), -1)
    remap[used] = np.arange(len(used))
    Vc = V[used]
    th = np.radians(polar_deg - 15)
    phi = np.radians(np.arange(0, 360, 60))
    want = np.vstack([[0, 0, 1], np.stack([np.sin(th) * np.cos(phi), np.sin(th) * np.sin(phi),
                                           np.full(6, np.cos(th))], 1)])
    cp = np.array([np.argmin(np.linalg.norm(Vc - w, axis=1)) for w in want])
    return Vc, remap[F[keep]], cp, (V, F)


def test_nricp_leaves_a_surface_already_on_its_target():
    """The mask lies on the target and the CPs map to themselves: nothing to do."""
    V, F, cp, (tV, tF) = _cap()
    out = nricp_warp(V, F, V[cp], V[cp], cp, tV, tF)
    assert out.shape == V.shape
    assert np.abs(out - V).max() < 1e-6  # on a unit sphere



def test_nricp_follows_the_target_where_the_cps_say_nothing():
    """Target: the unit sphere with a ridge 8 % high at 20 degrees from the pole, between the CPs (at 0 and
    35 degrees, where it is flat).  The TPS stage leaves the mask on the unit sphere; the registration
    brings it onto the ridge and keeps the landmarks."""
    V, F, cp, (tV, tF) = _cap(level=4)

    def ridge(X):
        polar = np.degrees(np.arccos(np.clip(X[:, 2] / np.linalg.norm(X, axis=1), -1, 1)))
        return X * (1.0 + 0.08 * np.exp(-((polar - 20.0) / 7.0) ** 2))[:, None]

    target = trimesh.Trimesh(ridge(tV), tF, process=False)
    out = nricp_warp(V, F, V[cp], ridge(V[cp]), cp, target.vertices, tF)
    on_ridge = np.abs(np.degrees(np.arccos(np.clip(V[:, 2], -1, 1))) - 20.0) < 5
    before = np.abs(trimesh.proximity.signed_distance(target, V[on_ridge]))
    after = np.abs(trimesh.proximity.signed_distance(target, out[on_ridge]))
    assert before.mean() > 0.05
    assert after.mean() < 0.05 * before.mean(), (before.mean(), after.mean())  # TPS alone: 0.99
    assert np.linalg.norm(out[cp] - ridge(V[cp]), axis=1).max() < 1e-3  # the landmarks hold


# ---------------------------------------------------------------- deform_options through run()


class _Reached(Exception):
    pass


@pytest.mark.parametrize("name, func, options", [
    ("pyramids_hull", "pyramids_hull_warp", {"offset": 0.001, "cp_falloff": 0.0}),
    ("pyramids", "pyramid_warp", {}),
    ("tps", "tps_warp", {"smoothing": 0.5}),
    ("nricp", "nricp_warp", {"steps": [[0.02, 10, 0.5, 2]]}),
])
def test_deform_options_reach_the_deformer(name, func, options, demo_result, monkeypatch):
    """``run(case, deform=name, deform_options=...)`` calls that deformer with exactly those keywords."""
    from facelift.surgery.pipeline import run

    assert set(DEFORMERS) == {"pyramids_hull", "pyramids", "tps", "nricp"}
    seen = []

    def spy(*args, **kwargs):
        seen.append(kwargs)
        raise _Reached  # the rest of the surgery is not what is tested

    monkeypatch.setattr(deform, func, spy)
    with pytest.raises(_Reached):
        run(demo_result.case, deform=name, deform_options=options)
    assert len(seen) == 1
    assert {k: seen[0][k] for k in options} == options
    own = {"body_faces", "outward", "tightness", "section_radius", "outward_ties", "return_outward",
           "looseness", "looseness_band", "looseness_below", "looseness_fuse", "looseness_concave",
           "looseness_two_sided_max", "looseness_two_sided_drop",
           "hull_smooth", "chin_fuse", "chin_normal", "chin_max_excess", "chin_below",
           "chin_lateral"}  # the pipeline's (the looseness: pipeline.LOOSENESS_OPTIONS; the chin: CHIN_OPTIONS)
    assert set(seen[0]) - set(options) <= own
    with pytest.raises(_Reached):
        run(demo_result.case, deform=name)
    assert set(seen[1]) <= own


def test_unknown_deform_option_is_refused(demo_result):
    from facelift.surgery.pipeline import run

    with pytest.raises(TypeError, match="no_such_option"):
        run(demo_result.case, deform="pyramids_hull", deform_options={"no_such_option": 1})
