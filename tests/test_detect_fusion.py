"""The CP shape prior and the fusion of one-view proposals (issue 13): known answers, no landmark model needed."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from facelift.detection import shape_prior as sp
from facelift.detection.detect import PhotoDetection, fuse_one_view
from facelift.detection.mapping import LandmarkMap
from facelift.geometry.cameras import look_at
from facelift.surgery.template import load_template


def _rotation(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def _shapes(n: int = 60, c: int = 12, k: int = 3, seed: int = 0):
    """Shapes of a known linear model (k modes), each under a random similarity."""
    rng = np.random.default_rng(seed)
    mean = rng.normal(size=(c, 3)) * 0.05
    modes = rng.normal(size=(k, c, 3)) * 0.01
    b = rng.normal(size=(n, k))
    X = mean + np.einsum("nk,kcd->ncd", b, modes)
    out = np.stack([(0.8 + 0.4 * rng.uniform()) * x @ _rotation(rng.uniform(-1, 1)).T + rng.normal(size=3) for x in X])
    return out


def test_prior_predicts_the_held_out_points_of_a_linear_model():
    X = _shapes()
    held = np.arange(len(X)) % 5 == 0
    given = np.arange(12) < 9
    P = sp.fit_prior(X, [f"p{i}" for i in range(12)], heldout=held, fit_group=given, variance_kept=0.99999)
    for x in X[held]:
        got = sp.predict(P, x[given], given, sigma=1e-6)
        s, R, t = sp._similarity(P.mean[given], x[given])  # the mean shape alone, aligned: the baseline
        base = s * P.mean @ R.T + t
        e, e0 = np.linalg.norm(got - x, axis=1)[~given], np.linalg.norm(base - x, axis=1)[~given]
        assert e.max() < 0.1 * e0.max()
    assert np.all(P.heldout_rms_mm[~given] < 0.1 * 1e3 * 0.03)


def test_prediction_follows_a_similarity_of_the_given_points():
    X = _shapes(seed=1)
    given = np.arange(12) < 8
    P = sp.fit_prior(X[1:], [f"p{i}" for i in range(12)])
    s, R, t = 1.0, _rotation(0.6), np.array([0.3, -2.0, 1.0])  # (the fit's noise sigma is absolute: no scale)
    a = sp.predict(P, X[0][given], given)
    b = sp.predict(P, s * X[0][given] @ R.T + t, given)
    np.testing.assert_allclose(b, s * a @ R.T + t, atol=1e-9)


def test_prediction_needs_four_points():
    P = sp.fit_prior(_shapes(), [f"p{i}" for i in range(12)])
    with pytest.raises(ValueError, match="need the same, >= 4"):
        sp.predict(P, np.zeros((3, 3)), np.arange(12) < 3)


def test_the_shipped_prior_matches_the_template():
    T = load_template("makehuman")
    P = sp.load_prior(T)
    assert P is not None and P.names == tuple(T.cp_names)
    assert np.all(P.variances > 0) and P.modes.shape[1:] == (len(T.cp_names), 3)
    i = {n: k for k, n in enumerate(T.cp_names)}
    # the eyes follow from the rest far better than the neck does
    assert P.heldout_rms_mm[i["neck_l"]] > 2 * P.heldout_rms_mm[i["eye_outer_l"]]


def _rig():
    """Three cameras around a 12-CP cloud; every CP seen in every view."""
    rng = np.random.default_rng(3)
    X = rng.normal(size=(12, 3)) * 0.05
    cams = {f"c{k}": look_at(f"c{k}", [np.sin(a), -np.cos(a), 0.0], [0, 0, 0], [0, 0, 1], f=1500, width=1024,
                             height=1024) for k, a in enumerate(np.radians([-30, 0, 30]))}
    names = tuple(f"p{i}" for i in range(12))
    lmap = LandmarkMap(names, np.zeros((12, 1), int), np.ones((12, 1, 1)), np.zeros(1), np.zeros((12, 1)),
                       np.full(12, -np.inf), np.ones(12, bool), {})
    return X, cams, names, lmap


def test_fusion_moves_a_one_view_proposal_onto_the_other_views_estimate():
    X, cams, names, lmap = _rig()
    proj = {v: c.project(X) for v, c in cams.items()}
    pts = {v: {n: proj[v][i].tolist() for i, n in enumerate(names)} for v in cams}
    conf = {v: {n: 0.9 for n in names} for v in cams}
    # p11 is kept in c1 only, 20 px off; the model's proposals of it in c0 and c2 are exact
    for v in ("c0", "c2"):
        del pts[v]["p11"], conf[v]["p11"]
    pts["c1"]["p11"] = (proj["c1"][11] + [20.0, 0.0]).tolist()
    conf["c1"]["p11"] = 0.5
    photos = {v: PhotoDetection(v, True, 0.0, 400.0, proj[v], np.full(12, 0.5), np.ones(12, bool), np.zeros(12), 2)
              for v in cams}
    out, fused = fuse_one_view(cams, pts, conf, photos, lmap, X, prior_scale=np.inf)
    assert [f["cp"] for f in fused] == ["p11"] and fused[0]["camera"] == "c1" and fused[0]["views"] == 3
    # three views of equal confidence, one 20 px off: the estimate lands about a third of the way
    err = np.linalg.norm(np.subtract(out["c1"]["p11"], proj["c1"][11]))
    assert 2.0 < err < 12.0
    assert out["c0"] == pts["c0"] and pts["c1"]["p11"] != out["c1"]["p11"]  # inputs unchanged, others kept
    # the views agreeing (the kept one exact too): nothing moves
    pts["c1"]["p11"] = proj["c1"][11].tolist()
    out, fused = fuse_one_view(cams, pts, conf, photos, lmap, X, prior_scale=np.inf)
    assert fused[0]["moved_px"] < 1e-3


def test_fusion_without_other_views_follows_the_prior_weight():
    X, cams, names, lmap = _rig()
    template = X + np.random.default_rng(4).normal(size=X.shape) * 0.003  # a prior a few mm off
    proj = {v: c.project(X) for v, c in cams.items()}
    pts = {v: {n: proj[v][i].tolist() for i, n in enumerate(names) if n != "p11" or v == "c1"} for v in cams}
    conf = {v: {n: 0.9 for n in p} for v, p in pts.items()}
    pts["c1"]["p11"] = (proj["c1"][11] + [0.0, 30.0]).tolist()
    photos = {v: PhotoDetection(v, True, 0.0, 400.0, proj[v], np.full(12, 0.5), np.zeros(12, bool), np.zeros(12), 2)
              for v in cams}  # the model proposed nothing else
    moved = []
    for scale in (np.inf, 10.0, 0.01):  # no prior, a weak one, a strong one
        _, fused = fuse_one_view(cams, pts, conf, photos, lmap, template, prior_scale=scale)
        moved.append(fused[0]["moved_px"])
    assert moved[0] < 1e-6 and 0 < moved[1] < moved[2] and 15.0 < moved[2] < 45.0


def test_bias_fit_recovers_a_shared_offset_and_keeps_the_map_symmetric():
    from facelift.detection import mapping as mp

    rng = np.random.default_rng(5)
    n, names = 30, ("a", "b")
    L = rng.normal(size=(n, 478, 3)) * 50 + [500, 500, 0]
    L[:, mp.RIGHT_CONTOUR] = [400, 500, 0]
    L[:, mp.LEFT_CONTOUR] = [600, 500, 0]  # face width 200 px, yaw 0
    M = L.copy()
    M[:, [mp.RIGHT_CONTOUR, mp.LEFT_CONTOUR]] = L[:, [mp.LEFT_CONTOUR, mp.RIGHT_CONTOUR]]  # its mirror, flipped back
    idx = np.array([[10], [20]])
    bins = np.array([-30.0, 0.0, 30.0])
    m = mp.LandmarkMap(names, idx, np.ones((2, 3, 1)), bins, np.zeros((2, 3)), np.full(2, -np.inf), np.ones(2, bool),
                       {})
    offset = np.array([[0.03, -0.02], [-0.01, 0.05]])  # face widths
    P = L[:, idx[:, 0], :2] + 200 * offset + rng.normal(size=(n, 2, 2)) * 0.5
    bias = mp.fit_bias(m, L, M, P, np.zeros((n, 2), bool), shrink=0.0)
    # midline CPs: the u part cancels with the mirrors (a symmetric map), the v part is the offset
    np.testing.assert_allclose(bias[:, 1, 1], offset[:, 1], atol=2e-3)
    np.testing.assert_allclose(bias[:, 1, 0], 0.0, atol=1e-9)
    shrunk = mp.fit_bias(m, L, M, P, np.zeros((n, 2), bool), shrink=3 * n)  # 2n samples (the mirrors too): 0.4
    assert np.all(np.abs(shrunk[:, 1, 1]) < 0.5 * np.abs(bias[:, 1, 1]))
    # the corrected map moves its estimate by the bias times the face width
    got, _ = mp.map_points(L[0], mp.with_bias(m, bias))
    base, _ = mp.map_points(L[0], m)
    np.testing.assert_allclose(got - base, 200 * bias[:, 1], atol=1e-9)


def test_the_shipped_map_carries_its_bias_and_round_trips(tmp_path):
    import dataclasses
    import shutil

    from facelift.detection import mapping as mp

    T = load_template("makehuman")
    m = mp.load_map(T)
    assert m.bias is not None and m.bias.shape == (len(T.cp_names), len(m.bins), 2)
    assert np.abs(m.bias).max() < 0.05  # a correction of a few per cent of the face width, not a new map
    assert set(m.meta["bias_subjects"]).isdisjoint(range(m.meta["subjects"][0], m.meta["subjects"][-1] + 1))
    # written and read back (a template folder of its own), and a map file without it still loads
    d = tmp_path / "tpl"
    shutil.copytree(Path(T.path).parent, d)
    T2 = dataclasses.replace(T, path=d / Path(T.path).name)
    mp.write_map(d / mp.MAP_FILE, m)
    np.testing.assert_allclose(mp.load_map(T2).bias, m.bias, atol=1e-6)
    mp.write_map(d / mp.MAP_FILE, mp.with_bias(m, None))
    assert mp.load_map(T2).bias is None
