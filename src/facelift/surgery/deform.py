"""Ways to reshape the template's mask onto the person.

The paper's way is the pyramid transform (:mod:`facelift.surgery.pyramids`, paper
III-B).  The alternatives here are what a user could otherwise reach for; the
pipeline runs them through the *same* surgery (same mask, same cut, bridge,
shore adaptation and hole filling) so that only the deformation differs
(the benchmark against the alternatives, ``benchmarks/bench_accuracy.py``):

``pyramids``  paper III-B: per-pyramid coordinates (u, v, delta) re-evaluated
              with the person's CPs and barycenter.
``tps``       a thin-plate-spline warp of the template through the same CPs
              and barycenter (``scipy.interpolate.RBFInterpolator``): smooth,
              exact at the CPs, no notion of pyramids.
``nricp``     the template first warped by ``tps``, then registered onto the
              low-resolution body with non-rigid ICP (Amberg et al. 2007,
              ``trimesh.registration.nricp_amberg``) with the CPs as
              landmarks: it follows the visual hull, eye sockets and all.

All functions are pure: ``(P (n, 3), ...) -> P' (n, 3)``.
"""

from __future__ import annotations

import igl
import numpy as np
import scipy.sparse as sp
import trimesh
from scipy.interpolate import RBFInterpolator
from scipy.sparse.csgraph import dijkstra
from scipy.spatial import cKDTree
from trimesh.registration import nricp_amberg

from facelift.errors import SurgeryError
from facelift.geometry.topology import boundary_loops, unique_edges
from facelift.surgery.pyramids import transform_points

__all__ = ["DEFORMERS", "SEAMS", "pyramid_warp", "pyramids_hull_warp", "hull_offset_from_cps", "tps_warp", "nricp_warp",
           "seam_pull", "seam_pullable", "polyline_closest"]

DEFORMERS = ("pyramids_hull", "pyramids", "tps", "nricp")

#: how the external CPs meet the body: ``snap`` (paper III-B: the CPs onto the body's closest point)
#: or ``pull`` (the body's seam band onto the measured CPs, :func:`seam_pull`)
SEAMS = ("pull", "snap")


def pyramid_warp(P, B, bases, B_new, bases_new):
    """The paper's pyramid transform (III-B, Fig. 3), continued to the points the cones miss.

    A point inside a pyramid of ``(B, bases)`` keeps its pyramid coordinates
    ``(u, v, delta)``, re-evaluated with ``(B_new, bases_new)``.  A point
    outside every cone but in front of ``B`` for some base (a mask pocket,
    e.g. the back of a mouth cavity) is not in the paper: here it follows the
    linear map of the nearest cone, continued beyond its sides
    (``extend=True`` of :func:`facelift.surgery.pyramids.pyramid_coordinates`).

    Returns
    -------
    P_new : (n, 3) float
    attached : (n,) bool
        Whether each point was given a pyramid; False only for points behind
        ``B`` for every base (or on it), which are returned unchanged.
    """
    return transform_points(P, B, bases, B_new, bases_new, extend=True)


def tps_warp(P, src, dst, *, smoothing: float = 0.0):
    """Thin-plate-spline warp ``f`` with ``f(src_i) = dst_i``, applied to ``P``.

    Parameters
    ----------
    P : (n, 3) points to move
    src, dst : (c, 3) corresponding control points (c >= 4, not coplanar)

    Notes
    -----
    ``f(x) = A x + b + sum_i w_i phi(|x - src_i|)`` with the polyharmonic
    kernel ``phi(r) = r^2 log r`` and an affine part, minimising bending
    energy (Bookstein 1989).  ``RBFInterpolator`` solves for ``w, A, b``.
    """
    src = np.asarray(src, float)
    dst = np.asarray(dst, float)
    if len(src) < 4:
        raise SurgeryError(f"tps warp needs at least 4 control points, got {len(src)}")
    rbf = RBFInterpolator(src, dst - src, kernel="thin_plate_spline", smoothing=smoothing, degree=1)
    P = np.asarray(P, float)
    return P + rbf(P)


def nricp_warp(V, F, src, dst, cp_vertex, target_V, target_F, *, steps=None):
    """TPS warp, then non-rigid ICP of the mask onto the body with CP landmarks.

    Parameters
    ----------
    V, F : the template mask (vertices to move and its faces; F indexes V)
    src, dst : (c, 3) CP correspondences for the initial TPS warp
    cp_vertex : (c,) vertex of each CP in ``V`` (landmarks)
    target_V, target_F : the body's head region to register onto

    Notes
    -----
    Amberg et al., *Optimal Step Nonrigid ICP Algorithms for Surface
    Registration*, CVPR 2007: per-vertex affine transforms, stiffness
    ``ws`` decreasing over steps, landmark weight ``wl``.
    """
    V0 = tps_warp(V, src, dst)
    src_mesh = trimesh.Trimesh(V0, F, process=False, validate=False)
    tgt = trimesh.Trimesh(target_V, target_F, process=False, validate=False)
    if steps is None:
        # (ws stiffness, wl landmarks, wn normals, max_iter): stiff to flexible
        steps = [[0.02, 10, 0.5, 10], [0.007, 5, 0.5, 10], [0.002, 2.5, 0.5, 10]]
    diag = float(np.linalg.norm(V0.max(0) - V0.min(0)))
    out = nricp_amberg(src_mesh, tgt, source_landmarks=np.asarray(cp_vertex, np.int64),
                       target_positions=np.asarray(dst, float)[:len(cp_vertex)], steps=steps,
                       distance_threshold=0.1 * diag)
    return np.asarray(out, float)


def _smoothstep(x):
    """``3 x^2 - 2 x^3`` on ``[0, 1]`` (clipped): 0 at 0, 1 at 1, flat at both ends."""
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def _outer_band_distance(P, F):
    """(n,) shortest edge-path length from each vertex of (P, F) to its longest boundary loop."""
    loops = boundary_loops(F)
    if not loops:
        return np.full(len(P), np.inf)
    outer = max(loops, key=len)
    E, _ = unique_edges(F)
    w = np.linalg.norm(P[E[:, 0]] - P[E[:, 1]], axis=1)
    G = sp.coo_matrix((np.concatenate([w, w]), (np.concatenate([E[:, 0], E[:, 1]]), np.concatenate([E[:, 1], E[:, 0]]))),
                      shape=(len(P), len(P))).tocsr()
    return dijkstra(G, indices=np.asarray(outer), min_only=True)


def pyramids_hull_warp(V, F, B, bases, B_new, bases_new, body_V, body_F, *, body_faces=None, offset="auto",
                       clamp=True, band=0.0, cp_falloff=0.04):
    """Paper III-B pyramids, then the visual-hull constraint: no part of the face outside the hull.

    An improvement of ours (not in the paper).  A visual hull contains the
    person: every silhouette cone contains the body, so their intersection
    does (up to the carving's own tolerance).  The pyramids carry the
    template's generic shape between the CPs; where that shape sticks out of
    the hull (fuller cheeks, a wider jaw or forehead than the person's) it
    is certainly wrong, while inside the hull it may be right (the hull
    cannot see concavities: eye sockets, the sides of the nose, the mouth).
    So the mask is pulled *inwards only*, onto the hull, where it lies
    outside it; the CPs, measured in the photographs, keep their positions.

    Parameters
    ----------
    V : (n, 3) float
        Template mask vertices (the template's frame).
    F : (m, 3) int
        Mask faces indexing ``V`` (used only when ``band > 0``).
    B, bases : (3,), (k, 3, 3) float
        Template barycenter and pyramid bases (as :func:`pyramid_warp`).
    B_new, bases_new : (3,), (k, 3, 3) float
        The person's barycenter and bases (snapped CPs).
    body_V, body_F : (N, 3) float, (M, 3) int
        The (refined) visual-hull body, closed and outward oriented.
    body_faces : (M,) bool, optional
        Faces to project onto (the head region); default all.
    offset : float or "auto"
        How far the hull is known to lie outside the true surface (metres;
        conservative carving, e.g. a quarter voxel).  Points less than
        ``offset`` inside the hull are moved to depth ``offset``.  0: onto
        the hull surface itself (no assumption about the carving).
        ``"auto"`` (default): estimated from the CPs (see Notes); on synthetic
        captures it finds the carving's quarter voxel within about 0.3 mm
        for voxels of 5 to 15 mm.
    clamp : bool
        Apply the inward-only hull constraint (the method).  False leaves
        only the band pull (for comparison).
    band : float
        Width of an outer band of the mask, as a fraction of the mask's
        bounding-box diagonal, pulled onto the hull in *both* directions
        with a weight falling smoothly from 1 at the mask border to 0 at
        ``band``; 0 (default) disables it.  Measured not to help on
        synthetic captures (``benchmarks/README.md``).
    cp_falloff : float
        Radius, as a fraction of the mask diagonal, over which the
        correction fades to zero at every CP (the CPs are measured; a CP
        triangulated a millimetre outside the hull must not get a dimple
        around it).

    Returns
    -------
    P_new : (n, 3) float

    Raises
    ------
    SurgeryError
        A mask vertex lies behind the barycenter (as for ``pyramids``).

    Notes
    -----
    With ``P`` the pyramid transform of a vertex (paper III-B, Fig. 3),
    ``c(P)`` its closest point on the hull, ``n`` the hull's outward
    (pseudo)normal there, ``s(P) = (P - c) . n`` the signed distance
    (positive outside) and ``S(x) = 3x^2 - 2x^3``::

        D_clamp = [s > -offset] (c - offset n - P)          (inward only)
        w_band  = S(1 - g(P) / (band * diag))               (g: path length to the mask border)
        D       = S(d_cp / (cp_falloff * diag)) (w_band (c - P) + (1 - w_band) D_clamp)
        P'      = P + D

    ``D`` is continuous (``D_clamp`` vanishes where ``s = -offset``), zero at
    every CP, and zero wherever the pyramids already put the face inside
    the hull (deeper than ``offset``).

    ``offset="auto"``: the first quartile of the depths ``max(0, -s)`` of the
    CPs that are not on the hull (the snapped external CPs are).  About a
    quarter of the internal CPs are convex points the silhouettes graze
    (nose tip, lips, chin, brows, cheekbones), where the hull is as tight as
    its carving allows, so their depth measures how much too big it is.
    It is capped at 3 % of the mask diagonal (about 7 mm on a face).
    """
    P, inside = transform_points(V, B, bases, B_new, bases_new, extend=True)  # = pyramid_warp
    if not inside.all():
        raise SurgeryError(f"{int((~inside).sum())} mask vertices lie behind the barycenter")
    body_V = np.ascontiguousarray(body_V, dtype=np.float64)
    body_F = np.asarray(body_F, dtype=np.int64)
    if body_faces is not None:
        body_F = body_F[np.asarray(body_faces, dtype=bool)]
    if len(body_F) == 0:
        raise SurgeryError("pyramids_hull: no body face to project onto")
    S, _, C, N = igl.signed_distance(np.ascontiguousarray(P), body_V, np.ascontiguousarray(body_F),
                                     sign_type=igl.SIGNED_DISTANCE_TYPE_PSEUDONORMAL)
    N = N / np.maximum(np.linalg.norm(N, axis=1, keepdims=True), 1e-300)
    diag = float(np.linalg.norm(P.max(0) - P.min(0)))
    cps = np.unique(np.asarray(bases_new, dtype=np.float64).reshape(-1, 3), axis=0)
    if isinstance(offset, str):
        if offset != "auto":
            raise ValueError(f"offset must be a length or 'auto', got {offset!r}")
        offset = min(hull_offset_from_cps(cps, body_V, body_F, tol=1e-6 * diag), 0.03 * diag)
    D = np.zeros_like(P)
    if clamp:
        move = S > -offset
        D[move] = C[move] - offset * N[move] - P[move]
    if band > 0:
        g = _outer_band_distance(P, np.asarray(F, dtype=np.int64))
        wb = _smoothstep(1.0 - g / (band * diag))[:, None]
        D = wb * (C - P) + (1.0 - wb) * D
    if cp_falloff > 0:
        d_cp, _ = cKDTree(cps).query(P)
        D *= _smoothstep(d_cp / (cp_falloff * diag))[:, None]
    return P + D


def hull_offset_from_cps(cps, body_V, body_F, *, tol):
    """How much too big the hull is, estimated from CPs: the first quartile of their depths inside it.

    Parameters
    ----------
    cps : (c, 3) float
        CP positions (snapped external CPs lie on the hull and are ignored).
    body_V, body_F : the hull (closed, outward oriented; a head region will do)
    tol : float
        CPs closer than this to the hull count as snapped.

    Returns
    -------
    float, metres (0 if no CP is off the hull)
    """
    S, _, _, _ = igl.signed_distance(np.ascontiguousarray(cps, dtype=np.float64),
                                     np.ascontiguousarray(body_V, dtype=np.float64),
                                     np.ascontiguousarray(body_F, dtype=np.int64),
                                     sign_type=igl.SIGNED_DISTANCE_TYPE_PSEUDONORMAL)
    off = np.abs(S) > tol
    if not off.any():
        return 0.0
    return float(np.percentile(np.maximum(-S[off], 0.0), 25))


def polyline_closest(P, Q):
    """Closest point of a closed polyline to each point: ``(distance (n,), segment (n,), t (n,))``.

    Parameters
    ----------
    P : (n, 3) float
        Query points.
    Q : (k, 3) float
        Polyline corners, in order; segment ``j`` runs from ``Q[j]`` to
        ``Q[(j + 1) % k]`` (closed).

    Returns
    -------
    dist : (n,) float
    seg : (n,) int64, the nearest segment
    t : (n,) float in [0, 1], the position along it (0 at ``Q[seg]``)
    """
    P = np.asarray(P, dtype=np.float64)
    A = np.asarray(Q, dtype=np.float64)
    Bq = np.roll(A, -1, axis=0)
    AB = Bq - A  # (k, 3)
    L2 = np.maximum(np.einsum("kj,kj->k", AB, AB), 1e-300)
    t = np.clip(np.einsum("nkj,kj->nk", P[:, None, :] - A[None], AB) / L2, 0.0, 1.0)  # (n, k)
    C = A[None] + t[..., None] * AB[None]
    d2 = np.einsum("nkj,nkj->nk", P[:, None, :] - C, P[:, None, :] - C)
    seg = np.argmin(d2, axis=1)
    rows = np.arange(len(P))
    return np.sqrt(d2[rows, seg]), seg.astype(np.int64), t[rows, seg]


def seam_pull(V, region, cp_on_body, cp_measured, *, radius):
    """The body's band along the seam moved so that it passes through the measured external CPs.

    An improvement of ours (not in the paper).  The paper (III-B) snaps the
    external CPs onto the closest point of the body "to favor an eventual
    continuity between the mask and the original mesh".  On a visual hull
    that throws the measurement away where the hull is worst: the hull spans
    the concavity in front of the ear and under the jaw, and the snapped CPs
    land 3 to 10 mm from the true skin (tragus, ear lobe; median over 9
    captures, ``benchmarks/results/accuracy.md``), while the same CPs
    triangulated, or placed on their ray, are 0.5 to 3 mm off.  So the
    continuity is kept the other way round: the CPs keep their measured
    positions and the body around the seam is moved to meet them, by a
    displacement interpolated along the seam and fading smoothly away from it.

    Parameters
    ----------
    V : (n, 3) float
        Body vertices (the refined body).
    region : (n,) bool
        Vertices allowed to move (the head's); the others are returned unchanged.
    cp_on_body : (k, 3) float
        The external CPs snapped onto the body (its closest points), in seam
        (loop) order: the polyline the body's seam follows.
    cp_measured : (k, 3) float
        The same CPs where they were measured (triangulated or placed on their ray).
    radius : float
        Width of the band (metres): the displacement fades from full on the
        seam to zero at this distance from it.

    Returns
    -------
    V_new : (n, 3) float

    Notes
    -----
    With the seam polyline ``Q_j`` (snapped CPs), per-CP displacements
    ``d_j = X_j - Q_j``, a vertex's closest seam point on segment ``j`` at
    parameter ``t`` and distance ``r``, and ``S(x) = 3x^2 - 2x^3``::

        D(P) = S(1 - r / radius) ((1 - t) d_j + t d_{j+1})
        P'   = P + D(P)

    ``D`` is continuous (the nearest-segment switch happens where two
    segments are equidistant, and at a shared corner both give ``d_j``),
    equals ``d_j`` at each snapped CP, so the body passes through ``X_j``
    there, and vanishes beyond ``radius``.
    """
    V = np.asarray(V, dtype=np.float64)
    Q = np.asarray(cp_on_body, dtype=np.float64)
    X = np.asarray(cp_measured, dtype=np.float64)
    if Q.shape != X.shape or Q.ndim != 2 or Q.shape[1] != 3 or len(Q) < 2:
        raise ValueError(f"cp_on_body {Q.shape} and cp_measured {X.shape} must both be (k >= 2, 3)")
    if not radius > 0:
        raise ValueError(f"radius must be positive, got {radius!r}")
    out = V.copy()
    idx = np.flatnonzero(np.asarray(region, dtype=bool))
    # only vertices in the seam's box widened by the radius can be nearer than it to the seam (a vertex
    # outside is farther than ``radius`` along one axis from every segment): one pass, then the polyline
    idx = idx[np.all((V[idx] >= Q.min(axis=0) - radius) & (V[idx] <= Q.max(axis=0) + radius), axis=1)]
    if len(idx) == 0:
        return out
    dist, seg, t = polyline_closest(V[idx], Q)
    near = dist < radius
    idx, seg, t, dist = idx[near], seg[near], t[near], dist[near]
    d = X - Q
    D = (1.0 - t)[:, None] * d[seg] + t[:, None] * d[(seg + 1) % len(Q)]
    out[idx] += _smoothstep(1.0 - dist / radius)[:, None] * D
    return out


def seam_pullable(cp_on_body, cp_measured, radius, *, max_slope: float = 0.75):
    """(k,) bool: the external CPs :func:`seam_pull` may bring the body to (the others are snapped).

    The pull's displacement ``D`` changes by at most ``1.5 |d_j| / radius``
    per unit length across the band (the steepest slope of ``S``); it
    cannot fold the body while that stays below 1.  A CP farther from the
    body than ``max_slope * radius / 1.5`` (half the band width by default:
    about 15 mm on a face, against 0.5 to 10 mm measured on visual hulls)
    says the body is not the visual hull of the photographed person there
    (or the click is wrong): it is snapped as in the paper instead.
    """
    d = np.linalg.norm(np.asarray(cp_measured, float) - np.asarray(cp_on_body, float), axis=1)
    return d <= max_slope * radius / 1.5
