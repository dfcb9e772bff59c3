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
from pathlib import Path

import numpy as np

from facelift.errors import SurgeryError, TriangulationError
from facelift.geometry.mesh import Mesh, mean_edge_length

__all__ = ["Result", "run", "triangulate_case", "person_cps", "cp_sources", "FACE_KIND"]

#: face kinds in :attr:`Result.face_kind`
FACE_KIND = {"body": 0, "mask": 1, "bridge": 2, "fill": 3}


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
    from facelift.surgery.holes import triangulate_hole
    from facelift.geometry.mesh import boundary_loops

    loops = boundary_loops(F)
    if len(loops) <= 1:
        return np.zeros((0, 3), np.int64)
    E = V[np.asarray(external_vertices)]
    score = [np.min(np.linalg.norm(V[l][:, None] - E[None], axis=2)) for l in loops]
    outer = int(np.argmin(score))
    caps = [triangulate_hole(V, l) for i, l in enumerate(loops) if i != outer]
    return np.vstack(caps).astype(np.int64)


def triangulate_case(case, *, predictor: str = "rbf"):
    """3D positions of the CPs of ``case`` that have no ``points_3d`` (paper III-A).

    CPs clicked in two photographs or more are triangulated; the others are
    placed through the template fitted to those (and to ``points_3d``): on
    their ray and behind the visual hull (``case.body``) when clicked once,
    predicted when never clicked (:func:`facelift.surgery.triangulate.place_cps`).
    Rows in template CP order; ``source`` and ``sigma_mm`` say how each came.
    """
    from facelift.surgery.triangulate import place_cps

    T = case.template
    names = [n for n in T.cp_names if n not in case.points_3d]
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


def run(case, *, deform: str = "pyramids_hull", hole_weight: str = "equilateral", refine_holes: bool = False,
        max_subdivision_levels: int = 3, check_intersections: bool = True, progress=None) -> Result:
    """Run the whole face-lift surgery on a case.

    Parameters
    ----------
    case : :class:`facelift.io.case.Case` or a path to a case file
    deform : how the mask is reshaped: ``"pyramids_hull"`` (default: the
        paper's pyramids, then no part of the face left outside the visual
        hull, :func:`facelift.surgery.deform.pyramids_hull_warp`), ``"pyramids"``
        (exactly the paper, III-B), or the alternatives ``"tps"`` and
        ``"nricp"`` of :mod:`facelift.surgery.deform`, all run through the same surgery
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
    from facelift.geometry.checks import mesh_checks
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
        V1, F1, head1, _parent = subdivide.refine_to_edge_length(
            body.V, body.F, head, target_edge, max_levels=max_subdivision_levels)

    with timer.stage("snap"):
        cp_final = surgery.snap_external(cp, T.cp_external, V1, F1, face_mask=head1)

    with timer.stage("transform"):
        B_dst = T.barycenter(cp_final)
        bases_dst = cp_final[T.pyramids]
        t_used = np.unique(T.mesh.F[t_keep])
        TV_new = np.array(T.mesh.V, dtype=float, copy=True)
        if deform == "pyramids":
            TV_new[t_used], inside = deform_mod.pyramid_warp(T.mesh.V[t_used], B_src, bases_src, B_dst, bases_dst)
            if not inside.all():
                raise SurgeryError(f"template '{T.name}': {int((~inside).sum())} mask vertices lie behind the barycenter")
        elif deform == "pyramids_hull":
            local = np.searchsorted(t_used, T.mesh.F[t_keep])
            TV_new[t_used] = deform_mod.pyramids_hull_warp(T.mesh.V[t_used], local, B_src, bases_src, B_dst, bases_dst,
                                                           V1, F1, body_faces=head1)
        elif deform == "tps":
            TV_new[t_used] = deform_mod.tps_warp(T.mesh.V[t_used], np.vstack([tcp, B_src]), np.vstack([cp_final, B_dst]))
        elif deform == "nricp":
            local = np.searchsorted(t_used, T.mesh.F[t_keep])
            TV_new[t_used] = deform_mod.nricp_warp(
                T.mesh.V[t_used], local, np.vstack([tcp, B_src]), np.vstack([cp_final, B_dst]),
                np.searchsorted(t_used, T.cp_vertex), V1, F1[head1])
        else:
            raise ValueError(f"unknown deform {deform!r} (one of {deform_mod.DEFORMERS})")

    with timer.stage("cut"):
        b_inside, b_keep = surgery.body_cut(V1, F1, head1, B_dst, bases_dst)
        # the body faces under the snapped external CPs go too: the CPs become
        # the bridges' apexes and must not sit on a surviving body face
        _, under, _ = surgery.closest_points(cp_final[T.cp_external], V1, F1, face_mask=head1)
        b_keep[under] = False
        b_keep = surgery.regularize_region(F1, b_keep)
        n1 = len(V1)
        V = np.vstack([V1, TV_new])
        F_body = F1[b_keep]
        F_mask = T.mesh.F[t_keep]
        caps = _cap_inner_holes(TV_new, F_mask, T.cp_vertex[T.cp_external])
        F_mask = np.vstack([F_mask, caps]) + n1
        F = np.vstack([F_body, F_mask])
        # pocket caps belong to the mask
        face_side = np.concatenate([np.zeros(len(F_body), np.int8), np.ones(len(F_mask), np.int8)])
        cp_vertex = T.cp_vertex + n1
        V[cp_vertex] = cp_final  # exact: pyramid corners map to the CPs themselves
        ext_loop = cp_vertex[T.external_loop()]

    with timer.stage("bridge"):
        F, face_side, _ = bridge_mod.attach_cps(V, F, face_side, ext_loop)
        F_br, cp_status = bridge_mod.bridge(V, F, face_side, ext_loop)
        cp_status = {k: (np.asarray(v).tolist()) for k, v in cp_status.items()}
        F = np.vstack([F, F_br])
        face_side = np.concatenate([face_side, np.full(len(F_br), 2, np.int8)])

    with timer.stage("adapt"):
        F_before = F
        V, F, vmap, _moved = holes.adapt_shores(V, F, face_side, ext_loop)
        face_side = face_side[holes.surviving_faces(F_before, vmap)]
        cp_vertex = vmap[cp_vertex]

    with timer.stage("fill"):
        V, F2, filled = holes.fill_holes(V, F, weight=hole_weight, refine=refine_holes)
        # fill_holes keeps F's faces, in order, and flags the faces it adds (or refines)
        face_kind = np.full(len(F2), FACE_KIND["fill"], np.int8)
        face_kind[~filled] = face_side[: int((~filled).sum())]
        F = F2

    with timer.stage("repair"):
        if check_intersections:
            F, face_kind, _ = holes.repair_intersections(V, F, face_kind, weight=hole_weight)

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
        checks = mesh_checks(mesh.V, mesh.F, self_intersections=False)
        if check_intersections:
            from facelift.geometry.checks import self_intersections

            pairs = self_intersections(mesh.V, mesh.F)
            inherited = int(np.sum((face_kind[pairs] == FACE_KIND["body"]).all(axis=1))) if len(pairs) else 0
            checks["self_intersections"] = int(len(pairs))
            checks["self_intersections_from_input"] = inherited
            checks["self_intersections_new"] = int(len(pairs)) - inherited
            if inherited:
                warnings.warn(f"body: the input mesh has self-intersecting triangles ({inherited} pairs, "
                              f"left as they are outside the face)")
        from facelift.geometry.mesh import euler_characteristic

        checks["expected_euler_characteristic"] = euler_characteristic(body.F)
        checks["landmarks_valid"] = bool(np.all((cp_vertex >= 0) & (cp_vertex < len(mesh.V)))
                                         and len(np.unique(cp_vertex)) == len(cp_vertex))
        # shore adaptation may move CPs near the shore a little; say how much
        checks["cp_max_shift_mm"] = float(np.linalg.norm(mesh.V[cp_vertex] - cp_final, axis=1).max() * 1000)
        checks["valid"] = bool(
            checks["closed"] and checks["edge_manifold"] and checks["vertex_manifold"] and checks["oriented"]
            and checks["degenerate_faces_area"] == 0
            and (not check_intersections or checks["self_intersections_new"] == 0)
            and checks["euler_characteristic"] == checks["expected_euler_characteristic"]
            and checks["landmarks_valid"])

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
