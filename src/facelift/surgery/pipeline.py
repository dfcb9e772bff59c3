"""The face-lift surgery, stage by stage.  The only module that knows the stage order.

Paper: Pages, Arnaldo, Moran, *Face Lift Surgery for Reconstructed Virtual
Humans*.  :func:`run`'s stages, in order (paper section; the last three are
the pipeline's own), each timed under its name in the report's ``timings_s``:

   close         (a body with holes only) the input body's holes closed
                 (:func:`close_body`: the paper's hole filling, III-C, with
                 Liepa's refinement and fairing); the stages below see a
                 closed body (not in the paper: its visual hulls are closed)
1. triangulate   CPs from >= 2 calibrated views (III-A); a CP seen in one
                 photograph on its ray, at the template's predicted depth
                 behind the visual hull; a CP seen in none predicted
2. place         template CPs, pyramids and barycenter; the rigid part of the
                 CP correspondence carries the template's ``up``; the template
                 mask: its triangles inside the pyramids' cones (III-A)
3. refine        guillotine plane through the lowest CP; the head's slivers
                 repaired, then subdivision of the head triangles only (III-B:
                 the paper's butterfly with ``deform="pyramids"``; midpoints,
                 which keep the body's surface, with the others: REFINE_SCHEME)
   looseness     (default deformer, with the photo stages) the visual hull's
                 looseness read on its own outline in the photographs, for
                 the band along the seam below the face (:func:`_with_looseness`;
                 not in the paper)
   reread        (``cp_reread``, with the photo stages) the CPs clicked in one
                 photograph moved along their ray to where a first pass of
                 the silhouette fit and stereo, with them free, puts them
                 (:func:`_reread_depths`; not in the paper)
4. snap          external CPs to the closest point of the refined body (III-B);
                 or (``seam="pull"``, the default but for ``deform="pyramids"``)
                 the body's band along the seam moved onto the measured
                 external CPs instead
5. transform     template vertices inside the mask volume through their
                 pyramid coordinates (u, v, delta) (III-B, Fig. 3), or one of
                 the alternative deformers of :mod:`facelift.surgery.deform`
   silhouette    (``silhouette=True``) the mask's occluding contours moved onto
                 the photographs' silhouettes, the CPs held
                 (:mod:`facelift.surgery.silhouette`; not in the paper)
6. cut           template triangles with a vertex outside the mask; body
                 triangles with a vertex inside the person's pyramids or under
                 an external CP (III-B); the mask's inner pockets capped (III-C)
7. bridge        CPs to the shore they are not connected to (III-C, Fig. 4)
8. adapt         mask-shore vertices onto the body shore (III-C)
9. fill          each hole triangulated without new vertices (III-C, Liepa)
10. repair       mask folds relaxed; faces still intersecting cut out and
                 the holes filled again; CPs left off the surface put back
                 ("we take great care in avoiding triangle intersections", III-C)
11. compact      vertices no face uses dropped (CPs kept), indices renumbered
12. checks       the result's validity against the input body
                 (:func:`facelift.surgery.verdict.verdict`): incremental unless
                 ``full_checks``, with the input's facts computed alongside the
                 stages in a thread (timed as ``input_facts_background``), and the
                 input's folded and intersecting pairs near the head after them in
                 the same thread (``input_pairs_background``)

and then the report (inputs, placement, counts, CP sources, timings, checks).
"""

from __future__ import annotations

import dataclasses
import hashlib
import inspect
import time
import warnings
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from facelift.errors import MeshError, SurgeryError, TriangulationError
from facelift.geometry.mesh import Mesh, contact_pairs, mean_edge_length
from facelift.geometry import submesh
from facelift.geometry.quality import mesh_facts
from facelift.geometry.intersections import self_intersections, touching_eps
from facelift.geometry.topology import boundary_loops, count_components, union_labels
from facelift.io.case import load_case, mask_paths
from facelift.surgery import bridge as bridge_mod
from facelift.surgery import cut as cut_mod
from facelift.surgery import deform as deform_mod
from facelift.surgery import holes, pyramids, subdivide
from facelift.surgery import silhouette as silhouette_mod
from facelift.surgery import stereo as stereo_mod
from facelift.surgery.holes import triangulate_hole
from facelift.surgery.kinds import FaceKind
from facelift.surgery.triangulate import (Triangulation, click_rays, depth_from_surface, hull_intervals, place_cps,
                                          ray_mesh_hits, swapped_pairs)
from facelift.surgery import verdict as verdict_mod
from facelift.surgery.verdict import NEAR_FACE, removed_mask_faces, verdict

__all__ = ["FACE_KIND", "NEAR_FACE", "STAGES", "Deformation", "Result", "body_holes", "cameras_up", "close_body", "consistent_cameras", "cp_sources", "person_cps", "reread_cps", "run",
           "triangulate_case"]

#: an external CP the seam left snapped onto the body (``report.json`` ``seam_snapped_mm``) is warned of past this move (mm)
SEAM_SNAP_WARN_MM = 5.0

#: :func:`run`'s stages, in order (each timed under its name, and told to ``progress``)
STAGES = ("close", "triangulate", "place", "refine", "looseness", "reread", "snap", "transform", "silhouette", "stereo", "cut", "bridge", "adapt", "fill", "repair",
          "compact", "checks")

#: face kind names and values in :attr:`Result.face_kind` (:class:`~facelift.surgery.kinds.FaceKind`)
FACE_KIND = {k.name.lower(): int(k) for k in FaceKind}


@dataclass(frozen=True, eq=False)
class Deformation:
    """The map that reshaped the template, kept so that anything on the template can follow it.

    Carries blendshapes, eyes, teeth and tongue onto the result
    (:mod:`facelift.animation`).  Template frame (metres) in, the case's world frame (metres) out.

    Attributes
    ----------
    method : the deformer run (``"pyramids_hull"``, ``"pyramids"``, ``"tps"``, ``"nricp"``)
    B_src, B_dst : (3,) the template's and the person's barycenter (the pyramids' apex, paper III-A)
    bases_src, bases_dst : (p, 3, 3) the template's and the person's pyramid bases
    similarity : ``(s, R, t)``, the least-squares similarity template CPs -> person CPs (Umeyama)
    options : the deformer's keyword options as run
    hull : ``(V, F, head)`` the refined body and its head faces (``pyramids_hull``), else None
    tps_points : ``(src, dst)`` the TPS control points (``tps``), else None
    residual : ``(src, D)`` template mask points and what the mask-wide part of the deformer
        (``pyramids_hull``'s ``outward`` pull, a solve over the mask's faces) added there, else None;
        :meth:`warp` interpolates it (exact at ``src``)
    """

    method: str
    B_src: np.ndarray
    bases_src: np.ndarray
    B_dst: np.ndarray
    bases_dst: np.ndarray
    similarity: tuple
    options: dict = field(default_factory=dict)
    hull: tuple | None = field(repr=False, default=None)
    tps_points: tuple | None = field(repr=False, default=None)
    residual: tuple | None = field(repr=False, default=None)

    @property
    def pointwise(self) -> bool:
        """Whether :meth:`warp` re-evaluates the deformer as run (``nricp`` registers the whole mask at once)."""
        return self.method in ("pyramids", "pyramids_hull", "tps")

    def pyramid_map(self, P) -> np.ndarray:
        """``(n, 3)``: the paper's pyramid transform (III-B, Fig. 3) of template points ``P``."""
        return deform_mod.pyramid_warp(np.asarray(P, float), self.B_src, self.bases_src, self.B_dst, self.bases_dst)[0]

    def warp(self, P) -> np.ndarray:
        """``(n, 3)``: the deformer as run, point by point (the pyramid map when it is not :attr:`pointwise`).

        ``pyramids_hull``'s ``band`` option (off by default) needs the mask's faces: point by point it is off.
        """
        P = np.asarray(P, float)
        if self.method == "pyramids_hull":
            V, F, head = self.hull
            opts = {k: v for k, v in self.options.items()
                    if k not in ("outward", "tightness", "section_radius", "outward_ties", "looseness_body",
                                 "hull_smooth", "hull_smooth_edges", "outward_release_band", "looseness_concave")}
            out = deform_mod.pyramids_hull_warp(P, np.zeros((0, 3), np.int64), self.B_src, self.bases_src,
                                                self.B_dst, self.bases_dst, V, F, body_faces=head, **opts)
            if self.residual is not None and len(P):
                src, D = self.residual  # inverse-distance weights of the 4 nearest mask points (exact on them)
                dist, idx = cKDTree(src).query(P, k=4)
                w = 1.0 / np.maximum(dist, 1e-12) ** 2
                out = out + np.einsum("nk,nkj->nj", w / w.sum(1, keepdims=True), D[idx])
            return out
        if self.method == "tps":
            return deform_mod.tps_warp(P, *self.tps_points, **self.options)
        return self.pyramid_map(P)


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
    template_vertex : (n,) int64, the template vertex each result vertex comes from, -1 for the
        vertices not from the template (body, hole-filling refinement)
    deformation : :class:`Deformation`, the map that reshaped the template (None if not known)
    """

    mesh: Mesh
    face_kind: np.ndarray
    landmarks: dict
    cp_xyz: np.ndarray
    report: dict
    case: object = field(repr=False, default=None)
    triangulation: object = field(repr=False, default=None)
    template_vertex: np.ndarray | None = field(repr=False, default=None)
    deformation: Deformation | None = field(repr=False, default=None)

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


def body_holes(body, *, loops=None, up=None) -> list[dict]:
    """The input body's holes: one dict per boundary loop (``boundary_edges``, ``centre`` (3,) m, ``height``: the
    centre's height as a share of the body's extent along ``up``), largest first; ``[]`` if it is closed.

    ``up``: the world's up (the case's ``up``, or :func:`cameras_up`); ``None``: the body's longest axis (a
    standing body's height, but an arm span as long as the height can win).
    A visual hull is closed by construction (paper III); a studio's export is not always: a volume cropped at the
    floor leaves the soles open, a cleaning pass leaves a hole at the top of the head.
    """
    if loops is None:
        loops = holes.hole_loops(body.F, V=body.V) if body.n_faces else []
    if not loops:
        return []
    if up is None:
        lo, hi = body.V.min(0), body.V.max(0)
        up = np.eye(3)[int(np.argmax(hi - lo))]
    up = np.asarray(up, float) / np.linalg.norm(up)
    h = body.V @ up
    lo, span = float(h.min()), max(float(h.max() - h.min()), 1e-12)
    out = []
    for loop in sorted(loops, key=len, reverse=True):
        c = body.V[loop].mean(0)
        out.append({"boundary_edges": int(len(loop)), "centre": c, "height": float((c @ up - lo) / span)})
    return out


def cameras_up(cameras) -> np.ndarray | None:
    """(3,) the world's up as the cameras see it: the mean of their images' up (-y in OpenCV's convention) in the
    world, normalised; ``None`` without cameras, or when they disagree (their mean shorter than 0.5: cameras rolled
    every way, no up to read).

    Studio cameras stand upright around the person; the CP fit gives the head's up later (:func:`_place`).
    """
    ups = np.array([-np.asarray(c.R, float)[1] for c in (cameras.values() if hasattr(cameras, "values") else cameras)])
    if not len(ups):
        return None
    m = ups.mean(0)
    n = float(np.linalg.norm(m))
    return m / n if n >= 0.5 else None


#: the longest hole :func:`close_body` closes: its rim's length as a share of the body's extent (its longest side);
#: the soles of a volume cropped at the floor are 0.2-0.4, a scalp 0.1-0.2; half a body missing is 1.5 and more
MAX_HOLE_PERIMETER = 1.0
#: :func:`close_body`: rounds in which a patch that crosses body faces which already cross the body (a decimation's
#: folds beside the hole) widens its hole over them and is filled again (trial 15's decimated binary-voxel hulls)
CLOSE_WIDEN_ROUNDS = 4
#: :func:`close_body` widens its holes over at most this share of the body's faces (the 12 mm decimated fixture of
#: tests/test_decimated_hull.py: 2.8 %)
CLOSE_WIDEN_MAX = 0.05


def close_body(body, *, check_intersections: bool = True, up=None):
    """``(closed body, holes)``: ``body`` with every hole closed, and :func:`body_holes` of it (``[]``: unchanged).

    The paper's hole filling (III-C: minimum-weight triangulation, Liepa 2003) with Liepa's refinement to the rim's
    edge density and umbrella fairing, so that a patch continues the surface around it instead of spanning it
    flat (:func:`facelift.surgery.holes.fill_holes`). The body's vertices and faces keep their indices; the patches'
    come after them, unless a hole is widened: where a patch crosses body faces that already cross the body (a
    decimation's folds beside the hole) or faces on the hole's own rim (a rim twisted through its patch; two patches
    through each other: the faces round both rims), those faces are removed and the hole filled again, up to
    :data:`CLOSE_WIDEN_ROUNDS` times and :data:`CLOSE_WIDEN_MAX` of the body (not in the paper; told in one
    warning, both kinds counted). A patch through sound skin away from its rim is refused, as before. The work is on the body's faces near the holes (within a quarter of the holes' box around it):
    the patches are tested against them after the fairing, and a patch that crosses the body is filled again
    unfaired; one that still does is refused. The surgery then runs on a closed surface, checked as such.

    Raises
    ------
    SurgeryError
        A hole longer than :data:`MAX_HOLE_PERIMETER` times the body's extent (not a hole to fill: a part missing),
        or one that cannot be closed (its patch crosses the body, or its boundary cannot be triangulated).
    """
    loops = holes.hole_loops(body.F, V=body.V) if body.n_faces else []
    if not loops:
        return body, []
    found = body_holes(body, loops=loops, up=up)
    many = "s" if len(found) > 1 else ""
    extent = float((body.V.max(0) - body.V.min(0)).max())
    for loop in loops:
        P = body.V[loop]
        length = float(np.linalg.norm(P - np.roll(P, -1, axis=0), axis=1).sum())
        if length > MAX_HOLE_PERIMETER * extent:
            raise SurgeryError(f"body: a hole whose rim is {length:.2f} m long ({len(loop)} edges), "
                               f"{length / extent:.1f} times the body's extent: a part of the body is missing, "
                               "not a hole to fill; close or re-mesh it in the capture software")
    eps = touching_eps(body.V, body.F)
    damaged = None  # the body's faces near the holes that already cross the body (a decimation's folds)
    widened, n_folded, n_input = 0, 0, body.n_faces
    for rnd in range(CLOSE_WIDEN_ROUNDS + 1):
        rim = np.concatenate(loops)
        lo, hi = body.V[rim].min(0), body.V[rim].max(0)
        pad = 0.25 * float(np.linalg.norm(hi - lo)) + 1e-9
        inside = np.all((body.V >= lo - pad) & (body.V <= hi + pad), axis=1)
        near = inside[body.F].any(axis=1) | _used_by_any(body.F, rim, body.n_vertices)
        F_near = body.F[near]

        def fill(refine):
            V, F2, filled = holes.fill_holes(body.V, F_near, refine=refine, check_intersections=check_intersections,
                                             boundary_verts=rim, eps=eps)
            if not np.array_equal(F2[~filled], F_near):  # the faces around the holes must stay as they were
                raise SurgeryError("the faces around them changed")
            pairs = (verdict_mod.confirmed_pairs(V, F2, self_intersections(V, F2, faces=np.flatnonzero(filled),
                                                                           eps=eps))[0]
                     if check_intersections else np.zeros((0, 2), np.int64))  # exact predicates, touching aside
            crossed = np.flatnonzero(near)[np.unique(pairs[~filled[pairs]])] if len(pairs) else np.zeros(0, np.int64)
            # two patches through each other (holes side by side in a fold): the body faces round their rims
            both = filled[pairs].all(axis=1) if len(pairs) else np.zeros(0, bool)
            if both.any():
                corners = F2[pairs[both].ravel()].ravel()
                ring = np.flatnonzero(_used_by_any(body.F, corners[corners < body.n_vertices], body.n_vertices))
                crossed = np.union1d(crossed, ring)
            return V, F2[filled], len(pairs), crossed

        try:
            V, patches, crossing, crossed = fill(True)
            if crossing:  # the fairing bent a patch through the body: the unfaired patch, tested by fill_holes itself
                V, patches, crossing, crossed = fill(False)
        except (SurgeryError, MeshError) as e:
            raise SurgeryError(f"body: {len(found)} hole{many} ({_holes_text(found)}) could not be closed: {e}") from None
        if not crossing or rnd == CLOSE_WIDEN_ROUNDS:
            break
        if damaged is None:
            pairs = verdict_mod.confirmed_pairs(body.V, body.F, self_intersections(body.V, body.F, faces=near, eps=eps))[0]
            damaged = np.zeros(body.n_faces, bool)
            damaged[pairs.ravel()] = True
        # faces that already cross the body (folded over by a decimation), or that touch the hole's rim (a rim
        # twisted through its own patch): the hole widened over them; a patch through sound skin away from its rim: refused
        folded = damaged[crossed]
        drop = crossed[folded | _used_by_any(body.F[crossed], rim, body.n_vertices)]
        if not len(drop) or widened + len(drop) > CLOSE_WIDEN_MAX * n_input:
            break
        n_folded += int(folded.sum())
        keep = np.ones(body.n_faces, bool)
        keep[drop] = False
        body, damaged = body.with_(F=body.F[keep]), damaged[keep]
        widened += len(drop)
        try:
            loops = holes.hole_loops(body.F, V=body.V)
        except MeshError as e:
            raise SurgeryError(f"body: {len(found)} hole{many} ({_holes_text(found)}) could not be closed: {e}") from None
    if crossing:
        raise SurgeryError(f"body: {len(found)} hole{many} ({_holes_text(found)}) could not be closed without "
                           f"crossing the body's surface ({crossing} crossing face pairs); close "
                           f"{'them' if many else 'it'} in the capture software")
    if widened:
        found = body_holes(body, loops=loops, up=up)  # the holes as closed: widened
        warnings.warn(f"body: {widened} faces beside its holes removed so that the holes close without crossing it: "
                      f"{n_folded} that already crossed the body (folded over, as a decimation leaves them), "
                      f"{widened - n_folded} on a hole's rim that its own patch crossed")
    return body.with_(V=V, F=np.concatenate([body.F, patches])), found


def _known_closed(case) -> bool:
    """The case's body counted closed at load and not replaced since (a case made otherwise: not known)."""
    known = getattr(case, "body_known_closed", None)
    return bool(known()) if callable(known) else False


def _used_by_any(F, vertices, n) -> np.ndarray:
    """(m,) bool: the faces of ``F`` with a corner among ``vertices``."""
    mark = np.zeros(n, bool)
    mark[vertices] = True
    return mark[F].any(axis=1)


def _holes_text(found) -> str:
    parts = [f"{h['boundary_edges']} edges at {100 * h['height']:.0f} % of its height" for h in found[:4]]
    return "; ".join(parts) + ("; ..." if len(found) > 4 else "")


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
    # with the mask around each pocket, so that no cap triangle folds back onto the pocket wall (issue 9)
    caps = [triangulate_hole(V, l, F=F) for i, l in enumerate(loops) if i != outer]
    return np.vstack(caps).astype(np.int64)


def _head_component(F, n_vertices, head_faces):
    """(m,) bool: the faces of the connected component holding most head faces (ties: the lowest vertex's)."""
    lab = union_labels(n_vertices, np.concatenate([F[:, 0], F[:, 1]]), np.concatenate([F[:, 1], F[:, 2]]))
    face_lab = lab[F[:, 0]]  # a component's label is its smallest vertex: the order csgraph numbers them in
    return face_lab == np.bincount(face_lab[head_faces]).argmax()


#: :func:`coarse_body_hint`: a body whose edges round the face are longer than this (metres, median) is named as too
#: coarse when the surgery fails on it: synth raw 8 mm hulls decimated by 50-92 % (median 10-24 mm) gave valid
#: results, by 95 % (29 mm: a face of a few dozen triangles) the cut and the bridges failed (review of session 12)
COARSE_EDGE_M = 0.020


def coarse_body_hint(V, F, cp, *, limit: float = COARSE_EDGE_M, margin: float = 0.02) -> str | None:
    """Why the surgery may have failed, when the body is too coarse round the face: one clause naming the median
    length of its edges within ``margin`` of the CPs' box (``cp``: (c, 3) the placed CPs), or None below ``limit``.

    A visual hull decimated too far leaves the face a few dozen triangles; the cut round the mask (paper III-B)
    and the bridges (III-C) then have no body edge near the CPs to work with, and the surgery's own messages
    (the shores overlap, a CP on a surviving face) say nothing a user can act on.
    """
    V, F, cp = np.asarray(V, float), np.asarray(F, np.int64), np.asarray(cp, float)
    lo, hi = cp.min(axis=0) - margin, cp.max(axis=0) + margin
    C = V[F].mean(axis=1)
    near = np.all((C >= lo) & (C <= hi), axis=1)
    if not near.any():
        return None
    E = F[near][:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
    edge = float(np.median(np.linalg.norm(V[E[:, 0]] - V[E[:, 1]], axis=1)))
    if edge <= limit:
        return None
    return (f"body: too coarse round the face for the surgery (its edges there are a median {1e3 * edge:.0f} mm long, "
            f"{int(near.sum())} triangles round the face): decimate it less (edges under {1e3 * limit:.0f} mm) or "
            f"subdivide it first")


def triangulate_case(case, *, predictor: str = "rbf"):
    """3D positions of the CPs of ``case`` that have no ``points_3d`` (paper III-A).

    CPs clicked in two photographs or more are triangulated; the others are
    placed through the template fitted to those (and to ``points_3d``): on
    their ray and behind the visual hull (``case.body``) when clicked once,
    predicted when never clicked (:func:`facelift.surgery.triangulate.place_cps`).
    Rows in template CP order; ``source`` and ``sigma_mm`` say how each came.
    """
    T = case.template
    names = [n for n in T.cp_names if n not in case.points_3d]
    if not names:  # every CP is in points_3d: nothing to place, possibly no clicks at all
        views = tuple(sorted(case.points_2d))
        return Triangulation((), views, np.zeros((0, 3)), np.zeros((0, len(views))), np.zeros(0), [])
    level = _level_cps(case)
    return place_cps(case.cameras, case.points_2d, names, T.cp_positions(), case.body,
                     given=case.points_3d, template_names=T.cp_names, predictor=predictor,
                     depth_rule=CP_DEPTH_RULE, ray_fit=CP_RAY_FIT,
                     template_tightness=_tightness(T)[0][T.cp_vertex] if level is not None else None,
                     level_cps=level, convex_stat=CP_CONVEX_STAT, chin_profile=CP_CHIN_PROFILE,
                     level_ceiling=not CP_CONVEX_LEVEL and level is not None,
                     points_2d_sd_px=case.raw.get("points_2d_sd_px") if isinstance(case.raw, dict) else None)


#: ``case.raw`` key: CP names whose one-view depth the convex level bounds from behind (``place_cps(level_ceiling=True)``:
#: no deeper than the level, unless the template puts it beyond the ray's first passage through the hull) while
#: :data:`CP_CONVEX_LEVEL` is False (else they join its CPs); set in memory by ``run --auto``
#: (:data:`facelift.detection.detect.AUTO_CONVEX_LEVEL_CPS`), not a case-file field
ONE_VIEW_LEVEL_KEY = "one_view_convex_level"


#: ``case.raw`` key: CP names whose vertices the stereo refinement does not hold (:func:`_stereo`'s ``release``): their
#: depth there is the photographs' (the patches matched round them), not the CP's; set in memory by ``run --auto``
#: for the CPs it detected (:data:`facelift.detection.detect.AUTO_STEREO_FREE`), not a case-file field
STEREO_FREE_KEY = "stereo_free_cps"


#: ``case.raw`` key: how far (metres) the stereo refinement searches and moves the mask at most where the photographs
#: match sharply (:func:`facelift.surgery.stereo.refine_mask`'s ``reach``; otherwise its 4 mm, chosen for clicks);
#: set in memory by ``run --auto``, whose detected CPs lie several millimetres off
#: (:data:`facelift.detection.detect.AUTO_STEREO_REACH`), not a case-file field; explicit ``stereo_options`` win
STEREO_REACH_KEY = "stereo_reach_m"


def _reach_options(case, stereo_options):
    """``stereo_options`` with ``case.raw[STEREO_REACH_KEY]`` as the stereo's ``reach`` under them (unchanged when the
    key is absent: clicked runs)."""
    reach = case.raw.get(STEREO_REACH_KEY) if isinstance(case.raw, dict) else None
    if not reach:
        return stereo_options
    return {"reach": float(reach), **(stereo_options or {})}


def _stereo_free(case, T) -> np.ndarray:
    """Template CP indices named by ``case.raw[STEREO_FREE_KEY]`` (none when the key is absent: clicked runs)."""
    names = case.raw.get(STEREO_FREE_KEY) if isinstance(case.raw, dict) else None
    if not names:
        return np.zeros(0, np.int64)
    return np.flatnonzero(np.isin(np.asarray(T.cp_names, dtype=object), list(names))).astype(np.int64)


def _level_cps(case) -> np.ndarray | None:
    """(c,) bool or None: the template CPs :func:`triangulate_case` lets the convex level place
    (:func:`facelift.surgery.triangulate.place_cps`' ``level_cps``): :data:`CP_CONVEX_LEVEL`'s, and those
    ``case.raw[ONE_VIEW_LEVEL_KEY]`` names; None: none (the template's prediction bounded by the hull for all)."""
    T = case.template
    mask = None
    if CP_CONVEX_LEVEL:
        mask = _below_barycenter(T) if CP_CONVEX_LEVEL == "below" else np.ones(len(T.cp_names), bool)
    extra = case.raw.get(ONE_VIEW_LEVEL_KEY) if isinstance(case.raw, dict) else None
    if extra:
        named = np.isin(np.asarray(T.cp_names, dtype=object), list(extra))
        mask = named if mask is None else mask | named
    return mask


def _below_barycenter(T) -> np.ndarray:
    """(c,) bool: the template CPs below its barycenter along its ``up`` (the lower face: cheekbones, jaw, jaw angles)."""
    up = np.asarray(T.up, float) / np.linalg.norm(T.up)
    return T.cp_positions() @ up < T.barycenter() @ up


#: :func:`triangulate_case`: the one-view CPs' depth on their ray, the bounded posterior's ``"mode"`` (the default)
#: or ``"mean"`` (:func:`facelift.surgery.triangulate.depth_on_ray`; measured worse: tuning t102 1.12 -> 1.36 mm,
#: benchmarks/results/one_view3.md)
CP_DEPTH_RULE = "mode"
#: :func:`triangulate_case`: the template -> person similarity that predicts the CPs not triangulated fitted to
#: the anchors and to the rays of the CPs clicked in one photograph (:func:`facelift.surgery.triangulate.similarity_with_rays`);
#: False (the default): to the anchors alone.  Measured: the one-view CPs nearer the truth on the tuning captures
#: (1.67 -> 1.48 mm median) but not on the evaluation ones, and the face worse there (benchmarks/results/one_view3.md)
CP_RAY_FIT = False
#: :func:`triangulate_case`: a one-view CP the template puts on its section's convex hull placed on its ray as deep
#: inside the visual hull as the anchors say the hull stands off such skin
#: (:func:`facelift.surgery.triangulate.convex_level`): ``"below"``, the CPs below the template's barycenter (jaw
#: line, jaw angles, cheekbones); True, every such CP (brows, temples, forehead too); False (the default), none.
#: Measured (benchmarks/results/tail.md): ``"below"`` tuning 0.66 / 2.33 -> 0.61 / 2.09 mm (median mean / p95),
#: evaluation 0.762 / 3.05 -> 0.753 / 2.91 but the mean over captures 0.809 / 2.90 -> 0.819 / 2.94, 8 of 12 p95s
#: worse and the throat 2.05 -> 2.20 mm: off until it carries over
CP_CONVEX_LEVEL = False
#: :func:`facelift.surgery.triangulate.convex_level`'s statistic of the anchors: ``"q3"``, the third quartile of the
#: convex anchors' depths (chosen on tuning t101-t104 and s401-s404: 0.61 / 2.10 mm against ``"median"``'s 0.63 / 2.22)
CP_CONVEX_STAT = "q3"
#: :func:`triangulate_case`: a ``chin_under`` clicked in no photograph read from the visual hull's profile under the
#: chin (:func:`facelift.surgery.triangulate.chin_under_from_profile`), not predicted by the template: measured
#: 7-21 -> 2-8 mm from the truth (benchmarks/results/pitch.md)
CP_CHIN_PROFILE = True


def cp_sources(case, tri) -> dict:
    """Report block: CP name -> ``{"source", "sigma_mm", "n_views"}`` (``given`` for ``points_3d``; a source the case
    names in ``raw["points_3d_sources"]``, e.g. ``run --auto``'s ``profile``, with an unknown sigma: None)."""
    named = case.raw.get("points_3d_sources", {}) if isinstance(case.raw, dict) else {}
    out = {n: {"source": named.get(n, "given"), "sigma_mm": None if n in named else 0.0,
               "n_views": sum(n in c for c in case.points_2d.values())} for n in case.points_3d}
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



# --------------------------------------------------------------------------
# the stages of :func:`run`, in order; each takes and returns plain values


@dataclass(frozen=True, eq=False)
class _Placed:
    """What ``place`` hands on: the template's similarity to the person's CPs and the template mask."""

    tcp: np.ndarray  # (c, 3) the template's CPs
    scale: float  # of the similarity template -> person
    up: np.ndarray  # (3,) unit world up
    B_src: np.ndarray  # (3,) the template's barycenter (the pyramids' apex)
    bases_src: np.ndarray  # (p, 3, 3) the template's pyramid bases
    t_inside: np.ndarray  # (n_t,) bool: template vertices inside the pyramids
    t_keep: np.ndarray  # (m_t,) bool: the mask's template faces
    target_edge: float  # mean mask edge at the person's scale (metres)


@dataclass(frozen=True, eq=False)
class _Refined:
    """What ``refine`` hands on: the body with its head subdivided."""

    head: np.ndarray  # (m_b,) bool: head faces of the input body
    slivers: object  # what :func:`facelift.surgery.subdivide.repair_slivers` repaired
    refined: object  # :func:`facelift.surgery.subdivide.refine_region`'s result (for its summary)
    V: np.ndarray  # (n1, 3) the refined body
    F: np.ndarray  # (m1, 3)
    head1: np.ndarray  # (m1,) bool: its head faces
    V_hull: np.ndarray | None = None  # (n1, 3) the refined body before the seam pull (None: ``V``)
    on_part: bool = False  # refined on the head's part of the body (:func:`_refine_part`)
    heights: np.ndarray | None = None  # (n1,) ``V @ up`` where known (``V`` is the body's own array), else None
    hull_edge: float = 0.0  # median edge of the input body's head faces (the hull's own facet size, metres)

    @property
    def hull_V(self) -> np.ndarray:
        """(n1, 3) the refined visual hull itself (before any seam pull): what the hull constraint holds for."""
        return self.V if self.V_hull is None else self.V_hull


@dataclass(frozen=True, eq=False)
class _Cut:
    """What ``cut`` hands on: the kept body and the mask in one vertex array, not yet joined."""

    V: np.ndarray  # (n1 + n_t, 3) refined body vertices, then the transformed template's
    F: np.ndarray  # (m, 3) the kept body faces, then the mask's (with its pocket caps)
    face_side: np.ndarray  # (m,) int8 FaceKind.BODY or FaceKind.MASK
    cp_vertex: np.ndarray  # (c,) the CPs' vertices in ``V``
    ext_loop: np.ndarray  # the external CPs' vertices, in loop order
    b_keep: np.ndarray  # (m1,) bool: refined body faces kept
    kept_in_front: int = 0  # refined body faces kept as a part in front of the face (KEEP_IN_FRONT), caps not counted
    kept_in_front_caps: int = 0  # the faces closing that part's cut
    kept_in_front_parts: int = 0  # how many pieces that part is (each a component of the result the input did not have)
    removed: object = None  # verdict.removed_region of the refined body faces the cut removed (the Euler expectation)


def consistent_cameras(case):
    """The case without a camera whose clicks as a whole disagree with the other cameras', and the report block.

    :func:`facelift.surgery.triangulate.inconsistent_cameras`: a camera with a wrong calibration (or whose
    photograph was clicked as another's) puts every click tens of pixels off; kept, it outvotes a right camera
    click by click and its CPs triangulate centimetres off (a camera moved 2 cm: spikes on the face, the result
    invalid).  A single such camera (with three cameras: the one whose absence puts the CPs on the visual hull)
    is left out of every stage with one warning naming it; two or more are named in a warning and kept (which
    one is wrong cannot be told).
    """
    from facelift.surgery.triangulate import inconsistent_cameras

    bad = inconsistent_cameras(case.cameras, case.points_2d, hull=case.body)
    if not bad:
        return case, {}
    if len(bad) > 1:
        warnings.warn("cameras " + ", ".join(f"'{n}'" for n in sorted(bad)) + ": each one's clicks disagree with "
                      "the other cameras' as a whole: one of them has a wrong calibration or photograph (which "
                      "cannot be told from the clicks); all are used")
        return case, {}
    (name, (px, n)), = bad.items()
    left = {v: p for v, p in case.points_2d.items() if v != name}
    if sum(1 for p in left.values() if p) < 2:
        return case, {}
    warnings.warn(f"camera '{name}': its {n} clicks lie a median {px:.0f} px from where the other cameras put "
                  f"the CPs, which agree among themselves: its calibration (or the photograph clicked for it) is "
                  f"wrong; left out of every stage")
    case = dataclasses.replace(case, cameras={k: c for k, c in case.cameras.items() if k != name}, points_2d=left)
    return case, {name: f"its {n} clicks lie a median {px:.0f} px off the other cameras' CPs"}


def unswap_pairs(case, label: str = "case"):
    """``case`` with the left and right CPs of a pair clicked the wrong way round in one photograph swapped back
    (:func:`facelift.surgery.triangulate.swapped_pairs`: three photographs or more), told in one warning per
    photograph; ``case`` itself when none is."""
    bad = swapped_pairs(case.cameras, case.points_2d, case.template.cp_names, case.template.cp_positions())
    if not bad:
        return case
    p2 = {v: dict(p) for v, p in case.points_2d.items()}
    for v, rows in sorted(bad.items()):
        for a, b, _, _ in rows:
            p2[v][a], p2[v][b] = case.points_2d[v][b], case.points_2d[v][a]
        what = ", ".join(f"{a} / {b} ({e0:.0f} px off as clicked, {e1:.1f} px swapped)" for a, b, e0, e1 in rows)
        warnings.warn(f"{label}: points_2d.{v}: left and right clicked the wrong way round, swapped back: {what}; "
                      f"check that photograph's clicks")
    return dataclasses.replace(case, points_2d=p2)


#: :func:`facelift.api.check_case` and :func:`run` refuse a case whose triangulated CPs' rays meet at a median angle
#: below this (degrees): nearly parallel photographs triangulate no depth (trial 15: two photographs 4 degrees apart,
#: CPs up to 35 mm off, an invalid result)
MIN_MEDIAN_RAY_ANGLE_DEG = 5.0


def check_baseline(tri) -> None:
    """One line when the photographs are too nearly parallel for any depth (the median ray angle of the CPs
    triangulated, :data:`MIN_MEDIAN_RAY_ANGLE_DEG`)."""
    ang = np.asarray(tri.angle_deg, float)
    ang = ang[np.isfinite(ang)]
    if len(ang) >= 4 and float(np.median(ang)) < MIN_MEDIAN_RAY_ANGLE_DEG:
        raise TriangulationError(f"cameras: the photographs are nearly parallel: the CPs' rays meet at a median "
                                 f"{np.median(ang):.1f} degrees (less than {MIN_MEDIAN_RAY_ANGLE_DEG:g}), so their depth "
                                 "cannot be triangulated; use photographs taken at least 15 degrees apart round the face")


def _triangulate(case, given=None):
    """``triangulate``: the triangulation and ``(c, 3)`` CP positions in template CP order.

    ``given``: :func:`triangulate_case`'s answer for this very ``case``, already computed (by
    :func:`facelift.api.check_case`: the same function of the same case, so the same triangulation; issue 12);
    checked against the CPs the case leaves to place.
    """
    if given is None:
        return (tri := triangulate_case(case)), person_cps(case, tri)
    names = tuple(n for n in case.template.cp_names if n not in case.points_3d)
    if tuple(given.names) != names or tuple(given.views) != tuple(sorted(case.points_2d)):
        raise ValueError("run: the triangulation given is not this case's (other CPs or cameras)")
    return given, person_cps(case, given)


#: the case's ``up`` is refused this far (degrees) from the up the CPs give the head (a head bows or tilts 20-40
#: degrees from the body's up; trial 16's wrong axis was 90 and ended in a hole-boundary error)
MAX_UP_ANGLE_DEG = 60.0


def check_case_up(up, head_up, *, max_deg: float = MAX_UP_ANGLE_DEG) -> None:
    """Refuse (CaseError naming ``up``) a case ``up`` more than ``max_deg`` degrees from ``head_up``, the up of
    the template fitted to the CPs: the guillotine and the seam would cut the head sideways."""
    from facelift.errors import CaseError

    ang = float(np.degrees(np.arccos(np.clip(float(np.dot(up, head_up)), -1.0, 1.0))))
    if ang > max_deg:
        u = ", ".join(f"{v:.2f}" for v in up)
        h = ", ".join(f"{v:.2f}" for v in head_up)
        raise CaseError(f"up [{u}] is {ang:.0f} degrees from the up the CPs give the head ([{h}]): fix 'up', "
                        "or leave it out (facelift then reads it from the CPs)")


def head_up(T, cp) -> np.ndarray:
    """(3,) unit: the template ``T``'s up carried by its similarity to the CPs ``cp`` (paper III-A's fit)."""
    _s, R, _t = pyramids.similarity_from_points(T.cp_positions(), cp)
    u = R @ np.asarray(T.up, float)
    return u / np.linalg.norm(u)


def _place(T, cp, case_up) -> _Placed:
    """``place``: the template's similarity to the CPs, world up, and the template mask (paper III-A)."""
    tcp = T.cp_positions()
    s, R, _t = pyramids.similarity_from_points(tcp, cp)
    head = R @ np.asarray(T.up, float)
    up = case_up if case_up is not None else head
    up = up / np.linalg.norm(up)
    if case_up is not None:
        check_case_up(up, head / np.linalg.norm(head))
    B_src = T.barycenter()
    bases_src = tcp[T.pyramids]
    t_inside, t_keep = cut_mod.template_mask(T.mesh.V, T.mesh.F, B_src, bases_src)
    # the mask is the part of the template inside the cones; pockets the
    # cones miss (the throat end of the mouth cavity) are capped after the
    # transform rather than carried by extrapolated coordinates, which fold
    # when the shore is adapted next to them
    t_keep = cut_mod.largest_component(T.mesh.F, t_keep)
    if not t_keep.any():
        raise SurgeryError(f"template '{T.name}': no template triangle lies inside the pyramids")
    target_edge = s * mean_edge_length(T.mesh.V, T.mesh.F[t_keep])
    return _Placed(tcp, s, up, B_src, bases_src, t_inside, t_keep, target_edge)


def _refine(body, cp, placed: _Placed, *, max_levels, on_part: bool = True, scheme: str = "butterfly") -> _Refined:
    """``refine``: the head above the guillotine plane, its slivers repaired, subdivided (paper III-B).

    ``scheme``: the subdivision's new points, :func:`facelift.surgery.subdivide.refine_region`'s: ``"butterfly"``
    (the paper's Dyn scheme, with the safe rule) or ``"midpoint"`` (:data:`REFINE_SCHEME`, the default deformer's).

    ``on_part``: the repair and the subdivision run on the head's part of the body (:func:`_refine_part`,
    the same arrays), the whole body if that part cannot be used.
    """
    lowest = cp[np.argmin(cp @ placed.up)]
    head = cut_mod.guillotine(body.V, body.F, lowest, placed.up)
    head = cut_mod.head_region(body.V, body.F, head, cp)
    if not head.any():
        raise SurgeryError("body: no body triangle lies above the guillotine plane near the CPs "
                           "(are the CPs and the body in the same frame and units?)")
    E = body.V[body.F[head]]
    hull_edge = float(np.median(np.linalg.norm(E - E[:, [1, 2, 0]], axis=2)))
    if on_part:
        out = _refine_part(body, head, placed, max_levels=max_levels, scheme=scheme)
        if out is not None:
            return dataclasses.replace(out, hull_edge=hull_edge)
    # the hull's slivers and zero-area faces in the head are repaired, not refined into more of them
    Vb, Fb, head, slivers = subdivide.repair_slivers(body.V, body.F, head)
    refined = subdivide.refine_region(Vb, Fb, head, placed.target_edge, max_levels=max_levels,
                                      scheme=scheme)
    return _Refined(head, slivers, refined, refined.V, refined.F, refined.region, hull_edge=hull_edge)


#: the ``refine`` stage's subdivision with every deformer but ``"pyramids"`` (which stays the paper's butterfly):
#: midpoints keep the body's surface, which an interpolating scheme reshapes between coarse samples (a heavily
#: decimated hull's back of the head wrinkled, 3 new folded pairs; with the halfway shore the evaluation is a tie,
#: 0.76 / 3.05 against 0.76 / 3.03 mm, benchmarks/results/refine.md)
REFINE_SCHEME = "midpoint"
#: :func:`_refine_part` takes the faces reaching this many head heights (along up) below the head's lowest point
REFINE_MARGIN = 0.5
#: :func:`_refine_part` keeps its result if the changed faces lie this many (changed parent) edges above its part's rim height
REFINE_GUARD = 0.5


def _refine_part(body, head, placed: _Placed, *, max_levels, scheme: str = "butterfly") -> _Refined | None:
    """``refine`` on the head's part of the body: the whole body's arrays, bit for bit, or None (then: on the whole body).

    The sliver repair and the subdivision (butterfly or midpoints) read and change only the head and the faces
    round it: an edge collapse or flip the head vertices' faces, a split edge the one-rings of its
    ends (Dyn's and Zorin's stencils) and, in the safe rule, the faces its children meet.  So they
    run on the faces with a vertex above the head's lowest point lowered by :data:`REFINE_MARGIN` head
    heights (:func:`facelift.geometry.submesh.extract` without lids: they never reach the rim), and the
    result is put back in the parents' places (:func:`facelift.geometry.submesh.replace`); when they
    changed nothing, the body's own arrays (read-only views) are handed on.  Kept only if every face
    they changed has its vertices above that height by :data:`REFINE_GUARD` of the longest changed
    parent edge (the safe rule's points stay within 0.25 of a parent edge of a midpoint, so a child
    met no face outside the part, all below that height, and no stencil reached its rim); else None.
    Local indices keep the whole body's order, so every sort and sum runs in the same order.
    """
    up = placed.up
    h = body.V @ up
    hv = h[body.F[head]]
    low = float(hv.min())
    height = low - REFINE_MARGIN * (float(hv.max()) - low)
    region = submesh.faces_above(body.V, body.F, up, height, h=h) | head
    if region.sum() > PART_MAX_SHARE * len(body.F):
        return None
    try:
        part = submesh.extract(body.V, body.F, region, lids=False)  # the guard below keeps the stages off its rim
        Vs, Fs, heads, slivers, alive = subdivide.repair_slivers(part.V, part.F, head[part.faces], return_alive=True)
        refined = subdivide.refine_region(Vs, Fs, heads, placed.target_edge, max_levels=max_levels,
                                          scheme=scheme)
    except (submesh.PartError, MeshError):
        return None
    kept = np.flatnonzero(alive)
    nchild = np.bincount(refined.face_parent, minlength=len(Fs))
    changed = (nchild > 1) | (Fs != part.F[kept]).any(axis=1)  # split or rewritten by the repair
    if not changed.any() and alive.all() and np.array_equal(Vs, part.V):
        # nothing to do (a body already as fine as the template, no sliver): the whole body's arrays as they are
        return _Refined(head, slivers, refined, _read_only(body.V), _read_only(body.F), head.copy(), on_part=True,
                        heights=h)
    # every vertex the stages placed, at any step, is within max_displacement (0.25) of a parent
    # edge's length from the midpoint of two vertices of the changed faces as they end
    lo = float((refined.V[refined.F[changed[refined.face_parent]]] @ up).min(initial=np.inf))
    lo = min(lo, float((part.V[part.F[~alive]] @ up).min(initial=np.inf)))  # the collapsed, as they were
    P = Vs[Fs[changed]]
    edge = float(np.linalg.norm(P - P[:, [1, 2, 0]], axis=2).max(initial=0.0))
    if lo - REFINE_GUARD * edge <= height:
        return None
    try:
        V1, F1, pos = submesh.replace(part, body.V, body.F, refined.V, refined.F, kept[refined.face_parent])
    except submesh.PartError:
        return None
    head1 = np.zeros(len(F1), bool)
    head1[pos] = refined.region
    dead = part.faces[np.flatnonzero(~alive)]
    head = np.delete(head, dead) if len(dead) else head  # the repaired body's head faces, as on the whole body
    return _Refined(head, slivers, refined, V1, F1, head1, on_part=True)


def _read_only(a: np.ndarray) -> np.ndarray:
    """A read-only view of ``a`` (the input's arrays handed on uncopied must not be written through)."""
    v = a.view()
    v.setflags(write=False)
    return v


def _snap(T, cp, ref: _Refined, *, seam="snap", seam_radius=0.75, sigma=None):
    """``snap``: ``(c, 3)`` CPs and the refined body, made to meet at the external CPs.

    ``seam="snap"`` (paper III-B): the external CPs onto the closest point of
    the refined head, the body unchanged.  ``seam="pull"``: the CPs keep
    their measured positions and the body's band along the seam is moved
    onto them (:func:`facelift.surgery.deform.seam_pull`; band width
    ``seam_radius`` times the median spacing of adjacent external CPs), but
    for a CP too far off the body to pull it there without a fold
    (:func:`facelift.surgery.deform.seam_pullable`), which is snapped; ``sigma`` ((c,) metres, template CP order,
    :func:`_seam_sigma`): a CP measured in the photographs that far off the body by at least
    :data:`SEAM_TRUST_SIGMAS` of its own sigma is pulled over a band widened to reach it
    (:func:`facelift.surgery.deform.seam_pull_radii`, up to :data:`SEAM_WIDEN` times as wide).
    """
    snapped = cut_mod.snap_external(cp, T.cp_external, ref.V, ref.F, face_mask=ref.head1)
    if seam == "snap":
        return snapped, ref
    if seam != "pull":
        raise ValueError(f"unknown seam {seam!r} (one of {deform_mod.SEAMS})")
    loop = T.external_loop()
    Q = snapped[loop]
    spacing = float(np.median(np.linalg.norm(Q - np.roll(Q, -1, axis=0), axis=1)))
    movable = np.zeros(len(ref.V), bool)
    movable[ref.F.ravel()] = True
    radius = seam_radius * spacing
    # a CP too far off the body to pull it there without a fold is snapped, as in the paper
    ok = deform_mod.seam_pullable(Q, cp[loop], radius)
    if sigma is not None and SEAM_WIDEN > 1 and not ok.all():
        s = np.asarray(sigma, float)[loop]
        far = np.linalg.norm(cp[loop] - Q, axis=1)
        trusted = np.isfinite(s) & (far >= SEAM_TRUST_SIGMAS * np.where(np.isfinite(s), s, 0.0))
        R, ok = deform_mod.seam_pull_radii(Q, cp[loop], radius, trusted, max_widen=SEAM_WIDEN)
        if np.any(R != radius):  # a band widened somewhere; else the scalar, bit for bit the pull without it
            radius = R
    cp_final = np.array(snapped, dtype=float, copy=True)
    cp_final[loop[ok]] = cp[loop[ok]]
    V = deform_mod.seam_pull(ref.V, movable, Q, cp_final[loop], radius=radius)
    return cp_final, dataclasses.replace(ref, V=V, V_hull=ref.V, heights=None)


#: the widest band :func:`_snap` pulls a trusted external CP over, as a multiple of its usual width
#: (:func:`facelift.surgery.deform.seam_pull_radii`; 2.7: a CP up to 40 mm inside a hull, at the demo's spacing)
SEAM_WIDEN = 2.7

#: an external CP :func:`_snap` pulls the body to over a widened band lies at least this many of its own standard
#: deviations off the body (its measurement, not the hull, is then the better evidence of the skin there)
SEAM_TRUST_SIGMAS = 4.0


def _seam_sigma(case, tri) -> np.ndarray:
    """(c,) float, template CP order: each CP's standard deviation (metres) where it was measured in a photograph
    (triangulated, or placed on its ray from one photograph) or given (0), NaN where it was predicted or its sigma
    is unknown: what :func:`_snap` weighs a CP far inside the hull with.  For placed CPs the sd the rule was
    measured with (``tri.trust_sigma_mm``, the depth's; not the report's calibrated ``sigma_mm``,
    ``benchmarks/results/sd.md``)."""
    src = cp_sources(case, tri)
    trust = dict(zip(tri.names, np.asarray(tri.trust_sigma_mm, float)))
    out = np.full(len(case.template.cp_names), np.nan)
    for i, n in enumerate(case.template.cp_names):
        r = src.get(n)
        if r is not None and r["source"] in ("triangulated", "one_view_hull", "given") and r["sigma_mm"] is not None:
            out[i] = float(trust.get(n, r["sigma_mm"])) / 1000.0
    return out


#: ``deform="pyramids_hull"``'s ``hull_smooth`` unless ``deform_options`` say: this many times the median edge of the
#: input body's head faces (the hull's own facet or voxel size; its steps and facets are not followed into the face)
HULL_SMOOTH = 0.5

#: whether ``deform="pyramids_hull"`` also pulls the mask outwards where the hull is tight
#: (:func:`facelift.surgery.deform.outward_pull`) unless ``deform_options`` say ``{"outward": False}``
OUTWARD_DEFAULT = True

_TIGHTNESS: dict = {}


#: precomputed :func:`_tightness` beside a template's ``template.json`` (used when its key matches)
TIGHTNESS_FILE = "tightness.npz"


def _tightness_key(T) -> str:
    return hashlib.sha1(np.ascontiguousarray(T.mesh.V, dtype=np.float64).tobytes()
                        + np.ascontiguousarray(T.mesh.F, dtype=np.int64).tobytes()
                        + np.asarray(T.up, dtype=np.float64).tobytes()).hexdigest()


def _tightness(T):
    """``(depth, radius)``: :func:`facelift.surgery.deform.slice_tightness` of the template's vertices.

    Cached per template geometry; read from :data:`TIGHTNESS_FILE` beside the template when
    that file was made from the same geometry (:func:`write_tightness`), else computed
    (about a second).
    """
    key = _tightness_key(T)
    if key not in _TIGHTNESS:
        f = None if T.path is None else Path(T.path).parent / TIGHTNESS_FILE
        got = None
        if f is not None and f.is_file():
            with np.load(f, allow_pickle=False) as z:
                if str(z["key"]) == key:
                    got = (np.array(z["depth"], dtype=np.float64), np.array(z["radius"], dtype=np.float64))
        _TIGHTNESS[key] = got if got is not None else deform_mod.slice_tightness(T.mesh.V, T.mesh.F, T.up)
    return _TIGHTNESS[key]


def write_tightness(T) -> Path:
    """Write :data:`TIGHTNESS_FILE` beside template ``T``'s ``template.json`` (for :func:`_tightness`)."""
    import io

    from facelift.io.atomic import atomic_write_bytes

    depth, radius = deform_mod.slice_tightness(T.mesh.V, T.mesh.F, T.up)
    buf = io.BytesIO()
    np.savez_compressed(buf, key=np.array(_tightness_key(T)), depth=depth, radius=radius)
    out = Path(T.path).parent / TIGHTNESS_FILE
    atomic_write_bytes(out, buf.getvalue())
    return out


_CONTACTS: dict = {}


#: :func:`_contact_ties`: the lips' touching pairs lie within this share of the mouth's width from its centre
MOUTH_TIE_RADIUS = 0.7


def _contact_ties(T, t_used) -> np.ndarray:
    """The lips' touching sheets across the mouth's slit, as pairs of indices into ``t_used``.

    :func:`facelift.geometry.mesh.contact_pairs` of the template at rest (the silhouette fit's
    ``CONTACT_EPS``) within :data:`MOUTH_TIE_RADIUS` mouth widths of the mouth corners' midpoint;
    none for a template without ``mouth_corner_l`` / ``_r``.  Only the mouth's: tying the eyelids'
    corners as well cost 0.01-0.02 mm on 2 of 3 evaluation captures (e201, e207) and gave nothing to see.
    Cached per template.
    """
    names = list(T.cp_names)
    if "mouth_corner_l" not in names or "mouth_corner_r" not in names:
        return np.zeros((0, 2), np.int64)
    key = (_tightness_key(T), hashlib.sha1(np.ascontiguousarray(T.cp_vertex, dtype=np.int64).tobytes()).hexdigest(),
           silhouette_mod.CONTACT_EPS, MOUTH_TIE_RADIUS)
    if key not in _CONTACTS:
        pairs = contact_pairs(T.mesh.V, T.mesh.F, eps=silhouette_mod.CONTACT_EPS)
        m = T.mesh.V[T.cp_vertex[[names.index("mouth_corner_l"), names.index("mouth_corner_r")]]]
        near = np.linalg.norm(T.mesh.V[pairs[:, 0]] - m.mean(0), axis=1) < MOUTH_TIE_RADIUS * np.linalg.norm(m[0] - m[1])
        _CONTACTS[key] = pairs[near]
    pos = np.full(len(T.mesh.V), -1, dtype=np.int64)
    pos[t_used] = np.arange(len(t_used))
    local = pos[_CONTACTS[key]]
    return local[(local >= 0).all(axis=1)]


#: ``pyramids_hull``: below the chin, near the face's midline, the mask's depth inside the visual hull fused with the
#: hull's own looseness (the CPs' ``offset``), weight ``chin_fuse`` (:func:`facelift.surgery.deform.pyramids_hull_warp`,
#: :func:`facelift.surgery.deform.under_chin_weight`, :func:`~facelift.surgery.deform.midline_weight`).  There the
#: ring's side cameras see the profile (chin underside, front of the neck) on their outline, so the hull is tight,
#: while the template carries a slim person's chin-neck angle: on heavier and older necks the pyramids left the
#: mask 3-5 mm inside the person (issue 11, ``benchmarks/results/throat_s13.md``).  ``deform_options`` keys replace
#: these one by one; ``{"chin_fuse": 0}`` turns it off (session 12's default).  Chosen on i11_01-12, trial 15's
#: t15_01-10 and t101-t104 (k 0.5 / 1, the fade 8 / 30 mm, the normal's range, the midline width, a margin)
CHIN_OPTIONS = {"chin_fuse": 1.0, "chin_normal": (-0.1, 0.3), "chin_max_excess": 0.03}
#: the under-chin region: below this CP, fading in over :data:`CHIN_RAMP` metres, and within :data:`CHIN_LATERAL`
#: times half the jaw CPs' distance (template frame) of the midline, fading out
CHIN_CP = "chin"
CHIN_RAMP = 0.01
CHIN_LATERAL = 1.5


def _under_chin(T, placed: _Placed, cp_final):
    """``pyramids_hull_warp``'s ``chin_below``: ``(the chin CP (3,), the person's up (3,), CHIN_RAMP)``; None (the
    rule off) for a template without that CP."""
    names = list(T.cp_names)
    if CHIN_CP not in names:
        return None
    return (cp_final[names.index(CHIN_CP)], np.asarray(placed.up, dtype=np.float64), CHIN_RAMP)


def _midline(T, placed: _Placed):
    """``pyramids_hull_warp``'s ``chin_lateral``: the template's left-right axis and centre from its jaw CPs, and
    :data:`CHIN_LATERAL` times half their distance; None (no window) for a template without them."""
    names = list(T.cp_names)
    if "jaw_l" not in names or "jaw_r" not in names:
        return None
    left, right = placed.tcp[names.index("jaw_l")], placed.tcp[names.index("jaw_r")]
    half = 0.5 * float(np.linalg.norm(left - right))
    return ((left - right) / (2 * half), 0.5 * (left + right), CHIN_LATERAL * half)


def _transform(T, placed: _Placed, ref: _Refined, cp_final, deform, deform_options):
    """``transform``: the template's vertices with the mask's moved, and the person's pyramids (paper III-B, Fig. 3).

    Returns ``TV_new (n_t, 3)``, ``B_dst (3,)``, ``bases_dst (p, 3, 3)`` and the
    :attr:`Deformation.residual` (``pyramids_hull``'s outward pull on the mask, else None).
    """
    residual = None
    B_src, bases_src, t_keep, tcp = placed.B_src, placed.bases_src, placed.t_keep, placed.tcp
    V1, F1, head1 = ref.V, ref.F, ref.head1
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
        # the hull constraint holds for the visual hull itself (it contains the person), not for
        # the body after the seam pull (measured: clamping onto the pulled body costs 0.1 mm mean)
        VH = ref.hull_V
        opts = dict(deform_options or {})
        opts.pop("looseness_body", None)  # the body's band (:func:`_band_pull`), not the deformer's
        opts.setdefault("outward", OUTWARD_DEFAULT)
        opts.setdefault("hull_smooth", opts.pop("hull_smooth_edges", HULL_SMOOTH) * ref.hull_edge)
        if opts["outward"] and opts.get("tightness") is None:  # where the hull is tight (template's sections)
            depth, radius = _tightness(T)
            opts["tightness"], opts["section_radius"] = depth[t_used], radius[t_used]
        if opts["outward"] and "outward_ties" not in opts:  # the lips keep their distance across the slit
            opts["outward_ties"] = _contact_ties(T, t_used)
        for k, v in CHIN_OPTIONS.items():
            opts.setdefault(k, v)
        if opts["chin_fuse"] and opts.get("chin_below") is None:
            opts["chin_below"] = _under_chin(T, placed, cp_final)
        if opts["chin_fuse"] and opts.get("chin_lateral") is None and CHIN_LATERAL > 0:
            opts["chin_lateral"] = _midline(T, placed)
        TV_new[t_used], D_out = deform_mod.pyramids_hull_warp(T.mesh.V[t_used], local, B_src, bases_src, B_dst,
                                                              bases_dst, VH, F1, body_faces=head1,
                                                              return_outward=True, **opts)
        if opts["outward"] or opts["hull_smooth"] > 0 or opts.get("looseness") is not None:
            residual = (T.mesh.V[t_used], D_out)  # the mask-wide part, which the point-wise warp lacks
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
    return TV_new, B_dst, bases_dst, residual


#: whether :func:`run` fits the mask to the photographs' silhouettes unless told (``silhouette=None``), with the
#: default deformer only: ``deform="pyramids"`` stays exactly the paper, and the alternatives stay as measured
SILHOUETTE_DEFAULT = True


def _prefetch_photos(case, pool) -> dict:
    """Camera name -> a future of its photograph (:func:`facelift.io.textured.read_photo`), read in ``pool``.

    The silhouette and stereo stages' photographs depend on the case alone: decoded beside the stages
    (Pillow's decoder releases the GIL) rather than in the stage, and their backdrops measured there
    (:func:`facelift.surgery.silhouette.backdrop_ahead`: what every keying of the photograph needs first).
    Cameras whose case gives a silhouette ``mask`` are not read.
    """
    masks = mask_paths(case)
    return {cam.name: pool.submit(_read_ahead, cam) for cam in case.cameras.values()
            if cam.image is not None and cam.name not in masks}


def _read_ahead(cam):
    """:func:`facelift.io.textured.read_photo` of ``cam``, its backdrop measured (:func:`_prefetch_photos`)."""
    from facelift.io.textured import read_photo

    rgb = read_photo(cam)
    try:  # (ahead of the keying only: whatever fails here fails again, and is told, where the photograph is keyed)
        silhouette_mod.backdrop_ahead(rgb)
    except Exception:  # noqa: BLE001
        pass
    return rgb


#: the CPs round the eye openings whose neighbourhood ``stereo_options={"free_lids": radius}`` frees from the
#: stereo's thin-tissue hold (:func:`lid_vertices`)
LID_CPS = ("eyelid_upper", "eyelid_lower", "eye_inner", "eye_outer")
#: the default ``stereo_options["free_lids"]`` (metres; 0 or None: every lid held, the default until session 11).  Chosen
#: on an independent generator's six captures (trial 14: eyelid_upper 2.43 -> 2.05 mm, face mean 0.793 -> 0.782) and
#: tuning (0.66 / 2.28 -> 0.66 / 2.30, eyelid_upper 0.64 -> 0.46), the blink rig's crossings unchanged; confirmed once
#: on evaluation (median 0.744 / 2.76 -> 0.73 / 2.75 mm, 11 of 12 means better, e204 level; eyelid_upper 1.31 ->
#: 0.99, eyelid_lower 0.59 -> 0.39; normals p95 27.9 -> 27.2 deg; 12/12 valid) and robustness --quick (8/8 valid,
#: mean 0.488 -> 0.476): ``benchmarks/results/eyelid.md``
STEREO_FREE_LIDS = 0.012


def lid_vertices(T, V, cp_xyz, *, radius: float) -> np.ndarray:
    """(n,) bool: the vertices ``V`` (n, 3) within ``radius`` (metres) of a CP of :data:`LID_CPS` at ``cp_xyz`` (c, 3).

    The stereo stage (:func:`facelift.surgery.stereo.refine_mask`) holds thin tissue (lids, lips, nose wings)
    so that a front sheet cannot pass through the one behind it.  On faces whose upper lid hangs lower than
    the template's (older or heavier subjects, MakeHuman's ``eye-eyefold-down``: trial 14), no CP places the
    lid's front edge and the held lid stays 2-4.5 mm behind the truth (``benchmarks/results/eyelid.md``);
    these are the vertices the option ``free_lids`` lets the photographs move.  Not in the paper.
    """
    V = np.asarray(V, dtype=np.float64)
    pick = [i for i, n in enumerate(T.cp_names) if n in LID_CPS or (n[-2:] in ("_l", "_r") and n[:-2] in LID_CPS)]
    out = np.zeros(len(V), bool)
    if not pick or radius <= 0 or len(V) == 0:
        return out
    C = np.asarray(cp_xyz, dtype=np.float64)[pick]
    d2 = ((V[:, None, :] - C[None]) ** 2).sum(-1).min(axis=1)
    return d2 <= radius * radius


def _mask_indexing(T, placed: _Placed, release=()):
    """The mask's template vertices ``t_used``, its faces in their numbering and its CPs' (those the mask holds).

    ``release``: template CP indices left out of the held CPs.
    """
    t_used = np.unique(T.mesh.F[placed.t_keep])
    local = np.searchsorted(t_used, T.mesh.F[placed.t_keep])
    held = np.ones(len(T.cp_vertex), bool)
    held[np.asarray(release, dtype=np.int64)] = False
    cv = np.asarray(T.cp_vertex)[held]
    cpv = np.searchsorted(t_used, cv)
    cpv = cpv[(cpv < len(t_used)) & (t_used[np.minimum(cpv, len(t_used) - 1)] == cv)]
    return t_used, local, cpv


def _moved(TV, t_used, D):
    """A copy of the template's vertices ``TV`` with the mask's (``t_used``) moved by ``D``."""
    out = np.array(TV, dtype=float, copy=True)
    out[t_used] += D
    return out


def _follow(deformation: Deformation, T, t_used, D) -> Deformation:
    """``deformation`` whose warp follows the mask-wide moves ``D`` too (through its residual; ``pyramids_hull`` only)."""
    if deformation.method != "pyramids_hull":
        return deformation
    D0 = deformation.residual[1] if deformation.residual is not None else np.zeros_like(D)
    return dataclasses.replace(deformation, residual=(T.mesh.V[t_used], D0 + D))


def _silhouette(case, T, placed: _Placed, ref: _Refined, TV_new, B_dst, bases_dst, *, options=None, b_keep=None,
                read_photo=None, release=()):
    """``silhouette``: the mask's contours onto the photographs' silhouettes (:func:`facelift.surgery.silhouette.fit_photographs`).

    The mask is rendered with the body faces the cut will keep (``b_keep``, :func:`facelift.surgery.cut.body_cut`'s,
    computed here if not given); ``read_photo``: :func:`_photo_reader`'s (else each photograph is read
    here).  ``release``: template CP indices whose vertices are not held (:func:`_reread_depths`' first pass).
    Returns the template's vertices with the mask's moved, ``(t_used, D)`` (the mask's
    template vertices and their moves) and the report's ``silhouette`` block.
    """
    t0 = time.perf_counter()
    t_used, local, cpv = _mask_indexing(T, placed, release)
    if b_keep is None:
        _, b_keep = cut_mod.body_cut(ref.V, ref.F, ref.head1, B_dst, bases_dst)
    masks = mask_paths(case)  # silhouettes given with the case: no keying
    cams = list(case.cameras.values())

    def fit(cameras):
        return silhouette_mod.fit_photographs(cameras, TV_new[t_used], local, cpv, ref.V, ref.F[b_keep], masks=masks,
                                              warn=warnings.warn, read_photo=read_photo, hull_F=ref.F[~b_keep],
                                              **(options or {}))

    D, rep = fit(cams)
    stray = _stray_silhouettes(rep)
    if stray:  # fitted again without them: the person is where the hull has no room for them
        why = "; ".join(f"'{n}' {v}" for n, v in stray.items())
        warnings.warn(f"silhouette: photo{'s' if len(stray) > 1 else ''} {', '.join(repr(n) for n in stray)} not used "
                      f"({why}; usually under 1 % outside and over 40 % matched): check that each camera's image "
                      f"is its own photograph and its calibration")
        D, rep = fit([c for c in cams if c.name not in stray])
        rep = {**rep, "photos_skipped": {**rep.get("photos_skipped", {}),
                                         **{n: f"not its camera's photograph? ({v})" for n, v in stray.items()}},
               "photos_stray": sorted(stray)}  # the stereo stage leaves them out too
    return _moved(TV_new, t_used, D), (t_used, D), {"enabled": True, **rep, "seconds": round(time.perf_counter() - t0, 4)}


#: a photograph whose keyed person lies more than this share outside the visual hull's projection
#: (:func:`facelift.surgery.silhouette.outside_hull`, in the face's box) is left out of the silhouette fit: at most
#: 0.009 on every tuning, evaluation and robustness capture measured and the demo, 0.078-0.081 with two of the
#: demo's photographs swapped.  (Until session 7 the rule was the share of the face's contour matched, < 0.5: it
#: took 0.39-0.40 for the swapped photographs but also 0.42-0.43 for a 60-degree photograph of a face with 5 mm
#: bumps, which it left out at a cost of 0.03 mm.)
SILHOUETTE_MAX_OUTSIDE = 0.03

#: ... or whose outline matches less than this share of the face's outer contour (of 50 points or more): 0.42 at
#: the least on every capture measured (a 60-degree photograph of a face with 5 mm bumps), 0.12 for the 60-degree
#: photograph of two same-side photographs swapped (its person 1.9 % outside the hull: the rule above misses it)
SILHOUETTE_MIN_MATCHED = 0.25


def _stray_silhouettes(rep) -> dict:
    """Camera name -> why, for the photographs whose person lies outside the hull (:data:`SILHOUETTE_MAX_OUTSIDE`)
    or whose outline hardly matches the face's (:data:`SILHOUETTE_MIN_MATCHED`)."""
    out = {}
    for u in rep.get("photos_used") or []:
        share = u.get("outside_hull")
        outer, matched = u.get("outer") or 0, u.get("matched") or 0
        if share is not None and share > SILHOUETTE_MAX_OUTSIDE:
            out[u["camera"]] = f"{100 * share:.1f} % of the person outside the visual hull's outline"
        elif outer >= 50 and matched < SILHOUETTE_MIN_MATCHED * outer:
            out[u["camera"]] = f"its outline matches {matched} of the face's {outer} contour points"
    return out


#: whether :func:`run` refines the mask by multi-view photo-consistency unless told (``stereo=None``), with the
#: default deformer only, as the silhouette fit
STEREO_DEFAULT = True


#: whether :func:`run` moves the CPs clicked in one photograph along their ray from the other photographs
#: (``cp_depth=None``: with the stereo stage): off, measured no better on the tuning captures
#: (benchmarks/results/band.md); see :func:`_cp_depth`
CP_DEPTH_DEFAULT = False


def _cp_depth(case, T, tri, cp, read_photo, options=None):
    """``triangulate`` (with ``cp_depth``): the one-view CPs' depths along their rays from the other photographs.

    By default onto another photograph's occluding contour
    (:func:`facelift.surgery.stereo.place_on_rims`, its keywords in ``options``);
    ``options={"ncc": True, ...}``: by the patch NCC along the ray where a second
    photograph sees the CP (:func:`facelift.surgery.stereo.refine_cp_depths`).
    The surface normal at each CP is the template's at its CP vertex, turned by
    the similarity template -> CPs (:func:`facelift.surgery.pyramids.similarity_from_points`).
    Returns the CPs (c, 3) and the report block.
    """
    from facelift.geometry.mesh import vertex_normals

    src = {r["cp"]: r["source"] for r in tri.table()}
    which = [i for i, n in enumerate(T.cp_names) if src.get(n) == "one_view_hull"]
    kept = _kept_clicks(case, tri)
    click = [next((c for c, pts in kept.items() if n in pts), None) for n in T.cp_names]
    which = [i for i in which if click[i] is not None]
    _s, R, _t = pyramids.similarity_from_points(T.cp_positions(), cp)
    N = vertex_normals(T.mesh.V, T.mesh.F)[T.cp_vertex] @ R.T
    N /= np.maximum(np.linalg.norm(N, axis=1, keepdims=True), 1e-300)
    options = dict(options or {})
    if options.pop("ncc", False):  # the multi-view NCC search along the rays (no effect measured: see band.md)
        X, moved, rep = stereo_mod.refine_cp_depths(case.cameras, cp, N, click, which, case.body.V, case.body.F,
                                                    read_photo=read_photo, **options)
    else:
        X, moved, rep = stereo_mod.place_on_rims(case.cameras, cp, N, click, which, read_photo=read_photo, **options)
    rep = {"enabled": True, **rep, "moved": [T.cp_names[i] for i in rep["moved"]],
           "moves_mm": {T.cp_names[int(i)]: v for i, v in rep["moves_mm"].items()}}
    return X, rep


def _photo_reader(photos=None):
    """``camera -> (h, w, 3) uint8``: :func:`facelift.io.textured.read_photo`, each photograph read once (silhouette and stereo).

    ``photos``: :func:`_prefetch_photos`' futures, used when they hold the camera (a read error is re-raised here).
    """
    from facelift.io.textured import read_photo

    got = {}

    def read(cam):
        key = (cam.name, str(cam.image))
        if key not in got:
            got[key] = photos[cam.name].result() if photos and cam.name in photos else read_photo(cam)
        return got[key]

    return read


def _stereo(case, T, placed: _Placed, ref: _Refined, TV_new, B_dst, bases_dst, *, options=None, b_keep=None,
            read_photo=None, release=(), exclude=()):
    """``stereo``: the mask moved along its normals to where the photographs agree (:func:`facelift.surgery.stereo.fit_stereo`).

    As :func:`_silhouette`: the mask is rendered with the body faces the cut will
    keep; returns the template's vertices with the mask's moved, ``(t_used, D)``
    and the report's ``stereo`` block.  ``exclude``: cameras not to use (the
    photographs the silhouette fit found not to be their camera's: ``photos_stray``).
    """
    t0 = time.perf_counter()
    t_used, local, cpv = _mask_indexing(T, placed, release)
    if b_keep is None:
        _, b_keep = cut_mod.body_cut(ref.V, ref.F, ref.head1, B_dst, bases_dst)
    cams = [c for n, c in case.cameras.items() if n not in set(exclude)]
    options = dict(options or {})
    lids = options.pop("free_lids", STEREO_FREE_LIDS)
    X = TV_new[t_used]
    if lids:
        options["thin_free"] = lid_vertices(T, X, TV_new[T.cp_vertex], radius=float(lids))
    wide = options.pop("lid_search", STEREO_LID_SEARCH)
    if wide:
        options["wide"] = upper_lid_vertices(T, X, TV_new[T.cp_vertex], radius=float(LID_SEARCH_RADIUS))
        options.setdefault("wide_search", float(wide))
        options.setdefault("wide_max_move", float(wide))
    D, rep = stereo_mod.fit_stereo(cams, X, local, cpv, ref.V, ref.F[b_keep],
                                   warn=warnings.warn, read_photo=read_photo, **options)
    return _moved(TV_new, t_used, D), (t_used, D), {"enabled": True, **rep, "seconds": round(time.perf_counter() - t0, 4)}


#: ``stereo_options["lid_search"]``: the upper lids' vertices (:func:`upper_lid_vertices`) searched this far (metres)
#: along their normals in the stereo's first pass and moved up to this far (0 or None: as every vertex, 4 mm).
#: Hooded lids' folds lie 4-7 mm in front of the template's (``benchmarks/results/lids.md``)
STEREO_LID_SEARCH = 0.0
#: how far from the eyelid_upper CPs (metres) ``lid_search`` reaches
LID_SEARCH_RADIUS = 0.012


def upper_lid_vertices(T, V, cp_xyz, *, radius: float) -> np.ndarray:
    """(n,) bool: the vertices ``V`` within ``radius`` of an eyelid_upper CP (``cp_xyz`` (c, 3)) and above it
    (along the template's up, carried to the mask by the CPs' similarity), the upper lid and its fold.  Not in the paper."""
    V = np.asarray(V, dtype=np.float64)
    out = np.zeros(len(V), bool)
    names = list(T.cp_names)
    pick = [names.index(n) for n in ("eyelid_upper_l", "eyelid_upper_r") if n in names]
    if not pick or radius <= 0 or len(V) == 0:
        return out
    C = np.asarray(cp_xyz, dtype=np.float64)
    _s, R, _t = pyramids.similarity_from_points(T.mesh.V[T.cp_vertex], C)
    up = R @ T.up
    for i in pick:
        d = V - C[i]
        out |= (np.einsum("ij,ij->i", d, d) <= radius * radius) & (d @ up > -0.001)
    return out


#: whether ``deform="pyramids_hull"`` with the silhouette fit measures the visual hull's looseness on its outline in
#: the photographs (:func:`_hull_looseness`) and holds the band along the seam below the face's barycenter that deep
#: inside the hull: the mask's band (``deform_options["looseness_band"]``, :func:`facelift.surgery.deform.pyramids_hull_warp`)
#: and the body's beyond the seam (``"looseness_body"``, :func:`_band_pull`), unless ``deform_options`` say
#: ``{"looseness": None}``.  Chosen on the tuning captures t101-t104 (``benchmarks/results/neck.md``):
#: 0.949 / 3.24 -> 0.811 / 2.83 mm (median mean / p95), better on all four
HULL_LOOSENESS_DEFAULT = True

#: :data:`HULL_LOOSENESS_DEFAULT`'s keywords (metres): the mask's band and the body's band widths from the seam,
#: and "up": only below the barycenter (fading over :data:`LOOSENESS_RAMP`).  Along the whole seam the forehead and
#: temples of t102 got worse (1.25 -> 1.30 mm); bands of 3 / 7 cm for the body: 0.852 / 3.05, 0.814 / 2.87
LOOSENESS_OPTIONS = {"looseness_band": 0.05, "looseness_body": 0.05, "looseness_below": "up"}

#: :func:`_with_looseness`: the band's prior (the reading plus half the template's concavity) fused with the pyramids'
#: depth, half each, from 25 mm below the barycenter, fading out over 12 mm of excess
#: (:func:`facelift.surgery.deform.fused_move`), unless ``deform_options`` give any of these keys or
#: ``looseness_two_sided``.  Chosen on t101-t104, own synth captures and an independent generator's (plain and
#: trial), confirmed once on evaluation (``benchmarks/results/neck7.md``): neck 2.03 -> 1.88 mm, median mean / p95
#: 0.759 / 2.97 -> 0.744 / 2.76 mm.  Both sets are our own generator's; on the independent generator's nine
#: choosing captures the face mean went 0.787 -> 0.775 and the neck stayed level (1.392 -> 1.389; its six plain
#: captures 1.59 -> 1.62).  A caller's keys replace these one by one (:func:`_fuse_defaults`)
LOOSENESS_FUSE_OPTIONS = {"looseness_fuse": 0.5, "looseness_concave": 0.5, "looseness_two_sided_max": 0.012,
                          "looseness_two_sided_drop": 0.025}

#: :func:`_hull_looseness`: how far beyond the CPs' box (metres) the hull's outline is read, and the cell (metres)
#: the readings are averaged in; :data:`LOOSENESS_OPTIONS`' ramp below the barycenter (metres)
LOOSENESS_PAD = 0.05
LOOSENESS_CELL = 0.004
LOOSENESS_RAMP = 0.02
#: :func:`_band_pull`: the radius (metres) over which the hull's normal is smoothed (:func:`facelift.surgery.deform.smooth_normals`)
BAND_NORMAL_RADIUS = 0.015


#: :func:`_hull_looseness` leaves out a photograph whose readings are negative (the keyed person outside the hull's
#: outline) at more than this share: a visual hull contains the person, so it is not its camera's photograph or the
#: key failed (the demo: 0-2 % per photograph; its two 30-degree photographs swapped: 37 % and 42 %)
LOOSENESS_MAX_NEGATIVE = 0.15
#: ... and at more than this many times the share of the cleanest photograph of the case
LOOSENESS_NEGATIVE_RATIO = 3.0


def _hull_looseness(case, cp, read_photo, *, pad: float = LOOSENESS_PAD, cell: float = LOOSENESS_CELL):
    """``(anchors (k, 3), depth (k,), views)``: the visual hull's looseness read on its outline in each photograph.

    :func:`facelift.surgery.silhouette.hull_looseness` on the input body's faces round the head (the CPs'
    box, ``pad`` wider, and a margin for what may occlude it), in every photograph that can be keyed (or whose
    silhouette mask the case gives); the readings averaged per ``cell`` (one anchor per few millimetres of
    outline).  A photograph whose readings say the person lies outside the hull's outline at more than
    :data:`LOOSENESS_MAX_NEGATIVE` of them is left out (swapped, another camera's, a failed key).  ``views``:
    camera name -> ``{"readings": n, "negative": share}`` or ``{"skipped": why}``.  Not in the paper (issue 11:
    the neck under the jaw, which no contour of the mask reaches).
    """
    from facelift.errors import FaceliftError
    from facelift.io.images import read_mask

    V = np.asarray(case.body.V, dtype=np.float64)
    F = np.asarray(case.body.F, dtype=np.int64)
    lo, hi = cp.min(axis=0) - 2 * pad, cp.max(axis=0) + 2 * pad
    # the faces whose three corners are in the box (per vertex first: one pass over V, one gather of F)
    F = F[np.all(np.all((V >= lo) & (V <= hi), axis=1)[F], axis=1)]
    V, F = silhouette_mod.used_vertices(V, F)  # their vertices only (projected once per photograph, not the body's)
    masks = mask_paths(case)
    Ps, Ls, views, read = [np.zeros((0, 3))], [np.zeros(0)], {}, {}
    cams = [cam for cam in case.cameras.values() if cam.image is not None or cam.name in masks]
    hull = {}  # the hull's edges and their faces, and its faces' normals: the same in every photograph

    def one_photo(cam):
        """``("read", (P, L, negative share))`` of one photograph, or ``("skipped", why)``."""
        box = silhouette_mod.view_box(cam, cp, pad=pad)
        if box is None:
            return "skipped", "the head is not in the photograph"
        try:  # the photograph's reading errors (a missing or unreadable file: told by the photo stages too)
            if cam.name in masks:
                alpha = np.clip(read_mask(masks[cam.name], cam.width, cam.height), 0, 1).astype(np.float32)
            else:
                rgb = read_photo(cam)
        except (FaceliftError, OSError) as e:
            return "skipped", f"not readable ({str(e).splitlines()[0][:120]})"
        if cam.name not in masks:
            fg = silhouette_mod.foreground(rgb, box=box)
            if not fg.usable:
                return "skipped", "the person cannot be keyed"
            alpha = fg.alpha
        P, _, L = silhouette_mod.hull_looseness(cam, alpha, V, F, box, edges=hull.get("edges"),
                                             normals=hull.get("normals"))
        return "read", (P, L, float(np.mean(L < 0)) if len(L) else 0.0)

    if cams and len(F):
        hull["edges"], hull["normals"] = silhouette_mod.edge_faces(F), silhouette_mod.face_unit_normals(V, F)
    for cam, (what, got) in zip(cams, silhouette_mod.map_photos(one_photo, cams)):  # each photograph on its own
        if what == "skipped":
            views[cam.name] = {"skipped": got}
        else:
            read[cam.name] = got
    # a hull smoothed into the person (Laplacian smoothing shrinks it) puts the person outside its outline in every
    # photograph (e207: 13-26 %); a photograph that is not its camera's, far more than the cleanest one does
    limit = max(LOOSENESS_MAX_NEGATIVE, LOOSENESS_NEGATIVE_RATIO * min((r[2] for r in read.values()), default=0.0))
    for name, (P, L, neg) in read.items():
        if neg > limit:
            views[name] = {"skipped": f"the person lies outside the hull's outline at {100 * neg:.0f} % of it "
                                      f"(not its camera's photograph?)", "negative": round(neg, 3)}
            continue
        views[name] = {"readings": int(len(L)), "negative": round(neg, 3)}
        Ps.append(P)
        Ls.append(L)
    P, L = np.vstack(Ps), np.concatenate(Ls)
    if len(P) == 0:
        return P, L, views
    key = np.floor(P / cell).astype(np.int64)
    _, inv, cnt = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    inv = inv.ravel()
    A = np.zeros((len(cnt), 3))
    np.add.at(A, inv, P)
    d = np.bincount(inv, weights=L, minlength=len(cnt))
    return A / cnt[:, None], d / cnt, views


def _looseness_skin(body, looseness) -> np.ndarray:
    """``(k, 3)``: the true skin where the hull's looseness was read (:func:`_hull_looseness`'s anchors moved the
    reading inwards along the hull's normal smoothed over :data:`BAND_NORMAL_RADIUS`); empty without readings."""
    if not isinstance(looseness, tuple) or len(looseness[0]) == 0:
        return np.zeros((0, 3))
    A, L = np.asarray(looseness[0], dtype=np.float64), np.asarray(looseness[1], dtype=np.float64)
    N, _ = deform_mod.smooth_normals(np.asarray(body.V, dtype=np.float64), np.asarray(body.F, dtype=np.int64), A,
                                     radius=BAND_NORMAL_RADIUS)
    return A - np.clip(L, 0.0, None)[:, None] * N


#: whether ``adapt``'s evidence (:func:`_shore_evidence`) gives the skin's depth under the body the shore meets
#: (:func:`facelift.surgery.holes.evidence_share`'s ``skin_depth``: no curvature bias) or the skin points alone
#: (the default: measured better on t101-t104, seam4.md; the depth under the band-pulled body is read at the skin
#: point's own nearest body point, not along the shore's step)
ADAPT_EVIDENCE_DEPTH = False


def _shore_evidence(body, work, looseness):
    """``adapt``'s evidence: the measured skin (:func:`_looseness_skin`) and, with :data:`ADAPT_EVIDENCE_DEPTH`,
    ``(points, depth)``: its depth under ``work``'s body (after the band pull: the surface the shore steps onto)."""
    import igl

    S = _looseness_skin(body, looseness)
    if not ADAPT_EVIDENCE_DEPTH or len(S) == 0:
        return S
    d = igl.signed_distance(np.ascontiguousarray(S), np.ascontiguousarray(work.V, dtype=np.float64),
                            np.ascontiguousarray(work.F, dtype=np.int64),
                            sign_type=igl.SIGNED_DISTANCE_TYPE_PSEUDONORMAL)[0]
    return S, -np.asarray(d, dtype=np.float64)


def _fuse_defaults(given) -> dict:
    """:data:`LOOSENESS_FUSE_OPTIONS` under a caller's ``deform_options``, key by key (``{"looseness_fuse": 0.3}``: the
    default with k = 0.3), none when the caller turns the fusion off (``looseness_fuse`` 0: the band at the reading,
    session 10's default) or takes its alternative (``looseness_two_sided`` > 0, with its own parameters)."""
    if (given.get("looseness_two_sided") or 0) > 0 or ("looseness_fuse" in given and not given["looseness_fuse"]):
        return {}
    return LOOSENESS_FUSE_OPTIONS


def _with_looseness(case, cp, placed: _Placed, deform_options, read_photo, tri=None):
    """``(deform_options, report block)``: :data:`LOOSENESS_OPTIONS` (and :data:`LOOSENESS_FUSE_OPTIONS` unless the
    caller gives any band key) under the caller's, with the readings of
    :func:`_hull_looseness` as ``"looseness"`` (``"looseness_below": "up"`` made the person's up; with
    ``"looseness_measured_radius"`` > 0, the CPs ``tri`` triangulated as ``"looseness_measured"``)."""
    given = deform_options or {}
    if (given.get("looseness_fuse") or 0) > 0 and (given.get("looseness_two_sided") or 0) > 0:  # before the reading
        raise ValueError("deform_options: looseness_fuse and looseness_two_sided are alternatives: give one")
    A, L, views = _hull_looseness(case, cp, read_photo)
    o = {**LOOSENESS_OPTIONS, **_fuse_defaults(given), **given, "looseness": (A, L)}
    if (o.get("looseness_measured_radius") or 0) > 0 and o.get("looseness_measured") is None and tri is not None:
        names = list(case.template.cp_names)
        o["looseness_measured"] = np.reshape(cp[[names.index(n) for n, s in zip(tri.names, tri.source)
                                                 if s == "triangulated"]], (-1, 3))
    if isinstance(o.get("looseness_below"), str):
        o["looseness_below"] = (np.asarray(placed.up, dtype=np.float64), LOOSENESS_RAMP)
    rep = {"enabled": True, "readings": int(len(L)),
           "median_mm": round(1e3 * float(np.median(L)), 3) if len(L) else None,
           "p90_mm": round(1e3 * float(np.percentile(L, 90)), 3) if len(L) else None, "views": views}
    return o, rep


#: :func:`facelift.surgery.deform.pyramids_hull_warp`'s keyword defaults: the body's band (:func:`_band_pull`) reads
#: the mask's ``looseness_width``, ``looseness_weight`` and ``cp_falloff`` the deformer would use
_HULL_WARP_DEFAULTS = {k: p.default for k, p in inspect.signature(deform_mod.pyramids_hull_warp).parameters.items()
                       if p.default is not inspect.Parameter.empty}

#: :func:`_band_pull` fades the body's band beside the seam CPs over this many times the mask's own CP fade
#: (``cp_falloff`` of the external loop's diagonal): the mask is held at its CPs, the body beside them too; 0: off
BAND_CP_FADE = 1.0


def _band_pull(T, cp_final, work: _Refined, deform, deform_options) -> _Refined:
    """The body's band beyond the lower seam held the measured looseness inside the hull (:func:`facelift.surgery.deform.band_looseness_pull`).

    Only with ``deform="pyramids_hull"``, measured looseness (``deform_options["looseness"]``, :func:`_hull_looseness`)
    and ``deform_options["looseness_body"]`` (the band's width, metres) > 0; else ``work`` itself.
    """
    import igl

    o = deform_options or {}
    radius = float(o.get("looseness_body", 0.0) or 0.0)
    samples = o.get("looseness")
    if deform != "pyramids_hull" or radius <= 0 or not isinstance(samples, tuple) or len(samples[0]) == 0:
        return work
    H, F = work.hull_V, np.asarray(work.F, dtype=np.int64)
    seam = cp_final[T.external_loop()]
    near = np.zeros(len(work.V), bool)
    near[F.ravel()] = True
    near = np.flatnonzero(near)
    near = near[np.all((work.V[near] >= seam.min(0) - radius) & (work.V[near] <= seam.max(0) + radius), axis=1)]
    r_seam = deform_mod.polyline_closest(work.V[near], seam)[0]  # (each point's own: kept for the band's weight)
    within = r_seam < radius
    near, r_seam = near[within], r_seam[within]
    below = o.get("looseness_below")
    if below is not None:  # (the weight is 0 at and above the barycenter)
        above = (T.barycenter(cp_final) - work.V[near]) @ np.asarray(below[0], dtype=np.float64) > 0
        near, r_seam = near[above], r_seam[above]
    if len(near) == 0:
        return work
    inner = ~np.asarray(T.cp_external, bool)
    # the band's and the inner CPs' depths in one query: one tree of the hull (each point's answer is its own)
    # on the hull's faces within reach of those points (the same depths: submesh.faces_within_reach), not the whole part
    Q = np.vstack([work.V[near], cp_final[inner]])
    S = igl.signed_distance(np.ascontiguousarray(Q), np.ascontiguousarray(H),
                            np.ascontiguousarray(F[submesh.faces_within_reach(H, F, Q)]),
                            sign_type=igl.SIGNED_DISTANCE_TYPE_PSEUDONORMAL)[0]
    S, S_cps = S[:len(near)], S[len(near):]
    # along the hull's normal smoothed over BAND_NORMAL_RADIUS (a raw hull's own normals turn at every voxel step),
    # only where it is coherent (not across a thin part: an ear)
    N = np.zeros((len(work.V), 3))
    N[near], coh = deform_mod.smooth_normals(H, F, H[near], radius=BAND_NORMAL_RADIUS)
    offset = deform_mod.hull_offset_from_cps(cp_final[inner], H, F, tol=1e-6, depths=S_cps)
    L = np.zeros(len(work.V))
    L[near] = deform_mod.local_looseness(work.V[near], samples[0], np.clip(samples[1], 0.0, None),
                                         width=o.get("looseness_width", _HULL_WARP_DEFAULTS["looseness_width"]),
                                         prior=offset,
                                         prior_weight=o.get("looseness_weight", _HULL_WARP_DEFAULTS["looseness_weight"]))
    coherence = np.zeros(len(work.V))
    coherence[near] = coh
    inside = np.zeros(len(work.V))
    inside[near] = -S
    region = np.zeros(len(work.V), bool)
    region[near] = True
    D = deform_mod.band_looseness_pull(work.V, N, inside, region, seam, L, radius=radius, below=o.get("looseness_below"),
                                       B=T.barycenter(cp_final), coherence=coherence, seam_distance=r_seam,
                                       cp_fade=BAND_CP_FADE * o.get("cp_falloff", _HULL_WARP_DEFAULTS["cp_falloff"]) * float(np.linalg.norm(np.ptp(seam, axis=0))))
    return dataclasses.replace(work, V=work.V + D, V_hull=H, heights=None)


def _kept_clicks(case, tri) -> dict:
    """``case.points_2d`` without the clicks the triangulation did not use (a wrong click ``place_cps`` set aside:
    its CP was placed from its other click's ray, and the later stages must follow that ray, not the first
    view's; trial 15's t15_12)."""
    used = {r["cp"]: r["errors_px"] for r in tri.table()}
    return {v: {n: p for n, p in pts.items() if n not in used or used[n].get(v) is not None}
            for v, pts in case.points_2d.items()}


def _one_view(case, T, tri) -> np.ndarray:
    """Template CP indices of the CPs placed from one photograph (``one_view_hull``), template CP order."""
    src = {r["cp"]: r["source"] for r in tri.table()}
    return np.array([i for i, n in enumerate(T.cp_names) if src.get(n) == "one_view_hull"], np.int64)


def _first_pass(case, T, cp, placed: _Placed, ref: _Refined, part, release, *, seam, seam_radius, deform,
                deform_options, silhouette, silhouette_options, stereo, stereo_options, photos, seam_sigma=None,
                **_):
    """``snap`` to ``stereo`` with the CPs ``release`` not held by the photo stages: ``(TV0, TV)``, the template's
    vertices ``(n_t, 3)`` as the transform placed them and as the photo stages moved them.

    The first pass of :func:`_reread_depths`: the deformation places the mask as usual (every CP a
    pyramid corner), then the silhouette fit (and the stereo refinement, :data:`REREAD_PASS`)
    move it with the released CPs' vertices free, so that where the photographs see the surface round
    a released CP they, not the CP, decide where it lies.  Lighter than the surgery's own stages
    (:data:`REREAD_PASS`: no band pull below the seam unless ``band_pull``, one silhouette fit, one
    stereo search): only the released CPs' vertices and the mask round the seam CPs are read from it.
    """
    work = ref if part is None else _on_part(ref, part)
    cp_final, work = _snap(T, cp, work, seam=seam, seam_radius=seam_radius, sigma=seam_sigma)
    if REREAD_PASS.get("band_pull", True):
        work = _band_pull(T, cp_final, work, deform, deform_options)
    d_opts = {**(deform_options or {}), **REREAD_PASS.get("deform_options", {})}
    TV_new, B_dst, bases_dst, _ = _transform(T, placed, work, cp_final, deform, d_opts)
    TV0 = TV_new
    read_photo = _photo_reader(photos)
    b_keep = cut_mod.body_cut(work.V, work.F, work.head1, B_dst, bases_dst)[1]
    with warnings.catch_warnings():  # the second pass tells them
        warnings.simplefilter("ignore")
        stray = ()
        if silhouette:
            TV_new, _, rep = _silhouette(case, T, placed, work, TV_new, B_dst, bases_dst,
                                         options={**(silhouette_options or {}), **REREAD_PASS["silhouette_options"]},
                                         b_keep=b_keep, read_photo=read_photo, release=release)
            stray = rep.get("photos_stray", ())
        if stereo and REREAD_PASS["stereo"]:
            TV_new, _, _ = _stereo(case, T, placed, work, TV_new, B_dst, bases_dst,
                                   options={**(stereo_options or {}), **REREAD_PASS["stereo_options"]},
                                   b_keep=b_keep, read_photo=read_photo, release=release, exclude=stray)
    return TV0, TV_new


#: :func:`_first_pass`' and :func:`_reread_depths`' choices: ``stereo`` (run the stereo refinement after the
#: silhouette fit), the stages' keywords over the run's, and ``seam_radius`` (metres; 0: off): a seam CP (held
#: on the mask's border) moves along its ray by the first pass's moves of the mask within that distance
#: (:func:`_moves_near`).  Chosen on the tuning captures t101-t104 (benchmarks/results/one_view2.md): the
#: silhouette fit alone 0.954 / 3.28 mm (no re-read 0.954 / 3.30), with stereo 0.943 / 3.27, with one stereo
#: search of three the same (0.943 / 3.27) at a third of the stage's cost; seam CPs moved within 1.5 / 2 / 3 cm
#: 0.944 / 3.26, 0.935 / 3.19, 0.941 / 3.18 (3 cm: better on every tuning capture).  ``band_pull``: the body's
#: band below the seam held at the hull's looseness (:func:`_band_pull`) in the first pass too; ``deform_options``:
#: the deformer's keywords over the run's for the first pass.  Since session 13 (issue 12) the first pass pulls no
#: band (it moves body vertices the first pass only draws, as occluders: the CPs moved 0-0.06 mm) and fits the
#: silhouettes once instead of three times (0.01-0.7 mm): the re-read's CPU 0.75-1.00 -> 0.57-0.63 s at load 8-10
#: (t101, t102, t104, a raw 2-view capture), the face level on 26 choosing captures and once on the evaluation
#: ones (benchmarks/results/reread_light.md; speed.md, fourteenth pass).  Tried and not taken: the first pass's
#: outward pull off (``deform_options={"outward": False}``: t15_01 1.046 -> 1.114 mm).  Since session 15 (issue 12)
#: the first pass's outward pull does not tie the lips across the mouth's slit (``outward_ties`` None: three
#: solves of the mask's size with one factorisation instead of one coupled system three times its size, 0.1-0.2 s
#: of CPU a pass): the ties keep the slit closed in the result, and the first pass is read at the one-view CPs
#: and round the seam CPs only, where it moves them 1e-9 to 1.3e-6 m (t101-t104, x02, x04)
REREAD_PASS = {"stereo": True, "silhouette_options": {"iterations": 1},
               "stereo_options": {"iterations": 1, "smooth_length": 0.0},  # no smoothing there: one pass's noise
               "seam_radius": 0.03, "band_pull": False,  # is not the last pass's (stereo_ripple.md)
               "deform_options": {"outward_ties": None}}

#: the first pass of sessions 11-12, over :data:`REREAD_PASS` (the band pulled, three silhouette fits, the lips tied):
#: for comparing
REREAD_PASS_FULL = {"silhouette_options": {}, "band_pull": True, "deform_options": {}}


#: whether :func:`run` re-reads the depth of the CPs clicked in one photograph from a first pass of the photo stages
#: (``cp_reread=None``: with the silhouette fit or the stereo stage); see :func:`_reread_depths`.  On: measured
#: better in mean and p95 on the tuning (0.954 / 3.30 -> 0.941 / 3.18 mm) and evaluation captures (1.030 / 3.31 ->
#: 1.001 / 3.27 mm, 12/12 valid) of ``benchmarks/bench_accuracy_raw.py`` (benchmarks/results/one_view2.md); it
#: costs a transform, a silhouette fit and one stereo search more where a CP is clicked in one photograph
#: (about 0.4-0.5 s of CPU on those captures), nothing where none is (the demo)
CP_REREAD_DEFAULT = True


def _reread_depths(case, T, tri, cp, placed: _Placed, ref: _Refined, part, opts):
    """``reread``: the one-view CPs moved along their click's ray to where a first pass of the photo stages puts them.

    Not in the paper (issue 11: the depth of a CP clicked in one photograph is the template's guess,
    bounded by the visual hull).  A first pass (:func:`_first_pass`) runs the deformation, the silhouette
    fit and the stereo refinement with those CPs' vertices free: the photographs' contours and the
    patches matched round a CP move its vertex with its neighbours.  Each CP then goes to the depth of
    its moved vertex along its ray, ``lam' = d . (X' - C)``, no nearer than the ray's first hit of the
    hull (which contains the person); the normal pass runs from there.  The lateral part of the move is
    dropped: the click fixes it.  A CP on the mask's border (a seam CP) is held by both stages: it moves
    along its ray by the first pass's moves of the mask round it instead (``REREAD_PASS["seam_radius"]``,
    :func:`_moves_near`: where the photographs moved the template's surface near the CP, the CP, placed
    from the same template, is taken to be off by as much).  Returns the CPs ``(c, 3)`` and the report block.
    """
    one = _one_view(case, T, tri)
    if len(one) == 0:
        return cp, {"enabled": True, "moved": {}}
    got = None
    if part is not None:
        try:
            got = _first_pass(case, T, cp, placed, ref, part, one, **opts)
        except (submesh.PartError, SurgeryError, MeshError):
            got = None
    if got is None:
        try:
            got = _first_pass(case, T, cp, placed, ref, None, one, **opts)
        except (SurgeryError, MeshError) as e:  # the CPs stay as placed; the surgery itself decides
            return cp, {"enabled": True, "moved": {}, "note": f"first pass failed: {type(e).__name__}: {e}"}
    TV0, TV = got
    names = [T.cp_names[i] for i in one]
    O, D, _ = click_rays(case.cameras, _kept_clicks(case, tri), names, tuple(sorted(case.points_2d)))
    entry, _ = hull_intervals(ray_mesh_hits(O, D, case.body.V, case.body.F))
    X = TV[T.cp_vertex[one]]
    r = REREAD_PASS.get("seam_radius", 0.0)
    seam = np.flatnonzero(np.asarray(T.cp_external)[one])
    if r > 0 and len(seam):  # held on the border: the moves round them, along their rays
        X = np.array(X, copy=True)
        X[seam] = cp[one[seam]] + _moves_near(TV0, TV - TV0, cp[one[seam]], D[seam], r)[:, None] * D[seam]
    lam = depth_from_surface(O, D, X, entry)
    out = np.array(cp, dtype=float, copy=True)
    out[one] = O + lam[:, None] * D
    moves = np.einsum("ij,ij->i", out[one] - cp[one], D)
    return out, {"enabled": True, "moved": {n: round(1e3 * float(m), 3) for n, m in zip(names, moves) if abs(m) > 1e-6}}


def reread_cps(case):
    """``(tri, cp, cp_reread, report)``: :func:`run`'s stages up to ``reread`` with its defaults (the default
    deformer, seam pull, silhouette fit and stereo), for looking at the re-read of the one-view CPs' depths
    alone (:func:`_reread_depths`; ``cp`` before, ``cp_reread`` after, template CP order)."""
    T = case.template
    tri, cp = _triangulate(case)
    placed = _place(T, cp, case.up)
    ref = _refine(case.body, cp, placed, max_levels=3, scheme=REFINE_SCHEME)
    part, _ = _head_part(ref, cp, placed.up)
    loose = _with_looseness(case, cp, placed, None, _photo_reader())[0] if HULL_LOOSENESS_DEFAULT else None
    opts = dict(seam="pull", seam_radius=0.75, deform="pyramids_hull", deform_options=loose, silhouette=True,
                silhouette_options=None, stereo=True, stereo_options=None, photos=None)
    cp2, rep = _reread_depths(case, T, tri, cp, placed, ref, part, opts)
    return tri, cp, cp2, rep


def _moves_near(V, M, P, D, radius) -> np.ndarray:
    """(k,) the moves ``M`` (n, 3) of the vertices ``V`` within ``radius`` of each point ``P`` (k, 3), along ``D`` (k, 3).

    Each point's value is the mean of ``M . d`` over the vertices that moved, weighted by how far they moved; 0 if none did.
    """
    out = np.zeros(len(P))
    tree = cKDTree(V)
    for k, idx in enumerate(tree.query_ball_point(P, radius)):  # k: a few seam CPs
        m = M[np.asarray(idx, np.int64)]
        w = np.linalg.norm(m, axis=1)
        if (w > 1e-5).any():
            out[k] = float(np.sum(w * (m @ D[k])) / w.sum())
    return out


def _with_positions(tri: Triangulation, T, cp) -> Triangulation:
    """``tri`` with its CPs' positions taken from ``cp`` (``(c, 3)``, template CP order; the other fields as they were)."""
    row = {n: i for i, n in enumerate(T.cp_names)}
    return dataclasses.replace(tri, X=np.array([cp[row[n]] for n in tri.names]).reshape(-1, 3))


def _deformation(placed: _Placed, ref: _Refined, cp_final, B_dst, bases_dst, deform, deform_options,
                 residual=None) -> Deformation:
    """The map of ``transform`` as a :class:`Deformation` (same deformer, same options)."""
    hull = (ref.hull_V, ref.F, ref.head1) if deform == "pyramids_hull" else None  # as in ``_transform``
    tps_points = ((np.vstack([placed.tcp, placed.B_src]), np.vstack([cp_final, B_dst])) if deform == "tps" else None)
    sim = pyramids.similarity_from_points(placed.tcp, cp_final)
    return Deformation(deform, placed.B_src, placed.bases_src, B_dst, bases_dst, sim, dict(deform_options or {}),
                       hull, tps_points, residual)


def _template_vertex(n_body, n_template, n_vertices, F, cp_vertex) -> np.ndarray:
    """``(n,)`` template vertex of each vertex kept by ``compact`` (-1: not from the template).

    The vertices before ``compact`` are the refined body's ``n_body``, the template's ``n_template``
    (``adapt`` and ``repair`` keep the indexing), then those hole refinement added; ``compact``
    keeps the vertices a face or a CP uses, in order.
    """
    tv = np.full(n_vertices, -1, np.int64)
    tv[n_body:n_body + n_template] = np.arange(n_template)
    used = np.zeros(n_vertices, bool)
    used[np.asarray(F).ravel()] = True
    used[cp_vertex] = True
    return tv[used]


#: ``cut``: the body's shore moved along the body onto the pyramids' sides by at most this many of its edges
#: (:func:`facelift.surgery.cut.straighten_shore`); 0 (default): as the paper cuts it.  0.4 shortens the shore's
#: teeth (tortuosity 1.18-1.30 -> 1.15-1.25 on the tuning captures) but did not lower the error (tuning -0.004 mm,
#: evaluation +0.01 mm median; benchmarks/results/fill.md); 1.0 let the shores overlap (a bridge failed on t101)
SHORE_STRAIGHTEN = 0.0


#: ``cut``: keep the body that lies more than this (metres) in front of the face, inside the pyramids (a hand
#: touching the face: :func:`facelift.surgery.cut.faces_in_front`), and the island it leaves, its cut closed
#: (:func:`facelift.surgery.cut.keep_parts_in_front`); 0: the paper's cut, everything in the pyramids goes
#: (the trial's hand at the chin: measured and warned of,
#: ``report.json`` ``removed_with_face``).  Measured (benchmarks/results/part.md): no change on captures without
#: such a part (nothing removed lies that far in front), the hand kept on c33/c36 and both valid
KEEP_IN_FRONT = 0.06


def _cut(T, placed: _Placed, ref: _Refined, cp_final, TV_new, B_dst, bases_dst, *, b_keep=None,
         keep_in_front=None) -> _Cut:
    """``cut``: body faces inside the person's pyramids out, the mask in, its inner pockets capped (paper III-B).

    ``b_keep``: :func:`facelift.surgery.cut.body_cut`'s kept faces if already known (the silhouette stage's; copied).
    ``keep_in_front``: :data:`KEEP_IN_FRONT` unless given (0: the paper's cut, ``--deform pyramids``).
    """
    keep_front = KEEP_IN_FRONT if keep_in_front is None else keep_in_front
    V1, F1, head1 = ref.V, ref.F, ref.head1
    if b_keep is None:
        _, b_keep = cut_mod.body_cut(V1, F1, head1, B_dst, bases_dst)
    else:
        b_keep = np.array(b_keep, dtype=bool, copy=True)
    # the body faces under the snapped external CPs go too: the CPs become
    # the bridges' apexes and must not sit on a surviving body face
    _, under, _ = cut_mod.closest_points(cp_final[T.cp_external], V1, F1, face_mask=head1)
    b_keep[under] = False
    # and the body faces under the mask's edge (where the surface runs along the pyramids' rays) or through it,
    # the faces just below the guillotine plane included (by the jaw the mask's edge reaches it)
    F_mask0 = T.mesh.F[placed.t_keep]
    query = cut_mod.MaskQuery(V1, TV_new, F_mask0)  # the mask's closest points to the body's vertices, asked once each
    b_keep &= ~cut_mod.body_at_mask_edge(V1, F1, head1, b_keep, TV_new, F_mask0, 2.0 * placed.target_edge,
                                         contacts=T.cp_vertex[T.cp_external], query=query)
    # the cut acts on the body component the head is on; any other component
    # (a separate prop, a detached part) is carried through untouched
    on_head = _head_component(F1, len(V1), head1)
    front = island = None
    if keep_front:  # a part far in front of the face (a hand touching it) stays: its faces restored
        front = cut_mod.faces_in_front(V1, F1, head1 & ~b_keep, TV_new, F_mask0, depth=keep_front, query=query)
        b_keep |= front
    before = b_keep[on_head].copy()
    b_keep[on_head] = cut_mod.regularize_region(F1[on_head], b_keep[on_head])
    if keep_front:  # and the island it is (its contact went with the face), if it reaches that far in front
        Fh = F1[on_head]
        front = front[on_head] | cut_mod.faces_in_front(V1, Fh, before & ~b_keep[on_head], TV_new, F_mask0,
                                                        depth=keep_front, query=query)
        if front.any():
            regular = b_keep[on_head].copy()
            b_keep[on_head] = cut_mod.keep_parts_in_front(Fh, before, regular, front)
            island = np.zeros(len(F1), bool)
            island[np.flatnonzero(on_head)[b_keep[on_head] & ~regular]] = True
    b_keep[~on_head] = True
    if SHORE_STRAIGHTEN:  # the body's shore along the body onto the pyramids' sides (its teeth shortened)
        V1, _ = cut_mod.straighten_shore(V1, F1, b_keep, B_dst, cp_final[T.external_loop()], max_move=SHORE_STRAIGHTEN)
    n1 = len(V1)
    V = np.vstack([V1, TV_new])
    F_body = F1[b_keep]
    F_mask = T.mesh.F[placed.t_keep]
    caps = _cap_inner_holes(TV_new, F_mask, T.cp_vertex[T.cp_external])
    F_mask = np.vstack([F_mask, caps]) + n1
    F = np.vstack([F_body, F_mask])
    # pocket caps belong to the mask
    face_side = np.concatenate([np.full(len(F_body), FaceKind.BODY, np.int8), np.full(len(F_mask), FaceKind.MASK, np.int8)])
    if keep_front and island is not None and island.any():
        # the kept island's holes closed here (the bridges and the fill expect one body shore, the face's); its caps
        # count as body faces (they close the body's own part)
        _, F_isl, filled = holes.fill_holes(V1, F1[island])
        F = np.vstack([F_body, F_isl[filled], F_mask])
        face_side = np.concatenate([np.full(len(F_body) + int(filled.sum()), FaceKind.BODY, np.int8),
                                    np.full(len(F_mask), FaceKind.MASK, np.int8)])
    cp_vertex = T.cp_vertex + n1
    V[cp_vertex] = cp_final  # exact: pyramid corners map to the CPs themselves
    n_isl = int(island.sum()) if island is not None else 0
    parts = count_components(F1[island], len(V1)) if n_isl else 0
    return _Cut(V, F, face_side, cp_vertex, cp_vertex[T.external_loop()], b_keep, n_isl,
                int(len(F) - len(F_body) - len(F_mask)), int(parts), verdict_mod.removed_region(F1, ~b_keep))


def _bridge(V, F, face_side, ext_loop):
    """``bridge``: CPs joined to the shore they are not on (paper III-C, Fig. 4).

    Returns ``F``, ``face_side`` (bridges last, ``FaceKind.BRIDGE``), the CP
    status block of the report and the number of bridge triangles.
    """
    F, face_side, _ = bridge_mod.attach_cps(V, F, face_side, ext_loop)
    F_br, cp_status = bridge_mod.bridge(V, F, face_side, ext_loop)
    cp_status = {k: (np.asarray(v).tolist()) for k, v in cp_status.items()}
    F = np.vstack([F, F_br])
    face_side = np.concatenate([face_side, np.full(len(F_br), FaceKind.BRIDGE, np.int8)])
    return F, face_side, cp_status, len(F_br)


#: :func:`facelift.surgery.holes.adapt_shores`' options in ``adapt``: the mask shore meets the body halfway (the
#: paper: all the way, ``step_share=1``, blended over ``falloff=4`` shore edges), over 2 shore edges; chosen on the
#: tuning captures (benchmarks/results/fill.md): the full move dragged the mask's border band out onto the hull
ADAPT_OPTIONS = {"step_share": 0.5, "falloff": 2.0}
#: :func:`facelift.surgery.holes.evidence_share`'s options in ``adapt``: where the hull's looseness was read near a
#: mask-shore vertex (:func:`_looseness_skin`), its share of the step puts the meeting point at that skin (the
#: halfway share elsewhere); ``None``: the halfway share everywhere.  Chosen on the tuning captures t101-t104 and
#: four synth captures (benchmarks/results/seam4.md): kernel widths 6-20 mm all gained, 10-15 mm most (10 mm: the
#: narrower of the two, equal on those eight, the demo unchanged; 15 mm lost 0.05 mm of its p95)
ADAPT_EVIDENCE = {"sigma": 0.010, "reach": 0.02}


def _adapt(V, F, face_side, ext_loop, cp_vertex, *, weight="equilateral", paper: bool = False, skin=None,
           fill_out=None):
    """``adapt``: mask-shore vertices towards the body shore (paper III-C, :data:`ADAPT_OPTIONS`; ``paper``: the
    paper's full move, :func:`facelift.surgery.holes.adapt_shores`' defaults; ``skin``: measured true-skin points,
    used with :data:`ADAPT_EVIDENCE`; ``fill_out``: its fill guard's patches, for ``fill``); ``V, F, face_side,
    cp_vertex`` renumbered."""
    extra = {} if paper or ADAPT_EVIDENCE is None or skin is None else {"skin": skin, "evidence": ADAPT_EVIDENCE}
    V, F_new, vmap, _moved = holes.adapt_shores(V, F, face_side, ext_loop, fill_weight=weight, fill_out=fill_out,
                                                **({} if paper else ADAPT_OPTIONS), **extra)
    return V, F_new, face_side[holes.surviving_faces(F, vmap)], vmap[cp_vertex]


def _fill(V, F, face_side, *, weight, refine, known=None):
    """``fill``: every hole triangulated without new vertices (paper III-C); ``V, F`` and ``(m,) face_kind``.

    ``known``: ``adapt``'s fill guard's patches of these holes (:func:`facelift.surgery.holes.fill_holes`), if any:
    used when they hold (:func:`facelift.surgery.holes.guard_patches_hold`; then none is folded, nothing to unfold).
    """
    guarded = holes.guard_patches_hold(known, V, F, weight=weight, refine=refine)
    V, F2, filled = holes.fill_holes(V, F, weight=weight, refine=refine, known=known if guarded else None)
    if not guarded:  # patch faces folded onto a neighbour: the quad's other diagonal
        F2, _ = holes.unfold_patches(V, F2, filled)
    # fill_holes keeps F's faces, in order, and flags the faces it adds (or refines)
    face_kind = np.full(len(F2), FaceKind.FILL, np.int8)
    face_kind[~filled] = face_side[: int((~filled).sum())]
    return V, F2, face_kind


def _repair(V, F, face_kind, cp_vertex, cp_names, *, weight, check_intersections):
    """``repair``: the mask's folds relaxed, intersecting faces cut out and re-filled, stray CPs put back.

    Returns ``V, F, face_kind`` and the report's ``mask_repair`` block.
    Nothing is done without ``check_intersections``.
    """
    if not check_intersections:
        F, n_flat = holes.flip_flat_fills(V, F, face_kind)
        return V, F, face_kind, {"untangled_vertices": 0, "tangled_pairs_left": 0, "mask_faces_removed": 0,
                                 "flat_fills_flipped": n_flat}
    # where the reshaped mask folds onto itself its vertices are relaxed; its faces are cut
    # out (and the hole filled) only where that is not enough, and the report says where
    pairs = holes.sewn_pairs(V, F, face_kind)  # looked for once: the mask's own among them (issue 12)
    V, n_moved, n_left = holes.untangle_mask(V, F, face_kind, cp_vertex, pairs=pairs)
    F_rep, kind_rep, left = holes.repair_intersections(V, F, face_kind, weight=weight,
                                                       protect_kinds=(FaceKind.BODY, FaceKind.MASK),
                                                       pairs=pairs if n_moved == 0 else None)  # nothing moved
    if left:  # the patches alone cannot be made clean: the mask's edge may be cut back too
        F_rep, kind_rep, left = holes.repair_intersections(V, F_rep, kind_rep, weight=weight)
    mask_repair = {"untangled_vertices": n_moved, "tangled_pairs_left": n_left,
                   **removed_mask_faces(V, F, face_kind, F_rep)}
    # a CP whose faces were all cut out goes back on the surface (hole filling adds no vertex)
    V, F_rep, kind_rep, reattached = holes.reattach_vertices(V, F_rep, kind_rep, cp_vertex)
    mask_repair["cps_reattached"] = {cp_names[int(np.flatnonzero(cp_vertex == v)[0])]: round(d * 1000, 3)
                                     for v, d in reattached.items()}
    F_rep, mask_repair["flat_fills_flipped"] = holes.flip_flat_fills(V, F_rep, kind_rep)  # needles of collinear shores
    return V, F_rep, kind_rep, mask_repair


def _compact(V, F, cp_vertex, *, kept: bool = False):
    """``compact``: the vertices no face uses dropped (the CPs' kept); the mesh and the renumbered CPs
    (``kept``: and, third, each new vertex's index before)."""
    used = np.zeros(len(V), bool)
    used[F.ravel()] = True
    used[cp_vertex] = True
    remap = np.cumsum(used) - 1
    Vc, Fc = V[used], remap[F]
    Vc.setflags(write=False)  # fresh arrays, frozen: the mesh holds them instead of copies (issue 12)
    Fc.setflags(write=False)
    out = Mesh(Vc, Fc), remap[cp_vertex]
    return (*out, np.flatnonzero(used)) if kept else out


#: the head part (:func:`_head_part`) reaches this many head heights (along up) below the head's lowest point
PART_MARGIN = 0.3
#: the head part is used only when it holds at most this share of the refined body's faces
PART_MAX_SHARE = 0.8


def _part_height(ref: _Refined, cp, up) -> float:
    """The height along ``up`` above which :func:`_head_part` takes the faces: the head's lowest point less a margin."""
    hv = (ref.V @ up if ref.heights is None else ref.heights)[ref.F[ref.head1]]
    low = min(float(hv.min()), float((cp @ up).min()))
    return low - PART_MARGIN * (float(hv.max()) - low)


def _input_pairs(body, up, height, check_intersections):
    """The input's folded and self-intersecting pairs with a face above ``height`` (:func:`facelift.surgery.verdict.input_pairs`)."""
    return verdict_mod.input_pairs(body, submesh.faces_above(body.V, body.F, up, height),
                                   check_intersections=check_intersections)


def _head_part(ref: _Refined, cp, up):
    """The part of the refined body the stages after ``refine`` work on: ``(part, reason)``, part None if none.

    Every face with a vertex above the head's lowest point (its faces' and the CPs'), lowered by
    :data:`PART_MARGIN` head heights, cut out and closed by lids
    (:func:`facelift.geometry.submesh.extract`): the stages reach the face, the hole
    round it and the patches' neighbours, a few centimetres at most, and the rim is
    that far below (issue 12: the cost follows the head, not the body).
    """
    height = _part_height(ref, cp, up)
    region = submesh.faces_above(ref.V, ref.F, up, height, h=ref.heights) | ref.head1
    if region.sum() > PART_MAX_SHARE * len(ref.F):
        return None, "the head is most of the body"
    try:
        return dataclasses.replace(submesh.extract(ref.V, ref.F, region), height=height), None
    except submesh.PartError as e:
        return None, str(e)


def _on_part(ref: _Refined, part) -> _Refined:
    """``ref`` as the stages see it on ``part``: its vertices and faces, lids included (no head face)."""
    head1 = np.concatenate([ref.head1[part.faces], np.zeros(part.n_lid_faces, bool)])
    return dataclasses.replace(ref, V=part.V, F=part.F, head1=head1, V_hull=None, heights=None)


def _to_whole(ref: _Refined, part, work: _Refined) -> _Refined:
    """The whole refined body with the part's (seam-pulled) positions: what :class:`Deformation` keeps."""
    if part is None:
        return work
    if work.V_hull is None:
        return ref
    V = np.array(ref.V, copy=True)
    V[part.vertices] = work.V[:len(part.vertices)]
    return dataclasses.replace(ref, V=V, V_hull=ref.V, heights=None)


def _splice(part, ref: _Refined, V, F, face_kind, cp_vertex):
    """The part's result back in the whole body (:func:`facelift.geometry.submesh.splice`): ``V, F, face_kind, cp_vertex``."""
    if part is None:
        return V, F, face_kind, cp_vertex
    V2, F2, take = submesh.splice(part, ref.V, ref.F, V, F)
    kinds = np.concatenate([face_kind, np.full(ref.F.shape[0] - len(part.faces), FaceKind.BODY, np.int8)])[take]
    return V2, F2, kinds, part.to_whole(cp_vertex, len(part.V))


#: ``cp_status`` entries that are vertex indices (-1: none)
_STATUS_VERTICES = ("cp", "mask_edge", "body_edge")


def _surgery(case, T, cp, placed: _Placed, ref: _Refined, part, timer, *, seam, seam_radius, deform, deform_options,
             hole_weight, refine_holes, check_intersections, silhouette, silhouette_options, stereo=False,
             stereo_options=None, photos=None, seam_sigma=None) -> dict:
    """Stages ``snap`` to ``repair`` on ``part`` of the refined body (or on all of it: ``part=None``), spliced back."""
    work = ref if part is None else _on_part(ref, part)
    with timer.stage("snap"):
        cp_final, work = _snap(T, cp, work, seam=seam, seam_radius=seam_radius, sigma=seam_sigma)
        work = _band_pull(T, cp_final, work, deform, deform_options)
        ref_w = _to_whole(ref, part, work)
    with timer.stage("transform"):
        TV_new, B_dst, bases_dst, residual = _transform(T, placed, work, cp_final, deform, deform_options)
        deformation = _deformation(placed, ref_w, cp_final, B_dst, bases_dst, deform, deform_options, residual)
    sil_report = b_keep = None
    read_photo = _photo_reader(photos)  # the photographs, read once for the silhouette fit and the stereo refinement
    if silhouette:
        with timer.stage("silhouette"):  # the body faces the cut keeps: drawn here, reused by ``cut``
            b_keep = cut_mod.body_cut(work.V, work.F, work.head1, B_dst, bases_dst)[1]
            TV_new, (t_used, D_sil), sil_report = _silhouette(case, T, placed, work, TV_new, B_dst, bases_dst,
                                                              options=silhouette_options, b_keep=b_keep,
                                                              read_photo=read_photo)
            deformation = _follow(deformation, T, t_used, D_sil)  # warp() follows the mask-wide moves
    st_report = None
    if stereo:
        with timer.stage("stereo"):
            TV_new, (t_used, D_st), st_report = _stereo(
                case, T, placed, work, TV_new, B_dst, bases_dst, options=stereo_options, b_keep=b_keep,
                read_photo=read_photo, exclude=(sil_report or {}).get("photos_stray", ()),
                release=_stereo_free(case, T))
            deformation = _follow(deformation, T, t_used, D_st)
    with timer.stage("cut"):
        cut = _cut(T, placed, work, cp_final, TV_new, B_dst, bases_dst, b_keep=b_keep,
                   keep_in_front=0.0 if deform == "pyramids" else None)  # the paper's cut for the paper's deformer
        # what the cut removed, measured against the new face: a hand or a prop touching it goes too
        removed = verdict_mod.removed_part(work.V, work.F, cut.b_keep, cut.V, cut.F[cut.face_side == FaceKind.MASK])
        removed.update(kept_in_front_faces=cut.kept_in_front, kept_in_front_cap_faces=cut.kept_in_front_caps,
                       kept_in_front_parts=cut.kept_in_front_parts, kept_in_front_m=float(0.0 if deform == "pyramids" else KEEP_IN_FRONT))
    with timer.stage("bridge"):
        F, face_side, cp_status, n_bridges = _bridge(cut.V, cut.F, cut.face_side, cut.ext_loop)
    with timer.stage("adapt"):
        skin = _shore_evidence(case.body, work, (deform_options or {}).get("looseness")) if ADAPT_EVIDENCE else None
        guard_fill = {}  # the fill guard's patches of the holes left, made once (issue 12)
        V, F, face_side, cp_vertex = _adapt(cut.V, F, face_side, cut.ext_loop, cut.cp_vertex, weight=hole_weight,
                                            paper=deform == "pyramids", skin=skin, fill_out=guard_fill)
    with timer.stage("fill"):
        V, F, face_kind = _fill(V, F, face_side, weight=hole_weight, refine=refine_holes, known=guard_fill)
    with timer.stage("repair"):
        V, F, face_kind, mask_repair = _repair(V, F, face_kind, cp_vertex, T.cp_names, weight=hole_weight,
                                               check_intersections=check_intersections)
    with timer.stage("compact"):
        V, F, face_kind, cp_vertex = _splice(part, ref_w, V, F, face_kind, cp_vertex)
        if part is not None:  # the report's vertex indices, as on the whole body (before ``compact``)
            for k in _STATUS_VERTICES:
                a = np.asarray(cp_status[k], np.int64)
                cp_status[k] = np.where(a >= 0, part.to_whole(np.maximum(a, 0), len(part.V)), -1).tolist()
    return dict(part=part, cp_final=cp_final, ref=ref_w, B_dst=B_dst, deformation=deformation, cut=cut, cp_status=cp_status,
                n_bridges=n_bridges, V=V, F=F, face_kind=face_kind, cp_vertex=cp_vertex, mask_repair=mask_repair,
                silhouette=sil_report, stereo=st_report, removed=removed)


def _timed(f, *args):
    """``(f(*args), seconds)``."""
    t0 = time.perf_counter()
    out = f(*args)
    return out, time.perf_counter() - t0


def _checks(body, mesh, face_kind, cp_vertex, cp_final, *, check_intersections, full=False, body_facts=None,
            body_pairs=None, vertex_source=None, up=None, cut_removed=None) -> dict:
    """``checks``: :func:`~facelift.surgery.verdict.verdict` (incremental unless ``full``), and a warning for defects kept from the input."""
    checks = verdict(body, mesh, face_kind, cp_vertex, cp_final, check_intersections=check_intersections, full=full,
                     body_facts=body_facts, body_pairs=body_pairs, vertex_source=vertex_source, up=up,
                     cut_removed=cut_removed)
    n_near = int(checks.get("self_intersections_inherited_near_face") or 0)
    if checks.get("self_intersections_inherited"):
        far = checks["self_intersections_inherited"] - n_near
        warnings.warn(f"body: the input mesh has {checks['self_intersections_input']} self-intersecting triangle "
                      f"pairs; {checks['self_intersections_inherited']} of them are still in the result"
                      + (f", all farther than {checks['near_face_m'] * 100:g} cm from the face" if not n_near else
                         f" ({far} farther than {checks['near_face_m'] * 100:g} cm from the face)"))
    if n_near:  # the input's own, unchanged: valid, but told where and what to do
        lo, hi = checks["self_intersections_inherited_near_face_cm"]
        warnings.warn(f"body: {n_near} of the input body's own self-intersecting face pairs, unchanged by the surgery, "
                      f"cross {lo:g}-{hi:g} cm from the face ({', '.join(checks['self_intersections_inherited_near_face_where'])}); "
                      "the result keeps them as the input has them: to be rid of them, repair the body there (e.g. "
                      "re-mesh the hull with smoothing) and run again (report.json checks.self_intersections_inherited_near_face_at)")
    n_fold = int(checks.get("folded_pairs_near_face") or 0)
    if n_fold and not checks.get("folded_pairs_fail"):  # counted, not failing (verdict.FOLDS_FAIL): told, not silent
        warnings.warn(f"result: {n_fold} folded face pair{'s' if n_fold > 1 else ''} (a crease) within "
                      f"{checks['near_face_m'] * 100:g} cm of the face; the result stays valid "
                      f"(report.json checks.folded_pairs_at, metres)")
    return checks


def _report(case, tri, deform, seam, placed: _Placed, ref: _Refined, cut: _Cut, B_dst, *, n_bridges, mask_repair,
            face_kind, cp_status, timings, checks) -> dict:
    """The JSON-able report of a run (:attr:`Result.report`)."""
    body = case.body
    kinds, counts = np.unique(face_kind, return_counts=True)
    inv = {v: k for k, v in FACE_KIND.items()}
    return {
        "facelift_report": 1,
        "case": str(case.path),
        "units": case.units,
        "lengths": "m",  # the report's lengths and positions, whatever the case's units (result.ply is in those)
        "template": case.template.name,
        "inputs": {
            "body": {"path": str(case.body_path), "vertices": body.n_vertices, "faces": body.n_faces},
            "cameras": sorted(case.cameras),
            "clicks": {v: len(c) for v, c in case.points_2d.items()},
            "points_3d": sorted(case.points_3d),
        },
        "triangulation": {"views": list(tri.views), "cps": tri.table(), "warnings": list(tri.warnings)},
        "deform": deform,
        "seam": seam,
        "place": {"scale": float(placed.scale), "up": placed.up.tolist(), "target_edge_m": float(placed.target_edge),
                  "barycenter": B_dst.tolist()},
        "counts": {
            "body_head_faces": int(ref.head.sum()),
            "refined_vertices": int(len(ref.V)), "refined_faces": int(len(ref.F)),
            "refined_head_faces": int(ref.head1.sum()),
            "subdivision": ref.refined.summary(),
            "mask_repair": mask_repair,
            "head_slivers_repaired": ref.slivers,
            "template_mask_vertices": int(placed.t_inside.sum()), "template_mask_faces": int(placed.t_keep.sum()),
            "body_faces_cut": int((~cut.b_keep).sum()),
            "bridges": int(n_bridges),
            "faces_by_kind": {inv.get(int(k), str(k)): int(c) for k, c in zip(kinds, counts)},
        },
        "cp_sources": cp_sources(case, tri),
        "cp_status": cp_status,
        "timings_s": timings,
        "checks": checks,
    }


#: whether :func:`run` computes the input's facts for the incremental checks in a thread beside the stages:
#: True (default), False (in the checks stage), or ``"auto"`` (by the machine's load: :func:`_facts_beside`)
FACTS_BESIDE: bool | str = True
#: with ``FACTS_BESIDE = "auto"``, the facts are computed in the checks stage at a load average of at least this many per core
FACTS_INLINE_LOAD = 3.0


def _facts_beside() -> bool:
    """:data:`FACTS_BESIDE`; ``"auto"``: in a thread unless the load average is :data:`FACTS_INLINE_LOAD` per core or more.

    Measured (``benchmarks/results/speed.md``, sixth pass), fresh processes: at load 6-8 on 2 cores the
    thread takes its CPU from the stages and adds contention, and inline was faster (1.14M triangles:
    surgery 10.7-13.2 s wall inline, 12.5-14.4 s in the thread; the demo 2.0-2.8 against 2.2-3.2 s); in
    the bench a few minutes later (load 7.2 falling to 4.1) the thread was faster (1.14M: 5.8 s with it,
    7.1 s inline, where the checks stage took 3.6 s computing the facts).  Too noisy to switch by load
    by default; on an idle machine the thread runs on the other core.  The results are the same either
    way (the facts depend on the body alone).
    """
    if FACTS_BESIDE != "auto":
        return bool(FACTS_BESIDE)
    import os

    cores = os.cpu_count() or 1
    try:
        load = os.getloadavg()[0]
    except (OSError, AttributeError):  # no load average (Windows)
        return True
    return load < FACTS_INLINE_LOAD * cores


def run(case, *, deform: str = "pyramids_hull", deform_options: dict | None = None, hole_weight: str = "equilateral",
        refine_holes: bool = False, max_subdivision_levels: int = 3, check_intersections: bool = True,
        progress=None, seam: str | None = None, seam_radius: float = 0.75, full_checks: bool = False,
        silhouette: bool | None = None, silhouette_options: dict | None = None, head_part: bool = True,
        stereo: bool | None = None, stereo_options: dict | None = None, cp_depth: bool | None = None,
        cp_depth_options: dict | None = None, cp_reread: bool | None = None, triangulation=None) -> Result:
    """Run the whole face-lift surgery on a case: the stages of this module's docstring, in order.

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
    seam : how the external CPs meet the body: ``"snap"`` (the paper, III-B: the CPs
        onto the body) or ``"pull"`` (the body's seam band onto the measured CPs,
        :func:`facelift.surgery.deform.seam_pull`); default ``None``: ``"snap"`` with
        ``deform="pyramids"`` (so that it stays exactly the paper), ``"pull"`` otherwise
    seam_radius : with ``"pull"``, the band's width in median external-CP spacings
    progress : optional callable ``(stage, "start"|"end", seconds)``
    full_checks : check the whole result and input (default: incremental checks of the changed
        region against the input's facts, :func:`~facelift.surgery.verdict.verdict`)
    silhouette : fit the mask's occluding contours to the photographs' silhouettes after the
        transform (:mod:`facelift.surgery.silhouette`); default ``None``: :data:`SILHOUETTE_DEFAULT` with
        ``deform="pyramids_hull"``, off with the other deformers (``"pyramids"`` stays the paper).
        Photographs it cannot use are skipped with a warning, never an error
    silhouette_options : keywords of :func:`facelift.surgery.silhouette.refine_mask`
    stereo : refine the mask by multi-view photo-consistency after the silhouette fit
        (:mod:`facelift.surgery.stereo`; not in the paper); default ``None``: :data:`STEREO_DEFAULT`
        with ``deform="pyramids_hull"``, off with the other deformers. Photographs without texture,
        one photograph or none: no move, never an error
    stereo_options : keywords of :func:`facelift.surgery.stereo.refine_mask`
    cp_depth : move the CPs clicked in one photograph along their ray from the other photographs
        (:func:`_cp_depth`; not in the paper); default ``None``: :data:`CP_DEPTH_DEFAULT` (off)
    cp_depth_options : keywords of :func:`facelift.surgery.stereo.place_on_rims` (or, with
        ``"ncc": True``, of :func:`facelift.surgery.stereo.refine_cp_depths`)
    cp_reread : re-read the depth of the CPs clicked in one photograph from a first pass of the
        silhouette fit and the stereo refinement with those CPs free (:func:`_reread_depths`; not in the
        paper); default ``None``: :data:`CP_REREAD_DEFAULT` with the silhouette fit or the stereo stage on
    head_part : run the stages after ``refine`` on the head's part of the body only
        (:func:`_head_part`, spliced back at ``compact``; the same result, issue 12);
        ``False``: on the whole body
    triangulation : the :class:`~facelift.surgery.triangulate.Triangulation` that
        :func:`facelift.api.check_case` returned with this very ``case`` (not a copy): used instead of
        triangulating again when its body is not closed and no camera left out here (the same result, one
        triangulation less; issue 12); None: triangulated here
    """
    case_given = case  # (``triangulation`` is this very case's: not a path's, not after a change below)
    if not hasattr(case, "template"):
        case = load_case(case)
    T, body = case.template, case.body
    if seam is None:
        seam = "snap" if deform == "pyramids" else "pull"
    if seam not in deform_mod.SEAMS:
        raise ValueError(f"unknown seam {seam!r} (one of {deform_mod.SEAMS})")
    timer = _Timer(progress)
    t_start = time.perf_counter()
    holes_closed = []
    if not _known_closed(case) and body.n_faces:  # counted closed at load (and the same body since): skipped
        with timer.stage("close"):
            body, holes_closed = close_body(body, check_intersections=check_intersections,
                                            up=case.up if case.up is not None else cameras_up(case.cameras))
        if holes_closed:
            case = dataclasses.replace(case, body=body, body_boundary_edges=0, counted_faces_id=id(body.F))
            n = len(holes_closed)
            warnings.warn(f"body '{case.body_path.name}': {n} hole{'s' if n > 1 else ''} closed by hole filling "
                          f"({_holes_text(holes_closed)}); a visual hull is closed: check the export if "
                          f"{'they were' if n > 1 else 'it was'} not expected")
    facts = pairs = pool = None
    if not full_checks and _facts_beside():
        # the input's facts for the incremental checks depend on the body alone: computed alongside
        # the stages, in one thread (numpy releases the GIL in its array work)
        pool = ThreadPoolExecutor(1, thread_name_prefix="facelift-input-facts")
        facts = pool.submit(_timed, mesh_facts, body.V, body.F)
    case = unswap_pairs(case, case.path.name if getattr(case, "path", None) is not None else "case")
    case, cameras_left_out = consistent_cameras(case)
    if case is not case_given:  # its body's holes closed, a pair swapped back or a camera left out here: again
        triangulation = None
    raw_cams = case.raw.get("cameras") if isinstance(case.raw, dict) else None
    if isinstance(raw_cams, dict):  # left out before (facelift.api.check_case runs the same check)
        cameras_left_out = {**{n: "its clicks disagree with the other cameras' as a whole" for n in raw_cams
                               if n not in case.cameras}, **cameras_left_out}
    sil_on = (SILHOUETTE_DEFAULT and deform == "pyramids_hull") if silhouette is None else bool(silhouette)
    st_on = (STEREO_DEFAULT and deform == "pyramids_hull") if stereo is None else bool(stereo)
    cpd_on = (CP_DEPTH_DEFAULT and st_on) if cp_depth is None else bool(cp_depth)
    cpd_report = {"enabled": False}
    photos = None
    if sil_on or st_on or cpd_on:  # the photographs the silhouette and stereo stages read, decoded beside the first stages
        pool3 = ThreadPoolExecutor(1, thread_name_prefix="facelift-photos")
        photos = _prefetch_photos(case, pool3)
        pool3.shutdown(wait=False)
    try:
        with timer.stage("triangulate"):
            tri, cp = _triangulate(case, triangulation)
            check_baseline(tri)
            if cpd_on:
                cp, cpd_report = _cp_depth(case, T, tri, cp, _photo_reader(photos), cp_depth_options)
        with timer.stage("place"):
            placed = _place(T, cp, case.up)
        with timer.stage("refine"):
            ref = _refine(body, cp, placed, max_levels=max_subdivision_levels, on_part=head_part,
                          scheme="butterfly" if deform == "pyramids" else REFINE_SCHEME)
        part, part_note = (_head_part(ref, cp, placed.up) if head_part else (None, "not asked for"))
        if pool is not None and part is not None:
            # the input's folded and intersecting pairs near the head depend on the body alone: looked for
            # after its facts in the same thread (one thread beside the stages: no third on two cores), the
            # incremental checks filter them to their region (or look again if it is not inside)
            pairs = pool.submit(_timed, _input_pairs, body, placed.up, part.height, check_intersections)
    finally:
        if pool is not None:
            pool.shutdown(wait=False)
    loose_report = {"enabled": False}
    if (deform == "pyramids_hull" and sil_on
            and (deform_options or {}).get("looseness", "photos" if HULL_LOOSENESS_DEFAULT else None) == "photos"):
        with timer.stage("looseness"):  # the hull's looseness on its outline in the photographs
            deform_options, loose_report = _with_looseness(case, cp, placed, deform_options, _photo_reader(photos),
                                                             tri=tri)
    elif isinstance((deform_options or {}).get("looseness"), str):  # "photos" without the photo stages: nothing read
        deform_options = {**deform_options, "looseness": None}
        loose_report["why"] = "the hull's looseness is read in the photographs with the default deformer and the silhouette fit"
    opts = dict(seam=seam, seam_radius=seam_radius, seam_sigma=_seam_sigma(case, tri),
                deform=deform, deform_options=deform_options,
                hole_weight=hole_weight, refine_holes=refine_holes, check_intersections=check_intersections,
                silhouette=sil_on, silhouette_options=silhouette_options,
                stereo=st_on, stereo_options=_reach_options(case, stereo_options), photos=photos)
    reread_on = (CP_REREAD_DEFAULT and (sil_on or st_on)) if cp_reread is None else bool(cp_reread)
    reread_report = {"enabled": False}
    if reread_on:
        with timer.stage("reread"):
            cp, reread_report = _reread_depths(case, T, tri, cp, placed, ref, part, opts)
            tri = _with_positions(tri, T, cp)
    s_ = None
    if part is not None:
        try:
            s_ = _surgery(case, T, cp, placed, ref, part, timer, **opts)
        except (submesh.PartError, SurgeryError, MeshError) as e:  # the whole body decides
            part_note = f"{type(e).__name__}: {e}"
    if s_ is None:
        try:
            s_ = _surgery(case, T, cp, placed, ref, None, timer, **opts)
        except SurgeryError as e:
            hint = coarse_body_hint(body.V, body.F, cp)
            if hint is None:
                raise
            raise SurgeryError(f"{hint} (the surgery stopped: {e})") from None
    cp_final, ref, B_dst, deformation, cut = s_["cp_final"], s_["ref"], s_["B_dst"], s_["deformation"], s_["cut"]
    cp_status, n_bridges, mask_repair = s_["cp_status"], s_["n_bridges"], s_["mask_repair"]
    V, F, face_kind, cp_vertex = s_["V"], s_["F"], s_["face_kind"], s_["cp_vertex"]
    sil_report = s_["silhouette"]
    with timer.stage("compact"):
        template_vertex = _template_vertex(len(ref.V), T.mesh.n_vertices, len(V), F, cp_vertex)
        mesh, cp_vertex, kept_v = _compact(V, F, cp_vertex, kept=True)
        # the result vertices that were the body's (the refined body and the splice keep its numbering first,
        # the stages append theirs): the checks verify each claim and hash only the rest
        vertex_source = np.where(kept_v < body.n_vertices, kept_v, -1)
    with timer.stage("checks"):
        body_facts, t_facts = facts.result() if facts is not None else (None, None)
        body_pairs, t_pairs = pairs.result() if pairs is not None else (None, None)
        checks = _checks(body, mesh, face_kind, cp_vertex, cp_final, check_intersections=check_intersections,
                         full=full_checks, body_facts=body_facts, body_pairs=body_pairs, vertex_source=vertex_source,
                         up=placed.up, cut_removed=cut.removed)
    timings = {**timer.times, "total": time.perf_counter() - t_start}
    if t_facts is not None:
        timings["input_facts_background"] = t_facts  # overlapping the stages, not part of the total
    if t_pairs is not None:
        timings["input_pairs_background"] = t_pairs  # likewise
    report = _report(case, tri, deform, seam, placed, ref, cut, B_dst, n_bridges=n_bridges, mask_repair=mask_repair,
                     face_kind=face_kind, cp_status=cp_status, timings=timings, checks=checks)
    # external CPs the seam pull left snapped (too far off the body: seam_pullable)
    report["silhouette"] = sil_report if sil_report is not None else {"enabled": False}
    report["stereo"] = s_["stereo"] if s_["stereo"] is not None else {"enabled": False}
    report["cp_depth"] = cpd_report
    report["cp_reread"] = reread_report
    report["hull_looseness"] = loose_report
    report["cameras_left_out"] = cameras_left_out
    report["body_holes_closed"] = [{"boundary_edges": h["boundary_edges"], "centre": [float(x) for x in h["centre"]],
                                    "height": h["height"]} for h in holes_closed]
    report["seam_snapped"] = [] if seam == "snap" else [
        T.cp_names[i] for i in np.flatnonzero(T.cp_external) if np.any(cp_final[i] != cp[i])]
    # with "snap" (the paper) every external CP moves onto the body by design: its moves are told, not warned of
    moved = {T.cp_names[i]: float(np.linalg.norm(cp_final[i] - cp[i]) * 1000) for i in np.flatnonzero(T.cp_external)
             if seam == "snap" or T.cp_names[i] in report["seam_snapped"]}
    report["seam_snapped_mm"] = {k: round(v, 2) for k, v in moved.items() if v > 0}
    far = {k: v for k, v in moved.items() if v > SEAM_SNAP_WARN_MM} if seam != "snap" else {}
    if far:  # a measured CP moved onto the body by centimetres: the face there follows the hull, not the photographs
        warnings.warn("seam: " + ", ".join(f"CP '{k}' moved {v:.0f} mm" for k, v in sorted(far.items(), key=lambda kv: -kv[1]))
                      + " onto the body (the visual hull is that loose there; its seam could not be pulled to the CP):"
                      " the face there follows the hull")
    report["removed_with_face"] = rem = s_["removed"]
    if rem["kept_in_front_parts"]:  # each kept part is a component of its own, on purpose (cut where it touched the face)
        checks["expected_components"] = int(checks["expected_components"]) + rem["kept_in_front_parts"]
    if rem["beyond_face"]:  # a part that is not the head's went with the face: told, not silent
        warnings.warn(f"cut: a part in front of the face (a hand or a prop touching it?) was removed with the face: "
                      f"{rem['beyond_face']} vertices more than {rem['beyond_face_m'] * 100:g} cm in front of it, up to "
                      f"{rem['in_front_mm_max']:.0f} mm (around {rem['beyond_face_centre']} m); it is not in the result "
                      "(the cut takes what lies in the face's pyramids): capture without it if it matters "
                      "(report.json removed_with_face)")
    if rem["kept_in_front_faces"]:
        warnings.warn(f"cut: a part in front of the face (a hand or a prop touching it?) was kept, cut off where it "
                      f"touched the face: {rem['kept_in_front_faces']} faces reaching more than {KEEP_IN_FRONT * 100:g} cm "
                      f"in front of it, its cut closed by {rem['kept_in_front_cap_faces']} faces; the result has "
                      f"{rem['kept_in_front_parts']} more component{'s' if rem['kept_in_front_parts'] > 1 else ''} "
                      "(report.json removed_with_face)")
    used = s_["part"]
    report["head_part"] = {"used": used is not None, "note": part_note,
                           "faces": int(len(used.faces)) if used is not None else int(len(ref.F)),
                           "lid_faces": int(used.n_lid_faces) if used is not None else 0,
                           "refine_on_part": bool(ref.on_part)}
    landmarks = {n: int(i) for n, i in zip(T.cp_names, cp_vertex)}
    return Result(mesh=mesh, face_kind=face_kind, landmarks=landmarks, cp_xyz=cp_final, report=report,
                  case=case, triangulation=tri, template_vertex=template_vertex, deformation=deformation)
