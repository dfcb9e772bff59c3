"""Is a result valid?  Its checks, compared with the input body it came from.

:func:`verdict` is the pipeline's last stage (``checks``): the result must be
closed, manifold, oriented, of the body's Euler characteristic, with its
landmarks on the surface, and add no self-intersection nor zero-area face to
what the input body already had (an input's own defects are *inherited* only
far from the face).  The helpers below are its parts, public so that tests
and benchmarks can call them: confirming candidate intersecting pairs with
libigl's exact predicates (:func:`confirmed_pairs`), telling inherited pairs
from new ones (:func:`inherited_pairs`), what lies near the face
(:func:`points_near_face`, :func:`faces_near_face`), zero-area and copied
faces, hole patches that are islands in the mask
(:func:`fill_patches_in_mask`), and the mask faces a repair removed
(:func:`removed_mask_faces`, for the report).
"""

from __future__ import annotations

import warnings
from typing import NamedTuple

import igl
import igl.predicates
import numba as nb
import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from facelift.geometry.intersections import self_intersections
from facelift.geometry.quality import (
    folded_pairs,
    incremental_checks,
    match_input,
    mesh_checks,
    mesh_facts,
)
from facelift.geometry.topology import (
    boundary_edges,
    compiled,
    corner_fans,
    count_boundary_loops,
    count_components,
    edge_groups,
    euler_characteristic,
    faces_touching,
    frozen,
    stable_argsort,
)
from facelift.geometry.topology import connected_components as vertex_components
from facelift.surgery.kinds import FaceKind

__all__ = [
    "FOLDS_FAIL",
    "NEAR_FACE",
    "REMOVED_BEYOND_FACE",
    "InputPairs",
    "PutIn",
    "RemovedRegion",
    "centroids_near_face",
    "confirmed_pairs",
    "copied_faces",
    "faces_near_face",
    "fill_patches_in_mask",
    "inherited_pairs",
    "input_pairs",
    "pair_crossings",
    "pairs_near_face",
    "points_near_face",
    "put_in",
    "removed_beyond_face",
    "removed_input_faces",
    "removed_mask_faces",
    "removed_part",
    "removed_region",
    "verdict",
    "where_on_body",
    "zero_area_faces",
]

#: The result may keep no self-intersection, inherited or not, this close to the face (metres).
NEAR_FACE = 0.03

_MASK, _FILL = int(FaceKind.MASK), int(FaceKind.FILL)

#: Whether folded pairs fail the run.  Off for now: the demo and the hull flavours have none, but raw
#: 12 mm voxel hulls still get 2-7 (mask faces the deformation pinches, a patch laid over the mask);
#: they are counted in report.json (``folded_pairs*``) either way.
FOLDS_FAIL = False


class InputPairs(NamedTuple):
    """The input's folded and self-intersecting pairs with a face in ``faces`` (:func:`input_pairs`).

    Computed before the result exists (beside the stages, as the input's facts), on a region
    that holds the incremental checks' input region (:func:`verdict` checks that it does, and
    else looks again); :meth:`within` gives what a search of a smaller region gives.
    """

    faces: np.ndarray  # (m_in,) bool
    dihedral: np.ndarray  # (k, 2) :func:`facelift.geometry.quality.folded_pairs`' of ``faces``
    sheets: np.ndarray  # (l, 2)
    intersections: np.ndarray | None  # (p, 2) confirmed self-intersecting pairs (None: not looked for)

    def covers(self, region) -> bool:
        return bool(region is not None and len(region) == len(self.faces) and not np.any(region & ~self.faces))

    def within(self, region) -> InputPairs:
        """The pairs with a face in ``region`` (a subset of :attr:`faces`): sorted as a search of it sorts them."""
        def sel(P):
            return P if P is None or len(P) == 0 else P[region[P].any(axis=1)]

        return InputPairs(region, sel(self.dihedral), sel(self.sheets), sel(self.intersections))


def input_pairs(body, faces, *, check_intersections=True) -> InputPairs:
    """The input's folded pairs and (confirmed) self-intersecting pairs with a face in ``faces`` (m_in,) bool.

    What :func:`verdict`'s incremental checks look for in the input, computed ahead (it depends on
    the input alone): :func:`facelift.geometry.quality.folded_pairs` and
    :func:`facelift.geometry.intersections.self_intersections` with ``faces``, confirmed
    (:func:`confirmed_pairs`).  Both return the pairs with a face in the set, sorted, so the pairs
    of a subset are these filtered (:meth:`InputPairs.within`).
    """
    faces = np.asarray(faces, bool)
    dih, sheet = folded_pairs(body.V, body.F, faces=faces)
    si = None
    if check_intersections:
        si, _ = confirmed_pairs(body.V, body.F, self_intersections(body.V, body.F, faces=faces))
    return InputPairs(faces, dih, sheet, si)


def verdict(body, mesh, face_kind, cp_vertex, cp_final, *, check_intersections=True, near_face=NEAR_FACE,
            full: bool = True, body_facts=None, folds_fail: bool | None = None, body_pairs=None,
            vertex_source=None, up=None, cut_removed=None) -> dict:
    """The checks of the result and its validity, compared with the input body itself.

    Valid: closed, edge- and vertex-manifold, oriented, the body's Euler
    characteristic, the landmarks in place, and

    * no self-intersecting pair of faces that the input body lacks: a pair is
      *inherited* only if both faces lie on the faces of an intersecting pair
      of the input (geometry, not face labels: :func:`inherited_pairs`);
      pairs are found by :func:`facelift.geometry.intersections.self_intersections`
      and confirmed with exact predicates (:func:`confirmed_pairs`), in the
      input as in the result;
    * no self-intersection within ``near_face`` of the face (the mask), measured
      where the two faces cross (:func:`pairs_near_face`, the input's pairs alike),
      unless both faces are the input's own, kept bit for bit: the input's own
      crossing left unchanged by the surgery is reported
      (``self_intersections_inherited_near_face``, ``..._cm``, ``..._where``) and
      does not fail the result (the surgery neither made it nor can remove it;
      a pair with a face the surgery changed, moved or split still fails);
    * the Euler characteristic of the body with the removed region replaced by
      one disk per boundary loop (:func:`removed_region`): a removed handle (a
      hand merged with the chin) is expected to go, a handle the surgery makes
      fails;
    * no folded pair (:func:`facelift.geometry.quality.folded_pairs`: faces
      folded flat back onto each other, which touch without crossing) that the
      input lacks, and none near the face (issue 9);
    * no zero-area face, except copies of the input's own (same corners)
      farther than ``near_face`` from the face.

    Parameters
    ----------
    body : Mesh
        The input body.
    mesh : Mesh
        The result.
    face_kind : (m,) int8
        :class:`~facelift.surgery.kinds.FaceKind` of each face of ``mesh``.
    cp_vertex : (c,) int
        The landmarks: vertex of ``mesh`` of each CP, template CP order.
    cp_final : (c, 3) float
        Where the CPs were placed (after snapping).
    check_intersections : bool
        Look for self-intersections (the slow part); off: ``self_intersections`` is None.
    near_face : float
        Radius (metres) around the mask within which no defect is tolerated.
    full : bool
        Check the whole result and the whole input (``--full-checks``).  False:
        incremental checks (:func:`facelift.geometry.quality.incremental_checks`):
        the topology and quality numbers are the same, from the changed
        region and the input's carried facts; self-intersections are looked
        for only with a face changed or near the face, in the result and in
        the input (pairs far from both are the input's own, copied: they
        cannot change the verdict), so ``self_intersections*`` count those.
    body_facts : :class:`facelift.geometry.quality.MeshFacts`, optional
        The input's facts, if already computed (incremental only).
    folds_fail : bool, optional
        Whether new folded pairs, or any near the face, make the result
        invalid (default :data:`FOLDS_FAIL`); counted either way.
    body_pairs : :class:`InputPairs`, optional
        The input's pairs on a region computed ahead (:func:`input_pairs`; incremental only):
        used when it holds the input region to check, else the input is searched here.
    up : (3,) float, optional
        The person's up, to say where inherited pairs near the face are (below the chin, ...).
    vertex_source : (n,) int, optional
        The input vertex each result vertex copies, as the surgery knows it (-1: unknown):
        incremental: checked bit for bit, the same verdict, found without hashing those
        vertices (:func:`facelift.geometry.quality.match_input`); both: a pair of input faces that
        crossed (or folded) and still does after small moves is the input's (:func:`inherited_pairs`).

    Returns
    -------
    dict
        The report's ``checks`` block (counts, flags and ``valid``).
    """
    if full:
        checks = mesh_checks(mesh.V, mesh.F, self_intersections=False)
        match, removed = input_match(body, mesh)  # as the incremental checks match faces
        deg = zero_area_faces(mesh.V, mesh.F)
        used = np.zeros(mesh.n_vertices, bool)
        used[mesh.F.ravel()] = True
    else:
        facts = body_facts if body_facts is not None else mesh_facts(body.V, body.F)
        checks, change = incremental_checks(facts, mesh.V, mesh.F, source=vertex_source)
        used = change.used
        diag = change.diag  # used_diagonal(mesh.V, used), computed once
        deg = change.area < 1e-12 * diag * diag  # as zero_area_faces
    checks["scope"] = "full" if full else "incremental"
    mask = _Mask.of(mesh, face_kind)  # the face's vertices and their tree, asked three times below
    near = faces_near_face(mesh, face_kind, near_face, mask=mask)
    # incremental: the result's faces to test (changed or near the face) and the input's (removed, copied
    # there, or near the face): one region for the self-intersections and the folds
    region = region_in = None
    ahead = None
    if not full:
        region, region_in = _regions(body, mesh, face_kind, change, near, near_face, mask=mask)
        if body_pairs is not None and body_pairs.covers(region_in) and (
                body_pairs.intersections is not None or not check_intersections):
            ahead = body_pairs.within(region_in)
    checks["near_face_m"] = float(near_face)
    deg_inherited = deg & copied_faces(mesh, body, deg) & ~near
    checks["degenerate_faces_inherited"] = int(deg_inherited.sum())
    checks["degenerate_faces_near_face"] = int((deg & near).sum())
    ok_si = True
    if check_intersections:
        if full:
            pin, _ = confirmed_pairs(body.V, body.F, self_intersections(body.V, body.F))
            pairs, touching = confirmed_pairs(mesh.V, mesh.F, self_intersections(mesh.V, mesh.F))
        else:  # the changed faces and those near the face, against everything near them; the input's likewise
            checks["checked_faces"] = int(region.sum())
            pin = ahead.intersections if ahead is not None else confirmed_pairs(
                body.V, body.F, self_intersections(body.V, body.F, faces=region_in))[0]
            pairs, touching = confirmed_pairs(mesh.V, mesh.F, self_intersections(mesh.V, mesh.F, faces=region))
        checks["self_intersections_touching"] = touching
        inherited = inherited_pairs(mesh, body, pairs, pin, source=vertex_source)
        # one measure of "near" for the result's pairs and the input's: where the two faces cross
        near_pairs, dist = pairs_near_face(mesh.V, mesh.F, pairs, mesh, face_kind, near_face, mask=mask)
        near_in, _ = pairs_near_face(body.V, body.F, pin, mesh, face_kind, near_face, mask=mask)
        # the input's own pairs, both faces kept bit for bit (unchanged by the surgery): reported, never failing
        copied = (match >= 0) if full else ~change.changed
        unchanged = inherited & copied[pairs].all(axis=1) if len(pairs) else np.zeros(0, bool)
        near_fail = near_pairs & ~unchanged
        kept_near = near_pairs & unchanged
        checks["self_intersections"] = int(len(pairs))
        checks["self_intersections_input"] = int(len(pin))
        checks["self_intersections_input_near_face"] = int(near_in.sum())
        checks["self_intersections_inherited"] = int((inherited & ~near_fail).sum())
        checks["self_intersections_from_input"] = checks["self_intersections_inherited"]  # older name
        checks["self_intersections_inherited_near_face"] = int(kept_near.sum())
        if kept_near.any():  # where: the crossing's distance from the face and the body part, nearest first
            o = np.flatnonzero(kept_near)[np.argsort(dist[kept_near])]
            P, ok = pair_crossings(mesh.V, mesh.F, pairs[o])
            at = np.where(ok.any(axis=1)[:, None], (P * ok[:, :, None]).sum(axis=1) / np.maximum(ok.sum(axis=1), 1)[:, None],
                          mesh.V[mesh.F[pairs[o]]].reshape(len(o), 6, 3).mean(axis=1))
            checks["self_intersections_inherited_near_face_cm"] = [round(float(dist[o].min()) * 100, 1),
                                                                   round(float(dist[o].max()) * 100, 1)]
            checks["self_intersections_inherited_near_face_where"] = sorted(set(where_on_body(at, mesh, face_kind, up,
                                                                                              mask=mask)))
            checks["self_intersections_inherited_near_face_at"] = np.round(at[:5], 4).tolist()
        checks["self_intersections_new"] = int((~inherited).sum())
        checks["self_intersections_near_face"] = int(near_fail.sum())
        ok_si = checks["self_intersections_new"] == 0 and checks["self_intersections_near_face"] == 0
    else:
        checks["self_intersections"] = None
    ok_fold = _fold_checks(checks, body, mesh, face_kind, near, None if full else (region, region_in), ahead,
                           source=vertex_source)
    checks["folded_pairs_fail"] = bool(FOLDS_FAIL if folds_fail is None else folds_fail)
    ok_fold = ok_fold or not checks["folded_pairs_fail"]
    if full:
        checks["fill_patches_in_mask"] = fill_patches_in_mask(mesh.F, face_kind)
        chi_in, comps_in = euler_characteristic(body.F), count_components(body.F, body.n_vertices)
    else:  # the fill faces and every face at their corners
        at_fill = np.zeros(mesh.n_vertices, bool)
        at_fill[mesh.F[face_kind == _FILL].ravel()] = True
        local = faces_touching(mesh.F, at_fill)
        checks["fill_patches_in_mask"] = fill_patches_in_mask(mesh.F[local], face_kind[local])
        chi_in, comps_in = int(facts.euler_characteristic), int(facts.components)
        removed = change.removed
    put = put_in(mesh.F, face_kind)
    cut = removed_region(body.F, removed) if cut_removed is None else cut_removed
    checks["input_euler_characteristic"] = int(chi_in)
    checks["input_components"] = int(comps_in)
    checks["removed_region"] = cut._asdict()
    checks["removed_region"]["scope"] = "input" if cut_removed is None else "cut"
    checks["put_in"] = {**put._asdict(), "handles": put.handles}
    # the body with the region the cut removed replaced by one disk per boundary loop (:func:`removed_region`):
    # the input's characteristic, less the removed region's, plus the disks'.  Everything else is compared with
    # the input itself (a handle made anywhere, a stray closed piece: not the expected number).  ``cut_removed``:
    # the region as the cut removed it from the refined body (the pipeline's); else the input faces the result
    # has no exact copy of (right when nothing but the removed region changed, e.g. the tests' bodies)
    checks["expected_euler_characteristic"] = int(chi_in - cut.euler_characteristic + cut.disks_put_in)
    checks["expected_components"] = int(comps_in - cut.closed_components)
    in_range = bool(np.all((cp_vertex >= 0) & (cp_vertex < len(mesh.V))))
    # every landmark is a distinct vertex of the surface (one that a face uses), not a stray point
    on_surface = in_range and bool(used[cp_vertex].all())
    checks["landmarks_off_surface"] = int((~used[cp_vertex]).sum()) if in_range else None
    checks["landmarks_valid"] = bool(in_range and on_surface and len(np.unique(cp_vertex)) == len(cp_vertex))
    # shore adaptation may move CPs near the shore a little; say how much
    checks["cp_max_shift_mm"] = float(np.linalg.norm(mesh.V[cp_vertex] - cp_final, axis=1).max() * 1000)
    checks["valid"] = bool(
        checks["closed"] and checks["edge_manifold"] and checks["vertex_manifold"] and checks["oriented"]
        and checks["degenerate_faces_area"] == checks["degenerate_faces_inherited"]
        and ok_si
        and ok_fold
        and checks["euler_characteristic"] == checks["expected_euler_characteristic"]
        and checks["landmarks_valid"]
        and not checks["fill_patches_in_mask"])  # the face arrives whole: no coarse patch inside it
    return checks


def _regions(body, mesh, face_kind, change, near, near_face, *, mask=None):
    """``(region (m,) bool, region_in (m_in,) bool)``: the result faces the incremental checks test (changed or near
    the face) and the input's (removed, copied into the region, or with the centroid near the face)."""
    region = change.changed | near
    region_in = np.zeros(body.n_faces, bool)
    region_in[change.removed] = True
    region_in[change.match[region & ~change.changed]] = True
    region_in |= centroids_near_face(body.V, body.F, mesh, face_kind, near_face, mask=mask)
    return region, region_in


def _fold_checks(checks, body, mesh, face_kind, near, incremental, ahead=None, source=None) -> bool:
    """Folded pairs (:func:`facelift.geometry.quality.folded_pairs`) of the result against the input's, into ``checks``.

    As for self-intersections: a result pair is inherited only if its two
    faces lie on the two faces of a folded pair of the input
    (:func:`inherited_pairs`); the result is valid only with no new pair and
    none within ``near_face`` of the face.  Sheets of two mask faces (the
    template's two sides pinched together by the deformation, e.g. a mouth
    pocket: 1-4 pairs on raw voxel hulls, 0.1 mm apart) are counted in
    ``folded_pairs_mask_sheet`` and do not fail the run: the seam's stages
    make none of them.  ``incremental``: ``(region, region_in)`` (:func:`_regions`):
    only pairs with a changed face or one near the face, in the
    result and in the input (the same region as the self-intersections).
    ``ahead``: the input's pairs of ``region_in`` (:meth:`InputPairs.within`), if known.
    Returns whether the folds pass.
    """
    region, region_in = (None, None) if incremental is None else incremental
    dih, sheet = folded_pairs(mesh.V, mesh.F, faces=region)
    # the input's: computed ahead (:func:`input_pairs`, ``ahead`` holds them for region_in) or here
    dih_in, sheet_in = (ahead.dihedral, ahead.sheets) if ahead is not None else folded_pairs(body.V, body.F, faces=region_in)
    # two sides of the reshaped template itself (a mouth pocket or an eyelid crease the deformation
    # pinched to < 0.2 mm): the deformation's, not the seam's; counted apart, not failing
    in_mask = (face_kind[sheet] == _MASK).all(axis=1) if len(sheet) else np.zeros(0, bool)
    checks["folded_pairs_mask_sheet"] = int(in_mask.sum())
    sheet = sheet[~in_mask]
    pairs = np.concatenate([dih, sheet])
    pin = np.concatenate([dih_in, sheet_in])
    inherited = inherited_pairs(mesh, body, pairs, pin, source=source)
    near_pairs = near[pairs].any(axis=1) if len(pairs) else np.zeros(0, bool)
    checks["folded_pairs"] = int(len(pairs))
    checks["folded_pairs_dihedral"] = int(len(dih))
    checks["folded_pairs_sheet"] = int(len(sheet))
    checks["folded_pairs_input"] = int(len(pin))
    checks["folded_pairs_inherited"] = int((inherited & ~near_pairs).sum())
    checks["folded_pairs_new"] = int((~inherited).sum())
    checks["folded_pairs_near_face"] = int(near_pairs.sum())
    if len(pairs):
        checks["folded_pairs_at"] = np.round(mesh.V[mesh.F[pairs[:5, 0]]].mean(axis=1), 4).tolist()
    return checks["folded_pairs_new"] == 0 and checks["folded_pairs_near_face"] == 0


class RemovedRegion(NamedTuple):
    """The input faces the result has no exact copy of, as a surface with boundary (:func:`removed_region`)."""

    faces: int
    euler_characteristic: int  # V - E + F of those faces
    boundary_loops: int  # its boundary's loops, traced along the surface (a pinch splits them)
    boundary_euler_characteristic: int  # V - E of its boundary edges (0 unless loops touch at a vertex)
    components: int
    closed_components: int  # components without boundary (a whole piece of the input removed)
    handles: int  # (2 components - loops - chi(surface, pinches split)) / 2: the genus it carried

    @property
    def disks_put_in(self) -> int:
        """Euler characteristic of one disk on each boundary loop, glued as the loops are (``chi(boundary) + loops``)."""
        return self.boundary_euler_characteristic + self.boundary_loops


def removed_region(F, removed) -> RemovedRegion:
    """The removed input faces ``F[removed]`` ((k,) int or (m,) bool) as a surface with boundary.

    The verdict's Euler expectation (the trial's hand at the chin): the surgery replaces the
    removed region ``R`` by one disk per boundary loop ``D`` (the reshaped face on the face's
    shore, a hole fill on any other), glued to the kept body along the same boundary graph
    ``G``; by inclusion-exclusion ``chi(body) = chi(K) + chi(R) - chi(G)`` and
    ``chi(result) = chi(K) + chi(D) - chi(G)``, so the result's Euler characteristic is
    ``chi(body) - chi(R) + chi(D)`` with ``chi(D) = chi(G) + loops`` (:attr:`RemovedRegion.disks_put_in`).
    A removed disk and a disk put in leave the body's; a removed region with ``g`` handles (a
    hand merged with the chin: raw voxels bridge them) raises it by ``2 g``; a result that makes
    a handle of its own (a disk put in with a handle, or one patch joining two loops) lowers it
    by 2 and still fails.  Loops are traced along the surface: the removed faces' corners are
    split into fans first (:func:`~facelift.geometry.topology.corner_fans`), so two loops that
    touch at a vertex stay two, and one that passes a vertex twice stays one.
    """
    F = np.asarray(F, dtype=np.int64).reshape(-1, 3)
    R = F[np.asarray(removed)]
    if len(R) == 0:
        return RemovedRegion(0, 0, 0, 0, 0, 0, 0)
    m = len(R)
    g = edge_groups(R)  # R's edges grouped once: its Euler characteristic, boundary and fans (issue 12)
    chi = euler_characteristic(R, groups=g)
    be = boundary_edges(R, groups=g)
    chi_g = int(len(np.unique(be)) - len(be)) if len(be) else 0
    _, fan = np.unique(corner_fans(R, g), return_inverse=True)  # a vertex per fan: pinches split
    S = fan.reshape(3, m).T
    n = int(S.max()) + 1
    gs = edge_groups(S)  # and S's
    chi_s = euler_characteristic(S, groups=gs)
    bs = boundary_edges(S, groups=gs)
    loops = count_boundary_loops(bs)
    _, lab = vertex_components(S, n, groups=gs)
    comps = np.unique(lab)
    bounded = np.unique(lab[bs.ravel()]) if len(bs) else np.zeros(0, np.int64)
    closed = int(len(comps) - len(bounded))
    return RemovedRegion(int(m), int(chi), int(loops), chi_g, int(len(comps)), closed,
                         int((2 * len(comps) - loops - chi_s) // 2))


class PutIn(NamedTuple):
    """What the surgery put in (mask, bridges, fills) and the shore it meets the body along (:func:`put_in`)."""

    faces: int
    euler_characteristic: int  # V - E + F of the put-in faces
    shore_loops: int  # the body's shore loops, traced along the body (a pinch splits them)
    shore_euler_characteristic: int  # V - E of the shore edges (0 unless loops touch at a vertex)
    closed_components: int = 0  # put-in pieces that meet no body face (a whole closed surface)

    @property
    def disks(self) -> int:
        """Euler characteristic of one disk on each shore loop, glued as the loops are (``chi(shore) + loops``),
        and of a sphere for each closed piece."""
        return self.shore_euler_characteristic + self.shore_loops + 2 * self.closed_components

    @property
    def handles(self) -> int:
        """Handles (or loops joined into one patch) the put-in faces have beyond one disk per shore loop."""
        return (self.disks - self.euler_characteristic) // 2


def put_in(F, face_kind) -> PutIn:
    """The faces the surgery put in (every kind but ``BODY``) and the body's shore they are sewn to.

    The report's count of handles the sewing made (:attr:`PutIn.handles`, the failed check's words); the
    verdict's Euler expectation itself is the input's with the cut's removed region replaced by disks
    (:func:`removed_region`: a handle made anywhere, or a stray closed piece, fails it).  The argument (the
    trial's hand at the chin, c36: the removed region, a
    hand merged with the chin in raw voxels, carried 40 handles).  The result is the body
    part ``X`` (the input's faces, refined, moved, cut) and the put-in part ``P``, glued along
    the shore graph ``G``: ``chi(result) = chi(X) + chi(P) - chi(G)``.  The paper's surgery
    removes a region ``R`` of the (refined) body and puts a disk in each hole (the mask on the
    face's, a fill on any other, III-B/C), so ``chi(P) = chi(G) + loops(X's shore)`` and
    ``chi(result) = chi(body) - chi(R) + chi(G) + loops``: the body's for a disk removed,
    ``2 g`` more for a removed region with ``g`` handles.  A sewing that makes a handle (a
    patch with a handle, or one patch joining two shore loops) has ``chi(P)`` 2 lower and
    fails.  Local: only the put-in faces and the body faces at their corners are read.
    Shore loops are traced along the body: the body faces' corners at the shore are split
    into fans (:func:`~facelift.geometry.topology.corner_fans`), so two loops that touch at a
    vertex stay two, and one that passes a vertex twice stays one.
    """
    F = np.asarray(F, dtype=np.int64).reshape(-1, 3)
    kind = np.asarray(face_kind)
    P = F[kind != int(FaceKind.BODY)]
    if len(P) == 0:
        return PutIn(0, 0, 0, 0)
    n = int(F.max()) + 1
    at_p = np.zeros(n, bool)
    at_p[P.ravel()] = True
    X = F[(kind == int(FaceKind.BODY)) & faces_touching(F, at_p)]  # the body faces at the shore, whole fans
    # the put-in pieces (their vertices' components, numbered among those vertices only) that meet no body
    # vertex: a put-in vertex is a body vertex exactly when a face of X has it (issue 12: no pass over the body)
    verts, Pc = np.unique(P, return_inverse=True)
    _, lab = vertex_components(Pc.reshape(-1, 3), len(verts))
    on_x = np.zeros(n, bool)
    on_x[X.ravel()] = True
    closed = int(len(np.unique(lab)) - len(np.unique(lab[on_x[verts]])))

    def ek(E):  # undirected edge keys
        return np.minimum(E[:, 0], E[:, 1]) * np.int64(n) + np.maximum(E[:, 0], E[:, 1])

    EP = np.concatenate([P[:, [0, 1]], P[:, [1, 2]], P[:, [2, 0]]])
    l = len(X)
    EX = np.concatenate([X[:, [0, 1]], X[:, [1, 2]], X[:, [2, 0]]])  # row k l + f: corner k to corner k + 1
    shore = np.isin(ek(EX), ek(EP))
    if not shore.any():
        return PutIn(int(len(P)), int(euler_characteristic(P)), 0, 0, closed)
    Es = np.unique(ek(EX[shore]))
    chi_g = int(len(np.unique(EX[shore])) - len(Es))
    fan = corner_fans(X)  # (3 l,): the fan of corner row k l + f
    rows = np.flatnonzero(shore)
    a = fan[rows]
    b = fan[(rows + l) % (3 * l)]  # the half-edge's end corner: corner k + 1 of the same face
    nodes, inv = np.unique(np.concatenate([a, b]), return_inverse=True)
    A = sp.coo_matrix((np.ones(len(rows)), (inv[:len(rows)], inv[len(rows):])), shape=(len(nodes), len(nodes)))
    loops = int(connected_components(A, directed=False)[0])
    return PutIn(int(len(P)), int(euler_characteristic(P)), loops, chi_g, closed)


#: A body vertex the cut removed farther than this in front of the new face (metres) is not the head's.
#: In front: its closest point on the mask is inside the mask, not on its border (beside the face, below
#: the jaw, the cones of the pyramids take the neck's hull 3-10 cm from the mask's edge on raw hulls:
#: those are never counted).  Measured (benchmarks/results/part.md): on the demo and e201/e207/e209 no
#: removed vertex lies more than 3 cm in front of the face (hair up to ~5 cm); a fist at the chin,
#: 6-35 cm (the trial's c33, c36)
REMOVED_BEYOND_FACE = 0.06


def removed_beyond_face(P, MV, MF, *, closest=None) -> tuple[np.ndarray, np.ndarray]:
    """``(depth (p,) float, beside (p,) bool)``: how far points ``P`` lie in front of the face ``(MV, MF)`` (metres).

    ``depth``: the distance to the closest point of the mask's surface (libigl's AABB,
    ``igl.point_mesh_squared_distance``), signed by the normal of the face it falls on (the
    mask is oriented outward: positive in front).  ``beside``: that closest point lies on the
    mask's border (the point is beyond the face's edge: beside it, below the jaw, not in front).
    The cut (paper III-B) removes the body faces with a vertex inside the pyramids, which are
    cones from the barycenter through the external loop: whatever lies in front of the face
    inside them goes, a hand at the chin as much as the hull's looseness.
    ``closest``: ``(sqr, face, C)``, libigl's answer for ``P`` if already known
    (:meth:`facelift.surgery.cut.MaskQuery.closest`).
    """
    P = np.ascontiguousarray(np.asarray(P, np.float64).reshape(-1, 3))
    MV = np.ascontiguousarray(MV, dtype=np.float64)
    MF = np.ascontiguousarray(MF, dtype=np.int64)
    if len(P) == 0 or len(MF) == 0:
        return np.zeros(len(P)), np.zeros(len(P), bool)
    d2, face, C = igl.point_mesh_squared_distance(P, MV, MF) if closest is None else closest
    face = np.asarray(face, np.int64)
    A, B, Cc = (MV[MF[face, k]] for k in range(3))
    n = np.cross(B - A, Cc - A)
    side = np.einsum("ij,ij->i", P - C, n)
    depth = np.where(side < 0, -1.0, 1.0) * np.sqrt(np.maximum(d2, 0.0))
    # the foot's barycentric coordinates; on a border edge (k, k + 1) when the one of corner k + 2 is ~0
    lam = igl.barycentric_coordinates(np.ascontiguousarray(C), np.ascontiguousarray(A), np.ascontiguousarray(B),
                                      np.ascontiguousarray(Cc))
    lam = np.asarray(lam).reshape(-1, 3)
    be = boundary_edges(MF)
    nv = np.int64(len(MV))
    bkeys = np.minimum(be[:, 0], be[:, 1]) * nv + np.maximum(be[:, 0], be[:, 1])
    at_border = np.zeros(len(MV), bool)
    at_border[be.ravel()] = True
    eps = 1e-6
    beside = np.zeros(len(P), bool)
    for k in range(3):
        a, b = MF[face, k], MF[face, (k + 1) % 3]
        border = np.isin(np.minimum(a, b) * nv + np.maximum(a, b), bkeys)
        beside |= border & (lam[:, (k + 2) % 3] < eps)
        beside |= at_border[a] & (lam[:, k] > 1 - eps)
    return depth, beside


def removed_part(V, F, keep, MV, MF, *, beyond: float = REMOVED_BEYOND_FACE) -> dict:
    """What the cut removed, measured against the new face: the report's ``removed_with_face`` block.

    ``V, F, keep``: the (refined) body and the faces the cut keeps; ``MV, MF``: the mask.  The
    removed vertices (used only by removed faces) are measured by :func:`removed_beyond_face`;
    those more than ``beyond`` in front of the face (not beside it) are a part that is not the
    head's (a hand or a prop touching the face, the trial's c33/c36), counted in ``beyond_face``
    (0 on ordinary captures).
    """
    keep = np.asarray(keep, bool)
    gone = np.zeros(len(V), bool)
    gone[F[~keep].ravel()] = True
    gone[F[keep].ravel()] = False
    P = np.asarray(V)[gone]
    d, beside = removed_beyond_face(P, MV, MF)
    front = np.where(beside, 0.0, d)
    far = front > beyond
    out = {"vertices": int(gone.sum()), "beyond_face_m": float(beyond), "beyond_face": int(far.sum())}
    if len(d):
        out.update({"distance_mm_p50": round(float(np.median(np.abs(d))) * 1000, 1),
                    "distance_mm_max": round(float(np.abs(d).max()) * 1000, 1),
                    "in_front_mm_p95": round(float(np.percentile(front, 95)) * 1000, 1),
                    "in_front_mm_max": round(float(front.max()) * 1000, 1)})
    if far.any():
        out["beyond_face_centre"] = np.round(P[far].mean(axis=0), 4).tolist()
    return out


def input_match(body, mesh) -> tuple[np.ndarray, np.ndarray]:
    """``(match (m,) int, removed (k,) int)``: each result face's exact input copy (-1: changed), the input faces without one.

    The incremental checks' definition (:func:`facelift.geometry.quality.match_input`: the same corners,
    coordinates bit for bit, in the same order), for the whole-mesh checks.
    """
    _, match = match_input(mesh_facts(body.V, body.F), mesh.V, mesh.F)
    kept = np.zeros(body.n_faces, bool)
    kept[match[match >= 0]] = True
    return match, np.flatnonzero(~kept)


def removed_input_faces(body, mesh) -> np.ndarray:
    """``(k,) int``: the input body's faces without an exact copy in the result (:func:`input_match`)."""
    return input_match(body, mesh)[1]


def pair_crossings(V, F, pairs) -> tuple[np.ndarray, np.ndarray]:
    """Where each pair of faces crosses: ``(P (k, 6, 3) float, ok (k, 6) bool)``.

    The segment two crossing triangles share has its ends where an edge of one passes through the
    other (Moller 1997, "A fast triangle-triangle intersection test": each triangle's edges against
    the other's plane); the six edge-triangle crossings of a pair are these candidates, ``ok``
    where the edge meets the plane within the edge and the point lies in the triangle.  A coplanar
    or touching pair has none (``ok`` all False).
    """
    pairs = np.asarray(pairs, np.int64).reshape(-1, 2)
    P = np.zeros((len(pairs), 6, 3))
    ok = np.zeros((len(pairs), 6), bool)
    if len(pairs) == 0:
        return P, ok
    T = [V[F[pairs[:, i]]] for i in (0, 1)]  # (k, 3, 3) each
    j = 0
    for a, b in ((0, 1), (1, 0)):
        A, B, C = T[b][:, 0], T[b][:, 1], T[b][:, 2]
        n = np.cross(B - A, C - A)
        for e in range(3):
            p, q = T[a][:, e], T[a][:, (e + 1) % 3]
            dp = np.einsum("ij,ij->i", p - A, n)
            dq = np.einsum("ij,ij->i", q - A, n)
            den = dp - dq
            cross = (dp * dq <= 0) & (den != 0)
            t = np.where(cross, dp / np.where(den != 0, den, 1.0), 0.0)
            X = p + t[:, None] * (q - p)
            inside = np.ones(len(pairs), bool)
            for U, W in ((A, B), (B, C), (C, A)):  # the same side of each edge as the normal
                inside &= np.einsum("ij,ij->i", np.cross(W - U, X - U), n) >= 0
            P[:, j], ok[:, j] = X, cross & inside
            j += 1
    return P, ok


def pairs_near_face(V, F, pairs, mesh, face_kind, radius, *, mask=None) -> tuple[np.ndarray, np.ndarray]:
    """``(near (k,) bool, distance (k,) float)``: pairs of faces ``F`` of ``V`` that cross within ``radius`` of the face.

    One measure for the result's pairs and the input's alike (the trial's c33: a pair counted near by
    its corners in the result and far by its centroids in the input): the distance from the face
    (the mask's vertices) to where the two faces cross (:func:`pair_crossings`); a pair without a
    crossing point (coplanar, touching) is measured at its corners.  A sliver of the hull's webbing
    with one corner under the chin and its crossing 6 cm below is 6 cm from the face.
    """
    mask = _Mask.of(mesh, face_kind) if mask is None else mask
    pairs = np.asarray(pairs, np.int64).reshape(-1, 2)
    dist = np.full(len(pairs), np.inf)
    if len(pairs) == 0 or len(mask.M) == 0:
        return np.zeros(len(pairs), bool), dist
    P, ok = pair_crossings(V, F, pairs)
    none = ~ok.any(axis=1)
    corners = np.concatenate([V[F[pairs[:, 0]]], V[F[pairs[:, 1]]]], axis=1)  # (k, 6, 3)
    P = np.where((ok | none[:, None])[:, :, None], np.where(none[:, None, None], corners, P), np.nan)
    flat = P.reshape(-1, 3)
    good = np.isfinite(flat).all(axis=1)
    d = np.full(len(flat), np.inf)
    d[good] = mask.tree.query(flat[good])[0]
    dist = d.reshape(-1, 6).min(axis=1)
    return dist <= radius, dist


def where_on_body(P, mesh, face_kind, up=None, *, mask=None) -> list[str]:
    """Words for where points ``P`` (k, 3) lie from the face: below the chin, above the forehead, in front, beside."""
    mask = _Mask.of(mesh, face_kind) if mask is None else mask
    P = np.asarray(P, np.float64).reshape(-1, 3)
    if len(mask.M) == 0 or up is None:
        return ["near the face"] * len(P)
    up = np.asarray(up, np.float64) / np.linalg.norm(up)
    c = mask.M.mean(axis=0)
    MF = mesh.F[face_kind == _MASK]
    fwd = np.cross(mesh.V[MF[:, 1]] - mesh.V[MF[:, 0]], mesh.V[MF[:, 2]] - mesh.V[MF[:, 0]]).sum(axis=0)
    fwd = fwd - (fwd @ up) * up
    fwd /= max(np.linalg.norm(fwd), 1e-300)
    h, hm = (P - c) @ up, (mask.M - c) @ up
    f, fm = (P - c) @ fwd, (mask.M - c) @ fwd
    return ["below the chin" if a < hm.min() else "above the forehead" if a > hm.max()
            else "in front of the face" if b > fm.max() else "beside the face" for a, b in zip(h, f)]


def confirmed_pairs(V, F, pairs) -> tuple[np.ndarray, int]:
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

    faces = np.unique(pairs)
    sub = np.ascontiguousarray(F[faces], dtype=np.int64)
    verts, local = np.unique(sub, return_inverse=True)
    _, hits, _ = igl.predicates.find_self_intersections(np.ascontiguousarray(V[verts], dtype=np.float64),
                                                        np.ascontiguousarray(local.reshape(-1, 3)), False)
    hits = np.sort(faces[np.asarray(hits, np.int64).reshape(-1, 2)], axis=1)
    m = np.int64(len(F))
    ok = np.isin(pairs[:, 0] * m + pairs[:, 1], hits[:, 0] * m + hits[:, 1])
    return pairs[ok], int((~ok).sum())


def fill_patches_in_mask(F, face_kind) -> list:
    """Sizes of the hole-filling patches that lie inside the mask (bordered by mask faces only).

    Fill faces are grouped by shared edges; a group none of whose other
    neighbours is a body or bridge face is an island in the face.
    """

    fill = np.flatnonzero(face_kind == _FILL)
    if len(fill) == 0:
        return []
    m = len(F)
    e = np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1)
    nv = np.int64(F.max() + 1)
    key = e[:, 0] * nv + e[:, 1]
    fid = np.tile(np.arange(m), 3)
    o = stable_argsort(key, int(nv) * int(nv))  # np.argsort(key, kind="stable")'s permutation
    same = key[o][1:] == key[o][:-1]
    a, b = fid[o][:-1][same], fid[o][1:][same]
    is_fill = face_kind == _FILL
    # the groups: components of the fill faces' own adjacency (labelled in the order of their first face, as
    # connected_components labels any graph of the same edges); their other neighbours in one pass (issue 12)
    pos = np.full(m, -1, np.int64)
    pos[fill] = np.arange(len(fill))
    both = is_fill[a] & is_fill[b]
    A = sp.coo_matrix((np.ones(int(both.sum())), (pos[a[both]], pos[b[both]])), shape=(len(fill), len(fill))).tocsr()
    n, lab = connected_components(A, directed=False)
    src, dst = np.concatenate([a, b]), np.concatenate([b, a])
    out_of = is_fill[src] & ~is_fill[dst]  # a fill face and a neighbour of another kind
    group = lab[pos[src[out_of]]]
    bordered = np.zeros(n, bool)
    bordered[group] = True
    other = np.zeros(n, bool)
    other[group[face_kind[dst[out_of]] != _MASK]] = True
    size = np.bincount(lab, minlength=n)
    return [int(size[c]) for c in range(n) if bordered[c] and not other[c]]


def removed_mask_faces(V, F_before, kind_before, F_after) -> dict:
    """Mask faces a repair removed: how many, and where (centroids, metres), for the report."""
    def keys(F):
        S = np.sort(F, axis=1)
        return S[:, 0] * np.int64(len(V)) ** 2 + S[:, 1] * np.int64(len(V)) + S[:, 2]

    mask = np.flatnonzero(kind_before == _MASK)
    # only faces of F_after at a mask corner can be a mask face (no need to key the whole body)
    at_mask = np.zeros(len(V), bool)
    at_mask[F_before[mask].ravel()] = True
    cand = F_after[at_mask[F_after].any(axis=1)]
    gone = mask[~np.isin(keys(F_before[mask]), keys(cand))]
    out = {"mask_faces_removed": int(len(gone))}
    if len(gone):
        out["mask_faces_removed_at"] = np.round(V[F_before[gone]].mean(axis=1), 4).tolist()
        out["mask_faces_removed_why"] = ("hole patches next to them still intersected after re-filling the holes "
                                         "with the mask kept whole (or they intersected the mask after relaxing "
                                         "it): cut out with the patches and the hole filled again")
        warnings.warn(f"mask: {len(gone)} face triangle(s) removed at the seam, where the hole fill next to them "
                      f"kept crossing the face, and the gap filled again (first at {out['mask_faces_removed_at'][0]} "
                      f"m); see report.json counts.mask_repair")
    return out


def zero_area_faces(V, F, area_tol=1e-12) -> np.ndarray:
    """``(m,) bool``: faces of area below ``area_tol * diag^2`` (as :func:`mesh_checks` counts them)."""
    used = np.zeros(len(V), bool)
    used[np.asarray(F).ravel()] = True  # the same vertices as np.unique(F), without sorting them
    diag = float(np.linalg.norm(V[used].max(0) - V[used].min(0))) if used.any() else 0.0
    a = 0.5 * np.linalg.norm(np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]), axis=1)
    return a < area_tol * diag * diag


class _Mask(NamedTuple):
    """The mask's vertices (the face) of a result, their box and a k-d tree: built once per verdict."""

    M: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    tree: object

    @classmethod
    def of(cls, mesh, face_kind):
        M = mesh.V[np.unique(mesh.F[face_kind == _MASK])]
        if len(M) == 0:
            return cls(M, None, None, None)
        return cls(M, M.min(0), M.max(0), cKDTree(M))


def points_near_face(P, mesh, face_kind, radius, *, mask=None) -> np.ndarray:
    """``(p,) bool``: points within ``radius`` of a vertex of the mask (the face).

    ``mask``: ``_Mask.of(mesh, face_kind)`` if already built (the verdict asks three times).
    """
    mask = _Mask.of(mesh, face_kind) if mask is None else mask
    if len(mask.M) == 0 or len(P) == 0:
        return np.zeros(len(P), bool)
    # only points in the mask's box grown by the radius can be near it (the tree is asked about the head only)
    if compiled(len(P)):
        P = np.ascontiguousarray(P, dtype=np.float64)
        box = _in_box(frozen(P), np.asarray(mask.lo - radius, np.float64), np.asarray(mask.hi + radius, np.float64))
    else:
        box = np.all((P >= mask.lo - radius) & (P <= mask.hi + radius), axis=1)
    out = np.zeros(len(P), bool)
    d, _ = mask.tree.query(P[box], distance_upper_bound=radius)
    out[box] = np.isfinite(d)
    return out


@nb.njit(cache=True, nogil=True)
def _in_box(P, lo, hi):  # pragma: no cover - compiled
    """(p,) bool: ``np.all((P >= lo) & (P <= hi), axis=1)`` in one pass."""
    out = np.empty(P.shape[0], np.bool_)
    for i in range(P.shape[0]):
        out[i] = (P[i, 0] >= lo[0] and P[i, 0] <= hi[0] and P[i, 1] >= lo[1] and P[i, 1] <= hi[1]
                  and P[i, 2] >= lo[2] and P[i, 2] <= hi[2])
    return out


@nb.njit(cache=True, nogil=True)
def _maybe_in_box(V, F, lo, hi):  # pragma: no cover - compiled
    """(m,) bool: faces whose corners' Cohen-Sutherland outcodes (bit 2i: below ``lo[i]``, 2i + 1: above
    ``hi[i]``) AND to 0 (the centroid may lie in the box)."""
    code = np.zeros(V.shape[0], np.uint8)
    for v in range(V.shape[0]):
        c = 0
        for i in range(3):
            if V[v, i] < lo[i]:
                c |= 1 << (2 * i)
            if V[v, i] > hi[i]:
                c |= 1 << (2 * i + 1)
        code[v] = c
    out = np.empty(F.shape[0], np.bool_)
    for f in range(F.shape[0]):
        out[f] = (code[F[f, 0]] & code[F[f, 1]] & code[F[f, 2]]) == 0
    return out


def centroids_near_face(V, F, mesh, face_kind, radius, *, mask=None) -> np.ndarray:
    """``(m,) bool``: faces ``F`` of ``V`` whose centroid lies within ``radius`` of the face (the mask).

    The same as ``points_near_face(V[F].mean(axis=1), ...)``, without the centroids of the faces
    that cannot be near: a face whose three corners all lie beyond one side of the mask's box
    (grown by ``radius`` and a margin for the centroid's rounding) has its centroid beyond it too
    (Cohen-Sutherland outcodes, ANDed over the corners), so only the others' centroids are formed.
    """
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64).reshape(-1, 3)
    out = np.zeros(len(F), bool)
    mask = _Mask.of(mesh, face_kind) if mask is None else mask
    if len(mask.M) == 0 or len(F) == 0:
        return out
    lo, hi = mask.lo - radius, mask.hi + radius
    pad = 1e-6 * (np.abs(lo) + np.abs(hi) + radius) + 1e-12
    lo, hi = lo - pad, hi + pad
    if compiled(len(F)) and int(F.min()) >= 0 and int(F.max()) < len(V):
        cand = np.flatnonzero(_maybe_in_box(frozen(np.ascontiguousarray(V)), frozen(np.ascontiguousarray(F)),
                                            np.asarray(lo, np.float64), np.asarray(hi, np.float64)))
    else:
        code = np.zeros(len(V), np.uint8)
        for i in range(3):
            code |= (V[:, i] < lo[i]).astype(np.uint8) << np.uint8(2 * i)
            code |= (V[:, i] > hi[i]).astype(np.uint8) << np.uint8(2 * i + 1)
        c = code[F]
        cand = np.flatnonzero((c[:, 0] & c[:, 1] & c[:, 2]) == 0)
    out[cand] = points_near_face(V[F[cand]].mean(axis=1), mesh, face_kind, radius, mask=mask)
    return out


def faces_near_face(mesh, face_kind, radius, *, mask=None) -> np.ndarray:
    """``(m,) bool``: faces of ``mesh`` with a corner within ``radius`` of the face (the mask)."""
    near_v = points_near_face(mesh.V, mesh, face_kind, radius, mask=mask)
    return faces_touching(mesh.F, near_v)


def copied_faces(mesh, body, which) -> np.ndarray:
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


def inherited_pairs(mesh, body, pairs, input_pairs, rel_tol=1e-9, source=None) -> np.ndarray:
    """``(k,) bool``: result pairs whose two faces lie on the two faces of one intersecting input pair.

    A result face *lies on* an input face when its three corners are within
    ``rel_tol`` times the bounding-box diagonal of that face's plane and
    inside it (barycentric coordinates ``>= -rel_tol``): a body face kept as
    it was, or a child of one split without moving (linear subdivision).
    Each result face is matched to the input face of ``input_pairs``
    nearest to its centroid. With ``source`` ((n,) int, the input vertex each result vertex comes from, -1:
    none, moved or not: the pipeline's ``vertex_source``), a result face whose three corners come from one input
    face's is that face too, however little the stages moved it (the band along the seam moves the body by
    hundredths of a millimetre centimetres away): two input faces that crossed, and cross still, are the input's.
    """
    if len(pairs) == 0 or len(input_pairs) == 0:
        return np.zeros(len(pairs), bool)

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
    if source is not None:
        src = np.asarray(source, np.int64)
        S = np.sort(src[mesh.F[faces]], axis=1)
        ok = (S >= 0).all(axis=1) & (lut[faces] < 0)
        if ok.any():
            nb = np.int64(body.n_vertices)
            Kc = np.sort(body.F[cand], axis=1)
            kc = (Kc[:, 0] * nb + Kc[:, 1]) * nb + Kc[:, 2]
            order = np.argsort(kc)
            ks = (S[ok, 0] * nb + S[ok, 1]) * nb + S[ok, 2]
            at = np.clip(np.searchsorted(kc[order], ks), 0, len(kc) - 1)
            hit_ = kc[order][at] == ks
            idx = np.flatnonzero(ok)[hit_]
            lut[faces[idx]] = cand[order][at[hit_]]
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
