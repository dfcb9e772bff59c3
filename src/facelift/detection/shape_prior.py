"""A statistical shape prior of a template's CPs: where the external loop lies, given the inner CPs (issue 13).

The landmark model places the CPs of the external loop (temples, tragi, ear
lobes, jaw, neck) with a bias that its views share (benchmarks/results/
detect_groups.md), so a triangulation from several views does not remove it.
This module adds what the photographs do not: how those CPs sit relative to
the well-detected inner ones on people.  It is a point distribution model
(Cootes, Taylor, Cooper & Graham, "Active shape models: their training and
application", CVIU 61(1), 1995): the CP sets of training subjects, aligned by
generalised Procrustes analysis, give a mean shape ``m`` and modes ``P``
(principal components, variances ``lam``); a person's shape is
``x = m + P b``.  Given some CPs (the inner ones, triangulated), the modes
are fitted to them in the least-squares sense with a Gaussian prior on ``b``
(the conditional mean of a Gaussian shape model, Bishop, *PRML*, 2.3.1)::

    b* = argmin_b |s R (m_A + P_A b) + t - X_A|^2 / sigma^2 + sum_k b_k^2 / lam_k

alternating with the similarity ``(s, R, t)`` (Umeyama), and the others are
predicted as ``s R (m_B + P_B b*) + t``.  Each CP's prediction error (mm,
RMS over held-out training subjects) is stored with the model.  Used to
measure how near such a prediction puts the CPs that ``run --auto`` leaves
to one photograph (``benchmarks/bench_detect_oracle.py``: nearer in 3D for
the forehead, jaw and neck, but off the skin, and the face error worse); a
fusion of it with the one-view proposals was measured and removed (git
history, ``benchmarks/results/detect_fixes_tuning.md``).

The model is data next to the template (``cp_shape_prior.json``, fitted by
``scripts/fit_cp_prior.py`` on synthetic MakeHuman subjects disjoint from the
benchmarks' seeds); it is read at run time, never the ground truth.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from facelift.errors import TemplateError

__all__ = ["ShapePrior", "PRIOR_FILE", "fit_prior", "predict", "load_prior", "write_prior", "procrustes_mean"]

PRIOR_FILE = "cp_shape_prior.json"
#: share of the shape variance the kept modes explain
VARIANCE_KEPT = 0.995
#: the fitted CPs' own noise (metres) in the mode fit: triangulated detections, about 2 mm
FIT_SIGMA = 0.002


@dataclass(frozen=True)
class ShapePrior:
    """A point distribution model of a template's CPs.

    Attributes
    ----------
    names : (c,) CP names, template order
    mean : (c, 3) float, the mean shape (metres, Procrustes frame)
    modes : (k, c, 3) float, orthonormal modes (as flat vectors)
    variances : (k,) float, their variances (m^2)
    heldout_rms_mm : (c,) float, each CP's RMS prediction error on held-out subjects when the others of its
        ``fit_group`` are given (nan: not measured)
    meta : dict
    """

    names: tuple
    mean: np.ndarray
    modes: np.ndarray
    variances: np.ndarray
    heldout_rms_mm: np.ndarray
    meta: dict


def _similarity(A: np.ndarray, B: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """Umeyama's least-squares similarity ``B ~ s R A + t`` of ``(n, 3)`` point sets."""
    ma, mb = A.mean(0), B.mean(0)
    A0, B0 = A - ma, B - mb
    U, S, Vt = np.linalg.svd(B0.T @ A0)
    d = np.sign(np.linalg.det(U @ Vt))
    D = np.diag([1.0, 1.0, d])
    R = U @ D @ Vt
    s = float(np.trace(np.diag(S) @ D) / np.sum(A0 ** 2))
    return s, R, mb - s * R @ ma


def procrustes_mean(X: np.ndarray, iterations: int = 10) -> tuple[np.ndarray, np.ndarray]:
    """Generalised Procrustes analysis of shapes ``X (n, c, 3)``: the mean ``(c, 3)`` and the aligned shapes."""
    Y = X - X.mean(1, keepdims=True)
    m = Y[0] / np.linalg.norm(Y[0])
    for _ in range(iterations):
        Y = np.stack([s * x @ R.T + t for x in X for s, R, t in [_similarity(x, m)]])
        m_new = Y.mean(0)
        m_new = m_new - m_new.mean(0)
        m_new *= np.sqrt(np.mean(np.sum(Y[0] ** 2, axis=1))) / np.sqrt(np.mean(np.sum(m_new ** 2, axis=1)))
        if np.allclose(m_new, m, atol=1e-10):
            break
        m = m_new
    return m, Y


def fit_prior(X: np.ndarray, names, *, heldout: np.ndarray | None = None, fit_group: np.ndarray | None = None,
              variance_kept: float = VARIANCE_KEPT, meta: dict | None = None) -> ShapePrior:
    """The model of training shapes ``X (n, c, 3)`` (metres); ``heldout (n,)`` bool rows measure the errors.

    ``fit_group (c,)`` bool: the CPs given at run time (the inner ones); each
    other CP's held-out error is that of its prediction from them, each given
    CP's that of leaving it out of the group.
    """
    X = np.asarray(X, float)
    held = np.zeros(len(X), bool) if heldout is None else np.asarray(heldout, bool)
    m, Y = procrustes_mean(X[~held])
    D = (Y - m).reshape(len(Y), -1)
    U, S, Vt = np.linalg.svd(D, full_matrices=False)
    var = S ** 2 / max(len(Y) - 1, 1)
    k = int(np.searchsorted(np.cumsum(var) / var.sum(), variance_kept) + 1)
    prior = ShapePrior(tuple(names), m, Vt[:k].reshape(k, -1, 3), var[:k], np.full(len(names), np.nan),
                       dict(meta or {}, modes=k, variance_kept=variance_kept, training_shapes=int((~held).sum())))
    if held.any() and fit_group is not None:
        g = np.asarray(fit_group, bool)
        err = np.zeros((int(held.sum()), len(names)))
        for r, x in enumerate(X[held]):
            err[r, ~g] = np.linalg.norm(predict(prior, x[g], g)[~g] - x[~g], axis=1)
            for i in np.flatnonzero(g):  # a given CP, predicted from the rest of the group
                gi = g.copy()
                gi[i] = False
                err[r, i] = np.linalg.norm(predict(prior, x[gi], gi)[i] - x[i])
        prior = ShapePrior(prior.names, m, prior.modes, prior.variances, 1e3 * np.sqrt(np.mean(err ** 2, axis=0)),
                           dict(prior.meta, heldout_shapes=int(held.sum())))
    return prior


def predict(prior: ShapePrior, X_given: np.ndarray, given: np.ndarray, *, sigma: float = FIT_SIGMA,
            iterations: int = 5) -> np.ndarray:
    """All CPs ``(c, 3)`` in the frame of ``X_given (g, 3)``, the CPs where ``given (c,)`` is True (module docstring).

    Raises
    ------
    ValueError
        Fewer than 4 given CPs (no similarity to the person).
    """
    given = np.asarray(given, bool)
    XA = np.asarray(X_given, float)
    if given.sum() < 4 or len(XA) != given.sum():
        raise ValueError(f"shape prior: {int(given.sum())} given CPs for {len(XA)} points; need the same, >= 4")
    PA = prior.modes[:, given].reshape(len(prior.variances), -1).T  # (3g, k)
    b = np.zeros(len(prior.variances))
    for _ in range(iterations):
        shape = prior.mean + np.einsum("k,kcd->cd", b, prior.modes)
        s, R, t = _similarity(shape[given], XA)
        # in the model's frame: the given points carried back, their noise scaled by 1/s
        Z = ((XA - t) @ R) / s
        lam_reg = (sigma / s) ** 2 / prior.variances
        A = PA.T @ PA + np.diag(lam_reg)
        b = np.linalg.solve(A, PA.T @ (Z - prior.mean[given]).ravel())
    shape = prior.mean + np.einsum("k,kcd->cd", b, prior.modes)
    s, R, t = _similarity(shape[given], XA)
    return s * shape @ R.T + t


def write_prior(path, prior: ShapePrior) -> Path:
    """Write ``prior`` as ``cp_shape_prior.json`` (atomic)."""
    from facelift.io.atomic import atomic_write_json

    r = lambda a: np.round(np.asarray(a, float), 7).tolist()  # noqa: E731
    doc = {"facelift_cp_shape_prior": 1,
           "description": ("Point distribution model of the template's CPs (Cootes et al. 1995): mean shape and "
                           "orthonormal modes (metres, Procrustes frame), mode variances (m^2), each CP's held-out "
                           "prediction RMS (mm). Fitted by scripts/fit_cp_prior.py; method in "
                           "facelift.detection.shape_prior."),
           **prior.meta, "names": list(prior.names), "mean": r(prior.mean), "modes": r(prior.modes),
           "variances": [float(v) for v in prior.variances],
           "heldout_rms_mm": [None if not np.isfinite(e) else round(float(e), 3) for e in prior.heldout_rms_mm]}
    return atomic_write_json(path, doc)


def load_prior(template) -> ShapePrior | None:
    """The shape prior of ``template`` (``cp_shape_prior.json`` in its folder), or None when it has none.

    Raises
    ------
    TemplateError
        The file is malformed or names other CPs than the template.
    """
    tpath = getattr(template, "path", None)
    path = None if tpath is None else Path(tpath).parent / PRIOR_FILE
    if path is None or not path.is_file():
        return None
    try:
        doc = json.loads(path.read_text())
        names = tuple(doc["names"])
        mean = np.asarray(doc["mean"], float)
        modes = np.asarray(doc["modes"], float)
        var = np.asarray(doc["variances"], float)
        rms = np.array([np.nan if e is None else e for e in doc["heldout_rms_mm"]], float)
    except (KeyError, TypeError, ValueError) as e:
        raise TemplateError(f"{path}: malformed CP shape prior ({type(e).__name__}: {e})") from None
    if names != tuple(template.cp_names):
        raise TemplateError(f"{path}: names: not the template's CPs in its order")
    c = len(names)
    if mean.shape != (c, 3) or modes.shape != (len(var), c, 3) or rms.shape != (c,) or np.any(var <= 0):
        raise TemplateError(f"{path}: mean must be (CPs, 3), modes (k, CPs, 3), variances (k,) > 0")
    meta = {k: v for k, v in doc.items() if k not in ("names", "mean", "modes", "variances", "heldout_rms_mm")}
    return ShapePrior(names, mean, modes, var, rms, meta)
