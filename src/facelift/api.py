"""The public entry points: load a case, run the pipeline, save the result.

``facelift.surgery.pipeline.run`` is the surgery itself and knows nothing of
reports or pictures; :func:`save_result` is where a finished result meets the
writers (meshes, landmarks) and, unless told otherwise, the report and viewer
of :mod:`facelift.viz`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from facelift.errors import CaseError, FaceliftError
from facelift.io.atomic import atomic_write_json, check_output_dir, staged_dir
from facelift.io.case import case_inputs, load_case, mask_paths
from facelift.io.meshes import write_mesh
from facelift.surgery.pipeline import (MIN_MEDIAN_RAY_ANGLE_DEG, Result, check_baseline, person_cps, run,  # noqa: F401
                                       triangulate_case, unswap_pairs)
from facelift.surgery.triangulate import outside_hull

__all__ = ["load_case", "run", "save_result", "Result", "check_case", "failed_checks", "landmarks_metres", "texture_output",
           "report_head_start", "background_work", "BACKGROUND"]

#: triangulated CPs farther than this fraction of the body's height from its bounding box are in another frame
CP_BODY_MARGIN = 0.25
#: a case whose CPs mostly lie farther than this (metres) outside the body is refused: a visual hull contains the person
CP_OUTSIDE_BODY = 0.01


def check_case(case, *, output=None):
    """The one check ``facelift validate`` and ``facelift run`` share, before any work.

    Loads ``case`` (a path or a loaded :class:`~facelift.io.case.Case`) with
    every field checked (:func:`~facelift.io.case.load_case`), checks that
    ``output`` (if given) may receive the result and holds none of the
    inputs (:func:`~facelift.io.atomic.check_output_dir`), triangulates the
    CPs (paper III-A) and checks them against the body: they lie near it
    (same frame and units) and are not the mirror image of the template's
    (left and right swapped).

    Returns
    -------
    case, triangulation

    Raises
    ------
    FaceliftError
        One line naming the file and field at fault.
    """
    if not hasattr(case, "template"):
        case = load_case(case)
    label = case.path.name
    if output is not None:
        check_output_dir(output, inputs=case_inputs(case))
    from facelift.surgery.pipeline import consistent_cameras

    case = unswap_pairs(case, label)
    case, _ = consistent_cameras(case)  # a camera whose clicks all disagree with the others' is left out (warned)
    try:
        tri = triangulate_case(case)
    except FaceliftError as e:
        raise CaseError(f"{label}: {e}") from None
    _check_baseline(tri, label)
    cp = person_cps(case, tri)
    try:
        _check_cps(case, cp, label)
    except CaseError as e:  # the body is not always the culprit: cameras that disagree put the CPs off it too
        from facelift.surgery.triangulate import inconsistent_cameras

        bad = inconsistent_cameras(case.cameras, case.points_2d)
        if len(bad) < 2:
            raise
        names = ", ".join(f"'{n}'" for n in sorted(bad))
        raise CaseError(f"{e}; or the cameras disagree: each of {names} has its clicks tens of pixels off where "
                        f"the others put the CPs (a wrong calibration or photograph among them)") from None
    if case.up is not None:  # before the body's holes are closed along it (``run``) or ``validate`` says ok
        from facelift.surgery.pipeline import check_case_up, head_up

        try:
            check_case_up(np.asarray(case.up, float) / np.linalg.norm(case.up), head_up(case.template, cp))
        except CaseError as e:
            raise CaseError(f"{label}: {e}") from None
    return case, tri


def _check_baseline(tri, label: str) -> None:
    """:func:`facelift.surgery.pipeline.check_baseline`, its message naming the case file ``label``."""
    try:
        check_baseline(tri)
    except FaceliftError as e:
        raise CaseError(f"{label}: {e}") from None


_unswap_pairs = unswap_pairs  # (its name here before it moved to the pipeline, which applies it in ``run`` too)


def _check_cps(case, cp: np.ndarray, label: str) -> None:
    V = case.body.V
    lo, hi = V.min(0), V.max(0)
    height = float((hi - lo).max())
    gap = np.maximum(np.maximum(lo - cp, cp - hi), 0).max(1)
    if not np.all(np.isfinite(cp)):
        raise CaseError(f"{label}: points_2d: the CPs do not triangulate to finite positions")
    if gap.max() > CP_BODY_MARGIN * height:
        i = int(np.argmax(gap))
        raise CaseError(f"{label}: cameras: CP '{case.template.cp_names[i]}' triangulates {gap[i]:.3g} m away from the "
                        f"body '{case.body_path.name}'; are the body and the cameras in the same frame and units?")
    tcp = case.template.cp_positions()
    A, *_ = np.linalg.lstsq(tcp - tcp.mean(0), cp - cp.mean(0), rcond=None)
    if np.linalg.det(A) < 0:
        raise CaseError(f"{label}: points_2d: the CPs are the mirror image of the template's (left and right "
                        "swapped in the clicks, or a mirrored camera?)")
    out = _outside_body(cp, case.body)
    far = out > CP_OUTSIDE_BODY
    if far.sum() * 2 > len(cp):  # the face would be sewn onto a surface it is not on: the repair cuts it apart
        i = int(np.argmax(out))
        raise CaseError(f"{label}: body: {int(far.sum())} of {len(cp)} CPs lie more than {CP_OUTSIDE_BODY * 1e3:g} mm "
                        f"outside the body '{case.body_path.name}' (median {np.median(out) * 1e3:.0f} mm, "
                        f"'{case.template.cp_names[i]}' {out[i] * 1e3:.0f} mm); a visual hull contains the person: "
                        "is the body the visual hull of the photographed person?")


#: :func:`_outside_body` looks for the body's surface this far (metres) around the CPs (after :data:`CP_NEAR_BODY_FIRST`)
CP_NEAR_BODY = 0.05
#: :func:`_outside_body`'s first, smaller radius (metres): CPs clicked on a visual hull lie within a few mm to 2 cm of it
CP_NEAR_BODY_FIRST = 0.02


def _outside_body(cp: np.ndarray, body) -> np.ndarray:
    """``(q,)`` :func:`~facelift.surgery.triangulate.outside_hull` of the CPs, on the body's faces near them.

    The signed distance of a point depends only on its closest feature and the faces around it: when every
    CP lies within ``r`` (:data:`CP_NEAR_BODY`) of the faces whose boxes meet the CPs' box grown by ``r``, those
    faces hold every closest feature with all its faces, and the answer is the whole body's (which is asked
    otherwise); libigl's tree is then built on the head, not the whole body (issue 12).  Tried with
    :data:`CP_NEAR_BODY_FIRST`, then :data:`CP_NEAR_BODY` (the same answer for any radius that holds).
    """
    from types import SimpleNamespace

    cp = np.asarray(cp, float)
    V, F = body.V, body.F
    if len(cp) == 0 or len(F) == 0:
        return outside_hull(cp, body)
    for r in (CP_NEAR_BODY_FIRST, CP_NEAR_BODY):
        lo, hi = cp.min(0) - r, cp.max(0) + r
        sub = _faces_meeting_box(V, F, lo, hi)
        if sub.all():
            break
        if sub.any():
            used, Fs = np.unique(F[sub], return_inverse=True)
            out = outside_hull(cp, SimpleNamespace(V=V[used], F=Fs.reshape(-1, 3)))
            if np.all(np.abs(out) <= r):
                return out
    return outside_hull(cp, body)


def _faces_meeting_box(V, F, lo, hi) -> np.ndarray:
    """``(m,) bool``: faces whose bounding boxes meet the box ``[lo, hi]`` (closed).

    A face's box misses it along an axis iff its three corners are all below ``lo`` or all above
    ``hi`` there: six bits per vertex, ANDed over the corners (one byte per corner gathered instead
    of the faces' corner coordinates, the same answer as comparing their min and max).
    """
    V = np.asarray(V, float)
    code = np.zeros(len(V), np.uint8)
    for k in range(3):
        code |= (V[:, k] < lo[k]).astype(np.uint8) << np.uint8(2 * k)
        code |= (V[:, k] > hi[k]).astype(np.uint8) << np.uint8(2 * k + 1)
    F = np.asarray(F)
    return (code[F[:, 0]] & code[F[:, 1]] & code[F[:, 2]]) == 0


def _euler_phrase(c: dict) -> str:
    """The failed Euler check in words: the result's, the input's, what the removed region makes expected."""
    got, want = c["euler_characteristic"], c.get("expected_euler_characteristic")
    gone = c.get("removed_region")
    if not gone or "input_euler_characteristic" not in c:  # an older report
        return f"Euler characteristic {got} (the body's is {want}; {c.get('components')} components)"
    extra = (want - got) // 2 if want is not None else 0
    what = (f"{extra} handle{'s' if abs(extra) != 1 else ''} the surgery made" if extra > 0 else
            f"{-extra} handle{'s' if abs(extra) != 1 else ''} fewer than expected, or {-extra} closed "
            f"piece{'s' if abs(extra) != 1 else ''} more")
    return (f"Euler characteristic {got}, expected {want} (the input's {c['input_euler_characteristic']}, the removed "
            f"region's {gone['faces']} faces carried {gone['handles']} handles and {gone['boundary_loops']} boundary "
            f"loops): {what}; {c.get('components')} components, the input's {c.get('input_components')}")


def failed_checks(checks: dict) -> list[str]:
    """The validity checks a result fails, as short phrases for the terminal (empty if valid)."""
    c = checks
    out = []
    if not c.get("closed", True):
        out.append(f"not closed ({c.get('boundary_edges')} boundary edges)")
    if not c.get("edge_manifold", True):
        out.append(f"{c.get('non_manifold_edges')} non-manifold edges")
    if not c.get("vertex_manifold", True):
        out.append(f"{c.get('non_manifold_vertices')} non-manifold vertices")
    if not c.get("oriented", True):
        out.append("inconsistently oriented faces")
    if c.get("degenerate_faces_area", 0) != c.get("degenerate_faces_inherited", 0):
        out.append(f"{c['degenerate_faces_area'] - c.get('degenerate_faces_inherited', 0)} zero-area faces "
                   "not copied from the input")
    if c.get("self_intersections_new", 0):
        out.append(f"{c['self_intersections_new']} self-intersecting face pairs made by the surgery")
    if c.get("self_intersections_near_face", 0):
        out.append(f"{c['self_intersections_near_face']} self-intersecting face pairs within "
                   f"{c.get('near_face_m', 0.03) * 100:g} cm of the face (with a face the surgery made or moved)")
    if c.get("folded_pairs_fail") and c.get("folded_pairs_new", 0):
        out.append(f"{c['folded_pairs_new']} face pairs folded flat onto each other made by the surgery")
    if c.get("folded_pairs_fail") and c.get("folded_pairs_near_face", 0):
        out.append(f"{c['folded_pairs_near_face']} folded face pairs within {c.get('near_face_m', 0.03) * 100:g} cm "
                   "of the face")
    if c.get("fill_patches_in_mask"):
        out.append(f"hole-filling patches inside the face ({', '.join(map(str, c['fill_patches_in_mask']))} triangles)")
    if "euler_characteristic" in c and c.get("euler_characteristic") != c.get("expected_euler_characteristic"):
        out.append(_euler_phrase(c))
    if not c.get("landmarks_valid", True):
        off = c.get("landmarks_off_surface")
        out.append(f"{off} landmarks on no face" if off else "landmark vertices out of range or repeated")
    if not out and not c.get("valid", False):
        out.append("see checks in report.json")
    return out


#: whether ``facelift run`` hands work to a forked process beside it (:mod:`facelift.background`): the report's
#: photo figures while the surgery runs (:func:`report_head_start`), the animation rig and ``viewer.html`` while
#: the figures render (:func:`save_result`).  ``"auto"``: when a core is likely free (:func:`facelift.background.spare_core`);
#: True, False; the environment variable ``FACELIFT_BACKGROUND`` (``0``/``1``/``auto``) overrides it.
#: Results are the same byte for byte either way.
BACKGROUND = "auto"


def background_work() -> bool:
    """Whether to fork work beside the run now (:data:`BACKGROUND`, ``FACELIFT_BACKGROUND``)."""
    import os

    from facelift.background import spare_core

    mode = os.environ.get("FACELIFT_BACKGROUND", BACKGROUND)
    mode = {"0": False, "1": True, "false": False, "true": True}.get(str(mode).lower(), mode)
    return spare_core() if mode == "auto" else bool(mode) and spare_core(load=0.0)


#: the niceness increment of :func:`report_head_start`'s child (0: as the run)
HEAD_START_NICE = 10


def report_head_start(case, triangulation):
    """The report's work that needs only ``case`` and its triangulation, started in a forked process beside the
    surgery (the photo figures, :func:`facelift.viz.report.report_photos_ahead`), or None (no second core free:
    :func:`background_work`).  Give it to :func:`save_result` (``head_start=``); cancel it if the run stops first.
    """
    if not background_work():
        return None
    from facelift.background import fork_call

    # niced: the surgery's own threads (the input's facts, the photographs' decoding) come first on the second core
    return fork_call(_photos_ahead, case, triangulation, nice=HEAD_START_NICE)


def _photos_ahead(case, triangulation) -> dict:
    from facelift.viz.report import report_photos_ahead

    return report_photos_ahead(case, triangulation)


def _write_rig(res: Result, path: Path) -> bool:
    """Build the result's rig (:func:`_build_rig`) and write it to ``path``; whether there was one."""
    the_rig = _build_rig(res)
    if the_rig is None:
        return False
    from facelift.animation.rig import write_rig

    write_rig(path, the_rig)
    return True


def _rig_and_viewer(res: Result, tmp: Path) -> bool:
    """:func:`_write_rig` into ``tmp``, then ``viewer.html`` (:func:`facelift.viz.report.write_result_viewer`):
    the forked share of :func:`save_result` beside the figures."""
    from facelift.animation.rig import RIG_FILE
    from facelift.viz.report import write_result_viewer

    wrote = _write_rig(res, tmp / RIG_FILE)
    write_result_viewer(tmp, res)
    return wrote


def _build_rig(res: Result):
    """The result's animation rig (:func:`facelift.animation.rig.build_rig`), or None when it keeps no template
    map or the template has no expression data (a warning says why)."""
    if res.case is None or res.deformation is None or res.template_vertex is None:
        return None
    if res.case.template.source_vertex is None:
        return None
    import warnings

    from facelift.animation.rig import build_rig

    try:
        return build_rig(res)
    except FaceliftError as e:
        warnings.warn(f"no animation rig: {e}")
        return None


def save_result(res: Result, outdir, *, formats=(), report: bool = True, command: str = "run",
                rig: bool = True, progress=None, head_start=None, background: bool = True) -> Path:
    """Write ``res`` into ``outdir`` atomically (a staged folder swapped in by one rename).

    ``outdir`` must be new, empty or an earlier facelift output, and must not
    hold the case's inputs (:func:`facelift.io.atomic.staged_dir`); it
    receives the marker ``.facelift-output`` naming ``command``.

    Meshes and landmark positions are written in the case's units.
    Files: ``result.ply`` (binary), ``landmarks.json``, ``report.json``, ``face_kind.npy``,
    ``template_vertex.npy`` (:attr:`Result.template_vertex`),
    ``input_body.ply`` (the body as read, for before/after views), optional
    ``result.obj`` / ``result.glb``, and unless ``report=False``:
    ``report.html``, ``viewer.html`` and ``fig_*.png``.  ``progress``: as
    :func:`facelift.surgery.pipeline.run`'s, told of the report's stages.  With ``rig`` (default)
    and a template with expression data, ``rig.npz`` (the 52 ARKit blendshapes,
    eyes, teeth and tongue: :mod:`facelift.animation`); ``result.glb`` is then
    the animation-ready glTF (metres, y up, morph targets, helpers, CP nodes).  With the report and no GLB,
    the rig and ``viewer.html`` are made in a forked process while the figures render, when a core is free
    (:func:`background_work`; ``background=False``: never, e.g. a batch that keeps every core busy with
    cases); ``head_start``: :func:`report_head_start`'s photo figures.  The files are the same byte for
    byte either way.
    """
    outdir = Path(outdir)
    T = res.case.template if res.case is not None else None
    scale = res.case.scale if res.case is not None else 1.0
    units = res.case.units if res.case is not None else "m"
    out_mesh = res.mesh.with_(V=res.mesh.V / scale)
    inputs = case_inputs(res.case) if res.case is not None else ()
    with (staged_dir(outdir, command=command, inputs=inputs) as tmp,
          _rig_job(res, tmp, rig and background, formats, report) as job):
        write_mesh(tmp / "result.ply", out_mesh)
        the_rig = None
        if rig and job is None:
            the_rig = _build_rig(res)
            if the_rig is not None:
                from facelift.animation.rig import RIG_FILE, write_rig

                write_rig(tmp / RIG_FILE, the_rig)
        for f in formats:
            if f == "glb" and the_rig is not None:
                from facelift.animation.export import write_rig_glb

                write_rig_glb(tmp / "result.glb", res.mesh.V, res.mesh.F, the_rig,
                              landmarks={n: res.mesh.V[i] for n, i in res.landmarks.items()})
            else:
                write_mesh(tmp / f"result.{f}", out_mesh)
        if res.case is not None:
            write_mesh(tmp / "input_body.ply", res.case.body.with_(V=res.case.body.V / scale))
        np.save(tmp / "face_kind.npy", res.face_kind)
        if res.template_vertex is not None:
            np.save(tmp / "template_vertex.npy", res.template_vertex)
        lm = {
            "facelift_landmarks": 1,
            "units": units,
            "template": T.name if T is not None else None,
            "landmarks": {n: {"vertex": int(i), "xyz": out_mesh.V[i].tolist(),
                              "external": bool(T.cp_external[T.cp_index(n)]) if T is not None else None}
                          for n, i in res.landmarks.items()},
        }
        atomic_write_json(tmp / "landmarks.json", lm)
        rep = dict(res.report)
        if report:
            # (taken when the figures reach the photographs, after the before/after views: the child has
            # that much longer, and is not waited for while the parent has other work)
            ready = head_start.result if head_start is not None else None
            try:
                from facelift.viz.report import build_report

                rep["figures"] = build_report(tmp, res, progress=progress,
                                              rig=the_rig if "glb" in formats else None, ready=ready,
                                              viewer=job is None)
            except ImportError:
                rep["figures"] = {}
        if job is not None:
            _rig_result(job)
        atomic_write_json(tmp / "report.json", rep)
    return outdir


def _rig_job(res: Result, tmp: Path, rig: bool, formats, report: bool):
    """The rig (``rig.npz``) and ``viewer.html`` written by a forked process while the figures render
    (:func:`_rig_and_viewer`), as a context (killed if the save fails), or a null context: no rig, no report
    (the rig would be all that is left), a GLB (which needs the rig here), or no core free
    (:func:`background_work`)."""
    import contextlib

    if not (rig and report and "glb" not in formats and res.case is not None and background_work()):
        return contextlib.nullcontext()
    from facelift.background import fork_call

    return fork_call(_rig_and_viewer, res, tmp)


def _rig_result(job) -> bool:
    """Wait for :func:`_rig_job`'s child (or do its work here if it failed): whether a rig was written."""
    return job.result()


def landmarks_metres(outdir) -> tuple[dict, float]:
    """``(CP name -> [x, y, z] metres, metres per unit)`` from a run output's ``landmarks.json`` (``({}, 1.0)``
    when it has none)."""
    import json

    from facelift.geometry.units import UNITS

    p = Path(outdir) / "landmarks.json"
    if not p.is_file():
        return {}, 1.0
    doc = json.loads(p.read_text())
    scale = UNITS.get(doc.get("units", "m"), 1.0)
    return {n: [c * scale for c in v["xyz"]] for n, v in doc.get("landmarks", {}).items()}, scale


def _textured_glb(outdir: Path, mesh, F, uv, image, scale: float) -> str | None:
    """Re-write ``outdir/result.glb`` (when the run wrote one) with the texture embedded (issue 14).

    The mesh is split along the atlas's UV seams (glTF UVs are per vertex,
    :func:`facelift.texture.atlas.per_vertex_uv`); the blendshapes follow the
    split.  Returns the file name written, or None when there is no GLB or no rig.
    """
    from facelift.animation.rig import RIG_FILE

    glb, rig_path = outdir / "result.glb", outdir / RIG_FILE
    if not glb.exists() or not rig_path.exists():
        return None
    from facelift.animation.export import write_rig_glb
    from facelift.animation.rig import read_rig
    from facelift.texture.atlas import per_vertex_uv

    rig = read_rig(rig_path)
    if rig.blendshapes.n_vertices != mesh.n_vertices:
        return None
    vertex, F_new, uv_new = per_vertex_uv(F, uv)
    uv_new = np.column_stack([uv_new[:, 0], 1.0 - uv_new[:, 1]])  # OBJ's v up -> glTF's origin at the image's top
    V = mesh.V * scale
    lms, _ = landmarks_metres(outdir)
    write_rig_glb(glb, V[vertex], F_new, rig, landmarks=lms, uv=uv_new, texture=image, vertex=vertex)
    return glb.name


def _eye_meshes(outdir: Path) -> list:
    """``[(V (k, 3) metres, F (j, 3))]``: the eyeballs of ``outdir``'s rig (:mod:`facelift.animation.helpers`),
    none without a rig."""
    from facelift.animation.helpers import EYES
    from facelift.animation.rig import RIG_FILE, read_rig

    if not (outdir / RIG_FILE).is_file():
        return []
    try:
        rig = read_rig(outdir / RIG_FILE)
    except FaceliftError:
        return []
    return [(np.asarray(rig.helpers[n].V, float), np.asarray(rig.helpers[n].F, np.int64)) for n in EYES
            if n in rig.helpers]


def person_masks(case, cams, photos) -> list:
    """Per camera, ``(h, w)`` bool: the person in its photograph, for the texture to keep the backdrop out.

    The case's own ``mask`` where it gives one (``cameras.NAME.mask``), else the photograph keyed against its
    backdrop (:func:`facelift.surgery.silhouette.foreground`, as the silhouette fit keys it); ``None`` for a
    photograph whose backdrop cannot be keyed (then only the hull's silhouette margin keeps the rim out).
    """
    from facelift.io.images import read_mask
    from facelift.surgery.silhouette import foreground

    given = mask_paths(case)
    out = []
    for cam, photo in zip(cams, photos):
        if cam.name in given:
            out.append(read_mask(given[cam.name], cam.width, cam.height) >= 0.5)
            continue
        fg = foreground(photo)
        out.append(fg.alpha >= 0.5 if not fg.reason else None)
    return out


def texture_output(outdir, *, size: int = 4096, smoothness: float | None = None, ply: bool = False,
                   holdout: bool = True, figures: bool = True, report: bool = True,
                   no_smoothness_baseline: bool = False) -> dict:
    """Texture the result in ``outdir`` (a ``facelift run`` output) from its case's photographs (issue 14).

    Uses every photograph of the case and of its ``texture.json`` (the VH
    ring, for synthetic cases), the template's UVs on the face
    (``template_vertex.npy``), and writes into ``outdir``: ``textured.obj``,
    ``textured.mtl``, ``textured.png`` (the atlas), ``textured.ply`` (vertex
    colours) with ``ply``, ``fig_texture_views.png`` and
    ``fig_texture_seams.png`` with ``figures``, and ``report.json``'s
    ``"texture"`` block (with held-out photo-consistency when the case has a
    held-out photograph: :func:`facelift.texture.pipeline.holdout`).  With
    ``report`` it then re-writes ``viewer.html`` (with its "Texture" mode)
    and ``report.html`` (with its "Texture" section), atomically
    (:func:`facelift.viz.viewer.rebuild_viewer`,
    :func:`facelift.viz.report.rebuild_report`).  ``no_smoothness_baseline``
    adds the held-out score of the per-face best view without the smoothness
    term (``no_smoothness_*``: the benchmark's second baseline; it textures the
    body a second time, so a run does not pay for it).

    Returns
    -------
    dict
        The ``"texture"`` block written.
    """
    from facelift.texture.pipeline import small_pages

    with small_pages():  # (4-5 s of system time less: facelift.texture.pipeline.small_pages)
        return _texture_output(outdir, size=size, smoothness=smoothness, ply=ply, holdout=holdout, figures=figures,
                               report=report, no_smoothness_baseline=no_smoothness_baseline)


def _texture_output(outdir, *, size, smoothness, ply, holdout, figures, report, no_smoothness_baseline) -> dict:
    import json
    from concurrent.futures import ThreadPoolExecutor

    from facelift.capture.skin import template_corner_uv, template_pocket_vertices
    from facelift.errors import InputError
    from facelift.geometry.cameras import Camera
    from facelift.io.atomic import atomic_write_bytes
    from facelift.io.meshes import read_mesh
    from facelift.io.textured import png_bytes, read_photo, read_texture_cameras, write_textured_obj
    from facelift.texture import atlas as atlas_mod
    from facelift.texture import evaluate as tex_eval
    from facelift.texture.bake import as_float
    from facelift.texture import figures as tex_fig
    from facelift.texture import pipeline as tex
    from facelift.texture.labels import face_adjacency

    outdir = Path(outdir)
    rep_path = outdir / "report.json"
    if not rep_path.exists() or not (outdir / "result.ply").exists():
        raise InputError(f"{outdir}: not a facelift run output (no report.json / result.ply)")
    rep = json.loads(rep_path.read_text())
    case = load_case(rep["case"], check_body=False, require_clicks=False)  # a run --auto case may have none
    mesh = read_mesh(outdir / "result.ply", drop_unreferenced=False)
    V, F = mesh.V * case.scale, mesh.F
    tuv = None
    pocket = np.zeros(len(F), bool)
    tv_path = outdir / "template_vertex.npy"
    if tv_path.exists() and case.template.source_vertex is not None:
        T = case.template
        tv = np.load(tv_path)
        tuv = atlas_mod.face_template_uv(F, tv, T.mesh.F, template_corner_uv(T))
        tvF = tv[F]
        pocket = (tvF >= 0).all(axis=1) & template_pocket_vertices(T)[np.clip(tvF, 0, None)].all(axis=1)
    # the eyeballs of the rig (facelift.animation.helpers) join the texturing: the photographs show eyes where
    # the result has only its eye pockets, so the eyeballs take the irises (and hide the pockets, as in the photos)
    n_body, eyes = len(F), _eye_meshes(outdir)
    for eV, eF in eyes:
        F = np.vstack([F, eF + len(V)])
        V = np.vstack([V, eV])
    if eyes:
        pocket = np.concatenate([pocket, np.zeros(len(F) - n_body, bool)])
        if tuv is not None:
            tuv = np.concatenate([tuv, np.full((len(F) - n_body, 3, 2), np.nan)])
    extra, spare = read_texture_cameras(case.dir)
    # the cameras the run left out (clicks all off: a wrong calibration) and the photographs the silhouette fit
    # found not to be their camera's do not texture either
    left_out = set(rep.get("cameras_left_out") or {}) | set((rep.get("silhouette") or {}).get("photos_stray") or [])
    cams = [c if c.image is None or Path(c.image).is_absolute() else
            Camera(c.name, c.K, c.R, c.t, c.width, c.height, dist=c.dist, image=str(case.dir / c.image))
            for c in case.cameras.values() if c.name not in left_out]
    cams = [c for c in cams if c.image is not None] + extra
    pool = ThreadPoolExecutor(max_workers=2)  # PNG decoding and encoding release the GIL: reads and writes overlap
    spare_read = pool.submit(read_photo, spare[0]) if spare and (holdout or figures) else None

    def read(cam):  # one float conversion (on the readers' threads) for the texture, its baselines, the scores
        a = read_photo(cam)
        return a, as_float([a])[0]

    pairs_read = list(pool.map(read, cams))
    photos, photos_f = [p[0] for p in pairs_read], [p[1] for p in pairs_read]
    kw = {} if smoothness is None else {"smoothness": float(smoothness)}
    masks = person_masks(case, cams, photos)
    t = tex.texture_mesh(V, F, cams, photos_f, template_uv=tuv, size=size, masks=masks, **kw)
    given = mask_paths(case)
    block_masks = {c.name: ("given" if m is not None and c.name in given else "keyed" if m is not None else "none")
                   for c, m in zip(cams, masks)}
    scale = case.scale if case.scale else 1.0
    # the result's vertices, then eyeballs; written (atlas PNG encoded) while the held-out scores and figures render
    written = pool.submit(write_textured_obj, outdir / "textured.obj", V / scale, F, t.uv, t.image)
    block = dict(t.report)
    block["person_masks"] = block_masks  # where the backdrop was kept out of the texture
    block["eyeball_faces"] = int(len(F) - n_body)
    # the face: the template part without its eye and mouth pockets (the eyeballs, when there, are not template)
    face = (t.atlas.template_face & ~pocket) if t.atlas.template_face.any() else np.ones(len(F), bool)
    photo_h = spare_read.result() if spare_read is not None else None
    # the held-out camera's render, once: the scores, the face with eyes and both figures use it
    # the atlas as float32 once for every render (a 4096^2 atlas: 200 MB, about 0.5 s to convert each time)
    atlas_f = np.asarray(t.image, np.float32) if (photo_h is not None or figures) else None
    rendered = {spare[0].name: tex_eval.render_textured_depth(V, F, t.uv, atlas_f, spare[0])} if photo_h is not None else {}
    if holdout and spare:
        cam_h = spare[0]
        # the second baseline (issue 14's benchmark) textures the body again: only when asked for
        base = (tex.texture_mesh(V, F, cams, photos_f, template_uv=tuv, size=size, smoothness=0.0, quality=t.quality)
                if no_smoothness_baseline else None)
        block.update(tex.holdout(V, F, t, cams, photos_f, cam_h, photo_h, face_region=face, no_smoothness=base,
                                 rendered=rendered[cam_h.name]))
        block["holdout_region"] = "template faces without the eye and mouth pockets"
        if eyes:  # the whole face with its eyes: pockets (hidden behind the eyeballs where they are) and eyeballs
            rgb, fid = rendered[cam_h.name][:2]
            whole = t.atlas.template_face.copy()
            whole[n_body:] = True
            s = tex_eval.photo_scores(rgb, photo_h, tex_eval.face_mask(fid, whole))
            block.update({"holdout_psnr_db_with_eyes": s["psnr_db"], "holdout_ssim_with_eyes": s["ssim"]})
    if ply:
        write_mesh(outdir / "textured.ply", mesh, vertex_colors=t.vertex_colours(F, len(V))[:len(mesh.V)])
    if figures:
        show = ([spare[0]] if spare else []) + cams[:3]
        show_photos = ([photo_h] if spare else []) + photos[:3]
        atomic_write_bytes(outdir / "fig_texture_views.png",
                           png_bytes(tex_fig.textured_views(V, F, t.uv, atlas_f, show, show_photos, rendered=rendered)))
        seams = tex_eval.seam_edges(F, t.labels, t.pairs if t.pairs is not None else face_adjacency(F), face)
        atomic_write_bytes(outdir / "fig_texture_seams.png",
                           png_bytes(tex_fig.seam_picture(V, F, t.uv, atlas_f, seams, show[0],
                                                          rendered=rendered.get(show[0].name))))
    written.result()  # (raises what the writer raised)
    pool.shutdown()
    del atlas_f
    F, uv_body = F[:n_body], t.uv[:n_body]  # the GLB and the viewer: the result's own faces
    glb = _textured_glb(outdir, mesh, F, uv_body, t.image, case.scale)
    if glb:
        block["glb"] = glb
    rep["texture"] = block
    atomic_write_json(rep_path, rep)
    if report:
        from facelift.viz.report import rebuild_report
        from facelift.viz.viewer import rebuild_viewer

        # (`facelift eval` afterwards keeps the texture: rebuild_viewer reads textured.obj/.png back)
        rebuild_viewer(outdir, texture={"uv": uv_body, "image": t.image})
        rebuild_report(outdir)
    return block

