"""Texturing a result from its photographs: the steps in order (Waechter, Moehrle and Goesele 2014).

1. **views**: depth-tested visibility and projected area of every face in
   every photograph (:mod:`facelift.texture.views`);
2. **labels**: one view per face, Potts-smoothed by alpha-expansion graph
   cuts (:mod:`facelift.texture.labels`);
3. **atlas**: template UVs on the face, view patches elsewhere
   (:mod:`facelift.texture.atlas`);
4. **colour**: global per-camera gains, then seam levelling
   (:mod:`facelift.texture.colour`);
5. **bake**: the atlas texels from the views (seams feathered over a few
   rings of faces), unseen faces diffused, gutters filled
   (:mod:`facelift.texture.bake`).

:func:`holdout` measures the result on a photograph that was not used
(:mod:`facelift.texture.evaluate`) against the two baselines of issue 14:
per-vertex colour from the best view, and per-face best view without the
smoothness term.
"""

from __future__ import annotations

import time
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass, field

import numpy as np

from facelift.errors import InputError
from facelift.geometry.cameras import Camera
from facelift.texture import atlas as atlas_mod
from facelift.texture import bake as bake_mod
from facelift.texture import colour, evaluate, labels as labels_mod, views

__all__ = ["Texture", "texture_mesh", "holdout", "small_pages", "DEFAULT_SMOOTHNESS", "DEFAULT_FEATHER"]

#: Potts weight per pair of adjacent faces with different views (data costs are in [0, 1]).
DEFAULT_SMOOTHNESS = 0.5
#: Rings of faces each seam is feathered over (benchmarks/results/texture_ablation.md).
DEFAULT_FEATHER = 4


@contextmanager
def small_pages():
    """Within it, numpy does not ask the kernel for transparent huge pages for its large arrays.

    numpy marks every large allocation for huge pages (``madvise``); with this
    machine's THP settings (``enabled`` and ``defrag`` both ``madvise``) each
    first touch of such memory may compact memory to find a free 2 MB page,
    in the kernel, on the faulting thread.  Texturing allocates many
    short-lived arrays of tens to hundreds of MB (atlas-sized maps, the float
    atlas, per-texel colours): ``facelift texture`` on a 100k-triangle result
    spent 4-5.7 s of system time with them and 0.9-1.0 s without them (user
    time unchanged, page faults 2.4x as many but each one 4 kB;
    ``benchmarks/results/texture.md``).  The previous setting is restored on
    exit (``numpy._core.multiarray._set_madvise_hugepage``, as the
    ``NUMPY_MADVISE_HUGEPAGE=0`` environment variable sets it at import).
    """
    try:
        from numpy._core.multiarray import _set_madvise_hugepage
    except ImportError:  # another numpy: leave it as it is
        yield
        return
    before = _set_madvise_hugepage(False)
    try:
        yield
    finally:
        _set_madvise_hugepage(before)


@dataclass(frozen=True, eq=False)
class Texture:
    """A textured mesh: what :func:`texture_mesh` returns.

    Attributes
    ----------
    uv : (m, 3, 2) float
        Texture coordinates of every face corner (``u`` right, ``v`` up; OBJ convention).
    image : (S, S, 3) uint8
        The texture (row 0 is ``v = 1``).
    labels : (m,) int
        Photograph each face took its colour from (index into ``cameras``), -1: none (filled).
    cameras : list of str
        Names of the photographs used.
    atlas : :class:`facelift.texture.atlas.Atlas`
    gains : (L, 3) float
        Global gain of each photograph.
    report : dict
        Counts and seconds per step (JSON-able).
    """

    uv: np.ndarray
    image: np.ndarray
    labels: np.ndarray
    cameras: list
    atlas: atlas_mod.Atlas
    gains: np.ndarray
    report: dict = field(default_factory=dict)
    quality: np.ndarray | None = field(default=None, repr=False)
    #: (p, 2) adjacent faces (:func:`facelift.texture.labels.face_adjacency`), for the scores and figures
    pairs: np.ndarray | None = field(default=None, repr=False)

    def vertex_colours(self, F: np.ndarray, n: int) -> np.ndarray:
        """``(n, 3)`` uint8 vertex colours: the texture averaged over each vertex's corners (for PLY)."""
        S = self.image.shape[0]
        uv = self.uv.reshape(-1, 2)
        col = colour.sample_image(self.image.astype(np.float32),
                                  np.stack([uv[:, 0] * S - 0.5, (1 - uv[:, 1]) * S - 0.5], axis=1))
        acc = np.zeros((n, 3))
        cnt = np.zeros(n)
        np.add.at(acc, np.asarray(F).ravel(), col)
        np.add.at(cnt, np.asarray(F).ravel(), 1)
        return np.round(acc / np.maximum(cnt, 1)[:, None]).clip(0, 255).astype(np.uint8)


def _check_views(cameras, images) -> None:
    if len(cameras) == 0:
        raise InputError("texture: no photograph to texture from")
    if len(cameras) != len(images):
        raise InputError(f"texture: {len(cameras)} cameras but {len(images)} images")
    for cam, im in zip(cameras, images):
        if np.asarray(im).shape[:2] != (cam.height, cam.width):
            raise InputError(f"texture: photograph of camera {cam.name!r} is {np.asarray(im).shape[1]}x"
                             f"{np.asarray(im).shape[0]}, the camera says {cam.width}x{cam.height}")


def texture_mesh(V: np.ndarray, F: np.ndarray, cameras: list[Camera], images: list, *,
                 template_uv: np.ndarray | None = None, size: int = 4096,
                 smoothness: float = DEFAULT_SMOOTHNESS, level_seams: bool = True, face_boost: float = 1.0,
                 max_sweeps: int = 1, quality: np.ndarray | None = None, blend: float = 1.0,
                 charts: str = "views", feather: int = DEFAULT_FEATHER, masks=None) -> Texture:
    """Texture a mesh from calibrated photographs (the module docstring's steps).

    Parameters
    ----------
    V : (n, 3) float
        Vertices, metres, the cameras' world frame.
    F : (m, 3) int
    cameras : list of Camera
    images : list of (h, w, 3) uint8
        The photographs, one per camera (or float32 in [0, 1]: :func:`facelift.texture.bake.as_float`).
    template_uv : (m, 3, 2) float, optional
        :func:`facelift.texture.atlas.face_template_uv` (template UVs on the face part, NaN elsewhere).
    size : int
        Atlas side, texels.
    smoothness : float
        Potts weight (0: each face takes its best view, no smoothing).
    level_seams : bool
        Seam levelling after the global gains.
    face_boost : float
        Texel density of the template chart relative to its photographs'.
    max_sweeps : int
        Alpha-expansion sweeps over the views at most.
    quality : (m, L) float, optional
        :func:`facelift.texture.views.view_quality` when already computed (e.g. ``Texture.quality``).
    blend : float
        Blend into each face the other views that see it with at least ``blend`` times its own view's
        projected area (weights :func:`facelift.texture.bake.blend_weights`); 1 (default): no blending.
    charts : {"views", "xatlas"}
        Charts off the template part (:func:`facelift.texture.atlas.build_atlas`).
    feather : int
        Feather each seam over this many rings of faces (:func:`facelift.texture.bake.seam_feather_weights`;
        default :data:`DEFAULT_FEATHER`), 0: none.  Ignored when ``blend < 1``.
    masks : list of ((h, w) bool or None), optional, one per camera: the person in each photograph; a face
        with a corner on the backdrop takes no texture from it (:func:`facelift.texture.views.view_quality`)

    Returns
    -------
    Texture
    """
    with small_pages():
        return _texture_mesh(V, F, cameras, images, template_uv=template_uv, size=size, smoothness=smoothness,
                             level_seams=level_seams, face_boost=face_boost, max_sweeps=max_sweeps, quality=quality,
                             blend=blend, charts=charts, feather=feather, masks=masks)


def _texture_mesh(V, F, cameras, images, *, template_uv, size, smoothness, level_seams, face_boost, max_sweeps,
                  quality, blend, charts, feather, masks=None) -> Texture:
    _check_views(cameras, images)
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    times = {}
    t = time.perf_counter()

    def lap(name):
        nonlocal t
        t1 = time.perf_counter()
        times[name] = round(t1 - t, 3)
        t = t1

    images = bake_mod.as_float(images)  # once for the colour step, the bake and (by the caller) the held-out baseline
    # the photographs are blurred for the colour step on a second thread while the views rasterize (cv2 releases
    # the GIL; the same arrays as blurring them afterwards)
    pool = ThreadPoolExecutor(max_workers=1)
    blurring = pool.submit(lambda: [colour.blurred(im) for im in images])
    pool.shutdown(wait=False)
    q = views.view_quality(V, F, cameras, masks=masks)[0] if quality is None else np.asarray(quality, dtype=np.float64)
    D = views.data_cost(q)
    pairs = labels_mod.face_adjacency(F)
    lap("views")
    if smoothness > 0:
        lab, info = labels_mod.alpha_expansion(D, pairs, smoothness, max_sweeps=max_sweeps)
    else:
        lab, info = labels_mod.best_view_labels(D), {"energy": [], "sweeps": 0}
    lap("labels")
    at = atlas_mod.build_atlas(V, F, lab, cameras, pairs, template_uv=template_uv, size=size, face_boost=face_boost,
                                charts=charts)
    lap("atlas")
    blur = blurring.result()
    gains, ginfo = colour.global_gains(V, F, q, cameras, blur)
    weights = (bake_mod.blend_weights(q, lab, blend) if blend < 1.0
               else bake_mod.seam_feather_weights(lab, pairs, q, feather))
    # every view a face blends is levelled (the feather band included), and takes its own correction in the bake
    corr, vcorr, sinfo = (colour.blend_levelling(V, F, lab, cameras, blur, gains, weights) if level_seams
                          else (None, None, {"seam_vertices": 0, "nodes": 0, "mean_abs_correction": 0.0}))
    lap("colour")
    img, binfo = bake_mod.bake(V, F, at, lab, cameras, images, gains, corr, weights=weights, view_corr=vcorr)
    lap("bake")
    seams = evaluate.seam_edges(F, lab, pairs)
    region = at.template_face
    report = {
        "faces": int(len(F)), "photographs": [c.name for c in cameras], "atlas_size": int(at.size), "atlas_size_max": int(size), "texels_per_pixel": round(at.texels_per_pixel, 3),
        "charts": at.n_charts, "smoothness": float(smoothness), "feather_rings": int(feather) if blend >= 1.0 else 0,
        "faces_per_photograph": {c.name: int((lab == j).sum()) for j, c in enumerate(cameras)},
        "unseen_faces": binfo["unseen_faces"], "texels": binfo["texels"], "sub_texel_faces": binfo["sub_texel_faces"],
        "seam_edges": int(len(seams)),
        "seam_edges_face": int(len(evaluate.seam_edges(F, lab, pairs, region))) if region.any() else None,
        "template_faces": int(region.sum()),
        "energy": [round(e, 3) for e in info["energy"]], "sweeps": info["sweeps"],
        "gains": {c.name: np.round(gains[j], 4).tolist() for j, c in enumerate(cameras)},
        "seam_levelling": sinfo,
        "timings_s": {**times, "total": round(sum(times.values()), 3)},
    }
    return Texture(uv=at.uv, image=img, labels=lab, cameras=[c.name for c in cameras], atlas=at, gains=gains,
                   report=report, quality=q, pairs=pairs)


def holdout(V: np.ndarray, F: np.ndarray, tex: Texture, cameras: list[Camera], images: list, camera: Camera,
            photo: np.ndarray, *, face_region: np.ndarray, no_smoothness: Texture | None = None,
            rendered: tuple | None = None) -> dict:
    """Photo-consistency on a held-out photograph, with the per-vertex-colour baseline.

    Parameters
    ----------
    tex : Texture
        From :func:`texture_mesh` on ``cameras``, ``images`` (which must not hold ``camera``).
    camera, photo : the held-out photograph
    face_region : (m,) bool
        Faces that count (the template part).
    no_smoothness : Texture, optional
        The same texturing with ``smoothness=0``, for the second baseline.
    rendered : (rgb, face, ...), optional
        :func:`facelift.texture.evaluate.render_textured_depth` of ``tex`` through ``camera`` when the caller
        already has it (the figures reuse it).

    Returns
    -------
    dict
        ``holdout_psnr_db``, ``holdout_ssim``, ``baseline_psnr_db`` (per-vertex colour),
        ``baseline_ssim``, ``no_smoothness_psnr_db``, ``no_smoothness_ssim``, ``face_pixels``,
        the held-out camera's name (``holdout_camera``), and where the error is
        (``holdout_regions``, ``baseline_regions``: :func:`facelift.texture.evaluate.region_scores`,
        the regions of the texture's seams for both).
    """
    if camera.name in tex.cameras:
        raise InputError(f"texture: the held-out photograph {camera.name!r} was used for texturing")
    rgb, fid = rendered[:2] if rendered is not None else evaluate.render_textured(V, F, tex.uv, tex.image, camera)
    mask = evaluate.face_mask(fid, face_region)
    s = evaluate.photo_scores(rgb, photo, mask)
    q = tex.quality if tex.quality is not None else views.view_quality(V, F, cameras)[0]
    vc, known = bake_mod.best_view_vertex_colours(V, F, q, cameras, images, tex.gains)
    vc = bake_mod.diffuse_vertex_colours(F, vc, known)
    brgb, _ = evaluate.render_vertex_colours(V, F, vc, camera,
                                             raster=rendered[3] if rendered is not None and len(rendered) > 3 else None)
    b = evaluate.photo_scores(brgb, photo, mask)
    pairs = tex.pairs if tex.pairs is not None else labels_mod.face_adjacency(F)
    out = {"holdout_camera": camera.name, "holdout_psnr_db": s["psnr_db"], "holdout_ssim": s["ssim"],
           "baseline_psnr_db": b["psnr_db"], "baseline_ssim": b["ssim"], "face_pixels": s["pixels"],
           "holdout_regions": evaluate.region_scores(rgb, photo, fid, face_region, tex.labels, pairs),
           "baseline_regions": evaluate.region_scores(brgb, photo, fid, face_region, tex.labels, pairs)}
    if no_smoothness is not None:
        nrgb, _ = evaluate.render_textured(V, F, no_smoothness.uv, no_smoothness.image, camera)
        n = evaluate.photo_scores(nrgb, photo, mask)
        out.update({"no_smoothness_psnr_db": n["psnr_db"], "no_smoothness_ssim": n["ssim"],
                    "no_smoothness_seam_edges_face": no_smoothness.report.get("seam_edges_face")})
    return out
