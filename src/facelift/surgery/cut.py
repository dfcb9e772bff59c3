"""Guillotine, snapping and cutting (Paper III-B).

* :func:`guillotine` -- the head triangles of the body: all three vertices
  above the plane through the lowest CP;
* :func:`head_region` -- only the connected part of them that holds the
  face (a raised hand above the plane is never touched);
* :func:`closest_points`, :func:`snap_external` -- external CPs move to the
  closest point of the refined body (point-to-triangle);
* :func:`template_mask` -- template vertices inside the mask volume (the
  union of the transformation pyramids) and the template faces kept;
* :func:`body_cut` -- the body faces dropped to make room for the mask.

All functions are pure: they return masks and new positions, never edit
their inputs.
"""

from __future__ import annotations

import igl
import numpy as np
from scipy.sparse.csgraph import connected_components

from facelift.errors import SurgeryError
from facelift.geometry.distance import mesh_distance
from facelift.geometry.intersections import self_intersections
from facelift.geometry.topology import (
    boundary_edges,
    boundary_pinches,
    face_adjacency,
    face_components,
    faces_with_vertices,
)
from facelift.surgery.pyramids import pyramid_coordinates

__all__ = [
    "MaskQuery",
    "body_at_mask_edge",
    "body_crossing_mask",
    "body_under_mask",
    "guillotine",
    "head_region",
    "closest_points",
    "snap_external",
    "template_mask",
    "body_cut",
    "straighten_shore",
]


def _faces(F):
    F = np.asarray(F, dtype=np.int64)
    if F.size == 0:
        F = F.reshape(0, 3)
    if F.ndim != 2 or F.shape[1] != 3:
        raise ValueError(f"faces must have shape (m, 3), got {F.shape}")
    return F


def _face_mask(face_mask, m, name="face_mask"):
    if face_mask is None:
        return np.ones(m, dtype=bool)
    face_mask = np.asarray(face_mask, dtype=bool)
    if face_mask.shape != (m,):
        raise ValueError(f"{name} must have shape ({m},), got {face_mask.shape}")
    return face_mask


def guillotine(V, F, point, up):
    """Head triangles: those with all three vertices strictly above the guillotine plane.

    Paper III-B: "we can define a 'guillotine' plane, by means of the
    (temporary) position of the lowest CP: the triangles corresponding to the
    head are those whose three vertices are above the guillotine plane."

    Parameters
    ----------
    V : (n, 3) float
    F : (m, 3) int
    point : (3,) float
        A point of the plane (the lowest CP, lowest along ``up``).
    up : (3,) float
        The plane normal pointing to the head (any length but zero).

    Returns
    -------
    head_faces : (m,) bool

    Notes
    -----
    Vertex ``x`` is above iff ``(x - point) . up > 0``.
    """
    V = np.asarray(V, dtype=np.float64)
    F = _faces(F)
    up = np.asarray(up, dtype=np.float64).reshape(3)
    nu = np.linalg.norm(up)
    if not nu > 0 or not np.isfinite(nu):
        raise SurgeryError(f"guillotine: the up vector {up.tolist()} has no direction")
    point = np.asarray(point, dtype=np.float64).reshape(3)
    above = (V - point) @ (up / nu) > 0
    return above[F].all(axis=1)


def head_region(V, F, head_faces, seed_points):
    """The connected part(s) of the head faces that hold the seed points.

    Paper III-B (the head triangles), restricted so that a hand or anything
    else above the guillotine plane but not connected to the face is never
    refined nor cut.

    Parameters
    ----------
    V : (n, 3) float
    F : (m, 3) int
    head_faces : (m,) bool
        From :func:`guillotine`.
    seed_points : (c, 3) float
        Points on or near the face (the CPs).

    Returns
    -------
    head_faces_connected : (m,) bool
        Head faces in an edge-connected component of ``head_faces`` that
        contains the head face closest to some seed point.

    Raises
    ------
    SurgeryError
        If there is no head face at all, or no seed point.
    """
    V = np.asarray(V, dtype=np.float64)
    F = _faces(F)
    head_faces = _face_mask(head_faces, len(F), "head_faces")
    seed_points = np.asarray(seed_points, dtype=np.float64).reshape(-1, 3)
    hf = np.flatnonzero(head_faces)
    if len(hf) == 0:
        raise SurgeryError("head_region: no body triangle lies above the guillotine plane")
    if len(seed_points) == 0:
        raise SurgeryError("head_region: no seed point (control point) given")
    # edge-connected components among the head faces only
    Fh = F[hf]
    _, label = face_components(Fh)
    _, face, _ = closest_points(seed_points, V, Fh)
    keep_labels = np.unique(label[face])
    out = np.zeros(len(F), dtype=bool)
    out[hf[np.isin(label, keep_labels)]] = True
    return out


def closest_points(points, V, F, *, face_mask=None, reuse: bool = False):
    """Closest points on a triangle mesh (point-to-triangle, not nearest vertex).

    Paper III-B ("the closest point in the original mesh").

    Parameters
    ----------
    points : (k, 3) float
    V : (n, 3) float
    F : (m, 3) int
    face_mask : (m,) bool, optional, keyword-only
        Search only these faces.

    Returns
    -------
    Q : (k, 3) float
        Closest surface points.
    face : (k,) int64
        Face of ``F`` (original indexing) each ``Q`` lies on.
    dist : (k,) float
        ``|points - Q|``.

    Notes
    -----
    ``Q_i = argmin_{q in T_f, f in mask} |p_i - q|`` over the triangles
    ``T_f``; computed with libigl's AABB tree (``igl.point_mesh_squared_distance``).  ``reuse``: the tree
    kept for the next call on the same mesh and face mask (:func:`facelift.geometry.distance.mesh_distance`,
    by the arrays' digest; the same answers bit for bit): :func:`snap_external` asks the same refined head in
    the re-read's first pass and in the final pass (issue 12).
    """
    V = np.ascontiguousarray(V, dtype=np.float64)
    F = _faces(F)
    mask = _face_mask(face_mask, len(F))
    points = np.ascontiguousarray(np.asarray(points, dtype=np.float64).reshape(-1, 3))
    ids = np.flatnonzero(mask)
    if len(ids) == 0:
        raise SurgeryError("closest_points: no face to project onto (empty face mask)")
    if len(points) == 0:
        return np.zeros((0, 3)), np.zeros(0, dtype=np.int64), np.zeros(0)
    if reuse:
        sqr, I, C = mesh_distance(V, F[ids]).closest(points)
    else:
        sqr, I, C = igl.point_mesh_squared_distance(points, V, np.ascontiguousarray(F[ids]))
    return np.asarray(C, dtype=np.float64), ids[np.asarray(I, dtype=np.int64)], np.sqrt(np.maximum(sqr, 0.0))


class MaskQuery:
    """The closest points of a mask ``(MV, MF)`` to vertices of one body ``V``: each vertex asked once (issue 12).

    The cut asks the mask the same question several times about the same body vertices
    (:func:`body_under_mask` about the head's, :func:`faces_in_front` twice about the removed ones,
    paper III-B).  Here libigl's AABB tree of the mask is built once (``igl.AABB``, what
    ``igl.point_mesh_squared_distance`` builds on every call) and each vertex's answer is kept:
    a point's closest point is found by its own descent of the tree, so the answers are those of
    ``igl.point_mesh_squared_distance(V[idx], MV, MF)`` bit for bit, whichever vertices are asked
    together.

    Parameters
    ----------
    V : (n, 3) float, the body; MV : (k, 3) float, MF : (l, 3) int, the mask.
    """

    def __init__(self, V, MV, MF):
        self.V = np.ascontiguousarray(V, dtype=np.float64)
        self.MV = np.ascontiguousarray(MV, dtype=np.float64)
        self.MF = np.ascontiguousarray(_faces(MF))
        self._tree = None
        n = len(self.V)
        self._known = np.zeros(n, bool)
        self._sqr = np.zeros(n)
        self._face = np.zeros(n, np.int64)
        self._C = np.zeros((n, 3))

    def matches(self, V, MV, MF) -> bool:
        """Whether this query answers for body ``V`` and mask ``(MV, MF)`` (the very arrays, or equal ones)."""
        def same(a, b):
            return a is b or (np.shape(a) == np.shape(b) and np.array_equal(a, b))

        return same(V, self.V) and same(MV, self.MV) and same(_faces(MF), self.MF)

    def closest(self, idx):
        """``(sqr (p,), face (p,), C (p, 3))`` for body vertices ``idx`` (p,) int: squared distance, mask face, closest point."""
        idx = np.asarray(idx, np.int64)
        new = np.unique(idx[~self._known[idx]])
        if len(new):
            if self._tree is None:
                self._tree = igl.AABB()
                self._tree.init(self.MV, self.MF)
            sqr, I, C = self._tree.squared_distance(self.MV, self.MF, np.ascontiguousarray(self.V[new]))
            self._sqr[new], self._face[new], self._C[new] = sqr, np.asarray(I, np.int64), C
            self._known[new] = True
        return self._sqr[idx], self._face[idx], self._C[idx]


def snap_external(cp_xyz, external, V, F, *, face_mask=None):
    """Move the external CPs to the closest point of the (refined) body.

    Paper III-B: "the position of the internal ones is kept, while the
    position of the external ones is adjusted to the position of the closest
    point in the original mesh, so as to favor an eventual continuity between
    the mask and the original mesh".

    Parameters
    ----------
    cp_xyz : (c, 3) float
        Triangulated CPs.
    external : (c,) bool
        Which CPs are external (on the mask border).
    V : (n, 3) float
    F : (m, 3) int
        The body after :func:`~facelift.surgery.subdivide.refine_to_edge_length`.
    face_mask : (m,) bool, optional, keyword-only
        Snap onto these faces only (e.g. the head region).

    Returns
    -------
    cp_xyz_new : (c, 3) float
        External CPs on the surface, internal CPs unchanged.
    """
    cp = np.array(cp_xyz, dtype=np.float64).reshape(-1, 3)
    external = np.asarray(external, dtype=bool)
    if external.shape != (len(cp),):
        raise ValueError(f"external must have shape ({len(cp)},), got {external.shape}")
    if external.any():
        Q, _, _ = closest_points(cp[external], V, F, face_mask=face_mask, reuse=True)
        cp[external] = Q
    return cp


def template_mask(T_V, T_F, B, bases, *, allowed_vertices=None):
    """The template's mask: vertices inside the pyramids, faces with all three inside.

    Paper III-B: "A triangle belongs to the mask if all its vertices belong
    to the mask volume.  A vertex belongs to the mask volume if it belongs
    to one of the control pyramids."  The other template triangles are
    dropped.

    Parameters
    ----------
    T_V : (n, 3) float
        Template vertices.
    T_F : (m, 3) int
    B : (3,) float
        Template barycenter.
    bases : (k, 3, 3) float
        Template pyramid bases.
    allowed_vertices : (n,) bool, optional, keyword-only
        Vertices that may belong to the mask at all (e.g. the template's
        head or face part), since the pyramids are infinite outward.

    Returns
    -------
    inside_vertex : (n,) bool
    keep_faces : (m,) bool
    """
    T_V = np.asarray(T_V, dtype=np.float64)
    T_F = _faces(T_F)
    inside = pyramid_coordinates(T_V, B, bases)[0] >= 0
    if allowed_vertices is not None:
        allowed = np.asarray(allowed_vertices, dtype=bool)
        if allowed.shape != (len(T_V),):
            raise ValueError(f"allowed_vertices must have shape ({len(T_V)},), got {allowed.shape}")
        inside &= allowed
    return inside, inside[T_F].all(axis=1)


def body_cut(V, F, head_faces, B, bases):
    """Body faces to drop: head faces with a vertex inside the person's pyramids.

    Paper III-B: "For the original mesh ... the triangles with at least one
    vertex inside the control pyramids are deleted, so that they can be
    replaced by the transformed synthetic ones."  The pyramids are infinite
    outward, so only the head region is considered (never the shoulders or
    a raised hand).

    Parameters
    ----------
    V : (n, 3) float
        The (refined) body.
    F : (m, 3) int
    head_faces : (m,) bool
        From :func:`head_region` (carried through the refinement).
    B : (3,) float
        The person's barycenter.
    bases : (k, 3, 3) float
        The person's pyramid bases (snapped CPs).

    Returns
    -------
    inside_vertex : (n,) bool
        Vertices of head faces inside some pyramid (False elsewhere).
    keep_faces : (m,) bool
        ``~(head_faces & any vertex inside)``.
    """
    V = np.asarray(V, dtype=np.float64)
    F = _faces(F)
    head_faces = _face_mask(head_faces, len(F), "head_faces")
    cand = np.unique(F[head_faces])
    inside = np.zeros(len(V), dtype=bool)
    if len(cand):
        inside[cand] = pyramid_coordinates(V[cand], B, bases)[0] >= 0
    drop = head_faces & inside[F].any(axis=1)
    return inside, ~drop


def body_under_mask(V, F, head_faces, MV, MF, tol, *, query=None):
    """Head faces of the body that the mask covers: a vertex projects onto the mask's interior within ``tol``.

    Paper III-B cuts the body faces with a vertex inside the pyramids and
    keeps the template faces inside them; the two agree seen from the
    barycenter, but where the surface runs along the pyramids' rays (under
    the jaw, the throat, the neck) a kept body strip can lie under (or over)
    the mask's edge.  The shores then overlap, the hole between them folds,
    and its patch crosses the mask (sweep capture c022: 32 patch-mask pairs).
    A body vertex whose closest point on the mask is not on the mask's
    border (its closest point is inside a mask face, or on an edge or a
    vertex that is not the border's) and is nearer than ``tol`` is under the
    mask; its faces go.

    Parameters
    ----------
    V : (n, 3) float, F : (m, 3) int
        The refined body.
    head_faces : (m,) bool
        The faces that may be cut.
    MV : (k, 3) float, MF : (l, 3) int
        The mask (transformed template vertices and the mask's faces).
    tol : float
        Largest distance to the mask (metres).
    query : :class:`MaskQuery`, optional
        The mask's closest points to ``V``'s vertices, shared with the cut's other questions.

    Returns
    -------
    (m,) bool
        Head faces with a vertex under the mask.
    """
    V = np.asarray(V, dtype=np.float64)
    F = _faces(F)
    head_faces = _face_mask(head_faces, len(F), "head_faces")
    MF = _faces(MF)
    cand = np.unique(F[head_faces])
    out = np.zeros(len(F), bool)
    if len(cand) == 0 or len(MF) == 0:
        return out
    if query is not None and query.matches(V, MV, MF):
        sqr, I, C = query.closest(cand)
    else:
        sqr, I, C = igl.point_mesh_squared_distance(V[cand], np.ascontiguousarray(MV, dtype=np.float64), MF)
    T = MF[np.asarray(I, np.int64)]
    mv = np.asarray(MV, dtype=np.float64)
    bc = igl.barycentric_coordinates(np.ascontiguousarray(C), mv[T[:, 0]], mv[T[:, 1]], mv[T[:, 2]])
    be = boundary_edges(MF)
    on_border = np.zeros(len(mv), bool)
    on_border[be.ravel()] = True
    n = len(mv)
    keys = np.concatenate([be[:, 0] * n + be[:, 1], be[:, 1] * n + be[:, 0]])
    eps = 1e-6
    # the closest point is on the border if it lies on a border vertex or on a border edge
    border = np.zeros(len(cand), bool)
    for k in range(3):
        a, b = T[:, (k + 1) % 3], T[:, (k + 2) % 3]
        on_edge = bc[:, k] < eps
        border |= on_edge & np.isin(a * n + b, keys)
        border |= (bc[:, k] > 1 - eps) & on_border[T[:, k]]
    under = np.zeros(len(V), bool)
    under[cand] = ~border & (np.sqrt(np.maximum(sqr, 0.0)) < tol)
    return head_faces & under[F].any(axis=1)


def body_at_mask_edge(V, F, head_faces, keep, MV, MF, tol, *, contacts=None, query=None) -> np.ndarray:
    """Kept body faces at the mask's edge that must go with the cut: under the mask or through it (issue 9).

    :func:`body_under_mask` and :func:`body_crossing_mask`, both tested on the
    head faces and on the faces just below the guillotine plane (those with a
    head-face vertex): at the jaw the mask's edge reaches the plane through
    the lowest CP, and a kept body strip straddling it under the mask (sweep
    capture c004_p5_n2: a body-shore vertex 1.2 mm under the mask's interior)
    or through it (capture u41) leaves shores that overlap.  No shore move
    or hole fill can undo that: the repair stage cut the mask faces next to
    it out (12 and 15 mask faces).  The band is one face deep and the faces
    below the plane are not subdivided, so it reaches one coarse edge down.

    Parameters
    ----------
    V : (n, 3) float, F : (m, 3) int
        The refined body.
    head_faces : (m,) bool
        Its head faces (above the guillotine plane).
    keep : (m,) bool
        The body faces the cut keeps so far.
    MV, MF, tol, contacts, query
        As for :func:`body_under_mask` and :func:`body_crossing_mask`.

    Returns
    -------
    (m,) bool
        Faces of ``keep`` to drop.
    """
    F = _faces(F)
    head_faces = _face_mask(head_faces, len(F), "head_faces")
    keep = _face_mask(keep, len(F), "keep")
    band = faces_with_vertices(F, F[head_faces].ravel(), len(V)) if head_faces.any() else head_faces
    drop = keep & body_under_mask(V, F, band, MV, MF, tol, query=query)
    return drop | body_crossing_mask(V, F, keep & band & ~drop, MV, MF, contacts=contacts)


def body_crossing_mask(V, F, faces, MV, MF, *, contacts=None) -> np.ndarray:
    """Body faces that the mask crosses: ``faces`` that intersect a mask face (issue 9: the face arrives whole).

    Paper III-B cuts the body faces with a vertex inside the pyramids, and
    :func:`body_under_mask` those with a vertex under the mask; both test the
    body's vertices.  Where the mask's edge runs under the body's shore at a
    grazing angle (by the ear and the jaw on raw voxel hulls, the mask a
    millimetre inside the hull), a kept body face can have all three vertices
    outside the pyramids and beyond the mask's border while the mask's border
    faces pass through it.  No shore move or hole fill can undo that crossing:
    the repair stage then cut the mask faces out (capture u41: 2 body faces
    through 5 mask faces, 15 mask faces cut).  Such a body face is tested
    face against face (:func:`facelift.geometry.intersections.self_intersections`,
    Möller's triangle test) and goes with the cut; the shores then meet
    without overlapping.

    Parameters
    ----------
    V : (n, 3) float, F : (m, 3) int
        The refined body.
    faces : (m,) bool
        The body faces that may be cut (the head faces still kept).
    MV : (k, 3) float, MF : (l, 3) int
        The mask (transformed template vertices and the mask's faces).
    contacts : (e,) int, optional
        Mask vertices that lie on the body by construction (the snapped
        external CPs): the mask faces at them are not tested (the bridge
        stage joins them to the body, :func:`facelift.surgery.bridge.attach_cps`).

    Returns
    -------
    (m,) bool
        ``faces`` that intersect (or touch) a tested mask face.
    """
    V = np.asarray(V, dtype=np.float64)
    F = _faces(F)
    faces = _face_mask(faces, len(F), "faces")
    MF = _faces(MF)
    if contacts is not None and len(MF):
        at = np.zeros(len(MV), bool)
        at[np.asarray(contacts, np.int64)] = True
        MF = MF[~at[MF].any(axis=1)]
    out = np.zeros(len(F), bool)
    cand = np.flatnonzero(faces)
    if len(cand) == 0 or len(MF) == 0:
        return out
    # body and mask share no vertex here: any contact is a crossing
    used = np.unique(F[cand])
    W = np.vstack([V[used], np.asarray(MV, dtype=np.float64)])
    G = np.vstack([np.searchsorted(used, F[cand]), MF + len(used)])
    is_mask = np.arange(len(G)) >= len(cand)
    # body against mask only (issue 12: the pairs within the mask, its own neighbours, are not looked for)
    pairs = self_intersections(W, G, faces=is_mask, across=True)
    if len(pairs) == 0:
        return out
    out[cand[pairs[:, 0]]] = True  # pairs are sorted: the body face (lower row) first
    return out


def straighten_shore(V, F, keep, B, loop, *, max_move: float = 0.4) -> tuple[np.ndarray, np.ndarray]:
    """The body's shore moved along the body onto the pyramids' sides, as far as ``max_move`` edges (issue 11).

    Paper III-B deletes the body triangles with a vertex inside the pyramids, so the shore follows the body's
    edges: a saw-tooth between 0 and one edge outside the pyramids' side planes (each through the barycenter
    ``B`` and two consecutive seam CPs).  Each shore vertex ``v`` moves in the body's tangent plane towards its
    side plane (the one of the seam segment nearest to it; unit normal ``n`` out of the pyramids, ``s = (v - B) .
    n >= 0``): by ``-s t / (t . n)``, ``t`` the plane's normal projected onto the tangent plane, at most
    ``max_move`` times the vertex's mean kept-edge length, and not at all where a kept face at it would turn
    by more than 30 degrees or lose more than half its area.  The kept faces only stretch towards the hole.

    Parameters
    ----------
    V : (n, 3) float, F : (m, 3) int
    keep : (m,) bool
        The faces the cut keeps (one hole).
    B : (3,) float
    loop : (e, 3) float
        The seam CPs in the external loop's order.
    max_move : float

    Returns
    -------
    V2 : (n, 3) float64
        ``V`` with the shore vertices moved.
    moved : (n,) bool
    """
    from facelift.geometry.mesh import face_normals, vertex_normals
    from facelift.geometry.topology import edges_of

    V = np.asarray(V, dtype=np.float64)
    F = _faces(F)
    keep = np.asarray(keep, bool)
    Fk = F[keep]
    be = boundary_edges(Fk)
    # the shore: the kept faces' border where a cut face was (not the body's own border, if it has one)
    outer = boundary_edges(F)
    if len(outer) and len(be):
        n_v = len(V)
        key = np.sort(be, axis=1) @ np.array([n_v, 1])
        be = be[~np.isin(key, np.sort(outer, axis=1) @ np.array([n_v, 1]))]
    moved = np.zeros(len(V), bool)
    if len(be) == 0:
        return V.copy(), moved
    shore = np.unique(be)
    A = np.asarray(loop, dtype=np.float64)
    Bn = np.roll(A, -1, axis=0)
    n = np.cross(A - B, Bn - B)
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
    n *= np.where(((A.mean(0) - B) @ n.T) > 0, -1.0, 1.0)[:, None]  # out of the pyramids: away from their axis
    P = V[shore]
    AB = Bn - A
    t = np.einsum("skj,kj->sk", P[:, None, :] - A[None], AB) / np.maximum(np.einsum("kj,kj->k", AB, AB), 1e-300)
    X = A[None] + np.clip(t, 0, 1)[..., None] * AB[None]
    k = np.argmin(((X - P[:, None, :]) ** 2).sum(-1), axis=1)
    nk = n[k]
    d = np.einsum("ij,ij->i", P - B, nk)
    N = vertex_normals(V, Fk, at=shore)[shore]
    tang = nk - np.einsum("ij,ij->i", nk, N)[:, None] * N
    tn = np.einsum("ij,ij->i", tang, nk)
    E = edges_of(Fk)
    le = np.linalg.norm(V[E[:, 0]] - V[E[:, 1]], axis=1)
    mean_edge = (np.bincount(E.ravel(), weights=np.repeat(le, 2), minlength=len(V))
                 / np.maximum(np.bincount(E.ravel(), minlength=len(V)), 1))[shore]
    alpha = np.where((d > 0) & (tn > 1e-3), -d / np.maximum(tn, 1e-3), 0.0)
    step = alpha[:, None] * tang
    size = np.linalg.norm(step, axis=1)
    cap = max_move * mean_edge
    step *= np.minimum(1.0, cap / np.maximum(size, 1e-300))[:, None]
    V2 = V.copy()
    V2[shore] += step
    # no kept face at a moved vertex may turn or shrink much: undo its vertices' moves
    at = faces_with_vertices(Fk, shore, len(V))
    n0 = face_normals(V, Fk[at], unit=False)
    n1 = face_normals(V2, Fk[at], unit=False)
    a0, a1 = np.linalg.norm(n0, axis=1), np.linalg.norm(n1, axis=1)
    cos = np.einsum("ij,ij->i", n0, n1) / np.maximum(a0 * a1, 1e-300)
    bad = (cos < np.cos(np.radians(30.0))) | (a1 < 0.5 * a0)
    if bad.any():
        undo = np.intersect1d(np.unique(Fk[at][bad]), shore)
        V2[undo] = V[undo]
    moved[shore] = np.any(V2[shore] != V[shore], axis=1)
    return V2, moved


def largest_component(F, keep):
    """(m,) bool: of the faces in ``keep``, only the largest edge-connected component."""
    F = _faces(F)
    keep = np.asarray(keep, bool)
    idx = np.flatnonzero(keep)
    if len(idx) == 0:
        return keep.copy()
    _, lab = face_components(F[idx])
    out = np.zeros_like(keep)
    out[idx[lab == np.argmax(np.bincount(lab))]] = True
    return out


def regularize_region(F, keep, *, max_rounds: int = 50):
    """Make a cut leave one connected part with exactly one simple hole.

    Paper III-B deletes the body triangles with a vertex inside the pyramids;
    on real meshes that can leave small islands of kept triangles inside the
    hole, small extra holes outside it, and "pinch" vertices where the hole
    touches itself.  Those would make the shores ill-defined (III-C), so:

    1. of the dropped faces only the largest edge-connected component is the
       hole; smaller dropped components are restored;
    2. of the kept faces only the largest component is kept;
    3. every kept face at a pinch vertex (a boundary vertex with more than one
       outgoing boundary edge) is dropped; repeat until stable.

    Parameters
    ----------
    F : (m, 3) int, the body (or the template)
    keep : (m,) bool, faces kept by :func:`body_cut` (or the mask faces of
        :func:`template_mask`: there the "hole" is the dropped skull, and
        enclosed pockets the cones miss are restored to the mask)

    Returns
    -------
    keep : (m,) bool, a superset/subset adjustment of the input mask
    """
    F = _faces(F)
    keep = np.asarray(keep, bool).copy()
    A = face_adjacency(F)

    def largest(mask):
        idx = np.flatnonzero(mask)
        if len(idx) == 0:
            return mask
        n, lab = connected_components(A[idx][:, idx], directed=False)
        if n <= 1:
            return mask
        big = np.argmax(np.bincount(lab))
        out = np.zeros_like(mask)
        out[idx[lab == big]] = True
        return out

    for _ in range(max_rounds):
        before = keep.copy()
        hole = largest(~keep)
        keep = ~hole
        keep = largest(keep)
        pinch = boundary_pinches(boundary_edges(F[keep]))
        if len(pinch):
            keep &= ~np.isin(F, pinch).any(axis=1)
        if np.array_equal(keep, before):
            break
    return keep


def faces_in_front(V, F, faces, MV, MF, *, depth: float, query=None) -> np.ndarray:
    """``(m,) bool``: faces among ``faces`` ((m,) bool) whose three corners lie more than ``depth`` in front of the mask.

    In front: the corner's closest point on the mask ``(MV, MF)`` is inside it, not on its border, on its
    outer side (:func:`facelift.surgery.verdict.removed_beyond_face`'s measure).  The pyramids' cut (paper
    III-B) takes everything in front of the face inside the cones; a hand touching the face lies there
    6-35 cm in front of it (the trial's c33, c36), the hull's looseness and hair within 5 cm.
    ``query``: a :class:`MaskQuery` of ``V`` and the mask, shared with the cut's other questions.
    """
    from facelift.surgery.verdict import removed_beyond_face

    F = _faces(F)
    faces = np.asarray(faces, bool)
    cand = np.zeros(len(V), bool)
    cand[F[faces].ravel()] = True
    far = np.zeros(len(V), bool)
    idx = np.flatnonzero(cand)
    closest = query.closest(idx) if query is not None and query.matches(V, MV, MF) else None
    d, beside = removed_beyond_face(np.asarray(V)[idx], MV, MF, closest=closest)
    far[idx] = (d > depth) & ~beside
    return faces & far[F].all(axis=1)


def keep_parts_in_front(F, keep_cut, keep_regular, front, *, max_rounds: int = 20) -> np.ndarray:
    """``(m,) bool``: ``keep_regular`` plus the kept parts the regularisation dropped that reach in front of the face.

    ``keep_cut``: the cut's kept faces with the ``front`` faces restored, before
    :func:`regularize_region`; ``keep_regular``: after it (one part, one hole).  A component of
    ``keep_cut`` outside the regular part that holds a ``front`` face (a hand whose contact with
    the chin went with the face, an island) is kept, its faces at pinch vertices dropped until
    none is left; its holes are closed by the fill like any other.
    """
    F = _faces(F)
    extra = np.asarray(keep_cut, bool) & ~np.asarray(keep_regular, bool)
    # only vertices shared with the regular part would join the two at a vertex: drop the island's faces there
    for _ in range(max_rounds):
        idx = np.flatnonzero(extra)
        if len(idx) == 0:
            break
        _, lab = face_components(F[idx])
        good = np.isin(lab, np.unique(lab[front[idx]]))
        extra[idx[~good]] = False
        shared = np.zeros(int(F.max()) + 1, bool)
        shared[F[keep_regular].ravel()] = True
        at = extra & shared[F].any(axis=1)
        keep = keep_regular | extra
        pinch = boundary_pinches(boundary_edges(F[keep]))
        bad = at | (extra & np.isin(F, pinch).any(axis=1))
        if not bad.any():
            break
        extra &= ~bad
    return keep_regular | extra
