"""Topology of triangle meshes on plain arrays: edges, boundaries, fans, adjacency, manifoldness, components.

Every stage asks its topology questions here; nothing here looks at vertex
positions, merges or reorders vertices (CP indices stay valid).

Conventions
-----------
``F : (m, 3) int64``.  Half-edge row ``r = k m + f`` runs from ``F[f, k]`` to
``F[f, (k + 1) % 3]`` (:func:`edges_of`); row ``r`` is also the *corner* of
vertex ``F[f, k]`` in face ``f``.  Edges are named by 1-D int64 keys,
``min * n + max`` undirected (:func:`edge_keys`) and ``tail * n + head``
directed (:func:`halfedge_keys`), with ``n`` more than the largest vertex
index: sorting 1-D keys is several times faster than
``np.unique(..., axis=0)``.  :func:`edge_groups` sorts the half-edges by
undirected edge once; most questions are answered from that one sort.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numba as nb
import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components as _csgraph_components

from facelift.errors import MeshError

__all__ = [
    "run_starts",
    "key_base",
    "edges_of",
    "edge_keys",
    "halfedge_keys",
    "stable_argsort",
    "EdgeGroups",
    "edge_groups",
    "unique_edges",
    "edge_face_counts",
    "boundary_edges",
    "boundary_pinches",
    "boundary_loops",
    "trace_boundary",
    "trace_cycles",
    "count_boundary_loops",
    "find_halfedges",
    "repeated_halfedges",
    "faces_with_vertices",
    "union_labels",
    "corner_fans",
    "fans_per_vertex",
    "non_manifold_vertices",
    "face_adjacency",
    "vertex_adjacency",
    "uniform_laplacian",
    "face_components",
    "connected_components",
    "euler_characteristic",
    "is_edge_manifold",
    "is_consistently_oriented",
    "TopologyFacts",
    "topology_facts",
    "TopologyCounts",
    "topology_counts",
    "vertex_faces",
    "faces_of_vertices",
    "count_components",
]


def _faces(F) -> np.ndarray:
    return np.asarray(F, dtype=np.int64).reshape(-1, 3)


#: arrays of at least this many rows (faces, vertices) go through the compiled kernels of the checks and the
#: splice (issue 12), smaller ones through the numpy code they replaced: the same answers bit for bit (tests/
#: test_kernels_surg4.py), and a fresh process loads no kernel it would gain less from than its cached load
#: costs (5-12 ms each, measured; numpy's passes over 70k faces take 1-2 ms)
COMPILED_MIN = 250_000


def frozen(a: np.ndarray) -> np.ndarray:
    """A read-only view of ``a`` (no copy).  numba compiles, caches and loads one specialization of a kernel for
    read-only arrays and another for writable ones (the meshes' arrays are read-only, the stages' own are not):
    the kernels are handed their mesh arrays read-only, so a fresh process loads each once (measured: 7 of the
    demo's 27 cached loads were second specializations, 4-30 ms each)."""
    v = a.view()
    v.flags.writeable = False
    return v


def compiled(n: int) -> bool:
    """Whether arrays of ``n`` rows use the compiled kernels (:data:`COMPILED_MIN`)."""
    return int(n) >= COMPILED_MIN


def key_base(*arrays) -> int:
    """A key base ``n`` for vertex indices in ``arrays``: one more than the largest (1 if all are empty)."""
    return max([int(np.max(a)) + 1 for a in arrays if np.size(a)] + [1])


# --------------------------------------------------------------------------
# edges and their keys


def edges_of(F) -> np.ndarray:
    """Directed half-edges of every face: ``(3m, 2)``, face ``f`` gives rows ``f, m+f, 2m+f``.

    Row order: all edges (0,1), then all (1,2), then all (2,0).
    """
    F = np.asarray(F)
    return np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]], axis=0)


def edge_keys(E, n: int) -> np.ndarray:
    """Undirected keys ``min * n + max`` (int64) of vertex pairs ``E (k, 2)``."""
    E = np.asarray(E)
    return np.minimum(E[:, 0], E[:, 1]).astype(np.int64) * np.int64(n) + np.maximum(E[:, 0], E[:, 1])


def halfedge_keys(E, n: int) -> np.ndarray:
    """Directed keys ``tail * n + head`` (int64) of half-edges ``E (k, 2)``."""
    E = np.asarray(E)
    return E[:, 0].astype(np.int64) * np.int64(n) + E[:, 1]


def stable_argsort(key, kmax=None) -> np.ndarray:
    """``np.argsort(key, kind="stable")`` for non-negative int64 keys, by a plain sort where it can.

    Key ``k`` at position ``i`` is packed as ``k * len(key) + i`` (ties are
    then broken by position, which is what a stable sort does); a plain
    sort of int64 is several times faster than a stable argsort.  Falls
    back to the stable argsort when the packed keys would overflow.
    ``kmax``: an upper bound of the keys, if known.
    """
    key = np.asarray(key, dtype=np.int64)
    L = len(key)
    if L == 0:
        return np.zeros(0, np.int64)
    if kmax is None:
        kmax = int(key.max())
    if key.min() < 0 or (int(kmax) + 1) * L >= 2**62:
        return np.argsort(key, kind="stable")
    return np.sort(key * np.int64(L) + np.arange(L, dtype=np.int64)) % np.int64(L)


class EdgeGroups(NamedTuple):
    """The half-edges of a mesh grouped by undirected edge (from :func:`edge_groups`).

    Attributes
    ----------
    he : (3m, 2) int64
        Half-edges in :func:`edges_of` order.
    order : (3m,) int64
        Half-edge rows sorted by undirected key (stable: rows of one edge in increasing order).
    start : (k,) int64
        First position in ``order`` of each undirected edge.
    count : (k,) int64
        Half-edges (faces) per edge.
    keys : (k,) int64
        Undirected keys ``min * n + max``, increasing.
    n : int
        The key base.
    """

    he: np.ndarray
    order: np.ndarray
    start: np.ndarray
    count: np.ndarray
    keys: np.ndarray
    n: int

    @property
    def edges(self) -> np.ndarray:
        """(k, 2) int64: the undirected edges, ``E[:, 0] < E[:, 1]``, lexicographically sorted."""
        return np.stack([self.keys // self.n, self.keys % self.n], axis=1)

    @property
    def halfedge_edge(self) -> np.ndarray:
        """(3m,) int64: index into :attr:`edges` of each half-edge row."""
        inv = np.empty(len(self.order), np.int64)
        inv[self.order] = np.repeat(np.arange(len(self.start), dtype=np.int64), self.count)
        return inv

    @property
    def boundary_rows(self) -> np.ndarray:
        """Rows of the boundary half-edges (edges with one face), increasing."""
        return np.sort(self.order[self.start[self.count == 1]])

    @property
    def new_edge(self) -> np.ndarray:
        """(3m,) bool: position ``p`` of ``order`` starts an edge."""
        out = np.zeros(len(self.order), bool)
        out[self.start] = True
        return out

    @property
    def pairs(self) -> tuple[np.ndarray, np.ndarray]:
        """``(r1, r2)``: consecutive half-edge rows of the same edge (one pair per interior edge)."""
        p = np.flatnonzero(~self.new_edge)
        return self.order[p - 1], self.order[p]


def run_starts(sorted_keys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(start, count)``: where each run of equal values begins in ``sorted_keys`` (1-D, sorted) and its length."""
    ks = np.asarray(sorted_keys)
    first = np.empty(len(ks), bool)
    if len(ks):
        first[0] = True
        np.not_equal(ks[1:], ks[:-1], out=first[1:])
    start = np.flatnonzero(first)
    return start, np.diff(np.append(start, len(ks)))


def edge_groups(F, n: int | None = None) -> EdgeGroups:
    """Group the half-edges of ``F`` by undirected edge: one sort of ``3m`` int64 keys.

    ``n``: the key base (default :func:`key_base` of ``F``).
    """
    F = _faces(F)
    n = key_base(F) if n is None else int(n)
    he = edges_of(F)
    key = edge_keys(he, n)
    order = stable_argsort(key, n * n)
    ks = key[order]
    start, count = run_starts(ks)
    return EdgeGroups(he, order, start, count, ks[start], n)


def unique_edges(F) -> tuple[np.ndarray, np.ndarray]:
    """Undirected edges.

    Returns
    -------
    E : (k, 2) int64, sorted per row (E[:,0] < E[:,1]) and lexicographically
    he_to_edge : (3m,) int64, index into E for each half-edge of :func:`edges_of`.
    """
    g = edge_groups(F)
    return g.edges, g.halfedge_edge


def edge_face_counts(F) -> tuple[np.ndarray, np.ndarray]:
    """Undirected edges and how many faces use each: ``(E, counts)``."""
    g = edge_groups(F)
    return g.edges, g.count


def is_edge_manifold(F) -> bool:
    """Every undirected edge has one or two faces."""
    return bool(np.all(edge_groups(F).count <= 2))


def is_consistently_oriented(F) -> bool:
    """No directed half-edge appears twice (neighbours traverse shared edges oppositely)."""
    return len(repeated_halfedges(F)) == 0


def repeated_halfedges(F) -> np.ndarray:
    """Directed half-edges ``(k, 2)`` used by more than one face (each listed once, sorted by key).

    A consistently oriented mesh without duplicated faces has none.
    """
    F = _faces(F)
    he = edges_of(F)
    n = key_base(F)
    ks = np.sort(halfedge_keys(he, n))
    dup = np.unique(ks[1:][ks[1:] == ks[:-1]])
    return np.stack([dup // n, dup % n], axis=1)


def find_halfedges(F, E, n: int | None = None) -> np.ndarray:
    """Row (in :func:`edges_of` order) of the half-edge ``E[i, 0] -> E[i, 1]`` in ``F``, or -1.

    The face is ``row % m``, the local index of its tail ``row // m``.  If a
    half-edge occurs in several faces, the lowest row is given.
    """
    F = _faces(F)
    E = np.asarray(E, dtype=np.int64).reshape(-1, 2)
    n = key_base(F, E) if n is None else int(n)
    hk = halfedge_keys(edges_of(F), n)
    if len(hk) == 0:
        return np.full(len(E), -1, np.int64)
    o = stable_argsort(hk, n * n)
    s = hk[o]
    q = halfedge_keys(E, n)
    pos = np.minimum(np.searchsorted(s, q), len(s) - 1)
    return np.where(s[pos] == q, o[pos], -1)


def faces_with_vertices(F, verts, n_vertices: int) -> np.ndarray:
    """(m,) bool: faces with a corner in ``verts`` (by a lookup table of ``n_vertices`` entries)."""
    mark = np.zeros(int(n_vertices), bool)
    mark[np.asarray(verts, np.int64)] = True
    return mark[np.asarray(F, np.int64)].any(axis=1) if np.size(F) else np.zeros(len(F), bool)


# --------------------------------------------------------------------------
# boundaries


def boundary_edges(F, groups: EdgeGroups | None = None) -> np.ndarray:
    """Directed boundary half-edges ``(b, 2)``, oriented as in their one face, in row order.

    Walking them head-to-tail goes around each hole with the surface on the
    left (counter-clockwise faces give clockwise holes seen from outside).
    ``groups``: the :func:`edge_groups` of ``F``, if the caller has them.
    """
    g = edge_groups(F) if groups is None else groups
    return g.he[g.boundary_rows]


def boundary_pinches(be) -> np.ndarray:
    """Vertices with more than one outgoing boundary half-edge in ``be (b, 2)`` (the boundary touches itself there)."""
    be = np.asarray(be, dtype=np.int64).reshape(-1, 2)
    u, c = np.unique(be[:, 0], return_counts=True)
    return u[c > 1]


def boundary_loops(F) -> list[np.ndarray]:
    """Boundary loops as vertex-index arrays, each in half-edge order.

    Raises :class:`MeshError` if a boundary vertex has more than one outgoing
    boundary edge (a non-manifold boundary vertex), since loops are then
    ambiguous (see :func:`facelift.surgery.holes.hole_loops` for such meshes).
    """
    be = boundary_edges(F)
    if len(be) == 0:
        return []
    pinch = boundary_pinches(be)
    if len(pinch):
        raise MeshError(f"non-manifold boundary at vertex {int(pinch[0])}")
    return trace_boundary(be)


def trace_boundary(be) -> list[np.ndarray]:
    """Loops of directed boundary half-edges ``be (b, 2)`` (each start vertex unique), in half-edge order.

    Loops come in the order of their first half-edge in ``be`` and start there.
    """
    be = np.asarray(be, dtype=np.int64).reshape(-1, 2)
    if len(be) == 0:
        return []
    pos = np.full(key_base(be), -1, np.int64)
    pos[be[:, 0]] = np.arange(len(be))
    return trace_cycles(be[:, 0], be[:, 1], pos[be[:, 1]])


def trace_cycles(tails, heads, nxt) -> list[np.ndarray]:
    """Walk half-edges ``tails[i] -> heads[i]`` along their successors ``nxt[i]`` (-1: none) into closed loops.

    Each loop lists the tails in walking order, starting at its lowest
    half-edge; loops come in the order of those.  Raises :class:`MeshError`
    naming the vertex where a walk does not close (no successor, or it runs
    into another loop).
    """
    tails = np.asarray(tails).tolist()
    heads = np.asarray(heads).tolist()
    nxt = np.asarray(nxt).tolist()
    seen = bytearray(len(nxt))
    loops = []
    for s in range(len(nxt)):
        if seen[s]:
            continue
        loop = []
        h = s
        while True:
            seen[h] = 1
            loop.append(tails[h])
            g = nxt[h]
            if g == s:
                break
            if g < 0:
                raise MeshError(f"boundary does not close at vertex {heads[h]}")
            if seen[g]:
                raise MeshError(f"boundary does not close at vertex {tails[g]}")
            h = g
        loops.append(np.array(loop, dtype=np.int64))
    return loops


def count_boundary_loops(be) -> int:
    """Connected components of the graph of boundary half-edges ``be (b, 2)`` (pinched loops count once)."""
    be = np.asarray(be, dtype=np.int64).reshape(-1, 2)
    if len(be) == 0:
        return 0
    bv, inv = np.unique(be, return_inverse=True)
    inv = inv.reshape(-1, 2)
    A = sp.coo_matrix((np.ones(len(inv)), (inv[:, 0], inv[:, 1])), shape=(len(bv), len(bv)))
    return int(_csgraph_components(A, directed=False)[0])


# --------------------------------------------------------------------------
# fans (corners joined across shared edges)


@nb.njit(cache=True)
def _find(parent, x):
    root = x
    while parent[root] != root:
        root = parent[root]
    while parent[x] != root:
        nxt = parent[x]
        parent[x] = root
        x = nxt
    return root


@nb.njit(cache=True)
def _union(parent, a, b):
    ra = _find(parent, a)
    rb = _find(parent, b)
    if ra < rb:
        parent[rb] = ra
    elif rb < ra:
        parent[ra] = rb


@nb.njit(cache=True, nogil=True)  # no Python object: other threads run meanwhile
def _union_labels(n, rows, cols):
    parent = np.arange(n)
    for i in range(rows.shape[0]):
        _union(parent, rows[i], cols[i])
    for x in range(n):
        parent[x] = _find(parent, x)
    return parent


def union_labels(n: int, rows, cols) -> np.ndarray:
    """Component label (its smallest member) of each of ``n`` nodes joined by the pairs ``rows[i], cols[i]``.

    Union-find, compiled: no graph matrix is built.
    """
    return _union_labels(int(n), np.ascontiguousarray(rows, dtype=np.int64), np.ascontiguousarray(cols, dtype=np.int64))


@nb.njit(cache=True, nogil=True)  # no Python object: other threads run meanwhile
def _fan_labels(F, order, new_edge):
    """Fan label (smallest corner) of each corner row ``k m + f``; corners joined across every shared edge."""
    m = F.shape[0]
    parent = np.arange(3 * m)
    for p in range(1, order.shape[0]):
        if new_edge[p]:
            continue
        i = order[p - 1]
        j = order[p]
        ki = i // m
        fi = i - ki * m
        kj = j // m
        fj = j - kj * m
        si = F[fi, ki]
        ti = F[fi, (ki + 1) % 3]
        sj = F[fj, kj]
        ci1 = ((ki + 1) % 3) * m + fi  # end corner of half-edge i
        cj1 = ((kj + 1) % 3) * m + fj
        lo = min(si, ti)
        hi = max(si, ti)
        # the corners of the smaller vertex in both faces, then of the larger one
        _union(parent, i if si == lo else ci1, j if sj == lo else cj1)
        _union(parent, i if si == hi else ci1, j if sj == hi else cj1)
    for c in range(3 * m):
        parent[c] = _find(parent, c)
    return parent


def corner_fans(F, groups: EdgeGroups | None = None) -> np.ndarray:
    """(3m,) int64: the fan of each corner, labelled by its smallest corner row.

    Corner row ``k m + f`` is the corner of vertex ``F[f, k]``.  Corners of
    one vertex are joined when their faces share an edge at that vertex
    (across every edge, whatever its face count); a manifold vertex has one
    fan, a bow-tie (hourglass) vertex more.  ``groups``: the
    :func:`edge_groups` of ``F``, if the caller has them.
    """
    F = _faces(F)
    g = edge_groups(F) if groups is None else groups
    return _fan_labels(frozen(F), g.order, g.new_edge)


def fans_per_vertex(F, n_vertices: int, groups: EdgeGroups | None = None) -> np.ndarray:
    """(n,) int64: number of face fans at each vertex (0 for unused vertices)."""
    F = _faces(F)
    lab = corner_fans(F, groups)
    roots = lab == np.arange(len(lab))
    return np.bincount(F.T.ravel()[roots], minlength=int(n_vertices))


def non_manifold_vertices(F, n_vertices: int) -> np.ndarray:
    """Vertices whose faces form more than one fan (bow-tie / hourglass vertices).

    Edges with more than two faces are reported by :func:`edge_face_counts`.
    """
    F = _faces(F)
    if len(F) == 0:
        return np.zeros(0, np.int64)
    return np.flatnonzero(fans_per_vertex(F, n_vertices) > 1)


# --------------------------------------------------------------------------
# adjacency and components


def vertex_adjacency(E, n: int, weights=None) -> sp.csr_matrix:
    """(n, n) symmetric sparse adjacency of the undirected edges ``E (k, 2)`` (entries 1, or ``weights (k,)``)."""
    E = np.asarray(E, dtype=np.int64).reshape(-1, 2)
    w = np.ones(len(E)) if weights is None else np.asarray(weights, dtype=np.float64)
    return sp.coo_matrix((np.r_[w, w], (np.r_[E[:, 0], E[:, 1]], np.r_[E[:, 1], E[:, 0]])), shape=(n, n)).tocsr()


def uniform_laplacian(F, n: int) -> sp.csr_matrix:
    """(n, n) sparse ``I - D^-1 A`` of the mesh's edge graph (rows of isolated vertices 0)."""
    E, _ = unique_edges(np.asarray(F, dtype=np.int64))
    A = vertex_adjacency(E, n)
    deg = np.asarray(A.sum(axis=1)).ravel()
    inv = np.where(deg > 0, 1.0 / np.maximum(deg, 1), 0.0)
    return (sp.diags((deg > 0).astype(float)) - sp.diags(inv) @ A).tocsr()


def face_adjacency(F, groups: EdgeGroups | None = None) -> sp.csr_matrix:
    """(m, m) sparse face adjacency through shared edges (consecutive faces of each edge are joined)."""
    F = _faces(F)
    m = len(F)
    g = edge_groups(F) if groups is None else groups
    r1, r2 = g.pairs
    return sp.coo_matrix((np.ones(len(r1)), (r1 % m, r2 % m)), shape=(m, m)).tocsr()


def face_components(F) -> tuple[int, np.ndarray]:
    """Edge-connected components of the faces: ``(count, label per face)``."""
    return _csgraph_components(face_adjacency(F), directed=False)


def connected_components(F, n_vertices: int, groups: EdgeGroups | None = None) -> tuple[int, np.ndarray]:
    """Vertex connectivity components: ``(count, label per vertex)``.

    Unreferenced vertices are their own components.  ``groups``: the :func:`edge_groups` of ``F``, if known.
    """
    F = _faces(F)
    E = (edge_groups(F) if groups is None else groups).edges
    A = sp.coo_matrix((np.ones(len(E)), (E[:, 0], E[:, 1])), shape=(n_vertices, n_vertices))
    return _csgraph_components(A, directed=False)


@nb.njit(cache=True, nogil=True)  # no Python object: other threads run meanwhile
def _count_components(F, n, used):
    """Connected components (through face edges) among the ``used`` vertices."""
    parent = np.arange(n)
    for f in range(F.shape[0]):
        _union(parent, F[f, 0], F[f, 1])
        _union(parent, F[f, 1], F[f, 2])
    c = 0
    for v in range(n):
        if used[v] and _find(parent, v) == v:
            c += 1
    return c


def count_components(F, n_vertices: int, used=None) -> int:
    """Vertex-connected components among the vertices faces use (or ``used``, (n,) bool): one union-find pass."""
    F = _faces(F)
    if used is None:
        used = np.zeros(int(n_vertices), bool)
        used[F.ravel()] = True
    return int(_count_components(F, int(n_vertices), np.asarray(used, bool))) if len(F) else 0


def euler_characteristic(F, n_vertices: int | None = None, groups: EdgeGroups | None = None) -> int:
    """``V - E + F`` counting only vertices referenced by faces (unless ``n_vertices``); ``groups``: the
    :func:`edge_groups` of ``F``, if the caller has them."""
    F = _faces(F)
    nv = len(np.unique(F)) if n_vertices is None else n_vertices
    return int(nv - len((edge_groups(F) if groups is None else groups).start) + len(F))


# --------------------------------------------------------------------------
# everything in one pass


@dataclass(frozen=True)
class TopologyFacts:
    """Edge, orientation, manifoldness and component facts of a mesh (from :func:`topology_facts`).

    Attributes
    ----------
    used : (n,) bool, vertices referenced by a face
    n_edges : int, undirected edges
    edge_counts : (n_edges,) int64, faces per edge (edges in key order)
    boundary_halfedges : (b, 2) int64, as :func:`boundary_edges` gives them
    oriented : bool, as :func:`is_consistently_oriented`
    non_manifold_vertices : (k,) int64, as :func:`non_manifold_vertices`
    components : int, vertex-connected components among the used vertices
    """

    used: np.ndarray
    n_edges: int
    edge_counts: np.ndarray
    boundary_halfedges: np.ndarray
    oriented: bool
    non_manifold_vertices: np.ndarray
    components: int

    @property
    def euler_characteristic(self) -> int:
        """``V - E + F`` over the used vertices."""
        return int(self.used.sum()) - self.n_edges + int(np.sum(self.edge_counts)) // 3


def topology_facts(F, n_vertices: int) -> TopologyFacts:
    """All of :class:`TopologyFacts` from one sort of the half-edges (each helper above would sort again).

    Notes
    -----
    Half-edge ``s -> t`` gets the key ``2 (min n + max) + [s > t]``: equal
    keys are equal directed half-edges (the mesh is consistently oriented
    iff all keys differ), and ``key >> 1`` is the undirected edge.
    """
    F = _faces(F)
    n = int(n_vertices)
    he = edges_of(F)
    s, t = he[:, 0], he[:, 1]
    key = (np.minimum(s, t) * np.int64(n) + np.maximum(s, t)) * 2 + (s > t)
    order = stable_argsort(key, 2 * n * n)
    ks = key[order]
    oriented = not bool(np.any(ks[1:] == ks[:-1]))
    uk = ks >> 1
    starts, cnt = run_starts(uk)
    new_edge = np.zeros(len(uk), bool)
    new_edge[starts] = True
    used = np.zeros(n, bool)
    used[F.ravel()] = True
    lab = _fan_labels(frozen(F), order, new_edge)
    fans = np.bincount(F.T.ravel()[lab == np.arange(len(lab))], minlength=n)
    return TopologyFacts(
        used=used,
        n_edges=int(len(starts)),
        edge_counts=cnt,
        boundary_halfedges=he[np.sort(order[starts[cnt == 1]])],
        oriented=oriented,
        non_manifold_vertices=np.flatnonzero(fans > 1),
        components=int(_count_components(F, n, used)),
    )


# --------------------------------------------------------------------------
# counts that add up: a mesh's facts from a region and a carried total


class TopologyCounts(NamedTuple):
    """Additive topology counts of a mesh, or of the part of it at ``dirty`` vertices (:func:`topology_counts`).

    Attributes
    ----------
    used : int, vertices referenced by a face
    edges : int, undirected edges
    boundary : (b, 2) int64, boundary half-edges (edges with one face)
    non_manifold_edges : int, edges with more than two faces
    misoriented_edges : int, edges two of whose half-edges run the same way
    non_manifold_vertices : (k,) int64, vertices with more than one face fan, increasing
    faces : int
    """

    used: int
    edges: int
    boundary: np.ndarray
    non_manifold_edges: int
    misoriented_edges: int
    non_manifold_vertices: np.ndarray
    faces: int

    @property
    def euler_characteristic(self) -> int:
        """``V - E + F`` over the used vertices."""
        return int(self.used - self.edges + self.faces)

    @property
    def oriented(self) -> bool:
        return self.misoriented_edges == 0


@nb.njit(cache=True, nogil=True, inline="always")
def _he_key(F, m, n, r):  # pragma: no cover - compiled
    """Half-edge row ``r`` (:func:`edges_of` order): ``(min, 2 max + [s > t])`` of its key ``2 (min n + max) + [s > t]``."""
    k = r // m
    f = r - k * m
    s = F[f, k]
    t = F[f, (k + 1) % 3]
    if s < t:
        return s, 2 * t
    return t, 2 * s + (1 if s > t else 0)


#: :func:`_halfedge_order` sorts each vertex's half-edges by insertion: above this many at one vertex, numpy's sort
_BUCKET_MAX = 512


@nb.njit(cache=True, nogil=True)  # no Python object: other threads run meanwhile
def _halfedge_buckets(F, n, bucket_max):  # pragma: no cover - compiled
    """Half-edge rows bucketed by their key's smaller vertex (a counting sort: stable), each bucket then sorted
    by the rest of the key by insertion (stable): ``np.argsort(key, kind="stable")``; ``(order, largest bucket)``,
    the order not sorted within buckets past ``bucket_max`` (:data:`_BUCKET_MAX`: an argument, not a global a
    compiled kernel would freeze)."""
    m = F.shape[0]
    L = 3 * m
    lo = np.empty(L, np.int64)
    sec = np.empty(L, np.int64)
    ptr = np.zeros(n + 1, np.int64)
    for r in range(L):
        a, b = _he_key(F, m, n, r)
        lo[r] = a
        sec[r] = b
        ptr[a + 1] += 1
    for v in range(n):
        ptr[v + 1] += ptr[v]
    pos = ptr[:-1].copy()
    order = np.empty(L, np.int64)
    for r in range(L):
        order[pos[lo[r]]] = r
        pos[lo[r]] += 1
    big = 0
    for v in range(n):
        a, b = ptr[v], ptr[v + 1]
        big = max(big, b - a)
        if b - a > bucket_max:
            continue
        for i in range(a + 1, b):
            r = order[i]
            kr = sec[r]
            j = i - 1
            while j >= a and sec[order[j]] > kr:
                order[j + 1] = order[j]
                j -= 1
            order[j + 1] = r
    return order, big


def _halfedge_order(F, n) -> np.ndarray:
    """(3m,) the half-edge rows of ``F`` sorted by key ``2 (min n + max) + [s > t]``, stable: the one sort of
    :func:`topology_counts` (compiled buckets, :func:`_halfedge_buckets`; numpy's sort for a vertex with
    more than :data:`_BUCKET_MAX` half-edges)."""
    F = np.ascontiguousarray(F, dtype=np.int64)
    if len(F) and (int(F.min()) < 0 or int(F.max()) >= n):
        raise IndexError(f"faces: a vertex index outside [0, {n})")
    order, big = _halfedge_buckets(frozen(F), int(n), int(_BUCKET_MAX))
    if big > _BUCKET_MAX:
        he = edges_of(F)
        s, t = he[:, 0], he[:, 1]
        key = (np.minimum(s, t) * np.int64(n) + np.maximum(s, t)) * 2 + (s > t)
        order = stable_argsort(key, 2 * n * n)
    return order


@nb.njit(cache=True, nogil=True)
def _edge_runs(F, n, order):  # pragma: no cover - compiled
    """Runs of one undirected edge in the sorted half-edges ``order``: ``(new_edge (3m,) bool, start, count,
    misoriented)`` per edge (misoriented: two equal directed keys in the run)."""
    m = F.shape[0]
    L = order.shape[0]
    new_edge = np.zeros(L, np.bool_)
    start = np.empty(L, np.int64)
    count = np.empty(L, np.int64)
    mis = np.zeros(L, np.bool_)
    ne = 0
    pa, pb = -1, -1
    for p in range(L):
        a, b = _he_key(F, m, n, order[p])
        if p == 0 or a != pa or (b >> 1) != (pb >> 1):
            new_edge[p] = True
            start[ne] = p
            count[ne] = 1
            ne += 1
        else:
            count[ne - 1] += 1
            if b == pb:
                mis[ne - 1] = True
        pa, pb = a, b
    return new_edge, start[:ne], count[:ne], mis[:ne]


def _halfedge_rows(F, rows) -> np.ndarray:
    """(k, 2) the half-edges of rows ``rows`` (:func:`edges_of` order) of ``F``."""
    m = len(F)
    rows = np.asarray(rows, np.int64)
    k, f = rows // max(m, 1), rows % max(m, 1)
    return np.stack([F[f, k], F[f, (k + 1) % 3]], axis=1)


def topology_counts(F, n_vertices: int, dirty=None) -> TopologyCounts:
    """The additive topology counts of ``F``, or of its part at the ``dirty`` vertices.

    With ``dirty`` ((n,) bool), only the edges with an endpoint in ``dirty``
    and the vertices in ``dirty`` are counted (``faces`` counts every face
    given), and ``F`` must hold every face at a dirty vertex: those edges
    and vertices then have all their faces in ``F``, so their counts are
    exact whatever else the whole mesh holds.  This is what makes checks
    incremental: a mesh changed only at ``dirty`` has the counts ``input -
    input part + result part``, each part computed on the faces at the
    dirty vertices alone (:func:`facelift.geometry.quality.incremental_checks`).

    Notes
    -----
    The same one sort of half-edge keys ``2 (min n + max) + [s > t]`` as
    :func:`topology_facts`: equal keys are equal directed half-edges (an
    edge with two of them is misoriented), ``key >> 1`` the undirected edge,
    and a vertex whose corners form more than one fan (joined across shared
    edges) is not manifold.
    """
    F = _faces(F)
    n = int(n_vertices)
    if len(F) == 0:
        return TopologyCounts(0, 0, np.zeros((0, 2), np.int64), 0, 0, np.zeros(0, np.int64), 0)
    if not compiled(len(F)) or int(F.min()) < 0 or int(F.max()) >= n:  # numpy's (it wraps or raises)
        return _topology_counts_numpy(F, n, dirty)
    order = _halfedge_order(F, n)
    # an edge is misoriented where two consecutive sorted keys are equal (same undirected edge, same way)
    F = frozen(np.ascontiguousarray(F))
    new_edge, starts, cnt, mis = _edge_runs(F, n, frozen(order))
    lab = _fan_labels(frozen(F), order, new_edge)
    has_dirty = dirty is not None
    dirty = np.asarray(dirty, bool) if has_dirty else np.zeros(0, bool)
    n_used, n_edges, brows, nme, mise, nmv = _tallies(F, n, frozen(order), frozen(starts), frozen(cnt), frozen(mis),
                                                      frozen(lab), frozen(dirty), has_dirty)
    return TopologyCounts(used=int(n_used), edges=int(n_edges), boundary=_halfedge_rows(F, np.sort(brows)),
                          non_manifold_edges=int(nme), misoriented_edges=int(mise), non_manifold_vertices=nmv,
                          faces=int(len(F)))


def _topology_counts_numpy(F, n, dirty=None) -> TopologyCounts:
    """:func:`topology_counts` in numpy (one stable sort of the half-edge keys): below :data:`COMPILED_MIN` faces."""
    he = edges_of(F)
    s, t = he[:, 0], he[:, 1]
    key = (np.minimum(s, t) * np.int64(n) + np.maximum(s, t)) * 2 + (s > t)
    order = stable_argsort(key, 2 * n * n)
    ks = key[order]
    uk = ks >> 1
    starts, cnt = run_starts(uk)
    new_edge = np.zeros(len(uk), bool)
    new_edge[starts] = True
    rep = np.zeros(len(uk), bool)
    rep[1:] = ks[1:] == ks[:-1]
    edge_of_pos = np.cumsum(new_edge) - 1
    mis = np.zeros(len(starts), bool)
    mis[edge_of_pos[rep]] = True
    first = he[order[starts]]
    used = np.zeros(n, bool)
    used[F.ravel()] = True
    lab = _fan_labels(frozen(F), order, new_edge)
    fans = np.bincount(F.T.ravel()[lab == np.arange(len(lab))], minlength=n)
    if dirty is None:
        on_e = np.ones(len(starts), bool)
        on_v = used
    else:
        dirty = np.asarray(dirty, bool)
        on_e = dirty[first[:, 0]] | dirty[first[:, 1]]
        on_v = used & dirty
    b = on_e & (cnt == 1)
    return TopologyCounts(
        used=int(on_v.sum()),
        edges=int(on_e.sum()),
        boundary=he[np.sort(order[starts[b]])],
        non_manifold_edges=int((on_e & (cnt > 2)).sum()),
        misoriented_edges=int((on_e & mis).sum()),
        non_manifold_vertices=np.flatnonzero((fans > 1) & on_v),
        faces=int(len(F)),
    )


@nb.njit(cache=True, nogil=True)
def _tallies(F, n, order, start, count, mis, lab, dirty, has_dirty):  # pragma: no cover - compiled
    """:func:`topology_counts`' tallies over the edge runs and the fans (``dirty``: only what it touches):
    ``(used, edges, boundary rows, non-manifold edges, misoriented edges, non-manifold vertices)``."""
    m = F.shape[0]
    used = np.zeros(n, np.bool_)
    fans = np.zeros(n, np.int64)
    for c in range(3 * m):
        k = c // m
        v = F[c - k * m, k]
        used[v] = True
        if lab[c] == c:
            fans[v] += 1
    edges = 0
    nme = 0
    mise = 0
    nb_ = 0
    brows = np.empty(start.shape[0], np.int64)
    for e in range(start.shape[0]):
        r = order[start[e]]
        if has_dirty:
            k = r // m
            f = r - k * m
            if not (dirty[F[f, k]] or dirty[F[f, (k + 1) % 3]]):
                continue
        edges += 1
        if count[e] > 2:
            nme += 1
        if mis[e]:
            mise += 1
        if count[e] == 1:
            brows[nb_] = r
            nb_ += 1
    n_used = 0
    n_nmv = 0
    for v in range(n):
        if used[v] and (not has_dirty or dirty[v]):
            n_used += 1
            if fans[v] > 1:
                n_nmv += 1
    nmv = np.empty(n_nmv, np.int64)
    j = 0
    for v in range(n):
        if used[v] and (not has_dirty or dirty[v]) and fans[v] > 1:
            nmv[j] = v
            j += 1
    return n_used, edges, brows[:nb_], nme, mise, nmv


@nb.njit(cache=True, nogil=True)  # no Python object: other threads run meanwhile
def _bucket_corners(flat, indptr):  # pragma: no cover - compiled
    """The face of every corner ``flat`` (3m,), bucketed by vertex in corner order (a counting sort: stable)."""
    pos = indptr[:-1].copy()
    out = np.empty(flat.shape[0], np.int64)
    for c in range(flat.shape[0]):
        v = flat[c]
        out[pos[v]] = c // 3
        pos[v] += 1
    return out


def vertex_faces(F, n_vertices: int) -> tuple[np.ndarray, np.ndarray]:
    """Faces at each vertex, as CSR ``(indptr (n+1,), faces (3m,))``: vertex ``v``'s faces are ``faces[indptr[v]:indptr[v+1]]``.

    Each vertex's faces in increasing order (a face twice at a vertex it holds twice): the stable
    sort of the corners by vertex, as a counting sort (:func:`_bucket_corners`, compiled; issue 12).
    """
    F = _faces(F)
    flat = np.ascontiguousarray(F.ravel(), dtype=np.int64)
    n = int(n_vertices)
    indptr = np.zeros(n + 1, np.int64)
    np.cumsum(np.bincount(flat, minlength=n), out=indptr[1:])  # raises for a vertex outside [0, n)
    if not compiled(len(F)):
        return indptr, stable_argsort(flat, n) // 3
    return indptr, _bucket_corners(frozen(flat), frozen(indptr))


@nb.njit(cache=True, nogil=True)
def _faces_touching(F, flag):  # pragma: no cover - compiled
    out = np.empty(F.shape[0], np.bool_)
    for f in range(F.shape[0]):
        out[f] = flag[F[f, 0]] or flag[F[f, 1]] or flag[F[f, 2]]
    return out


def faces_touching(F, flag) -> np.ndarray:
    """(m,) bool: faces with a corner where ``flag`` (n,) bool is set: ``flag[F].any(axis=1)``, one compiled pass."""
    F = np.ascontiguousarray(np.asarray(F, dtype=np.int64).reshape(-1, 3))
    flag = np.ascontiguousarray(flag, dtype=bool)
    if not compiled(len(F)) or (len(F) and (int(F.min()) < 0 or int(F.max()) >= len(flag))):  # numpy's
        return flag[F].any(axis=1)
    return _faces_touching(frozen(F), frozen(flag))


def faces_of_vertices(indptr, faces, verts) -> np.ndarray:
    """Increasing unique faces at the vertices ``verts`` of a :func:`vertex_faces` table (work in their degree)."""
    verts = np.asarray(verts, np.int64)
    if len(verts) == 0:
        return np.zeros(0, np.int64)
    a, b = indptr[verts], indptr[verts + 1]
    L = b - a
    idx = np.repeat(a - np.concatenate([[0], np.cumsum(L)[:-1]]), L) + np.arange(int(L.sum()))
    return np.unique(faces[idx])


# --------------------------------------------------------------------------
# making a mesh manifold


def drop_membranes(F) -> np.ndarray:
    """``F`` without its membranes: pairs of faces on the same three vertices with opposite orientations.

    Such a pair bounds no volume (a zero-thickness fin between two voxels, which marching cubes on a binary grid
    can emit) and makes each of its edges carry two more faces than the surface round it.  Faces repeated with the
    same orientation are kept (they are not a fin; the checks report them).
    """
    F = _faces(F)
    if len(F) < 2:
        return F
    srt = np.sort(F, axis=1)
    _, inv, cnt = np.unique(srt, axis=0, return_inverse=True, return_counts=True)
    inv = inv.ravel()
    cand = np.flatnonzero(cnt[inv] == 2)
    if len(cand) == 0:
        return F
    # orientation parity of each face against its sorted vertex order
    r = F[cand]
    even = ((r[:, 0] < r[:, 1]).astype(int) + (r[:, 1] < r[:, 2]) + (r[:, 2] < r[:, 0])) == 2
    o = np.argsort(inv[cand], kind="stable")
    a, b = cand[o[0::2]], cand[o[1::2]]
    ea, eb = even[o[0::2]], even[o[1::2]]
    drop = np.zeros(len(F), bool)
    drop[a[ea != eb]] = True
    drop[b[ea != eb]] = True
    return F[~drop] if drop.any() else F


def _halfedge_groups(F, n: int):
    """``(s, t, order, gid, first, cnt)``: each half-edge's start and end vertex (corner row ``k m + f`` starts at
    ``F[f, k]``), the rows sorted by undirected edge (stable), each sorted row's edge group, whether it opens its
    group, and the faces per group (``n``: the key base, the vertex count)."""
    s = F.T.ravel()
    t = np.roll(F, -1, axis=1).T.ravel()
    key = np.minimum(s, t) * n + np.maximum(s, t)
    order = np.argsort(key, kind="stable")
    ks = key[order]
    first = np.r_[True, ks[1:] != ks[:-1]]
    gid = np.cumsum(first) - 1
    return s, t, order, gid, first, np.bincount(gid)


def _round_edge_pairs(V, F, s, t, hs):
    """``(hs, mate, a, b)``: the half-edges ``hs`` of one edge ``(a, b)`` of more than two faces, sorted by angle
    round it, and each one's partner on its solid side (``mate``, indices into the sorted ``hs``), or ``mate`` None
    when they do not pair into sheets (an odd count, or orientations that do not alternate: a fold, not two sheets
    touching).  ``s``, ``t``: each half-edge's start and end vertex (corner row ``k m + f``)."""
    m = len(F)
    a, b = int(min(s[hs[0]], t[hs[0]])), int(max(s[hs[0]], t[hs[0]]))
    d = V[b] - V[a]
    d = d / max(float(np.linalg.norm(d)), 1e-300)
    f = hs % m
    c = F[f].sum(axis=1) - a - b  # each face's third vertex
    w = V[c] - V[a]
    w -= np.outer(w @ d, d)
    e1 = w[0] / max(float(np.linalg.norm(w[0])), 1e-300)
    e2 = np.cross(d, e1)
    ang = np.arctan2(w @ e2, w @ e1)
    srt = np.argsort(ang, kind="stable")
    hs, w, f = hs[srt], w[srt], f[srt]
    nrm = np.cross(V[F[f, 1]] - V[F[f, 0]], V[F[f, 2]] - V[F[f, 0]])
    # the normal towards increasing angle: the solid lies on the decreasing side, towards the predecessor
    toward_prev = np.einsum("ij,ij->i", nrm, np.cross(d, w)) > 0
    k = len(hs)
    mate = np.where(toward_prev, (np.arange(k) - 1) % k, (np.arange(k) + 1) % k)
    if k % 2 or not np.array_equal(mate[mate], np.arange(k)) or np.any(s[hs] == s[hs[mate]]):
        return hs, None, a, b
    return hs, mate, a, b


def fold_faces(V, F) -> np.ndarray:
    """(m,) bool: the faces of ``F`` (the caller drops membranes first: :func:`drop_membranes`) on an edge of more than two faces that
    :func:`split_non_manifold` cannot pair into sheets: a decimation's folds (an edge collapse that flipped faces
    over their neighbours), not two voxels touching.  Removing them, as MeshLab's "Remove Faces from Non Manifold
    Edges" does, leaves holes; :func:`split_non_manifold` then handles the rest."""
    V = np.asarray(V, dtype=np.float64)
    F = _faces(F)
    m = len(F)
    bad = np.zeros(m, bool)
    if m == 0:
        return bad
    s, t, order, gid, first, cnt = _halfedge_groups(F, len(V))
    for g in np.flatnonzero(cnt > 2):
        hs, mate, _, _ = _round_edge_pairs(V, F, s, t, order[gid == g])
        if mate is None:
            bad[hs % m] = True
    return bad


def split_non_manifold(V, F) -> tuple[np.ndarray, np.ndarray, int, int]:
    """``(V', F', n_edges, n_vertices)``: ``(V, F)`` made manifold by giving each sheet its own vertices.

    Marching cubes on a binary voxel grid (a visual hull meshed without
    smoothing) meets two voxels that touch along an edge or at a corner only:
    four faces share that edge, or two fans that vertex.  The surface is two
    sheets touching there, not one.  Each edge with more than two faces is
    cut into pairs: its faces sorted by angle round it, each paired with the
    neighbour on its solid side (the side its normal points away from), so each
    sheet bounds its own voxels; then the corners of each vertex are grouped
    into fans joined across the (paired) edges, and every fan past a vertex's
    first gets a copy of the vertex, appended after ``V`` (the first keeps its
    index, so an already manifold mesh comes back as it was).  The copies sit
    where the vertex is: the sheets still touch, now as separate surfaces.
    Membranes (:func:`drop_membranes`) are dropped first.  ``n_edges``,
    ``n_vertices``: how many edges were cut, how many vertices copied.  Raises :class:`MeshError` for an edge whose faces cannot be paired
    (an odd count or inconsistent orientation there).
    """
    V = np.asarray(V, dtype=np.float64)
    F = drop_membranes(_faces(F))
    m, n = len(F), len(V)
    if m == 0:
        return V, F, 0, 0
    s, t, order, gid, first, cnt = _halfedge_groups(F, n)
    start = np.arange(3 * m)
    end = (start + m) % (3 * m)  # the corner of t in the same face
    rows, cols = [], []
    # two faces on an edge: the corners of each end joined across it
    two = cnt[gid] == 2
    h1, h2 = order[two & first], order[two & ~first]
    same = s[h1] == s[h2]  # (inconsistently oriented: joined by the vertex still)
    rows += [start[h1], end[h1]]
    cols += [np.where(same, start[h2], end[h2]), np.where(same, end[h2], start[h2])]
    n_cut = 0
    for g in np.flatnonzero(cnt > 2):
        hs, mate, a, b = _round_edge_pairs(V, F, s, t, order[gid == g])
        if mate is None:
            raise MeshError(f"non-manifold edge ({a}, {b}) shared by {len(hs)} faces that do not pair into sheets")
        k = len(hs)
        i = np.flatnonzero(np.arange(k) < mate)
        h1, h2 = hs[i], hs[mate[i]]
        rows += [start[h1], end[h1]]
        cols += [end[h2], start[h2]]
        n_cut += 1
    lab = union_labels(3 * m, np.concatenate(rows), np.concatenate(cols))
    root = np.flatnonzero(lab == start)  # one corner per fan
    vert = s[root]
    # the first fan of each vertex (smallest root) keeps the vertex's index; the others get copies
    o = np.lexsort((root, vert))
    keep = np.r_[True, vert[o][1:] != vert[o][:-1]]
    new_id = np.empty(len(root), np.int64)
    new_id[o[keep]] = vert[o][keep]
    extra = o[~keep]
    new_id[extra] = n + np.arange(len(extra))
    fan_of = np.empty(3 * m, np.int64)
    fan_of[root] = np.arange(len(root))
    F2 = new_id[fan_of[lab]].reshape(3, m).T.copy()
    V2 = np.vstack([V, V[vert[extra]]]) if len(extra) else V
    return V2, F2, n_cut, int(len(np.unique(vert[extra])))
