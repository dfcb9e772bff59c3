"""Predicted CPs under a pitched / turned head (benchmarks/results/pitch.md): an honest sd, its warning, the
chin's underside read from the hull's profile, synth's head turn."""

import numpy as np
import pytest

from facelift.geometry.mesh import Mesh
from facelift.surgery.triangulate import (PREDICTED_WARN_SD_MM, chin_under_from_profile, fit_template_predictor,
                                          plane_section_points, predicted_sd, predicted_warnings, prediction_spread)


def _rot(ax, deg):
    a = np.radians(deg)
    c, s = np.cos(a), np.sin(a)
    i, j = [k for k in range(3) if k != ax]
    R = np.eye(3)
    R[i, i], R[i, j], R[j, i], R[j, j] = c, -s, s, c
    return R


def _face_cap(n=30, seed=0):
    """Anchors on the front of a 10 cm head (z > 0), as clicked CPs cluster on a face."""
    rng = np.random.default_rng(seed)
    th = rng.uniform(-0.9, 0.9, n)
    ph = rng.uniform(-0.7, 0.9, n)
    return 0.1 * np.column_stack([np.sin(th) * np.cos(ph), np.sin(ph), np.cos(th) * np.cos(ph)])


def test_sd_is_calibrated_on_a_noisy_similarity():
    """Person = a known similarity of the template plus Gaussian noise of 1.5 mm per axis on the anchors; CPs
    predicted under the chin and behind the jaw (lever arms 6-11 cm from the anchors' centroid).  Over 60
    draws the jackknife spread alone is calibrated (the RMS of 3-D error / (sqrt(3) sd) near 1: it carries the
    fit's rotation noise to the lever arm), and the sd told (the residual terms with it) never claims less.
    Known answer, fails if the spread is dropped or mis-scaled."""
    T = _face_cap()
    Q = np.array([[0.0, -0.09, 0.03], [0.07, -0.06, -0.02], [-0.07, -0.05, -0.03]])
    R = _rot(0, 15) @ _rot(1, 25)
    true = lambda P: 1.05 * P @ R.T + np.array([0.1, 0.2, 1.5])  # noqa: E731
    z_spread, z_told = [], []
    rng = np.random.default_rng(1)
    for _ in range(60):
        X = true(T) + rng.normal(scale=0.0015, size=T.shape)
        pred, loo = fit_template_predictor(T, X, method="similarity")
        e = np.linalg.norm(pred(Q) - true(Q), axis=1)
        spread = prediction_spread(T, X, Q, method="similarity")
        z_spread.append(e / (np.sqrt(3) * spread))
        z_told.append(e / (np.sqrt(3) * predicted_sd(T, loo, Q, local=4, spread=spread)))
    rms = float(np.sqrt(np.mean(np.square(z_spread))))
    assert 0.75 < rms < 1.3, rms
    assert float(np.sqrt(np.mean(np.square(z_told)))) < 1.3


def test_spread_matches_the_predictions_scatter():
    """Jackknife spread at a lever arm vs the empirical per-axis sd of the prediction over noise draws."""
    T = _face_cap(seed=2)
    Q = np.array([[0.0, -0.10, 0.02]])
    rng = np.random.default_rng(3)
    preds, spreads = [], []
    for _ in range(80):
        X = T + rng.normal(scale=0.002, size=T.shape)
        preds.append(fit_template_predictor(T, X, method="similarity", leave_one_out=False)[0](Q)[0])
        spreads.append(prediction_spread(T, X, Q, method="similarity")[0])
    emp = float(np.sqrt(np.mean(np.var(np.asarray(preds), axis=0))))
    ratio = float(np.mean(spreads)) / emp
    assert 0.7 < ratio < 1.4, ratio
    # a query among the anchors moves less than one far below them
    X = T + rng.normal(scale=0.002, size=T.shape)
    near_far = prediction_spread(T, X, np.array([[0.0, 0.0, 0.1], [0.0, -0.2, 0.0]]), method="similarity")
    assert near_far[1] > 1.5 * near_far[0]


def test_fit_without_leave_one_out_is_the_same_predictor():
    T = _face_cap(seed=4)
    X = 1.1 * T + 0.3 + np.random.default_rng(5).normal(scale=0.001, size=T.shape)
    p1, loo1 = fit_template_predictor(T, X)
    p2, loo2 = fit_template_predictor(T, X, leave_one_out=False)
    Q = np.array([[0.0, -0.1, 0.0]])
    assert np.array_equal(p1(Q), p2(Q)) and np.isnan(loo2).all() and np.isfinite(loo1).all()


def test_warning_names_a_large_sd_and_where_to_look():
    lim = PREDICTED_WARN_SD_MM
    w = predicted_warnings(["chin_under", "ear_lobe_l", "jaw_l"], np.array([lim + 2.2, lim - 0.5, np.nan]))
    assert len(w) == 1
    assert "'chin_under'" in w[0] and f"expected error of {lim + 2.2:.1f} mm" in w[0] and "under the chin" in w[0]
    w = predicted_warnings(["ear_lobe_l"], np.array([lim + 1.0]))
    assert len(w) == 1 and "ear_lobe_l" in w[0] and "a photograph that sees it" in w[0]


def _prism(profile_zy, x0=-0.05, x1=0.05):
    """A closed prism: the polygon ``profile_zy`` ((m, 2), z and y, counter-clockwise) extruded along x."""
    P = np.asarray(profile_zy, float)
    m = len(P)
    V = np.vstack([np.column_stack([np.full(m, x), P[:, 1], P[:, 0]]) for x in (x0, x1)])
    F = []
    for i in range(m):
        j = (i + 1) % m
        F += [[i, j, m + j], [i, m + j, m + i]]
    c0, c1 = len(V), len(V) + 1  # caps: fans from the polygons' centroids
    V = np.vstack([V, [x0, *P.mean(0)[::-1]], [x1, *P.mean(0)[::-1]]])
    for i in range(m):
        j = (i + 1) % m
        F += [[c0, j, i], [c1, m + i, m + j]]
    F = np.asarray(F, np.int64)
    vol = np.einsum("ij,ij->i", V[F[:, 0]], np.cross(V[F[:, 1]], V[F[:, 2]])).sum()
    return Mesh(V, F if vol > 0 else F[:, ::-1].copy())  # outward


def _densify(poly, step=0.004):
    out = []
    for a, b in zip(poly, poly[1:] + poly[:1]):
        n = max(int(np.ceil(np.linalg.norm(np.subtract(b, a)) / step)), 1)
        out += [tuple(np.add(a, np.subtract(b, a) * k / n)) for k in range(n)]
    return out


def test_chin_under_is_the_profiles_angle():
    """A head-and-neck profile (z front, y up) with a horizontal under-chin meeting a vertical neck at
    (z, y) = (0.02, 0): the point read is that angle (to the polygon's sampling), moved ``inset`` into the body."""
    poly = _densify([(0.08, 0.0), (0.08, 0.10), (-0.08, 0.10), (-0.08, -0.08), (0.02, -0.08), (0.02, 0.0)][::-1])
    hull = _prism(poly)
    chin, throat = np.array([0.0, 0.005, 0.08]), np.array([0.0, -0.05, 0.02])
    X, sd = chin_under_from_profile(chin, throat, np.array([1.0, 0.0, 0.0]), hull)
    assert np.linalg.norm(X - [0.0, 0.0, 0.02]) < 2e-3, X
    assert sd > 0
    X2, _ = chin_under_from_profile(chin, throat, np.array([1.0, 0.0, 0.0]), hull, inset=0.003)
    chord = (throat - chin) / np.linalg.norm(throat - chin)
    step = X2 - X
    assert abs(np.linalg.norm(step) - 0.003) < 1e-9 and abs(step @ chord) < 1e-9 and abs(step[0]) < 1e-12
    assert step[2] < 0  # into the neck, away from the chord's outside


def test_chin_under_nan_when_the_profile_bulges():
    """A convex profile (a box corner bulging past the chord): no angle under it."""
    hull = _prism(_densify([(0.08, 0.10), (-0.08, 0.10), (-0.08, -0.08), (0.08, -0.08)]))
    X, sd = chin_under_from_profile(np.array([0.0, 0.0, 0.08]), np.array([0.0, -0.06, 0.0]),
                                    np.array([1.0, 0.0, 0.0]), hull)
    assert np.isnan(X).all() and np.isnan(sd)


def test_plane_section_points_lie_on_the_plane_and_the_mesh():
    hull = _prism([(0.0, 0.0), (0.1, 0.0), (0.1, 0.1), (0.0, 0.1)])
    P = plane_section_points(hull.V, hull.F, np.zeros(3), np.array([1.0, 0.0, 0.0]))
    assert len(P) > 0 and np.allclose(P[:, 0], 0.0)
    assert np.all((P[:, 1:] >= -1e-12) & (P[:, 1:] <= 0.1 + 1e-12))


def test_head_turn_keeps_the_body_and_moves_the_head_rigidly():
    from facelift.capture.subjects import head_turn

    rng = np.random.default_rng(0)
    throat = 0
    V = np.vstack([[0.0, 15.0, 0.5],  # the throat's vertex (dm)
                   rng.uniform([-1, 15.3, -1], [1, 17, 1], (40, 3)),  # the head, above the blend
                   rng.uniform([-1, 10, -1], [1, 14.2, 1], (40, 3))])  # the body, below it
    W = head_turn(V, throat, 25.0, 15.0)
    assert np.array_equal(W[41:], V[41:])
    D0 = np.linalg.norm(V[1:41, None] - V[None, 1:41], axis=2)
    D1 = np.linalg.norm(W[1:41, None] - W[None, 1:41], axis=2)
    assert np.allclose(D0, D1, atol=1e-12)
    assert not np.allclose(W[1:41], V[1:41], atol=1e-3)
    # pitch + is chin down: a point in front (z > 0) above the pivot goes down
    front = np.array([[0.0, 16.0, 1.0]])
    Vf = np.vstack([V, front])
    assert head_turn(Vf, throat, 0.0, 15.0)[-1, 1] < 16.0


@pytest.mark.parametrize("turn, says", [("abc", "--turn 'abc'"), ("90,0", "within 60 degrees"), ("10", "--turn '10'")])
def test_synth_refuses_a_bad_turn_before_any_work(capsys, tmp_path, turn, says):
    from facelift.cli import main

    out = tmp_path / "out"
    rc = main(["synth", "--turn", turn, "--no-texture-photos", str(out)])
    err = capsys.readouterr().err
    assert rc == 2 and says in err and len(err.strip().splitlines()) == 1
    assert not out.exists() or not any(out.iterdir())
