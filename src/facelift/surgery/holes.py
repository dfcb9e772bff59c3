"""Shore adaptation and hole filling (paper III-C, after the bridges).

After :func:`facelift.surgery.bridge.bridge`, the gap between the body shore and the
mask shore is cut by the bridge triangles into one hole per pair of
consecutive external CPs.  This module

1. moves the mask shore onto the level of the body surface, or a share of the way
   (:func:`adapt_shores`: removes the "step" in the normal direction),
2. finds the holes (:func:`hole_loops`, which copes with the bow-tie vertices
   that the bridges create at the CPs), and
3. triangulates each hole without new vertices by a minimum-weight
   triangulation (Liepa 2003 without refinement), optionally followed by
   Liepa's refinement and fairing (:func:`refine_and_fair`).

Faces are told apart by :class:`facelift.surgery.kinds.FaceKind` (body,
mask, bridge, fill).
"""

from __future__ import annotations

import logging
import math

import numba as nb
import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import dijkstra
from scipy.sparse.linalg import splu, spsolve
from scipy.spatial import cKDTree

from facelift.errors import MeshError, SurgeryError
from facelift.geometry.intersections import (
    NewIntersections,
    extent_eps,
    faces_meeting_box,
    self_intersections,
    touching_eps,
    undo_until_clean,
)
from facelift.geometry.quality import folded_pairs
from facelift.geometry.mesh import face_normals, tangent_frame, vertex_normals
from facelift.geometry.topology import (
    boundary_loops,
    corner_fans,
    edge_face_counts,
    edge_groups,
    edge_keys,
    edges_of,
    faces_with_vertices,
    halfedge_keys,
    repeated_halfedges,
    trace_boundary,
    trace_cycles,
    unique_edges,
    vertex_adjacency,
)
from facelift.surgery.kinds import FaceKind

__all__ = [
    "hole_loops",
    "adapt_shores",
    "surviving_faces",
    "triangulate_hole",
    "fill_holes",
    "refine_and_fair",
    "MAX_HOLE_BOUNDARY", "flip_flat_fills", "guard_patches_hold", "sewn_pairs"]

log = logging.getLogger(__name__)

#: Default largest hole boundary (vertices) that :func:`triangulate_hole` accepts.
MAX_HOLE_BOUNDARY = 800

# --------------------------------------------------------------------------
# hole loops (bow-tie aware)


def hole_loops(F, *, V=None, verts=None) -> list[np.ndarray]:
    """Boundary loops of a mesh whose boundary may pass twice through a vertex.

    Parameters
    ----------
    F : (m, 3) int
    V : (n, 3) float, optional
        Needed only where three or more face fans meet at one boundary vertex
        (the loops are then paired by angle around the vertex normal).
    verts : (n,) bool or (k,) int, optional
        Vertices known to hold every boundary vertex of a larger mesh of which
        ``F`` is the part with every face touching them (a head region): only
        the edges between two of them can be boundary edges.  Their faces'
        edge counts, fans and normals are then complete, so the loops are the
        larger mesh's, for the cost of the part.

    Returns
    -------
    loops : list of (L,) int64
        Vertex indices in boundary half-edge order (the surface on the left,
        seen from outside); a vertex may appear in several loops, and twice in
        one loop.

    Notes
    -----
    :func:`facelift.geometry.topology.boundary_loops` refuses a vertex with two outgoing
    boundary edges.  After bridging, every CP is such a vertex: the mask fan
    and the bridge triangle (or the two bridge triangles) meet only there.
    Each fan around a boundary vertex has one incoming boundary half-edge
    ``p -> v`` and one outgoing ``v -> a``; a hole leaves ``v`` through the
    *next* fan.  With two fans that is simply the other one; with more, the
    fans are ordered counter-clockwise about the vertex normal and the hole
    after a fan's incoming edge leaves through the outgoing edge that comes
    next counter-clockwise.
    """
    F = np.asarray(F, dtype=np.int64)
    m = len(F)
    if m == 0:
        return []
    g = edge_groups(F)
    if np.any(g.count > 2):
        bad = g.keys[np.argmax(g.count > 2)]
        raise MeshError(f"non-manifold edge ({int(bad // g.n)}, {int(bad % g.n)}) shared by {int(g.count.max())} faces")
    bnd = g.order[g.start[g.count == 1]]  # boundary half-edge rows
    if verts is not None:
        bnd = bnd[_vertex_mask(verts, g.he)[g.he[bnd]].all(axis=1)]
    if len(bnd) == 0:
        return []
    out_v = g.he[bnd, 0]
    in_v = g.he[bnd, 1]
    # if no boundary vertex has two outgoing boundary edges, the plain tracer works
    if len(np.unique(out_v)) == len(bnd):
        return trace_boundary(g.he[np.sort(bnd)])
    fan = corner_fans(F, g)  # a label per fan; row r = k*m + f is the corner of vertex F[f, k]
    in_fan = fan[((bnd // m + 1) % 3) * m + bnd % m]  # the fan of the end corner of each boundary half-edge
    nxt = _next_boundary_halfedge(F, V, g.he, bnd, fan[bnd], in_fan)
    if len(np.unique(nxt)) != len(nxt):
        raise MeshError("boundary loops are ambiguous (a boundary vertex is entered twice through one fan)")
    return trace_cycles(out_v, in_v, nxt)


def _vertex_mask(verts, he) -> np.ndarray:
    """(n,) bool lookup table of ``verts`` (a bool mask or indices), long enough for the vertices of ``he``."""
    verts = np.asarray(verts)
    n = int(he.max()) + 1 if len(he) else 0
    if verts.dtype == bool:
        mark = np.zeros(max(n, len(verts)), bool)
        mark[:len(verts)] = verts
    else:
        mark = np.zeros(max(n, int(verts.max()) + 1 if len(verts) else 0), bool)
        mark[verts.astype(np.int64)] = True
    return mark


def _next_boundary_halfedge(F, V, he, bnd, out_fan, in_fan) -> np.ndarray:
    """For each boundary half-edge ``bnd[i]`` (rows of ``he``), the position in ``bnd`` of the one the hole continues with.

    ``out_fan`` / ``in_fan``: the fan of each half-edge's start / end corner.
    At the head ``v`` the hole leaves through the next fan: the only other
    outgoing boundary half-edge if ``v`` has two fans, else the first one
    counter-clockwise about the vertex normal (see :func:`hole_loops`).
    """
    out_v = he[bnd, 0]
    in_v = he[bnd, 1]
    # map (vertex, fan) -> outgoing boundary half-edge (position in bnd)
    out_key = {(int(v), int(fa)): i for i, (v, fa) in enumerate(zip(out_v.tolist(), out_fan.tolist()))}
    by_vertex: dict[int, list[int]] = {}
    for i, v in enumerate(out_v.tolist()):
        by_vertex.setdefault(v, []).append(i)
    nxt = np.full(len(bnd), -1, np.int64)
    vn = None
    for i in range(len(bnd)):
        v = int(in_v[i])
        outs = by_vertex.get(v)
        if outs is None:
            raise MeshError(f"boundary does not close at vertex {v}")
        if len(outs) == 1:
            nxt[i] = outs[0]
            continue
        own = out_key.get((v, int(in_fan[i])))
        others = [o for o in outs if o != own]
        if len(outs) == 2 and own is not None and len(others) == 1:
            nxt[i] = others[0]
            continue
        # three or more fans: order by angle around the vertex normal
        if V is None:
            raise MeshError(f"boundary vertex {v} joins {len(outs)} fans; pass V to order them")
        V_ = np.asarray(V, dtype=np.float64)
        if vn is None:
            vn = vertex_normals(V_, F)
        t1, t2 = tangent_frame(vn[v])

        def angle(p):
            d = V_[p] - V_[v]
            return math.atan2(float(d @ t2), float(d @ t1))

        a_in = angle(int(he[bnd[i], 0]))
        best, best_da = None, None
        for o in outs:
            if o == own:
                continue
            da = (angle(int(he[bnd[o], 1])) - a_in) % (2 * math.pi)
            if best_da is None or da < best_da:
                best, best_da = o, da
        nxt[i] = best
    return nxt


# --------------------------------------------------------------------------
# minimum-weight triangulation (numba DP)


@nb.njit(cache=True)
def _tri_normal_area(a, b, c):
    ux = b[0] - a[0]
    uy = b[1] - a[1]
    uz = b[2] - a[2]
    vx = c[0] - a[0]
    vy = c[1] - a[1]
    vz = c[2] - a[2]
    nx = uy * vz - uz * vy
    ny = uz * vx - ux * vz
    nz = ux * vy - uy * vx
    ln = math.sqrt(nx * nx + ny * ny + nz * nz)
    if ln == 0.0:
        return 0.0, 0.0, 0.0, 0.0
    return nx / ln, ny / ln, nz / ln, 0.5 * ln


@nb.njit(cache=True)
def _angle_between(ax, ay, az, bx, by, bz):
    """``1 - cos`` of the angle between two unit normals: in [0, 2], increasing with the angle."""
    d = ax * bx + ay * by + az * bz
    if d > 1.0:
        d = 1.0
    if d < -1.0:
        d = -1.0
    return 1.0 - d


@nb.njit(cache=True)
def _quality(a, b, c, area):
    s = 0.0
    for k in range(3):
        s += (a[k] - b[k]) ** 2 + (b[k] - c[k]) ** 2 + (c[k] - a[k]) ** 2
    if s == 0.0:
        return 0.0
    return 4.0 * math.sqrt(3.0) * area / s


@nb.njit(cache=True)
def _mwt_dp(P, ON, has_on, forbid, mode, fold_angle):
    """Liepa's dynamic programme over a polygon P[0..n-1] (edges i -> i+1 and n-1 -> 0).

    Output orientation of DP triple (i, m, j), i < m < j, is (j, m, i).
    mode 0: weight (max(1 - q) [+ fold penalty], sum of the same); mode 1: (max dihedral, sum area).
    Dihedral angles are compared through ``1 - cos`` (same order, no arccos);
    ``fold_angle`` is passed as ``1 - cos(fold angle)``.
    Returns lam (n, n) (-1 where unsolved) and the two weights of the root.
    """
    n = P.shape[0]
    INF = 1e300
    K1 = np.full((n, n), INF)
    K2 = np.full((n, n), INF)
    K1T = np.full((n, n), INF)  # transposed copies: K1T[j, m] = K1[m, j], so the inner loop reads rows
    K2T = np.full((n, n), INF)
    lam = np.full((n, n), -1, np.int64)
    NT = np.zeros((n, n, 3))  # normal of the chosen triangle on chord (i, j)
    NTT = np.zeros((n, n, 3))  # NTT[j, i] = NT[i, j]
    for i in range(n - 1):
        K1[i, i + 1] = 0.0
        K2[i, i + 1] = 0.0
        K1T[i + 1, i] = 0.0
        K2T[i + 1, i] = 0.0
    for gap in range(2, n):
        for i in range(0, n - gap):
            j = i + gap
            root = i == 0 and j == n - 1
            if forbid[i, j] and not root:
                continue
            b1 = INF
            b2 = INF
            bm = -1
            bnx = 0.0
            bny = 0.0
            bnz = 0.0
            for m in range(i + 1, j):
                if K1[i, m] >= INF or K1T[j, m] >= INF:
                    continue
                nx, ny, nz, area = _tri_normal_area(P[j], P[m], P[i])
                if area == 0.0:
                    ang = 2.0  # 1 - cos(pi)
                else:
                    ang = 0.0
                    # neighbour across (i, m)
                    if m == i + 1:
                        if has_on[i]:
                            ang = max(ang, _angle_between(nx, ny, nz, ON[i, 0], ON[i, 1], ON[i, 2]))
                    else:
                        ang = max(ang, _angle_between(nx, ny, nz, NT[i, m, 0], NT[i, m, 1], NT[i, m, 2]))
                    # neighbour across (m, j)
                    if j == m + 1:
                        if has_on[m]:
                            ang = max(ang, _angle_between(nx, ny, nz, ON[m, 0], ON[m, 1], ON[m, 2]))
                    else:
                        ang = max(ang, _angle_between(nx, ny, nz, NTT[j, m, 0], NTT[j, m, 1], NTT[j, m, 2]))
                    if root and has_on[n - 1]:
                        ang = max(ang, _angle_between(nx, ny, nz, ON[n - 1, 0], ON[n - 1, 1], ON[n - 1, 2]))
                if mode == 1:
                    w1 = max(max(K1[i, m], K1T[j, m]), ang)
                    w2 = K2[i, m] + K2T[j, m] + area
                else:
                    q = _quality(P[i], P[m], P[j], area)
                    t = 1.0 - q
                    if ang > fold_angle:
                        t = 2.0 + ang  # worse than any unfolded triangle; smaller folds preferred
                    w1 = max(max(K1[i, m], K1T[j, m]), t)
                    w2 = K2[i, m] + K2T[j, m] + t
                if w1 < b1 - 1e-12 or (w1 <= b1 + 1e-12 and w2 < b2):
                    b1 = w1
                    b2 = w2
                    bm = m
                    bnx = nx
                    bny = ny
                    bnz = nz
            if bm >= 0:
                K1[i, j] = b1
                K2[i, j] = b2
                K1T[j, i] = b1
                K2T[j, i] = b2
                lam[i, j] = bm
                NT[i, j, 0] = bnx
                NT[i, j, 1] = bny
                NT[i, j, 2] = bnz
                NTT[j, i, 0] = bnx
                NTT[j, i, 1] = bny
                NTT[j, i, 2] = bnz
    return lam, K1[0, n - 1], K2[0, n - 1]


@nb.njit(cache=True)
def _collect(lam, n):
    out = np.empty((n - 2, 3), np.int64)
    stack = np.empty((n, 2), np.int64)
    sp_ = 0
    stack[0, 0] = 0
    stack[0, 1] = n - 1
    sp_ = 1
    k = 0
    while sp_ > 0:
        sp_ -= 1
        i = stack[sp_, 0]
        j = stack[sp_, 1]
        if j - i < 2:
            continue
        m = lam[i, j]
        out[k, 0] = j
        out[k, 1] = m
        out[k, 2] = i
        k += 1
        stack[sp_, 0] = i
        stack[sp_, 1] = m
        sp_ += 1
        stack[sp_, 0] = m
        stack[sp_, 1] = j
        sp_ += 1
    return out[:k]


class _EdgeIndex:
    """Undirected edge keys and directed half-edge keys (with their faces' normals) of a mesh.

    Parameters
    ----------
    V : (n, 3) float
    F : (m, 3) int
    n : int
        Key base (more than the largest vertex index).
    verts : (k,) int, optional
        Index only the faces with a corner in ``verts``.  :meth:`forbid` and
        :meth:`outer_normals` ask about edges between vertices of a loop,
        and every face holding such an edge has a corner on the loop, so for
        loops within ``verts`` the answers are those of the whole mesh (the
        rest of a large body is never sorted).

    Notes
    -----
    Faces added later (hole patches, :meth:`add`) go into a second, small
    sorted index, so an addition re-sorts the patches only.  A half-edge
    found in both is answered from the first faces (``F`` before the
    patches, the patches in the order added).
    """

    def __init__(self, V, F, n, verts=None):
        self.n = int(n)
        self.V = V
        F = np.asarray(F, dtype=np.int64).reshape(-1, 3)
        if verts is not None and len(F):
            F = F[faces_with_vertices(F, verts, self.n)]
        self._base = self._index(F)
        self._patches: list[np.ndarray] = []
        self._extra = self._index(np.zeros((0, 3), np.int64))

    def _index(self, F):
        """(sorted undirected keys, sorted half-edge keys, normal of each sorted half-edge's face)."""
        m = len(F)
        he = edges_of(F)
        keys = np.sort(edge_keys(he, self.n))
        hk = halfedge_keys(he, self.n)
        o = np.argsort(hk, kind="stable")
        normals = face_normals(self.V, F)[o % m] if m else np.zeros((0, 3))
        return keys, hk[o], normals

    def add(self, T):
        """Add faces ``T`` (new keys and normals)."""
        T = np.asarray(T, dtype=np.int64).reshape(-1, 3)
        self._patches.append(T)
        self._extra = self._index(np.concatenate(self._patches))

    def fork(self, patches):
        """A copy of this index with only ``patches`` (list of (k, 3) int) added to its base faces."""
        new = object.__new__(_EdgeIndex)
        new.n, new.V, new._base = self.n, self.V, self._base
        new._patches = [np.asarray(T, dtype=np.int64).reshape(-1, 3) for T in patches]
        new._extra = self._index(np.concatenate(new._patches)) if new._patches else self._index(np.zeros((0, 3), np.int64))
        return new

    @staticmethod
    def _member(sorted_keys, q):
        if len(sorted_keys) == 0:
            return np.zeros(len(q), bool), np.zeros(len(q), np.int64)
        pos = np.minimum(np.searchsorted(sorted_keys, q), len(sorted_keys) - 1)
        return sorted_keys[pos] == q, pos

    def forbid(self, loop):
        """(L, L) bool: chords of ``loop`` that are mesh edges (not loop edges) or join a vertex to itself."""
        L = len(loop)
        forbid = loop[:, None] == loop[None, :]
        if (len(self._base[0]) == 0 and len(self._extra[0]) == 0) or L < 4:
            return forbid
        ii, jj = np.triu_indices(L, 1)
        k = edge_keys(np.stack([loop[ii], loop[jj]], axis=1), self.n)
        exists = self._member(self._base[0], k)[0] | self._member(self._extra[0], k)[0]
        consecutive = (jj - ii == 1) | ((ii == 0) & (jj == L - 1))
        bad = exists & ~consecutive
        forbid[ii[bad], jj[bad]] = True
        forbid[jj[bad], ii[bad]] = True
        return forbid

    def outer_normals(self, loop):
        """(L, 3) unit normal of the face on each loop edge ``loop[i] -> loop[i+1]``, and a found mask."""
        L = len(loop)
        ON = np.zeros((L, 3))
        has = np.zeros(L, bool)
        q = halfedge_keys(np.stack([loop, np.roll(loop, -1)], axis=1), self.n)
        for _, hkeys, normals in (self._base, self._extra):
            ok, pos = self._member(hkeys, q)
            ok &= ~has
            ON[ok] = normals[pos[ok]]
            has |= ok
        return ON, has


def triangulate_hole(V, loop, *, weight="equilateral", F=None, max_boundary=MAX_HOLE_BOUNDARY,
                     fold_angle_deg=90.0, forbid=None) -> np.ndarray:
    """Triangulate one hole without new vertices (paper III-C; Liepa 2003, section 3).

    Parameters
    ----------
    V : (n, 3) float
    loop : (L,) int
        The hole boundary in boundary half-edge order (as from :func:`hole_loops`).
    weight : {"equilateral", "liepa"}
        ``"equilateral"``: the paper's maximum equilaterality; lexicographically
        minimise ``(max_t (1 - q_t), sum_t (1 - q_t))`` with
        ``q = 4 sqrt(3) A / (a^2 + b^2 + c^2)`` (1 for equilateral), a triangle
        folding more than ``fold_angle_deg`` against a neighbour counting as
        worse than any unfolded one.  ``"liepa"``: Liepa's weight, minimise
        the largest dihedral angle between neighbouring triangles (including
        the existing faces around the hole), then the total area.
    F : (m, 3) int, optional
        The mesh around the hole.  Gives the dihedral angles with the faces
        on the loop, and forbids chords that are already mesh edges (they
        would become non-manifold).
    max_boundary : int
        Largest accepted ``L``; above it :class:`SurgeryError`.
    forbid : (L, L) bool, optional
        Extra forbidden chords (``forbid[i, j]``: no edge between ``loop[i]`` and ``loop[j]``).

    Returns
    -------
    T : (L - 2, 3) int64
        Triangles (vertex indices), oriented to match the surrounding faces.

    Notes
    -----
    Dynamic programme over chords ``(i, j)`` of the boundary polygon:
    ``W(i, j) = min_{i<m<j} W(i, m) (+) W(m, j) (+) w(i, m, j)``, ``W(i, i+1) = 0``,
    where ``(+)`` takes the max of the first component and sums the second;
    the dihedral angle of ``(i, m, j)`` is measured against the optimal
    triangles of the two sub-chords (Liepa's approximation).  O(L^3) time,
    O(L^2) memory, compiled with numba: L = 200 takes about 0.05 s, L = 400
    about 0.5 s (one core; :func:`fill_holes` splits holes above 200 vertices).
    """
    V = np.asarray(V, dtype=np.float64)
    loop = np.asarray(loop, dtype=np.int64)
    L = len(loop)
    if L < 3:
        raise SurgeryError(f"hole with {L} boundary vertices cannot be triangulated (loop starts at vertex {int(loop[0]) if L else -1})")
    if L > max_boundary:
        raise SurgeryError(
            f"hole boundary has {L} vertices (from vertex {int(loop[0])}), more than max_boundary={max_boundary}; "
            "add external CPs or split the hole"
        )
    if weight not in ("equilateral", "liepa"):
        raise ValueError(f"weight must be 'equilateral' or 'liepa', got {weight!r}")
    if F is not None and len(F):
        n = max(len(V), int(np.max(F)) + 1)
        ctx = _EdgeIndex(V, F, n, verts=loop)
    else:
        ctx = _EdgeIndex(V, np.zeros((0, 3), np.int64), len(V))
    return _triangulate(V, loop, ctx, weight=weight, fold_angle_deg=fold_angle_deg, forbid=forbid)


def _triangulate(V, loop, ctx, *, weight, fold_angle_deg, forbid=None):
    L = len(loop)
    fb = ctx.forbid(loop)
    ON, has = ctx.outer_normals(loop)
    if forbid is not None:
        fb = fb | np.asarray(forbid, bool)
    if L == 3:
        if len(np.unique(loop)) < 3:
            raise SurgeryError(f"hole {loop.tolist()} repeats a vertex")
        return loop[[2, 1, 0]][None, :].copy()
    P = np.ascontiguousarray(V[loop])
    lam, _, _ = _mwt_dp(P, ON, has, fb, 1 if weight == "liepa" else 0, 1.0 - math.cos(math.radians(fold_angle_deg)))
    if lam[0, L - 1] < 0:
        raise SurgeryError(
            f"hole of {L} boundary vertices (from vertex {int(loop[0])}) has no triangulation without non-manifold edges"
        )
    T = _collect(lam, L)
    return loop[T]


# --------------------------------------------------------------------------
# splitting large holes


def _split_loop(V, loop, forbid, limit):
    """Split a loop by chords until every piece has at most ``limit`` vertices.

    The chord (a, b) minimises ``|V_a - V_b| / min(arc(a, b), arc(b, a))`` (a
    short bridge between far-apart parts of the loop, e.g. across the gap
    between the two shores), with both pieces at least a quarter of the loop.
    """
    L = len(loop)
    if L <= max(limit, 3):
        return [np.arange(L)]
    P = V[loop]
    seg = np.linalg.norm(np.roll(P, -1, axis=0) - P, axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)[:-1]])
    total = seg.sum()
    ii, jj = np.triu_indices(L, 1)
    cnt = jj - ii
    m = max(L // 4, 2)  # each piece has at least 3 vertices and fewer than L: the recursion ends
    ok = (cnt >= m) & (L - cnt >= m) & ~forbid[ii, jj]
    if not ok.any():
        return [np.arange(L)]
    arc = s[jj] - s[ii]
    arc = np.minimum(arc, total - arc)
    d = np.linalg.norm(P[ii] - P[jj], axis=1)
    score = np.where(ok, d / np.maximum(arc, 1e-300), np.inf)
    k = int(np.argmin(score))
    a, b = int(ii[k]), int(jj[k])
    left = np.arange(a, b + 1)
    right = np.concatenate([np.arange(b, L), np.arange(0, a + 1)])
    out = []
    for piece in (left, right):
        sub = _split_loop(V, loop[piece], forbid[np.ix_(piece, piece)], limit)
        out.extend(piece[p] for p in sub)
    return out


# --------------------------------------------------------------------------
# fill all holes


def _fill_one(V, loop, ctx, weight, fold_angle_deg, split_above):
    """Triangles closing one hole (split first if it is large); they are added to ``ctx``."""
    if len(loop) > split_above:
        pieces = _split_loop(V, loop, ctx.forbid(loop), split_above)
        log.info("hole of %d vertices split into %s", len(loop), [len(p) for p in pieces])
    else:
        pieces = [np.arange(len(loop))]
    out = []
    for piece in pieces:
        sub = loop[piece]
        if len(sub) < 3:
            raise SurgeryError(f"hole piece with {len(sub)} vertices at vertex {int(sub[0])}")
        T = _triangulate(V, sub, ctx, weight=weight, fold_angle_deg=fold_angle_deg)
        out.append(T)
        ctx.add(T)
    return np.concatenate(out)


#: Re-triangulation strategies tried, in order, for a patch that intersects the mesh: (weight, fold angle,
#: split), ``split`` a fraction of the loop: the hole is first cut at its narrowest chords into pieces of at
#: most that share of its vertices (:func:`_split_loop`).  A long strip between shores that nearly touch in
#: its middle is triangulated by chords reaching from one lobe into the other, which cross the mask where
#: the strip curves (under the jaw); cut at the neck, each lobe is filled on its own.
_FALLBACKS = (("liepa", 90.0, None), ("equilateral", 45.0, None), ("equilateral", 20.0, None),
              ("liepa", 45.0, None), ("equilateral", 90.0, 0.5), ("liepa", 90.0, 0.5), ("equilateral", 90.0, 0.3),
              ("liepa", 90.0, 0.3))


def _faces_near_loops(V, F, loops, eps):
    """``(Fnear, eps)``: the faces of ``F`` that can meet a patch of ``loops``, and the touching distance.

    A patch has only loop vertices, so its box lies in the loops' box; the
    faces meeting that box (widened by ``eps``, the whole mesh's touching
    distance, :func:`touching_eps`) are all a patch can intersect, and the
    patches' vertices do not widen the mesh's box.  Tested against them with
    that ``eps``, the patches intersect what they would in the whole mesh
    (:func:`self_intersections`' pairs do not depend on the faces that cannot
    meet the tested ones), found in one pass instead of one per retry.
    """
    eps = touching_eps(V, F) if eps is None else float(eps)
    P = V[np.concatenate(loops)]
    near = faces_meeting_box(V, F, P.min(axis=0) - eps, P.max(axis=0) + eps)
    return F[near], eps


def _repair_intersections(V, F, loops, patches, weight, fold_angle_deg, split_above, base, eps=None):
    """Re-triangulate patches whose triangles intersect the mesh, trying other weights.

    ``base``: the :class:`_EdgeIndex` of ``F`` (without patches) at the loops' vertices.
    ``eps``: the touching distance of the whole mesh ``F`` is part of (default: ``F``'s own).
    """
    Fnear, eps = _faces_near_loops(V, F, loops, eps)
    P = V[Fnear]
    lo_near, hi_near = P.min(axis=1), P.max(axis=1)

    def bad_holes(patches):
        # of the faces near the loops, those whose box meets a patch's box (widened by eps): the only ones a
        # patch face can meet within eps (each hole is small; their common box holds the whole face)
        near = np.zeros(len(Fnear), bool)
        for p in patches:
            if len(p):
                Q = V[p].reshape(-1, 3)
                a, b = Q.min(axis=0) - eps, Q.max(axis=0) + eps
                near |= np.all((hi_near >= a) & (lo_near <= b), axis=1)
        Fn = Fnear[near]
        Fall = np.concatenate([Fn] + patches)
        owner = np.concatenate([np.full(len(Fn), -1)] + [np.full(len(p), k) for k, p in enumerate(patches)])
        pairs = self_intersections(V, Fall, faces=owner >= 0, eps=eps)
        if len(pairs) == 0:
            return set()
        own = owner[pairs]
        return set(int(h) for h in np.unique(own[own >= 0]))

    bad = bad_holes(patches)
    tried = {k: [(weight, fold_angle_deg, None)] for k in bad}
    while bad:
        progress = False
        for k in sorted(bad):
            options = [o for o in _FALLBACKS if o not in tried[k]]
            if not options:
                continue
            w, fa, sp = options[0]
            tried[k].append(options[0])
            others = [p for j, p in enumerate(patches) if j != k]
            ctx = base.fork(others)
            limit = split_above if sp is None else max(4, min(split_above, int(sp * len(loops[k]))))
            try:
                patches[k] = _fill_one(V, loops[k], ctx, w, fa, limit)
                progress = True
            except SurgeryError:
                continue
            log.info("hole %d (%d vertices) re-triangulated with weight=%s, fold=%g deg", k, len(loops[k]), w, fa)
        bad_new = bad_holes(patches)
        if not progress:
            break
        for k in bad_new - set(tried):
            tried[k] = [(weight, fold_angle_deg, None)]
        bad = bad_new
    if bad:
        log.info("fill_holes: %d patch(es) still intersect the mesh (holes %s)", len(bad), sorted(bad))
    return patches


def fill_holes(V, F, *, weight="equilateral", refine=False, max_boundary=MAX_HOLE_BOUNDARY,
               split_above=200, fold_angle_deg=90.0, refine_options=None, check_intersections=True,
               boundary_verts=None, eps=None, known=None):
    """Close every hole of a mesh (paper III-C, last step).

    Parameters
    ----------
    V : (n, 3) float
    F : (m, 3) int
    weight : {"equilateral", "liepa"}
        See :func:`triangulate_hole`.
    refine : bool
        Also refine and fair each patch (:func:`refine_and_fair`, Liepa 2003
        sections 4-5); adds vertices after the original ones.
    max_boundary : int
        A hole with more boundary vertices raises :class:`SurgeryError`.
    split_above : int
        Holes with more boundary vertices are first split by short chords
        into pieces of at most this size (keeps the O(L^3) DP small).
    refine_options : dict, optional
        Keyword options for :func:`refine_and_fair`.
    check_intersections : bool
        Test the new triangles against the whole mesh
        (:func:`facelift.geometry.intersections.self_intersections`) and re-triangulate an
        intersecting hole with other weights (Liepa's, then smaller fold
        angles) until it is clean or the options run out (then a warning).
    boundary_verts : (n,) bool or (k,) int, optional
        ``F`` is the part of a larger mesh with every face touching these
        vertices and every face a patch can meet, and they hold all of its
        boundary vertices (see :func:`hole_loops`): the holes and patches are
        the larger mesh's.
    eps : float, optional
        The touching distance of the intersection tests (default: ``F``'s,
        :func:`facelift.geometry.intersections.touching_eps`); a part passes its whole mesh's.
    known : dict, optional
        :func:`adapt_shores`' ``fill_out``: the patches its fill guard made of these very holes at these
        very positions, with these options (its last, clean round triangulates the holes of ``F`` at ``V``
        as this call does, on the part of the mesh they can meet).  Used instead of triangulating again
        when it holds for ``V``, ``F`` and the options (issue 12: the same patches, made once); else ignored.

    Returns
    -------
    V2 : (n2, 3) float64
        ``V`` followed by any vertices added by refinement (``n2 == n`` when
        ``refine=False``).
    F2 : (m2, 3) int64
        ``F`` followed by the new faces.
    filled_faces : (m2,) bool
        True for the new faces.

    Notes
    -----
    Holes are processed one after another, and a chord that is already an
    edge of the mesh (including the patches of earlier holes) is never used,
    so the result stays edge-manifold.
    """
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    n = len(V)
    if known and not refine and _known_fill_holds(known, V, F, weight=weight, max_boundary=max_boundary,
                                                  split_above=split_above, fold_angle_deg=fold_angle_deg,
                                                  check_intersections=check_intersections,
                                                  boundary_verts=boundary_verts, eps=eps):
        Fn = known["patches"]
        F2 = np.concatenate([F, Fn])
        filled = np.zeros(len(F2), bool)
        filled[len(F):] = True
        return V.copy(), F2, filled
    loops = hole_loops(F, V=V, verts=boundary_verts)
    for loop in loops:
        if len(loop) > max_boundary:
            raise SurgeryError(
                f"hole boundary has {len(loop)} vertices (from vertex {int(loop[0])}), more than max_boundary={max_boundary}"
            )
    # only edges between hole-boundary vertices are ever looked up
    base = _EdgeIndex(V, F, n, verts=np.concatenate(loops) if loops else np.zeros(0, np.int64))
    ctx = base.fork([])
    patches = []
    for loop in loops:
        patches.append(_fill_one(V, loop, ctx, weight, fold_angle_deg, split_above))
    if check_intersections and patches:
        patches = _repair_intersections(V, F, loops, patches, weight, fold_angle_deg, split_above, base, eps)
    Fn = np.concatenate(patches) if patches else np.zeros((0, 3), np.int64)
    V2, F2 = V.copy(), np.concatenate([F, Fn])
    filled = np.zeros(len(F2), bool)
    filled[len(F):] = True
    if refine and len(Fn):
        V2, F2, filled = refine_and_fair(V2, F2, filled, **(refine_options or {}))
    return V2, F2, filled


def guard_patches_hold(known, V, F, *, weight="equilateral", refine=False) -> bool:
    """Whether :func:`adapt_shores`' ``fill_out`` (``known``) is what :func:`fill_holes` ``(V, F, weight=weight,
    refine=refine)`` makes (the same faces and positions, bit for bit; no refinement).

    Then its patches are the fill's, and none of them is folded flat onto a neighbour: the guard's
    clean round found no pair of :func:`facelift.geometry.quality.folded_pairs` with a patch face, and a
    patch face's edge neighbours all touch a hole vertex, so they were in the guard's part too
    (:func:`unfold_patches` has nothing to flip).
    """
    if not known or refine:
        return False
    return _known_fill_holds(known, np.asarray(V, dtype=np.float64), np.asarray(F, dtype=np.int64), weight=weight,
                             max_boundary=MAX_HOLE_BOUNDARY, split_above=200, fold_angle_deg=90.0,
                             check_intersections=True, boundary_verts=None, eps=None)


def _known_fill_holds(known, V, F, **options) -> bool:
    """Whether :func:`adapt_shores`' ``fill_out`` (``known``) is :func:`fill_holes`' answer for ``V, F`` and ``options``.

    The fill guard filled the holes of its faces at its positions with the whole mesh's touching distance and
    these defaults (:func:`_fill_guard`); here the very faces and positions are asked again (compared bit for
    bit), with the same options.
    """
    want = {"weight": known.get("weight"), "max_boundary": MAX_HOLE_BOUNDARY, "split_above": 200,
            "fold_angle_deg": 90.0, "check_intersections": True, "boundary_verts": None, "eps": None}
    if any(options[k] is not want[k] and options[k] != want[k] for k in want):
        return False
    KV, KF = known["V"], known["F"]
    return (KV.shape == V.shape and KF.shape == F.shape and (KV is V or np.array_equal(KV.view(np.uint64), V.view(np.uint64)))
            and (KF is F or np.array_equal(KF, F)))


# --------------------------------------------------------------------------
# Liepa refinement and fairing


def refine_and_fair(V, F, patch, *, density=np.sqrt(2.0), max_rounds=10, fair=True, ring_fixed=True):
    """Refine hole patches to the surrounding edge density, then fair them (Liepa 2003, 4-5).

    Parameters
    ----------
    V : (n, 3) float
    F : (m, 3) int
    patch : (m,) bool
        The faces added by the triangulation.
    density : float
        Liepa's ``alpha``: a patch triangle with centroid ``c`` is split when
        ``alpha * |c - v| > max(sigma_c, sigma_v)`` for each of its vertices.
    max_rounds : int
        Split-and-relax rounds.
    fair : bool
        Solve the umbrella (bi-Laplacian) system for the new vertices.

    Returns
    -------
    V2 : (n2, 3) float64
        ``V`` followed by the new vertices.
    F2 : (m2, 3) int64
        The non-patch faces of ``F`` in their order, then the refined patch faces.
    patch2 : (m2,) bool

    Notes
    -----
    Scale attribute ``sigma_v`` (boundary vertices): mean length of the
    non-patch edges at ``v``; new centroid vertices get the mean of their
    triangle's corners.  After each round of centroid splits, patch edges are
    relaxed by flipping edges whose opposite vertices lie inside the
    circumsphere of the other triangle (Liepa's relaxation).  Fairing solves
    ``L^2 x = 0`` (uniform umbrella operator ``L``) for the new vertices with
    every original vertex fixed (``scipy.sparse.linalg.spsolve``).
    Patches are small (tens to hundreds of faces); the edge relaxation loop
    is plain Python over patch edges.
    """
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    patch = np.asarray(patch, bool)
    n0 = len(V)
    rest = F[~patch]
    P = F[patch].copy()
    if len(P) == 0:
        return V.copy(), F.copy(), patch.copy()
    # sigma on patch-boundary vertices: mean length of non-patch edges
    E = edges_of(rest)
    le = np.linalg.norm(V[E[:, 0]] - V[E[:, 1]], axis=1)
    ssum = np.bincount(E.ravel(), weights=np.repeat(le, 2), minlength=n0)
    scnt = np.bincount(E.ravel(), minlength=n0)
    sigma = np.where(scnt > 0, ssum / np.maximum(scnt, 1), 0.0)
    pv = np.unique(P)
    # vertices of the patch without non-patch edges (should not happen): use patch edges
    miss = pv[scnt[pv] == 0]
    if len(miss):
        PE = edges_of(P)
        pl = np.linalg.norm(V[PE[:, 0]] - V[PE[:, 1]], axis=1)
        ps = np.bincount(PE.ravel(), weights=np.repeat(pl, 2), minlength=n0)
        pc = np.bincount(PE.ravel(), minlength=n0)
        sigma[miss] = ps[miss] / np.maximum(pc[miss], 1)
    pv_mask = np.zeros(n0, bool)
    pv_mask[pv] = True
    Er = np.sort(E[pv_mask[E].all(axis=1)], axis=1)
    fixed = frozenset(map(tuple, np.unique(Er, axis=0).tolist())) if len(Er) else frozenset()
    Vc = V
    sigc = sigma
    for _ in range(max_rounds):
        T = Vc[P]
        c = T.mean(axis=1)
        sc = sigc[P].mean(axis=1)
        d = np.linalg.norm(T - c[:, None, :], axis=2)
        split = np.all(density * d > np.maximum(sc[:, None], sigc[P]), axis=1)
        if not split.any():
            break
        k = int(split.sum())
        newidx = len(Vc) + np.arange(k)
        S = P[split]
        A, B, C = S[:, 0], S[:, 1], S[:, 2]
        P = np.concatenate([P[~split], np.stack([A, B, newidx], 1), np.stack([B, C, newidx], 1), np.stack([C, A, newidx], 1)])
        Vc = np.concatenate([Vc, c[split]])
        sigc = np.concatenate([sigc, sc[split]])
        P = _relax_edges(Vc, P, fixed)
    P = _relax_edges(Vc, P, fixed)
    if fair and len(Vc) > n0:
        Vc = _fair(Vc, np.concatenate([rest, P]), n0)
    F2 = np.concatenate([rest, P])
    patch2 = np.zeros(len(F2), bool)
    patch2[len(rest):] = True
    return Vc, F2, patch2


def _relax_edges(V, P, fixed_edges=frozenset(), max_sweeps=20):
    """Flip interior patch edges that fail the circumsphere test (Liepa's relaxation).

    ``fixed_edges``: undirected ``(min, max)`` pairs that exist outside the
    patch; a flip never creates one of them (it would be non-manifold).
    """
    P = P.copy()
    for _ in range(max_sweeps):
        flipped = 0
        he = {}
        for f in range(len(P)):
            for k in range(3):
                he[(int(P[f, k]), int(P[f, (k + 1) % 3]))] = (f, k)
        done = set()
        for (a, b), (f, k) in list(he.items()):
            if (b, a) not in he or (min(a, b), max(a, b)) in done:
                continue
            g, kg = he[(b, a)]
            # faces may have changed during this sweep: re-validate
            if not (P[f, k] == a and P[f, (k + 1) % 3] == b and P[g, kg] == b and P[g, (kg + 1) % 3] == a):
                continue
            done.add((min(a, b), max(a, b)))
            c = int(P[f, (k + 2) % 3])
            d = int(P[g, (kg + 2) % 3])
            if c == d or (c, d) in he or (d, c) in he or (min(c, d), max(c, d)) in fixed_edges:
                continue
            if _in_circumsphere(V[a], V[b], V[c], V[d]) and _flip_ok(V[a], V[b], V[c], V[d]):
                P[f] = (c, a, d)
                P[g] = (d, b, c)
                # keep the half-edge map valid for subsequent checks
                for key in ((a, b), (b, a)):
                    he.pop(key, None)
                he[(c, a)] = (f, 0)
                he[(a, d)] = (f, 1)
                he[(d, c)] = (f, 2)
                he[(d, b)] = (g, 0)
                he[(b, c)] = (g, 1)
                he[(c, d)] = (g, 2)
                flipped += 1
        if flipped == 0:
            break
    return P


def _cross3(u, v):
    """``np.cross`` of two (3,) vectors, without its axis handling (10x faster on one pair; the relaxation's loop)."""
    return np.array((u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0]))


def _in_circumsphere(a, b, c, d):
    """d lies strictly inside the smallest sphere through a, b, c (centre in their plane)."""
    ab = b - a
    ac = c - a
    n = _cross3(ab, ac)
    nn = n @ n
    if nn == 0:
        return True
    centre = a + (_cross3(n, ab) * (ac @ ac) + _cross3(ac, n) * (ab @ ab)) / (2 * nn)
    r2 = (a - centre) @ (a - centre)
    return (d - centre) @ (d - centre) < r2 * (1 - 1e-9)


def _flip_ok(a, b, c, d):
    """Flipping edge ab to cd keeps both new triangles facing the old side (no fold)."""
    n_old = _cross3(b - a, c - a) + _cross3(a - b, d - b)
    n1 = _cross3(a - c, d - c)
    n2 = _cross3(b - d, c - d)
    return n1 @ n_old > 0 and n2 @ n_old > 0


def _fair(V, F, n_fixed):
    """Solve L^2 x = 0 for vertices >= n_fixed (uniform umbrella), others fixed."""
    n = len(V)
    E, _ = unique_edges(F)
    A = vertex_adjacency(E, n)
    deg = np.asarray(A.sum(axis=1)).ravel()
    Lm = sp.diags(np.where(deg > 0, 1.0 / np.maximum(deg, 1), 0.0)) @ A - sp.eye(n)
    L2 = (Lm @ Lm).tocsr()
    free = np.arange(n_fixed, n)
    fixed = np.arange(n_fixed)
    Aff = L2[free][:, free].tocsc()
    rhs = -(L2[free][:, fixed] @ V[:n_fixed])
    X = spsolve(Aff, rhs)
    V2 = V.copy()
    V2[free] = np.asarray(X).reshape(-1, 3)
    return V2


# --------------------------------------------------------------------------
# shore adaptation


def surviving_faces(F, vertex_map) -> np.ndarray:
    """Which rows of ``F`` survive a vertex merge (as :func:`adapt_shores` applies it).

    A face is dropped when two of its corners merge (it becomes degenerate),
    or when it becomes a copy of an earlier face (the first copy is kept;
    two copies with opposite orientation are both dropped).

    Returns
    -------
    keep : (m,) bool
    """
    F = np.asarray(F, dtype=np.int64).reshape(-1, 3)
    G = np.asarray(vertex_map, dtype=np.int64)[F]
    keep = (G[:, 0] != G[:, 1]) & (G[:, 1] != G[:, 2]) & (G[:, 2] != G[:, 0])
    idx = np.flatnonzero(keep)
    if len(idx) == 0:
        return keep
    g = G[idx]
    lo = np.minimum(np.minimum(g[:, 0], g[:, 1]), g[:, 2])
    hi = np.maximum(np.maximum(g[:, 0], g[:, 1]), g[:, 2])
    S = np.stack([lo, g.sum(axis=1) - lo - hi, hi], axis=1)  # each row sorted
    # copies: equal sorted rows, grouped by a sort of 1-D keys
    n = int(hi.max()) + 1
    if n < 2_000_000:  # n^3 fits in int64
        key = (S[:, 0] * n + S[:, 1]) * n + S[:, 2]
        ks = np.sort(key)
        if not np.any(ks[1:] == ks[:-1]):
            return keep  # no copies (the usual case)
        order = np.argsort(key, kind="stable")
    else:
        order = np.lexsort((S[:, 2], S[:, 1], S[:, 0]))
    Ss = S[order]
    new_group = np.empty(len(Ss), bool)
    new_group[0] = True
    new_group[1:] = np.any(Ss[1:] != Ss[:-1], axis=1)
    if new_group.all():
        return keep
    gid = np.cumsum(new_group) - 1
    inv = np.empty(len(idx), np.int64)
    inv[order] = gid  # group of each row of idx
    starts = np.flatnonzero(new_group)
    cnt = np.diff(np.append(starts, len(Ss)))
    first = order[starts]  # first copy (lowest row) of each group: the sort is stable
    dup = cnt[inv] > 1
    # orientation parity of each copy: rotate so the smallest index is first
    r = np.argmin(g, axis=1)
    second = g[np.arange(len(g)), (r + 1) % 3]
    # same orientation <-> same second vertex after rotation
    same = second == second[first][inv]
    is_first = np.zeros(len(idx), bool)
    is_first[first] = True
    # drop every later copy; if a later copy has the opposite orientation, drop the first too
    drop = dup & ~is_first
    opp = np.zeros(len(starts), bool)
    opp[inv[dup & ~same]] = True
    drop |= opp[inv] & dup
    keep[idx[drop]] = False
    return keep


def _closest_on_segments(P, A, B):
    """For points P (k,3), closest point on each segment (A[j], B[j]); returns (dist, j, t)."""
    tree = cKDTree(0.5 * (A + B))
    L = np.linalg.norm(B - A, axis=1)
    kq = min(len(A), 8)
    _, cand = tree.query(P, k=kq)
    cand = cand.reshape(len(P), kq)
    a = A[cand]
    ab = B[cand] - a
    t = np.einsum("pkj,pkj->pk", P[:, None, :] - a, ab) / np.maximum(np.einsum("pkj,pkj->pk", ab, ab), 1e-300)
    t = np.clip(t, 0.0, 1.0)
    X = a + t[..., None] * ab
    d = np.linalg.norm(X - P[:, None, :], axis=2)
    best = np.argmin(d, axis=1)
    r = np.arange(len(P))
    return d[r, best], cand[r, best], t[r, best], L


def adapt_shores(V, F, face_side, cps, *, falloff=4.0, merge_tol=0.2, pinch=0.2, surface="quadric",
                 fit_neighbours=24, max_halvings=6, check_intersections=True, fill_weight="equilateral",
                 step_share=1.0, skin=None, evidence=None, fill_out=None):
    """Move the mask shore onto the level of the body surface (paper III-C, shore adaptation).

    Parameters
    ----------
    V : (n, 3) float
    F : (m, 3) int
        Body, mask and bridge faces.
    face_side : (m,) int
        :class:`~facelift.surgery.kinds.FaceKind` of each face: ``BODY``,
        ``MASK`` or ``BRIDGE`` (``FILL`` is treated like ``BRIDGE``).
    cps : (e,) int
        External CP vertex indices; they never move and are never merged away.
    falloff : float
        Width of the blend into the mask interior, in mean mask-shore edge
        lengths (graph distance); 0 moves the shore vertices alone (a hard step).
    merge_tol : float
        After the move, a mask-shore vertex closer than ``merge_tol`` times the
        mean body-shore edge length to a body-shore vertex (mutual nearest
        neighbours) is merged into it (it moves onto it first); 0 disables.
    pinch : float
        Where the shores touch (a vertex of one closer than ``pinch`` mean
        mask-shore edge lengths to an edge of the other), the mask vertex
        nearest the contact moves onto the body vertex there and merges
        (moving at most 0.6 mask edges).  Without it the hole is pinched
        and its triangulation has a near-zero angle; 0 disables.
    surface : {"quadric", "plane"}
        The body surface continued into the gap: a least-squares quadric
        height field over the ``fit_neighbours`` body vertices (shore and
        two rings) and CPs nearest to each mask-shore vertex (default), or
        the tangent plane at the closest body-shore point (overshoots by
        ``g^2 / 2R`` at distance ``g`` on a surface of radius ``R``).
    fit_neighbours : int
        Points per quadric fit.
    max_halvings : int
        A move that creates a triangle intersection is halved for the
        vertices involved, at most this many times, then dropped.
    check_intersections : bool
        Run the intersection guards (a local self-intersection test of the
        moved faces, then of the patches that will fill the holes).
    fill_weight : {"equilateral", "liepa"}
        The hole weight the caller fills with (:func:`fill_holes`): the fill
        guard triangulates the holes as they will be triangulated.
    step_share : float
        The share of the step the mask shore moves: 1 onto the body surface
        (the paper), 0.5 halfway, the rest of the step left to the hole's
        patch; 0 removes no step (merges and pinches still apply).  Where the
        body is a visual hull its surface beside the seam lies outside the
        person by the hull's looseness while the mask has been fitted to the
        photographs, so the paper's full move drags the mask's border band
        out onto the hull (benchmarks/results/fill.md: the default pipeline
        passes :data:`facelift.surgery.pipeline.ADAPT_OPTIONS`).
    skin : (r, 3) float, or a tuple ``(points (r, 3), depth (r,))``, optional
        Measured points of the true skin (the hull's outline in the
        photographs moved in by its looseness), and optionally their depth
        under the body surface (:func:`evidence_share`'s ``skin_depth``).  With ``evidence``, each
        mask-shore vertex's share is :func:`evidence_share`'s (``step_share``
        where no reading is near); without, ``step_share`` everywhere.
    evidence : dict, optional
        :func:`evidence_share`'s ``sigma`` and ``reach`` (metres); ``None``:
        the evidence is not used.
    fill_out : dict, optional
        Filled (if given, and the fill guard's last round was clean) with the patches that round made of
        the holes of ``F_new`` at ``V_new`` (keys ``V``, ``F``, ``patches``, ``weight``): :func:`fill_holes`'
        ``known``, so that the fill stage does not triangulate the same holes again.

    Returns
    -------
    V_new : (n, 3) float64
        Same length as ``V`` (merged-away vertices stay, unreferenced).
    F_new : (m2, 3) int64
        ``vertex_map[F]`` without the faces that became degenerate or
        duplicated; :func:`surviving_faces` (F, vertex_map) says which rows survived.
    vertex_map : (n,) int64
        Old index -> new index (identity except for merged-away mask-shore
        vertices; CPs and body vertices are never merged away here).
    moved : (n,) bool
        Vertices whose position changed.

    Notes
    -----
    The paper moves each mask-shore edge onto its closest body-shore edge.
    Moving the shore tangentially as well would fold the fill, so only the
    *step* is removed: for a mask-shore vertex ``m`` with closest point ``c``
    on the body shore, body normal ``n_c`` (interpolated along the edge)
    and tangent coordinates ``(x, y)`` of ``m - c``,

    ``d(m) = -s ((m - c) . n_c - h(x, y)) n_c``  (``s``: ``step_share``),

    where ``h`` is the body surface continued into the gap as a height over
    the tangent plane at ``c`` (``h = 0`` for ``surface="plane"``; a
    Gaussian-weighted least-squares quadric ``h = a + bx + cy + dx^2 + exy +
    fy^2`` through nearby body vertices and CPs otherwise).  CPs have
    ``d = 0``.  Interior mask vertices within graph distance ``R`` of the
    shore follow with a smooth profile: ``h`` and ``u`` are the harmonic
    extensions (uniform Laplacian) of ``d`` and of 1 from the shore to the
    band edge (where both are 0), and ``d(v) = h(v) / u(v) * s(u(v))`` with
    ``s(u) = 3u^2 - 2u^3``, so the displacement is flat at the shore and
    vanishes with zero slope at distance ``R``.

    The moves are guarded twice.  First the faces they move may not
    intersect anything they did not (:func:`_intersection_guard`).  Then the
    holes are triangulated as :func:`fill_holes` will triangulate them, and
    the moves near a patch that intersects the mesh are halved, then dropped
    (:func:`_fill_guard`): on voxel hulls the body shore is stepped and its
    normals turn by up to 90 degrees from one shore vertex to the next, so
    neighbouring mask-shore vertices are pushed in crossing directions
    (by up to the mask's depth under the body, 5 mm at the neck) and the
    hole between the shores twists; without the moves it does not (measured
    on the sweep's raw 6-10 mm hulls: 0 intersecting patch faces unmoved, 13-44
    moved).  Before this guard those patches, and the mask faces next to
    them, were cut out afterwards by :func:`repair_intersections`.
    """
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    face_side = np.asarray(face_side)
    cps = np.asarray(cps, dtype=np.int64)
    n = len(V)
    if len(face_side) != len(F):
        raise ValueError(f"face_side has {len(face_side)} entries for {len(F)} faces")
    if not 0.0 <= float(step_share) <= 1.0:
        raise ValueError(f"step_share must be in [0, 1], got {step_share!r}")
    Fb = F[face_side == FaceKind.BODY]
    Fm = F[face_side == FaceKind.MASK]
    body_loop, mask_loop = _one_shore_each(Fb, Fm)
    is_cp = np.zeros(n, bool)
    is_cp[cps] = True
    mv, d_shore, mean_body_edge, nc = _shore_steps(V, Fb, body_loop, mask_loop, is_cp, cps, surface, fit_neighbours)
    mean_mask_edge = float(np.linalg.norm(V[mask_loop] - V[np.roll(mask_loop, -1)], axis=1).mean())
    share = np.full(len(mv), float(step_share))
    if evidence is not None and skin is not None:
        pts, depth = skin if isinstance(skin, tuple) else (skin, None)
        share, conf = evidence_share(V[mv], nc, np.einsum("ij,ij->i", d_shore, nc), pts, skin_depth=depth,
                                     default=float(step_share), **evidence)
        log.info("shore share from evidence at %d of %d mask-shore vertices (mean share %.3g)",
                 int((conf > 0.1).sum()), len(mv), share.mean() if len(share) else 0.0)
    D = np.zeros((n, 3))
    D[mv] = share[:, None] * d_shore
    # smooth falloff into the mask interior
    if falloff > 0 and len(Fm):
        D = _falloff(V, Fm, mask_loop, is_cp, D, falloff * mean_mask_edge)
    D[is_cp] = 0.0
    # merges where the shores touch, judged at the step-free positions (the step
    # would otherwise hide a contact, and the intersection guard would fight it)
    vertex_map = np.arange(n, dtype=np.int64)
    if merge_tol > 0 or pinch > 0:
        vertex_map = _merge_close(
            V + D, F, body_loop, mask_loop, is_cp, merge_tol * mean_body_edge, pinch * mean_mask_edge,
            0.6 * mean_mask_edge, check_intersections,
        )
    merged = vertex_map != np.arange(n)
    D[merged] = V[vertex_map[merged]] - V[merged]
    keep = surviving_faces(F, vertex_map)
    F_new = vertex_map[F[keep]]
    scale = np.ones(n)
    if check_intersections:
        scale = _intersection_guard(V, F, D, merged, keep, F_new, max_halvings)
        scale = _fill_guard(V, D, scale, merged, F_new, max_halvings, falloff * mean_mask_edge, fill_weight,
                            out=fill_out)
    V_new = V + scale[:, None] * D
    if fill_out and not np.array_equal(fill_out["V"].view(np.uint64), V_new.view(np.uint64)):
        fill_out.clear()  # (never: the guard's positions are these, computed alike)
    moved = np.any(V_new != V, axis=1)
    return V_new, F_new, vertex_map, moved


def evidence_share(M, N, step, skin, *, skin_depth=None, default=0.5, sigma=0.006, reach=0.02, min_step=1e-4):
    """``(share (k,), confidence (k,))``: how much of its step each shore vertex should move, where evidence says.

    An improvement of ours (not in the paper; issue 11, benchmarks/results/seam4.md).  The paper
    (III-C) moves the mask's shore all the way onto the body surface continued into the gap; on a
    visual hull the body there lies outside the person by the hull's looseness, and the pipeline's
    halfway share (``default``) is a compromise that is right on average but not everywhere.  Where
    a measured point of the true skin lies near the shore vertex (``skin``: e.g. the hull's outline in
    a photograph moved inwards by the looseness read there, :func:`facelift.surgery.silhouette.hull_looseness`),
    the meeting point is put where that skin is along the step's line:

    ``o_i = (S_i - m) . n``,  ``rho_i = |(S_i - m) - o_i n|``,  ``w_i = exp(-rho_i^2 / (2 sigma^2))``
    (readings with ``|o_i| > reach`` are not about this point),
    ``o = sum w_i o_i / sum w_i``,  ``c = max_i w_i``,
    ``share = (1 - c) default + c clip(o / b, 0, 1)``,

    the Nadaraya-Watson (Gaussian kernel) estimate of the skin's offset along the normal, blended
    with the default by the nearest reading's weight; ``b`` is the full step (signed along ``n``).
    On a curved surface that estimate falls short by about ``rho^2 / 2R`` (radius ``R``): given
    ``skin_depth`` (how deep each skin point lies under the body surface the step reaches), the
    kernel averages those depths instead, ``o = b - sum w_i e_i / sum w_i``, which the curvature
    does not bias (the skin and the step measured from the same surface).
    The share stays in [0, 1] (the meeting point between the two shores, never past them), so the
    moves stay those the shore adaptation already guards.  Without readings: ``default`` everywhere.

    Parameters
    ----------
    M : (k, 3) float, the shore vertices
    N : (k, 3) float, unit normals the step is along (the body's, :func:`adapt_shores`)
    step : (k,) float, the full step along ``N`` (metres, the paper's move)
    skin : (r, 3) float, points on the true skin (metres)
    skin_depth : (r,) float, optional, their depth under the body surface (metres, > 0: inside)
    default : float in [0, 1], the share with no evidence
    sigma : float, the kernel's width across the normal (metres)
    reach : float, readings farther along the normal than this are ignored (metres)
    min_step : float, steps shorter than this keep ``default`` (no side to choose)
    """
    M = np.reshape(np.asarray(M, dtype=np.float64), (-1, 3))
    N = np.reshape(np.asarray(N, dtype=np.float64), (-1, 3))
    b = np.asarray(step, dtype=np.float64).ravel()
    S = np.reshape(np.asarray(skin, dtype=np.float64), (-1, 3))
    if not 0.0 <= float(default) <= 1.0:
        raise ValueError(f"default share must be in [0, 1], got {default!r}")
    if len(N) != len(M) or len(b) != len(M):
        raise ValueError(f"evidence_share: {len(M)} shore vertices, {len(N)} normals, {len(b)} steps")
    share = np.full(len(M), float(default))
    conf = np.zeros(len(M))
    if len(M) == 0 or len(S) == 0 or sigma <= 0:
        return share, conf
    tree = cKDTree(S)
    nb = tree.query_ball_point(M, r=float(np.hypot(3.0 * sigma, reach)))
    cnt = np.fromiter((len(x) for x in nb), np.int64, len(M))
    if cnt.sum() == 0:
        return share, conf
    rows = np.repeat(np.arange(len(M)), cnt)
    cols = np.concatenate([np.asarray(x, np.int64) for x in nb if len(x)])
    X = S[cols] - M[rows]
    o = np.einsum("ij,ij->i", X, N[rows])
    rho2 = np.einsum("ij,ij->i", X, X) - o**2
    w = np.exp(-0.5 * np.maximum(rho2, 0.0) / sigma**2) * (np.abs(o) <= reach)
    sw = np.bincount(rows, weights=w, minlength=len(M))
    if skin_depth is not None:
        e = np.asarray(skin_depth, dtype=np.float64).ravel()
        if len(e) != len(S):
            raise ValueError(f"evidence_share: {len(S)} skin points, {len(e)} skin depths")
        so = b * sw - np.bincount(rows, weights=w * e[cols], minlength=len(M))
    else:
        so = np.bincount(rows, weights=w * o, minlength=len(M))
    c = np.zeros(len(M))
    np.maximum.at(c, rows, w)
    ok = (sw > 1e-12) & (np.abs(b) >= min_step)
    want = np.clip(so[ok] / sw[ok] / b[ok], 0.0, 1.0)
    conf[ok] = c[ok]
    share[ok] = (1.0 - c[ok]) * float(default) + c[ok] * want
    return share, conf


def _one_shore_each(Fb, Fm):
    """The body shore and the mask shore: the one boundary loop of each side (else :class:`SurgeryError`)."""
    bl = boundary_loops(Fb)
    ml = boundary_loops(Fm)
    if len(bl) != 1 or len(ml) != 1:
        raise SurgeryError(f"adapt_shores: expected one body shore and one mask shore, got {len(bl)} and {len(ml)} boundary loops")
    return bl[0], ml[0]


def _shore_steps(V, Fb, body_loop, mask_loop, is_cp, cps, surface, fit_neighbours):
    """The step of each mask-shore vertex that is not a CP over the body surface continued into the gap.

    Returns ``mv`` (those vertices), ``d_shore`` (their displacements,
    ``-step * n_c``, see :func:`adapt_shores`), the mean body-shore edge length
    and ``n_c`` (the unit body normals the steps are along).
    """
    A = V[body_loop]
    B = V[np.roll(body_loop, -1)]
    mv = mask_loop[~is_cp[mask_loop]]
    vn_b = vertex_normals(V, Fb, at=body_loop)  # read at body-shore vertices only
    _, j, t, seglen = _closest_on_segments(V[mv], A, B)
    c = A[j] + t[:, None] * (B[j] - A[j])
    nc = (1 - t)[:, None] * vn_b[body_loop[j]] + t[:, None] * vn_b[np.roll(body_loop, -1)[j]]
    nc /= np.maximum(np.linalg.norm(nc, axis=1, keepdims=True), 1e-300)
    if surface == "quadric":
        fit_pts = _body_fit_points(V, Fb, body_loop, cps)
        step = _quadric_step(V[mv], c, nc, fit_pts, k=fit_neighbours)
    elif surface == "plane":
        step = np.einsum("ij,ij->i", V[mv] - c, nc)
    else:
        raise ValueError(f"surface must be 'quadric' or 'plane', got {surface!r}")
    log.info("shore step: mean %.3g m, max %.3g m over %d mask-shore vertices", np.abs(step).mean() if len(step) else 0,
             np.abs(step).max() if len(step) else 0, len(step))
    return mv, -step[:, None] * nc, float(seglen.mean()), nc


def _intersection_guard(V, F, D, merged, keep, F_new, max_halvings):
    """Scale (n,) of each vertex's move ``D``: halved where the moves make new intersections, then dropped.

    The moves of the vertices of faces that intersect after the move but did
    not before are halved, at most ``max_halvings`` times, then set to 0.
    Merged vertices (``merged``) stay where the merge put them.  ``keep`` and
    ``F_new``: the faces that survive the merges, and them renamed.
    """
    n = len(V)
    scale = np.ones(n)
    moving = np.flatnonzero((np.linalg.norm(D, axis=1) > 0) & ~merged)
    if len(moving) == 0:
        return scale
    touched_old = faces_with_vertices(F, np.flatnonzero(np.linalg.norm(D, axis=1) > 0), n)
    guard = NewIntersections(V, F, faces=touched_old)
    touched = touched_old[keep]
    origin = np.flatnonzero(keep)  # F_new row -> F row

    def check(_round):
        return guard.pairs(V + scale[:, None] * D, F_new, faces=touched, origin=origin)

    def undo(new_pairs, it):
        bad_v = np.unique(F_new[np.unique(new_pairs.ravel())])
        bad_v = bad_v[np.isin(bad_v, moving)]
        if len(bad_v) == 0:
            return False
        if it == max_halvings:
            scale[bad_v] = 0.0
        else:
            scale[bad_v] *= 0.5
        log.info("adapt_shores: %d new intersecting pairs, halving the move of %d vertices", len(new_pairs), len(bad_v))
        return True

    undo_until_clean(check, undo, max_rounds=max_halvings + 1)
    return scale


def _fill_guard(V, D, scale, merged, F_new, max_halvings, radius, weight, out=None):
    """``scale`` (n,) reduced until the patches that will fill the holes intersect nothing.

    The holes of ``F_new`` (the faces after the merges) are triangulated at
    ``V + scale D`` as :func:`fill_holes` does; where a patch face intersects
    the mesh, the moves of the non-merged vertices within ``radius`` (the
    falloff band) of the intersecting faces' vertices are halved, at most
    ``max_halvings`` times, then set to 0 (those vertices stay where they
    were, and unmoved the shores leave no twisted hole).  ``out`` (a dict): given the patches of the
    last round if it was clean (:func:`adapt_shores`' ``fill_out``).
    """
    moving = (np.linalg.norm(D, axis=1) > 0) & ~merged & (scale > 0)
    if not moving.any():
        return scale
    loops = hole_loops(F_new, V=V)
    if not len(loops):
        return scale
    scale = scale.copy()
    idx = np.flatnonzero(moving)
    tree = cKDTree(V[idx])
    part, bverts, eps_of = _fill_guard_part(V, D, F_new, loops)

    def check(_round):
        W = V + scale[:, None] * D
        eps = eps_of(W)
        _, F2, filled = fill_holes(W, part, weight=weight, check_intersections=True, boundary_verts=bverts, eps=eps)
        last[:] = [W, F2[filled]]
        pairs = self_intersections(W, F2, faces=filled, eps=eps)
        # and patch faces folded flat onto a neighbour or lying on the mesh facing it (issue 9): those
        # alone halve the moves within a quarter of the band only (the folded faces' own corners)
        only_folds[0] = len(pairs) == 0
        pairs = np.concatenate([pairs.reshape(-1, 2), *folded_pairs(W, F2, faces=filled)])
        return np.unique(F2[np.unique(pairs)]) if len(pairs) else pairs

    only_folds = [False]
    last = []

    def undo(bad_v, it):
        r = 0.25 * radius if only_folds[0] else radius
        near = np.unique(np.concatenate(tree.query_ball_point(V[bad_v], r=r))).astype(np.int64)
        near = idx[near] if len(near) else near
        near = near[scale[near] > 0]
        if len(near) == 0:
            return False
        scale[near] = 0.0 if it == max_halvings - 1 else 0.5 * scale[near]
        log.info("adapt_shores: hole patches intersect the mesh, halving the move of %d vertices", len(near))
        return True

    if undo_until_clean(check, undo, max_rounds=max_halvings + 1) and out is not None:
        out.update(V=last[0], F=F_new, patches=last[1], weight=weight)
    return scale


def _fill_guard_part(V, D, F, loops):
    """``(part, verts, eps_of)``: what :func:`_fill_guard`'s rounds need of ``F``, found once.

    Every round fills the holes of ``F`` (whose faces do not change) at
    ``W = V + s D`` with ``0 <= s <= 1`` per vertex, and tests the patches
    against the mesh.  ``part``: the faces of ``F`` (in order) that touch a
    hole vertex, or whose box at some ``W`` can meet the hole vertices' box
    widened by the largest touching distance; ``verts``: the hole vertices;
    ``eps_of(W)``: the whole mesh's touching distance at ``W``, from the box of
    its unmoved vertices (once) and of its moved ones.  On ``part`` with these,
    :func:`fill_holes` and :func:`self_intersections` give the whole mesh's loops,
    patches and intersecting vertices (the head's faces, not the body's).
    """
    n = len(V)
    used = np.zeros(n, bool)
    used[F.ravel()] = True
    moves = used & np.any(D != 0, axis=1)
    still = used & ~moves
    lo0, hi0 = (V[still].min(axis=0), V[still].max(axis=0)) if still.any() else (np.full(3, np.inf), np.full(3, -np.inf))
    VD = V + D

    def eps_of(W):
        if not moves.any():
            return extent_eps(lo0, hi0)
        Wm = W[moves]
        return extent_eps(np.minimum(lo0, Wm.min(axis=0)), np.maximum(hi0, Wm.max(axis=0)))

    # the largest eps over the rounds: that of the box holding every W
    lo_all = np.minimum(lo0, np.minimum(V[moves], VD[moves]).min(axis=0)) if moves.any() else lo0
    hi_all = np.maximum(hi0, np.maximum(V[moves], VD[moves]).max(axis=0)) if moves.any() else hi0
    eps_max = 2.0 * extent_eps(lo_all, hi_all)
    bverts = np.unique(np.concatenate(loops))
    P = np.concatenate([V[bverts], VD[bverts]])
    near = faces_meeting_box(V, F, P.min(axis=0) - eps_max, P.max(axis=0) + eps_max, V2=VD)
    near |= faces_with_vertices(F, bverts, n)
    return F[near], bverts, eps_of


def _body_fit_points(V, Fb, body_loop, cps):
    """Body vertices within two rings of the body shore, plus the CPs (which lie on the body)."""
    near = np.zeros(len(V), bool)
    near[body_loop] = True
    for _ in range(2):
        near[Fb[near[Fb].any(axis=1)].ravel()] = True
    return np.concatenate([V[near], V[np.asarray(cps, np.int64)]])


def _quadric_step(P, C, N, Q, k=24):
    """Height of each point P[i] above the quadric fitted to points Q near it, in the frame (C[i], N[i]).

    Weighted least squares (Gaussian weights, width the median neighbour
    distance) with a small ridge on the quadratic terms; batched over points.
    """
    k = min(k, len(Q))
    _, idx = cKDTree(Q).query(P, k=k)
    idx = idx.reshape(len(P), k)
    t1 = np.cross(N, np.array([1.0, 0.0, 0.0]))
    bad = np.linalg.norm(t1, axis=1) < 0.5
    t1[bad] = np.cross(N[bad], np.array([0.0, 1.0, 0.0]))
    t1 /= np.linalg.norm(t1, axis=1, keepdims=True)
    t2 = np.cross(N, t1)
    R = Q[idx] - C[:, None, :]  # (p, k, 3)
    x = np.einsum("pkj,pj->pk", R, t1)
    y = np.einsum("pkj,pj->pk", R, t2)
    z = np.einsum("pkj,pj->pk", R, N)
    dist = np.sqrt(x * x + y * y)
    h = np.median(dist, axis=1, keepdims=True) + 1e-300
    w = np.exp(-((dist / h) ** 2))
    A = np.stack([np.ones_like(x), x, y, x * x, x * y, y * y], axis=2)  # (p, k, 6)
    s = h[:, 0]
    # scale columns for conditioning
    S = np.stack([np.ones_like(s), s, s, s * s, s * s, s * s], axis=1)  # (p, 6)
    An = A / S[:, None, :]
    M = np.einsum("pki,pk,pkj->pij", An, w, An)
    M[:, 3:, 3:] += 1e-3 * np.eye(3) * w.sum(axis=1)[:, None, None]
    M[:, :, :] += 1e-9 * np.eye(6)
    b = np.einsum("pki,pk,pk->pi", An, w, z)
    coef = np.linalg.solve(M, b[..., None])[..., 0] / S
    r = P - C
    px = np.einsum("pj,pj->p", r, t1)
    py = np.einsum("pj,pj->p", r, t2)
    pz = np.einsum("pj,pj->p", r, N)
    hq = coef[:, 0] + coef[:, 1] * px + coef[:, 2] * py + coef[:, 3] * px * px + coef[:, 4] * px * py + coef[:, 5] * py * py
    return pz - hq


def _falloff(V, Fm, mask_loop, is_cp, D, radius):
    """Blend shore displacements into the mask interior (see :func:`adapt_shores`)."""
    n = len(V)
    E, _ = unique_edges(Fm)
    w = np.linalg.norm(V[E[:, 0]] - V[E[:, 1]], axis=1)
    G = vertex_adjacency(E, n, w)
    dist = dijkstra(G, directed=False, indices=mask_loop, min_only=True, limit=radius * 1.0001)
    band = np.flatnonzero(np.isfinite(dist) & (dist > 0))
    band = band[~is_cp[band]]
    if len(band) == 0:
        return D
    shore = np.zeros(n, bool)
    shore[mask_loop] = True
    # unknowns: band vertices; Dirichlet: shore (D, u=1), everything else 0
    idx = -np.ones(n, np.int64)
    idx[band] = np.arange(len(band))
    A = vertex_adjacency(E, n)
    deg = np.asarray(A.sum(axis=1)).ravel()
    Abb = A[band][:, band]
    M = (sp.diags(deg[band]) - Abb).tocsc()
    ub = np.zeros(n)
    ub[mask_loop] = 1.0
    ub[is_cp] = 1.0  # CPs are shore points with zero displacement
    Ab_all = A[band]
    rhs = np.column_stack([Ab_all @ ub, Ab_all @ D])
    X = splu(M).solve(rhs)
    u = np.clip(X[:, 0], 1e-12, 1.0)
    h = X[:, 1:]
    s = 3 * u**2 - 2 * u**3
    D = D.copy()
    D[band] = h / u[:, None] * s[:, None]
    return D


def _merge_candidates(V, body_loop, mask_loop, is_cp, vertex_tol, pinch_tol, max_move):
    """Candidate merges (mask vertex, body vertex, distance) where the shores touch.

    (a) mutual nearest shore vertices closer than ``vertex_tol``;
    (b) a mask-shore vertex closer than ``pinch_tol`` to a body-shore edge:
        it merges into the nearer end of that edge;
    (c) a body-shore vertex closer than ``pinch_tol`` to a mask-shore edge:
        the nearer end of that edge merges into it.
    (b) and (c) move a mask vertex tangentially by at most ``max_move``.
    CPs are never merged here (see :func:`facelift.surgery.bridge.attach_cps`).
    """
    out = []
    Lb, Lm = len(body_loop), len(mask_loop)
    if Lb < 2 or Lm < 2:
        return out
    tb = cKDTree(V[body_loop])
    tm = cKDTree(V[mask_loop])
    d1, i1 = tb.query(V[mask_loop])
    _, i2 = tm.query(V[body_loop])
    mutual = np.flatnonzero((i2[i1] == np.arange(Lm)) & (d1 < vertex_tol))
    for k in mutual.tolist():
        m, b = int(mask_loop[k]), int(body_loop[i1[k]])
        if not is_cp[m]:  # a CP touching the body shore is facelift.surgery.bridge.attach_cps's business
            out.append((m, b, d1[k]))
    if pinch_tol > 0:
        mv = np.flatnonzero(~is_cp[mask_loop])
        if len(mv):
            d, j, t, _ = _closest_on_segments(V[mask_loop[mv]], V[body_loop], V[np.roll(body_loop, -1)])
            near = np.where(t < 0.5, body_loop[j], np.roll(body_loop, -1)[j])
            for k in np.flatnonzero(d < pinch_tol).tolist():
                m, b = int(mask_loop[mv[k]]), int(near[k])
                dd = float(np.linalg.norm(V[m] - V[b]))
                if dd < max_move:
                    out.append((m, b, dd))
        d, j, t, _ = _closest_on_segments(V[body_loop], V[mask_loop], V[np.roll(mask_loop, -1)])
        e0 = mask_loop[j]
        e1 = np.roll(mask_loop, -1)[j]
        near = np.where(t < 0.5, e0, e1)
        other = np.where(t < 0.5, e1, e0)
        near = np.where(is_cp[near], other, near)
        for k in np.flatnonzero(d < pinch_tol).tolist():
            m, b = int(near[k]), int(body_loop[k])
            if is_cp[m]:
                continue
            dd = float(np.linalg.norm(V[m] - V[b]))
            if dd < max_move:
                out.append((m, b, dd))
    return out


def _merge_close(V, F, body_loop, mask_loop, is_cp, vertex_tol, pinch_tol, max_move, check_intersections):
    """Vertex map merging mask-shore vertices into the body shore where the shores touch.

    Candidates from :func:`_merge_candidates`, taken greedily by distance,
    each vertex at most once.  Merges that flip a face (normal turning by
    more than 90 degrees), make an edge non-manifold, break orientation or
    create a triangle intersection are undone.
    """
    n = len(V)
    vm = np.arange(n, dtype=np.int64)
    cand = _merge_candidates(V, body_loop, mask_loop, is_cp, vertex_tol, pinch_tol, max_move)
    if not cand:
        return vm
    cand = [c for c in cand if c[0] != c[1]]  # a CP already on both shores
    if not cand:
        return vm
    a, b = _pick_merges(V, cand, body_loop, mask_loop, pinch_tol)
    active = np.ones(len(a), bool)
    # intersections of the faces at the merge candidates before merging are not blamed (looked up once, if needed)
    guard = NewIntersections(V, F, faces=faces_with_vertices(F, np.r_[a, b], n)) if check_intersections else None

    def undo(bad, _round):
        culprit = active & (np.isin(b, bad) | np.isin(a, bad))
        if not culprit.any():
            return False
        active[culprit] = False
        return True

    if not undo_until_clean(lambda _round: _merge_problems(V, F, a[active], b[active], guard), undo, max_rounds=8):
        active[:] = False  # could not settle: merge nothing
    vm = np.arange(n, dtype=np.int64)
    vm[a[active]] = b[active]
    if active.any():
        log.info("adapt_shores: merged %d mask-shore vertices into the body shore", int(active.sum()))
    return vm


def _pick_merges(V, cand, body_loop, mask_loop, pinch_tol):
    """Merges ``(a, b)`` (mask vertex ``a[i]`` into body vertex ``b[i]``) taken greedily by distance from ``cand``.

    Each vertex is used at most once, and a merge must not lay a mask-shore
    edge across another body-shore vertex (within ``pinch_tol``).
    """
    cand.sort(key=lambda c: c[2])
    # a merge must not lay a mask-shore edge across another body-shore vertex
    # (that vertex would then sit on the edge: a T-junction the fill can only close with a sliver)
    Lm = len(mask_loop)
    pos_m = {int(v): k for k, v in enumerate(mask_loop.tolist())}
    btree = cKDTree(V[body_loop])

    def grazes(m, b_, cur):
        k = pos_m[m]
        for nbr in (int(mask_loop[(k - 1) % Lm]), int(mask_loop[(k + 1) % Lm])):
            p, q = V[b_], V[cur.get(nbr, nbr)]
            mid, half = 0.5 * (p + q), 0.5 * np.linalg.norm(q - p)
            for j in btree.query_ball_point(mid, half + pinch_tol):
                w = int(body_loop[j])
                if w in (b_, cur.get(nbr, nbr)):
                    continue
                pq = q - p
                t = np.clip((V[w] - p) @ pq / max(pq @ pq, 1e-300), 0.0, 1.0)
                if 0.0 < t < 1.0 and np.linalg.norm(V[w] - (p + t * pq)) < pinch_tol:
                    return True
        return False

    used = set()
    cur: dict[int, int] = {}
    a, b = [], []
    for src, dst, _ in cand:
        if src in used or dst in used:
            continue
        if pinch_tol > 0 and src in pos_m and grazes(src, dst, cur):
            continue
        used.add(src)
        used.add(dst)
        cur[src] = dst
        a.append(src)
        b.append(dst)
    return np.array(a, np.int64), np.array(b, np.int64)


def _merge_problems(V, F, a, b, guard):
    """Vertices where merging ``a[i]`` into ``b[i]`` (moving it there) breaks the mesh: sorted (k,) int64.

    A merge may not make an edge non-manifold, repeat a half-edge (break the
    orientation), turn a face by more than 90 degrees, or (with ``guard``, a
    :class:`~facelift.geometry.intersections.NewIntersections` of ``V, F``)
    create a triangle intersection; the last is tested only when the others
    pass.
    """
    n = len(V)
    vm = np.arange(n, dtype=np.int64)
    vm[a] = b
    Vt = V.copy()
    Vt[a] = V[b]
    keep = surviving_faces(F, vm)
    G = vm[F[keep]]
    touched = faces_with_vertices(G, b, n)
    # every face at a merged vertex is in `touched`, so its edges are counted fully there
    Gt = G[touched]
    E, cnt = edge_face_counts(Gt)
    bad_v = set(np.unique(E[cnt > 2]).tolist())
    bad_v |= set(np.unique(repeated_halfedges(Gt)).tolist())
    N1 = face_normals(Vt, Gt)
    N0 = face_normals(V, F[np.flatnonzero(keep)[touched]])  # the same rows of face_normals(V, F)
    flip = np.einsum("ij,ij->i", N1, N0) <= 0.0
    bad_v |= set(np.unique(Gt[flip]).tolist())
    if not bad_v and guard is not None and touched.any():
        new_pairs = guard.pairs(Vt, G, faces=touched, origin=np.flatnonzero(keep))
        if len(new_pairs):
            bad_v |= set(np.unique(G[np.unique(new_pairs.ravel())]).tolist())
    return np.array(sorted(bad_v), np.int64)


def sewn_pairs(V, F, face_kind) -> np.ndarray:
    """``(k, 2)``: the self-intersecting pairs with a face the sewing put in (every kind but the body's).

    :func:`facelift.geometry.intersections.self_intersections` with those faces: every intersecting pair
    with one of them, whichever grid finds it (each pair is tested once, by the same rule, with the whole
    mesh's touching distance), so the pairs of a smaller set of faces (the mask's, :func:`untangle_mask`)
    are these pairs with a face in it.
    """
    return self_intersections(V, F, faces=np.asarray(face_kind) != FaceKind.BODY)


def repair_intersections(V, F, face_kind, *, rounds=4, weight="equilateral", protect_kinds=(FaceKind.BODY,),
                         pairs=None):
    """Remove self-intersections left by sewing: cut them out and fill again.

    Paper III-C: "We take great care in avoiding triangle intersections".
    Where bridges, shore moves and fills still cross (typically a needle-thin
    hole where the mask shore runs along the body shore at a grazing angle),
    the intersecting faces that are not of a protected kind (the body by
    default), grown by ``r`` vertex rings in round ``r``, are removed and the
    holes they leave are filled with :func:`fill_holes` (no new vertices).

    Parameters
    ----------
    V : (n, 3) float
    F : (m, 3) int
    face_kind : (m,) int8, :class:`~facelift.surgery.kinds.FaceKind` values
    rounds : at most this many remove-and-fill rounds
    protect_kinds : kinds never removed unless a round finds nothing else to remove
    pairs : (k, 2) int, optional
        ``self_intersections(V, F, faces=face_kind != FaceKind.BODY)`` if already known (:func:`sewn_pairs`
        of these very ``V, F, face_kind``): the first round's pairs, not looked for again.

    Returns
    -------
    F2 : (m2, 3) int64
    face_kind2 : (m2,) int8 (refilled faces are ``FaceKind.FILL``)
    remaining : int, self-intersecting pairs left
    """
    F = np.asarray(F, np.int64)
    kind = np.asarray(face_kind, np.int8)
    # the input body is taken as clean: only pairs with a sewn face can be new
    pairs = sewn_pairs(V, F, kind) if pairs is None else np.asarray(pairs, np.int64).reshape(-1, 2)
    for r in range(1, rounds + 1):
        if len(pairs) == 0:
            break
        bad = np.zeros(len(F), bool)
        bad[np.unique(pairs)] = True
        cand = bad & ~np.isin(kind, protect_kinds)
        if not cand.any():
            cand = bad
        verts = np.zeros(len(V), bool)
        verts[F[cand].ravel()] = True
        remove = cand.copy()
        for _ in range(r):
            grow = verts[F].any(axis=1) & ~np.isin(kind, protect_kinds)
            remove |= grow
            verts[F[remove].ravel()] = True
        F_keep, k_keep = F[~remove], kind[~remove]
        try:
            _, F2, _ = fill_holes(V, F_keep, weight=weight, check_intersections=True)
        except (SurgeryError, MeshError):  # a hole this round cannot fill (or a pinched one): grow next round
            continue
        F, kind = F2, np.concatenate([k_keep, np.full(len(F2) - len(F_keep), FaceKind.FILL, np.int8)])
        pairs = self_intersections(V, F, faces=kind != FaceKind.BODY)
    return F, kind, int(len(pairs))


def reattach_vertices(V, F, face_kind, vertices):
    """Put back on the surface the ``vertices`` that no face uses any more.

    Hole filling adds no vertex (paper III-C), so a CP whose faces were all
    cut out by :func:`repair_intersections` would be left off the surface.
    Each such vertex moves to the closest point of the mesh and splits the
    face it lands in (1 -> 3) or, on an edge, the two faces of that edge
    (2 -> 4).  The new faces lie in the planes of the faces they replace and
    cover exactly the same surface, so they can make no new intersection.

    Parameters
    ----------
    V : (n, 3) float
    F : (m, 3) int
    face_kind : (m,) int8
    vertices : (k,) int, the vertices that must be on the surface

    Returns
    -------
    V2 : (n, 3) float, the reattached vertices moved onto the surface
    F2 : (m2, 3) int64
    face_kind2 : (m2,) int8, new faces take the kind of the face they split
    moved : dict, vertex -> distance moved (same units as ``V``)
    """
    import igl

    V = np.array(V, dtype=np.float64, copy=True)
    F = np.asarray(F, np.int64)
    kind = np.asarray(face_kind, np.int8)
    moved = {}
    used = np.zeros(len(V), bool)  # the vertices a face uses (a reattached one then is, nothing else changes)
    used[F.ravel()] = True
    for v in np.asarray(vertices, np.int64):
        if used[v]:
            continue
        used[v] = True  # every branch below gives it faces
        d2, f, C = igl.point_mesh_squared_distance(V[v][None], V, F)
        f, c = int(f[0]), C[0]
        a, b, d = F[f]
        bary = igl.barycentric_coordinates(c[None], V[a][None], V[b][None], V[d][None]).ravel()
        small = bary < 1e-3
        V[v] = c
        moved[int(v)] = float(np.sqrt(d2[0]))
        if small.sum() == 0:
            new = np.array([[a, b, v], [b, d, v], [d, a, v]])
            F = np.vstack([np.delete(F, f, axis=0), new])
            kind = np.concatenate([np.delete(kind, f), np.full(3, kind[f], np.int8)])
            continue
        if small.sum() >= 2:  # at a corner: step a little inside the face rather than merge two vertices
            w = np.where(small, 0.02, 0.96 / max(1, int((~small).sum())))
            V[v] = w @ V[[a, b, d]]
            moved[int(v)] = float(np.linalg.norm(V[v] - c) + np.sqrt(d2[0]))
            new = np.array([[a, b, v], [b, d, v], [d, a, v]])
            F = np.vstack([np.delete(F, f, axis=0), new])
            kind = np.concatenate([np.delete(kind, f), np.full(3, kind[f], np.int8)])
            continue
        # on the edge opposite the small coordinate: split both faces of that edge
        corners = [a, b, d]
        k = int(np.flatnonzero(small)[0])
        p, q = corners[(k + 1) % 3], corners[(k + 2) % 3]  # edge p -> q in face f, opposite corners[k]
        r = corners[k]
        g = np.flatnonzero((F[:, 0] == q) & (F[:, 1] == p) | (F[:, 1] == q) & (F[:, 2] == p) | (F[:, 2] == q) & (F[:, 0] == p))
        new = [[p, v, r], [v, q, r]]
        drop = [f]
        kinds = [kind[f], kind[f]]
        if len(g) == 1:
            g = int(g[0])
            s = int(np.setdiff1d(F[g], [p, q])[0])
            new += [[q, v, s], [v, p, s]]
            drop.append(g)
            kinds += [kind[g], kind[g]]
        F = np.vstack([np.delete(F, drop, axis=0), np.array(new, np.int64)])
        kind = np.concatenate([np.delete(kind, drop), np.array(kinds, np.int8)])
    return V, F, kind, moved


def untangle_mask(V, F, face_kind, fixed, *, rounds=8, step=0.5, kinds=(1,), pairs=None):
    """Resolve self-intersections among mask faces by moving their vertices, never removing faces.

    The reshaped template can fold onto itself where the pyramids squeeze it
    (eyelids, the corners of the eyes and mouth); :func:`repair_intersections`
    would cut such faces out and fill the hole, leaving a coarse patch inside
    the face.  Instead, the free vertices of the intersecting mask faces take
    umbrella-Laplacian steps ``x += step (mean(N(x)) - x)``, their region
    growing by one vertex ring per round, until no pair of faces of ``kinds``
    intersects (or ``rounds`` are spent).  Paper III-C: "We take great care
    in avoiding triangle intersections".

    Parameters
    ----------
    V : (n, 3) float
    F : (m, 3) int
    face_kind : (m,) int8
    fixed : (k,) int
        Vertices that must not move (the CPs).
    kinds : kinds of faces whose mutual intersections are resolved (the mask).
    pairs : (k, 2) int, optional
        The self-intersecting pairs of ``V, F`` with a face in a set holding every face of ``kinds``
        (:func:`sewn_pairs`), if already known: the first check takes those of two ``kinds`` faces among
        them instead of looking again (the same pairs).

    Returns
    -------
    V2 : (n, 3) float
        ``V`` with the moved vertices.
    moved : int
        Vertices moved.
    remaining : int
        Intersecting pairs among faces of ``kinds`` left.
    """
    from facelift.geometry.intersections import self_intersections

    V = np.array(V, dtype=np.float64, copy=True)
    F = np.asarray(F, np.int64)
    sel = np.isin(face_kind, kinds)
    pin = np.zeros(len(V), bool)
    pin[np.asarray(fixed, np.int64)] = True

    def tangled():
        p = self_intersections(V, F, faces=sel)
        return p[sel[p].all(axis=1)] if len(p) else p

    if pairs is None:
        pairs = tangled()
    else:  # every pair with a face in sel is among them (a superset of faces tested)
        pairs = np.asarray(pairs, np.int64).reshape(-1, 2)
        pairs = pairs[sel[pairs].all(axis=1)] if len(pairs) else pairs
    if len(pairs) == 0:
        return V, 0, 0
    # umbrella neighbours of every vertex (sparse adjacency)
    import scipy.sparse as sp

    e = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    A = sp.coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(len(V), len(V))).tocsr()
    A = ((A + A.T) > 0).astype(np.float64)
    deg = np.asarray(A.sum(axis=1)).ravel()
    in_sel = np.zeros(len(V), bool)
    in_sel[F[sel].ravel()] = True
    region = np.zeros(len(V), bool)
    region[F[np.unique(pairs)].ravel()] = True
    moved = np.zeros(len(V), bool)
    for _ in range(rounds):
        free = region & in_sel & ~pin
        idx = np.flatnonzero(free)
        if len(idx) == 0:
            break
        avg = (A[idx] @ V) / np.maximum(deg[idx], 1)[:, None]
        V[idx] += step * (avg - V[idx])
        moved[idx] = True
        pairs = tangled()
        if len(pairs) == 0:
            break
        region |= (A @ region.astype(np.float64)) > 0  # one more ring
        region[F[np.unique(pairs)].ravel()] = True
    return V, int(moved.sum()), int(len(pairs))


def unfold_patches(V, F, filled, *, max_rounds=8) -> tuple[np.ndarray, int]:
    """``(F, flips)``: hole-patch faces folded flat onto a neighbour unfolded by edge flips (issue 9).

    A patch face ``(a, b, c)`` folded about ``ab`` onto its neighbour
    ``(b, a, d)`` (normals nearly opposite: a dihedral fold of
    :func:`facelift.geometry.quality.folded_pairs`, where a shore vertex ``c``
    lies on the face across the hole) becomes ``(a, d, c), (d, b, c)``: the
    quad's other diagonal (Lawson's flip), which lies in the neighbour's plane
    instead of doubling back over it.  A flip is kept only if it lowers the
    number of folded pairs at the six faces around the quad, ``cd`` is not
    already an edge and neither new face has zero area; each row keeps its
    place (and its kind).  ``filled``: ``(m,) bool``, the patch faces.
    """
    F = np.array(F, dtype=np.int64)
    filled = np.asarray(filled, bool)
    flips = 0
    for _ in range(max_rounds):
        dih, _sheets = folded_pairs(V, F, faces=filled)
        if len(dih) == 0:
            break
        done = 0
        for f, g in dih.tolist():
            a_b = np.intersect1d(F[f], F[g])
            if len(a_b) != 2:
                continue
            # orient: f = (a, b, c) with ab its shared edge in f's order
            r = int(np.flatnonzero(~np.isin(F[f], a_b))[0])
            c, a, b = F[f, r], F[f, (r + 1) % 3], F[f, (r + 2) % 3]
            d = int(F[g][~np.isin(F[g], a_b)][0])
            if np.any(np.isin(F, [c]).any(axis=1) & np.isin(F, [d]).any(axis=1)):
                continue  # cd is already an edge
            nb_faces = np.flatnonzero(np.isin(F, [a, b, c, d]).sum(axis=1) >= 2)
            before = sum(len(x) for x in folded_pairs(V, F, faces=nb_faces))
            old_f, old_g = F[f].copy(), F[g].copy()
            F[f] = (a, d, c)
            F[g] = (d, b, c)
            n1 = np.cross(V[d] - V[a], V[c] - V[a])
            n2 = np.cross(V[b] - V[d], V[c] - V[d])
            after = sum(len(x) for x in folded_pairs(V, F, faces=nb_faces))
            if after < before and np.linalg.norm(n1) > 0 and np.linalg.norm(n2) > 0:
                done += 1
            else:
                F[f], F[g] = old_f, old_g
        flips += done
        if done == 0:
            break
    return F, flips


def _min_angle_deg(P):
    """``(k,)`` the smallest corner angle (degrees) of triangles ``P (k, 3, 3)``."""
    e = [P[:, (i + 1) % 3] - P[:, i] for i in range(3)]
    out = np.full(len(P), 180.0)
    for i in range(3):
        a, b = -e[(i - 1) % 3], e[i]
        c = np.einsum("ij,ij->i", a, b) / np.maximum(np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1), 1e-300)
        out = np.minimum(out, np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))
    return out


def flip_flat_fills(V, F, face_kind, *, min_angle_deg: float = 0.5):
    """``(F, n_flipped)``: fill triangles flat as a needle (a corner below ``min_angle_deg``) flipped with their neighbour.

    A hole whose boundary has three nearly collinear vertices (a raw hull's voxel steps can give one) may be
    closed by a zero-area triangle, which the checks count as degenerate.  The triangle's longest edge is
    flipped (Lawson's edge flip) with the fill triangle across it when that raises the pair's smallest angle
    and the new edge is not already an edge: the same surface, no vertex moved, orientation kept.  Only
    ``FILL`` faces on both sides are touched.
    """
    F = np.array(F, dtype=np.int64, copy=True)
    kind = np.asarray(face_kind)
    fill = np.flatnonzero(kind == FaceKind.FILL)
    if len(fill) == 0:
        return F, 0
    bad = fill[_min_angle_deg(V[F[fill]]) < min_angle_deg]
    if len(bad) == 0:
        return F, 0
    # directed edge -> face, over the fill faces (the neighbour must be one)
    he = {}
    for f in fill:
        a, b, c = (int(x) for x in F[f])
        he[(a, b)] = f
        he[(b, c)] = f
        he[(c, a)] = f
    # whether an edge is one of F's: the edges as they were, changed by the flips made so far.  Only edges between
    # a bad face's vertex and its fill neighbours' are asked for: the faces round those vertices, found in one
    # vectorised pass (not a set of every edge of the part, 0.2-0.4 s at 1M triangles, nor a scan of F per
    # question, 70 ms each at 1M)
    cand = np.unique(np.concatenate([F[bad].ravel()] + [F[g].ravel() for g in
                                                        {he.get((int(y), int(x))) for f in bad
                                                         for x, y in zip(F[f], np.roll(F[f], -1))} - {None}]))
    F0 = F.copy()
    rows = np.flatnonzero(np.isin(F0, cand).any(axis=1))
    around: dict = {int(x): set() for x in cand}
    for r in rows:
        for x in F0[r]:
            if int(x) in around:
                around[int(x)].add(int(r))
    flipped = {}

    def is_edge(x, y):
        key = (min(x, y), max(x, y))
        if key in flipped:
            return flipped[key]
        if x in around:  # every face round x, as they were: a face holding both has the edge
            return any(y in F0[r] for r in around[x])
        return bool(np.any((F0 == x).any(axis=1) & (F0 == y).any(axis=1)))  # (a vertex a flip brought: rare)

    n = 0
    for f in bad:
        tri = F[f]
        L = np.linalg.norm(V[np.roll(tri, -1)] - V[tri], axis=1)
        k = int(np.argmax(L))
        u, w, b = int(tri[k]), int(tri[(k + 1) % 3]), int(tri[(k + 2) % 3])
        g = he.get((w, u))
        if g is None or g == f:
            continue
        d = [int(x) for x in F[g] if x not in (u, w)]
        if len(d) != 1 or d[0] == b or is_edge(b, d[0]):
            continue
        d = d[0]
        new = np.array([[b, u, d], [d, w, b]])
        old_min = _min_angle_deg(V[np.array([F[f], F[g]])]).min()
        if _min_angle_deg(V[new]).min() <= old_min:
            continue
        N_old = np.cross(V[F[g][1]] - V[F[g][0]], V[F[g][2]] - V[F[g][0]])
        if (np.cross(V[new[:, 1]] - V[new[:, 0]], V[new[:, 2]] - V[new[:, 0]]) @ N_old <= 0).any():
            continue  # would turn a face over
        for x, y in ((u, w), (w, b), (b, u), (w, u), (u, d), (d, w)):
            he.pop((x, y), None)
        flipped[(min(u, w), max(u, w))] = False
        flipped[(min(b, d), max(b, d))] = True
        F[f], F[g] = new
        for t, face in ((new[0], f), (new[1], g)):
            for i in range(3):
                he[(int(t[i]), int(t[(i + 1) % 3]))] = face
        n += 1
    return F, n
