"""Transformation pyramids: pyramid coordinates and the pyramid transform.

Paper III-A and III-B, Fig. 3.  Every transformation pyramid (TP) has its
apex at the barycenter ``B`` and its base on a triangle of three control
points ``CP1, CP2, CP3``.  The pyramids are bound by their three side planes
but *not* by their base: each is the infinite cone from ``B`` through the
base triangle.  A point ``P`` of the template inside a pyramid is attached to
it by pyramid coordinates ``(u, v, delta)`` and moved to the person by
re-evaluating them with the person's CPs and barycenter.

All functions are vectorised over points; the ``n x k`` system of
:func:`pyramid_coordinates` is evaluated point by point in a compiled loop.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from facelift.errors import SurgeryError
from facelift.geometry.topology import frozen

__all__ = [
    "pyramid_coordinates",
    "apply_pyramid_coordinates",
    "transform_points",
    "similarity_from_points",
]


def _check_pyramids(B, bases, *, name="bases"):
    B = np.asarray(B, dtype=np.float64)
    bases = np.asarray(bases, dtype=np.float64)
    if B.shape != (3,):
        raise ValueError(f"barycenter must have shape (3,), got {B.shape}")
    if bases.ndim != 3 or bases.shape[1:] != (3, 3):
        raise ValueError(f"{name} must have shape (k, 3, 3), got {bases.shape}")
    return B, bases


def _cone_inverses(B, bases):
    """``(k, 3, 3)`` inverses of ``M_j = [A0 - B, A1 - B, A2 - B]`` (columns).

    Raises :class:`SurgeryError` naming the first pyramid whose apex lies on
    (or whose base degenerates to) its base plane.
    """
    M = np.transpose(bases - B[None, None, :], (0, 2, 1))  # columns = A_i - B
    det = np.linalg.det(M)
    scale = np.prod(np.linalg.norm(bases - B[None, None, :], axis=2), axis=1)
    bad = ~(np.abs(det) > 1e-12 * scale)
    if np.any(bad):
        j = int(np.flatnonzero(bad)[0])
        raise SurgeryError(
            f"pyramid {j}: the barycenter lies on the plane of its base (or the base is degenerate); "
            f"{int(bad.sum())} such pyramid(s)"
        )
    return np.linalg.inv(M)



@nb.njit(cache=True)
def _cone_kernel(P, B, Minv, tol, extend, pyr, u, v, delta):  # pragma: no cover - compiled
    """:func:`pyramid_coordinates` point by point (no ``(n, k)`` temporaries), in place.

    The same arithmetic, in the same order, as the array formulation it replaced
    (``a_i = (d0 m_i0 + d1 m_i1) + d2 m_i2``, ``s = (a0 + a1) + a2``, the lowest
    index among scores within ``tol`` of the best): bit-identical results.
    """
    k = Minv.shape[0]
    A0 = np.empty(k)
    A1 = np.empty(k)
    A2 = np.empty(k)
    S = np.empty(k)
    SC = np.empty(k)
    OK = np.empty(k, np.bool_)
    for r in range(P.shape[0]):
        d0, d1, d2 = P[r, 0] - B[0], P[r, 1] - B[1], P[r, 2] - B[2]
        any_ok = False
        for j in range(k):
            a0 = d0 * Minv[j, 0, 0] + d1 * Minv[j, 0, 1] + d2 * Minv[j, 0, 2]
            a1 = d0 * Minv[j, 1, 0] + d1 * Minv[j, 1, 1] + d2 * Minv[j, 1, 2]
            a2 = d0 * Minv[j, 2, 0] + d1 * Minv[j, 2, 1] + d2 * Minv[j, 2, 2]
            s = a0 + a1 + a2
            amin = min(min(a0, a1), a2)
            ok = (s > 0) and (amin >= -tol * s)
            A0[j], A1[j], A2[j], S[j], OK[j] = a0, a1, a2, s, ok
            any_ok = any_ok or ok
        if extend and not any_ok:
            for j in range(k):
                OK[j] = S[j] > 0
        best = -np.inf
        nan_seen = False
        for j in range(k):
            SC[j] = min(min(A0[j], A1[j]), A2[j]) / S[j] if OK[j] else -np.inf
            if np.isnan(SC[j]):
                nan_seen = True  # as numpy's max: a NaN score is the best, and no score is near it
            elif SC[j] > best:
                best = SC[j]
        thr = np.nan if nan_seen else best - tol
        jj = 0
        for j in range(k):
            if SC[j] >= thr:
                jj = j
                break
        if OK[jj]:
            sj = S[jj]
            pyr[r] = jj
            u[r] = A1[jj] / sj
            v[r] = A2[jj] / sj
            delta[r] = sj


def pyramid_coordinates(P, B, bases, *, tol: float = 1e-9, extend: bool = False):
    """Pyramid containing each point and its pyramid coordinates ``(u, v, delta)``.

    Paper III-B, Fig. 3.

    Parameters
    ----------
    P : (n, 3) float
        Points (template vertices).
    B : (3,) float
        Barycenter, the common apex of all pyramids.
    bases : (k, 3, 3) float
        ``bases[j] = [CP1, CP2, CP3]`` of pyramid ``j``.
    tol : float, keyword-only
        Tolerance on the barycentric coordinates of ``C`` in the base.  A
        barycentric coordinate is a distance in units of the base size, so
        this is a tolerance scaled to each base (``tol`` times its size),
        never an absolute length.  Points on a face shared by two pyramids
        are inside both within ``tol``; they are assigned to the one in which
        ``C`` is deepest (largest minimum barycentric coordinate); scores
        within ``tol`` of the best count as ties, won by the lower pyramid
        index.  A point's answer never depends on the other points passed.
    extend : bool, keyword-only
        If True, a point outside every pyramid (but in front of ``B`` for
        some base) is attached to the pyramid whose cone is nearest (largest
        minimum barycentric coordinate) with extrapolated ``(u, v)``: the
        linear map of that cone continued beyond its sides.  Used for mask
        pockets (e.g. the back of a mouth cavity) that the cones miss.

    Returns
    -------
    pyr : (n,) int64
        Index of the containing pyramid, ``-1`` outside all of them (also
        for points behind the apex, on the apex, or whose line through ``B``
        meets a base only on the far side of ``B``).
    u, v : (n,) float
        Coordinates of ``C`` in the base frame ``(CP1; CP2 - CP1, CP3 - CP1)``
        (NaN where ``pyr == -1``).
    delta : (n,) float
        ``|BP| / |BC|`` (NaN where ``pyr == -1``).

    Notes
    -----
    With ``C`` the intersection of the line ``BP`` with the base plane::

        C = B + lambda (P - B),  lambda > 0          (C on the ray from B through P)
        C = CP1 + u (CP2 - CP1) + v (CP3 - CP1)
        delta = |BP| / |BC| = 1 / lambda

    ``P`` is inside the (infinite) pyramid iff ``lambda > 0`` and
    ``u >= 0, v >= 0, u + v <= 1``.  The system is solved in cone
    coordinates: ``P - B = sum_i alpha_i (CP_i - B)``; then
    ``delta = sum_i alpha_i``, ``u = alpha_2 / delta``, ``v = alpha_3 / delta``.
    """
    B, bases = _check_pyramids(B, bases)
    P = np.asarray(P, dtype=np.float64)
    if P.ndim != 2 or P.shape[1] != 3:
        raise ValueError(f"points must have shape (n, 3), got {P.shape}")
    n, k = len(P), len(bases)
    pyr = np.full(n, -1, dtype=np.int64)
    u = np.full(n, np.nan)
    v = np.full(n, np.nan)
    delta = np.full(n, np.nan)
    if n == 0 or k == 0:
        return pyr, u, v, delta
    Minv = _cone_inverses(B, bases)
    _cone_kernel(frozen(np.ascontiguousarray(P)), B, np.ascontiguousarray(Minv), float(tol), bool(extend), pyr, u, v,
                 delta)
    return pyr, u, v, delta


def apply_pyramid_coordinates(pyr, u, v, delta, B_new, bases_new):
    """Evaluate pyramid coordinates with new CPs and barycenter.

    Paper III-B, Fig. 3.

    Parameters
    ----------
    pyr : (n,) int
        Pyramid of each point, ``-1`` for none.
    u, v, delta : (n,) float
        Pyramid coordinates from :func:`pyramid_coordinates`.
    B_new : (3,) float
        The person's barycenter ``B'``.
    bases_new : (k, 3, 3) float
        The person's bases ``[CP1', CP2', CP3']``, in the same pyramid order.

    Returns
    -------
    P_new : (n, 3) float
        Transformed points; NaN rows where ``pyr == -1``.

    Notes
    -----
    ::

        C' = CP1' + u (CP2' - CP1') + v (CP3' - CP1')
        P' = B' + delta (C' - B')

    The map is linear on each cone (``P' - B' = sum_i alpha_i (CP_i' - B')``
    with the cone coordinates ``alpha``), so it is continuous across a face
    shared by two pyramids and exact for any similarity of all CPs and ``B``.
    """
    B_new, bases_new = _check_pyramids(B_new, bases_new, name="bases_new")
    pyr = np.asarray(pyr, dtype=np.int64)
    u = np.asarray(u, dtype=np.float64)
    v = np.asarray(v, dtype=np.float64)
    delta = np.asarray(delta, dtype=np.float64)
    out = np.full((len(pyr), 3), np.nan)
    idx = np.flatnonzero(pyr >= 0)
    if len(idx) == 0:
        return out
    if pyr.max() >= len(bases_new):
        raise ValueError(f"pyramid index {int(pyr.max())} out of range for {len(bases_new)} bases")
    A = bases_new[pyr[idx]]  # (c, 3, 3)
    C = A[:, 0] + u[idx, None] * (A[:, 1] - A[:, 0]) + v[idx, None] * (A[:, 2] - A[:, 0])
    out[idx] = B_new + delta[idx, None] * (C - B_new)
    return out


def transform_points(P, B, bases, B_new, bases_new, *, tol: float = 1e-9, extend: bool = False):
    """Move points inside the pyramids from ``(B, bases)`` to ``(B_new, bases_new)``.

    Paper III-B.  Convenience for :func:`pyramid_coordinates` followed by
    :func:`apply_pyramid_coordinates`.

    Parameters
    ----------
    P : (n, 3) float
    B, B_new : (3,) float
        Template and person barycenters.
    bases, bases_new : (k, 3, 3) float
        Template and person pyramid bases.
    tol, extend : keyword-only
        See :func:`pyramid_coordinates`.

    Returns
    -------
    P_new : (n, 3) float
        Transformed points; points given no pyramid are returned unchanged.
    inside : (n,) bool
        Whether each point was given a pyramid: inside one, or (with
        ``extend``) in front of ``B`` for some base.

    Notes
    -----
    ``P' = B' + delta (C' - B')``, ``C' = CP1' + u (CP2' - CP1') + v (CP3' - CP1')``.
    """
    P = np.asarray(P, dtype=np.float64)
    _, bases = _check_pyramids(B, bases)
    _, bases_new = _check_pyramids(B_new, bases_new, name="bases_new")
    if bases.shape != bases_new.shape:
        raise ValueError(f"bases {bases.shape} and bases_new {bases_new.shape} differ in shape")
    pyr, u, v, delta = pyramid_coordinates(P, B, bases, tol=tol, extend=extend)
    inside = pyr >= 0
    out = P.copy()
    out[inside] = apply_pyramid_coordinates(pyr[inside], u[inside], v[inside], delta[inside], B_new, bases_new)
    return out, inside


def similarity_from_points(src, dst, *, scale: bool = True):
    """Least-squares similarity ``dst ~ s R src + t`` (Umeyama 1991).

    Used to carry the template's ``up`` to the person (``up_world = R @ up``)
    for the guillotine plane (Paper III-B).

    Parameters
    ----------
    src, dst : (c, 3) float
        Corresponding points, ``c >= 3``, not all collinear.
    scale : bool, keyword-only
        Estimate the scale (``False`` gives the rigid Kabsch fit, ``s = 1``).

    Returns
    -------
    s : float
    R : (3, 3) float, a rotation (``det R = +1``)
    t : (3,) float

    Notes
    -----
    With centred points ``X = src - mean(src)``, ``Y = dst - mean(dst)`` and
    ``U D W^T = svd(Y^T X / c)``, ``S = diag(1, 1, sign(det U det W))``::

        R = U S W^T,   s = tr(D S) / var(X),   t = mean(dst) - s R mean(src)
    """
    src = np.asarray(src, dtype=np.float64)
    dst = np.asarray(dst, dtype=np.float64)
    if src.shape != dst.shape or src.ndim != 2 or src.shape[1] != 3:
        raise ValueError(f"src {src.shape} and dst {dst.shape} must both be (c, 3)")
    c = len(src)
    if c < 3:
        raise SurgeryError(f"similarity_from_points: need at least 3 point pairs, got {c}")
    mu_s, mu_d = src.mean(0), dst.mean(0)
    X, Y = src - mu_s, dst - mu_d
    sx = np.linalg.svd(X, compute_uv=False)
    if not sx[1] > 1e-9 * max(sx[0], 1e-300):
        raise SurgeryError("similarity_from_points: the source points are collinear (or coincident)")
    U, D, Wt = np.linalg.svd(Y.T @ X / c)
    S = np.ones(3)
    if np.linalg.det(U) * np.linalg.det(Wt) < 0:
        S[2] = -1.0
    R = (U * S) @ Wt
    var_s = (X ** 2).sum() / c
    s = float((D * S).sum() / var_s) if scale else 1.0
    t = mu_d - s * R @ mu_s
    return s, R, t
