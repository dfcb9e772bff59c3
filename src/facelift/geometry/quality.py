"""Mesh quality: per-triangle shape numbers and one JSON-able report of a mesh's topology and quality.

These are checks, not repairs: nothing here changes a mesh.  :func:`mesh_checks`
is what the pipeline reports after the sewing stages (paper III-C): one
closed, edge-manifold, consistently oriented surface, without degenerate or
self-intersecting triangles.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numba as nb
import numpy as np

from facelift.geometry.intersections import pair_distance as _pair_distance  # the self-intersection finder's
from facelift.geometry.intersections import box_grid
from facelift.geometry.intersections import face_boxes as face_boxes_  # V[F].min(axis=1), .max(axis=1), compiled
from facelift.geometry.intersections import faces_meeting_box as faces_meeting_box_
from facelift.geometry.intersections import self_intersections as find_self_intersections
from facelift.geometry.topology import (TopologyCounts, compiled, count_boundary_loops, count_components,
                                        faces_of_vertices, faces_touching, frozen, stable_argsort, topology_counts,
                                        topology_facts, vertex_faces)

__all__ = ["triangle_quality", "mesh_checks", "MeshFacts", "mesh_facts", "Change", "match_input",
           "incremental_checks", "FOLD_COS", "FOLD_GAP", "folded_pairs"]


@nb.njit(cache=True, nogil=True)
def _quality_kernel(V, F, twice, num1, den0, den1, q, aspect):  # pragma: no cover - compiled
    """:func:`_triangle_quality_numpy`'s arithmetic face by face, operation for operation (its rounding, its
    signed zeros), but the two ``arctan2`` (numpy's SIMD ``arctan2`` is not libm's): their arguments
    ``(twice, den0)`` and ``(num1, den1)``.  ``np.einsum``'s 3-term dot sums ``((0 + p0) + p2) + p1``."""
    k4 = 4.0 * np.sqrt(3.0)
    for f in range(F.shape[0]):
        i, j, k = F[f, 0], F[f, 1], F[f, 2]
        e0x, e0y, e0z = V[k, 0] - V[j, 0], V[k, 1] - V[j, 1], V[k, 2] - V[j, 2]  # P2 - P1
        e1x, e1y, e1z = V[i, 0] - V[k, 0], V[i, 1] - V[k, 1], V[i, 2] - V[k, 2]  # P0 - P2
        e2x, e2y, e2z = V[j, 0] - V[i, 0], V[j, 1] - V[i, 1], V[j, 2] - V[i, 2]  # P1 - P0
        a = np.sqrt(e0x * e0x + e0y * e0y + e0z * e0z)
        b = np.sqrt(e1x * e1x + e1y * e1y + e1z * e1z)
        c = np.sqrt(e2x * e2x + e2y * e2y + e2z * e2z)
        mx, my, mz = -e1x, -e1y, -e1z
        cx, cy, cz = e2y * mz - e2z * my, e2z * mx - e2x * mz, e2x * my - e2y * mx  # np.cross(e2, -e1)
        t = np.sqrt(cx * cx + cy * cy + cz * cz)
        twice[f] = t
        A = 0.5 * t
        den0[f] = ((0.0 + e2x * mx) + e2z * mz) + e2y * my
        nx, ny, nz = -e2x, -e2y, -e2z
        dx, dy, dz = e0y * nz - e0z * ny, e0z * nx - e0x * nz, e0x * ny - e0y * nx  # np.cross(e0, -e2)
        num1[f] = np.sqrt(dx * dx + dy * dy + dz * dz)
        den1[f] = ((0.0 + e0x * nx) + e0z * nz) + e0y * ny
        s2 = a * a + b * b + c * c
        q[f] = k4 * A / s2 if s2 > 0 else 0.0
        s = 0.5 * (a + b + c)
        r_in = A / s if s > 0 else 0.0
        R = a * b * c / (4.0 * A) if A > 0 else np.inf
        aspect[f] = R / (2.0 * r_in) if r_in > 0 else np.inf


def triangle_quality(V, F) -> dict:
    """Per-triangle shape numbers.

    Parameters
    ----------
    V : (n, 3) float
    F : (m, 3) int

    Returns
    -------
    dict of (m,) float64 arrays
        ``min_angle`` and ``max_angle``: the smallest and largest interior
        angle, in radians (the third angle is ``pi`` minus the other two, so a
        degenerate triangle has angles 0, 0 and ``pi``);
        ``q = 4 sqrt(3) A / (a^2 + b^2 + c^2)``: 1 for an equilateral
        triangle, 0 for a degenerate one;
        ``aspect = R / (2 r)`` (circumradius over twice the inradius): 1 for
        an equilateral triangle, ``inf`` for a degenerate one;
        ``area``: ``A``, in the squared units of ``V``.

    Notes
    -----
    From :data:`facelift.geometry.topology.COMPILED_MIN` faces on, one
    compiled pass over the faces (:func:`_quality_kernel`) and numpy's
    ``arctan2``: the numbers of :func:`_triangle_quality_numpy` bit for bit
    (tests/test_kernels_surg4.py), 8-13x faster at 1M faces (issue 12: the
    input's facts of the incremental checks).
    """
    V = np.ascontiguousarray(V, dtype=np.float64)
    F = np.ascontiguousarray(np.asarray(F, dtype=np.int64).reshape(-1, 3))
    m = len(F)
    if not compiled(m) or (m and (int(F.min()) < 0 or int(F.max()) >= len(V))):  # numpy's (wraps or raises)
        return _triangle_quality_numpy(V, F)
    twice, num1, den0, den1, q, aspect = (np.empty(m) for _ in range(6))
    _quality_kernel(frozen(V), frozen(F), twice, num1, den0, den1, q, aspect)
    a0 = np.arctan2(twice, den0)
    a1 = np.arctan2(num1, den1)
    a2 = np.pi - a0 - a1
    return {"min_angle": np.minimum(np.minimum(a0, a1), a2), "max_angle": np.maximum(np.maximum(a0, a1), a2), "q": q,
            "aspect": aspect, "area": 0.5 * twice}


def _triangle_quality_numpy(V, F) -> dict:
    """:func:`triangle_quality` in numpy (the reference of its kernel)."""
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    P = V[F]
    e0 = P[:, 2] - P[:, 1]  # opposite vertex 0
    e1 = P[:, 0] - P[:, 2]
    e2 = P[:, 1] - P[:, 0]
    a = np.linalg.norm(e0, axis=1)
    b = np.linalg.norm(e1, axis=1)
    c = np.linalg.norm(e2, axis=1)
    me1 = -e1
    twice_area = np.linalg.norm(np.cross(e2, me1), axis=1)
    A = 0.5 * twice_area

    def ang(u, v, num=None):
        if num is None:
            num = np.linalg.norm(np.cross(u, v), axis=1)
        den = np.einsum("ij,ij->i", u, v)
        return np.arctan2(num, den)

    a0 = ang(e2, me1, twice_area)
    a1 = ang(e0, -e2)
    a2 = np.pi - a0 - a1
    s2 = a * a + b * b + c * c
    with np.errstate(divide="ignore", invalid="ignore"):
        q = np.where(s2 > 0, 4.0 * np.sqrt(3.0) * A / s2, 0.0)
        s = 0.5 * (a + b + c)
        r_in = np.where(s > 0, A / s, 0.0)
        R = np.where(A > 0, a * b * c / (4.0 * A), np.inf)
        aspect = np.where(r_in > 0, R / (2.0 * r_in), np.inf)
    return {"min_angle": np.minimum(np.minimum(a0, a1), a2), "max_angle": np.maximum(np.maximum(a0, a1), a2), "q": q,
            "aspect": aspect, "area": A}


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

    Every number is computed on the whole mesh.  The edge, orientation,
    manifoldness and component facts come from one sort of the half-edges
    (:func:`facelift.geometry.topology.topology_facts`); they are the numbers
    of the other :mod:`facelift.geometry.topology` helpers, each of which would
    sort the mesh again.
    """
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64).reshape(-1, 3)
    n_total = len(V)
    if len(F):
        topo = topology_facts(F, n_total)
        used = topo.used
        counts = TopologyCounts(int(used.sum()), topo.n_edges, topo.boundary_halfedges,
                                int(np.sum(topo.edge_counts > 2)), 0 if topo.oriented else 1,
                                topo.non_manifold_vertices, len(F))
        comps = topo.components
    else:
        used = np.zeros(n_total, bool)
        counts = TopologyCounts(0, 0, np.zeros((0, 2), np.int64), 0, 0, np.zeros(0, np.int64), 0)
        comps = 0
    qual = triangle_quality(V, F)
    out = _checks_dict(V, used, counts, comps, qual, area_tol=area_tol, angle_tol=angle_tol)
    si = find_self_intersections(V, F, max_pairs=self_intersection_limit) if self_intersections else None
    out["self_intersections"] = None if si is None else int(len(si))
    return out


@nb.njit(cache=True, nogil=True)
def _used_bounds(V, used):  # pragma: no cover - compiled
    """``(lo (3,), hi (3,), any)``: numpy's ``V[used].min(0)``, ``.max(0)`` (a NaN wins, as in numpy)."""
    lo = np.full(3, np.inf)
    hi = np.full(3, -np.inf)
    seen = False
    for i in range(V.shape[0]):
        if not used[i]:
            continue
        for c in range(3):
            x = V[i, c]
            if not seen:
                lo[c] = x
                hi[c] = x
            else:  # numpy's minimum / maximum: a NaN propagates
                if not (lo[c] <= x or lo[c] != lo[c]):
                    lo[c] = x
                if not (hi[c] >= x or hi[c] != hi[c]):
                    hi[c] = x
        seen = True
    return lo, hi, seen


def used_diagonal(V, used) -> float:
    """``|max - min|`` of the rows of ``V`` (n, 3) where ``used`` (n,) bool: ``np.linalg.norm(V[used].max(0) -
    V[used].min(0))`` without the copy (one compiled pass; the same float); 0.0 if none is used."""
    V = np.ascontiguousarray(V, dtype=np.float64)
    used = np.ascontiguousarray(used, dtype=bool)
    if used.shape != (len(V),):
        raise ValueError(f"used: expected shape ({len(V)},), got {used.shape}")
    if not compiled(len(V)):
        if not used.any():
            return 0.0
        W = V[used]  # gathered once (the same rows, the same float)
        return float(np.linalg.norm(W.max(0) - W.min(0)))
    lo, hi, seen = _used_bounds(frozen(V), frozen(used))
    return float(np.linalg.norm(hi - lo)) if seen else 0.0


def _checks_dict(V, used, counts: TopologyCounts, comps: int, qual: dict, *, area_tol, angle_tol, diag=None) -> dict:
    """:func:`mesh_checks`'s dict from its parts: the used vertices, additive counts, components and face quality
    (``diag``: :func:`used_diagonal` of ``V, used`` if known)."""
    n_used = int(counts.used)
    m = int(counts.faces)
    if diag is None:
        diag = used_diagonal(V, used) if n_used else 0.0
    deg_area = int(np.sum(qual["area"] < area_tol * diag * diag))
    deg_angle = int(np.sum(qual["min_angle"] < angle_tol))
    be, nmv = counts.boundary, counts.non_manifold_vertices
    closed = len(be) == 0
    edge_manifold = counts.non_manifold_edges == 0
    oriented = counts.oriented
    chi = counts.euler_characteristic if m else 0
    n_loops = count_boundary_loops(be)
    genus = None
    if closed and edge_manifold and oriented and len(nmv) == 0 and comps > 0:
        genus = int(comps - chi // 2)
    fin = np.isfinite(qual["aspect"])
    asp = qual["aspect"][fin] if fin.any() else np.array([np.inf])
    return {
        "n_vertices": n_used,
        "n_vertices_total": int(len(V)),
        "n_faces": m,
        "closed": bool(closed),
        "boundary_edges": int(len(be)),
        "boundary_loops": n_loops,
        "edge_manifold": bool(edge_manifold),
        "non_manifold_edges": int(counts.non_manifold_edges),
        "vertex_manifold": bool(len(nmv) == 0),
        "non_manifold_vertices": int(len(nmv)),
        "oriented": bool(oriented),
        "degenerate_faces_area": deg_area,
        "degenerate_faces_angle": deg_angle,
        "self_intersections": None,
        "euler_characteristic": int(chi),
        "components": comps,
        "genus": genus,
        "min_angle_deg": float(np.degrees(qual["min_angle"].min())) if m else None,
        "quality_mean": float(qual["q"].mean()) if m else None,
        "quality_min": float(qual["q"].min()) if m else None,
        "aspect_mean": float(asp.mean()),
        "aspect_p95": float(np.percentile(asp, 95)),
        "aspect_max": float(qual["aspect"].max()) if m else None,
    }


# --------------------------------------------------------------------------
# incremental checks: the facts of an input carried, the changed region checked


_K = (np.uint64(0x9E3779B97F4A7C15), np.uint64(0xC2B2AE3D27D4EB4F), np.uint64(0x165667B19E3779F9))


def _row_hash(X) -> np.ndarray:
    """(k,) uint64 hash of the rows of ``X`` (k, 3), 8-byte items (float64 bits or int64), wrapping arithmetic."""
    U = np.ascontiguousarray(X).view(np.uint64).reshape(-1, 3)
    h = U[:, 0] * _K[0]
    h ^= (h >> np.uint64(29))
    h += U[:, 1] * _K[1]
    h ^= (h >> np.uint64(31))
    h += U[:, 2] * _K[2]
    h ^= (h >> np.uint64(32))
    return h


def _packed_sort(h, bits) -> tuple[np.ndarray, np.ndarray]:
    """``(hashes, rows)``: the high ``64 - bits`` bits of each hash, sorted, and the row each came from.

    Row ``i`` rides in the low ``bits`` bits: one plain sort of uint64 instead of an argsort (several
    times faster).  The shortened hash only makes more rows look alike, never a row different.
    """
    lowmask = np.uint64((1 << bits) - 1)
    key = (h & ~lowmask) | np.arange(len(h), dtype=np.uint64)
    key.sort()
    return key >> np.uint64(bits), (key & lowmask).astype(np.int64)


def _row_bits(n) -> int:
    return max(int(n).bit_length(), 1)


class _Table(NamedTuple):
    """Rows of an array findable by hash: sorted unique hashes and the row each names (ambiguous ones left out).

    A hash shared by two rows (the same coordinates twice, or a collision) names neither: what cannot be
    told apart is not matched (conservative: a face not matched is checked again).
    """

    hashes: np.ndarray
    rows: np.ndarray
    bits: int

    @classmethod
    def of(cls, X):
        bits = _row_bits(len(X))
        hs, rows = _packed_sort(_row_hash(X), bits)
        dup = np.zeros(len(hs), bool)
        if len(hs) > 1:
            eq = hs[1:] == hs[:-1]
            dup[1:] |= eq
            dup[:-1] |= eq
        return cls(hs[~dup], rows[~dup], bits)

    def find(self, X, X_ref) -> np.ndarray:
        """(k,) int64: the row of ``X_ref`` equal to each row of ``X`` (exactly), -1 where none is (or it is ambiguous)."""
        out = np.full(len(X), -1, np.int64)
        if len(X) == 0 or len(self.hashes) == 0:
            return out
        h = _row_hash(X)
        step = 1 << self.bits  # needles sorted in chunks whose row numbers fit the table's low bits
        for s0 in range(0, len(X), step):
            # sorted needles: searchsorted walks the table in order (several times faster than at random)
            hq, o = _packed_sort(h[s0:s0 + step], self.bits)
            pos = np.minimum(np.searchsorted(self.hashes, hq), len(self.hashes) - 1)
            hit = self.hashes[pos] == hq
            cand = self.rows[pos[hit]]
            rows = o[hit] + s0
            same = np.all(X_ref[cand] == X[rows], axis=1)
            out[rows[same]] = cand[same]
        return out


@nb.njit(cache=True, nogil=True)
def _match_faces(G, F_in, indptr, vfaces):
    """(m,) int64: for each row of ``G`` (input vertex numbers, -1 for none) the first input face with the same
    corners in the same order, found among the faces at its first corner; -1 where none is."""
    m = G.shape[0]
    out = np.full(m, -1, np.int64)
    for f in range(m):
        a = G[f, 0]
        b = G[f, 1]
        c = G[f, 2]
        if a < 0 or b < 0 or c < 0:
            continue
        for p in range(indptr[a], indptr[a + 1]):
            g = vfaces[p]
            if F_in[g, 0] == a and F_in[g, 1] == b and F_in[g, 2] == c:
                out[f] = g
                break
    return out


@dataclass(frozen=True, eq=False)
class MeshFacts:
    """What :func:`incremental_checks` needs of an input mesh, computed once (:func:`mesh_facts`).

    Attributes
    ----------
    V, F : the input mesh
    counts : :class:`~facelift.geometry.topology.TopologyCounts` of the whole mesh
    components : int, vertex-connected components
    quality : dict of (m,) arrays, :func:`triangle_quality` of every face
    vertex_faces : ``(indptr, faces)``, :func:`~facelift.geometry.topology.vertex_faces`
    """

    V: np.ndarray
    F: np.ndarray
    counts: TopologyCounts
    components: int
    quality: dict
    vertex_faces: tuple
    _vertices: _Table

    @property
    def euler_characteristic(self) -> int:
        return self.counts.euler_characteristic


def mesh_facts(V, F) -> MeshFacts:
    """The facts of an input mesh that :func:`incremental_checks` carries: one pass over the mesh, done once.

    Its topology counts and components, every face's quality, the faces at
    each vertex (a face is found among those at its first corner), and a
    table finding a vertex by its exact coordinates.
    """
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64).reshape(-1, 3)
    n = len(V)
    counts = topology_counts(F, n)
    used = np.zeros(n, bool)
    used[F.ravel()] = True
    comps = count_components(F, n, used)
    return MeshFacts(V, F, counts, comps, triangle_quality(V, F), vertex_faces(F, n), _Table.of(V))


class Change(NamedTuple):
    """How a result differs from its input (:func:`incremental_checks`).

    Attributes
    ----------
    match : (m,) int64, the input face each result face is an exact copy of (the same corners in the
        same order), -1 for a changed face; a copy is counted once (copies of one input face are changed)
    changed : (m,) bool, ``match < 0``
    removed : (k,) int64, input faces without a copy in the result
    dirty : (n,) bool, result vertices of a changed face or of a removed input face
    local : (l,) int64, result faces at a dirty vertex (every changed face among them)
    used : (n,) bool, result vertices a face uses
    area : (m,) float, face areas (``triangle_quality``'s)
    diag : float, :func:`used_diagonal` of the result's used vertices (the zero-area tolerance's scale)
    """

    match: np.ndarray
    changed: np.ndarray
    removed: np.ndarray
    dirty: np.ndarray
    local: np.ndarray
    used: np.ndarray
    area: np.ndarray
    diag: float


@nb.njit(cache=True, nogil=True)
def _unique_map_kernel(vmap, n_target):  # pragma: no cover - compiled
    c = np.zeros(n_target, np.int64)
    for v in vmap:
        if v >= 0:
            c[v] += 1
    out = vmap.copy()
    for i in range(vmap.shape[0]):
        if vmap[i] >= 0 and c[vmap[i]] > 1:
            out[i] = -1
    return out


def _unique_map(vmap, n_target) -> np.ndarray:
    """``vmap`` with the entries that share a target set to -1 (a copy must be one to one); compiled."""
    vmap = np.ascontiguousarray(vmap, dtype=np.int64)
    if not compiled(len(vmap)) or (len(vmap) and int(vmap.max()) >= n_target):  # numpy's (bincount grows)
        ok = vmap >= 0
        c = np.bincount(vmap[ok], minlength=n_target)
        out = vmap.copy()
        out[ok & (c[np.maximum(vmap, 0)] > 1)] = -1
        return out
    return _unique_map_kernel(frozen(vmap), int(n_target))


def _find_vertices(facts: MeshFacts, V, source=None) -> np.ndarray:
    """``(n,)``: :meth:`_Table.find` of the result vertices in the input's, answered from ``source`` where it holds.

    ``source`` (n,) int, optional: the input vertex each result vertex is a copy of, as its maker
    knows (-1: unknown), e.g. the part of the body a surgery did not touch.  A claim is checked
    bit for bit (the same coordinates as the hash table compares); where it holds, the answer is
    the table's without hashing: the claimed vertex, or -1 if the table cannot tell its
    coordinates apart (their hash shared).  The rest is looked up by hash.
    """
    if source is None:
        return facts._vertices.find(V, facts.V)
    source = np.asarray(source, np.int64)
    if source.shape != (len(V),):
        raise ValueError(f"source: expected shape ({len(V)},), got {source.shape}")
    # a claim holds with the same bits, and equal (no NaN); the answer is then the claimed vertex if the table
    # names it (its hash not shared), else -1
    if compiled(len(V)):
        V = np.ascontiguousarray(V, dtype=np.float64)
        Vin = np.ascontiguousarray(facts.V, dtype=np.float64)
        out, held = _held_claims(frozen(V.view(np.uint64)), frozen(V), frozen(Vin.view(np.uint64)), frozen(Vin),
                                 frozen(np.ascontiguousarray(source)),
                                 frozen(np.ascontiguousarray(facts._vertices.rows, dtype=np.int64)))
    else:
        out = np.full(len(V), -1, np.int64)
        claim = np.flatnonzero((source >= 0) & (source < len(facts.V)))
        X, Y = V[claim], facts.V[source[claim]]
        ok = ((X.view(np.uint64) == Y.view(np.uint64)) & (X == Y)).all(axis=1)
        held_rows, src = claim[ok], source[claim[ok]]
        findable = np.zeros(len(facts.V), bool)
        findable[facts._vertices.rows] = True
        out[held_rows] = np.where(findable[src], src, -1)
        held = np.zeros(len(V), bool)
        held[held_rows] = True
    rest = np.flatnonzero(~held)
    out[rest] = facts._vertices.find(V[rest], facts.V)
    return out


@nb.njit(cache=True, nogil=True)
def _held_claims(Vb, V, Vinb, Vin, source, rows):  # pragma: no cover - compiled
    """:func:`_find_vertices`' claims checked: ``(out (n,), held (n,) bool)``."""
    n, n_in = V.shape[0], Vin.shape[0]
    findable = np.zeros(n_in, np.bool_)
    for r in rows:
        findable[r] = True
    out = np.full(n, -1, np.int64)
    held = np.zeros(n, np.bool_)
    for i in range(n):
        s = source[i]
        if s < 0 or s >= n_in:
            continue
        ok = True
        for c in range(3):
            if Vb[i, c] != Vinb[s, c] or not (V[i, c] == Vin[s, c]):
                ok = False
        if ok:
            held[i] = True
            out[i] = s if findable[s] else -1
    return out, held


def match_input(facts: MeshFacts, V, F, *, source=None) -> tuple[np.ndarray, np.ndarray]:
    """``(vmap (n,), match (m,))``: each result vertex's input vertex (same coordinates) and each face's input copy.

    Conservative: a vertex whose coordinates the input holds twice, or that
    shares its input vertex with another result vertex, maps to none (-1);
    so does a face with such a corner, and copies of one input face.  Any
    face left out is merely checked again.  ``source``: the maker's claims of
    which input vertex each result vertex copies (:func:`_find_vertices`: checked; the same answer).
    """
    V = np.ascontiguousarray(V, dtype=np.float64)
    vmap = _unique_map(_find_vertices(facts, V, source), len(facts.V))
    indptr, vfaces = facts.vertex_faces
    match = _match_faces(np.ascontiguousarray(vmap[F]), facts.F, indptr, vfaces)
    return vmap, _unique_map(match, len(facts.F))


def incremental_checks(facts: MeshFacts, V, F, *, area_tol=1e-12, angle_tol=1e-3,
                       source=None) -> tuple[dict, Change]:
    """:func:`mesh_checks` (without self-intersections) of a result, from its changed region and its input's facts.

    Parameters
    ----------
    facts : :func:`mesh_facts` of the input the result was made from
    V : (n, 3) float, F : (m, 3) int
        The result.
    source : (n,) int, optional
        The input vertex each result vertex copies, as the result's maker knows (-1: unknown):
        checked, and the same answer as without it, found faster (:func:`match_input`).

    Returns
    -------
    checks : dict
        The same dict as ``mesh_checks(V, F, self_intersections=False)``, number for number.
    change : :class:`Change`
        Which faces changed, where (for the region's self-intersection test).

    Notes
    -----
    A result face that is an exact copy of an input face (corners at the
    same coordinates, in the same order) is *kept*; the others are *changed*,
    and input faces without a copy are *removed*.  Every edge with an
    endpoint that no changed or removed face touches has the same faces in
    the input and the result, and so has every such vertex; so each
    additive count (used vertices, edges, boundary, non-manifold and
    misoriented edges, non-manifold vertices) is ``input - input part +
    result part``, the parts counted by
    :func:`~facelift.geometry.topology.topology_counts` on the faces at the
    dirty vertices only; ``V - E + F`` follows.  Face quality is carried face
    by face and computed on the changed faces.  Components are counted on
    the whole result (one linear union-find pass).
    """
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64).reshape(-1, 3)
    n, n_in = len(V), len(facts.V)
    vmap, match = match_input(facts, V, F, source=source)
    changed = match < 0
    matched_in = np.zeros(len(facts.F), bool)
    matched_in[match[~changed]] = True
    removed = np.flatnonzero(~matched_in)
    inv = np.full(n_in, -1, np.int64)
    ok = np.flatnonzero(vmap >= 0)
    inv[vmap[ok]] = ok
    # dirty vertices, in both numberings: those of changed result faces and of removed input faces
    dirty = np.zeros(n, bool)
    dirty[F[changed].ravel()] = True
    dirty_in = np.zeros(n_in, bool)
    dirty_in[facts.F[removed].ravel()] = True
    back = inv[np.flatnonzero(dirty_in)]
    dirty[back[back >= 0]] = True
    fwd = vmap[np.flatnonzero(dirty)]
    dirty_in[fwd[fwd >= 0]] = True
    local = np.flatnonzero(faces_touching(F, dirty))
    local_in = faces_of_vertices(*facts.vertex_faces, np.flatnonzero(dirty_in))
    part_in = topology_counts(facts.F[local_in], n_in, dirty_in)
    part = topology_counts(F[local], n, dirty)
    T = facts.counts

    def outside(X):  # input vertex arrays away from the dirty region, renumbered as in the result
        X = np.asarray(X, np.int64)
        if X.ndim == 1:
            return inv[X[~dirty_in[X]]]
        return inv[X[~dirty_in[X].any(axis=1)]]

    counts = TopologyCounts(
        used=T.used - part_in.used + part.used,
        edges=T.edges - part_in.edges + part.edges,
        boundary=np.concatenate([outside(T.boundary), part.boundary]),
        non_manifold_edges=T.non_manifold_edges - part_in.non_manifold_edges + part.non_manifold_edges,
        misoriented_edges=T.misoriented_edges - part_in.misoriented_edges + part.misoriented_edges,
        non_manifold_vertices=np.sort(np.concatenate([outside(T.non_manifold_vertices),
                                                      part.non_manifold_vertices])),
        faces=len(F),
    )
    used = np.zeros(n, bool)
    used[F.ravel()] = True
    comps = count_components(F, n, used)
    ci = np.flatnonzero(changed)
    qc = triangle_quality(V, F[ci])
    # the numbers the checks read, carried face by face (``max_angle`` is not read)
    qual = {}
    for k in ("min_angle", "q", "aspect", "area"):
        if compiled(len(F)):
            qual[k] = _carry(frozen(match), frozen(np.ascontiguousarray(facts.quality[k])),
                             frozen(np.ascontiguousarray(qc[k])))
        else:
            q = np.empty(len(F), np.float64)
            q[~changed] = facts.quality[k][match[~changed]]
            q[ci] = qc[k]
            qual[k] = q
    diag = used_diagonal(V, used) if int(counts.used) else 0.0
    checks = _checks_dict(V, used, counts, comps, qual, area_tol=area_tol, angle_tol=angle_tol, diag=diag)
    return checks, Change(match, changed, removed, dirty, local, used, qual["area"], diag)


@nb.njit(cache=True, nogil=True)
def _carry(match, a, changed_values):  # pragma: no cover - compiled
    """(m,) ``a[match]`` where ``match >= 0``, the changed faces' values in order elsewhere."""
    out = np.empty(match.shape[0], np.float64)
    j = 0
    for f in range(match.shape[0]):
        if match[f] >= 0:
            out[f] = a[match[f]]
        else:
            out[f] = changed_values[j]
            j += 1
    return out


# --------------------------------------------------------------------------
# folded pairs: faces lying flat back onto each other (issue 9)

#: Two faces *face each other* when their unit normals' cosine is below this (about 162 degrees apart).
FOLD_COS = -0.95
#: A sheet: two faces facing each other closer than this (metres): 0.2 mm, under the demo body's finest edge.
FOLD_GAP = 2e-4


@nb.njit(cache=True, nogil=True)
def _sheet_pairs(V, F, N, lo, hi, subset, cos_max, gap):
    """Sort-and-sweep along the first axis of face boxes sorted by ``lo[:, 0]``: row pairs facing each other within ``gap``.

    A pair is kept when its boxes meet grown by ``gap``, its normals' cosine is
    below ``cos_max``, it shares no edge (those are dihedral folds) and the
    distance between the two triangles beyond what they share
    (:data:`facelift.geometry.intersections.pair_distance`) is at most ``gap``.
    """
    m = F.shape[0]
    out = np.empty((64, 2), np.int64)
    n = 0
    use_subset = subset.shape[0] > 0
    for f in range(m):
        for g in range(f + 1, m):
            if lo[g, 0] > hi[f, 0] + gap:
                break
            if use_subset and not (subset[f] or subset[g]):
                continue
            c = N[f, 0] * N[g, 0] + N[f, 1] * N[g, 1] + N[f, 2] * N[g, 2]
            if not c < cos_max:  # the normals first: the rarer test (the same tests, in another order)
                continue
            if (lo[f, 1] > hi[g, 1] + gap or lo[g, 1] > hi[f, 1] + gap
                    or lo[f, 2] > hi[g, 2] + gap or lo[g, 2] > hi[f, 2] + gap):
                continue
            shared = 0
            for i in range(3):
                for j in range(3):
                    if F[f, i] == F[g, j]:
                        shared += 1
            if shared >= 2:
                continue
            if _pair_distance(V, F, f, g) <= gap:  # rows of F: the distance reads F[f], F[g] only
                if n == out.shape[0]:
                    bigger = np.empty((2 * n, 2), np.int64)
                    bigger[:n] = out
                    out = bigger
                out[n, 0] = min(f, g)
                out[n, 1] = max(f, g)
                n += 1
    return out[:n]


@nb.njit(cache=True, nogil=True)
def _sheet_pairs_of_rows(V, F, N, lo, hi, rows, in_rows, cos_max, gap, reach):
    """:func:`_sheet_pairs` restricted to the pairs with a row in ``rows`` (sorted, flagged in ``in_rows``).

    For each such row ``f`` only the rows whose first-axis box can meet its own
    are read: those with ``lo[g, 0]`` in ``[lo[f, 0] - reach - gap, hi[f, 0] + gap]``,
    ``reach`` the largest first-axis box extent.  Each pair is tested exactly as
    the whole sweep tests it (its lower row first), so the pairs are the same;
    the cost follows ``rows``, not the mesh.
    """
    m = F.shape[0]
    out = np.empty((64, 2), np.int64)
    n = 0
    for f in rows:
        g = np.searchsorted(lo[:, 0], lo[f, 0] - reach - gap)
        while g < m:
            if lo[g, 0] > hi[f, 0] + gap:
                break
            if g == f or (in_rows[g] and g < f):  # a pair of two rows: tested once, from its lower row
                g += 1
                continue
            a, b = min(f, g), max(f, g)
            g += 1
            c = N[a, 0] * N[b, 0] + N[a, 1] * N[b, 1] + N[a, 2] * N[b, 2]
            if not c < cos_max:  # the normals first: the rarer test (the same tests, in another order)
                continue
            if lo[b, 0] > hi[a, 0] + gap:
                continue
            if (lo[a, 1] > hi[b, 1] + gap or lo[b, 1] > hi[a, 1] + gap
                    or lo[a, 2] > hi[b, 2] + gap or lo[b, 2] > hi[a, 2] + gap):
                continue
            shared = 0
            for i in range(3):
                for j in range(3):
                    if F[a, i] == F[b, j]:
                        shared += 1
            if shared >= 2:
                continue
            if _pair_distance(V, F, a, b) <= gap:
                if n == out.shape[0]:
                    bigger = np.empty((2 * n, 2), np.int64)
                    bigger[:n] = out
                    out = bigger
                out[n, 0] = a
                out[n, 1] = b
                n += 1
    return out[:n]


@nb.njit(cache=True, nogil=True)
def _grid_sheet_pairs(V, F, N, lo, hi, subset, cos_max, gap, low_cell, order, starts, counts, ijk):
    """:func:`_sheet_pairs` with :func:`facelift.geometry.intersections.box_grid`'s cells as the broadphase.

    Each pair of boxes meeting within ``gap`` is tested once, in the cell of
    the low corner of their overlap, by the same rules in the same row order
    (lower row first): the same pairs, the cost following the boxes that
    share cells rather than those overlapping along one axis.
    """
    out = np.empty((64, 2), np.int64)
    n = 0
    use_subset = subset.shape[0] > 0
    for c in range(len(starts)):
        s0 = starts[c]
        k = counts[c]
        for p in range(s0, s0 + k):
            for q in range(p + 1, s0 + k):
                a = min(order[p], order[q])
                b = max(order[p], order[q])
                if use_subset and not (subset[a] or subset[b]):
                    continue
                # the normals first: most pairs sharing a cell lie on one sheet (the same tests, in another order)
                cs = N[a, 0] * N[b, 0] + N[a, 1] * N[b, 1] + N[a, 2] * N[b, 2]
                if not cs < cos_max:
                    continue
                if (lo[b, 0] > hi[a, 0] + gap or lo[a, 0] > hi[b, 0] + gap
                        or lo[a, 1] > hi[b, 1] + gap or lo[b, 1] > hi[a, 1] + gap
                        or lo[a, 2] > hi[b, 2] + gap or lo[b, 2] > hi[a, 2] + gap):
                    continue
                if (max(low_cell[a, 0], low_cell[b, 0]) != ijk[c, 0] or max(low_cell[a, 1], low_cell[b, 1]) != ijk[c, 1]
                        or max(low_cell[a, 2], low_cell[b, 2]) != ijk[c, 2]):
                    continue
                shared = 0
                for i in range(3):
                    for j in range(3):
                        if F[a, i] == F[b, j]:
                            shared += 1
                if shared >= 2:
                    continue
                if _pair_distance(V, F, a, b) <= gap:
                    if n == out.shape[0]:
                        bigger = np.empty((2 * n, 2), np.int64)
                        bigger[:n] = out
                        out = bigger
                    out[n, 0] = a
                    out[n, 1] = b
                    n += 1
    return out[:n]


#: folded_pairs' sweeps give way to a grid when they would read more than this many row pairs per candidate face
SWEEP_PAIRS_PER_FACE = 8


def _sweep_costs(lo, hi, sub, reach, gap) -> tuple[int, int]:
    """Row pairs read by :func:`_sheet_pairs_of_rows` (``sub``'s rows; huge if no subset) and by :func:`_sheet_pairs` (``lo`` sorted)."""
    end = np.searchsorted(lo, hi + gap, side="right")
    whole = int(np.maximum(end - np.arange(1, len(lo) + 1), 0).sum())
    if not len(sub):
        return np.iinfo(np.int64).max, whole
    rows = np.flatnonzero(sub)
    return int((end[rows] - np.searchsorted(lo, lo[rows] - reach - gap)).sum()), whole


def _unit_normals(V, F) -> np.ndarray:
    n = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    ln = np.linalg.norm(n, axis=1, keepdims=True)
    return np.divide(n, ln, out=np.zeros_like(n), where=ln > 0)


def folded_pairs(V, F, *, faces=None, cos_max=FOLD_COS, gap=FOLD_GAP) -> tuple[np.ndarray, np.ndarray]:
    """Faces folded flat onto each other: ``(dihedral, sheets)``, two ``(k, 2)`` int arrays of sorted face pairs.

    The self-intersection test cannot see them: such faces touch or nearly
    touch without crossing (a hole patch folded back onto the mask, issue 9).
    On a closed, consistently oriented surface two faces whose normals are
    nearly opposite (cosine below ``cos_max``) are

    * ``dihedral``: edge-adjacent, a fold about their shared edge (dihedral
      angle near zero: the surface turns back on itself);
    * ``sheets``: not edge-adjacent and within ``gap`` of each other (the
      distance between the triangles beyond a shared vertex): a
      zero-thickness sheet, two sides of the surface touching.

    ``faces`` (bool mask or indices): only pairs with a face in this set.
    Zero-area faces (no normal) are never part of a pair.  The sweep is a
    sort-and-sweep broadphase on face boxes grown by ``gap`` (Baraff 1992),
    the distance Ericson's (*Real-Time Collision Detection* 5.1).
    """
    V = np.ascontiguousarray(V, dtype=np.float64)
    F = np.ascontiguousarray(F, dtype=np.int64).reshape(-1, 3)
    m = len(F)
    empty = np.zeros((0, 2), np.int64)
    if m == 0:
        return empty, empty.copy()
    subset = np.zeros(0, bool)
    if faces is not None:
        subset = np.zeros(m, bool)
        subset[faces] = True
        if not subset.any():
            return empty, empty.copy()
    # with a subset, only the faces sharing a vertex with it (every edge neighbour does) and those in its grown
    # box can pair with it: normals, edges and boxes of those alone (the cost follows the subset, not the mesh)
    local = np.arange(m)
    box_cand = None
    if len(subset):
        touch = np.zeros(len(V), bool)
        touch[F[subset].ravel()] = True
        S = V[touch]  # the subset's corners, each once: the same box as of every corner row (min and max)
        box = faces_meeting_box_(V, F, S.min(0) - gap, S.max(0) + gap)
        box_cand = np.flatnonzero(box)
        local = np.flatnonzero(faces_touching(F, touch) | box)
    # normals, edges and boxes of the local faces only, in arrays of their size (no (m, 3) array of the mesh)
    NL = _unit_normals(V, F[local])
    if len(subset):
        at = np.full(m, -1, np.int64)
        at[local] = np.arange(len(local))
    else:
        at = local

    def normals(f):
        return NL[at[f]]

    # dihedral: the two faces of each interior edge
    FL = F[local]
    e = np.sort(FL[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    key = e[:, 0] * np.int64(len(V)) + e[:, 1]
    fid = np.repeat(local, 3)
    o = stable_argsort(key, len(V) * len(V))  # np.argsort(key, kind="stable")'s permutation, by a plain sort
    same = key[o][1:] == key[o][:-1]
    a, b = fid[o][:-1][same], fid[o][1:][same]
    keep = np.einsum("ij,ij->i", normals(a), normals(b)) < cos_max
    if len(subset):
        keep &= subset[a] | subset[b]
    dihedral = np.unique(np.sort(np.stack([a[keep], b[keep]], axis=1), axis=1), axis=0).reshape(-1, 2)
    # sheets: only faces whose grown box meets the subset's grown box can pair with it
    cand = np.arange(m) if box_cand is None else box_cand
    cand = cand[np.linalg.norm(normals(cand), axis=1) > 0]
    if len(cand) == 0:
        return dihedral.astype(np.int64), empty.copy()
    lo_c, hi_c = face_boxes_(V, F[cand])  # V[F[cand]].min(axis=1), .max(axis=1): no (k, 3, 3) copy
    # sweep along the candidates' longest extent (a body's height): the fewest overlapping boxes
    ax = int(np.argmax(hi_c.max(0) - lo_c.min(0)))
    perm = [ax] + [i for i in range(3) if i != ax]
    o = np.argsort(lo_c[:, ax], kind="stable")
    order = cand[o]
    sub = subset[order] if len(subset) else subset
    # boxes, normals and faces in sweep order, contiguous (the sweep reads them in order)
    lo_o, hi_o = np.ascontiguousarray(lo_c[o][:, perm]), np.ascontiguousarray(hi_c[o][:, perm])
    N_o = np.ascontiguousarray(normals(order))
    reach = float((hi_o[:, 0] - lo_o[:, 0]).max())
    cost_rows, cost_whole = _sweep_costs(lo_o[:, 0], hi_o[:, 0], sub, reach, gap)
    if min(cost_rows, cost_whole) > SWEEP_PAIRS_PER_FACE * len(order):
        # many boxes overlap along the sweep (a finely tessellated head): the grid's cells instead
        grid = box_grid(lo_o, hi_o, float(gap), sub if len(sub) else None)
        sheets = _grid_sheet_pairs(frozen(V), F[order], N_o, lo_o, hi_o, sub, float(cos_max), float(gap), *grid)
    elif len(sub) and cost_rows < cost_whole:
        # only the subset's rows' neighbours along the sweep (the same pairs)
        sheets = _sheet_pairs_of_rows(V, F[order], N_o, lo_o, hi_o, np.flatnonzero(sub), sub, float(cos_max),
                                      float(gap), reach)
    else:
        sheets = _sheet_pairs(V, F[order], N_o, lo_o, hi_o, sub, float(cos_max), float(gap))
    sheets = order[sheets] if len(sheets) else sheets
    sheets = np.sort(sheets, axis=1)
    sheets = np.unique(sheets, axis=0).reshape(-1, 2) if len(sheets) else empty.copy()
    return dihedral.astype(np.int64), sheets
