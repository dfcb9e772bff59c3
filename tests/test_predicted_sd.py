"""triangulate.predicted_sd: a CP predicted far from every anchor is told as less sure than one among them."""

import numpy as np

from facelift.surgery.triangulate import fit_template_predictor, predicted_sd


def test_sd_grows_with_the_distance_to_the_anchors():
    rng = np.random.default_rng(0)
    g = np.linspace(-1.0, 1.0, 5)
    T = np.array([[x, y, 0.0] for x in g for y in g])  # 25 anchors, 0.5 apart
    loo = rng.normal(scale=0.002, size=T.shape)
    near, far = np.array([[0.1, 0.1, 0.0]]), np.array([[0.0, 4.0, 0.0]])
    sd_near, sd_far = predicted_sd(T, loo, near)[0], predicted_sd(T, loo, far)[0]
    rms = np.sqrt(np.mean(np.sum(loo ** 2, axis=1)))
    assert sd_near == np.sqrt(rms ** 2) / np.sqrt(3)  # among the anchors: the residuals' RMS per axis
    rate = np.median(np.linalg.norm(loo, axis=1) / 0.5)
    assert abs(sd_far - rate * 3.0 / np.sqrt(3)) < 1e-12  # 3 from the nearest anchor
    assert sd_far > 2 * sd_near


def test_the_sd_covers_an_extrapolated_bend():
    """Anchors on a bent sheet, the predictor a similarity: CPs beyond the anchors are off by much more than the
    residuals' RMS; the distance-scaled sd is nearer to them than that RMS (a bend grows quadratically: still short)."""
    x = np.linspace(-1.0, 1.0, 7)
    T = np.array([[a, b, 0.0] for a in x for b in x])
    bend = lambda P: np.column_stack([P[:, 0], P[:, 1], 0.05 * P[:, 0] ** 2])  # noqa: E731
    predict, loo = fit_template_predictor(T, bend(T), method="similarity")
    Q = np.array([[2.5, 0.0, 0.0], [-2.5, 0.5, 0.0]])
    err = np.linalg.norm(predict(Q) - bend(Q), axis=1)
    rms = np.sqrt(np.mean(np.sum(loo ** 2, axis=1)))
    sd3 = predicted_sd(T, loo, Q) * np.sqrt(3)  # as a 3-D length
    assert np.all(err > 3 * rms)
    assert np.all(np.abs(np.log(sd3 / err)) < 0.6 * np.abs(np.log(rms / err)))


def test_nan_without_residuals():
    T = np.zeros((1, 3))
    assert np.isnan(predicted_sd(T, np.zeros((1, 3)), np.ones((2, 3)))).all()
