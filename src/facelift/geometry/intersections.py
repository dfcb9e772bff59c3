"""A triangle-triangle self-intersection finder (numba): which face pairs of a mesh really meet.

A check, not a repair: nothing here changes a mesh.  It is used after the
sewing stages (paper III-C) to prove that the result has no
self-intersections, and by the stages themselves to reject moves or
triangles that would create one.

libigl (2.6) has an exact finder, ``igl.predicates.find_self_intersections``
(AABB tree, exact predicates); this one is kept because it is about 2.4
times faster on the sewn meshes and has a *subset* mode (only pairs with a
face of a given set: the local re-check after a stage moved a few
vertices, which costs little more than the subset), which libigl's has not.
The tests use libigl's finder as the oracle.

Method: a uniform grid broadphase over face bounding boxes and Möller's
interval test (Möller 1997, "A fast triangle-triangle intersection test") as
narrowphase, with explicit rules for triangles that share a vertex or an
edge; every pair the narrowphase accepts is confirmed by the distance
between the two triangles, computed in a frame local to the pair (see
:func:`self_intersections`).
"""

from __future__ import annotations

import math
import os
from concurrent.futures import ThreadPoolExecutor

import numba as nb
import numpy as np

from facelift.geometry.topology import frozen, stable_argsort

__all__ = ["self_intersections", "box_grid", "NewIntersections", "undo_until_clean", "touching_eps", "faces_meeting_box",
           "pair_distance", "face_boxes"]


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
def _pair_rule(V, F, f, g, eps):
    """The narrowphase rules for faces ``f`` and ``g`` (Möller, shared vertex, shared edge), before confirmation."""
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
# confirmation: the distance between the two triangles, in a frame local to the pair


@nb.njit(cache=True, inline="always")
def _add(a, b):
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])


@nb.njit(cache=True, inline="always")
def _scale(a, s):
    return (a[0] * s, a[1] * s, a[2] * s)


@nb.njit(cache=True, error_model="numpy")
def _point_triangle_dist2(p, a, b, c):
    """Squared distance from point ``p`` to the closed triangle ``abc`` (Ericson, *Real-Time Collision Detection* 5.1.5)."""
    ab = _sub(b, a)
    ac = _sub(c, a)
    ap = _sub(p, a)
    d1 = _dot(ab, ap)
    d2 = _dot(ac, ap)
    if d1 <= 0.0 and d2 <= 0.0:
        x = a
    else:
        bp = _sub(p, b)
        d3 = _dot(ab, bp)
        d4 = _dot(ac, bp)
        vc = d1 * d4 - d3 * d2
        cp = _sub(p, c)
        d5 = _dot(ab, cp)
        d6 = _dot(ac, cp)
        vb = d5 * d2 - d1 * d6
        va = d3 * d6 - d5 * d4
        if d3 >= 0.0 and d4 <= d3:
            x = b
        elif vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
            x = _add(a, _scale(ab, d1 / (d1 - d3)))
        elif d6 >= 0.0 and d5 <= d6:
            x = c
        elif vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
            x = _add(a, _scale(ac, d2 / (d2 - d6)))
        elif va <= 0.0 and (d4 - d3) >= 0.0 and (d5 - d6) >= 0.0:
            x = _add(b, _scale(_sub(c, b), (d4 - d3) / ((d4 - d3) + (d5 - d6))))
        else:
            den = 1.0 / (va + vb + vc)
            x = _add(a, _add(_scale(ab, vb * den), _scale(ac, vc * den)))
    d = _sub(p, x)
    return _dot(d, d)


@nb.njit(cache=True, error_model="numpy")
def _segment_segment_dist2(p1, q1, p2, q2):
    """Squared distance between the segments ``p1 q1`` and ``p2 q2`` (Ericson 5.1.9)."""
    d1 = _sub(q1, p1)
    d2 = _sub(q2, p2)
    r = _sub(p1, p2)
    a = _dot(d1, d1)
    e = _dot(d2, d2)
    f = _dot(d2, r)
    if a == 0.0 and e == 0.0:
        return _dot(r, r)
    if a == 0.0:
        s = 0.0
        t = min(max(f / e, 0.0), 1.0)
    else:
        c = _dot(d1, r)
        if e == 0.0:
            t = 0.0
            s = min(max(-c / a, 0.0), 1.0)
        else:
            b = _dot(d1, d2)
            den = a * e - b * b
            s = min(max((b * f - c * e) / den, 0.0), 1.0) if den > 0.0 else 0.0
            t = (b * s + f) / e
            if t < 0.0:
                t = 0.0
                s = min(max(-c / a, 0.0), 1.0)
            elif t > 1.0:
                t = 1.0
                s = min(max((b - c) / a, 0.0), 1.0)
    x = _sub(_add(p1, _scale(d1, s)), _add(p2, _scale(d2, t)))
    return _dot(x, x)


@nb.njit(cache=True, error_model="numpy")
def _segment_triangle_dist2(p, q, a, b, c):
    """Squared distance between the segment ``pq`` and the closed triangle ``abc`` (0 where it pierces it)."""
    n = _cross(_sub(b, a), _sub(c, a))
    dp = _dot(n, _sub(p, a))
    dq = _dot(n, _sub(q, a))
    if ((dp <= 0.0 and dq >= 0.0) or (dp >= 0.0 and dq <= 0.0)) and dp != dq:
        x = _add(p, _scale(_sub(q, p), dp / (dp - dq)))
        s1 = _dot(_cross(_sub(b, a), _sub(x, a)), n)
        s2 = _dot(_cross(_sub(c, b), _sub(x, b)), n)
        s3 = _dot(_cross(_sub(a, c), _sub(x, c)), n)
        if s1 >= 0.0 and s2 >= 0.0 and s3 >= 0.0:
            return 0.0
    d = min(_point_triangle_dist2(p, a, b, c), _point_triangle_dist2(q, a, b, c))
    d = min(d, _segment_segment_dist2(p, q, a, b))
    d = min(d, _segment_segment_dist2(p, q, b, c))
    return min(d, _segment_segment_dist2(p, q, c, a))


@nb.njit(cache=True)
def _pair_distance(V, F, f, g):
    """How far apart faces ``f`` and ``g`` are, beyond what they share (0: they meet).

    No shared vertex: the distance between the two triangles (the least
    distance of an edge of one to the other triangle).  One shared vertex
    ``v``: the least distance of the edge opposite ``v`` in either triangle
    to the other triangle (two triangles meet beyond ``v`` iff one of those
    edges meets the other triangle).  Shared edge or all three vertices: 0
    (the rule of :func:`_shared_edge_overlap` is final).  Computed with the
    coordinates relative to the first vertex of ``f`` (a frame local to the
    pair), so that the rounding is that of the triangles' size, not of their
    distance from the origin.
    """
    o0 = V[F[f, 0], 0]
    o1 = V[F[f, 0], 1]
    o2 = V[F[f, 0], 2]
    A = (F[f, 0], F[f, 1], F[f, 2])
    B = (F[g, 0], F[g, 1], F[g, 2])
    P = (
        (V[A[0], 0] - o0, V[A[0], 1] - o1, V[A[0], 2] - o2),
        (V[A[1], 0] - o0, V[A[1], 1] - o1, V[A[1], 2] - o2),
        (V[A[2], 0] - o0, V[A[2], 1] - o1, V[A[2], 2] - o2),
    )
    Q = (
        (V[B[0], 0] - o0, V[B[0], 1] - o1, V[B[0], 2] - o2),
        (V[B[1], 0] - o0, V[B[1], 1] - o1, V[B[1], 2] - o2),
        (V[B[2], 0] - o0, V[B[2], 1] - o1, V[B[2], 2] - o2),
    )
    nshared = 0
    ia = -1
    ib = -1
    for i in range(3):
        for j in range(3):
            if A[i] == B[j]:
                nshared += 1
                ia = i
                ib = j
    if nshared >= 2:
        return 0.0
    if nshared == 1:
        d = min(_segment_triangle_dist2(P[(ia + 1) % 3], P[(ia + 2) % 3], Q[0], Q[1], Q[2]),
                _segment_triangle_dist2(Q[(ib + 1) % 3], Q[(ib + 2) % 3], P[0], P[1], P[2]))
        return math.sqrt(d)
    d = 1e300
    for i in range(3):
        d = min(d, _segment_triangle_dist2(P[i], P[(i + 1) % 3], Q[0], Q[1], Q[2]))
        d = min(d, _segment_triangle_dist2(Q[i], Q[(i + 1) % 3], P[0], P[1], P[2]))
    return math.sqrt(d)


#: ``pair_distance(V, F, f, g)`` (numba, callable from compiled code): :func:`_pair_distance`, for other checks.
pair_distance = _pair_distance


@nb.njit(cache=True)
def _pair_intersects(V, F, f, g, eps):
    """The narrowphase: faces ``f`` and ``g`` meet (touching within ``eps`` counts).

    The rules of :func:`_pair_rule`, each acceptance confirmed by
    :func:`_pair_distance` (at most ``eps``; a distance that is not a number,
    from a nearly degenerate triangle, confirms).  The rules decide on signed
    distances rounded to zero within ``eps``; for nearly coplanar triangles
    (a flat region after float32 rounding, or far from the origin) that can
    accept two triangles a whole triangle apart, which the distance refutes.
    """
    if not _pair_rule(V, F, f, g, eps):
        return False
    return not (_pair_distance(V, F, f, g) > eps)


# --------------------------------------------------------------------------
# broadphase (uniform grid over face bounding boxes) + narrowphase


@nb.njit(cache=True, nogil=True)
def _grid_pairs(V, F, lo, hi, low_cell, order, starts, counts, cell_ijk, subset, eps, max_out, stop, across):
    """Walk the grid cells; test every pair of faces sharing a cell, once (``across``: only pairs with one face
    in ``subset`` and one out).

    A pair is tested in the cell containing the low corner of the overlap of
    the two face boxes (``low_cell``: the cell of each face box's low corner),
    so no pair is tested twice.  ``max_out < 0``: keep
    every pair (the output grows); otherwise keep the first ``max_out``.
    """
    grow = max_out < 0
    out = np.empty((1024 if grow else max(max_out, 1), 2), np.int64)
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
                if across and subset[f] == subset[g]:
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
                # owner cell of this pair: floor((max(lo_f, lo_g) - cmin) / h), which is
                # max(low_cell_f, low_cell_g) as rounding and floor are monotonic
                if (
                    max(low_cell[f, 0], low_cell[g, 0]) != ci
                    or max(low_cell[f, 1], low_cell[g, 1]) != cj
                    or max(low_cell[f, 2], low_cell[g, 2]) != ck
                ):
                    continue
                if _pair_intersects(V, F, f, g, eps):
                    if grow and n_out == out.shape[0]:
                        bigger = np.empty((2 * n_out, 2), np.int64)
                        bigger[:n_out] = out
                        out = bigger
                    if grow or n_out < max_out:
                        out[n_out, 0] = min(f, g)
                        out[n_out, 1] = max(f, g)
                        n_out += 1
                    n_found += 1
                    if stop and n_out >= max_out:
                        return out[:n_out], n_found
    return out[:n_out], n_found


@nb.njit(cache=True, nogil=True)
def _grid_cells(lo, hi, cmin, h, eps):
    """Grid cells covered by face boxes ``lo, hi`` (m, 3), cell size ``h`` (doubled until <= 64 m cells).

    Returns ``h``, the cell keys ``(i d1 + j) d2 + k`` of every (face, cell)
    pair face by face (``cells``), the face of each (``face``), ``dims``
    and the cell of each box's low corner ``floor((lo - cmin) / h)`` (m, 3).
    """
    m = lo.shape[0]
    ilo = np.empty((m, 3), np.int64)
    ihi = np.empty((m, 3), np.int64)
    while True:
        total = 0
        for f in range(m):
            c = 1
            for k in range(3):
                a = np.int64(np.floor((lo[f, k] - eps - cmin[k]) / h))
                b = np.int64(np.floor((hi[f, k] + eps - cmin[k]) / h))
                ilo[f, k] = a
                ihi[f, k] = b
                c *= b - a + 1
            total += c
        if total <= 64 * m:
            break
        h *= 2.0
    dims = np.zeros(3, np.int64)
    for f in range(m):
        for k in range(3):
            dims[k] = max(dims[k], ihi[f, k] + 1)
    cells = np.empty(total, np.int64)
    face = np.empty(total, np.int64)
    r = 0
    for f in range(m):
        for i in range(ilo[f, 0], ihi[f, 0] + 1):
            for j in range(ilo[f, 1], ihi[f, 1] + 1):
                for k in range(ilo[f, 2], ihi[f, 2] + 1):
                    cells[r] = (i * dims[1] + j) * dims[2] + k
                    face[r] = f
                    r += 1
    low_cell = np.empty((m, 3), np.int64)
    for f in range(m):
        for k in range(3):
            low_cell[f, k] = np.int64(np.floor((lo[f, k] - cmin[k]) / h))
    return h, cells, face, dims, low_cell


@nb.njit(cache=True, nogil=True)
def _grid_groups(key, order, dims, subset):
    """Cells (runs of equal ``key``, sorted) holding at least two faces, and a face of ``subset`` if given.

    Returns ``starts``, ``counts`` and ``ijk`` (integer cell coordinates).
    """
    total = key.shape[0]
    use_subset = subset.shape[0] > 0
    starts = np.empty(total, np.int64)
    counts = np.empty(total, np.int64)
    ijk = np.empty((total, 3), np.int64)
    nc = 0
    p = 0
    while p < total:
        q = p + 1
        while q < total and key[q] == key[p]:
            q += 1
        hot = q - p >= 2
        if hot and use_subset:
            hot = False
            for t in range(p, q):
                if subset[order[t]]:
                    hot = True
                    break
        if hot:
            kk = key[p]
            starts[nc] = p
            counts[nc] = q - p
            ijk[nc, 0] = kk // (dims[1] * dims[2])
            ijk[nc, 1] = (kk // dims[2]) % dims[1]
            ijk[nc, 2] = kk % dims[2]
            nc += 1
        p = q
    return starts[:nc], counts[:nc], ijk[:nc]


@nb.njit(cache=True, nogil=True)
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


@nb.njit(cache=True, nogil=True)
def _boxes_extent(lo, hi):
    """Box around face boxes: ``(lo.min(axis=0), hi.max(axis=0))``, in one pass."""
    a = np.full(3, np.inf)
    b = np.full(3, -np.inf)
    for f in range(lo.shape[0]):
        for k in range(3):
            if lo[f, k] < a[k]:
                a[k] = lo[f, k]
            if hi[f, k] > b[k]:
                b[k] = hi[f, k]
    return a, b


@nb.njit(cache=True, nogil=True)
def _extent_and_subset_box(V, F, subset):
    """``(a, b, slo, shi)``: the box around every face and the box around the ``subset`` faces, in one pass.

    The same numbers as :func:`_boxes_extent` of :func:`_face_boxes` (all rows, and the subset's), without
    the ``(m, 3)`` box arrays.
    """
    a = np.full(3, np.inf)
    b = np.full(3, -np.inf)
    slo = np.full(3, np.inf)
    shi = np.full(3, -np.inf)
    for f in range(F.shape[0]):
        p = F[f, 0]
        q = F[f, 1]
        r = F[f, 2]
        for k in range(3):
            x = V[p, k]
            y = V[q, k]
            z = V[r, k]
            lo = min(x, min(y, z))
            hi = max(x, max(y, z))
            if lo < a[k]:
                a[k] = lo
            if hi > b[k]:
                b[k] = hi
            if subset[f]:
                if lo < slo[k]:
                    slo[k] = lo
                if hi > shi[k]:
                    shi[k] = hi
    return a, b, slo, shi


@nb.njit(cache=True, nogil=True)
def _faces_meeting_box(V, F, blo, bhi):
    """(m,) bool: the box of face ``f`` meets ``[blo, bhi]`` (closed): :func:`_boxes_meet` of :func:`_face_boxes`, in one pass."""
    m = F.shape[0]
    out = np.empty(m, np.bool_)
    for f in range(m):
        p = F[f, 0]
        q = F[f, 1]
        r = F[f, 2]
        ok = True
        for k in range(3):
            x = V[p, k]
            y = V[q, k]
            z = V[r, k]
            if not (max(x, max(y, z)) >= blo[k] and min(x, min(y, z)) <= bhi[k]):
                ok = False
                break
        out[f] = ok
    return out


@nb.njit(cache=True, nogil=True)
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


def self_intersections(V, F, *, max_pairs=None, faces=None, eps=None, across: bool = False) -> np.ndarray:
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
        the bounding-box diagonal, but at least 64 units in the last place of
        the largest coordinate (a mesh far from the origin).
    across : bool
        With ``faces``: only the pairs of a face in the set and one out of it
        (two parts of one mesh against each other, e.g. the body against the
        mask: the pairs within either part are not tested).  The same pairs as
        ``faces`` gives, less those within the set (each pair is tested by the
        same rule whichever faces enter the grid).

    Returns
    -------
    pairs : (k, 2) int64
        ``pairs[:, 0] < pairs[:, 1]``, sorted.

    Notes
    -----
    Broadphase: a uniform grid whose cell is the median face-box extent;
    each pair is tested once, in the cell holding the low corner of the
    overlap of the two boxes.  With ``faces``, only the faces whose boxes
    meet the box around the subset enter the grid, and only the cells
    holding a subset face are walked (a local re-check costs little more
    than the subset).  Large meshes without ``max_pairs`` are walked in two
    threads (the compiled kernel releases the GIL); the pairs are the same.
    Narrowphase (Möller 1997): triangle ``T2`` is
    rejected if its signed distances ``d_i = n_1 . (q_i - p_0)`` to the plane
    of ``T1`` share a strict sign (and vice versa); otherwise both triangles'
    intervals on the line ``D = n_1 x n_2`` are compared; coplanar pairs use
    2D edge-crossing and containment tests.  Touching counts as intersecting.
    Every pair these rules accept is confirmed by the distance between the
    two triangles (for triangles sharing a vertex, of the edge opposite it in
    either one to the other), at most ``eps``, computed with coordinates
    relative to a vertex of the pair: the rules round small signed
    distances to zero one vertex at a time, which for nearly coplanar
    triangles (a flat region rounded to float32, or a mesh far from the
    origin) can accept pairs a whole triangle apart.

    Triangles sharing one vertex ``v`` intersect only if they meet beyond
    ``v``: the segments ``T1 ∩ P2`` and ``T2 ∩ P1`` (both start at ``v``)
    point the same way, or, when coplanar, their wedges at ``v`` overlap.
    Triangles sharing an edge intersect only if folded flat onto each other
    (their third vertices on the same side, dihedral angle 0).  A face
    repeated with the same three vertices always intersects its copy.
    Degenerate (zero-area) faces are never reported here: see
    :func:`mesh_checks`.
    """
    V = frozen(np.ascontiguousarray(V, dtype=np.float64))
    F = frozen(np.ascontiguousarray(F, dtype=np.int64))
    m = len(F)
    if across and faces is None:
        raise ValueError("self_intersections: across=True needs faces (the set whose pairs with the rest are wanted)")
    if m < 2:
        return np.zeros((0, 2), np.int64)
    if faces is None:
        lo, hi = _face_boxes(V, F)
        a, b = _boxes_extent(lo, hi)
        diag, eps = _diag_eps(a, b, eps)
        return _grid_self_intersections(V, F, lo, hi, diag, eps, None, max_pairs)
    sel = np.asarray(faces)
    if sel.dtype == bool:
        subset = np.ascontiguousarray(sel, dtype=np.bool_)
    else:
        subset = np.zeros(m, dtype=np.bool_)
        subset[sel.astype(np.int64)] = True
    if not subset.any():
        return np.zeros((0, 2), np.int64)
    # local check: only faces whose boxes meet the subset's box can pair with it; two passes over the
    # faces without box arrays, then boxes for those faces only (a re-check costs about the subset)
    a, b, slo, shi = _extent_and_subset_box(V, F, subset)
    diag, eps = _diag_eps(a, b, eps)
    near = _faces_meeting_box(V, F, slo - eps, shi + eps)
    k = int(near.sum())
    if k >= 0.7 * m:
        lo, hi = _face_boxes(V, F)
        return _grid_self_intersections(V, F, lo, hi, diag, eps, subset, max_pairs, across)
    if k < 2:
        return np.zeros((0, 2), np.int64)
    idx = np.flatnonzero(near)
    Fi = frozen(F[idx])
    loi, hii = _face_boxes(V, Fi)
    a, b = _boxes_extent(loi, hii)
    diag_i = float(np.linalg.norm(b - a))
    sub = _grid_self_intersections(V, Fi, loi, hii, diag_i, float(eps), subset[idx], max_pairs, across)
    # idx increases, so the pairs stay ordered (row-wise and lexicographically)
    return idx[sub]


def touching_eps(V, F) -> float:
    """The default touching distance :func:`self_intersections` uses for the mesh ``(V, F)``.

    Passed back as ``eps`` to a test of a part of the mesh (its faces near the
    changes), it gives the pairs the whole mesh would: the default ``eps``
    follows the box around every face, which a part does not see.
    """
    V = frozen(np.ascontiguousarray(V, dtype=np.float64))
    F = frozen(np.ascontiguousarray(F, dtype=np.int64))
    if len(F) == 0:
        return _diag_eps(np.zeros(3), np.zeros(3), None)[1]
    a, b, _, _ = _extent_and_subset_box(V, F, np.zeros(len(F), np.bool_))
    return _diag_eps(a, b, None)[1]


def extent_eps(a, b) -> float:
    """The default touching distance of a mesh whose faces' box is ``[a, b]`` (see :func:`touching_eps`)."""
    return _diag_eps(np.asarray(a, float), np.asarray(b, float), None)[1]


def faces_meeting_box(V, F, lo, hi, *, V2=None) -> np.ndarray:
    """(m,) bool: faces whose box meets the closed box ``[lo, hi]``.

    With ``V2`` (same shape as ``V``), a face's box is that of its corners at
    both ``V`` and ``V2``: it holds the face at every position ``V + s (V2 - V)``,
    ``0 <= s <= 1`` per vertex (a move scaled down vertex by vertex).  One
    compiled pass, no ``(m, 3, 3)`` copy.
    """
    V = frozen(np.ascontiguousarray(V, dtype=np.float64))
    F = frozen(np.ascontiguousarray(F, dtype=np.int64))
    lo = np.asarray(lo, dtype=np.float64)
    hi = np.asarray(hi, dtype=np.float64)
    if V2 is None:
        return _faces_meeting_box(V, F, lo, hi)
    V2 = np.ascontiguousarray(V2, dtype=np.float64)
    low_ok = _faces_meeting_box(frozen(np.minimum(V, V2)), F, np.full(3, -np.inf), hi)  # min corner <= hi
    return low_ok & _faces_meeting_box(frozen(np.maximum(V, V2)), F, lo, np.full(3, np.inf))  # max corner >= lo


def face_boxes(V, F) -> tuple[np.ndarray, np.ndarray]:
    """``(lo, hi)`` (m, 3): the box of every face, ``V[F].min(axis=1)`` and ``V[F].max(axis=1)`` (the same numbers),
    in one compiled pass without the ``(m, 3, 3)`` copy."""
    return _face_boxes(frozen(np.ascontiguousarray(V, dtype=np.float64)),
                       frozen(np.ascontiguousarray(F, dtype=np.int64)))


def _diag_eps(a, b, eps):
    """The diagonal of the box ``[a, b]`` and the touching distance (``eps``, or its default; see :func:`self_intersections`)."""
    diag = float(np.linalg.norm(b - a))
    if eps is None:
        # relative to the mesh's size, and never below the rounding of its coordinates
        eps = max(1e-9 * diag, 64.0 * float(np.spacing(max(np.abs(a).max(), np.abs(b).max()))), 1e-300)
    return diag, float(eps)


#: Meshes with at least this many faces (in the tested part) are tested in threads, without ``max_pairs``.
_THREADED_FACES = 20000
_N_THREADS = min(2, os.cpu_count() or 1)


def box_grid(lo, hi, eps, subset=None):
    """The uniform grid of :func:`self_intersections`' broadphase over boxes ``lo, hi`` (m, 3) grown by ``eps``.

    Returns ``(low_cell, order, starts, counts, ijk)``: the cell of each box's
    low corner, the boxes cell by cell (increasing within a cell), and the
    cells holding two boxes or more (and one of ``subset``, if given): their
    runs in ``order`` and integer coordinates.  Two boxes that meet within
    ``eps`` share the cell of the low corner of their overlap,
    ``max(low_cell_f, low_cell_g)``: a pair is tested there, once.
    """
    lo = np.ascontiguousarray(lo, dtype=np.float64)
    hi = np.ascontiguousarray(hi, dtype=np.float64)
    ext = (hi - lo).max(axis=1)
    h = float(np.median(ext))
    cmin = _boxes_extent(lo, hi)[0] - eps
    if not h > 0:
        h = max(float(np.linalg.norm(_boxes_extent(lo, hi)[1] - cmin)), 1.0) * 1e-3
    subset_arg = np.zeros(0, dtype=np.bool_) if subset is None else np.ascontiguousarray(subset, dtype=np.bool_)
    h, cells, face, dims, low_cell = _grid_cells(lo, hi, cmin, h, float(eps))
    n_cells = int(np.prod(dims))
    if subset is not None and len(cells) and n_cells <= 16 * len(cells):  # entries in cells of the subset only
        mark = np.zeros(n_cells, bool)
        mark[cells[subset_arg[face]]] = True
        keep = mark[cells]
        cells, face = cells[keep], face[keep]
    o = _cell_argsort(cells, n_cells)
    order = face[o]
    starts, counts, ijk = _grid_groups(cells[o], order, dims, subset_arg)
    return low_cell, order, starts, counts, ijk


@nb.njit(cache=True, nogil=True)
def _counting_argsort(key, n_keys):  # pragma: no cover - compiled
    """``np.argsort(key, kind="stable")`` of keys in ``[0, n_keys)`` by counting (one pass to count, one to place)."""
    start = np.zeros(n_keys + 1, np.int64)
    for i in range(key.shape[0]):
        start[key[i] + 1] += 1
    for c in range(n_keys):
        start[c + 1] += start[c]
    out = np.empty(key.shape[0], np.int64)
    for i in range(key.shape[0]):
        c = key[i]
        out[start[c]] = i
        start[c] += 1
    return out


def _cell_argsort(cells, n_cells) -> np.ndarray:
    """The stable order of the grid entries by cell key (``stable_argsort``; the same permutation): by counting
    when the grid has no more cells than 4 entries each (the head's grids: about one entry a cell), else by sorting."""
    if len(cells) and n_cells <= 4 * len(cells):
        return _counting_argsort(frozen(np.ascontiguousarray(cells, dtype=np.int64)), int(n_cells))
    return stable_argsort(cells, n_cells - 1)


def _grid_self_intersections(V, F, lo, hi, diag, eps, subset, max_pairs, across=False):
    """The grid broadphase and narrowphase of :func:`self_intersections` on face boxes ``lo, hi`` (m, 3)
    (``across``: only the pairs with one face in ``subset`` and one out)."""
    m = len(F)
    ext = (hi - lo).max(axis=1)
    h = float(np.median(ext))
    if not h > 0:
        h = max(diag, 1.0) * 1e-3
    # cells in increasing key order, faces in increasing index within a cell
    # (h grows if huge faces would cover too many cells)
    cmin = _boxes_extent(lo, hi)[0] - eps
    subset_arg = np.zeros(0, dtype=np.bool_) if subset is None else np.ascontiguousarray(subset, dtype=np.bool_)
    h, cells, face, dims, low_cell = _grid_cells(lo, hi, cmin, h, float(eps))
    if subset is not None and len(cells):
        # only the cells holding a subset face are walked (_grid_groups): the other entries need no sort
        n_cells = int(np.prod(dims))
        if n_cells <= 16 * len(cells):  # a table of the grid's cells
            mark = np.zeros(n_cells, bool)
            mark[cells[subset_arg[face]]] = True
            keep = mark[cells]
        else:
            sc = np.unique(cells[subset_arg[face]])
            keep = sc[np.minimum(np.searchsorted(sc, cells), max(len(sc) - 1, 0))] == cells if len(sc) else None
        if keep is None or not keep.any():
            return np.zeros((0, 2), np.int64)
        cells, face = cells[keep], face[keep]  # still face by face: faces stay increasing within a cell
    o = _cell_argsort(cells, int(np.prod(dims)))  # faces are in increasing order within a cell
    order = face[o]
    starts, counts, ijk = _grid_groups(cells[o], order, dims, subset_arg)
    if len(starts) == 0:
        return np.zeros((0, 2), np.int64)
    if max_pairs is None and len(F) >= _THREADED_FACES and _N_THREADS > 1:
        # the cells split into runs of about equal work, tested in threads (the kernel releases the GIL)
        work = np.cumsum(counts * (counts - 1))
        cuts = np.searchsorted(work, work[-1] * np.arange(1, _N_THREADS) / _N_THREADS)
        bounds = np.concatenate([[0], cuts, [len(starts)]])

        def part(i):
            a, b = bounds[i], bounds[i + 1]
            return _grid_pairs(V, F, lo, hi, low_cell, order, starts[a:b], counts[a:b], ijk[a:b], subset_arg,
                               float(eps), -1, False, across)[0]

        with ThreadPoolExecutor(_N_THREADS) as ex:
            out = np.concatenate(list(ex.map(part, range(_N_THREADS))))
    else:
        out, _ = _grid_pairs(V, F, lo, hi, low_cell, order, starts, counts, ijk, subset_arg, float(eps),
                             -1 if max_pairs is None else int(max_pairs), max_pairs is not None, across)
    if len(out) == 0:
        return np.zeros((0, 2), np.int64)
    pk = np.unique(out[:, 0] * np.int64(m) + out[:, 1])
    return np.stack([pk // m, pk % m], axis=1).astype(np.int64)


# --------------------------------------------------------------------------
# undoing the changes that make new intersections


class NewIntersections:
    """The self-intersections a change of a mesh creates, not counting those the mesh had before.

    Parameters
    ----------
    V, F : the mesh before the change (``None``: it had no pairs to ignore,
        e.g. when only new faces are tested).
    faces : (m,) bool or (k,) int, optional
        The faces of ``F`` that the change can touch: only the pairs among
        them are looked up, once, on first need.
    """

    def __init__(self, V=None, F=None, faces=None):
        self._mesh = None if V is None else (V, F, faces)
        self._before = None if V is not None else set()

    @property
    def before(self) -> set:
        """Pairs ``(f, g)`` (rows of the unchanged ``F``) that intersected before the change."""
        if self._before is None:
            V, F, faces = self._mesh
            self._before = {tuple(p) for p in self_intersections(V, F, faces=faces).tolist()}
        return self._before

    def pairs(self, V, F, *, faces=None, origin=None) -> np.ndarray:
        """Intersecting pairs ``(k, 2)`` of the changed mesh ``(V, F)`` (its numbering) that are new.

        ``faces``: test only pairs with a face in this set (see
        :func:`self_intersections`).  ``origin[i]``: the row of the unchanged
        ``F`` that row ``i`` of the changed one was (increasing; default: the
        same row); rows past the unchanged mesh are new faces.
        """
        pairs = self_intersections(V, F, faces=faces)
        if len(pairs) == 0:
            return pairs
        before = self.before
        if not before:
            return pairs
        org = np.arange(len(F)) if origin is None else np.asarray(origin)
        old = np.array([(int(org[a]), int(org[b])) in before for a, b in pairs.tolist()], bool)
        return pairs[~old]


def undo_until_clean(check, undo, *, max_rounds: int) -> bool:
    """The loop "make the changes; take back those that broke something; try again".

    The sewing stages change a mesh (move vertices, merge them, add bridge
    triangles) and must not create intersections; this is their one retry loop.

    Parameters
    ----------
    check : callable ``(round) -> blamed``
        Make round ``round``'s changes and say what they broke (e.g. the new
        pairs of a :class:`NewIntersections`); empty means clean.
    undo : callable ``(blamed, round) -> bool``
        Take back (part of) the changes blamed; ``False`` when nothing is
        left to take back (the loop stops).
    max_rounds : int
        At most this many calls of ``check``.

    Returns
    -------
    clean : bool
        True if a round's changes broke nothing; False if ``undo`` gave up or
        every round broke something (the last ``undo`` is then not checked).
    """
    for r in range(max_rounds):
        blamed = check(r)
        if len(blamed) == 0:
            return True
        if not undo(blamed, r):
            return False
    return False
