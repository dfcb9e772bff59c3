"""Contacts: vertices that lie on (within a hair of) a triangle they are not a corner of.

Why the falloff band needs them.  The closing stage (paper III-C) moves
mask-shore vertices onto the body shore and fills the remaining holes; with
the seam pull (``surgery/deform.py``) the body's band is moved onto the border
CPs first.  Under the chin this can leave a fill triangle folded flat back
over its neighbour (dihedral angle 180 degrees): the mask triangle beyond it
then lies on the body triangles underneath, 0 to 0.6 mm apart, with the same
orientation (measured on the demo: fill face 84822's apex 3 um from mask face
82670; body faces 34117/34120 0.3 mm under it).  At rest that is no
intersection, but the two sheets are far apart *on the surface* (the mask
vertex is in the face, the body vertices 5 to 10 mm along the band), so the
graph-distance falloff gives them different deltas (0.96 against 0.5 mm on
``jawForward``) and the mask passes through the body at weight 1.

The remedy is the usual one of cloth and contact solvers: a vertex ``p``
within ``eps`` of a triangle ``abc`` it is not a corner of is tied to the
point of that triangle it lies on, ``x_p = b_a x_a + b_b x_b + b_c x_c``
(barycentric coordinates of the closest point), so touching sheets move
together whatever their distance along the surface.  The ties enter the
band's harmonic solve as stiff penalty springs
(:func:`facelift.animation.blendshapes.band_solution`).  The closest point is
Ericson's (*Real-Time Collision Detection*, 5.1.5), vectorised.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

__all__ = ["closest_on_triangles", "contact_ties", "crossing_ties", "plane_barycentric", "tie_matrix"]


def closest_on_triangles(P, A, B, C) -> tuple[np.ndarray, np.ndarray]:
    """Closest point of each triangle ``(A[i], B[i], C[i])`` to ``P[i]``: ``(distance (k,), barycentric (k, 3))``.

    Ericson, *Real-Time Collision Detection* (2005) 5.1.5, the Voronoi regions of the
    corners, edges and face tested in turn, every pair at once.  Degenerate triangles
    fall into a corner or an edge region (never a division by zero).
    """
    P, A, B, C = (np.asarray(x, float) for x in (P, A, B, C))
    ab, ac, ap, bp, cp = B - A, C - A, P - A, P - B, P - C
    dot = lambda x, y: np.einsum("ij,ij->i", x, y)  # noqa: E731
    d1, d2, d3, d4, d5, d6 = dot(ab, ap), dot(ac, ap), dot(ab, bp), dot(ac, bp), dot(ab, cp), dot(ac, cp)
    va, vb, vc = d3 * d6 - d5 * d4, d5 * d2 - d1 * d6, d1 * d4 - d3 * d2
    k = len(P)
    w = np.zeros((k, 3))
    done = np.zeros(k, bool)

    def put(sel, bary):
        nonlocal done
        sel = sel & ~done
        w[sel] = bary[sel] if np.ndim(bary) == 2 else bary
        done |= sel

    with np.errstate(divide="ignore", invalid="ignore"):
        put((d1 <= 0) & (d2 <= 0), np.array([1.0, 0, 0]))
        put((d3 >= 0) & (d4 <= d3), np.array([0, 1.0, 0]))
        t = d1 / (d1 - d3)
        put((vc <= 0) & (d1 >= 0) & (d3 <= 0), np.c_[1 - t, t, 0 * t])
        put((d6 >= 0) & (d5 <= d6), np.array([0, 0, 1.0]))
        t = d2 / (d2 - d6)
        put((vb <= 0) & (d2 >= 0) & (d6 <= 0), np.c_[1 - t, 0 * t, t])
        t = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        put((va <= 0) & (d4 - d3 >= 0) & (d5 - d6 >= 0), np.c_[0 * t, 1 - t, t])
        s = va + vb + vc
        put(np.ones(k, bool), np.c_[va / s, vb / s, vc / s])
    w = np.where(np.isfinite(w).all(1, keepdims=True), w, [1.0, 0, 0])
    X = w[:, :1] * A + w[:, 1:2] * B + w[:, 2:] * C
    return np.linalg.norm(P - X, axis=1), w


def contact_ties(V, F, vertices, faces, eps: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each of ``vertices`` within ``eps`` of one of ``faces`` it is not a corner of: ``(v, face, bary)``.

    Parameters
    ----------
    V, F : the mesh
    vertices : (p,) int, the vertices to test
    faces : (q,) int, the triangles to test them against
    eps : contact distance (the mesh's units)

    Returns
    -------
    v (k,) int, face (k,) int (rows of ``F``), bary (k, 3) float: ``v`` lies within ``eps`` of the point
    ``bary @ V[F[face]]``; one row per (vertex, face) pair in contact.
    """
    V, F = np.asarray(V, float), np.asarray(F)
    vertices, faces = np.asarray(vertices, np.int64), np.asarray(faces, np.int64)
    empty = (np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, 3)))
    if len(vertices) == 0 or len(faces) == 0:
        return empty
    T = V[F[faces]]
    centre = T.mean(1)
    reach = np.linalg.norm(T - centre[:, None], axis=2).max(1) + eps  # each face's corners lie within this
    P = V[vertices]
    lo, hi = P.min(0) - reach[:, None], P.max(0) + reach[:, None]
    near = np.flatnonzero(((centre >= lo) & (centre <= hi)).all(1))  # faces that can reach a vertex at all
    if len(near) == 0:
        return empty
    hits = cKDTree(P).query_ball_point(centre[near], reach[near])
    n = np.fromiter((len(h) for h in hits), np.int64, len(hits))
    if n.sum() == 0:
        return empty
    pf = faces[np.repeat(near, n)]
    pv = vertices[np.concatenate([np.asarray(h, np.int64) for h in hits if len(h)])]
    keep = ~(F[pf] == pv[:, None]).any(1)
    pv, pf = pv[keep], pf[keep]
    tri = V[F[pf]]
    dist, bary = closest_on_triangles(V[pv], tri[:, 0], tri[:, 1], tri[:, 2])
    near = dist < eps
    return pv[near], pf[near], bary[near]


def crossing_ties(V, F, pairs, free, anchors, *, reach: float = np.inf) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Ties that stop the face pairs ``pairs`` crossing: their ``free`` corners move with the nearest anchor.

    A contact :func:`contact_ties` misses: a triangle that lies partly on another with a corner beyond its
    footprint, or a stack of three sheets (a fill folded back between the mask and the body).  Tying the two
    sheets of a pair to each other leaves the stack a compromise that still crosses (measured on the demo);
    so every free corner of either face is tied to the one triangle the stack lies on, its nearest
    ``anchors`` face it is not a corner of (the face's own triangles, whose displacement the template gives),
    through that triangle's affine map extended to it (:func:`plane_barycentric`).  All sheets of the stack
    then move by the same affine map, which cannot make them cross.

    Parameters
    ----------
    V, F : the mesh at rest
    pairs : (k, 2) int, faces that cross once deformed
    free : (n,) bool, the vertices whose displacement is solved for (the others are given)
    anchors : (q,) int, the faces a corner may be tied to; their own corners are not tied
    reach : a corner farther than this from every anchor stays free

    Returns
    -------
    v (j,) int, face (j,) int, bary (j, 3): as :func:`contact_ties`.
    """
    V, F = np.asarray(V, float), np.asarray(F)
    anchors = np.asarray(anchors, np.int64)
    p = np.unique(F[np.asarray(pairs, np.int64).ravel()])
    on_anchor = np.zeros(len(V), bool)
    on_anchor[F[anchors].ravel()] = True  # a corner of the anchors is part of the sheet the others follow
    p = p[np.asarray(free, bool)[p] & ~on_anchor[p]]
    if len(p) == 0 or len(anchors) == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, 3))
    T = V[F[anchors]]
    k = min(16, len(anchors))
    _, near = cKDTree(T.mean(1)).query(V[p], k=k)
    near = np.asarray(near).reshape(len(p), k)
    pv, pf = np.repeat(p, k), anchors[near.ravel()]
    tri = V[F[pf]]
    dist, _ = closest_on_triangles(V[pv], tri[:, 0], tri[:, 1], tri[:, 2])
    dist[(F[pf] == pv[:, None]).any(1)] = np.inf
    best = np.argmin(dist.reshape(len(p), k), axis=1)
    ok = dist.reshape(len(p), k)[np.arange(len(p)), best] <= reach
    t = pf.reshape(len(p), k)[np.arange(len(p)), best]
    p, t = p[ok], t[ok]
    return p, t, plane_barycentric(V[p], V[F[t]])


def plane_barycentric(P, T, *, limit: float = 1.0) -> np.ndarray:
    """``(k, 3)`` barycentric coordinates of ``P[i]`` projected onto the plane of triangle ``T[i]`` (k, 3, 3).

    Not clamped to the triangle: ``bary @ T`` extends the triangle's affine map to points beside it, so that a
    corner tied this way moves with the triangle's own displacement field (:func:`crossing_ties`).  Each
    coordinate is kept within ``[-limit, 1 + limit]`` (renormalised), so a far or degenerate case extrapolates
    no wilder than that.
    """
    P, T = np.asarray(P, float), np.asarray(T, float)
    e1, e2, r = T[:, 1] - T[:, 0], T[:, 2] - T[:, 0], P - T[:, 0]
    dot = lambda x, y: np.einsum("ij,ij->i", x, y)  # noqa: E731
    a, b, c, d, e = dot(e1, e1), dot(e1, e2), dot(e2, e2), dot(r, e1), dot(r, e2)
    den = a * c - b * b
    with np.errstate(divide="ignore", invalid="ignore"):
        v, w = (c * d - b * e) / den, (a * e - b * d) / den
    out = np.c_[1 - v - w, v, w]
    out = np.where(np.isfinite(out).all(1, keepdims=True), out, 1.0 / 3.0)
    out = np.clip(out, -limit, 1 + limit)
    s = out.sum(1, keepdims=True)
    ok = np.abs(s) > 0.5  # clipping can cancel the sum (e.g. (-1, 2, -1)): such a far point ties to the centroid
    return np.where(ok, out / np.where(ok, s, 1.0), 1.0 / 3.0)


def tie_matrix(F, p, t, bary, n: int):
    """``(k, n)`` sparse rows ``x_p - sum_i bary_i x_{F[t, i]}``: a tie holds where ``C x = 0``."""
    import scipy.sparse as sp

    rows = np.repeat(np.arange(len(p)), 4)
    cols = np.c_[p, np.asarray(F)[t]].ravel()
    vals = np.c_[np.ones(len(p)), -np.asarray(bary)].ravel()
    return sp.coo_matrix((vals, (rows, cols)), shape=(len(p), n)).tocsr()
