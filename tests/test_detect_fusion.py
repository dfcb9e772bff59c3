"""The CP shape prior (issue 13; used by benchmarks/bench_detect_oracle.py) and the map file: known answers, no
landmark model needed."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from facelift.detection import shape_prior as sp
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


def test_the_shipped_map_round_trips(tmp_path):
    """The map written and read back (a template folder of its own) is the same map."""
    import dataclasses
    import json
    import shutil

    from facelift.detection import mapping as mp

    T = load_template("makehuman")
    m = mp.load_map(T)
    d = tmp_path / "tpl"
    shutil.copytree(Path(T.path).parent, d)
    T2 = dataclasses.replace(T, path=d / Path(T.path).name)
    mp.write_map(d / mp.MAP_FILE, m)
    m2 = mp.load_map(T2)
    np.testing.assert_array_equal(m2.index, m.index)
    np.testing.assert_allclose(m2.weights, m.weights, atol=1e-5)  # 6 decimals, renormalised
    np.testing.assert_allclose(m2.error, m.error, atol=1e-5, equal_nan=True)
    assert all(set(c) == {"landmarks", "weights", "heldout_median_error", "visible_if_side_yaw_at_least_deg",
                          "detectable"} for c in json.loads((d / mp.MAP_FILE).read_text())["control_points"].values())
