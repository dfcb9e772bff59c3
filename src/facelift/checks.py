"""Mesh quality checks: a real triangle-triangle self-intersection finder and a report.

These are checks, not repairs: nothing here changes a mesh.  They are used
after the sewing stages (paper III-C) to prove that the result is one closed,
edge-manifold, consistently oriented surface without self-intersections, and
by the stages themselves to reject moves or triangles that would create one.

libigl 2.6 as installed here has only a *pairwise* triangle test
(``igl.tri_tri_intersection_test_3d``, one pair per Python call) and no
self-intersection finder, so the finder is written here in numba: a uniform
grid broadphase over face bounding boxes and Möller's interval test
(Möller 1997, "A fast triangle-triangle intersection test") as narrowphase,
with explicit rules for triangles that share a vertex or an edge.  The tests
cross-check it against the libigl pairwise test.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from .mesh import (
    boundary_edges,
    connected_components,
    edge_face_counts,
    euler_characteristic,
    is_consistently_oriented,
    non_manifold_vertices,
)

__all__ = ["self_intersections", "triangle_quality", "mesh_checks"]


# --------------------------------------------------------------------------
# narrowphase (numba)


@nb.njit(cache=True, inline="always")
def _sub(a, b):
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


@nb.njit(cache=True, inline="always")
def _dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


@nb.njit(cache=True, inline="always")
def _cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


@nb.njit(cache=True)
def _unit_normal(p, q, r):
    n = _cross(_sub(q, p), _sub(r, p))
    ln = math.sqrt(_dot(n, n))
    if ln == 0.0:
        return (0.0, 0.0, 0.0), 0.0
    return (n[0] / ln, n[1] / ln, n[2] / ln), ln


@nb.njit(cache=True)
def _seg_seg_2d(a, b, c, d, eps):
    """Closed segments ab and cd (2D tuples) intersect (touching counts)."""
    d1 = (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])
    d2 = (b[0] - a[0]) * (d[1] - a[1]) - (b[1] - a[1]) * (d[0] - a[0])
    d3 = (d[0] - c[0]) * (a[1] - c[1]) - (d[1] - c[1]) * (a[0] - c[0])
    d4 = (d[0] - c[0]) * (b[1] - c[1]) - (d[1] - c[1]) * (b[0] - c[0])
    if ((d1 > eps and d2 < -eps) or (d1 < -eps and d2 > eps)) and (
        (d3 > eps and d4 < -eps) or (d3 < -eps and d4 > eps)
    ):
        return True
    # collinear / touching cases
    if abs(d1) <= eps and _on_seg_2d(a, b, c, eps):
        return True
    if abs(d2) <= eps and _on_seg_2d(a, b, d, eps):
        return True
    if abs(d3) <= eps and _on_seg_2d(c, d, a, eps):
        return True
    if abs(d4) <= eps and _on_seg_2d(c, d, b, eps):
        return True
    return False


@nb.njit(cache=True)
def _on_seg_2d(a, b, p, eps):
    lo0 = min(a[0], b[0])
    hi0 = max(a[0], b[0])
    lo1 = min(a[1], b[1])
    hi1 = max(a[1], b[1])
    s = math.sqrt(eps)
    return lo0 - s <= p[0] <= hi0 + s and lo1 - s <= p[1] <= hi1 + s


@nb.njit(cache=True)
def _in_tri_2d(p, a, b, c, eps):
    """p inside or on closed triangle abc (any orientation)."""
    d1 = (b[0] - a[0]) * (p[1] - a[1]) - (b[1] - a[1]) * (p[0] - a[0])
    d2 = (c[0] - b[0]) * (p[1] - b[1]) - (c[1] - b[1]) * (p[0] - b[0])
    d3 = (a[0] - c[0]) * (p[1] - c[1]) - (a[1] - c[1]) * (p[0] - c[0])
    neg = d1 < -eps or d2 < -eps or d3 < -eps
    pos = d1 > eps or d2 > eps or d3 > eps
    return not (neg and pos)


@nb.njit(cache=True)
def _proj2(p, ax):
    if ax == 0:
        return (p[1], p[2])
    if ax == 1:
        return (p[0], p[2])
    return (p[0], p[1])


@nb.njit(cache=True)
def _dominant_axis(n):
    a0 = abs(n[0])
    a1 = abs(n[1])
    a2 = abs(n[2])
    if a0 >= a1 and a0 >= a2:
        return 0
    if a1 >= a2:
        return 1
    return 2


@nb.njit(cache=True)
def _coplanar_overlap(P, Q, n, eps2):
    """Coplanar triangles P (3 points) and Q overlap (closed sets)."""
    ax = _dominant_axis(n)
    p = (_proj2(P[0], ax), _proj2(P[1], ax), _proj2(P[2], ax))
    q = (_proj2(Q[0], ax), _proj2(Q[1], ax), _proj2(Q[2], ax))
    for i in range(3):
        for j in range(3):
            if _seg_seg_2d(p[i], p[(i + 1) % 3], q[j], q[(j + 1) % 3], eps2):
                return True
    if _in_tri_2d(p[0], q[0], q[1], q[2], eps2):
        return True
    if _in_tri_2d(q[0], p[0], p[1], p[2], eps2):
        return True
    return False


@nb.njit(cache=True)
def _plane_interval(T, d, D):
    """Interval of triangle T (3 points) on the line direction D, from signed distances d.

    Returns (lo, hi, ok); ok False if T does not reach the plane.
    """
    lo = 1e300
    hi = -1e300
    ok = False
    for i in range(3):
        if d[i] == 0.0:
            t = _dot(T[i], D)
            lo = min(lo, t)
            hi = max(hi, t)
            ok = True
    for i in range(3):
        j = (i + 1) % 3
        if (d[i] > 0.0 and d[j] < 0.0) or (d[i] < 0.0 and d[j] > 0.0):
            s = d[i] / (d[i] - d[j])
            x = (
                T[i][0] + s * (T[j][0] - T[i][0]),
                T[i][1] + s * (T[j][1] - T[i][1]),
                T[i][2] + s * (T[j][2] - T[i][2]),
            )
            t = _dot(x, D)
            lo = min(lo, t)
            hi = max(hi, t)
            ok = True
    return lo, hi, ok


@nb.njit(cache=True)
def _signed_dists(T, n, o, eps):
    d0 = _dot(n, _sub(T[0], o))
    d1 = _dot(n, _sub(T[1], o))
    d2 = _dot(n, _sub(T[2], o))
    if abs(d0) < eps:
        d0 = 0.0
    if abs(d1) < eps:
        d1 = 0.0
    if abs(d2) < eps:
        d2 = 0.0
    return (d0, d1, d2)


@nb.njit(cache=True)
def _tri_tri_disjoint_verts(P, Q, eps):
    """Möller's test for two triangles with no shared vertex.  Touching counts."""
    n1, l1 = _unit_normal(P[0], P[1], P[2])
    n2, l2 = _unit_normal(Q[0], Q[1], Q[2])
    if l1 == 0.0 or l2 == 0.0:
        return False  # degenerate triangles are reported separately
    dq = _signed_dists(Q, n1, P[0], eps)
    if (dq[0] > 0 and dq[1] > 0 and dq[2] > 0) or (dq[0] < 0 and dq[1] < 0 and dq[2] < 0):
        return False
    dp = _signed_dists(P, n2, Q[0], eps)
    if (dp[0] > 0 and dp[1] > 0 and dp[2] > 0) or (dp[0] < 0 and dp[1] < 0 and dp[2] < 0):
        return False
    if dq[0] == 0.0 and dq[1] == 0.0 and dq[2] == 0.0:
        return _coplanar_overlap(P, Q, n1, eps * eps)
    D = _cross(n1, n2)
    lD = math.sqrt(_dot(D, D))
    if lD < 1e-12:
        # nearly parallel planes that nevertheless straddle within eps: treat as coplanar
        return _coplanar_overlap(P, Q, n1, eps * eps)
    D = (D[0] / lD, D[1] / lD, D[2] / lD)
    lo1, hi1, ok1 = _plane_interval(P, dp, D)
    lo2, hi2, ok2 = _plane_interval(Q, dq, D)
    if not (ok1 and ok2):
        return False
    return max(lo1, lo2) <= min(hi1, hi2) + eps


@nb.njit(cache=True)
def _shared_vertex_overlap(v, a, b, c, d, eps):
    """T1 = (v, a, b), T2 = (v, c, d) share only v: do they meet anywhere else?"""
    n1, l1 = _unit_normal(v, a, b)
    n2, l2 = _unit_normal(v, c, d)
    if l1 == 0.0 or l2 == 0.0:
        return False
    dc = _dot(n1, _sub(c, v))
    dd = _dot(n1, _sub(d, v))
    da = _dot(n2, _sub(a, v))
    db = _dot(n2, _sub(b, v))
    if abs(dc) < eps:
        dc = 0.0
    if abs(dd) < eps:
        dd = 0.0
    if abs(da) < eps:
        da = 0.0
    if abs(db) < eps:
        db = 0.0
    if dc == 0.0 and dd == 0.0 and da == 0.0 and db == 0.0:
        # coplanar: the wedges at v overlap?
        ax = _dominant_axis(n1)
        u1 = _proj2(_sub(a, v), ax)
        u2 = _proj2(_sub(b, v), ax)
        w1 = _proj2(_sub(c, v), ax)
        w2 = _proj2(_sub(d, v), ax)
        e2 = eps * eps
        if _in_wedge(u1, u2, w1, e2) or _in_wedge(u1, u2, w2, e2):
            return True
        if _in_wedge(w1, w2, u1, e2) or _in_wedge(w1, w2, u2, e2):
            return True
        # identical wedges
        if (_parallel(u1, w1, e2) and _parallel(u2, w2, e2)) or (_parallel(u1, w2, e2) and _parallel(u2, w1, e2)):
            return True
        return False
    # T1 meets plane 2 beyond v only if a, b are not strictly on one side
    if (da > 0 and db > 0) or (da < 0 and db < 0):
        return False
    if (dc > 0 and dd > 0) or (dc < 0 and dd < 0):
        return False
    if da == 0.0 and db == 0.0:
        # T1 lies in plane 2: does T2's cut of plane 1 point into T1's wedge?
        p2 = _far_point(c, d, dc, dd)
        return _dir_in_wedge3(v, a, b, _sub(p2, v), n1, eps)
    if dc == 0.0 and dd == 0.0:
        p1 = _far_point(a, b, da, db)
        return _dir_in_wedge3(v, c, d, _sub(p1, v), n2, eps)
    p1 = _far_point(a, b, da, db)
    p2 = _far_point(c, d, dc, dd)
    s1 = _sub(p1, v)
    s2 = _sub(p2, v)
    l1 = math.sqrt(_dot(s1, s1))
    l2 = math.sqrt(_dot(s2, s2))
    if l1 <= eps or l2 <= eps:
        return False
    return _dot(s1, s2) > 0.5 * l1 * l2


@nb.njit(cache=True)
def _dir_in_wedge3(v, a, b, s, n, eps):
    """Direction s (from v) inside or on the closed wedge of triangle (v, a, b), unit normal n."""
    ls = math.sqrt(_dot(s, s))
    if ls <= eps:
        return False
    ua = _sub(a, v)
    ub = _sub(b, v)
    la = math.sqrt(_dot(ua, ua))
    lb = math.sqrt(_dot(ub, ub))
    tol = 1e-9 * ls
    c1 = _dot(_cross(ua, s), n) / la
    c2 = _dot(_cross(s, ub), n) / lb
    # for a wedge narrower than pi the two half-planes meet exactly in the wedge
    return c1 >= -tol and c2 >= -tol


@nb.njit(cache=True)
def _far_point(a, b, da, db):
    """Point of segment ab on the plane (signed distances da, db, not same strict sign)."""
    if da == 0.0 and db == 0.0:
        # the whole edge lies on the plane: farther endpoint is as good as any
        return a
    if da == 0.0:
        return a
    if db == 0.0:
        return b
    s = da / (da - db)
    return (a[0] + s * (b[0] - a[0]), a[1] + s * (b[1] - a[1]), a[2] + s * (b[2] - a[2]))


@nb.njit(cache=True)
def _cross2(a, b):
    return a[0] * b[1] - a[1] * b[0]


@nb.njit(cache=True)
def _in_wedge(u1, u2, x, e2):
    """Direction x strictly inside the convex wedge spanned by u1, u2 (angle < pi)."""
    s = _cross2(u1, u2)
    n1 = math.sqrt(u1[0] * u1[0] + u1[1] * u1[1])
    n2 = math.sqrt(u2[0] * u2[0] + u2[1] * u2[1])
    nx = math.sqrt(x[0] * x[0] + x[1] * x[1])
    tol = 1e-9 * n1 * n2 * nx
    if s > 0:
        return _cross2(u1, x) * n2 > tol and _cross2(x, u2) * n1 > tol
    if s < 0:
        return _cross2(u1, x) * n2 < -tol and _cross2(x, u2) * n1 < -tol
    return False


@nb.njit(cache=True)
def _parallel(u, w, e2):
    nu = math.sqrt(u[0] * u[0] + u[1] * u[1])
    nw = math.sqrt(w[0] * w[0] + w[1] * w[1])
    return abs(_cross2(u, w)) <= 1e-9 * nu * nw and u[0] * w[0] + u[1] * w[1] > 0


@nb.njit(cache=True)
def _shared_edge_overlap(u, w, a, c, eps):
    """T1 = (u, w, a), T2 = (u, w, c) share edge uw: folded onto each other?"""
    e = _sub(w, u)
    le2 = _dot(e, e)
    if le2 == 0.0:
        return False
    ra = _sub(a, u)
    rc = _sub(c, u)
    ta = _dot(ra, e) / le2
    tc = _dot(rc, e) / le2
    pa = (ra[0] - ta * e[0], ra[1] - ta * e[1], ra[2] - ta * e[2])
    pc = (rc[0] - tc * e[0], rc[1] - tc * e[1], rc[2] - tc * e[2])
    na = math.sqrt(_dot(pa, pa))
    nc = math.sqrt(_dot(pc, pc))
    if na <= eps or nc <= eps:
        return False  # degenerate, reported separately
    cosang = _dot(pa, pc) / (na * nc)
    # folded flat onto each other (dihedral angle ~ 0 between the half-planes)
    return cosang > 1.0 - 1e-12


@nb.njit(cache=True)
def _pair_intersects(V, F, f, g, eps):
    a0 = F[f, 0]
    a1 = F[f, 1]
    a2 = F[f, 2]
    b0 = F[g, 0]
    b1 = F[g, 1]
    b2 = F[g, 2]
    A = (a0, a1, a2)
    B = (b0, b1, b2)
    nshared = 0
    ia = -1
    ib = -1
    ja = -1
    jb = -1
    for i in range(3):
        for j in range(3):
            if A[i] == B[j]:
                nshared += 1
                if ia < 0:
                    ia = i
                    ib = j
                else:
                    ja = i
                    jb = j
    P = (
        (V[a0, 0], V[a0, 1], V[a0, 2]),
        (V[a1, 0], V[a1, 1], V[a1, 2]),
        (V[a2, 0], V[a2, 1], V[a2, 2]),
    )
    Q = (
        (V[b0, 0], V[b0, 1], V[b0, 2]),
        (V[b1, 0], V[b1, 1], V[b1, 2]),
        (V[b2, 0], V[b2, 1], V[b2, 2]),
    )
    if nshared == 0:
        return _tri_tri_disjoint_verts(P, Q, eps)
    if nshared == 1:
        return _shared_vertex_overlap(
            P[ia], P[(ia + 1) % 3], P[(ia + 2) % 3], Q[(ib + 1) % 3], Q[(ib + 2) % 3], eps
        )
    if nshared == 2:
        oa = 3 - ia - ja
        ob = 3 - ib - jb
        return _shared_edge_overlap(P[ia], P[ja], P[oa], Q[ob], eps)
    return True  # the same three vertices twice


# --------------------------------------------------------------------------
# broadphase (uniform grid over face bounding boxes) + narrowphase


@nb.njit(cache=True)
def _grid_pairs(V, F, lo, hi, cmin, h, order, starts, counts, cell_ijk, subset, eps, max_out, stop):
    """Walk the grid cells; test every pair of faces sharing a cell, once.

    A pair is tested in the cell containing the low corner of the overlap of
    the two face boxes, so no pair is tested twice.
    """
    out = np.empty((max(max_out, 1), 2), np.int64)
    n_out = 0
    n_found = 0
    for c in range(len(starts)):
        s = starts[c]
        k = counts[c]
        if k < 2:
            continue
        ci = cell_ijk[c, 0]
        cj = cell_ijk[c, 1]
        ck = cell_ijk[c, 2]
        for a in range(s, s + k):
            f = order[a]
            for b in range(a + 1, s + k):
                g = order[b]
                if subset.shape[0] > 0 and not (subset[f] or subset[g]):
                    continue
                # box overlap
                if (
                    lo[f, 0] > hi[g, 0] + eps
                    or lo[g, 0] > hi[f, 0] + eps
                    or lo[f, 1] > hi[g, 1] + eps
                    or lo[g, 1] > hi[f, 1] + eps
                    or lo[f, 2] > hi[g, 2] + eps
                    or lo[g, 2] > hi[f, 2] + eps
                ):
                    continue
                # owner cell of this pair
                ox = int(math.floor((max(lo[f, 0], lo[g, 0]) - cmin[0]) / h))
                oy = int(math.floor((max(lo[f, 1], lo[g, 1]) - cmin[1]) / h))
                oz = int(math.floor((max(lo[f, 2], lo[g, 2]) - cmin[2]) / h))
                if ox != ci or oy != cj or oz != ck:
                    continue
                if _pair_intersects(V, F, f, g, eps):
                    if n_out < max_out:
                        out[n_out, 0] = min(f, g)
                        out[n_out, 1] = max(f, g)
                        n_out += 1
                    n_found += 1
                    if stop and n_out >= max_out:
                        return out[:n_out], n_found
    return out[:n_out], n_found


@nb.njit(cache=True)
def _cells_of_boxes(ilo, ihi):
    """Expand face boxes (integer cell ranges) into (face, ix, iy, iz) rows."""
    m = ilo.shape[0]
    total = 0
    for f in range(m):
        total += (ihi[f, 0] - ilo[f, 0] + 1) * (ihi[f, 1] - ilo[f, 1] + 1) * (ihi[f, 2] - ilo[f, 2] + 1)
    rows = np.empty((total, 4), np.int64)
    r = 0
    for f in range(m):
        for i in range(ilo[f, 0], ihi[f, 0] + 1):
            for j in range(ilo[f, 1], ihi[f, 1] + 1):
                for k in range(ilo[f, 2], ihi[f, 2] + 1):
                    rows[r, 0] = f
                    rows[r, 1] = i
                    rows[r, 2] = j
                    rows[r, 3] = k
                    r += 1
    return rows


@nb.njit(cache=True)
def _face_boxes(V, F):
    """Axis-aligned box of every face: ``lo, hi`` (m, 3) (the same numbers as ``V[F].min(axis=1)``)."""
    m = F.shape[0]
    lo = np.empty((m, 3))
    hi = np.empty((m, 3))
    for f in range(m):
        a = F[f, 0]
        b = F[f, 1]
        c = F[f, 2]
        for k in range(3):
            x = V[a, k]
            y = V[b, k]
            z = V[c, k]
            lo[f, k] = min(x, min(y, z))
            hi[f, k] = max(x, max(y, z))
    return lo, hi


@nb.njit(cache=True)
def _boxes_meet(lo, hi, blo, bhi):
    """(m,) bool: face box ``f`` meets the box ``[blo, bhi]`` (closed)."""
    m = lo.shape[0]
    out = np.empty(m, np.bool_)
    for f in range(m):
        out[f] = (
            hi[f, 0] >= blo[0] and hi[f, 1] >= blo[1] and hi[f, 2] >= blo[2]
            and lo[f, 0] <= bhi[0] and lo[f, 1] <= bhi[1] and lo[f, 2] <= bhi[2]
        )
    return out


def self_intersections(V, F, *, max_pairs=None, faces=None, eps=None) -> np.ndarray:
    """Face pairs that really intersect.

    Parameters
    ----------
    V : (n, 3) float
    F : (m, 3) int
    max_pairs : int, optional
        Stop after this many pairs (``None``: all of them).
    faces : (m,) bool or (k,) int, optional
        Only pairs with at least one face in this set are tested (a local
        re-check after a stage moved a few vertices).
    eps : float, optional
        Distance below which points count as touching; default ``1e-9`` times
        the bounding-box diagonal.

    Returns
    -------
    pairs : (k, 2) int64
        ``pairs[:, 0] < pairs[:, 1]``, sorted.

    Notes
    -----
    Broadphase: a uniform grid whose cell is the median face-box extent;
    each pair is tested once, in the cell holding the low corner of the
    overlap of the two boxes.  Narrowphase (Möller 1997): triangle ``T2`` is
    rejected if its signed distances ``d_i = n_1 . (q_i - p_0)`` to the plane
    of ``T1`` share a strict sign (and vice versa); otherwise both triangles'
    intervals on the line ``D = n_1 x n_2`` are compared; coplanar pairs use
    2D edge-crossing and containment tests.  Touching counts as intersecting.

    Triangles sharing one vertex ``v`` intersect only if they meet beyond
    ``v``: the segments ``T1 ∩ P2`` and ``T2 ∩ P1`` (both start at ``v``)
    point the same way, or, when coplanar, their wedges at ``v`` overlap.
    Triangles sharing an edge intersect only if folded flat onto each other
    (their third vertices on the same side, dihedral angle 0).  A face
    repeated with the same three vertices always intersects its copy.
    Degenerate (zero-area) faces are never reported here: see
    :func:`mesh_checks`.
    """
    V = np.ascontiguousarray(V, dtype=np.float64)
    F = np.ascontiguousarray(F, dtype=np.int64)
    m = len(F)
    if m < 2:
        return np.zeros((0, 2), np.int64)
    lo, hi = _face_boxes(V, F)
    diag = float(np.linalg.norm(hi.max(axis=0) - lo.min(axis=0)))
    if eps is None:
        eps = 1e-9 * max(diag, 1e-300)
    if faces is None:
        return _grid_self_intersections(V, F, lo, hi, diag, float(eps), None, max_pairs)
    sel = np.asarray(faces)
    if sel.dtype == bool:
        subset = sel.astype(np.bool_)
    else:
        subset = np.zeros(m, dtype=np.bool_)
        subset[sel.astype(np.int64)] = True
    if not subset.any():
        return np.zeros((0, 2), np.int64)
    # local check: only faces whose boxes meet the subset's box can pair with it
    blo = lo[subset].min(axis=0) - eps
    bhi = hi[subset].max(axis=0) + eps
    near = _boxes_meet(lo, hi, blo, bhi)
    k = int(near.sum())
    if k >= 0.7 * m:
        return _grid_self_intersections(V, F, lo, hi, diag, float(eps), subset, max_pairs)
    if k < 2:
        return np.zeros((0, 2), np.int64)
    idx = np.flatnonzero(near)
    loi, hii = lo[idx], hi[idx]
    diag_i = float(np.linalg.norm(hii.max(axis=0) - loi.min(axis=0)))
    sub = _grid_self_intersections(V, F[idx], loi, hii, diag_i, float(eps), subset[idx], max_pairs)
    # idx increases, so the pairs stay ordered (row-wise and lexicographically)
    return idx[sub]


def _grid_self_intersections(V, F, lo, hi, diag, eps, subset, max_pairs):
    """The grid broadphase and narrowphase of :func:`self_intersections` on face boxes ``lo, hi`` (m, 3)."""
    m = len(F)
    ext = (hi - lo).max(axis=1)
    h = float(np.median(ext))
    if not h > 0:
        h = max(diag, 1.0) * 1e-3
    # cap the number of cells a huge face may cover: grow h if needed
    cmin = lo.min(axis=0) - eps
    while True:
        ilo = np.floor((lo - eps - cmin) / h).astype(np.int64)
        ihi = np.floor((hi + eps - cmin) / h).astype(np.int64)
        ncell = np.prod(ihi - ilo + 1, axis=1)
        if ncell.sum() <= 64 * m:
            break
        h *= 2.0
    rows = _cells_of_boxes(ilo, ihi)
    dims = rows[:, 1:].max(axis=0) + 1
    key = (rows[:, 1] * dims[1] + rows[:, 2]) * dims[2] + rows[:, 3]
    # cells in increasing key order, faces in increasing index within a cell
    order_idx = np.argsort(key, kind="stable")
    key_s = key[order_idx]
    order = rows[order_idx, 0]
    new_cell = np.empty(len(key_s), bool)
    new_cell[0] = True
    np.not_equal(key_s[1:], key_s[:-1], out=new_cell[1:])
    starts = np.flatnonzero(new_cell)
    counts = np.diff(np.append(starts, len(key_s)))
    use = counts >= 2  # a cell with one face holds no pair
    if subset is not None:
        # only the cells that hold a face of the subset matter
        use &= np.add.reduceat(subset[order].astype(np.int64), starts) > 0
        subset_arg = subset
    else:
        subset_arg = np.zeros(0, dtype=np.bool_)
    starts, counts = starts[use], counts[use]
    if len(starts) == 0:
        return np.zeros((0, 2), np.int64)
    ijk = np.ascontiguousarray(rows[order_idx[starts], 1:])
    cap = 1024 if max_pairs is None else int(max_pairs)
    while True:
        out, n_found = _grid_pairs(
            V, F, lo, hi, cmin.astype(np.float64), h, order, starts.astype(np.int64),
            counts.astype(np.int64), ijk.astype(np.int64), subset_arg, float(eps), cap, max_pairs is not None,
        )
        if max_pairs is not None or n_found <= cap:
            break
        cap = int(n_found)
    if len(out) == 0:
        return np.zeros((0, 2), np.int64)
    pk = np.unique(out[:, 0] * np.int64(m) + out[:, 1])
    return np.stack([pk // m, pk % m], axis=1).astype(np.int64)


_find_self_intersections = self_intersections  # mesh_checks has a flag of that name


# --------------------------------------------------------------------------
# quality report


def triangle_quality(V, F) -> dict:
    """Per-triangle shape numbers.

    Returns
    -------
    dict of (m,) arrays:
        ``min_angle`` (radians), ``max_angle``, ``q`` (``4 sqrt(3) A / (a^2+b^2+c^2)``,
        1 for an equilateral triangle, 0 for a degenerate one) and ``aspect``
        (circumradius over twice the inradius, ``R / 2r``, 1 for equilateral).
    """
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    P = V[F]
    e0 = P[:, 2] - P[:, 1]  # opposite vertex 0
    e1 = P[:, 0] - P[:, 2]
    e2 = P[:, 1] - P[:, 0]
    a = np.linalg.norm(e0, axis=1)
    b = np.linalg.norm(e1, axis=1)
    c = np.linalg.norm(e2, axis=1)
    A = 0.5 * np.linalg.norm(np.cross(e2, -e1), axis=1)

    def ang(u, v):
        num = np.linalg.norm(np.cross(u, v), axis=1)
        den = np.einsum("ij,ij->i", u, v)
        return np.arctan2(num, den)

    a0 = ang(e2, -e1)
    a1 = ang(e0, -e2)
    a2 = np.pi - a0 - a1
    angles = np.stack([a0, a1, a2], axis=1)
    s2 = a * a + b * b + c * c
    with np.errstate(divide="ignore", invalid="ignore"):
        q = np.where(s2 > 0, 4.0 * np.sqrt(3.0) * A / s2, 0.0)
        s = 0.5 * (a + b + c)
        r_in = np.where(s > 0, A / s, 0.0)
        R = np.where(A > 0, a * b * c / (4.0 * A), np.inf)
        aspect = np.where(r_in > 0, R / (2.0 * r_in), np.inf)
    return {"min_angle": angles.min(1), "max_angle": angles.max(1), "q": q, "aspect": aspect, "area": A}


def mesh_checks(V, F, *, self_intersections=True, self_intersection_limit=None, area_tol=1e-12, angle_tol=1e-3) -> dict:
    """A JSON-able report of the topology and quality of a mesh.

    Parameters
    ----------
    V : (n, 3) float
    F : (m, 3) int
    self_intersections : bool
        Run the self-intersection test (the costliest check); ``False``
        reports ``None`` for it.
    self_intersection_limit : int, optional
        Passed to :func:`self_intersections` as ``max_pairs``.
    area_tol : float
        A face is degenerate by area if ``A < area_tol * diag^2``.
    angle_tol : float
        A face is degenerate by angle if its smallest angle is below this (radians).

    Returns
    -------
    dict
        ``n_vertices`` (referenced), ``n_vertices_total``, ``n_faces``,
        ``closed``, ``boundary_edges``, ``boundary_loops``, ``edge_manifold``,
        ``non_manifold_edges``, ``vertex_manifold``, ``non_manifold_vertices``,
        ``oriented``, ``degenerate_faces_area``, ``degenerate_faces_angle``,
        ``self_intersections``, ``euler_characteristic``, ``components``,
        ``genus`` (``None`` unless closed, manifold and oriented), ``min_angle_deg``,
        ``quality_mean``, ``quality_min``, ``aspect_mean``, ``aspect_p95``,
        ``aspect_max``.

    Notes
    -----
    For a closed orientable surface with ``c`` components,
    ``chi = V - E + F = 2c - 2g``, so ``g = c - chi / 2``.
    """
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    n_total = len(V)
    used = np.unique(F) if len(F) else np.zeros(0, np.int64)
    E, cnt = edge_face_counts(F) if len(F) else (np.zeros((0, 2), np.int64), np.zeros(0, np.int64))
    be = boundary_edges(F) if len(F) else np.zeros((0, 2), np.int64)
    nmv = non_manifold_vertices(F, n_total) if len(F) else np.zeros(0, np.int64)
    oriented = bool(is_consistently_oriented(F)) if len(F) else True
    chi = euler_characteristic(F) if len(F) else 0
    if len(F):
        _, lab = connected_components(F, n_total)
        comps = int(len(np.unique(lab[used])))
    else:
        comps = 0
    diag = float(np.linalg.norm(V[used].max(0) - V[used].min(0))) if len(used) else 0.0
    qual = triangle_quality(V, F)
    deg_area = int(np.sum(qual["area"] < area_tol * diag * diag))
    deg_angle = int(np.sum(qual["min_angle"] < angle_tol))
    si = _find_self_intersections(V, F, max_pairs=self_intersection_limit) if self_intersections else None
    closed = len(be) == 0
    edge_manifold = bool(np.all(cnt <= 2))
    # boundary loop count via vertex-edge graph of boundary edges
    if len(be):
        from scipy.sparse import coo_matrix
        from scipy.sparse.csgraph import connected_components as cc

        bv, inv = np.unique(be, return_inverse=True)
        inv = inv.reshape(-1, 2)
        A = coo_matrix((np.ones(len(inv)), (inv[:, 0], inv[:, 1])), shape=(len(bv), len(bv)))
        n_loops = int(cc(A, directed=False)[0])
    else:
        n_loops = 0
    genus = None
    if closed and edge_manifold and oriented and len(nmv) == 0 and comps > 0:
        genus = int(comps - chi // 2)
    fin = np.isfinite(qual["aspect"])
    asp = qual["aspect"][fin] if fin.any() else np.array([np.inf])
    return {
        "n_vertices": int(len(used)),
        "n_vertices_total": int(n_total),
        "n_faces": int(len(F)),
        "closed": bool(closed),
        "boundary_edges": int(len(be)),
        "boundary_loops": n_loops,
        "edge_manifold": edge_manifold,
        "non_manifold_edges": int(np.sum(cnt > 2)),
        "vertex_manifold": bool(len(nmv) == 0),
        "non_manifold_vertices": int(len(nmv)),
        "oriented": oriented,
        "degenerate_faces_area": deg_area,
        "degenerate_faces_angle": deg_angle,
        "self_intersections": None if si is None else int(len(si)),
        "euler_characteristic": int(chi),
        "components": comps,
        "genus": genus,
        "min_angle_deg": float(np.degrees(qual["min_angle"].min())) if len(F) else None,
        "quality_mean": float(qual["q"].mean()) if len(F) else None,
        "quality_min": float(qual["q"].min()) if len(F) else None,
        "aspect_mean": float(asp.mean()),
        "aspect_p95": float(np.percentile(asp, 95)),
        "aspect_max": float(qual["aspect"].max()) if len(F) else None,
    }
