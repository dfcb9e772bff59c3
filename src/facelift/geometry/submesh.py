"""A part of a mesh worked on alone: cut out, closed where it was cut, spliced back (issue 12).

The surgery changes the head; the rest of the body only has to come through.
:func:`extract` copies the faces of a region into a compact mesh of their own,
with local indices (vertices and faces in the whole mesh's order) and a *lid*
over each rim, the loop where the region was cut from the rest: a fan of
triangles to one new vertex, the mean of the rim's.  The part is then closed
(and oriented) wherever the whole mesh was, so that code tracing boundaries,
holes, shores or components sees on it what it would see on the whole mesh,
at the cost of the region.  :func:`splice` puts the part's result back: the
faces outside the region as they were, the part's faces renumbered, in the
whole mesh's order (libigl's convention for a stage that changes indexing: the
original elements first, and the map back explicit).

The lids are made to be ignored: they lie on the rim, as far from the changes
as the region's margin.  :func:`splice` refuses (:class:`PartError`) a result
in which a lid was touched or a face that is not the part's own reaches a rim
vertex: the caller then runs on the whole mesh.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba as nb
import numpy as np

from facelift.errors import FaceliftError
from facelift.geometry.topology import compiled, frozen, union_labels

__all__ = ["PartError", "Submesh", "extract", "faces_above", "faces_reaching_box", "faces_within_reach", "replace", "splice"]


class PartError(FaceliftError):
    """A region cannot be worked on alone (its rim is not a set of closed loops, or a result touched a lid)."""


@dataclass(frozen=True, eq=False)
class Submesh:
    """A region of a mesh with lids over its rims (:func:`extract`).

    Attributes
    ----------
    V : (k + a, 3) float64: the region's vertices (``vertices``), then one lid apex per rim loop
    F : (q + l, 3) int64: the region's faces (``faces``, renumbered), then the ``l`` lid faces
    vertices : (k,) int64, increasing: the whole mesh's index of each region vertex
    faces : (q,) int64, increasing: the whole mesh's index of each region face
    n_vertices, n_faces : the whole mesh's counts
    height : what the region was chosen by, if its maker says (e.g. :func:`faces_above`' height), else None
    """

    V: np.ndarray
    F: np.ndarray
    vertices: np.ndarray
    faces: np.ndarray
    n_vertices: int
    n_faces: int
    height: float | None = None

    @property
    def n_apexes(self) -> int:
        """Number of lid apexes (rim loops)."""
        return len(self.V) - len(self.vertices)

    @property
    def n_lid_faces(self) -> int:
        return len(self.F) - len(self.faces)

    def to_whole(self, idx, n_part_vertices: int | None = None) -> np.ndarray:
        """Whole-mesh indices of part vertex indices ``idx``.

        Vertices the part's stages appended after its own ``len(V)``
        (``n_part_vertices``, default ``len(V)``) come after the whole mesh's, in
        order; a lid apex maps to -1.
        """
        idx = np.asarray(idx, dtype=np.int64)
        k, npv = len(self.vertices), len(self.V) if n_part_vertices is None else int(n_part_vertices)
        out = np.full(idx.shape, -1, np.int64)
        own = idx < k
        out[own] = self.vertices[idx[own]]
        extra = idx >= npv
        out[extra] = self.n_vertices + (idx[extra] - npv)
        return out


def faces_above(V, F, up, height, *, h=None) -> np.ndarray:
    """``(m,) bool``: faces with a vertex at or above ``height`` along ``up`` (one pass over the faces).

    ``h``: ``V @ up`` if already computed (the same array: the same answer).
    """
    if h is None:
        h = np.asarray(V, float) @ np.asarray(up, float)
    above = np.asarray(h) >= height  # the vertices' test, then one byte per corner gathered (not eight)
    F = np.asarray(F, np.int64)
    return above[F[:, 0]] | above[F[:, 1]] | above[F[:, 2]]


def faces_reaching_box(V, F, lo, hi) -> np.ndarray:
    """``(m,) bool``: the faces that may reach the box ``[lo, hi]``: all but those with their three corners beyond
    one of its sides (a superset of the faces with any point, their centroid above all, inside it; issue 12).

    One pass over the vertices (a byte of side flags each) and one gather of a byte per corner, not the
    corners' coordinates: a stage asking about a small box on a big body reads its faces once, cheaply,
    and computes on the few this keeps.  The box is widened by a relative 1e-9 of its size first, so that
    a centroid rounded onto a side is kept too.
    """
    V = np.asarray(V, dtype=np.float64)
    lo, hi = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
    pad = 1e-9 * (float(np.max(hi - lo, initial=0.0)) + float(np.max(np.abs(np.concatenate([lo, hi])), initial=0.0)))
    side = np.zeros(len(V), np.uint8)
    for k in range(3):
        x = V[:, k]
        side |= (x < lo[k] - pad).astype(np.uint8) << np.uint8(2 * k)
        side |= (x > hi[k] + pad).astype(np.uint8) << np.uint8(2 * k + 1)
    F = np.asarray(F, np.int64)
    return (side[F[:, 0]] & side[F[:, 1]] & side[F[:, 2]]) == 0


def faces_within_reach(V, F, points, *, faces=None) -> np.ndarray:
    """``(m,) bool``: the faces (of ``faces``, default all) that may hold the closest point of the surface to any of ``points``.

    Each point's closest point lies no farther than its nearest vertex of those faces, ``u``;
    a face with its three corners beyond one side of the points' box widened by the
    largest ``u`` lies wholly beyond it, farther from every point than that: it can hold
    no closest point (:func:`faces_reaching_box`).  A face at the closest point's vertex
    or edge keeps a corner in the box, so a closest point's pseudonormal (libigl's sign)
    sees all its faces too.  So a signed-distance query on the faces this keeps gives
    each point the same distance and sign as on all of them (issue 12: the band pull's
    tree on the part's faces round the seam).  Not so for the closest point's face: where
    two faces tie (a closest point on the edge they share) a tree on fewer faces may take
    the other one, and its closest point may differ in the last bit (``tests/test_reach.py``).
    """
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, np.int64)
    P = np.reshape(np.asarray(points, dtype=np.float64), (-1, 3))
    mask = np.ones(len(F), bool) if faces is None else np.asarray(faces, bool)
    if len(P) == 0 or not mask.any():
        return np.zeros(len(F), bool)
    used = np.zeros(len(V), bool)
    used[F[mask].ravel()] = True
    W = np.flatnonzero(used)
    if len(W) > 4 * REACH_SAMPLE:  # a first bound from every s-th vertex, then the exact one among the vertices in its box
        r = _reach(P, V[W[::len(W) // REACH_SAMPLE]])
        lo, hi = P.min(axis=0) - r, P.max(axis=0) + r
        W = W[np.all((V[W] >= lo) & (V[W] <= hi), axis=1)]
    r = _reach(P, V[W])
    if not np.isfinite(r):
        return mask.copy()
    return mask & faces_reaching_box(V, F, P.min(axis=0) - r, P.max(axis=0) + r)


#: :func:`faces_within_reach` bounds the reach from about this many vertices first when it has many more
REACH_SAMPLE = 2048


def _reach(P, W) -> float:
    """The largest distance from a point of ``P (k, 3)`` to its nearest point of ``W (w, 3)``, rounded up (a bound)."""
    if len(W) == 0:
        return np.inf
    if len(P) <= 64:  # a few points: each one's distance to every vertex
        u = max(float(np.einsum("ij,ij->i", W - p, W - p).min()) for p in P) ** 0.5
    else:
        from scipy.spatial import cKDTree

        u = float(cKDTree(W).query(P)[0].max())
    return u * (1.0 + 1e-6) + 1e-12 * (1.0 + float(np.abs(P).max()))


def extract(V, F, region, *, lids: bool = True) -> Submesh:
    """The faces ``region`` of ``(V, F)`` as a closed part (lids over the rims).

    Parameters
    ----------
    V : (n, 3) float
    F : (m, 3) int, consistently oriented where the region meets the rest
    region : (m,) bool
    lids : False: the region's faces alone, open where it was cut (no rim traced: for a
        stage whose caller makes sure it never reaches the rim)

    A rim edge is an edge of one region face and one face outside it; the
    rim edges must form loops visiting each vertex once (else
    :class:`PartError`).  Each loop gets the faces ``(b, a, apex)`` for its
    region half-edges ``a -> b``, so the lid is oriented like the region.
    """
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    region = np.asarray(region, bool)
    n, m = len(V), len(F)
    faces = np.flatnonzero(region)
    if len(faces) == 0:
        raise PartError("region: no face")
    in_v = np.zeros(n, bool)
    Fr = F[faces]
    in_v[Fr.ravel()] = True
    if not lids:
        vertices = np.flatnonzero(in_v)
        local = np.empty(n, np.int64)
        local[vertices] = np.arange(len(vertices))
        return Submesh(V[vertices], local[Fr], vertices, faces, n, m)
    # the outside faces at a region vertex: the only ones that can share an edge with the region
    out_f = np.flatnonzero(~region & in_v[F].any(axis=1))
    he_in = F[faces][:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
    he_out = F[out_f][:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
    key_in = he_in[:, 0] * np.int64(n) + he_in[:, 1]
    key_out_rev = he_out[:, 1] * np.int64(n) + he_out[:, 0]  # an outside half-edge b -> a meets a region a -> b
    rim = he_in[np.isin(key_in, key_out_rev)]
    vertices = np.flatnonzero(in_v)
    local = np.full(n, -1, np.int64)
    local[vertices] = np.arange(len(vertices))
    Vp, Fp = V[vertices], local[F[faces]]
    if len(rim) == 0:
        raise PartError("region: no rim (it is a whole component: work on the mesh itself)")
    if len(np.unique(rim[:, 0])) != len(rim) or len(np.unique(rim[:, 1])) != len(rim):
        raise PartError(f"region: its rim passes a vertex twice (vertex {int(_repeated(rim))})")
    a, b = local[rim[:, 0]], local[rim[:, 1]]
    lab = union_labels(len(vertices), a, b)
    loops, loop_of = np.unique(lab[a], return_inverse=True)
    cnt = np.bincount(loop_of, minlength=len(loops))
    apex = np.zeros((len(loops), 3))
    np.add.at(apex, loop_of, Vp[a])
    apex /= cnt[:, None]
    lids = np.stack([b, a, len(vertices) + loop_of], axis=1)
    return Submesh(np.vstack([Vp, apex]), np.vstack([Fp, lids]), vertices, faces, n, m)


def _repeated(rim):
    u, c = np.unique(rim.ravel(), return_counts=True)
    return u[np.argmax(c)]


def splice(part: Submesh, V, F, V_out, F_out) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The whole mesh with the part's result put back: ``(V_new, F_new, take)``.

    Parameters
    ----------
    part : the :func:`extract` ``(V, F)`` was cut into
    V : (n, 3), F : (m, 3): the whole mesh the part came from
    V_out : (n_out, 3): the part's result: its ``len(part.V)`` vertices (moved or not), then
        those its stages appended
    F_out : (m_out, 3): the part's result faces.  Expected layout (what stages
        that drop rows and append new ones after the input's keep): the part's
        own faces that survive (in order, possibly edited in place), the lids as
        made, then everything appended

    Returns
    -------
    V_new : (n + n_out - len(part.V), 3): ``V`` with the region's vertices at
        their new positions, then the appended vertices
    F_new : (m_new, 3): the faces outside the region and the part's surviving
        own faces in the whole mesh's order, then the appended faces (whole-mesh
        indices; no lid)
    take : (m_new,) int64: the row of each ``F_new`` face in ``F_out``, or
        ``m_out + i`` for the ``i``-th face outside the region (for per-face arrays)

    A surviving own face edited in place (no whole-mesh face has its corners)
    takes the place after the last unedited one before it.  Raises
    :class:`PartError` if the lids are not one block of the faces as made, or an
    appended face or a vertex move reaches a rim vertex.
    """
    V_out = np.asarray(V_out, dtype=np.float64)
    F_out = np.asarray(F_out, dtype=np.int64)
    k, q, npv = len(part.vertices), len(part.faces), len(part.V)
    L = part.n_lid_faces
    lid_rows = np.flatnonzero(((F_out >= k) & (F_out < npv)).any(axis=1))
    s = int(lid_rows[0]) if len(lid_rows) else -1
    if len(lid_rows) != L or s < 0 or not np.array_equal(F_out[s:s + L], part.F[q:]):
        raise PartError("part: its lids did not come through the stages unchanged")
    rim = np.unique(part.F[q:, :2])
    if not np.array_equal(V_out[rim], part.V[rim]):
        raise PartError(f"part: rim vertex {int(part.vertices[rim[0]])} was moved")
    on_rim = np.zeros(len(V_out), bool)
    on_rim[rim] = True
    if on_rim[F_out[s + L:]].any():
        raise PartError("part: a face made by the stages reaches its rim")
    head = F_out[:s]
    rest = F_out[s + L:]
    to_whole = np.empty(len(V_out), np.int64)
    to_whole[:k] = part.vertices
    to_whole[k:npv] = -1
    to_whole[npv:] = part.n_vertices + np.arange(len(V_out) - npv)
    head_w = to_whole[head]
    # each surviving own face's place: its whole-mesh row where unedited, else after the last unedited one
    orig = _rows_in(head_w, np.asarray(F, np.int64)[part.faces])
    known = orig >= 0
    pos_local = np.where(known, orig, 0)
    if not known.all():
        pos_local[~known] = _edited_places(head_w, np.asarray(F, np.int64)[part.faces], orig)
    pos = part.faces[pos_local]
    outside = np.ones(part.n_faces, bool)
    outside[part.faces] = False
    if compiled(part.n_faces) and not (len(pos) > 1 and np.any(pos[1:] < pos[:-1])):  # one merge, in place
        F_new, take = _merge_in_order(frozen(pos), frozen(np.ascontiguousarray(head_w)),
                                      frozen(np.ascontiguousarray(F, dtype=np.int64)), frozen(outside),
                                      frozen(np.ascontiguousarray(to_whole[rest])), len(F_out), s + L)
        return _with_part(V, part, V_out, k, npv), F_new, take
    out_idx = np.flatnonzero(outside)
    # the two row sets merged by whole-mesh row (a stable merge: no sort of the whole mesh's rows)
    if len(pos) > 1 and np.any(pos[1:] < pos[:-1]):
        o = np.argsort(np.concatenate([pos, out_idx]), kind="stable")
    else:
        o = np.empty(len(pos) + len(out_idx), np.int64)
        o[np.arange(len(pos)) + np.searchsorted(out_idx, pos)] = np.arange(len(pos))
        o[np.arange(len(out_idx)) + np.searchsorted(pos, out_idx, side="right")] = len(pos) + np.arange(len(out_idx))
    src = np.concatenate([np.arange(s), len(F_out) + np.arange(len(out_idx))])[o]
    take = np.concatenate([src, s + L + np.arange(len(rest))])
    F_new = np.concatenate([np.concatenate([head_w, np.asarray(F, np.int64)[out_idx]])[o], to_whole[rest]])
    return _with_part(V, part, V_out, k, npv), F_new, take


@nb.njit(cache=True, nogil=True)
def _merge_in_order(pos, head_w, F, outside, rest_w, m_out, rest_row):  # pragma: no cover - compiled
    """:func:`splice`'s ``(F_new, take)`` when the part's faces' places ``pos`` are in order: the part's faces
    (``head_w``) and the whole mesh's faces ``outside`` the part merged by whole-mesh row (a place is never
    an outside row), then the appended faces ``rest_w``; ``take`` as :func:`splice` says."""
    n_out = 0
    for g in range(outside.shape[0]):
        if outside[g]:
            n_out += 1
    total = pos.shape[0] + n_out + rest_w.shape[0]
    F_new = np.empty((total, 3), np.int64)
    take = np.empty(total, np.int64)
    i = 0
    j = 0
    t = 0
    for g in range(outside.shape[0] + 1):
        while i < pos.shape[0] and (g == outside.shape[0] or pos[i] <= g):
            F_new[t, 0], F_new[t, 1], F_new[t, 2] = head_w[i, 0], head_w[i, 1], head_w[i, 2]
            take[t] = i
            i += 1
            t += 1
        if g < outside.shape[0] and outside[g]:
            F_new[t, 0], F_new[t, 1], F_new[t, 2] = F[g, 0], F[g, 1], F[g, 2]
            take[t] = m_out + j
            j += 1
            t += 1
    for r in range(rest_w.shape[0]):
        F_new[t, 0], F_new[t, 1], F_new[t, 2] = rest_w[r, 0], rest_w[r, 1], rest_w[r, 2]
        take[t] = rest_row + r
        t += 1
    return F_new, take


def replace(part: Submesh, V, F, V_out, F_out, origin) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The whole mesh with each part face replaced by the rows that descend from it: ``(V_new, F_new, rows)``.

    For a stage that replaces faces by their descendants in place and appends vertices (a
    selective subdivision: children grouped by parent, parents in order, Dyn's butterfly in
    :func:`facelift.surgery.subdivide.refine_region`; an edge collapse dropping faces): run on
    the part, it gives on the whole mesh what it would give there, the faces outside the region
    where they were, the part's rows in their parents' places (issue 12: the refine stage on the
    head's part).

    Parameters
    ----------
    part : the :func:`extract` ``(V, F)`` was cut into
    V : (n, 3), F : (m, 3): the whole mesh
    V_out : (n_out, 3): the part's result: its ``len(part.V)`` vertices (moved or not), then those appended
    F_out : (r + l, 3): the rows descending from the part's own faces, then the ``l`` lids as made
    origin : (r,) int, nondecreasing: the part face (``0 <= origin < len(part.faces)``) each of the first ``r`` rows descends from

    Returns
    -------
    V_new : (n + n_out - len(part.V), 3): ``V`` with the region's vertices at their new positions, then the appended ones
    F_new : (m - len(part.faces) + r, 3): whole-mesh indices
    rows : (r,) int64: the row of ``F_new`` each of the part's first ``r`` rows went to (for per-face arrays)

    Raises :class:`PartError` if the lids did not come through as made and last, a rim vertex
    moved, a row reaches a lid apex, or ``origin`` is not nondecreasing in range.
    """
    V_out = np.asarray(V_out, dtype=np.float64)
    F_out = np.asarray(F_out, dtype=np.int64).reshape(-1, 3)
    origin = np.asarray(origin, dtype=np.int64)
    k, q, npv, L = len(part.vertices), len(part.faces), len(part.V), part.n_lid_faces
    r = len(F_out) - L
    if r < 0 or not np.array_equal(F_out[r:], part.F[q:]):
        raise PartError("part: its lids did not come through the stage unchanged and last")
    if origin.shape != (r,) or (r and (origin[0] < 0 or origin[-1] >= q or np.any(origin[1:] < origin[:-1]))):
        raise PartError(f"origin: expected {r} nondecreasing part faces in [0, {q}), got shape {origin.shape}")
    rim = np.unique(part.F[q:, :2])
    if len(V_out) < npv or not np.array_equal(V_out[rim], part.V[rim]):
        raise PartError("part: a rim vertex was moved")
    own = F_out[:r]
    if np.any((own >= k) & (own < npv)):
        raise PartError("part: a face made by the stage reaches a lid apex")
    to_whole = np.empty(len(V_out), np.int64)
    to_whole[:k] = part.vertices
    to_whole[k:npv] = -1
    to_whole[npv:] = part.n_vertices + np.arange(len(V_out) - npv)
    outside = np.ones(part.n_faces, bool)
    outside[part.faces] = False
    out_idx = np.flatnonzero(outside)
    key = part.faces[origin]  # nondecreasing whole rows, none of them an outside face's
    rows = np.arange(r) + np.searchsorted(out_idx, key)
    pos_out = np.arange(len(out_idx)) + np.searchsorted(key, out_idx)
    F = np.asarray(F, np.int64)
    F_new = np.empty((r + len(out_idx), 3), np.int64)
    F_new[pos_out] = F[out_idx]
    F_new[rows] = to_whole[own]
    return _with_part(V, part, V_out, k, npv), F_new, rows


def _with_part(V, part, V_out, k, npv) -> np.ndarray:
    """``V`` with the part's vertices at ``V_out[:k]``, then ``V_out[npv:]`` appended: one array, written once."""
    V = np.asarray(V, np.float64)
    out = np.empty((len(V) + len(V_out) - npv, 3))
    out[:len(V)] = V
    out[part.vertices] = V_out[:k]
    out[len(V):] = V_out[npv:]
    return out


def _edited_places(rows, ref, orig) -> np.ndarray:
    """The place in ``ref`` of each edited row (``orig < 0``): between its unedited neighbours' places.

    Of the ``ref`` rows between the places of the unedited rows before and after
    it (those that did not survive as they were), the one with the most corners
    in the same slots (at least 2: a stage that renames a corner or splits a
    face keeps the other two where they were); else the first of them.  A loop
    over the edited rows (a few per surgery).
    """
    q = len(ref)
    known = orig >= 0
    j_prev = np.maximum.accumulate(np.where(known, orig, -1))
    j_next = np.minimum.accumulate(np.where(known, orig, q)[::-1])[::-1]
    out = []
    for i in np.flatnonzero(~known):
        a, b = int(j_prev[i]) + 1, int(j_next[i])
        a = min(a, q - 1)
        best = a
        if b > a:
            score = (ref[a:b] == rows[i]).sum(axis=1)
            if score.max() >= 2:
                best = a + int(np.argmax(score))
        out.append(best)
    return np.asarray(out, np.int64)


def _rows_in(rows, ref) -> np.ndarray:
    """``(r,)`` position in ``ref (q, 3)`` of each row of ``rows (r, 3)`` (same corners in the same order), -1 if none."""
    if len(rows) == 0:
        return np.zeros(0, np.int64)
    base = np.int64(max(int(rows.max()), int(ref.max())) + 1)
    if base ** 3 >= np.iinfo(np.int64).max // 2:  # keys would overflow: rows compared as records
        allr = np.concatenate([ref, rows])
        _, inv = np.unique(allr, axis=0, return_inverse=True)
        kr, kq = inv.ravel()[:len(ref)], inv.ravel()[len(ref):]
    else:
        kr = (ref[:, 0] * base + ref[:, 1]) * base + ref[:, 2]
        kq = (rows[:, 0] * base + rows[:, 1]) * base + rows[:, 2]
    o = np.argsort(kr, kind="stable")  # the first ref row with a key wins
    i = np.minimum(np.searchsorted(kr[o], kq), len(kr) - 1)
    return np.where(kr[o][i] == kq, o[i], -1)
