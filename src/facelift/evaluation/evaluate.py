"""Face accuracy against ground truth (``facelift eval OUTDIR GROUND_TRUTH``).

The true face surface is the template's mask region carried onto the
ground-truth subject through the template's ``source.vertex`` (the true mesh
keeps the MakeHuman topology).  Points sampled uniformly on it, restricted to
those visible from the case's photographs (the part a viewer judges; the
inner cavity pockets are excluded), are measured against the result and
against the input body: point-to-surface distance, mean / p95 / max in mm.
"""

from __future__ import annotations

import json
from pathlib import Path

import igl
import numpy as np

from facelift.errors import InputError
from facelift.geometry.mesh import Mesh, face_areas
from facelift.geometry.units import UNITS
from facelift.io.atomic import atomic_write_json
from facelift.io.case import load_case
from facelift.io.meshes import read_mesh
from facelift.surgery.cut import template_mask
from facelift.viz.render import render
from facelift.viz.figures import heatmap_scale
from facelift.viz.report import error_heatmap_figure, rebuild_report
from facelift.viz.viewer import rebuild_viewer

__all__ = ["true_face_region", "surface_distance", "face_errors", "evaluate_run", "sample_surface"]


def true_face_region(template, gt_vertices: np.ndarray, gt_faces: np.ndarray) -> np.ndarray:
    """(m_gt,) bool: ground-truth faces whose three vertices map to template mask vertices.

    Parameters
    ----------
    template : Template with ``source_vertex`` (indices into the ground-truth mesh)
    gt_vertices : (n_gt, 3), gt_faces : (m_gt, 3) the true mesh (source topology)
    """
    if template.source_vertex is None:
        raise InputError(f"template '{template.name}' has no source.vertex: cannot map it onto ground truth")
    tcp = template.cp_positions()
    inside, _ = template_mask(template.mesh.V, template.mesh.F, template.barycenter(), tcp[template.pyramids])
    src = template.source_vertex[inside]
    if src.max() >= len(gt_vertices):
        raise InputError(f"ground truth has {len(gt_vertices)} vertices, the template maps to index {int(src.max())}")
    in_gt = np.zeros(len(gt_vertices), bool)
    in_gt[src] = True
    return in_gt[gt_faces].all(axis=1)


def sample_surface(V, F, n: int, *, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """``n`` points uniform by area on (V, F): ``(points (n,3), face (n,))`` (deterministic)."""
    rng = np.random.default_rng(seed)
    a = face_areas(V, F)
    f = rng.choice(len(F), size=n, p=a / a.sum())
    r1, r2 = rng.random(n), rng.random(n)
    s = np.sqrt(r1)
    w = np.stack([1 - s, s * (1 - r2), s * r2], axis=1)
    return np.einsum("nk,nkj->nj", w, V[F[f]]), f


def surface_distance(P: np.ndarray, V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """(n,) distance from each point to the triangle mesh (V, F) (libigl AABB tree)."""
    d2, _, _ = igl.point_mesh_squared_distance(np.ascontiguousarray(P, dtype=np.float64),
                                               np.ascontiguousarray(V, dtype=np.float64),
                                               np.ascontiguousarray(F, dtype=np.int64))
    return np.sqrt(np.maximum(d2, 0))


#: :func:`face_errors`' normals are compared where the result lies this close to the truth (times its bounding-box
#: diagonal: about 3 mm on a person)
NORMAL_NEAR = 1.5e-3


def normal_angles(P: np.ndarray, N: np.ndarray, V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """(n,) angle (degrees) between the unit normals ``N`` at ``P`` and the mesh (V, F)'s face normal nearest each point.

    How well a result follows the true surface's *orientation*, not only its
    position: a face that copies a visual hull's voxel steps or flat facets can
    lie within a millimetre of the truth and still look lumpy; its normals are
    tens of degrees off where the distance is small.
    """
    V = np.ascontiguousarray(V, dtype=np.float64)
    F = np.ascontiguousarray(F, dtype=np.int64)
    _, tri, _ = igl.point_mesh_squared_distance(np.ascontiguousarray(P, dtype=np.float64), V, F)
    e1, e2 = V[F[tri, 1]] - V[F[tri, 0]], V[F[tri, 2]] - V[F[tri, 0]]
    n = np.cross(e1, e2)
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
    return np.degrees(np.arccos(np.clip(np.einsum("ij,ij->i", n, N), -1.0, 1.0)))


def _angle_stats(a: np.ndarray) -> dict:
    return {"mean_deg": float(a.mean()), "median_deg": float(np.median(a)), "p95_deg": float(np.percentile(a, 95))}


def visible_from(P: np.ndarray, V, F, cameras, *, tol: float) -> np.ndarray:
    """(n,) bool: points of the surface (V, F) seen by at least one camera (depth test)."""
    vis = np.zeros(len(P), bool)
    for cam in cameras:
        _, depth = render(V, F, cam)
        uv = cam.project(P)
        z = cam.depth(P)
        iu = np.rint(uv[:, 0]).astype(int)
        iv = np.rint(uv[:, 1]).astype(int)
        ok = (iu >= 0) & (iu < cam.width) & (iv >= 0) & (iv < cam.height) & (z > 0)
        d = np.full(len(P), np.inf)
        d[ok] = depth[iv[ok], iu[ok]]
        vis |= ok & (z <= d + tol)
    return vis


def _stats(d_m: np.ndarray) -> dict:
    mm = d_m * 1000.0
    return {"mean_mm": float(mm.mean()), "median_mm": float(np.median(mm)),
            "p95_mm": float(np.percentile(mm, 95)), "max_mm": float(mm.max()), "n": int(len(mm))}


def face_errors(template, gt: Mesh, result: Mesh, body: Mesh, *, cameras=(), n_samples: int = 20000,
                seed: int = 0, region: np.ndarray | None = None) -> dict:
    """Distances from the true face surface to the result and to the input body.

    Returns a JSON-able dict with ``input`` and ``result`` statistics (mm), the
    sample count, and per-GT-vertex errors for heat maps under ``_maps``.
    ``region`` (the :func:`true_face_region` of ``gt``, when the caller has it)
    saves recomputing the template's mask.
    """
    if region is None:
        region = true_face_region(template, gt.V, gt.F)
    Fr = gt.F[region]
    P, f = sample_surface(gt.V, Fr, n_samples, seed=seed)
    used = np.unique(Fr)
    counted = np.ones(len(used), bool)  # the heat map's vertices that belong to the summary's region
    used_visibility = False
    if cameras:
        tol = 1e-3 * gt.bbox_diagonal()  # ~2 mm on a person: depth-buffer tolerance
        vis_all = visible_from(np.vstack([P, gt.V[used]]), gt.V, gt.F, cameras, tol=tol)
        vis, vis_vertex = vis_all[:len(P)], vis_all[len(P):]
        if vis.sum() > 0.2 * len(P):
            P, f = P[vis], f[vis]
            counted = vis_vertex
            used_visibility = True
    d_res = surface_distance(P, result.V, result.F)
    d_in = surface_distance(P, body.V, body.F)
    st_res, st_in = _stats(d_res), _stats(d_in)
    Ng = np.cross(gt.V[Fr[f, 1]] - gt.V[Fr[f, 0]], gt.V[Fr[f, 2]] - gt.V[Fr[f, 0]])
    Ng /= np.maximum(np.linalg.norm(Ng, axis=1, keepdims=True), 1e-300)
    # the normals' error on the samples where the result is near the truth (a point matched to the wrong sheet, e.g.
    # across an open lip, says nothing of its orientation), the input's on the same samples; ``share``: of all samples
    near = d_res < NORMAL_NEAR * gt.bbox_diagonal()
    for st, (V, F) in ((st_res, (result.V, result.F)), (st_in, (body.V, body.F))):
        st["normal"] = ({**_angle_stats(normal_angles(P[near], Ng[near], V, F)), "share": round(float(near.mean()), 4)}
                        if near.any() else None)
    # the heat map shows the summary's own numbers and names its region (review: they used to disagree)
    maps = {"vertices": used, "result_mm": surface_distance(gt.V[used], result.V, result.F) * 1000,
            "input_mm": surface_distance(gt.V[used], body.V, body.F) * 1000, "counted": counted,
            "summary": {"result": st_res, "input": st_in},
            "region": ("the face the photographs see (eye and mouth pockets excluded)" if used_visibility
                       else "the whole true face")}
    return {"result": st_res, "input": st_in,
            "ratio_mean": float(d_res.mean() / max(d_in.mean(), 1e-12)),
            "samples": int(len(P)), "visible_only": used_visibility,
            "region_faces": int(region.sum()), "_maps": maps}


def evaluate_run(outdir, ground_truth, *, write: bool = True) -> dict:
    """Evaluate the output folder of ``facelift run`` against a synthetic case's ``ground_truth/``."""
    outdir, gtdir = Path(outdir), Path(ground_truth)
    rep_path = outdir / "report.json"
    if not rep_path.is_file():
        raise InputError(f"{outdir}: no report.json (is this the output folder of `facelift run`?)")
    rep = json.loads(rep_path.read_text())
    if not (gtdir / "mesh.ply").is_file():
        raise InputError(f"{gtdir}: no mesh.ply (is this the ground_truth folder of a synthetic case?)")
    case = load_case(rep["case"], require_clicks=False)  # a run --auto case may hold no clicks
    scale = UNITS[rep.get("units", "m")]
    result = read_mesh(outdir / "result.ply")
    result = result.with_(V=result.V * scale)
    gt = read_mesh(gtdir / "mesh.ply", drop_unreferenced=False)
    gt = gt.with_(V=gt.V * case.scale)
    region = true_face_region(case.template, gt.V, gt.F)
    _check_same_person(gt, case, gtdir, region=region)
    cams = [c for c in case.cameras.values()]
    out = face_errors(case.template, gt, result, case.body, cameras=cams, region=region)
    maps = out.pop("_maps")
    if write:
        up = rep.get("place", {}).get("up")
        atomic_write_json(outdir / "eval.json", out)
        error_heatmap_figure(outdir / "fig_error_heatmap.png", gt=gt, maps=maps, up=up)
        err_after = _vertex_errors(result.V, gt, region)
        before_p = outdir / "input_body.ply"  # the viewer's 'before': the body as the run read it (holes closed)
        before_V = read_mesh(before_p, drop_unreferenced=False).V * scale if before_p.is_file() else case.body.V
        err_before = _vertex_errors(before_V, gt, region)
        # the viewer's colour scale is the heat map figure's (the result's face p95)
        rebuild_viewer(outdir, error_after=err_after, error_before=err_before,
                       error_max_mm=heatmap_scale(maps, maps["result_mm"])[0])
        rebuild_report(outdir)
    return out


#: the true face must lie this close to the case's visual hull (which contains the person): median, metres
GT_MAX_MEDIAN_OFFSET = 0.03


def _check_same_person(gt: Mesh, case, gtdir: Path, *, n: int = 2000, region: np.ndarray | None = None) -> None:
    """Refuse a ground truth that is not of this case's person: its face must lie on the case's body.

    The visual hull contains the person, a few voxels out at most; a true face
    whose median distance to the body exceeds :data:`GT_MAX_MEDIAN_OFFSET` is
    another subject's (or in other units), and its "errors" would be meaningless.
    """
    if region is None:
        region = true_face_region(case.template, gt.V, gt.F)
    P = gt.V[np.unique(gt.F[region])]
    if len(P) == 0:
        raise InputError(f"{gtdir / 'mesh.ply'}: no face region found on the ground truth")
    P = P[np.linspace(0, len(P) - 1, min(n, len(P))).astype(np.int64)]
    d2, _, _ = igl.point_mesh_squared_distance(np.ascontiguousarray(P), np.ascontiguousarray(case.body.V),
                                               np.ascontiguousarray(case.body.F, dtype=np.int64))
    med = float(np.median(np.sqrt(np.maximum(d2, 0.0))))
    if med > GT_MAX_MEDIAN_OFFSET:
        raise InputError(f"{gtdir}: this ground truth's face lies {med * 1000:.0f} mm (median) from the case's body "
                         f"({case.path.name}); is it another capture's ground truth?")


def _vertex_errors(P, gt: Mesh, region: np.ndarray, *, margin: float = 0.02) -> np.ndarray:
    """(n,) mm distance from each point to the true surface; NaN away from the true face region."""
    P = np.asarray(P, float)
    err = np.full(len(P), np.nan)
    Vr = gt.V[np.unique(gt.F[region])]
    near = np.all((P >= Vr.min(0) - margin) & (P <= Vr.max(0) + margin), axis=1)
    if near.any():
        d2, tri, _ = igl.point_mesh_squared_distance(np.ascontiguousarray(P[near]), np.ascontiguousarray(gt.V),
                                                     np.ascontiguousarray(gt.F, dtype=np.int64))
        e = np.sqrt(np.maximum(d2, 0)) * 1000.0
        e[~region[np.asarray(tri, np.int64)]] = np.nan
        err[near] = e
    return err
