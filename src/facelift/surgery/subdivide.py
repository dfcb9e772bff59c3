"""Selective butterfly subdivision with a conforming (red-green) border.

Paper III-B: the body's head triangles are subdivided "using Dyn's butterfly
scheme" so that their resolution matches the template's, before the external
CPs are snapped to the body.  Only the selected faces are refined 1-to-4
(red); their neighbours are closed without T-junctions (green: 1-to-2).

The scheme is interpolating: original vertices keep their indices and their
positions, new vertices are appended, one per split edge.

New vertex rules (edge ``(a, b)``, faces ``(a, b, c)`` and ``(b, a, d)``):

* both endpoints regular (interior, valence 6) -- Dyn, Levin and Gregory
  (1990) 8-point butterfly with tension ``w = 1/16``::

      p = 1/2 (a + b) + 2w (c + d) - w (e1 + e2 + e3 + e4)

  where ``e1..e4`` are the vertices across the four other edges of the two
  faces (the "wings");
* an endpoint ``a`` irregular (interior, valence ``k != 6``) -- Zorin,
  Schroeder and Sweldens (1996)::

      p = 3/4 a + sum_j s_j v_j,   v_0 = b, v_j the one-ring of a in order,
      k >= 5: s_j = (1/4 + cos(2 pi j / k) + 1/2 cos(4 pi j / k)) / k
      k = 4:  s = (3/8, 0, -1/8, 0)
      k = 3:  s = (5/12, -1/12, -1/12)

  averaged over both endpoints when both are irregular;
* boundary edge -- the 4-point scheme ``p = 9/16 (a + b) - 1/16 (a- + b+)``
  with ``a-, b+`` the neighbours along the boundary;
* an interior edge whose regular-valence stencil needs a wing across a
  boundary edge ``(x, y)`` of a face ``(x, y, o)`` uses the regular-lattice
  reflection ``x + y - o`` for it (exact on planar regular grids).
"""

from __future__ import annotations

import numpy as np

from facelift.errors import MeshError
from facelift.geometry.mesh import mean_edge_length
from facelift.geometry.topology import edge_groups

__all__ = ["butterfly_subdivide", "refine_to_edge_length"]

_W = 1.0 / 16.0


# --------------------------------------------------------------------------
# half-edge connectivity on plain arrays
#
# Half-edge h = i * m + f runs from F[f, i] to F[f, (i + 1) % 3] (the row order
# of facelift.geometry.topology.edges_of); next(h) = ((i + 1) % 3) * m + f.


class _HalfEdges:
    __slots__ = ("m", "n", "tail", "head", "twin", "edge", "E", "rep")

    def __init__(self, F: np.ndarray, n: int):
        m = len(F)
        self.m, self.n = m, n
        groups = edge_groups(F, n)  # half-edges grouped by undirected edge, lexicographic edge order
        tail, head = groups.he[:, 0], groups.he[:, 1]
        self.tail, self.head = tail, head
        order, new, count = groups.order, groups.new_edge, groups.count
        if np.any(count > 2):
            g = int(np.flatnonzero(count > 2)[0])
            h = order[groups.start[g]]
            raise MeshError(
                f"non-manifold edge ({int(min(tail[h], head[h]))}, {int(max(tail[h], head[h]))}) shared by {int(count[g])} faces"
            )
        self.edge = groups.halfedge_edge
        first = order[new]  # one half-edge per edge
        self.E = groups.edges
        twin = np.full(len(tail), -1, dtype=np.int64)
        pair = np.flatnonzero(~new)  # sorted positions whose predecessor has the same key
        h1, h0 = order[pair], order[pair - 1]
        same = tail[h1] == tail[h0]
        if np.any(same):
            i = int(np.argmax(same))
            raise MeshError(
                f"faces {int(h0[i] % m)} and {int(h1[i] % m)} traverse edge ({int(tail[h1[i]])}, "
                f"{int(head[h1[i]])}) in the same direction (inconsistent orientation)"
            )
        twin[h1], twin[h0] = h0, h1
        self.twin = twin
        self.rep = first

    def nxt(self, h):
        m = self.m
        return (h + m) % (3 * m)

    def prv(self, h):
        m = self.m
        return (h + 2 * m) % (3 * m)

    def opp(self, h):
        """The vertex of h's face not on h."""
        return self.head[self.nxt(h)]


class _Rings:
    """Ordered one-rings (spokes in cyclic order) of the vertices in ``need``.

    Spokes of vertex ``a`` are its outgoing half-edges; only those of needed
    vertices are ranked (``pos``, -1 elsewhere), by pointer jumping along the
    ccw successor ``a->x`` in face ``(a, x, y)`` -> ``a->y = twin(y->a)``.
    """

    def __init__(self, he: _HalfEdges, need: np.ndarray):
        n = he.n
        tail = he.tail
        self.valence_out = np.bincount(tail, minlength=n)  # outgoing half-edges
        # boundary vertices: tail or head of a half-edge without twin
        bnd_he = np.flatnonzero(he.twin < 0)
        self.boundary = np.zeros(n, dtype=bool)
        self.boundary[tail[bnd_he]] = True
        self.boundary[he.head[bnd_he]] = True
        self.valence = self.valence_out + self.boundary  # number of neighbours
        # boundary neighbours for the 4-point rule (manifold boundary: one in, one out)
        self.bnd_next = np.full(n, -1, dtype=np.int64)
        self.bnd_prev = np.full(n, -1, dtype=np.int64)
        bt, bh = tail[bnd_he], he.head[bnd_he]
        dup = np.bincount(bt, minlength=n) > 1
        if np.any(dup & need):
            raise MeshError(f"non-manifold boundary at vertex {int(np.flatnonzero(dup & need)[0])}")
        self.bnd_next[bt] = bh
        self.bnd_prev[bh] = bt
        # spokes of the needed vertices, grouped by tail (CSR over all vertices)
        hs = np.flatnonzero(need[tail])
        hs = hs[np.argsort(tail[hs])]
        cnt = np.bincount(tail[hs], minlength=n)
        start = np.zeros(n + 1, dtype=np.int64)
        np.cumsum(cnt, out=start[1:])
        self.order, self.start = hs, start
        # local indices 0..len(hs)-1; successor in local indices
        loc = np.full(len(tail), -1, dtype=np.int64)
        loc[hs] = np.arange(len(hs))
        th = tail[hs]
        interior = ~self.boundary[th]
        ar = np.arange(len(hs))
        root = start[th]  # the first spoke of each vertex in CSR order
        is_root = ar == root
        succ = loc[he.twin[he.prv(hs)].clip(min=0)]
        term = is_root | ~interior
        nxt = np.where(term, ar, succ)
        dist = np.where(term, 0, 1).astype(np.int64)
        vmax = int(cnt.max()) if len(hs) else 1
        for _ in range(int(np.ceil(np.log2(max(vmax, 2)))) + 1):
            dist = dist + dist[nxt]
            nxt = nxt[nxt]
        broken = interior & (nxt != root)
        if np.any(broken):
            v = int(th[np.flatnonzero(broken)[0]])
            raise MeshError(f"non-manifold vertex {v} (its faces form more than one fan)")
        k = cnt[th]
        self.pos = np.full(len(tail), -1, dtype=np.int64)
        self.pos[hs] = np.where(interior, (k - dist) % np.maximum(k, 1), -1)  # ccw index from root


def _zorin_weights(k: np.ndarray, j: np.ndarray) -> np.ndarray:
    """Zorin et al. (1996) stencil weight ``s_j`` for valence ``k`` (vectorised)."""
    k = k.astype(np.float64)
    t = 2.0 * np.pi * j / k
    w = (0.25 + np.cos(t) + 0.5 * np.cos(2.0 * t)) / k
    w = np.where(k == 4, np.choose(j % 4, [3 / 8, 0.0, -1 / 8, 0.0]), w)
    w = np.where(k == 3, np.where(j == 0, 5 / 12, -1 / 12), w)
    return w


def _edge_points(V: np.ndarray, he: _HalfEdges, rings: _Rings, h: np.ndarray) -> np.ndarray:
    """Butterfly positions of the new vertices on the edges of half-edges ``h``."""
    a, b = he.tail[h], he.head[h]
    t = he.twin[h]
    out = np.empty((len(h), 3))
    bnd = t < 0
    # boundary edges: 4-point scheme
    if np.any(bnd):
        hb = h[bnd]
        ab, bb = he.tail[hb], he.head[hb]
        # surface on the left of a -> b: the boundary runs a -> b, so a's
        # predecessor and b's successor along the boundary
        ap, bn = rings.bnd_prev[ab], rings.bnd_next[bb]
        out[bnd] = 9 / 16 * (V[ab] + V[bb]) - 1 / 16 * (V[ap] + V[bn])
    inn = ~bnd
    if not np.any(inn):
        return out
    hi, ti = h[inn], t[inn]
    ai, bi = a[inn], b[inn]
    irr_a = ~rings.boundary[ai] & (rings.valence[ai] != 6)
    irr_b = ~rings.boundary[bi] & (rings.valence[bi] != 6)
    reg = ~(irr_a | irr_b)
    res = np.empty((len(hi), 3))
    # regular: 8-point butterfly with (virtual) wings
    if np.any(reg):
        hr, tr = hi[reg], ti[reg]
        c, d = he.opp(hr), he.opp(tr)
        p = 0.5 * (V[he.tail[hr]] + V[he.head[hr]]) + 2 * _W * (V[c] + V[d])
        for x in (he.nxt(hr), he.prv(hr), he.nxt(tr), he.prv(tr)):
            tx = he.twin[x]
            real = tx >= 0
            wing = np.empty((len(x), 3))
            wing[real] = V[he.opp(tx[real])]
            xv = x[~real]
            wing[~real] = V[he.tail[xv]] + V[he.head[xv]] - V[he.opp(xv)]
            p -= _W * wing
        res[reg] = p
    # irregular: Zorin stencils of the irregular interior endpoints, averaged
    irr = ~reg
    if np.any(irr):
        hq = hi[irr]
        tq = ti[irr]
        ia, ib = irr_a[irr], irr_b[irr]
        # (row, centre vertex, spoke centre -> other endpoint)
        rows = np.concatenate([np.flatnonzero(ia), np.flatnonzero(ib)])
        centre = np.concatenate([he.tail[hq[ia]], he.tail[tq[ib]]])
        spoke0 = np.concatenate([hq[ia], tq[ib]])
        k = rings.valence_out[centre]
        rep = np.repeat(np.arange(len(rows)), k)
        local = np.arange(len(rep)) - np.repeat(np.cumsum(k) - k, k)
        spokes = rings.order[rings.start[centre][rep] + local]
        j = (rings.pos[spokes] - rings.pos[spoke0][rep]) % k[rep]
        w = _zorin_weights(k[rep], j)
        nb = V[he.head[spokes]]
        acc = np.zeros((len(rows), 3))
        for ax in range(3):
            acc[:, ax] = np.bincount(rep, weights=w * nb[:, ax], minlength=len(rows))
        acc += 0.75 * V[centre]
        cnt = ia.astype(np.float64) + ib
        tot = np.zeros((len(hq), 3))
        np.add.at(tot, rows, acc)
        res[irr] = tot / cnt[:, None]
    out[inn] = res
    return out


def butterfly_subdivide(V, F, face_mask):
    """One level of selective butterfly subdivision with red-green closure.

    Paper III-B ("Dyn's butterfly scheme [6]", head triangles only).

    Parameters
    ----------
    V : (n, 3) float
    F : (m, 3) int
        An edge-manifold, consistently oriented triangle mesh (open or closed).
    face_mask : (m,) bool
        Faces to refine 1-to-4.

    Returns
    -------
    V2 : (n2, 3) float
        ``V2[:n] == V`` exactly; one new vertex per split edge after them.
    F2 : (m2, 3) int64
        Children grouped by parent, parents in order: an untouched face is
        copied, a red face gives 4 children ``(a, ab, ca), (ab, b, bc),
        (ca, bc, c), (ab, bc, ca)``, a green face (one split edge ``p -> q``
        opposite ``r``) gives ``(p, pq, r), (pq, q, r)``.  Orientation is kept.
    face_parent : (m2,) int64
        Face of ``F`` each row of ``F2`` comes from.
    new_vertex_edges : (n2 - n, 2) int64
        Endpoints (sorted) of the edge each new vertex splits, in the order of
        the new vertices (lexicographic in the endpoints).

    Notes
    -----
    Closure (red-green): the split edges are the edges of the selected faces;
    an unselected face with two or three split edges is promoted to red
    (all its edges split) and this is iterated until stable; the remaining
    faces with one split edge become green (1-to-2).  No T-junction remains:
    every split edge is split in every face that uses it.

    New positions: see the module docstring (8-point butterfly with
    ``w = 1/16`` at regular edges, Zorin et al. 1996 at irregular vertices,
    the 4-point scheme on boundaries).

    Raises
    ------
    MeshError
        On a non-manifold edge, inconsistent orientation, or a non-manifold
        vertex where a stencil needs its one-ring.
    """
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    face_mask = np.asarray(face_mask, dtype=bool)
    n, m = len(V), len(F)
    if F.size == 0:
        F = F.reshape(0, 3)
    if F.ndim != 2 or F.shape[1] != 3:
        raise ValueError(f"faces must have shape (m, 3), got {F.shape}")
    if face_mask.shape != (m,):
        raise ValueError(f"face_mask must have shape ({m},), got {face_mask.shape}")
    if m == 0 or not face_mask.any():
        return V.copy(), F.copy(), np.arange(m, dtype=np.int64), np.zeros((0, 2), dtype=np.int64)

    he = _HalfEdges(F, n)
    he_edge = he.edge.reshape(3, m)  # he_edge[i, f]: edge of half-edge i of face f
    split = np.zeros(len(he.E), dtype=bool)
    red = face_mask.copy()
    split[he_edge[:, red].ravel()] = True
    while True:
        cnt = split[he_edge].sum(axis=0)
        promote = ~red & (cnt >= 2)
        if not promote.any():
            break
        red |= promote
        split[he_edge[:, promote].ravel()] = True
    green = ~red & (cnt == 1)

    split_ids = np.flatnonzero(split)  # lexicographic edge order
    mid = np.full(len(he.E), -1, dtype=np.int64)
    mid[split_ids] = n + np.arange(len(split_ids))

    need = np.zeros(n, dtype=bool)
    need[he.E[split_ids].ravel()] = True
    rings = _Rings(he, need)
    newV = _edge_points(V, he, rings, he.rep[split_ids])

    # assemble children, grouped by parent
    nchild = np.where(red, 4, np.where(green, 2, 1))
    off = np.cumsum(nchild) - nchild
    F2 = np.empty((int(nchild.sum()), 3), dtype=np.int64)
    keep = ~red & ~green
    F2[off[keep]] = F[keep]
    r = np.flatnonzero(red)
    a, b, c = F[r, 0], F[r, 1], F[r, 2]
    ab, bc, ca = mid[he_edge[0, r]], mid[he_edge[1, r]], mid[he_edge[2, r]]
    F2[off[r]] = np.stack([a, ab, ca], 1)
    F2[off[r] + 1] = np.stack([ab, b, bc], 1)
    F2[off[r] + 2] = np.stack([ca, bc, c], 1)
    F2[off[r] + 3] = np.stack([ab, bc, ca], 1)
    g = np.flatnonzero(green)
    li = np.argmax(split[he_edge[:, g]], axis=0)  # local index of the split half-edge
    p = F[g, li]
    q = F[g, (li + 1) % 3]
    rr = F[g, (li + 2) % 3]
    pq = mid[he_edge[li, g]]
    F2[off[g]] = np.stack([p, pq, rr], 1)
    F2[off[g] + 1] = np.stack([pq, q, rr], 1)
    face_parent = np.repeat(np.arange(m, dtype=np.int64), nchild)
    V2 = np.concatenate([V, newV], axis=0)
    return V2, F2, face_parent, he.E[split_ids].copy()


def refine_to_edge_length(V, F, face_mask, target_edge: float, *, max_levels: int = 3,
                          tolerance: float = 1.2):
    """Butterfly-subdivide a region until its mean edge length matches a target.

    Paper III-B: "the triangles of the original mesh are subdivided so that
    their resolution matches better that of the neutral head mesh".

    Parameters
    ----------
    V : (n, 3) float
    F : (m, 3) int
    face_mask : (m,) bool
        The region to refine (the head faces).
    target_edge : float
        Target mean edge length (the template's), in the units of ``V``.
    max_levels : int, keyword-only
        At most this many levels.
    tolerance : float, keyword-only
        Stop when the region's mean edge length is ``<= tolerance * target_edge``.

    Returns
    -------
    V2 : (n2, 3) float
        ``V2[:n] == V``.
    F2 : (m2, 3) int64
    face_mask2 : (m2,) bool
        The refined region: the descendants of ``face_mask``.
    face_parent : (m2,) int64
        The face of the *input* ``F`` each face of ``F2`` descends from.

    Notes
    -----
    Level ``l`` halves the edges of the faces it refines: with ``e0`` the
    region's mean edge, about ``ceil(log2(e0 / (tolerance * target)))``
    levels are done.  The selection follows the children, graded at the
    border so that closure triangles are never split again (the classic
    red-green rule): from the second level on, a child is refined only if
    every face sharing a vertex with it is itself a child of a red face.
    The outermost ring of the region therefore keeps one level less.
    """
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    region = np.asarray(face_mask, dtype=bool).copy()
    if not target_edge > 0:
        raise ValueError(f"target_edge must be positive, got {target_edge}")
    parent = np.arange(len(F), dtype=np.int64)
    sel = region.copy()
    for _level in range(max_levels):
        if not sel.any() or mean_edge_length(V, F[region]) <= tolerance * target_edge:
            break
        V, F2, fp, _ = butterfly_subdivide(V, F, sel)
        nchild = np.bincount(fp, minlength=len(F))
        red_child = nchild[fp] == 4
        region = region[fp]
        parent = parent[fp]
        F = F2
        # graded selection: red children whose every vertex-neighbour face is a red child
        bad_v = np.zeros(len(V), dtype=bool)
        bad_v[F[~red_child].ravel()] = True
        sel = region & red_child & ~bad_v[F].any(axis=1)
    return V, F, region, parent
