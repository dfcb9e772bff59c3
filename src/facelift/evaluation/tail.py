"""Where the worst samples of the face error are (issue 11's p95): the tail's breakdown.

The face error (:func:`facelift.evaluation.evaluate.face_errors`) is a set of true-face
samples each with its distance to the result.  Its p95 is set by the samples above it;
these functions say what those samples have in common: the label each sample carries
(nearest template CP, kind of the nearest result face, side of the truth, the photographs
that see it and how obliquely, the source of its nearest CP) against the whole face.

All pure numpy on arrays; the caller samples the truth and runs the pipeline
(``benchmarks/bench_accuracy_raw.py``).
"""

from __future__ import annotations

import igl
import numpy as np

__all__ = ["above_quantile", "signed_errors", "visible_per_camera", "view_cosines", "incidence_bins", "share_by_label"]

#: the cosine bins of :func:`incidence_bins` (the best photograph's cosine between the true normal and the
#: direction to its centre): grazing (< 0.5: beyond 60 deg), oblique (0.5-0.8: 37-60 deg), frontal (>= 0.8)
COS_BINS = (0.5, 0.8)


def above_quantile(e: np.ndarray, q: float = 95.0) -> np.ndarray:
    """(n,) bool: the samples whose error is strictly above the ``q``-th percentile of ``e`` (numpy's linear rule)."""
    e = np.asarray(e, dtype=np.float64)
    return e > np.percentile(e, q)


def signed_errors(P: np.ndarray, N: np.ndarray, V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """(n,) distance from each true sample ``P`` to the mesh (V, F), signed by the true unit normal ``N``.

    Positive: the result's nearest point lies outside the true surface (in front of it,
    along ``N``: too fat); negative: inside (too thin).  ``|signed| == surface_distance``.
    """
    P = np.ascontiguousarray(P, dtype=np.float64)
    d2, _, C = igl.point_mesh_squared_distance(P, np.ascontiguousarray(V, dtype=np.float64),
                                               np.ascontiguousarray(F, dtype=np.int64))
    d = np.sqrt(np.maximum(d2, 0))
    side = np.einsum("ij,ij->i", C - P, N)
    return np.where(side < 0, -d, d)


def visible_per_camera(P: np.ndarray, V, F, cameras, *, tol: float) -> np.ndarray:
    """(n, k) bool: sample ``P[i]`` of the surface (V, F) seen by camera ``j`` (the depth test of
    :func:`facelift.evaluation.evaluate.visible_from`, one column a camera; their ``any(axis=1)`` is it)."""
    from facelift.evaluation.evaluate import visible_from

    return np.stack([visible_from(P, V, F, [cam], tol=tol) for cam in cameras], axis=1).reshape(len(P), len(cameras))


def view_cosines(P: np.ndarray, N: np.ndarray, centers: np.ndarray, visible: np.ndarray) -> np.ndarray:
    """(n, k) cosine between each sample's unit normal and the direction to camera centre ``centers[j]`` (k, 3);
    NaN where camera ``j`` does not see the sample (``visible`` (n, k) bool)."""
    D = np.asarray(centers, dtype=np.float64)[None] - np.asarray(P, dtype=np.float64)[:, None]
    D /= np.maximum(np.linalg.norm(D, axis=2, keepdims=True), 1e-300)
    c = np.einsum("nkj,nj->nk", D, N)
    return np.where(visible, c, np.nan)


def incidence_bins(cos: np.ndarray) -> np.ndarray:
    """(n,) label of each sample by its best view (:data:`COS_BINS`): ``"unseen"``, ``"grazing"``, ``"oblique"``,
    ``"frontal"``, with the number of photographs that see it appended (``"oblique/2"``)."""
    cos = np.asarray(cos, dtype=np.float64)
    seen = ~np.isnan(cos)
    n = seen.sum(axis=1)
    best = np.where(seen, cos, -np.inf).max(axis=1)
    kind = np.where(best >= COS_BINS[1], "frontal", np.where(best >= COS_BINS[0], "oblique", "grazing"))
    kind = np.where(n == 0, "unseen", kind)
    return np.array([k if k == "unseen" else f"{k}/{m}" for k, m in zip(kind, n)])


def share_by_label(labels: np.ndarray, tail: np.ndarray, e: np.ndarray) -> dict:
    """Per label: ``[share of the tail, share of the face, mean error in the tail, mean error overall]``.

    ``labels`` (n,) any hashable values, ``tail`` (n,) bool (e.g. :func:`above_quantile`), ``e`` (n,) errors.
    A label over-represented in the tail has its first share above its second.  Labels in first-seen order.
    """
    labels = np.asarray(labels)
    tail = np.asarray(tail, bool)
    e = np.asarray(e, dtype=np.float64)
    nt = max(int(tail.sum()), 1)
    out = {}
    for g in dict.fromkeys(labels.tolist()):
        m = labels == g
        mt = m & tail
        out[g] = [float(mt.sum() / nt), float(m.mean()),
                  float(e[mt].mean()) if mt.any() else None, float(e[m].mean())]
    return out
