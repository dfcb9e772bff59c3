"""Bridges between the body shore and the mask shore (paper III-C, Fig. 4).

After the cut, the merged vertex array holds the body (one boundary loop,
the *body shore*) and the reshaped template mask (one outer boundary loop,
the *mask shore*) with a gap between them.  The external CPs are mask
vertices snapped onto the body surface.  Paper III-C:

    "If a CP is contained in both the mask and the original mesh, it will not
    need to undergo the bridging process.  For all the rest, we will have to
    add one triangle per shore they are not connected to.  The vertices that
    define a bridge triangle are the CP and those contained in the closest
    edge to the CP in the corresponding shore."

Each bridged CP then touches both shores, and the bridges cut the gap (an
annulus) into one hole per pair of consecutive CPs, which
:mod:`facelift.surgery.holes` closes.  :func:`attach_cps` (run first) makes CPs that
snapping put on the body shore part of the body, where no bridge can be
built.

Faces are told apart by :class:`facelift.surgery.kinds.FaceKind`.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numba as nb
import numpy as np
from scipy.spatial import cKDTree

from facelift.errors import SurgeryError
from facelift.geometry.intersections import NewIntersections, undo_until_clean
from facelift.geometry.mesh import face_normals, tangent_frame, vertex_normals
from facelift.geometry.topology import boundary_loops, faces_with_vertices, find_halfedges, key_base
from facelift.surgery.kinds import FaceKind

__all__ = ["shore_loops", "attach_cps", "bridge"]

log = logging.getLogger(__name__)


def _used_by(vertices, F) -> np.ndarray:
    """``np.isin(vertices, F)`` by a lookup table (one pass over ``F``, no sort of it)."""
    vertices = np.asarray(vertices, dtype=np.int64)
    F = np.asarray(F, dtype=np.int64)
    n = max(int(vertices.max()) + 1 if len(vertices) else 0, int(F.max()) + 1 if F.size else 0)
    mark = np.zeros(n, bool)
    mark[F.ravel()] = True
    return mark[vertices]


def _single_loop(F, what):
    loops = boundary_loops(F) if len(F) else []
    if len(loops) != 1:
        sizes = sorted((len(l) for l in loops), reverse=True)
        raise SurgeryError(f"the {what} has {len(loops)} boundary loops (sizes {sizes[:6]}), expected exactly one shore")
    return loops[0]


def shore_loops(F, vertex_side) -> tuple[np.ndarray, np.ndarray]:
    """The body shore and the mask shore.

    Parameters
    ----------
    F : (m, 3) int
        Body and mask faces together.
    vertex_side : (n,) int8
        ``FaceKind.BODY``, ``FaceKind.MASK``, or -1 unused.  A face belongs to the side of the
        majority of its vertices (so a CP of either side in a face of the
        other side does not move the face).

    Returns
    -------
    body_loop, mask_loop : (Lb,) int64, (Lm,) int64
        Each in boundary half-edge order (its own part on the left, seen from
        outside): the body shore runs clockwise around the hole, the mask
        shore counter-clockwise around the mask.

    Raises
    ------
    SurgeryError
        If a side does not have exactly one boundary loop.
    """
    F = np.asarray(F, dtype=np.int64)
    s = np.asarray(vertex_side)[F]
    side = np.where((s == FaceKind.MASK).sum(axis=1) >= 2, FaceKind.MASK,
                    np.where((s == FaceKind.BODY).sum(axis=1) >= 2, FaceKind.BODY, -1))
    return _single_loop(F[side == FaceKind.BODY], "body"), _single_loop(F[side == FaceKind.MASK], "mask")


# --------------------------------------------------------------------------
# helpers


def _point_segment(P, A, B):
    """Distances (k, L) from points P (k,3) to segments A[j]B[j], and parameters t."""
    ab = B - A
    ap = P[:, None, :] - A[None, :, :]
    t = np.einsum("klj,lj->kl", ap, ab) / np.maximum(np.einsum("lj,lj->l", ab, ab), 1e-300)[None, :]
    t = np.clip(t, 0.0, 1.0)
    X = A[None] + t[..., None] * ab[None]
    return np.linalg.norm(P[:, None, :] - X, axis=2), t


def _loop_param(P, loop, V):
    """Arc-length parameter in [0, 1) of the closest point of the polyline ``loop`` to each point."""
    A = V[loop]
    B = V[np.roll(loop, -1)]
    seg = np.linalg.norm(B - A, axis=1)
    s0 = np.concatenate([[0.0], np.cumsum(seg)[:-1]])
    d, t = _point_segment(P, A, B)
    j = np.argmin(d, axis=1)
    r = np.arange(len(P))
    return (s0[j] + t[r, j] * seg[j]) / seg.sum()


def _min_angle(a, b, c):
    """Smallest angle (radians) of triangles with corners a, b, c (k, 3) each."""
    def ang(p, q, r):
        u = q - p
        v = r - p
        return np.arctan2(np.linalg.norm(np.cross(u, v), axis=-1), np.einsum("...j,...j->...", u, v))

    return np.minimum(np.minimum(ang(a, b, c), ang(b, c, a)), ang(c, a, b))


def _hole_angles(V, p, sector, S, E, normal):
    """Angles (radians) of the two holes a bridge leaves at CP ``p``.

    ``sector = (s0, s1)``: the part already at ``p`` spans counter-clockwise
    (about ``normal``, seen from outside) from the ray to vertex ``s0`` to the
    ray to ``s1``.  A candidate bridge spans from ``S[j]`` to ``E[j]``.  The
    holes are ``a1 = angle(s1 -> S)`` and ``a2 = angle(E -> s0)``; if the
    four spans add up to more than a full turn the bridge overlaps the part.

    Returns
    -------
    a1, a2 : (k,) float
        Hole angles; where ``overlap``, signed in (-pi, pi] (negative: the
        bridge reaches that far into the part on that side).
    overlap : (k,) bool
    """
    t1, t2 = tangent_frame(normal)

    def ang(X):
        d = np.atleast_2d(X) - V[p]
        return np.arctan2(d @ t2, d @ t1)

    two_pi = 2 * np.pi
    g0, g1 = ang(V[sector[0]])[0], ang(V[sector[1]])[0]
    aS, aE = ang(S), ang(E)
    mu = (g1 - g0) % two_pi
    beta = (aE - aS) % two_pi
    a1 = (aS - g1) % two_pi
    a2 = (g0 - aE) % two_pi
    overlap = (mu + beta + a1 + a2) > two_pi + 1e-6
    # on overlap, report by how much each side overlaps (negative angles)
    a1 = np.where(overlap, (a1 + np.pi) % two_pi - np.pi, a1)
    a2 = np.where(overlap, (a2 + np.pi) % two_pi - np.pi, a2)
    return a1, a2, overlap


def _point_triangle_distance(P, A, B, C):
    """Distances (q, t) from points P (q, 3) to triangles (A[j], B[j], C[j])."""
    P = P[:, None, :]
    e0 = B - A
    e1 = C - A
    n = np.cross(e0, e1)
    nn = np.maximum(np.einsum("ij,ij->i", n, n), 1e-300)
    w = P - A[None]
    b1 = np.einsum("qtj,tj->qt", np.cross(w, e1[None]), n) / nn
    b2 = np.einsum("qtj,tj->qt", np.cross(e0[None], w), n) / nn
    inside = (b1 >= 0) & (b2 >= 0) & (b1 + b2 <= 1)
    dplane = np.abs(np.einsum("qtj,tj->qt", w, n)) / np.sqrt(nn)

    def seg(X, Y):
        xy = Y - X
        t = np.clip(np.einsum("qtj,tj->qt", P - X[None], xy) / np.maximum(np.einsum("tj,tj->t", xy, xy), 1e-300), 0, 1)
        return np.linalg.norm(P - (X[None] + t[..., None] * xy[None]), axis=2)

    dedge = np.minimum(np.minimum(seg(A, B), seg(B, C)), seg(C, A))
    return np.where(inside, np.minimum(dplane, dedge), dedge)


def _candidates(V, p, loop, face_normal, k, min_angle, sector=None, sector_normal=None, hole_angle=np.radians(30.0),
                other=None, slight=0.0, other_tree=None):
    """Candidate shore edges for a bridge from CP ``p``: (positions, costs), best first.

    Position ``2t + 1`` stands for loop edge ``t`` (``loop[t] -> loop[t+1]``).
    The bridge is ``(loop[t+1], loop[t], p)``; it is valid if it faces the
    same way as the shore face on that edge (it does not fold over the
    shore), its smallest angle is at least ``min_angle`` and, when the CP
    already has a part around it (``sector``, see :func:`_hole_angles`),
    it does not overlap that part by more than ``slight`` radians (a slight
    overlap is resolved by :func:`_split_bridge`).  Cost: point-edge distance, plus up to
    one mean shore edge when a hole left at the CP is narrower than
    ``hole_angle`` (a needle-thin hole forces a sliver or a fold there),
    plus up to two when a vertex of the other shore (``other``) comes
    closer than 0.3 edges to the bridge (the bridge would graze that shore).
    Invalid edges are kept as a last resort with a large penalty.
    ``other_tree``: a k-d tree of ``V[other]``, if the caller has one.
    """
    A = V[loop]
    B = V[np.roll(loop, -1)]
    d, _ = _point_segment(V[p][None], A, B)
    d = d[0]
    nb = np.cross(A - B, V[p] - B)  # normal of (B, A, p): (A - B) x (p - B)
    ok = np.einsum("ij,ij->i", nb, face_normal) > 0
    ok &= _min_angle(B, A, np.broadcast_to(V[p], A.shape)) >= min_angle
    edge = float(np.linalg.norm(B - A, axis=1).mean())
    penalty = np.zeros(len(A))
    if sector is not None:
        a1, a2, overlap = _hole_angles(V, p, sector, B, A, sector_normal)
        # a bridge reaching slightly (< slight) into the part is kept: it gets split at the part's vertex
        ok &= ~overlap | (np.minimum(a1, a2) > -slight)
        narrow = np.clip((hole_angle - np.minimum(a1, a2)) / hole_angle, 0.0, 1.0)
        penalty = edge * narrow
    if other is not None and len(other):
        kk = min(16, len(other))
        _, nn = (other_tree if other_tree is not None else cKDTree(V[other])).query(V[p], k=kk)
        near = np.atleast_1d(other[nn])
        near = near[near != p]
        if len(near):
            # measured in the tangent plane at the CP: the other shore may still be a step away
            nrm = sector_normal if sector_normal is not None else face_normal.mean(axis=0)
            nrm = nrm / max(np.linalg.norm(nrm), 1e-300)

            def flat(X):
                return X - np.outer((X - V[p]) @ nrm, nrm)

            clear = _point_triangle_distance(flat(V[near]), flat(B), flat(A), np.broadcast_to(V[p], A.shape)).min(axis=0)
            penalty = penalty + 2.0 * edge * np.clip((0.3 * edge - clear) / (0.3 * edge), 0.0, 1.0)
    scale = max(float(d.max()), edge, 1e-300)
    cost = d + penalty + np.where(ok, 0.0, 10.0 * scale)
    order = np.argsort(cost)[:k]
    return 2 * order + 1, cost[order], ok[order]


def _cyclic_assign(items, period):
    """Pick one candidate per item so positions strictly increase around the cycle.

    Parameters
    ----------
    items : list of (positions (k,) int, costs (k,) float), in cyclic order.
    period : int

    Returns
    -------
    choice : list of int (index into each item's candidates), or None if infeasible.

    Notes
    -----
    Anchor item 0 at each of its candidates ``a``; unroll the others to
    ``u = (pos - a) mod period`` and require ``0 < u_1 < u_2 < ...``; a
    dynamic programme over items finds the cheapest choice.  O(K^3 e).
    """
    e = len(items)
    best_total, best_choice = np.inf, None
    p0, c0 = items[0]
    for ai in range(len(p0)):
        a = p0[ai]
        cost = np.array([c0[ai]])
        upos = np.array([0])
        back = []
        feasible = True
        for k in range(1, e):
            pk, ck = items[k]
            uk = (pk - a) % period
            # allowed: uk > upos_prev (strict), and uk > 0
            allowed = (uk[:, None] > upos[None, :]) & (uk[:, None] > 0)
            tot = np.where(allowed, cost[None, :], np.inf)
            arg = np.argmin(tot, axis=1)
            mn = tot[np.arange(len(pk)), arg] + ck
            if not np.isfinite(mn).any():
                feasible = False
                break
            back.append(arg)
            cost, upos = mn, uk
        if not feasible:
            continue
        j = int(np.argmin(cost))
        if cost[j] < best_total:
            best_total = float(cost[j])
            ch = [0] * e
            ch[e - 1] = j
            for k in range(e - 1, 0, -1):
                ch[k - 1] = int(back[k - 1][ch[k]])
            ch[0] = ai
            best_choice = ch
    return best_choice


@nb.njit(cache=True)
def _nearest_centroids(V, F, Q, k):
    """Indices (q, k) of the ``k`` faces whose centroids are nearest each point ``Q[i]``, nearest first.

    A brute-force pass (a handful of query points against all faces is
    cheaper than building a k-d tree over the faces); ties keep the lower index.
    """
    e = Q.shape[0]
    best_d = np.full((e, k), np.inf)
    best_i = np.full((e, k), -1, np.int64)
    for f in range(F.shape[0]):
        a = F[f, 0]
        b = F[f, 1]
        c = F[f, 2]
        cx = (V[a, 0] + V[b, 0] + V[c, 0]) / 3.0
        cy = (V[a, 1] + V[b, 1] + V[c, 1]) / 3.0
        cz = (V[a, 2] + V[b, 2] + V[c, 2]) / 3.0
        for q in range(e):
            dx = cx - Q[q, 0]
            dy = cy - Q[q, 1]
            dz = cz - Q[q, 2]
            d = dx * dx + dy * dy + dz * dz
            if d < best_d[q, k - 1]:
                j = k - 1
                while j > 0 and best_d[q, j - 1] > d:
                    best_d[q, j] = best_d[q, j - 1]
                    best_i[q, j] = best_i[q, j - 1]
                    j -= 1
                best_d[q, j] = d
                best_i[q, j] = f
    return best_i


def _cps_on_faces(V, Fb, cps, tol):
    """CPs lying on (the interior of) a body face: ``(cp index, face)`` pairs.

    The cut must have removed the body faces under the external CPs; a CP on
    a surviving face would make every bridge overlap the body.  Each CP is
    tested against the 8 faces whose centroids are nearest.
    """
    if len(Fb) == 0 or len(cps) == 0:
        return []
    k = min(8, len(Fb))
    cand = _nearest_centroids(np.ascontiguousarray(V, dtype=np.float64), np.ascontiguousarray(Fb, dtype=np.int64),
                              np.ascontiguousarray(V[cps]), k)
    T = V[Fb[cand]]  # (e, k, 3, 3)
    P = V[cps][:, None, :]
    e0 = T[:, :, 1] - T[:, :, 0]
    e1 = T[:, :, 2] - T[:, :, 0]
    w = P - T[:, :, 0]
    nrm = np.cross(e0, e1)
    nn = np.einsum("ekj,ekj->ek", nrm, nrm)
    dist = np.abs(np.einsum("ekj,ekj->ek", w, nrm)) / np.sqrt(np.maximum(nn, 1e-300))
    b1 = np.einsum("ekj,ekj->ek", np.cross(w, e1), nrm) / np.maximum(nn, 1e-300)
    b2 = np.einsum("ekj,ekj->ek", np.cross(e0, w), nrm) / np.maximum(nn, 1e-300)
    b0 = 1 - b1 - b2
    inside = (b0 > 1e-3) & (b1 > 1e-3) & (b2 > 1e-3) & (dist < tol)
    out = []
    for i, kk in zip(*np.nonzero(inside)):
        out.append((int(i), int(cand[i, kk])))
    return out


def _shore_faces_normals(V, F, loop):
    """Unit normal of the face holding each loop edge ``loop[t] -> loop[t+1]``."""
    n = key_base(F, loop)
    # a loop edge's face has a corner on the loop: the rest of the part is never sorted
    F = F[faces_with_vertices(F, loop, n)]
    rows = find_halfedges(F, np.stack([loop, np.roll(loop, -1)], axis=1), n)
    if np.any(rows < 0):
        raise SurgeryError("shore edge without its face (inconsistent loop)")
    return face_normals(V, F[rows % len(F)])


# --------------------------------------------------------------------------
# CPs on the body shore


def _shore_contacts(V, body_loop, points):
    """Closest point of each point on the body-shore polyline: (distance, edge index, t along it)."""
    A = V[body_loop]
    B = V[np.roll(body_loop, -1)]
    d, t = _point_segment(points, A, B)
    j = np.argmin(d, axis=1)
    r = np.arange(len(points))
    return d[r, j], j, t[r, j]


def attach_cps(V, F, face_side, cps, *, tol=0.2):
    """Make external CPs that lie on the body shore part of the body (before :func:`bridge`).

    Paper III-C: "A CP is contained in the original mesh if it belongs to at
    least one triangle whose other two vertices do not belong to the
    transformed mask volume."  Snapping puts an external CP on the closest
    point of the body, which is often a vertex or an edge; when the cut
    leaves that vertex or edge on the body shore, no bridge triangle can be
    built there (it would be degenerate), so the CP joins the body instead:

    * within ``tol`` mean body-shore edges of a shore *vertex*: that vertex
      is merged into the CP (it moves by at most that much);
    * within ``tol`` of the interior of a shore *edge*: the body face on that
      edge is split at the CP, ``(a, b, x) -> (a, cp, x), (cp, b, x)`` (a fan
      if several CPs lie on one edge).

    Parameters
    ----------
    V : (n, 3) float
    F : (m, 3) int
        Body and mask faces.
    face_side : (m,) int8
        :class:`~facelift.surgery.kinds.FaceKind` of each face (``BODY`` or ``MASK``).
    cps : (e,) int
        External CP vertex indices.
    tol : float
        Contact distance, in mean body-shore edge lengths.

    Returns
    -------
    F_new : (m2, 3) int64
        ``F`` with merged vertices renamed; a split face keeps its row (first
        piece), the other pieces are appended at the end.
    face_side_new : (m2,) int8
        Sides of ``F_new`` (appended pieces are body).
    vertex_map : (n,) int64
        Old -> new vertex index (identity except body-shore vertices merged
        into a CP; ``V`` itself is unchanged and those vertices become
        unreferenced).
    """
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    face_side = np.asarray(face_side)
    cps = np.asarray(cps, dtype=np.int64).ravel()
    n = len(V)
    vertex_map = np.arange(n, dtype=np.int64)
    Fb = F[face_side == FaceKind.BODY]
    body_loop = _single_loop(Fb, "body")
    Lb = len(body_loop)
    seg = np.linalg.norm(V[np.roll(body_loop, -1)] - V[body_loop], axis=1)
    tol_d = tol * float(seg.mean())
    free = cps[~_used_by(cps, Fb)]
    if len(free) == 0:
        return F.copy(), face_side.copy(), vertex_map
    dist, j, t = _shore_contacts(V, body_loop, V[free])
    hit = dist < tol_d
    splits: dict[int, list] = {}
    for c, jj, tt in zip(free[hit].tolist(), j[hit].tolist(), t[hit].tolist()):
        a, b = body_loop[jj], body_loop[(jj + 1) % Lb]
        if tt * seg[jj] < tol_d or (1 - tt) * seg[jj] < tol_d:
            v = a if tt * seg[jj] <= (1 - tt) * seg[jj] else b
            if vertex_map[v] != v:
                raise SurgeryError(f"external CPs {int(vertex_map[v])} and {c} both lie on body vertex {int(v)}")
            vertex_map[v] = c
        else:
            splits.setdefault(jj, []).append((tt, c))
    F_new = F.copy()
    side_new = face_side.copy()
    extra, extra_side = [], []
    if splits:
        m = len(F)
        rows = find_halfedges(F, [(body_loop[jj], body_loop[(jj + 1) % Lb]) for jj in splits], n)
        for (jj, lst), row in zip(splits.items(), rows.tolist()):
            a, b = int(body_loop[jj]), int(body_loop[(jj + 1) % Lb])
            if row < 0:
                raise SurgeryError(f"body-shore edge ({a}, {b}) without its face (inconsistent shore)")
            f = row % m
            x = int(F[f][(row // m + 2) % 3])
            chain = [a] + [c for _, c in sorted(lst)] + [b]
            pieces = [(chain[i], chain[i + 1], x) for i in range(len(chain) - 1)]
            F_new[f] = pieces[0]
            extra.extend(pieces[1:])
            extra_side.extend([FaceKind.BODY] * (len(pieces) - 1))
    if (vertex_map != np.arange(n)).any() or splits:
        log.info("attach_cps: %d CP(s) merged with a body-shore vertex, %d on a split shore edge",
                 int((vertex_map != np.arange(n)).sum()), sum(len(v) for v in splits.values()))
    F_new = vertex_map[F_new]
    if extra:
        F_new = np.concatenate([F_new, vertex_map[np.array(extra, dtype=np.int64)]])
        side_new = np.concatenate([side_new, np.array(extra_side, dtype=side_new.dtype)])
    return F_new, side_new, vertex_map


# --------------------------------------------------------------------------
# the stage


def _split_bridge(V, c, b1, b0, sector, normal, max_angle, shore, shore_tree=None):
    """Split the bridge ``(b1, b0, c)`` at a mask-shore vertex lying almost on one of its edges at ``c``.

    If a vertex ``m`` of the mask shore (``shore``) lies within ``max_angle``
    of the bridge edge ``c -> b1`` (or ``c -> b0``) as seen from ``c``, on
    either side, and nearer than ``b1`` (``b0``), the hole next to it would
    need a needle-thin triangle that folds in 3D (or the bridge overlaps
    the mask there).  The bridge is
    then split at ``m`` (``m`` becomes a spoke like a CP):
    ``(b1, b0, m), (m, b0, c)`` along ``c -> b1``, or
    ``(b1, b0, m), (b1, m, c)`` along ``c -> b0``.
    Angles are measured in the tangent plane (``normal``) at ``c``; the
    sector ``(s0, s1)`` is the part already at ``c`` (see :func:`_hole_angles`).
    Returns the two triangles, or None.  ``shore_tree``: a k-d tree of
    ``V[shore]``, if the caller has one.
    """
    t1, t2 = tangent_frame(normal)

    def flat(x):
        d = V[x] - V[c]
        return np.array([d @ t1, d @ t2])

    def ang(x):
        f = flat(x)
        return np.arctan2(f[1], f[0])

    # the shore's own directed edges (the mask's faces hold them, boundary half-edge order): a bridge triangle
    # may use an edge of the shore only the other way round, else two faces share a directed edge and the surface
    # folds over there (a split at the CP's neighbour along the shore, on the wrong side of it)
    at = {int(x): i for i, x in enumerate(shore.tolist())}

    def on_shore_forward(x, y):
        i = at.get(int(x))
        return i is not None and int(shore[(i + 1) % len(shore)]) == int(y)

    def ok(tri):
        if any(on_shore_forward(tri[k], tri[(k + 1) % 3]) for k in range(3)):
            return False
        p, q, r = (flat(t) for t in tri)
        u, v = q - p, r - p
        return float(u[0] * v[1] - u[1] * v[0]) > 0

    two_pi = 2 * np.pi
    kk = min(12, len(shore))
    _, nn = (shore_tree if shore_tree is not None else cKDTree(V[shore])).query(V[c], k=kk)
    cand = set(np.atleast_1d(shore[nn]).tolist()) | {int(sector[0]), int(sector[1])}
    cand.discard(int(c))
    aB1, aB0 = ang(b1), ang(b0)
    best = None
    for m in cand:
        if m in (b1, b0):
            continue
        am = ang(m)
        rm = np.linalg.norm(flat(m))
        d1 = abs((am - aB1 + np.pi) % two_pi - np.pi)  # angle between rays c->m and c->b1
        d0 = abs((am - aB0 + np.pi) % two_pi - np.pi)
        options = []
        if d1 < max_angle and rm < np.linalg.norm(flat(b1)):
            options.append((d1, [(b1, b0, m), (m, b0, c)]))
        if d0 < max_angle and rm < np.linalg.norm(flat(b0)):
            options.append((d0, [(b1, b0, m), (b1, m, c)]))
        for score, tris in options:
            if all(ok(t) for t in tris) and (best is None or score < best[0]):
                best = (score, tris)
    return None if best is None else best[1]


def bridge(V, F, face_side, cps, *, candidates=8, min_angle_deg=2.0, split_angle_deg=12.0, check_intersections=True):
    """Bridge triangles joining each external CP to the shore(s) it is not connected to.

    Paper III-C, Fig. 4.

    Parameters
    ----------
    V : (n, 3) float
        Merged vertices (metres).
    F : (m, 3) int
        Body and mask faces, CCW seen from outside.
    face_side : (m,) int8
        :class:`~facelift.surgery.kinds.FaceKind` of each face (``BODY`` or ``MASK``).
    cps : (e,) int
        External CP vertex indices (mask vertices snapped onto the body surface).
    candidates : int
        Shore edges considered per CP (nearest first).
    min_angle_deg : float
        A bridge with a smaller angle is a last resort (it is nearly degenerate).
    split_angle_deg : float
        A body bridge with a mask-shore vertex within this angle of one of
        its edges at the CP (seen from the CP, in a hole, nearer than the
        body vertex) is split at that vertex into two triangles
        (:func:`_split_bridge`); 0 disables.
    check_intersections : bool
        Reject bridges that intersect the mesh or each other and choose again.

    Returns
    -------
    F_bridges : (b, 3) int64
        New faces, oriented consistently with the shores.
    cp_status : dict of (e,) arrays
        ``cp`` (index), ``in_mask`` / ``in_body`` (used by a face of that side
        before bridging), ``on_mask_shore`` / ``on_body_shore``,
        ``mask_edge`` / ``body_edge`` ((e, 2), the shore edge bridged to, -1 if
        none), ``split`` (the body bridge was split at a mask vertex),
        ``order`` (rank around the mask shore), ``spoke`` (connects both
        shores afterwards, i.e. delimits holes), ``bridge_min_angle_deg``.

    Notes
    -----
    Call :func:`attach_cps` first: a CP lying on the body shore (at a
    vertex or on an edge) is refused here, as its bridge would be
    degenerate.  A CP used by faces of a side but not on that side's shore
    (inside the mask) cannot be bridged and is not a spoke (a warning is
    logged).

    Bridge to edge ``(s_t, s_{t+1})`` of a shore loop (its part on the left):
    triangle ``(s_{t+1}, s_t, p)``, which holds the half-edge ``s_{t+1} -> s_t``
    opposite the shore's, so orientation is consistent.

    *No crossings.*  Going around the gap counter-clockwise, the CPs, their
    mask-shore positions and their body-shore positions must all come in the
    same cyclic order, and no two CPs may use the same edge, otherwise
    bridges cross or an edge gets three faces.  CPs are ordered by the arc
    parameter of their closest point on the mask shore; on each shore, each
    CP gets one of its ``candidates`` nearest valid edges (cost: point-edge
    distance) by a cyclic dynamic programme that keeps positions strictly
    increasing (mask shore forward, body shore backward, since the body shore
    runs the other way).  A bridge that still intersects the mesh (checked
    with :func:`facelift.geometry.intersections.self_intersections`) is excluded and the
    assignment repeated.
    """
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    face_side = np.asarray(face_side)
    cps = np.asarray(cps, dtype=np.int64).ravel()
    _check_bridge_input(V, F, face_side, cps)
    Fb = F[face_side == FaceKind.BODY]
    Fm = F[face_side == FaceKind.MASK]
    sh = _Shores.of(V, Fb, Fm)
    _refuse_cps_on_body(V, Fb, sh, cps)
    where = _CpPlaces.of(Fb, Fm, sh, cps)
    order_idx = _order_around_mask(V, cps, where, sh)
    _check_orientation(V, cps, order_idx, sh)
    min_angle = np.radians(min_angle_deg)
    banned = {"m": set(), "b": set()}
    trial: dict = {}
    stats: dict = {}

    def check(_attempt):
        choice_m, choice_b, sectors = _choose_edges(V, cps, order_idx, where, sh, banned, candidates=candidates,
                                                    min_angle=min_angle, split_angle_deg=split_angle_deg)
        trial["FB"], trial["owner"], trial["split"] = _bridge_triangles(V, cps, choice_m, choice_b, sectors, sh,
                                                                         split_angle_deg)
        FB = trial["FB"]
        if not check_intersections or len(FB) == 0:
            return ()
        allF = np.concatenate([F, FB])
        sub = np.zeros(len(allF), bool)
        sub[len(F):] = True
        pairs = NewIntersections().pairs(V, allF, faces=sub)  # every pair has a bridge: all are new
        # a pair of two bridges: blame both
        return np.unique(pairs[pairs >= len(F)] - len(F)) if len(pairs) else ()

    def undo(bad, attempt):
        owner = trial["owner"]
        for b in bad.tolist():
            side, _, p2 = owner[b]
            banned[side].add(p2)
        stats["cps"] = sorted({int(cps[owner[b][1]]) for b in bad.tolist()})
        log.info("bridge: %d bridge(s) intersect the mesh; choosing other edges (attempt %d)", len(bad), attempt + 1)
        return True

    if not undo_until_clean(check, undo, max_rounds=6):
        raise SurgeryError(
            f"bridges of CP vertices {stats.get('cps')} still intersect the mesh after 6 attempts "
            "(do the shores overlap there?)"
        )
    cp_status = _cp_status(V, cps, trial["FB"], trial["owner"], trial["split"], where, order_idx, sh)
    angle = cp_status["bridge_min_angle_deg"]
    if np.nanmin(angle, initial=np.inf) < min_angle_deg:
        log.warning("bridge: a bridge triangle has a %.2f deg angle (CP too close to a shore edge)", np.nanmin(angle))
    return trial["FB"], cp_status


# --------------------------------------------------------------------------
# the steps of bridge()


def _check_bridge_input(V, F, face_side, cps):
    """Raise unless ``face_side`` matches ``F`` and the CP indices are distinct vertices of ``V``."""
    if len(face_side) != len(F):
        raise ValueError(f"face_side has {len(face_side)} entries for {len(F)} faces")
    if len(np.unique(cps)) != len(cps):
        raise SurgeryError("external CP indices repeat")
    if len(cps) and (cps.min() < 0 or cps.max() >= len(V)):
        raise SurgeryError(f"external CP index out of range 0..{len(V) - 1}")


@dataclass(frozen=True)
class _Shore:
    """One shore: its loop, the position of each vertex on it (-1 off it), the normal of the face on each loop edge, a k-d tree of its vertices."""

    loop: np.ndarray
    pos: np.ndarray
    face_normals: np.ndarray
    tree: cKDTree

    @classmethod
    def of(cls, V, F_side, what):
        loop = _single_loop(F_side, what)
        pos = -np.ones(len(V), np.int64)
        pos[loop] = np.arange(len(loop))
        return cls(loop, pos, _shore_faces_normals(V, F_side, loop), cKDTree(V[loop]))

    def sector_at_vertex(self, k):
        """The part around the shore vertex at position ``k``: (next vertex, previous vertex), see :func:`_hole_angles`."""
        return (self.loop[(k + 1) % len(self.loop)], self.loop[k - 1])

    def sector_of_edge(self, t):
        """The part a bridge to loop edge ``t`` puts at its apex: (loop[t+1], loop[t])."""
        return (self.loop[(t + 1) % len(self.loop)], self.loop[t])


@dataclass(frozen=True)
class _Shores:
    """The body shore, the mask shore, and the unit normals of the body at its shore vertices (loop order)."""

    body: _Shore
    mask: _Shore
    body_vertex_normals: np.ndarray

    @classmethod
    def of(cls, V, Fb, Fm):
        body = _Shore.of(V, Fb, "body")
        mask = _Shore.of(V, Fm, "mask")
        return cls(body, mask, vertex_normals(V, Fb, at=body.loop)[body.loop])

    def local_normal(self, V, c):
        """The body's normal at CP ``c`` (CPs lie on the body surface): mean of the three nearest body-shore vertex normals."""
        _, kk = self.body.tree.query(V[c], k=min(3, len(self.body.loop)))
        nn = self.body_vertex_normals[np.atleast_1d(kk)].sum(axis=0)
        return nn / max(np.linalg.norm(nn), 1e-300)


def _refuse_cps_on_body(V, Fb, sh, cps):
    """Raise if a CP not used by the body lies on a surviving body face or on the body shore."""
    body_loop = sh.body.loop
    mean_body_edge = float(np.linalg.norm(V[body_loop] - V[np.roll(body_loop, -1)], axis=1).mean())
    free = cps[~_used_by(cps, Fb)]
    on_face = _cps_on_faces(V, Fb, free, 0.05 * mean_body_edge)
    if on_face:
        i, _ = on_face[0]
        raise SurgeryError(
            f"external CP vertex {int(free[i])} lies on a surviving body face ({len(on_face)} CP(s) in all): "
            "the cut must remove the body faces under the CPs (the shores overlap)"
        )
    if len(free):
        dist, _, _ = _shore_contacts(V, body_loop, V[free])
        close = dist < 0.02 * mean_body_edge
        if close.any():
            raise SurgeryError(
                f"external CP vertex {int(free[np.argmax(close)])} lies on the body shore ({int(close.sum())} CP(s) in all): "
                "a bridge there would be degenerate; call facelift.surgery.bridge.attach_cps first"
            )


@dataclass(frozen=True)
class _CpPlaces:
    """Where each CP is: used by a body / mask face (``in_*``), on the body / mask shore (``on_*``), bridgeable (``use``)."""

    in_body: np.ndarray
    in_mask: np.ndarray
    on_body: np.ndarray
    on_mask: np.ndarray
    use: np.ndarray

    @classmethod
    def of(cls, Fb, Fm, sh, cps):
        in_body = _used_by(cps, Fb)
        in_mask = _used_by(cps, Fm)
        on_b = sh.body.pos[cps] >= 0
        on_m = sh.mask.pos[cps] >= 0
        interior = (in_mask & ~on_m) | (in_body & ~on_b)
        for c in cps[interior]:
            log.warning("bridge: CP vertex %d is inside a part, not on its shore; it cannot be bridged", int(c))
        return cls(in_body, in_mask, on_b, on_m, ~interior)


def _order_around_mask(V, cps, where, sh):
    """Indices of the bridgeable CPs in order of the arc parameter of their closest point on the mask shore."""
    mask_loop = sh.mask.loop
    t = _loop_param(V[cps], mask_loop, V)
    seg = np.linalg.norm(V[np.roll(mask_loop, -1)] - V[mask_loop], axis=1)
    t_vertex = np.concatenate([[0.0], np.cumsum(seg)[:-1]]) / seg.sum()
    t[where.on_mask] = t_vertex[sh.mask.pos[cps[where.on_mask]]]
    use = where.use
    order_idx = np.flatnonzero(use)[np.argsort(t[use], kind="stable")]
    if len(order_idx) < 2:
        raise SurgeryError(f"only {len(order_idx)} external CP(s) can be bridged; at least 2 are needed to split the gap into holes")
    return order_idx


def _check_orientation(V, cps, order_idx, sh):
    """Going around the mask shore, the nearest body-shore edges must run backwards along the body loop."""
    if len(order_idx) < 4:
        return
    body_loop = sh.body.loop
    Lb = len(body_loop)
    A, B = V[body_loop], V[np.roll(body_loop, -1)]
    nearest = np.argmin(_point_segment(V[cps[order_idx]], A, B)[0], axis=1)
    steps = np.diff(np.r_[nearest, nearest[:1]]) % Lb
    n_forward = int(np.sum((steps > 0) & (steps < Lb // 2)))
    n_backward = int(np.sum(steps > Lb // 2))
    if n_forward > n_backward + 1:
        raise SurgeryError(
            "the body shore runs the same way as the mask shore around the gap: "
            "the body and mask faces are not oriented alike (both must be CCW seen from outside)"
        )


def _sectors_for_mask(V, cps, order_idx, where, sh):
    """The part already at each CP to be bridged to the mask shore: the body around it, if it is on the body shore."""
    out = {}
    for i in order_idx:
        if not where.in_mask[i] and where.in_body[i]:
            c = cps[i]
            out[i] = (sh.body.sector_at_vertex(sh.body.pos[c]), sh.local_normal(V, c))
    return out


def _sectors_for_body(V, cps, order_idx, where, sh, choice_m):
    """The part already at each CP to be bridged to the body shore: the mask around it, or its mask bridge."""
    out = {}
    for i in order_idx:
        if where.in_body[i]:
            continue
        c = cps[i]
        if where.in_mask[i]:
            sec = sh.mask.sector_at_vertex(sh.mask.pos[c])
        else:  # the mask bridge chosen before
            sec = sh.mask.sector_of_edge((choice_m[i] - 1) // 2)
        out[i] = (sec, sh.local_normal(V, c))
    return out


def _assign_shore(V, cps, order_idx, shore, other, on_shore, sectors, banned, *, candidates, min_angle, slight, mirror):
    """One edge of ``shore`` for each CP not already on it, such that no two bridges cross.

    A CP used by the shore's part (``on_shore``) keeps its vertex there; the
    others get one of their :func:`_candidates`, ``banned`` positions (earlier
    bridges that intersected the mesh) at a large cost, by the cyclic
    programme of :func:`_cyclic_assign`.  ``mirror``: the shore runs the
    other way around the gap (the body shore), so positions are mirrored.

    Returns
    -------
    choice : dict CP index -> position ``2 t + 1`` of loop edge ``t``, or None if no assignment exists.
    """
    period = 2 * len(shore.loop)
    items = []
    for i in order_idx:
        c = cps[i]
        if on_shore[i]:
            p0 = 2 * shore.pos[c]
            items.append((np.array([(-p0) % period if mirror else p0]), np.array([0.0])))
            continue
        sec, sn = sectors.get(i, (None, None))
        pos, cost, _ = _candidates(V, c, shore.loop, shore.face_normals, candidates, min_angle, sec, sn,
                                   other=other.loop, other_tree=other.tree, slight=slight)
        cost = cost + np.array([1e6 if int(p) in banned else 0.0 for p in pos])
        items.append((((-pos) % period) if mirror else pos, cost))
    ch = _cyclic_assign(items, period)
    if ch is None:
        return None
    return {i: int((-pos[k]) % period if mirror else pos[k]) for i, (pos, _), k in zip(order_idx, items, ch)
            if not on_shore[i]}


def _choose_edges(V, cps, order_idx, where, sh, banned, *, candidates, min_angle, split_angle_deg):
    """The shore edge of every bridge: the mask shore first, then the body shore (which sees the mask bridges).

    Returns ``choice_m``, ``choice_b`` (CP index -> edge position, see
    :func:`_assign_shore`) and the body-side ``sectors``.
    """
    choice_m = _assign_shore(V, cps, order_idx, sh.mask, sh.body, where.in_mask, _sectors_for_mask(V, cps, order_idx, where, sh),
                             banned["m"], candidates=candidates, min_angle=min_angle, slight=0.0, mirror=False)
    if choice_m is None:
        raise SurgeryError("no non-crossing assignment of CPs to mask-shore edges (CPs out of order around the mask?)")
    sectors = _sectors_for_body(V, cps, order_idx, where, sh, choice_m)
    choice_b = _assign_shore(V, cps, order_idx, sh.body, sh.mask, where.in_body, sectors, banned["b"],
                             candidates=candidates, min_angle=min_angle, slight=np.radians(split_angle_deg), mirror=True)
    if choice_b is None:
        raise SurgeryError("the face's border CPs cannot be joined to the body's cut without crossings (no "
                           "non-crossing assignment of CPs to body-shore edges): the body around the face does not "
                           "follow the CPs there (hair, a hood or a prop far outside them, or the CPs out of order "
                           "around the face); check the border CPs (report.json cp_sources) against the body")
    return choice_m, choice_b, sectors


def _bridge_triangles(V, cps, choice_m, choice_b, sectors, sh, split_angle_deg):
    """The bridge triangles of the chosen edges: mask bridges first, then body bridges (split where needed).

    Returns ``FB`` (b, 3), ``owner`` (per triangle: side ``"m"``/``"b"``, CP
    index, position) and ``split`` (e,) bool.
    """
    mask_loop, body_loop = sh.mask.loop, sh.body.loop
    Lm, Lb = len(mask_loop), len(body_loop)
    tris, owner = [], []
    for i, p2 in choice_m.items():
        tt = (p2 - 1) // 2
        tris.append((mask_loop[(tt + 1) % Lm], mask_loop[tt], cps[i]))
        owner.append(("m", i, p2))
    split = np.zeros(len(cps), bool)
    for i, p2 in choice_b.items():
        tt = (p2 - 1) // 2
        b1, b0, c = body_loop[(tt + 1) % Lb], body_loop[tt], cps[i]
        sp = (_split_bridge(V, c, b1, b0, *sectors[i], np.radians(split_angle_deg), mask_loop, sh.mask.tree)
              if split_angle_deg > 0 else None)
        if sp is None:
            tris.append((b1, b0, c))
            owner.append(("b", i, p2))
        else:
            split[i] = True
            for tri in sp:
                tris.append(tri)
                owner.append(("b", i, p2))
    return np.array(tris, dtype=np.int64).reshape(-1, 3), owner, split


def _cp_status(V, cps, FB, owner, split, where, order_idx, sh):
    """The ``cp_status`` table of :func:`bridge`."""
    e = len(cps)
    mask_edge = -np.ones((e, 2), np.int64)
    body_edge = -np.ones((e, 2), np.int64)
    angle = np.full(e, np.nan)
    for (side, i, p2), tri in zip(owner, FB):
        loop = sh.mask.loop if side == "m" else sh.body.loop
        tt = (p2 - 1) // 2
        (mask_edge if side == "m" else body_edge)[i] = (loop[tt], loop[(tt + 1) % len(loop)])
        a = _min_angle(V[tri[0]][None], V[tri[1]][None], V[tri[2]][None])[0]
        angle[i] = np.degrees(a) if np.isnan(angle[i]) else min(angle[i], np.degrees(a))
    order = -np.ones(e, np.int64)
    order[order_idx] = np.arange(len(order_idx))
    return {
        "cp": cps.copy(),
        "in_mask": where.in_mask,
        "in_body": where.in_body,
        "on_mask_shore": where.on_mask,
        "on_body_shore": where.on_body,
        "mask_edge": mask_edge,
        "body_edge": body_edge,
        "split": split,
        "order": order,
        "spoke": where.use.copy(),
        "bridge_min_angle_deg": angle,
    }
