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

Safe rule (:func:`safe_butterfly_subdivide`, what :func:`refine_to_edge_length`
does).  Interpolating schemes overshoot where the surface is not smooth at
the scale of its triangles.  On hulls meshed from blurred binary voxels the
folds sit next to slivers (a vertex near a grid point) and where the
butterfly point moves far from the edge midpoint; irregular valence and voxel
creases matter little (measured: ``benchmarks/bench_robustness.py --folds``).  The butterfly point is kept where it is safe; elsewhere it
falls back, per new vertex, in two stages:

1. *limited*: the displacement from the edge midpoint is capped at
   ``max_displacement`` times the edge length, ``p = m + d min(1, c |ab| / |d|)``;
2. *linear*: the new vertex is the edge midpoint ``m = (a + b) / 2``, for
   every split edge of a parent face whose children turn more than
   ``max_normal_turn_deg`` from the parent's normal, or whose children
   intersect a face they did not intersect before (their parents did not;
   :func:`facelift.geometry.intersections.self_intersections`, only the faces
   around moved vertices re-tested), repeated until no such face is left.

Linear insertion keeps every child inside its parent, so the refined mesh
has no self-intersection its input lacked.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from facelift.errors import MeshError
from facelift.geometry.mesh import mean_edge_length
from facelift.geometry.topology import edge_groups

__all__ = ["butterfly_subdivide", "midpoint_subdivide", "safe_butterfly_subdivide", "refine_to_edge_length", "refine_region", "Refinement",
           "repair_slivers",
           "FALLBACK"]

#: codes of :func:`safe_butterfly_subdivide`'s per-vertex rule
FALLBACK = {"butterfly": 0, "limited": 1, "linear": 2}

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
    plan = _plan(V, F, face_mask)
    if plan is None:  # nothing to split (empty mesh or empty selection)
        V = np.asarray(V, dtype=np.float64)
        F = np.asarray(F, dtype=np.int64).reshape(-1, 3)
        return V.copy(), F.copy(), np.arange(len(F), dtype=np.int64), np.zeros((0, 2), dtype=np.int64)
    return np.concatenate([plan.V, plan.butterfly], axis=0), plan.F2, plan.face_parent, plan.edges.copy()


def midpoint_subdivide(V, F, face_mask):
    """One level of selective midpoint subdivision: :func:`butterfly_subdivide`'s topology (red-green closure, the same
    children in the same order), every new vertex at its edge's midpoint.

    The refined surface is the input's, point for point: the children lie in their parents' planes, so the level adds
    no fold and no intersection, and the body keeps the shape it came with where an interpolating scheme would invent
    one between coarse samples (a heavily decimated hull: butterfly wrinkles over the back of the head).
    """
    plan = _plan(V, F, face_mask, points="midpoint")
    if plan is None:
        V = np.asarray(V, dtype=np.float64)
        F = np.asarray(F, dtype=np.int64).reshape(-1, 3)
        return V.copy(), F.copy(), np.arange(len(F), dtype=np.int64), np.zeros((0, 2), dtype=np.int64)
    return np.concatenate([plan.V, plan.butterfly], axis=0), plan.F2, plan.face_parent, plan.edges.copy()


@dataclass(frozen=True, eq=False)
class _Plan:
    """One level of red-green subdivision: the topology, and the butterfly points."""

    V: np.ndarray            # (n, 3) input positions
    F: np.ndarray            # (m, 3) input faces
    F2: np.ndarray           # (m2, 3) children, grouped by parent
    face_parent: np.ndarray  # (m2,)
    split_faces: np.ndarray  # (m,) bool: red or green parents (those with children that moved)
    face_new: np.ndarray     # (m, 3) new vertex (local index 0..k-1) on each edge of each face, -1 if not split
    edges: np.ndarray        # (k, 2) endpoints of each split edge
    butterfly: np.ndarray    # (k, 3) butterfly positions of the new vertices


def _plan(V, F, face_mask, *, points: str = "butterfly") -> _Plan | None:
    """The red-green closure of ``face_mask`` and the butterfly points (None if nothing is split).

    ``points="midpoint"``: the new vertices at their edges' midpoints (no stencil: :func:`midpoint_subdivide`).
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
        return None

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

    if points == "midpoint":
        newV = 0.5 * (V[he.E[split_ids, 0]] + V[he.E[split_ids, 1]])
    else:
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
    face_new = np.where(mid[he_edge.T] >= 0, mid[he_edge.T] - n, -1)
    return _Plan(V=V, F=F, F2=F2, face_parent=face_parent, split_faces=red | green, face_new=face_new,
                 edges=he.E[split_ids], butterfly=newV)


def safe_butterfly_subdivide(V, F, face_mask, *, max_displacement: float = 0.25,
                             max_normal_turn_deg: float = 60.0, check_intersections: bool = True,
                             max_rounds: int = 12):
    """One level of selective butterfly subdivision that never folds the surface.

    Paper III-B ("Dyn's butterfly scheme [6]", head triangles only), with the
    safe rule of the module docstring where the butterfly point is not safe.

    Parameters
    ----------
    V : (n, 3) float
    F : (m, 3) int
    face_mask : (m,) bool
        Faces to refine 1-to-4 (red-green closure as :func:`butterfly_subdivide`).
    max_displacement : float, keyword-only
        Cap of ``|p - m|`` as a fraction of the edge length ``|ab|``.
    max_normal_turn_deg : float, keyword-only
        A parent whose children turn more than this from its normal gets
        midpoints on all its split edges.
    check_intersections : bool, keyword-only
        Also fall back where children intersect faces their parents did not.
    max_rounds : int, keyword-only
        Rounds of the fold and intersection tests; after them every new
        vertex of a parent still involved is linear (always safe).

    Returns
    -------
    V2 : (n2, 3) float
        ``V2[:n] == V``.
    F2 : (m2, 3) int64
        As :func:`butterfly_subdivide` (the same topology).
    face_parent : (m2,) int64
    new_vertex_edges : (n2 - n, 2) int64
    rule : (n2 - n,) int8
        Per new vertex, :data:`FALLBACK` code: 0 butterfly, 1 limited, 2 linear.

    Notes
    -----
    ``p = m + d min(1, c |ab| / |d|)`` with ``m = (a + b) / 2``, ``d`` the
    butterfly point minus ``m``, ``c = max_displacement``; ``p = m`` where
    linear.  A child ``t`` of parent ``P`` folds if
    ``n_t . n_P < cos(max_normal_turn_deg)``.
    """
    plan = _plan(V, F, face_mask)
    if plan is None:
        V0, F0, fp, ne = butterfly_subdivide(V, F, face_mask)
        return V0, F0, fp, ne, np.zeros(0, np.int8)
    Va, Fa = plan.V, plan.F
    n = len(Va)
    a, b = Va[plan.edges[:, 0]], Va[plan.edges[:, 1]]
    mid = 0.5 * (a + b)
    d = plan.butterfly - mid
    lim = max_displacement * np.linalg.norm(b - a, axis=1)
    dn = np.linalg.norm(d, axis=1)
    scale = np.where(dn > lim, lim / np.maximum(dn, 1e-300), 1.0)
    rule = np.where(scale < 1.0, FALLBACK["limited"], FALLBACK["butterfly"]).astype(np.int8)
    safe = mid + d * scale[:, None]
    linear = np.zeros(len(mid), bool)
    cos_max = np.cos(np.radians(max_normal_turn_deg))
    children = np.flatnonzero(plan.split_faces[plan.face_parent])
    old_pairs = None
    if check_intersections:
        from facelift.geometry.intersections import self_intersections

        op = self_intersections(Va, Fa, faces=plan.split_faces)
        old_pairs = np.unique(op[:, 0] * np.int64(len(Fa)) + op[:, 1])
    n_parent = _unit_normals(Va, Fa)
    recheck = children  # children whose intersections are (re)tested this round
    for _round in range(max_rounds + 1):
        P = np.where(linear[:, None], mid, safe)
        V2 = np.concatenate([Va, P], axis=0)
        bad = np.zeros(len(Fa), bool)
        nc = _unit_normals(V2, plan.F2[children])
        par = plan.face_parent[children]
        fold = np.einsum("ij,ij->i", nc, n_parent[par]) < cos_max
        # degenerate parents (no normal) fold nothing: their children stay on them when linear
        fold &= np.linalg.norm(n_parent[par], axis=1) > 0
        bad[par[fold]] = True
        if check_intersections and len(recheck):
            pairs = self_intersections(V2, plan.F2, faces=recheck)
            if len(pairs):
                pp = np.sort(plan.face_parent[pairs], axis=1)
                key = pp[:, 0] * np.int64(len(Fa)) + pp[:, 1]
                new = (pp[:, 0] == pp[:, 1]) | ~np.isin(key, old_pairs)
                bad[pp[new].ravel()] = True
        bad &= plan.split_faces
        fresh = plan.face_new[bad]
        fresh = np.unique(fresh[fresh >= 0])
        fresh = fresh[~linear[fresh]]
        if len(fresh) == 0:
            break
        if _round == max_rounds:  # give up on the butterfly around the rest: midpoints are always safe
            ring = np.zeros(n, bool)
            ring[Fa[bad].ravel()] = True
            near = plan.split_faces & ring[Fa].any(axis=1)
            fresh = plan.face_new[near]
            fresh = np.unique(fresh[fresh >= 0])
        linear[fresh] = True
        # only the children of parents with a vertex just moved can meet anything new
        changed = np.zeros(len(mid) + 1, bool)
        changed[fresh] = True
        touched = changed[plan.face_new].any(axis=1) & plan.split_faces  # face_new -1 reads the spare slot
        recheck = children[touched[plan.face_parent[children]]]
    P = np.where(linear[:, None], mid, safe)
    rule[linear] = FALLBACK["linear"]
    return np.concatenate([Va, P], axis=0), plan.F2, plan.face_parent, plan.edges.copy(), rule


def _unit_normals(V, F) -> np.ndarray:
    """``(m, 3)`` unit face normals, zero for degenerate faces."""
    nrm = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    ln = np.linalg.norm(nrm, axis=1, keepdims=True)
    return np.where(ln > 0, nrm / np.where(ln > 0, ln, 1.0), 0.0)


@dataclass(frozen=True, eq=False)
class Refinement:
    """Output of :func:`refine_region`.

    Attributes
    ----------
    V : (n2, 3) float
        ``V[:n] ==`` the input vertices.
    F : (m2, 3) int64
    region : (m2,) bool
        The refined region: the descendants of the input ``face_mask``.
    face_parent : (m2,) int64
        The face of the input each face descends from.
    levels : int
        Levels done.
    new_vertices : int
        Vertices added.
    limited, linear : int
        New vertices whose butterfly displacement was capped / that were put
        at the edge midpoint (:func:`safe_butterfly_subdivide`), over all levels.
    """

    V: np.ndarray
    F: np.ndarray
    region: np.ndarray
    face_parent: np.ndarray
    levels: int = 0
    new_vertices: int = 0
    limited: int = 0
    linear: int = 0
    per_level: list = field(default_factory=list)
    scheme: str = "butterfly"

    def summary(self) -> dict:
        """JSON-able counts (for the pipeline report); with ``scheme="midpoint"`` every new vertex is a midpoint."""
        mid = self.scheme == "midpoint"
        return {"scheme": self.scheme, "levels": self.levels, "new_vertices": self.new_vertices,
                "butterfly": 0 if mid else self.new_vertices - self.limited - self.linear,
                "midpoint": self.new_vertices if mid else 0, "fallback_limited": self.limited,
                "fallback_linear": self.linear, "per_level": list(self.per_level)}


def refine_region(V, F, face_mask, target_edge: float, *, max_levels: int = 3, tolerance: float = 1.2,
                  safe: bool = True, max_displacement: float = 0.25, max_normal_turn_deg: float = 60.0,
                  scheme: str = "butterfly") -> Refinement:
    """Butterfly-subdivide a region until its mean edge length matches a target.

    Paper III-B: "the triangles of the original mesh are subdivided so that
    their resolution matches better that of the neutral head mesh" (Dyn's
    butterfly scheme [6]).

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
    safe : bool, keyword-only
        Each level by :func:`safe_butterfly_subdivide` (default: the refined
        mesh has no self-intersection the input lacked); ``False``: the plain
        scheme, :func:`butterfly_subdivide`, which folds on rough hulls.
    max_displacement, max_normal_turn_deg : float, keyword-only
        Passed to :func:`safe_butterfly_subdivide`.
    scheme : {"butterfly", "midpoint"}, keyword-only
        ``"midpoint"``: each level by :func:`midpoint_subdivide` (the same topology, the input's surface kept;
        ``safe`` and the butterfly's options do not apply)

    Returns
    -------
    Refinement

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
    if scheme not in ("butterfly", "midpoint"):
        raise ValueError(f"scheme must be 'butterfly' or 'midpoint', got {scheme!r}")
    parent = np.arange(len(F), dtype=np.int64)
    sel = region.copy()
    levels, added, limited, linear, per_level = 0, 0, 0, 0, []
    for _level in range(max_levels):
        if not sel.any() or mean_edge_length(V, F[region]) <= tolerance * target_edge:
            break
        n0 = len(V)
        if scheme == "midpoint":
            V, F2, fp, _ = midpoint_subdivide(V, F, sel)
            rule = np.zeros(len(V) - n0, np.int8)
        elif safe:
            V, F2, fp, _, rule = safe_butterfly_subdivide(V, F, sel, max_displacement=max_displacement,
                                                          max_normal_turn_deg=max_normal_turn_deg)
        else:
            V, F2, fp, _ = butterfly_subdivide(V, F, sel)
            rule = np.zeros(len(V) - n0, np.int8)
        levels += 1
        added += len(V) - n0
        nl, nn = int(np.sum(rule == FALLBACK["limited"])), int(np.sum(rule == FALLBACK["linear"]))
        limited += nl
        linear += nn
        per_level.append({"new_vertices": len(V) - n0, "fallback_limited": nl, "fallback_linear": nn})
        nchild = np.bincount(fp, minlength=len(F))
        red_child = nchild[fp] == 4
        region = region[fp]
        parent = parent[fp]
        F = F2
        # graded selection: red children whose every vertex-neighbour face is a red child
        bad_v = np.zeros(len(V), dtype=bool)
        bad_v[F[~red_child].ravel()] = True
        sel = region & red_child & ~bad_v[F].any(axis=1)
    return Refinement(V=V, F=F, region=region, face_parent=parent, levels=levels, new_vertices=added,
                      limited=limited, linear=linear, per_level=per_level, scheme=scheme)


def refine_to_edge_length(V, F, face_mask, target_edge: float, *, max_levels: int = 3,
                          tolerance: float = 1.2, safe: bool = True):
    """:func:`refine_region` as a tuple ``(V2, F2, face_mask2, face_parent)`` (paper III-B).

    ``V2[:n] == V``; ``face_mask2`` marks the descendants of ``face_mask``;
    ``face_parent`` is the input face each face of ``F2`` descends from.
    """
    r = refine_region(V, F, face_mask, target_edge, max_levels=max_levels, tolerance=tolerance, safe=safe)
    return r.V, r.F, r.region, r.face_parent


# --------------------------------------------------------------------------
# slivers and zero-area faces of the input, before it is refined


def repair_slivers(V, F, face_mask, *, min_angle_deg: float = 5.0, max_passes: int = 6, return_alive: bool = False):
    """Remove the zero-area and sliver triangles of a region by edge collapse or edge flip.

    Marching cubes on binary or blurred occupancy makes needles (a vertex
    close to a grid point: one very short edge) and caps (a vertex close to
    the opposite edge: one angle near 180 degrees).  Subdividing them only
    makes four more of the same (paper III-B refines the head), so they are
    repaired first: a needle's shortest edge is collapsed to its midpoint, a
    cap's longest edge is flipped.

    Parameters
    ----------
    V : (n, 3) float
    F : (m, 3) int
        Closed or open, edge-manifold, consistently oriented.
    face_mask : (m,) bool
        The region to repair (the head).
    min_angle_deg : float, keyword-only
        A face whose smallest angle is below this is a sliver.
    max_passes : int, keyword-only
    return_alive : bool, keyword-only
        Also return ``alive`` (``(m,) bool``: the input faces kept, in ``F2``'s order), fifth.

    Returns
    -------
    V2 : (n, 3) float
        ``V`` with collapsed edges' kept vertices moved to the midpoints;
        indices unchanged (a collapsed edge's other vertex is left
        unreferenced).
    F2 : (m2, 3) int64
        Faces in their order, minus the two faces of each collapsed edge;
        a flip rewrites its two faces in place.
    face_mask2 : (m2,) bool
    counts : dict
        ``collapsed``, ``flipped``, ``slivers_before``, ``slivers_after`` (in the region).

    Notes
    -----
    An edge ``(u, v)`` collapses only if it is interior, the link condition
    holds (``u`` and ``v`` share exactly the two opposite vertices), and no
    face around the new vertex turns by more than 90 degrees, and the
    smallest angle around improves.  An edge ``(a, b)`` between faces ``(a, b, c)`` and ``(b, a, d)``
    flips to ``(a, d, c), (b, c, d)`` only if ``(c, d)`` is not an edge yet,
    neither new face turns by more than 90 degrees from the old pair's normal,
    and the smaller angle improves.  A Python loop over the slivers (tens to
    hundreds on a head), vectorised around them.
    """
    V = np.array(V, dtype=np.float64, copy=True)
    F = np.array(F, dtype=np.int64, copy=True).reshape(-1, 3)
    region = np.asarray(face_mask, dtype=bool).copy()
    alive = np.ones(len(F), bool)
    thr = np.radians(min_angle_deg)
    # angles only of the region's faces (the candidates and the counts are the region's): time follows the head
    live = np.flatnonzero(region)
    ma_live = _min_angles(V, F[live])  # the first pass's angles too (every face alive, none moved yet)
    before = int(np.sum(ma_live < thr))
    collapsed = flipped = 0
    for _pass in range(max_passes):
        if _pass:
            live = np.flatnonzero(region & alive)
            ma_live = _min_angles(V, F[live])
        ma = np.full(len(F), np.pi)
        ma[live] = ma_live
        cand = live[ma[live] < thr]
        if len(cand) == 0:
            break
        vf = _VertexFaces(F, alive, np.unique(F[region]))
        changed = 0
        for t in cand[np.argsort(ma[cand])]:
            if not alive[t] or _min_angles(V, F[t:t + 1])[0] >= thr:
                continue
            a, b, c = F[t]
            P = V[[a, b, c]]
            L = np.linalg.norm(P[[1, 2, 0]] - P, axis=1)  # edges ab, bc, ca
            short, long_ = int(np.argmin(L)), int(np.argmax(L))
            tri = (a, b, c)
            # a needle: collapse its short edge first; a cap: flip its long edge first;
            # then the other edges, the kept vertex at the midpoint or at either end
            collapses = [("collapse", tri[e], tri[(e + 1) % 3], w) for e in np.argsort(L) for w in (0.5, 0.0, 1.0)]
            flip = [("flip", tri[long_], tri[(long_ + 1) % 3], None)]
            ops = collapses + flip if L[short] < 0.35 * L[long_] else flip + collapses
            for op, u, v, w in ops:
                if op == "collapse":
                    ok = _try_collapse(V, F, alive, vf, u, v, w)
                    collapsed += ok
                else:
                    ok = _try_flip(V, F, vf, u, v)
                    flipped += ok
                if ok:
                    changed += 1
                    break
        if not changed:
            break
    F2, region2 = F[alive], region[alive]
    # nothing edited: the angles are those counted before
    after = int(np.sum(_min_angles(V, F2[region2]) < thr)) if collapsed or flipped else before
    counts = {"collapsed": collapsed, "flipped": flipped, "slivers_before": before, "slivers_after": after}
    return (V, F2, region2, counts, alive) if return_alive else (V, F2, region2, counts)


def _min_angles(V, F) -> np.ndarray:
    """``(m,)`` smallest angle of each face, radians (0 for a degenerate face)."""
    P = V[F]
    out = np.full(len(F), np.pi)
    for i in range(3):
        u = P[:, (i + 1) % 3] - P[:, i]
        w = P[:, (i + 2) % 3] - P[:, i]
        nu, nw = np.linalg.norm(u, axis=1), np.linalg.norm(w, axis=1)
        c = np.einsum("ij,ij->i", u, w) / np.maximum(nu * nw, 1e-300)
        ang = np.where((nu > 0) & (nw > 0), np.arccos(np.clip(c, -1, 1)), 0.0)
        out = np.minimum(out, ang)
    return out


class _VertexFaces:
    """Faces around the vertices of a region (dict of sets), kept up to date by the edits."""

    def __init__(self, F, alive, verts):
        want = np.zeros(int(F.max()) + 1 if len(F) else 0, bool)
        want[verts] = True
        self.of = {int(v): set() for v in verts}
        rows = np.flatnonzero(alive & want[F].any(axis=1))
        # each vertex's faces in ascending order, as a loop over the rows would add them (the same sets,
        # built in the same insertion order), grouped by a stable sort instead of a Python loop over faces
        fv = F[rows].ravel()
        o = np.argsort(fv, kind="stable")
        vs, fs = fv[o], np.repeat(rows, 3)[o].tolist()
        cut = np.flatnonzero(vs[1:] != vs[:-1]) + 1
        starts, ends = np.r_[0, cut].tolist(), np.r_[cut, len(vs)].tolist()
        for x, i, j in zip(vs[np.r_[0, cut]].tolist() if len(vs) else [], starts, ends):
            self.of[x] = set(fs[i:j])

    def faces(self, v):
        return self.of.get(int(v), set())

    def edge_faces(self, u, v):
        return self.faces(u) & self.faces(v)


def _normal(V, f):
    n = np.cross(V[f[1]] - V[f[0]], V[f[2]] - V[f[0]])
    ln = np.linalg.norm(n)
    return n / ln if ln > 0 else n


def _try_collapse(V, F, alive, vf, u, v, w) -> bool:
    """Collapse edge ``(u, v)`` into ``u`` at ``(1 - w) u + w v``, if safe (see :func:`repair_slivers`)."""
    both = vf.edge_faces(u, v)
    if len(both) != 2:
        return False
    opp = {int(x) for f in both for x in F[f] if x != u and x != v}
    nu = {int(x) for f in vf.faces(u) for x in F[f]} - {u}
    nv = {int(x) for f in vf.faces(v) for x in F[f]} - {v}
    if (nu & nv) != opp or len(opp) != 2:
        return False
    for o in opp:  # the opposite vertices keep at least three faces
        if len(vf.faces(o)) <= 3:
            return False
    ring = (vf.faces(u) | vf.faces(v)) - both
    p = (1.0 - w) * V[u] + w * V[v]
    old_min = _min_angles(V, F[list(ring | both)]).min()
    new_F = {f: np.where(F[f] == v, u, F[f]) for f in ring}
    saved = V[u].copy()
    V[u] = p
    try:
        for f, nf in new_F.items():
            n_old = _normal_at(V, F[f], u, v, saved)
            n_new = _normal(V, nf)
            if not np.any(n_new) or float(n_new @ n_old) < 0.0:
                raise ValueError
        new_min = _min_angles(V, np.array(list(new_F.values()))).min() if new_F else np.pi
        if new_min <= old_min:  # the worst angle around must improve
            raise ValueError
    except ValueError:
        V[u] = saved
        return False
    for f, nf in new_F.items():
        F[f] = nf
        vf.of.setdefault(int(u), set()).add(f)
    for f in both:
        alive[f] = False
        for x in F[f]:
            vf.faces(x).discard(f)
    vf.of[int(u)] = {f for f in vf.faces(u) | vf.faces(v) if alive[f]}
    vf.of[int(v)] = set()
    return True


def _normal_at(V, f, u, v, u_old):
    """The normal of face ``f`` before the collapse moved ``u`` (``u_old``)."""
    P = V[f].copy()
    P[f == u] = u_old
    n = np.cross(P[1] - P[0], P[2] - P[0])
    ln = np.linalg.norm(n)
    return n / ln if ln > 0 else n


def _try_flip(V, F, vf, a, b) -> bool:
    """Flip edge ``(a, b)`` if safe and it improves the smaller angle (see :func:`repair_slivers`)."""
    both = list(vf.edge_faces(a, b))
    if len(both) != 2:
        return False
    f1, f2 = both
    if not ({a, b} <= set(F[f1].tolist()) and {a, b} <= set(F[f2].tolist())):
        return False
    # orient: f1 = (a, b, c) in cyclic order, f2 = (b, a, d)
    r1 = np.roll(F[f1], -int(np.flatnonzero(F[f1] == a)[0]))
    if r1[1] != b:
        f1, f2 = f2, f1
        r1 = np.roll(F[f1], -int(np.flatnonzero(F[f1] == a)[0]))
        if r1[1] != b:
            return False
    c = int(r1[2])
    d = int(next(x for x in F[f2] if x != a and x != b))
    if c == d or vf.edge_faces(c, d):
        return False
    old = np.array([r1, [b, a, d]])
    new = np.array([[a, d, c], [b, c, d]])
    n_old = _normal(V, old[0]) + _normal(V, old[1])
    n_old = n_old / max(np.linalg.norm(n_old), 1e-300)
    for t in new:
        nn = _normal(V, t)
        if not np.any(nn) or float(nn @ n_old) < 0.0:
            return False
    if _min_angles(V, new).min() <= _min_angles(V, old).min():
        return False
    F[f1], F[f2] = new[0], new[1]
    vf.faces(b).discard(f1)
    vf.faces(a).discard(f2)
    vf.of.setdefault(d, set()).add(f1)
    vf.of.setdefault(c, set()).add(f2)
    return True
