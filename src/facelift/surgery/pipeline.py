"""The face-lift surgery, stage by stage.  The only module that knows the stage order.

Paper: Pages, Arnaldo, Moran, *Face Lift Surgery for Reconstructed Virtual
Humans*.  Stages (paper section):

1. triangulate   CPs from >= 2 calibrated views (III-A); a CP seen in one
                 photograph on its ray, at the template's predicted depth
                 behind the visual hull; a CP seen in none predicted
2. place         template CPs, pyramids and barycenter; the rigid part of the
                 CP correspondence carries the template's ``up`` (III-A)
3. refine        guillotine plane through the lowest CP; butterfly subdivision
                 of the head triangles only (III-B)
4. snap          external CPs to the closest point of the refined body (III-B)
5. transform     template vertices inside the mask volume through their
                 pyramid coordinates (u, v, delta) (III-B, Fig. 3)
6. cut           template triangles with a vertex outside the mask; body
                 triangles with a vertex inside the person's pyramids (III-B)
7. bridge        CPs to the shore they are not connected to (III-C, Fig. 4)
8. adapt         mask-shore vertices onto the body shore (III-C)
9. fill          each hole triangulated without new vertices (III-C, Liepa)
"""

from __future__ import annotations

import time
import warnings
from contextlib import contextmanager
from dataclasses import dataclass, field

import numpy as np

from facelift.errors import SurgeryError, TriangulationError
from facelift.geometry.mesh import Mesh, mean_edge_length
from facelift.geometry.topology import boundary_loops
from facelift.surgery.holes import triangulate_hole
from facelift.surgery.kinds import FaceKind
from facelift.surgery.triangulate import triangulate_cps

__all__ = ["Result", "run", "triangulate_case", "person_cps", "cp_sources", "FACE_KIND"]

#: face kind names and values in :attr:`Result.face_kind` (:class:`~facelift.surgery.kinds.FaceKind`)
FACE_KIND = {k.name.lower(): int(k) for k in FaceKind}


@dataclass(frozen=True)
class Result:
    """Output of :func:`run`.

    Attributes
    ----------
    mesh : the final mesh (metres, the case's world frame)
    face_kind : (m,) int8, see :data:`FACE_KIND`
    landmarks : CP name -> vertex index in ``mesh``
    cp_xyz : (c, 3) the CP positions used (after snapping), template CP order
    report : JSON-able dict (inputs, stage times, counts, checks)
    """

    mesh: Mesh
    face_kind: np.ndarray
    landmarks: dict
    cp_xyz: np.ndarray
    report: dict
    case: object = field(repr=False, default=None)
    triangulation: object = field(repr=False, default=None)

    @property
    def ok(self) -> bool:
        return bool(self.report.get("checks", {}).get("valid", False))

    def summary_line(self) -> str:
        c = self.report.get("checks", {})
        t = self.report.get("timings_s", {}).get("total", float("nan"))
        return (f"result: {self.mesh.n_vertices} vertices, {self.mesh.n_faces} triangles; "
                f"{'valid' if self.ok else 'INVALID'} (closed={c.get('closed')}, manifold={c.get('edge_manifold')}, "
                f"self-intersections={c.get('self_intersections')}); surgery {t:.2f} s")


class _Timer:
    def __init__(self, progress):
        self.times: dict[str, float] = {}
        self.progress = progress

    @contextmanager
    def stage(self, name):
        if self.progress:
            self.progress(name, "start")
        t0 = time.perf_counter()
        yield
        dt = time.perf_counter() - t0
        self.times[name] = self.times.get(name, 0.0) + dt
        if self.progress:
            self.progress(name, "end", dt)


def _cap_inner_holes(V, F, external_vertices):
    """Triangulate every boundary loop of the mask but the outer one (paper III-C's hole filling).

    The outer loop is the one nearest the external CPs; the others are pockets
    the pyramids' cones do not reach (e.g. the throat end of a mouth cavity).
    Returns the cap faces ``(k, 3)``.
    """
    loops = boundary_loops(F)
    if len(loops) <= 1:
        return np.zeros((0, 3), np.int64)
    E = V[np.asarray(external_vertices)]
    score = [np.min(np.linalg.norm(V[l][:, None] - E[None], axis=2)) for l in loops]
    outer = int(np.argmin(score))
    caps = [triangulate_hole(V, l) for i, l in enumerate(loops) if i != outer]
    return np.vstack(caps).astype(np.int64)


def _head_component(F, n_vertices, head_faces):
    """(m,) bool: the faces of the connected component holding most head faces."""
    from facelift.geometry.topology import connected_components

    _, lab = connected_components(F, n_vertices)
    face_lab = lab[F[:, 0]]
    return face_lab == np.bincount(face_lab[head_faces]).argmax()


def triangulate_case(case, *, predictor: str = "rbf"):
    """3D positions of the CPs of ``case`` that have no ``points_3d`` (paper III-A).

    CPs clicked in two photographs or more are triangulated; the others are
    placed through the template fitted to those (and to ``points_3d``): on
    their ray and behind the visual hull (``case.body``) when clicked once,
    predicted when never clicked (:func:`facelift.surgery.triangulate.place_cps`).
    Rows in template CP order; ``source`` and ``sigma_mm`` say how each came.
    """
    from facelift.surgery.triangulate import Triangulation, place_cps

    T = case.template
    names = [n for n in T.cp_names if n not in case.points_3d]
    if not names:  # every CP is in points_3d: nothing to place, possibly no clicks at all
        views = tuple(sorted(case.points_2d))
        return Triangulation((), views, np.zeros((0, 3)), np.zeros((0, len(views))), np.zeros(0), [])
    return place_cps(case.cameras, case.points_2d, names, T.cp_positions(), case.body,
                     given=case.points_3d, template_names=T.cp_names, predictor=predictor)


def cp_sources(case, tri) -> dict:
    """Report block: CP name -> ``{"source", "sigma_mm", "n_views"}`` (``given`` for ``points_3d``)."""
    out = {n: {"source": "given", "sigma_mm": 0.0, "n_views": sum(n in c for c in case.points_2d.values())}
           for n in case.points_3d}
    for row in tri.table():
        out[row["cp"]] = {"source": row["source"], "sigma_mm": row["sigma_mm"], "n_views": row["n_views"]}
    return {n: out[n] for n in case.template.cp_names if n in out}


def person_cps(case, tri) -> np.ndarray:
    """(c, 3) CP positions in template CP order: ``points_3d`` first, then triangulated."""
    T = case.template
    X = np.zeros((len(T.cp_names), 3))
    idx = {n: i for i, n in enumerate(tri.names)}
    for i, n in enumerate(T.cp_names):
        if n in case.points_3d:
            X[i] = case.points_3d[n]
        elif n in idx:
            X[i] = tri.X[idx[n]]
        else:  # load_case guarantees this cannot happen
            raise TriangulationError(f"CP '{n}' has no 3D position")
    return X


#: The result may keep no self-intersection, inherited or not, this close to the face (metres).
NEAR_FACE = 0.03


def _verdict(body, mesh, face_kind, cp_vertex, cp_final, *, check_intersections=True, near_face=NEAR_FACE) -> dict:
    """The checks of the result and its validity, compared with the input body itself.

    Valid: closed, edge- and vertex-manifold, oriented, the body's Euler
    characteristic, the landmarks in place, and

    * no self-intersecting pair of faces that the input body lacks: a pair is
      *inherited* only if both faces lie on the faces of an intersecting pair
      of the input (geometry, not face labels: :func:`_inherited_pairs`);
      pairs are found by :func:`facelift.geometry.intersections.self_intersections`
      and confirmed with exact predicates (:func:`_confirmed_pairs`), in the
      input as in the result;
    * no self-intersection at all, inherited or not, within ``near_face`` of
      the face (the mask);
    * no zero-area face, except copies of the input's own (same corners)
      farther than ``near_face`` from the face.
    """
    from facelift.geometry.intersections import self_intersections
    from facelift.geometry.quality import mesh_checks
    from facelift.geometry.topology import euler_characteristic

    checks = mesh_checks(mesh.V, mesh.F, self_intersections=False)
    near = _near_face(mesh, face_kind, near_face)
    checks["near_face_m"] = float(near_face)
    deg = _zero_area(mesh.V, mesh.F)
    deg_inherited = deg & _copied_faces(mesh, body, deg) & ~near
    checks["degenerate_faces_inherited"] = int(deg_inherited.sum())
    checks["degenerate_faces_near_face"] = int((deg & near).sum())
    ok_si = True
    if check_intersections:
        pin, _ = _confirmed_pairs(body.V, body.F, self_intersections(body.V, body.F))
        pairs, touching = _confirmed_pairs(mesh.V, mesh.F, self_intersections(mesh.V, mesh.F))
        checks["self_intersections_touching"] = touching
        inherited = _inherited_pairs(mesh, body, pairs, pin)
        near_pairs = near[pairs].any(axis=1) if len(pairs) else np.zeros(0, bool)
        body_near = _near_points(body.V[body.F].mean(axis=1), mesh, face_kind, near_face)
        checks["self_intersections"] = int(len(pairs))
        checks["self_intersections_input"] = int(len(pin))
        checks["self_intersections_input_near_face"] = int(body_near[pin].any(axis=1).sum()) if len(pin) else 0
        checks["self_intersections_inherited"] = int((inherited & ~near_pairs).sum())
        checks["self_intersections_from_input"] = checks["self_intersections_inherited"]  # older name
        checks["self_intersections_new"] = int((~inherited).sum())
        checks["self_intersections_near_face"] = int(near_pairs.sum())
        ok_si = checks["self_intersections_new"] == 0 and checks["self_intersections_near_face"] == 0
    else:
        checks["self_intersections"] = None
    checks["fill_patches_in_mask"] = _fill_patches_in_mask(mesh.F, face_kind)
    checks["expected_euler_characteristic"] = euler_characteristic(body.F)
    in_range = bool(np.all((cp_vertex >= 0) & (cp_vertex < len(mesh.V))))
    # every landmark is a distinct vertex of the surface (one that a face uses), not a stray point
    on_surface = in_range and bool(np.isin(cp_vertex, mesh.F.ravel()).all())
    checks["landmarks_off_surface"] = int((~np.isin(cp_vertex, mesh.F.ravel())).sum()) if in_range else None
    checks["landmarks_valid"] = bool(in_range and on_surface and len(np.unique(cp_vertex)) == len(cp_vertex))
    # shore adaptation may move CPs near the shore a little; say how much
    checks["cp_max_shift_mm"] = float(np.linalg.norm(mesh.V[cp_vertex] - cp_final, axis=1).max() * 1000)
    checks["valid"] = bool(
        checks["closed"] and checks["edge_manifold"] and checks["vertex_manifold"] and checks["oriented"]
        and checks["degenerate_faces_area"] == checks["degenerate_faces_inherited"]
        and ok_si
        and checks["euler_characteristic"] == checks["expected_euler_characteristic"]
        and checks["landmarks_valid"])
    return checks


def _confirmed_pairs(V, F, pairs) -> tuple[np.ndarray, int]:
    """The pairs of ``pairs`` that exact predicates confirm, and how many they do not.

    :func:`facelift.geometry.intersections.self_intersections` counts faces closer
    than ``1e-9`` of the diagonal as touching (conservative, fast); each pair
    it reports is re-tested with libigl's exact predicates
    (``igl.predicates.find_self_intersections`` on the sub-mesh of the
    reported faces, shared corners kept shared).  Pairs only within the
    tolerance (a hole patch lying flat on a body face, a nanometre apart)
    are returned as a count.
    """
    if len(pairs) == 0:
        return pairs, 0
    import igl.predicates

    faces = np.unique(pairs)
    sub = np.ascontiguousarray(F[faces], dtype=np.int64)
    verts, local = np.unique(sub, return_inverse=True)
    _, hits, _ = igl.predicates.find_self_intersections(np.ascontiguousarray(V[verts], dtype=np.float64),
                                                        np.ascontiguousarray(local.reshape(-1, 3)), False)
    hits = np.sort(faces[np.asarray(hits, np.int64).reshape(-1, 2)], axis=1)
    m = np.int64(len(F))
    ok = np.isin(pairs[:, 0] * m + pairs[:, 1], hits[:, 0] * m + hits[:, 1])
    return pairs[ok], int((~ok).sum())


def _fill_patches_in_mask(F, face_kind) -> list:
    """Sizes of the hole-filling patches that lie inside the mask (bordered by mask faces only).

    Fill faces are grouped by shared edges; a group none of whose other
    neighbours is a body or bridge face is an island in the face.
    """
    import scipy.sparse as sp
    from scipy.sparse.csgraph import connected_components

    fill = np.flatnonzero(face_kind == FACE_KIND["fill"])
    if len(fill) == 0:
        return []
    m = len(F)
    e = np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1)
    key = e[:, 0] * np.int64(F.max() + 1) + e[:, 1]
    fid = np.tile(np.arange(m), 3)
    o = np.argsort(key, kind="stable")
    same = key[o][1:] == key[o][:-1]
    a, b = fid[o][:-1][same], fid[o][1:][same]
    A = sp.coo_matrix((np.ones(len(a)), (a, b)), shape=(m, m)).tocsr()
    A = A + A.T
    is_fill = face_kind == FACE_KIND["fill"]
    n, lab = connected_components(A[fill][:, fill], directed=False)
    out = []
    for c in range(n):
        faces = fill[lab == c]
        nb = np.unique(A[faces].indices)
        nb = nb[~is_fill[nb]]
        if len(nb) and np.all(face_kind[nb] == FACE_KIND["mask"]):
            out.append(int(len(faces)))
    return out


def _removed_mask_faces(V, F_before, kind_before, F_after) -> dict:
    """Mask faces a repair removed: how many, and where (centroids, metres), for the report."""
    def keys(F):
        S = np.sort(F, axis=1)
        return S[:, 0] * np.int64(len(V)) ** 2 + S[:, 1] * np.int64(len(V)) + S[:, 2]

    mask = np.flatnonzero(kind_before == FACE_KIND["mask"])
    gone = mask[~np.isin(keys(F_before[mask]), keys(F_after))]
    out = {"mask_faces_removed": int(len(gone))}
    if len(gone):
        out["mask_faces_removed_at"] = np.round(V[F_before[gone]].mean(axis=1), 4).tolist()
        out["mask_faces_removed_why"] = ("hole patches next to them still intersected after re-filling the holes "
                                         "with the mask kept whole (or they intersected the mask after relaxing "
                                         "it): cut out with the patches and the hole filled again")
        warnings.warn(f"mask: {len(gone)} face(s) were cut out with intersecting hole patches near them and the "
                      f"hole filled again (first near {out['mask_faces_removed_at'][0]} m); "
                      f"see report.json counts.mask_repair")
    return out


def _zero_area(V, F, area_tol=1e-12) -> np.ndarray:
    """``(m,) bool``: faces of area below ``area_tol * diag^2`` (as :func:`mesh_checks` counts them)."""
    used = np.unique(F)
    diag = float(np.linalg.norm(V[used].max(0) - V[used].min(0))) if len(used) else 0.0
    a = 0.5 * np.linalg.norm(np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]), axis=1)
    return a < area_tol * diag * diag


def _near_points(P, mesh, face_kind, radius) -> np.ndarray:
    """``(p,) bool``: points within ``radius`` of a vertex of the mask (the face)."""
    from scipy.spatial import cKDTree

    mask_v = np.unique(mesh.F[face_kind == FACE_KIND["mask"]])
    if len(mask_v) == 0 or len(P) == 0:
        return np.zeros(len(P), bool)
    d, _ = cKDTree(mesh.V[mask_v]).query(P, distance_upper_bound=radius)
    return np.isfinite(d)


def _near_face(mesh, face_kind, radius) -> np.ndarray:
    """``(m,) bool``: faces of ``mesh`` with a corner within ``radius`` of the face (the mask)."""
    near_v = _near_points(mesh.V, mesh, face_kind, radius)
    return near_v[mesh.F].any(axis=1)


def _copied_faces(mesh, body, which) -> np.ndarray:
    """``(m,) bool``: faces (among ``which``) whose three corners are exactly those of a face of the input body."""
    out = np.zeros(mesh.n_faces, bool)
    idx = np.flatnonzero(which)
    if len(idx) == 0:
        return out

    def keys(V, F):
        c = np.sort(np.ascontiguousarray(V[F]).view(np.dtype((np.void, 24))).reshape(len(F), 3), axis=1)
        return np.ascontiguousarray(c).view(np.dtype((np.void, 72))).ravel()

    out[idx] = np.isin(keys(mesh.V, mesh.F[idx]), keys(body.V, body.F))
    return out


def _inherited_pairs(mesh, body, pairs, input_pairs, rel_tol=1e-9) -> np.ndarray:
    """``(k,) bool``: result pairs whose two faces lie on the two faces of one intersecting input pair.

    A result face *lies on* an input face when its three corners are within
    ``rel_tol`` times the bounding-box diagonal of that face's plane and
    inside it (barycentric coordinates ``>= -rel_tol``): a body face kept as
    it was, or a child of one split without moving (linear subdivision).
    Each result face is matched to the input face of ``input_pairs``
    nearest to its centroid.
    """
    if len(pairs) == 0 or len(input_pairs) == 0:
        return np.zeros(len(pairs), bool)
    import igl

    cand = np.unique(input_pairs)
    tol = rel_tol * max(mesh.bbox_diagonal(), 1e-300)
    faces = np.unique(pairs)
    C = mesh.V[mesh.F[faces]].mean(axis=1)
    _, hit, _ = igl.point_mesh_squared_distance(C, body.V, np.ascontiguousarray(body.F[cand]))
    owner = cand[np.asarray(hit, np.int64)]
    A, B, Cc = (body.V[body.F[owner, k]] for k in range(3))
    on = np.ones(len(faces), bool)
    for k in range(3):
        on &= _on_triangle(mesh.V[mesh.F[faces, k]], A, B, Cc, tol)
    lut = np.full(mesh.n_faces, -1, np.int64)
    lut[faces[on]] = owner[on]
    o = np.sort(lut[pairs], axis=1)
    m = np.int64(body.n_faces)
    known = np.unique(np.sort(input_pairs, axis=1) @ np.array([m, 1]))
    return (o[:, 0] >= 0) & np.isin(o[:, 0] * m + o[:, 1], known)


def _on_triangle(P, A, B, C, tol) -> np.ndarray:
    """``(p,) bool``: point ``P[i]`` within ``tol`` of the plane of triangle ``(A[i], B[i], C[i])`` and inside it."""
    n = np.cross(B - A, C - A)
    ln = np.linalg.norm(n, axis=1)
    ok = ln > 0
    nu = n / np.where(ok, ln, 1.0)[:, None]
    close = np.abs(np.einsum("ij,ij->i", P - A, nu)) <= tol
    # barycentric coordinates of the projection
    v0, v1, v2 = B - A, C - A, P - A
    d00, d01, d11 = (np.einsum("ij,ij->i", x, y) for x, y in ((v0, v0), (v0, v1), (v1, v1)))
    d20, d21 = np.einsum("ij,ij->i", v2, v0), np.einsum("ij,ij->i", v2, v1)
    den = np.where(ok, d00 * d11 - d01 * d01, 1.0)
    v = (d11 * d20 - d01 * d21) / den
    w = (d00 * d21 - d01 * d20) / den
    eb = tol / np.sqrt(np.maximum(np.minimum(d00, d11), 1e-300))
    return ok & close & (v >= -eb) & (w >= -eb) & (v + w <= 1 + eb)


def run(case, *, deform: str = "pyramids_hull", deform_options: dict | None = None, hole_weight: str = "equilateral",
        refine_holes: bool = False, max_subdivision_levels: int = 3, check_intersections: bool = True,
        progress=None) -> Result:
    """Run the whole face-lift surgery on a case.

    Parameters
    ----------
    case : :class:`facelift.io.case.Case` or a path to a case file
    deform : how the mask is reshaped: ``"pyramids_hull"`` (default: the
        paper's pyramids, then no part of the face left outside the visual
        hull, :func:`facelift.surgery.deform.pyramids_hull_warp`), ``"pyramids"``
        (exactly the paper, III-B), or the alternatives ``"tps"`` and
        ``"nricp"`` of :mod:`facelift.surgery.deform`, all run through the same surgery
    deform_options : keyword arguments of the chosen deformer (e.g. ``{"offset": 0.002}``
        for :func:`~facelift.surgery.deform.pyramids_hull_warp`, ``{"smoothing": 0.1}``
        for :func:`~facelift.surgery.deform.tps_warp`); default none
    hole_weight : ``"equilateral"`` (the paper's criterion) or ``"liepa"``
    refine_holes : refine and fair hole patches (Liepa 2003)
    progress : optional callable ``(stage, "start"|"end", seconds)``
    """
    from facelift.surgery import bridge as bridge_mod
    from facelift.surgery import deform as deform_mod
    from facelift.surgery import holes
    from facelift.surgery import pyramids
    from facelift.surgery import subdivide
    from facelift.surgery import cut as surgery
    from facelift.io.case import load_case

    if not hasattr(case, "template"):
        case = load_case(case)
    T = case.template
    timer = _Timer(progress)
    t_start = time.perf_counter()
    body = case.body

    with timer.stage("triangulate"):
        tri = triangulate_case(case)
        cp = person_cps(case, tri)

    with timer.stage("place"):
        tcp = T.cp_positions()
        s, R, t = pyramids.similarity_from_points(tcp, cp)
        up = case.up if case.up is not None else R @ np.asarray(T.up, float)
        up = up / np.linalg.norm(up)
        B_src = T.barycenter()
        bases_src = tcp[T.pyramids]
        t_inside, t_keep = surgery.template_mask(T.mesh.V, T.mesh.F, B_src, bases_src)
        # the mask is the part of the template inside the cones; pockets the
        # cones miss (the throat end of the mouth cavity) are capped after the
        # transform rather than carried by extrapolated coordinates, which fold
        # when the shore is adapted next to them
        t_keep = surgery.largest_component(T.mesh.F, t_keep)
        if not t_keep.any():
            raise SurgeryError(f"template '{T.name}': no template triangle lies inside the pyramids")
        sub_F = T.mesh.F[t_keep]
        target_edge = s * mean_edge_length(T.mesh.V, sub_F)

    with timer.stage("refine"):
        lowest = cp[np.argmin(cp @ up)]
        head = surgery.guillotine(body.V, body.F, lowest, up)
        head = surgery.head_region(body.V, body.F, head, cp)
        if not head.any():
            raise SurgeryError("body: no body triangle lies above the guillotine plane near the CPs "
                               "(are the CPs and the body in the same frame and units?)")
        # the hull's slivers and zero-area faces in the head are repaired, not refined into more of them
        Vb, Fb, head, slivers = subdivide.repair_slivers(body.V, body.F, head)
        refined = subdivide.refine_region(Vb, Fb, head, target_edge, max_levels=max_subdivision_levels)
        V1, F1, head1 = refined.V, refined.F, refined.region

    with timer.stage("snap"):
        cp_final = surgery.snap_external(cp, T.cp_external, V1, F1, face_mask=head1)

    with timer.stage("transform"):
        B_dst = T.barycenter(cp_final)
        bases_dst = cp_final[T.pyramids]
        t_used = np.unique(T.mesh.F[t_keep])
        TV_new = np.array(T.mesh.V, dtype=float, copy=True)
        if deform == "pyramids":
            TV_new[t_used], inside = deform_mod.pyramid_warp(T.mesh.V[t_used], B_src, bases_src, B_dst, bases_dst,
                                                             **(deform_options or {}))
            if not inside.all():
                raise SurgeryError(f"template '{T.name}': {int((~inside).sum())} mask vertices lie behind the barycenter")
        elif deform == "pyramids_hull":
            local = np.searchsorted(t_used, T.mesh.F[t_keep])
            TV_new[t_used] = deform_mod.pyramids_hull_warp(T.mesh.V[t_used], local, B_src, bases_src, B_dst, bases_dst,
                                                           V1, F1, body_faces=head1, **(deform_options or {}))
        elif deform == "tps":
            TV_new[t_used] = deform_mod.tps_warp(T.mesh.V[t_used], np.vstack([tcp, B_src]), np.vstack([cp_final, B_dst]),
                                                 **(deform_options or {}))
        elif deform == "nricp":
            local = np.searchsorted(t_used, T.mesh.F[t_keep])
            TV_new[t_used] = deform_mod.nricp_warp(
                T.mesh.V[t_used], local, np.vstack([tcp, B_src]), np.vstack([cp_final, B_dst]),
                np.searchsorted(t_used, T.cp_vertex), V1, F1[head1], **(deform_options or {}))
        else:
            raise ValueError(f"unknown deform {deform!r} (one of {deform_mod.DEFORMERS})")

    with timer.stage("cut"):
        b_inside, b_keep = surgery.body_cut(V1, F1, head1, B_dst, bases_dst)
        # the body faces under the snapped external CPs go too: the CPs become
        # the bridges' apexes and must not sit on a surviving body face
        _, under, _ = surgery.closest_points(cp_final[T.cp_external], V1, F1, face_mask=head1)
        b_keep[under] = False
        # the cut acts on the body component the head is on; any other component
        # (a separate prop, a detached part) is carried through untouched
        on_head = _head_component(F1, len(V1), head1)
        b_keep[on_head] = surgery.regularize_region(F1[on_head], b_keep[on_head])
        b_keep[~on_head] = True
        n1 = len(V1)
        V = np.vstack([V1, TV_new])
        F_body = F1[b_keep]
        F_mask = T.mesh.F[t_keep]
        caps = _cap_inner_holes(TV_new, F_mask, T.cp_vertex[T.cp_external])
        F_mask = np.vstack([F_mask, caps]) + n1
        F = np.vstack([F_body, F_mask])
        # pocket caps belong to the mask
        face_side = np.concatenate([np.full(len(F_body), FaceKind.BODY, np.int8), np.full(len(F_mask), FaceKind.MASK, np.int8)])
        cp_vertex = T.cp_vertex + n1
        V[cp_vertex] = cp_final  # exact: pyramid corners map to the CPs themselves
        ext_loop = cp_vertex[T.external_loop()]

    with timer.stage("bridge"):
        F, face_side, _ = bridge_mod.attach_cps(V, F, face_side, ext_loop)
        F_br, cp_status = bridge_mod.bridge(V, F, face_side, ext_loop)
        cp_status = {k: (np.asarray(v).tolist()) for k, v in cp_status.items()}
        F = np.vstack([F, F_br])
        face_side = np.concatenate([face_side, np.full(len(F_br), FaceKind.BRIDGE, np.int8)])

    with timer.stage("adapt"):
        F_before = F
        V, F, vmap, _moved = holes.adapt_shores(V, F, face_side, ext_loop)
        face_side = face_side[holes.surviving_faces(F_before, vmap)]
        cp_vertex = vmap[cp_vertex]

    with timer.stage("fill"):
        V, F2, filled = holes.fill_holes(V, F, weight=hole_weight, refine=refine_holes)
        # fill_holes keeps F's faces, in order, and flags the faces it adds (or refines)
        face_kind = np.full(len(F2), FaceKind.FILL, np.int8)
        face_kind[~filled] = face_side[: int((~filled).sum())]
        F = F2

    with timer.stage("repair"):
        mask_repair = {"untangled_vertices": 0, "tangled_pairs_left": 0, "mask_faces_removed": 0}
        if check_intersections:
            # where the reshaped mask folds onto itself its vertices are relaxed; its faces are cut
            # out (and the hole filled) only where that is not enough, and the report says where
            V, n_moved, n_left = holes.untangle_mask(V, F, face_kind, cp_vertex)
            F_rep, kind_rep, left = holes.repair_intersections(V, F, face_kind, weight=hole_weight,
                                                               protect_kinds=(FaceKind.BODY, FaceKind.MASK))
            if left:  # the patches alone cannot be made clean: the mask's edge may be cut back too
                F_rep, kind_rep, left = holes.repair_intersections(V, F_rep, kind_rep, weight=hole_weight)
            mask_repair = {"untangled_vertices": n_moved, "tangled_pairs_left": n_left,
                           **_removed_mask_faces(V, F, face_kind, F_rep)}
            # a CP whose faces were all cut out goes back on the surface (hole filling adds no vertex)
            V, F_rep, kind_rep, reattached = holes.reattach_vertices(V, F_rep, kind_rep, cp_vertex)
            mask_repair["cps_reattached"] = {T.cp_names[int(np.flatnonzero(cp_vertex == v)[0])]: round(d * 1000, 3)
                                             for v, d in reattached.items()}
            F, face_kind = F_rep, kind_rep

    with timer.stage("compact"):
        used = np.zeros(len(V), bool)
        used[F.ravel()] = True
        used[cp_vertex] = True
        remap = np.cumsum(used) - 1
        V = V[used]
        F = remap[F]
        cp_vertex = remap[cp_vertex]
        mesh = Mesh(V, F)

    with timer.stage("checks"):
        checks = _verdict(body, mesh, face_kind, cp_vertex, cp_final, check_intersections=check_intersections)
        if checks.get("self_intersections_inherited"):
            warnings.warn(f"body: the input mesh has {checks['self_intersections_input']} self-intersecting triangle "
                          f"pairs; {checks['self_intersections_inherited']} of them are in the result as they were, "
                          f"all farther than {checks['near_face_m'] * 100:g} cm from the face")

    total = time.perf_counter() - t_start
    timings = dict(timer.times)
    timings["total"] = total
    landmarks = {n: int(i) for n, i in zip(T.cp_names, cp_vertex)}
    kinds, counts = np.unique(face_kind, return_counts=True)
    inv = {v: k for k, v in FACE_KIND.items()}
    report = {
        "facelift_report": 1,
        "case": str(case.path),
        "units": case.units,
        "template": T.name,
        "inputs": {
            "body": {"path": str(case.body_path), "vertices": body.n_vertices, "faces": body.n_faces},
            "cameras": sorted(case.cameras),
            "clicks": {v: len(c) for v, c in case.points_2d.items()},
            "points_3d": sorted(case.points_3d),
        },
        "triangulation": {"views": list(tri.views), "cps": tri.table(), "warnings": list(tri.warnings)},
        "deform": deform,
        "place": {"scale": float(s), "up": up.tolist(), "target_edge_m": float(target_edge),
                  "barycenter": B_dst.tolist()},
        "counts": {
            "body_head_faces": int(head.sum()),
            "refined_vertices": int(len(V1)), "refined_faces": int(len(F1)),
            "refined_head_faces": int(head1.sum()),
            "subdivision": refined.summary(),
            "mask_repair": mask_repair,
            "head_slivers_repaired": slivers,
            "template_mask_vertices": int(t_inside.sum()), "template_mask_faces": int(t_keep.sum()),
            "body_faces_cut": int((~b_keep).sum()),
            "bridges": int(len(F_br)),
            "faces_by_kind": {inv.get(int(k), str(k)): int(c) for k, c in zip(kinds, counts)},
        },
        "cp_sources": cp_sources(case, tri),
        "cp_status": cp_status,
        "timings_s": timings,
        "checks": checks,
    }
    return Result(mesh=mesh, face_kind=face_kind, landmarks=landmarks, cp_xyz=cp_final, report=report,
                  case=case, triangulation=tri)
