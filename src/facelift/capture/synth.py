"""Synthetic captures with ground truth: ``facelift synth``.

The paper's input is a visual-hull (VH) body from a multi-camera studio plus
calibrated photographs of the face with clicked control points (Paper I,
III-A, Fig. 1(a), 1(c)).  We have no studio, so we build one around a
MakeHuman person whose true shape we know (:mod:`facelift.capture.subjects`):

1. the person (macro and local face targets) is placed in a studio frame
   (z up, floor at z = 0, random position and heading from the seed);
2. a ring of calibrated cameras renders exact silhouettes, which are carved
   and meshed into the VH body (:func:`facelift.capture.vh.visual_hull`): closed,
   manifold, no eye sockets, smooth face;
3. two (or more) face cameras take colour photographs of the true mesh
   wearing a known skin texture in MakeHuman's UVs (skin tone, blotches,
   freckles, pores, lips, lids, brows; eyeballs with irises in the sockets)
   under one studio light fixed in the world, each camera with its own
   exposure and white balance (:mod:`facelift.capture.skin`); the ring
   cameras (at half size) and one spare face camera (``holdout``) take
   photographs for texturing and for measuring it (``texture.json``);
4. the template's CPs, at their true positions (template ``source_vertex``
   -> MakeHuman vertex), are projected into every photograph where the depth
   test sees them, plus Gaussian click noise.

A case directory holds ``case.json`` (format v1), ``body.ply`` (the VH),
``photos/*.png`` (face, ring and held-out photographs), ``texture.json``
(the ring and held-out cameras, and each camera's true gain) and ``ground_truth/`` (``mesh.ply``: the true body in the
studio frame; ``cps.json``: true 3D CPs and noise-free projections;
``params.json``: the subject; ``studio.json``: frame transform, the ring
cameras, VH measurements).  Every length is in the case's units.  Output is
deterministic byte for byte for a seed, and written atomically (a temporary
folder beside the target is renamed over it).
"""

from __future__ import annotations

import functools
import json
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh
from PIL import Image
from scipy.ndimage import map_coordinates

from facelift.capture import lens
from facelift.capture import makehuman as mh
from facelift.capture import skin as skin_mod
from facelift.capture import subjects
from facelift.capture.vh import (
    HULL_FLAVOURS,
    MC_METHODS,
    studio_ring,
    surface_distance,
    visual_hull,
)
from facelift.errors import InputError
from facelift.geometry.cameras import Camera, look_at
from facelift.geometry.mesh import Mesh, face_normals
from facelift.geometry.units import UNITS
from facelift.io.atomic import check_output_dir, staged_dir
from facelift.io.case import placement_shortfall
from facelift.io.meshes import write_mesh
from facelift.surgery.template import load_template
from facelift.viz.render import save_png

__all__ = [
    "DEFAULT_VIEWS",
    "UNITS",
    "studio_placement",
    "face_cameras",
    "photo_scene",
    "click_points",
    "Capture",
    "capture",
    "write_capture",
    "synthesize",
    "synthesize_many",
    "derive_case",
]

#: Azimuths (degrees) of the face photographs, positive towards the subject's left.
#: Two views at +-30 degrees see each lateral CP (tragus, temple, jaw angle) once
#: only, and the far nose wing or mouth corner is often hidden, so the default
#: adds a second view on each side.
DEFAULT_VIEWS = (-60.0, -30.0, 30.0, 60.0)

# seed streams (numpy SeedSequence entropy [seed, stream])
_PLACEMENT, _CAMERAS, _CLICKS, _LOOK = 1, 2, 3, 4

# MakeHuman frame (y up, +z front) -> studio frame (z up, front -y before the heading)
_MH_TO_ZUP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


# --------------------------------------------------------------------------
# studio frame


def studio_placement(seed: int, body_V_mh: np.ndarray, *, radius: float = 0.2) -> tuple[np.ndarray, np.ndarray]:
    """Rigid map from the MakeHuman frame (metres) to the studio frame.

    The person stands on the floor (z = 0) at a random point within
    ``radius`` of the studio centre, facing a random heading.

    Parameters
    ----------
    seed : int
    body_V_mh : (n, 3) float
        The body in the MakeHuman frame, metres (for the floor height).

    Returns
    -------
    R : (3, 3) float
        Rotation; ``x_studio = R @ x_mh + t``.
    t : (3,) float
    """
    rng = np.random.default_rng([int(seed), _PLACEMENT])
    heading = rng.uniform(0.0, 2 * np.pi)
    r = radius * np.sqrt(rng.uniform())
    a = rng.uniform(0.0, 2 * np.pi)
    c, s = np.cos(heading), np.sin(heading)
    Rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    R = Rz @ _MH_TO_ZUP
    z0 = float((np.asarray(body_V_mh) @ R.T)[:, 2].min())
    t = np.array([r * np.cos(a), r * np.sin(a), -z0])
    return R, t


# --------------------------------------------------------------------------
# photographs


def face_cameras(center: np.ndarray, front: np.ndarray, left: np.ndarray, up: np.ndarray, *, views,
                 head_height: float, image_size: int = 1024, seed: int = 0, elevation_deg: float = -5.0,
                 fill: float = 0.6, dist=None) -> list[Camera]:
    """Calibrated face cameras around the face, about 0.6 to 1.0 m away.

    Parameters
    ----------
    center : (3,) float
        Point the cameras look at (the middle of the head).
    front, left, up : (3,) float
        The face's forward direction, the subject's left and world up (unit).
    views : sequence of float
        Azimuths in degrees about ``up``, 0 = frontal, positive towards the subject's left.
    head_height : float
        Height of the head (metres); the focal length makes it fill ``fill`` of the image.
    seed : int
        Jitters the distance (0.6..1.0 m) and the principal point (+-8 px).
    elevation_deg : float
        Angle above the face's horizontal plane; slightly below the face
        (-5) by default, so that the underside of the chin and the jaw line,
        where external CPs lie, are seen from two sides.
    dist : (5,) float, optional
        Lens distortion ``[k1, k2, p1, p2, k3]`` of every camera (default none).

    Returns
    -------
    list of Camera
        Square ``image_size`` images with distortion ``dist``, named ``face_left`` /
        ``face_right`` / ``face_front`` (with the angle appended when two
        views share a side).
    """
    rng = np.random.default_rng([int(seed), _CAMERAS])
    lens_dist = dist
    views = [float(v) for v in views]
    sides = ["front" if v == 0 else ("left" if v > 0 else "right") for v in views]
    names = [f"face_{s}" for s in sides]
    if len(set(names)) < len(names):
        names = [f"face_{s}" if v == 0 else f"face_{s}_{abs(v):g}" for s, v in zip(sides, views)]
    if len(set(names)) < len(names):
        raise InputError(f"synth: --views repeats an angle ({views})")
    cams = []
    e = np.radians(elevation_deg)
    for name, az in zip(names, views):
        a = np.radians(az)
        d = np.cos(a) * front + np.sin(a) * left
        d = np.cos(e) * d + np.sin(e) * up
        dist = rng.uniform(0.6, 1.0)
        f = fill * image_size * dist / head_height
        cx = (image_size - 1) / 2.0 + rng.uniform(-8.0, 8.0)
        cy = (image_size - 1) / 2.0 + rng.uniform(-8.0, 8.0)
        cams.append(look_at(name, center + dist * d, center, up, f=float(f), width=image_size,
                            height=image_size, cx=float(cx), cy=float(cy), dist=lens_dist))
    return cams


@functools.lru_cache(maxsize=1)
def _uv_per_vertex() -> np.ndarray:
    """``(19158, 2)`` one UV per vertex (the last quad corner that names it)."""
    base = mh.load_base()
    uv = np.zeros((mh.N_VERTICES, 2))
    uv[base.quads.ravel()] = base.uv.reshape(-1, 2)
    return uv


@functools.lru_cache(maxsize=4)
def _uv_mask(name: str) -> np.ndarray:
    """A MakeHuman UV mask (``textures/mpfb_{name}.jpg``) sampled at every body vertex, in [0, 1]."""
    path = mh.data_dir() / "mpfb2" / "textures" / f"mpfb_{name}.jpg"
    img = np.asarray(Image.open(path).convert("L"), dtype=np.float64) / 255.0
    h, w = img.shape
    uv = _uv_per_vertex()[: mh.BODY_VERTICES]
    return np.clip(map_coordinates(img, [(1.0 - uv[:, 1]) * h - 0.5, uv[:, 0] * w - 0.5], order=1, mode="nearest"), 0, 1)


# hm08 vertices along each eyebrow (inner end, above the lid apex, outer part), left then right
_BROW_POINTS = ((6956, 6996, 11868), (180, 222, 5260))


@functools.lru_cache(maxsize=8)
def _brow_mask(width: float = 1.0) -> np.ndarray:
    """Soft eyebrow mask on body vertices (base-mesh geometry, so it follows the subject).

    A band around the polyline through three brow-ridge vertices per side,
    extended 8 mm past the outer point, ``width`` x 10 mm wide at the inner end
    tapering to ``width`` x 5 mm, with a 2 mm soft edge; only the front of the
    head takes it.
    """
    V = mh.load_base().V[: mh.BODY_VERTICES] * 0.1  # metres
    m = np.zeros(len(V))
    for pts in _BROW_POINTS:
        P = V[list(pts)]
        ext = P[2] + 0.008 * (P[2] - P[1]) / np.linalg.norm(P[2] - P[1])
        P = np.vstack([P, ext])
        half = width * np.array([0.005, 0.0045, 0.0035, 0.0025])
        for k in range(len(P) - 1):
            a, b = P[k], P[k + 1]
            ab = b - a
            tt = np.clip(((V - a) @ ab) / (ab @ ab), 0, 1)
            d = np.linalg.norm(V - (a + tt[:, None] * ab), axis=1)
            hw = half[k] * (1 - tt) + half[k + 1] * tt
            m = np.maximum(m, np.clip((hw + 0.002 - d) / 0.002, 0, 1))
    front = V[:, 2] > V[[p for pts in _BROW_POINTS for p in pts], 2].min() - 0.02
    return m * front


@functools.lru_cache(maxsize=1)
def _surface_triangles() -> np.ndarray:
    """Body triangles without the eye and mouth cavities (for normals of the visible skin)."""
    base = mh.load_base()
    labels = mh.quad_part_labels()[base.groups["body"]]
    keep = ~np.isin(labels, mh.HEAD_CAVITY_LABELS)
    return mh.body_triangles()[np.repeat(keep, 2)]


@functools.lru_cache(maxsize=1)
def _cavity_vertices() -> tuple[np.ndarray, np.ndarray]:
    """Body vertices of the eye cavities and of the mouth cavity (UV segmentation)."""
    labels = mh.quad_part_labels()
    quads = mh.load_base().quads
    eye = np.isin(labels, ("eye_cavity.L", "eye_cavity.R"))
    mouth = labels == "mouth_cavity"
    body = np.zeros(len(labels), bool)
    body[mh.load_base().groups["body"]] = True
    return np.unique(quads[eye & body]), np.unique(quads[mouth & body])


_SKIN = {"african": (0.40, 0.26, 0.18), "asian": (0.86, 0.69, 0.55), "caucasian": (0.93, 0.76, 0.66)}
_IRIS = ((0.33, 0.20, 0.10), (0.25, 0.40, 0.60), (0.30, 0.42, 0.25), (0.45, 0.32, 0.16))


def _look(params: dict, seed: int):
    """The subject's colours from its race mix and seed: skin (3,), brow width, brow colour (3,), iris (3,)."""
    rng = np.random.default_rng([int(seed), _LOOK])
    macros = subjects.validate_params(params)["macros"]
    race = np.array([macros[r] for r in subjects.RACES], dtype=np.float64)
    race = race / race.sum()
    skin = sum(w * np.array(_SKIN[r]) for w, r in zip(race, subjects.RACES))
    skin = np.clip(skin * rng.uniform(0.95, 1.05) + rng.normal(0, 0.01, 3), 0, 1)
    brow_w = round(float(rng.uniform(0.7, 1.1)), 2)
    brow_col = np.array([0.16, 0.11, 0.07]) * rng.uniform(0.8, 1.6)
    iris = np.array(_IRIS[int(rng.integers(len(_IRIS)))])
    return skin, brow_w, brow_col, iris


def textured_scene(V_full_mh: np.ndarray, params: dict, *, seed: int = 0, texture_size: int = 2048):
    """The photographed person with a known skin texture (:mod:`facelift.capture.skin`), MakeHuman frame, metres.

    The same scene as :func:`photo_scene` (body, then two eyeballs); the body
    triangles carry MakeHuman UVs into :func:`facelift.capture.skin.skin_texture`,
    the eyeballs keep their per-vertex colours.

    Returns
    -------
    V : (n, 3) float
    F : (m, 3) int
    corner_uv : (m, 3, 2) float, NaN on the eyeballs
    texture : (S, S, 3) float, the true albedo (row 0 is ``v = 1``)
    colors : (n, 3) float, per-vertex albedo (:func:`photo_scene`'s)
    """
    V, F, C = photo_scene(V_full_mh, params, seed=seed)
    skin, brow_w, brow_col, _ = _look(params, seed)
    uv = np.full((len(F), 3, 2), np.nan)
    nb = len(mh.body_triangles())
    uv[:nb] = skin_mod.body_corner_uv()
    tex = skin_mod.skin_texture(skin, brow=_brow_mask(brow_w), brow_color=brow_col, seed=seed,
                                cavities=_cavity_vertices(), size=texture_size)
    return V, F, uv, tex, C


def photo_scene(V_full_mh: np.ndarray, params: dict, *, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The photographed person: body plus eyeballs, with albedo (MakeHuman frame, metres).

    Skin colour follows the race mix (with a small per-seed jitter); the lips
    (MakeHuman's lips UV mask) are darker and redder, the brows (where the
    eyebrow targets act) dark brown, the eye and mouth cavities dark; each
    eye is a sphere fitted to MakeHuman's eye helper, white with a coloured
    iris and a black pupil looking forward.

    Parameters
    ----------
    V_full_mh : (19158, 3) float
        :func:`facelift.capture.subjects.subject_vertices` (decimetres).

    Returns
    -------
    V : (n, 3) float, metres; vertices ``0..13379`` are the body's
    F : (m, 3) int
    colors : (n, 3) float in [0, 1]
    """
    skin, brow_w, brow_col, iris = _look(params, seed)
    Vb = np.asarray(V_full_mh[: mh.BODY_VERTICES], dtype=np.float64) * 0.1
    Fb = mh.body_triangles()
    col = np.tile(skin, (len(Vb), 1))
    lips = _uv_mask("lips")[:, None]
    col = col * (1 - lips) + lips * (skin * np.array([0.72, 0.45, 0.45]))
    lids = _uv_mask("eyelids")[:, None]
    col = col * (1 - 0.25 * lids)
    brow = _brow_mask(brow_w)[:, None]
    col = col * (1 - 0.85 * brow) + 0.85 * brow * brow_col
    eye_v, mouth_v = _cavity_vertices()
    col[eye_v] = 0.08
    col[mouth_v] = np.array([0.30, 0.10, 0.10])

    ico = trimesh.creation.icosphere(subdivisions=3)
    base = mh.load_base()
    Vs, Fs, Cs = [Vb], [Fb], [col]
    off = len(Vb)
    for g in ("helper-l-eye", "helper-r-eye"):
        P = np.asarray(V_full_mh)[np.unique(base.quads[base.groups[g]])] * 0.1
        c = P.mean(0)
        r = float(np.linalg.norm(P - c, axis=1).mean())
        U = np.asarray(ico.vertices)
        ang = np.degrees(np.arccos(np.clip(U[:, 2], -1, 1)))  # from +z (gaze)
        ec = np.tile([0.92, 0.91, 0.88], (len(U), 1))
        ec[ang < 32] = iris
        ec[ang < 13] = 0.03
        Vs.append(c + r * U)
        Fs.append(np.asarray(ico.faces, np.int64) + off)
        Cs.append(ec)
        off += len(U)
    return np.concatenate(Vs), np.concatenate(Fs), np.concatenate(Cs)


def click_points(cameras: list[Camera], cp_xyz: np.ndarray, cp_normals: np.ndarray, depth_maps: list[np.ndarray],
                 *, noise: float, seed: int, max_angle_deg: float = 84.0,
                 depth_tol: float = 0.02) -> tuple[dict, dict]:
    """Simulated CP clicks: projections plus ``N(0, noise^2)`` pixels, where visible.

    A CP is clicked in a view when its projection falls inside the image, the
    rendered depth at that pixel is not nearer than the CP by more than
    ``depth_tol * z`` (relative, so it scales with the distance: 13 mm at
    0.65 m; creases such as the lid fold over the lid margin or the lips over
    the mouth corner are 1 to 10 mm, real occluders such as the nose in front
    of the far nose wing 20 mm and more), and the skin around it (``cp_normals``,
    smoothed) faces the camera within ``max_angle_deg``.

    Parameters
    ----------
    cameras : list of Camera
    cp_xyz : (c, 3) float
        True CP positions (same frame and units as the cameras).
    cp_normals : (c, 3) float
        Surface normals at the CPs.
    depth_maps : list of (h, w) float
        Rendered depth of each photograph.

    Returns
    -------
    clicks : dict camera -> (c,) list of (2,) arrays or None (hidden)
    exact : dict camera -> (c, 2) float, the noise-free projections
    """
    rng = np.random.default_rng([int(seed), _CLICKS])
    clicks, exact = {}, {}
    cos_max = np.cos(np.radians(max_angle_deg))
    for cam, z in zip(cameras, depth_maps):
        uv = cam.project(cp_xyz)
        d = cam.depth(cp_xyz)
        noise_uv = rng.normal(0.0, noise, size=uv.shape) if noise > 0 else np.zeros_like(uv)
        ui = np.round(uv).astype(np.int64)
        inside = (ui[:, 0] >= 0) & (ui[:, 0] < cam.width) & (ui[:, 1] >= 0) & (ui[:, 1] < cam.height) & (d > 0)
        zr = np.full(len(uv), -np.inf)
        zr[inside] = z[ui[inside, 1], ui[inside, 0]]
        view = cam.center - cp_xyz
        view /= np.linalg.norm(view, axis=1, keepdims=True)
        facing = (cp_normals * view).sum(1) > cos_max
        visible = inside & (zr >= d * (1 - depth_tol)) & facing
        noisy = uv + noise_uv
        visible &= cam.in_image(noisy)
        clicks[cam.name] = [noisy[i] if visible[i] else None for i in range(len(uv))]
        exact[cam.name] = uv
    return clicks, exact


def _smooth_normals(V: np.ndarray, P: np.ndarray, *, radius: float) -> np.ndarray:
    """``(p, 3)`` unit normals of the skin around points ``P``: area-weighted face
    normals of the non-cavity body triangles whose centroid is within ``radius``.

    Vertex normals at a lid margin or a mouth corner point into the fold; the
    neighbourhood normal says which way that part of the face looks.
    """
    T = _surface_triangles()
    fn = face_normals(V, T, unit=False)
    fc = V[T].mean(1)
    out = np.empty((len(P), 3))
    for i, p in enumerate(P):  # one row per CP (tens), vectorised over faces
        n = fn[np.einsum("ij,ij->i", fc - p, fc - p) < radius * radius].sum(0)
        out[i] = n / max(np.linalg.norm(n), 1e-300)
    return out


# --------------------------------------------------------------------------
# the whole case


def _cam_json(cam: Camera, scale: float, image: str | None) -> dict:
    out = {"width": int(cam.width), "height": int(cam.height), "K": cam.K.tolist(),
           "dist": [float(d) for d in cam.dist], "R": cam.R.tolist(), "t": (cam.t * scale).tolist()}
    if image is not None:
        out["image"] = image
    return out


def _dump(path: Path, obj) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(obj, indent=2, sort_keys=True) + "\n")


def _default_modes(folder: Path) -> None:
    """Give a staged case the usual file modes (temporary files and folders are created 0600 / 0700)."""
    umask = os.umask(0)
    os.umask(umask)
    for p in [folder, *folder.rglob("*")]:
        os.chmod(p, (0o777 if p.is_dir() else 0o666) & ~umask)


def _r(x, nd=6):
    """Round floats in nested lists for compact, stable JSON."""
    if isinstance(x, (list, tuple)):
        return [_r(v, nd) for v in x]
    return round(float(x), nd)


class _Laps:
    """Seconds per step (rounded to ms), each lap measured from the end of the previous one."""

    def __init__(self):
        self.times: dict[str, float] = {}
        self._t0 = time.perf_counter()

    def __call__(self, name: str) -> None:
        t1 = time.perf_counter()
        self.times[name] = round(t1 - self._t0, 3)
        self._t0 = t1


def _check_turn(turn):
    """``(yaw, pitch)`` degrees as floats, None for no turn (or 0, 0); InputError beyond 60 degrees or not finite."""
    if turn is None:
        return None
    try:
        yaw, pitch = (float(x) for x in turn)
    except (TypeError, ValueError):
        raise InputError(f"synth: turn must be YAW,PITCH degrees, got {turn!r}") from None
    if not (np.isfinite(yaw) and np.isfinite(pitch)) or abs(yaw) > 60 or abs(pitch) > 60:
        raise InputError(f"synth: turn must be two finite angles within 60 degrees, got {turn!r}")
    return None if yaw == 0 and pitch == 0 else (yaw, pitch)


def _check_options(*, units, noise, voxel, hull, mc_method, bumps, views, lids="makehuman",
                   lid_strength=0.008) -> list[float]:
    """Refuse bad options (InputError) before any work; the face view azimuths, degrees."""
    if units not in UNITS:
        raise InputError(f"synth: units must be one of {', '.join(UNITS)}, got {units!r}")
    if noise < 0:
        raise InputError(f"synth: noise must be >= 0, got {noise}")
    if voxel <= 0:
        raise InputError(f"synth: voxel must be > 0, got {voxel}")
    if hull not in HULL_FLAVOURS:
        raise InputError(f"synth: hull must be one of {', '.join(HULL_FLAVOURS)}, got {hull!r}")
    if mc_method not in MC_METHODS:
        raise InputError(f"synth: marching-cubes method must be one of {', '.join(MC_METHODS)}, got {mc_method!r}")
    if not bumps >= 0:
        raise InputError(f"synth: bumps must be >= 0, got {bumps}")
    if lids not in subjects.LID_FLAVOURS:
        raise InputError(f"synth: lids must be one of {', '.join(subjects.LID_FLAVOURS)}, got {lids!r}")
    if not 0.0 <= lid_strength <= 0.015:
        raise InputError(f"synth: lid strength must be in [0, 15] mm, got {lid_strength * 1e3:g} mm")
    views = [float(v) for v in (DEFAULT_VIEWS if views is None else views)]
    if not views:
        raise InputError("synth: need at least one face view")
    if len(set(views)) < len(views):
        raise InputError(f"synth: --views repeats an angle ({views})")
    if any(not -180.0 < v < 180.0 for v in views):
        raise InputError(f"synth: view azimuths must be in (-180, 180) degrees, got {views}")
    return views


def _subject(seed, params, bumps, template, turn=None, hooded=0.0):
    """The person and the template: ``params``, all MakeHuman vertices (dm), the body mesh (MakeHuman
    frame, metres), the template and ``(c,)`` the MakeHuman body vertex of each template CP.  ``turn``:
    ``(yaw, pitch)`` degrees, the head turned against the body (:func:`facelift.capture.subjects.head_turn`);
    ``hooded``: the hooded lids' strength, metres (:func:`facelift.capture.subjects.hooded_lids`; 0: none)."""
    params = subjects.random_params(seed) if params is None else subjects.validate_params(params)
    V_full = subjects.subject_vertices(params)
    if bumps > 0:
        V_full = V_full + subjects.head_bumps(V_full, seed, bumps)
    if hooded > 0:
        V_full = V_full + subjects.hooded_lids(V_full, hooded)
    tpl = load_template(template)
    if tpl.source_vertex is None:
        raise InputError(f"synth: template {template!r} has no source vertices (cannot place true CPs)")
    cp_src = np.asarray(tpl.source_vertex)[np.asarray(tpl.cp_vertex)]
    if cp_src.max() >= mh.BODY_VERTICES:
        raise InputError(f"synth: template {template!r} has a CP off the MakeHuman body")
    if turn is not None and any(turn):
        if "throat" not in tpl.cp_names:
            raise InputError(f"synth: template {template!r} has no throat CP to turn the head about")
        V_full = subjects.head_turn(V_full, int(cp_src[list(tpl.cp_names).index("throat")]), *turn)
    body_mh = subjects.subject_body(params, vertices=V_full)
    return params, V_full, body_mh, tpl, cp_src


@dataclass(frozen=True, eq=False)
class _Studio:
    """The true body placed in the studio frame (metres, z up) and its directions."""

    R: np.ndarray  # (3, 3) x_studio = R @ x_mh + t
    t: np.ndarray  # (3,)
    body: Mesh  # the true body
    cps: np.ndarray  # (c, 3) the true CPs
    up: np.ndarray  # (3,) world up
    front: np.ndarray  # (3,) the way the face looks
    left: np.ndarray  # (3,) the subject's left


def _place_in_studio(seed, body_mh: Mesh, cp_src) -> _Studio:
    """The person on the studio floor (:func:`studio_placement`), with its true CPs."""
    R, t = studio_placement(seed, body_mh.V)
    Vs = body_mh.V @ R.T + t
    return _Studio(R, t, Mesh(Vs, body_mh.F), Vs[cp_src], np.array([0.0, 0.0, 1.0]),
                   R @ np.array([0.0, 0.0, 1.0]), R @ np.array([1.0, 0.0, 0.0]))


def _vh_metrics(body: Mesh, vh: Mesh) -> dict:
    """The VH's size and its distances (mm) to the true surface: skin to VH, VH to body, face to VH."""
    skin = np.unique(_surface_triangles())  # the outer skin: the eye and mouth pockets left out
    d_true = surface_distance(body.V[skin], vh)
    d_vh = surface_distance(vh.V, body)
    d_face = surface_distance(body.V[subjects.face_vertices()], vh)

    def mm(d):
        return {"mean": _r(d.mean() * 1e3, 3), "p95": _r(np.percentile(d, 95) * 1e3, 3), "max": _r(d.max() * 1e3, 3)}

    return {"vh_triangles": int(vh.n_faces), "vh_vertices": int(vh.n_vertices), "true_to_vh_mm": mm(d_true),
            "vh_to_true_mm": mm(d_vh), "face_true_to_vh_mm": mm(d_face)}


def _photograph(V_full, params, studio: _Studio, ring, *, seed, views, image_size, ring_photos, holdout_view,
                distortion=None, backdrop="flat"):
    """The colour photographs (:mod:`facelift.capture.skin`): face cameras, the held-out one and the ring.

    Returns ``cams`` (the face cameras), ``photos`` (name -> RGB, every camera
    photographed), ``depths`` (of the face cameras), ``(c, 3)`` skin normals at
    the CPs, ``extra`` (name -> Camera: the ring at the photographs' size and
    the held-out camera, ``"holdout"``) and ``gains`` (name -> (3,) exposure times
    white balance).  With ``distortion`` (``(5,)``, OpenCV's ``[k1, k2, p1, p2, k3]``) the face cameras and
    the held-out one have that lens: their photographs and depths are rendered undistorted on a larger
    canvas and warped (:mod:`facelift.capture.lens`); the ring (the VH's cameras) stays distortion-free.
    ``backdrop``: :func:`facelift.capture.skin.uneven_backdrop`'s kind, in every photograph (default flat).
    """
    up = studio.up
    Vp, Fp, UVp, tex, Cp = textured_scene(V_full, params, seed=seed)
    Vp = Vp @ studio.R.T + studio.t
    Vs = studio.body.V
    head_v = mh.head_quads(with_cavities=False)
    head_pts = Vs[np.unique(mh.load_base().quads[head_v])]
    head_h = float(np.ptp(head_pts @ up))
    cp_n = _smooth_normals(Vs, studio.cps, radius=0.06 * head_h)
    center = 0.5 * (head_pts.min(0) + head_pts.max(0))  # the head in the middle of every photograph
    cams = face_cameras(center, studio.front, studio.left, up, views=views, head_height=head_h,
                        image_size=image_size, seed=seed, dist=distortion)
    extra = {}
    if holdout_view is not None:
        (h,) = face_cameras(center, studio.front, studio.left, up, views=[holdout_view], head_height=head_h,
                            image_size=image_size, seed=seed + 7919, elevation_deg=4.0, dist=distortion)
        extra["holdout"] = Camera("holdout", h.K, h.R, h.t, h.width, h.height, dist=h.dist)
    if ring_photos:
        for c in ring:
            extra[c.name] = _half_size(c)
    light = skin_mod.studio_light(studio.front, studio.left, up)
    gains = skin_mod.photometric_gains([c.name for c in cams] + list(extra), seed)
    photos, depths = {}, []
    for cam in [*cams, *extra.values()]:
        rgb, z = _shoot(cam, lambda c: skin_mod.textured_photo(Vp, Fp, UVp, tex, Cp, c, light=light, ambient=0.4,
                                                               gain=gains[cam.name]))
        photos[cam.name] = skin_mod.uneven_backdrop(rgb, z, backdrop)
        if len(depths) < len(cams):
            depths.append(z)
    return cams, photos, depths, cp_n, extra, gains


def _shoot(cam: Camera, render):
    """``render(cam)`` -> ``(rgb, depth)``; through the lens when ``cam`` has distortion (:mod:`facelift.capture.lens`)."""
    if not cam.has_distortion:
        return render(cam)
    lens.check_distortion(cam)
    canvas = lens.canvas_camera(cam)
    rgb, z = render(canvas)
    maps = lens.distortion_maps(cam, canvas)
    return lens.distort_image(rgb, maps), lens.distort_image(np.asarray(z, np.float32), maps, nearest=True)


def _half_size(cam: Camera) -> Camera:
    """The same view at half the resolution (pixel centres kept: ``c' = (c + 1/2) / 2 - 1/2``)."""
    K = np.array(cam.K, dtype=np.float64)
    K[:2, :2] *= 0.5
    K[:2, 2] = (K[:2, 2] + 0.5) * 0.5 - 0.5
    return Camera(cam.name, K, cam.R, cam.t, int(cam.width) // 2, int(cam.height) // 2)


def _check_seen(clicks, cams, cp_names, cp_positions, *, views, min_views) -> None:
    """Refuse (InputError) photographs from which the CPs cannot be placed, or CPs seen in fewer than ``min_views``."""
    seen = np.zeros(len(cp_names), int)
    for cam in cams:
        seen += np.array([c is not None for c in clicks[cam.name]])
    if min_views is None:
        # CPs seen once or never are placed by facelift (on their ray behind the hull, or predicted);
        # refuse only a rig from which even those cannot be placed
        short = placement_shortfall(cp_positions, seen >= 2)
        if short is not None:
            raise InputError(f"synth: with views {views}, {short} (CPs seen in fewer than two photographs: "
                             f"{', '.join(f'{cp_names[i]} ({seen[i]})' for i in np.flatnonzero(seen < 2))}); "
                             f"add views (e.g. --views=-30,0,30)")
    elif np.any(seen < min_views):
        bad = [f"{cp_names[i]} ({seen[i]})" for i in np.flatnonzero(seen < min_views)]
        need = {1: "one photograph", 2: "two photographs"}.get(min_views, f"{min_views} photographs")
        raise InputError(f"synth: control points seen in fewer than {need} with views {views}: "
                         f"{', '.join(bad)}; add views (e.g. --views=-60,-30,0,30,60)")


def _case_json(cams, clicks, cp_names, *, units, template, scale) -> dict:
    """``case.json`` (format v1): the face cameras and the visible clicks."""
    return {
        "facelift_case": 1,
        "units": units,
        "body": "body.ply",
        "template": template,
        "cameras": {c.name: _cam_json(c, scale, f"photos/{c.name}.png") for c in cams},
        "points_2d": {c.name: {cp_names[i]: _r(clicks[c.name][i].tolist(), 4)
                               for i in range(len(cp_names)) if clicks[c.name][i] is not None} for c in cams},
    }


def _cps_json(cams, clicks, exact, cps, cp_src, cp_names, *, units, template, scale, noise) -> dict:
    """``ground_truth/cps.json``: true 3D CPs, their source vertices, noise-free projections, hidden CPs."""
    return {
        "units": units,
        "frame": "studio (z up, floor z = 0)",
        "template": template,
        "points": {n: (cps[i] * scale).tolist() for i, n in enumerate(cp_names)},
        "source_vertex": {n: int(cp_src[i]) for i, n in enumerate(cp_names)},
        "projections": {c.name: {n: exact[c.name][i].tolist() for i, n in enumerate(cp_names)} for c in cams},
        "hidden": {c.name: [cp_names[i] for i in range(len(cp_names)) if clicks[c.name][i] is None] for c in cams},
        "noise_px": float(noise),
    }


def _studio_json(studio: _Studio, ring, metrics, *, units, seed, scale, voxel, smooth_iterations, views,
                 image_size, hull, mc_method, bumps, distortion=None, turn=None, hooded=0.0, backdrop="flat") -> dict:
    """``ground_truth/studio.json``: frame transform, ring cameras, capture options, VH metrics."""
    out = {
        "units": units,
        "seed": int(seed),
        "makehuman_to_studio": {"note": "x_studio = s * (R @ x_makehuman_dm * 0.1 + t_m), s = 1 / metres per unit",
                                "R": studio.R.tolist(), "t_m": studio.t.tolist(), "s": scale},
        "ring": {c.name: _cam_json(c, scale, None) for c in ring},
        "voxel_m": float(voxel),
        "smooth_iterations": int(smooth_iterations),
        "views_deg": [float(v) for v in views],
        "image_size": int(image_size),
        "metrics": metrics,
    }
    # non-default capture kinds only, so that default cases keep their bytes
    if hull != "taubin":
        out["hull"] = hull
    if mc_method != "lewiner":
        out["marching_cubes"] = mc_method
    if bumps > 0:
        out["bumps_m"] = float(bumps)
    if hooded > 0:
        out["lids"] = {"flavour": "hooded", "strength_m": float(hooded)}
    if distortion is not None:
        out["distortion"] = [float(d) for d in distortion]
    if backdrop != "flat":
        out["backdrop"] = backdrop
    if turn is not None:
        out["head_turn_deg"] = {"yaw": float(turn[0]), "pitch": float(turn[1])}
    return out


@dataclass(frozen=True, eq=False)
class Capture:
    """One synthetic case in memory, in the case's units: what :func:`write_capture` writes.

    Attributes
    ----------
    body : Mesh
        The visual hull (``body.ply``).
    photos : dict
        Camera name -> ``(h, w, 3)`` photograph (``photos/{name}.png``).
    case : dict
        ``case.json``.
    true_mesh : Mesh
        The true body in the studio frame (``ground_truth/mesh.ply``).
    cps, params, studio : dict
        ``ground_truth/cps.json``, ``params.json`` and ``studio.json``.
    seed : int
    units : str
    timings_s : dict
        Seconds per step (subject, visual_hull, vh_metrics, photos, clicks).
    texture : dict or None
        ``texture.json``: the photographs for texturing only (the ring) and the
        held-out one, with each camera's photometric gain (ground truth).
    """

    body: Mesh
    photos: dict
    case: dict
    true_mesh: Mesh
    cps: dict
    params: dict
    studio: dict
    seed: int
    units: str
    timings_s: dict
    texture: dict | None = None


def _holdout_view(views) -> float:
    """Azimuth of the spare photograph: frontal, or halfway between the two views nearest to it."""
    views = sorted(float(v) for v in views)
    if 0.0 not in views:
        return 0.0
    i = views.index(0.0)
    return 0.5 * views[i + 1] if i + 1 < len(views) else 0.5 * views[i - 1]


def _texture_json(extra: dict, gains: dict, *, units, scale, holdout_view) -> dict | None:
    """``texture.json``: cameras that only texture (ring) or test it (``holdout``), images in ``photos/``."""
    if not extra:
        return None
    return {
        "facelift_texture_cameras": 1,
        "units": units,
        "cameras": {n: _cam_json(c, scale, f"photos/{n}.png") for n, c in extra.items() if n != "holdout"},
        "holdout": {n: _cam_json(c, scale, f"photos/{n}.png") for n, c in extra.items() if n == "holdout"},
        "holdout_azimuth_deg": holdout_view,
        "ground_truth": {"gains": {n: g.tolist() for n, g in sorted(gains.items())},
                         "light": "one studio light fixed in the world, Lambertian, ambient 0.4"},
    }


def capture(*, seed: int = 0, params: dict | None = None, voxel: float = 0.008, views=None, noise: float = 1.0,
            units: str = "m", image_size: int = 1024, n_ring: int = 12, smooth_iterations: int = 10,
            template: str = "makehuman", hull: str = "taubin", mc_method: str = "lewiner", bumps: float = 0.0,
            min_views: int | None = None, ring_photos: bool = True, holdout: bool = True,
            distortion=None, turn=None, lids: str = "makehuman", lid_strength: float = 0.008,
            backdrop: str = "flat") -> Capture:
    """One synthetic case with ground truth, computed and not written (:func:`write_capture` writes it).

    The parameters are those of :func:`synthesize`, which is ``capture`` then
    :func:`write_capture`; so are the errors (InputError).  ``ring_photos``
    (default on) also photographs the subject from the ring cameras at half
    their size, ``holdout`` (default on) from one spare face camera; both are
    listed in ``texture.json`` and used only for texturing and its measurement.
    """
    views = _check_options(units=units, noise=noise, voxel=voxel, hull=hull, mc_method=mc_method, bumps=bumps,
                           views=views, lids=lids, lid_strength=lid_strength)
    if backdrop not in skin_mod.BACKDROP_KINDS:
        raise InputError(f"synth: backdrop must be one of {', '.join(skin_mod.BACKDROP_KINDS)}, got {backdrop!r}")
    hooded = float(lid_strength) if lids == "hooded" else 0.0
    dist = None if distortion is None else lens.parse_distortion(distortion)
    dist = None if dist is not None and not dist.any() else dist
    scale = 1.0 / UNITS[units]
    lap = _Laps()
    # 1. the person
    turn = _check_turn(turn)
    params, V_full, body_mh, tpl, cp_src = _subject(seed, params, bumps, template, turn, hooded)
    lap("subject")
    # 2. studio frame, 3. VH from a ring of cameras
    studio = _place_in_studio(seed, body_mh, cp_src)
    ring = studio_ring(n_ring)
    vh = visual_hull(studio.body.V, studio.body.F, ring, voxel=voxel, smooth_iterations=smooth_iterations,
                     hull=hull, mc_method=mc_method)
    lap("visual_hull")
    metrics = _vh_metrics(studio.body, vh)
    lap("vh_metrics")
    # 4. photographs
    holdout_view = _holdout_view(views) if holdout else None
    cams, photos, depths, cp_n, extra, gains = _photograph(V_full, params, studio, ring, seed=seed, views=views,
                                                           image_size=image_size, ring_photos=ring_photos,
                                                           holdout_view=holdout_view, distortion=dist,
                                                           backdrop=backdrop)
    lap("photos")
    # 5. clicks
    clicks, exact = click_points(cams, studio.cps, cp_n, depths, noise=noise, seed=seed)
    _check_seen(clicks, cams, tpl.cp_names, tpl.cp_positions(), views=views, min_views=min_views)
    lap("clicks")
    names = tpl.cp_names
    return Capture(
        body=Mesh(vh.V * scale, vh.F),
        photos=photos,
        case=_case_json(cams, clicks, names, units=units, template=template, scale=scale),
        true_mesh=Mesh(studio.body.V * scale, studio.body.F),
        cps=_cps_json(cams, clicks, exact, studio.cps, cp_src, names, units=units, template=template, scale=scale,
                      noise=noise),
        params=params,
        studio=_studio_json(studio, ring, metrics, units=units, seed=seed, scale=scale, voxel=voxel,
                            smooth_iterations=smooth_iterations, views=views, image_size=image_size, hull=hull,
                            mc_method=mc_method, bumps=bumps, distortion=dist, turn=turn, hooded=hooded,
                            backdrop=backdrop),
        seed=int(seed),
        units=units,
        timings_s=lap.times,
        texture=_texture_json(extra, gains, units=units, scale=scale, holdout_view=holdout_view),
    )


def write_capture(outdir, cap: Capture) -> Path:
    """Write ``cap`` as a case folder, atomically (a staged folder renamed over ``outdir``); ``outdir / "case.json"``."""
    outdir = Path(outdir)
    with staged_dir(outdir, command="synth") as tmp:
        write_mesh(tmp / "body.ply", cap.body)
        for name, rgb in cap.photos.items():
            save_png(tmp / "photos" / f"{name}.png", rgb)
        _dump(tmp / "case.json", cap.case)
        write_mesh(tmp / "ground_truth" / "mesh.ply", cap.true_mesh)
        _dump(tmp / "ground_truth" / "cps.json", cap.cps)
        _dump(tmp / "ground_truth" / "params.json", cap.params)
        _dump(tmp / "ground_truth" / "studio.json", cap.studio)
        if cap.texture is not None:
            _dump(tmp / "texture.json", cap.texture)
        _default_modes(tmp)
    return outdir / "case.json"


def synthesize(outdir, *, seed: int = 0, params: dict | None = None, voxel: float = 0.008, views=None,
               noise: float = 1.0, units: str = "m", image_size: int = 1024, n_ring: int = 12,
               smooth_iterations: int = 10, template: str = "makehuman", hull: str = "taubin",
               mc_method: str = "lewiner", bumps: float = 0.0, min_views: int | None = None, ring_photos: bool = True,
               holdout: bool = True, distortion=None, turn=None, lids: str = "makehuman",
               lid_strength: float = 0.008, backdrop: str = "flat") -> dict:
    """Write one synthetic case with ground truth to ``outdir``.

    Parameters
    ----------
    outdir : path
        The case folder (replaced atomically if it exists).
    seed : int
        Drives the subject (unless ``params``), placement, cameras, colours, click noise.
    params : dict, optional
        Subject parameters (:func:`facelift.capture.subjects.load_params`); default
        :func:`facelift.capture.subjects.random_params` of ``seed``.
    voxel : float
        VH voxel size, metres.
    views : sequence of float, optional
        Face photograph azimuths in degrees, positive towards the subject's
        left (default :data:`DEFAULT_VIEWS`, ``[-60, -30, 30, 60]``).
    noise : float
        Click noise sigma, pixels.
    units : {"m", "dm", "cm", "mm"}
        Units of everything written.
    image_size : int
        Side of the square photographs.
    n_ring : int
        Number of studio cameras for the VH.
    hull : str
        How the VH is meshed, one of :data:`facelift.capture.vh.HULL_FLAVOURS`
        (default ``"taubin"``: signed distance, Taubin-smoothed; ``"raw"``,
        ``"blur"``, ``"laplacian"``, ``"decimated"``, ``"raw-decimated"``: see
        :func:`facelift.capture.vh.mesh_grid`).
    mc_method : {"lewiner", "lorensen"}
        scikit-image's marching-cubes variant.
    bumps : float
        Largest height (metres) of smooth random bumps added to the head
        before anything is carved or photographed
        (:func:`facelift.capture.subjects.head_bumps`): the true face is then
        no MakeHuman morph.  The ground truth includes them.  0: none.
    min_views : int or None
        ``None`` (default): write the case whenever facelift can place the
        CPs from it (CPs seen once or never are placed by the pipeline;
        :func:`facelift.io.case.placement_shortfall` is the rule).  A number:
        refuse (InputError) when a CP is clicked in fewer photographs than that.
    ring_photos : bool
        Also photograph the subject from the ring cameras (half their size) for texturing.
    holdout : bool
        Also take one spare face photograph (``holdout``) that texturing must not use.
    distortion : str or (4,) / (5,) float, optional
        Lens distortion of the face cameras and the held-out one, OpenCV's ``[k1, k2, p1, p2, k3]`` or a preset
        name (:data:`facelift.capture.lens.DISTORTION_PRESETS`): their photographs are rendered through that lens,
        ``case.json`` has it in each camera's ``dist``, and the clicks and true projections are distorted pixels.
        Default: none (the ring, which carves the VH, never has any).
    turn : (yaw, pitch) degrees, optional
        The head turned against the body before the capture (pitch +: chin down), blended over the neck
        (:func:`facelift.capture.subjects.head_turn`); the ground truth is the turned person.  Default: none.
    lids : {"makehuman", "hooded"}
        The upper lids: MakeHuman's (default), or ``"hooded"``: the skin fold between the lid margin and the brow
        hangs forward and down over the lid by up to ``lid_strength`` metres (default 8 mm; at most 15 mm), a
        smooth displacement that is no MakeHuman morph (:func:`facelift.capture.subjects.hooded_lids`).  The
        ground truth, the VH and the photographs have it; the eyeballs stay.
    backdrop : {"flat", "gradient", "vignette", "shadow", "uneven"}
        The backdrop a real studio has (:func:`facelift.capture.skin.uneven_backdrop`): flat (default), a light
        gradient, the lens's vignetting, the person's soft shadow on it, or all three.

    Returns
    -------
    dict
        Summary: paths, counts, VH metrics (mm), per-stage timings (s).

    Raises
    ------
    InputError
        Bad units, views, hull or parameters; photographs from which the CPs cannot be placed
        (:func:`facelift.io.case.placement_shortfall`), or, with ``min_views``, a CP seen in fewer
        photographs than that.

    Notes
    -----
    Builds the paper's inputs (Paper I: the VH body; III-A: photographs with
    CPs).  Studio frame: ``x_studio = R x_mh + t`` (:func:`studio_placement`);
    clicks ``q = pi(X_cp) + n``, ``n ~ N(0, noise^2 I)``, kept where visible
    (:func:`click_points`).  It is :func:`capture` (computing) then
    :func:`write_capture` (writing).
    """
    check_output_dir(outdir)  # an unusable output path fails before the work
    cap = capture(seed=seed, params=params, voxel=voxel, views=views, noise=noise, units=units, image_size=image_size,
                  n_ring=n_ring, smooth_iterations=smooth_iterations, template=template, hull=hull,
                  mc_method=mc_method, bumps=bumps, min_views=min_views, ring_photos=ring_photos, holdout=holdout,
                  distortion=distortion, turn=turn, lids=lids, lid_strength=lid_strength, backdrop=backdrop)
    t0 = time.perf_counter()
    case_path = write_capture(outdir, cap)
    timings = {**cap.timings_s, "write": round(time.perf_counter() - t0, 3)}
    return _summary(cap, case_path, timings)


def _summary(cap: Capture, case_path: Path, timings: dict) -> dict:
    """What :func:`synthesize` returns: a summary line, paths, counts, VH metrics (mm), timings (s)."""
    metrics = cap.studio["metrics"]
    clicks = {name: len(pts) for name, pts in cap.case["points_2d"].items()}
    n_cps = len(cap.cps["points"])
    total = round(sum(timings.values()), 3)
    return {
        "summary": (f"VH {metrics['vh_triangles']} triangles, true surface to VH mean "
                    f"{metrics['true_to_vh_mm']['mean']:.1f} mm; {len(clicks)} photos, {sum(clicks.values())} "
                    f"clicks of {n_cps} CPs; {total:.1f} s"),
        "case": str(case_path),
        "seed": cap.seed,
        "units": cap.units,
        "cameras": list(clicks),
        "clicks": clicks,
        "n_cps": n_cps,
        **metrics,
        "timings_s": timings,
        "total_s": total,
    }



def synthesize_many(outdir, count: int, *, first_seed: int = 0, **kw) -> list[dict]:
    """``count`` cases ``outdir/subject_000`` ... with seeds ``first_seed, first_seed + 1, ...``.

    Keyword arguments go to :func:`synthesize` (``params`` is not allowed:
    every subject is drawn from its seed).  Also writes ``outdir/index.json``.
    """
    if "params" in kw:
        raise InputError("synth --count: subjects come from seeds; do not give --subject")
    if count < 1:
        raise InputError(f"synth: --count must be >= 1, got {count}")

    outdir = Path(outdir)
    out = []
    with staged_dir(outdir, command="synth --count") as tmp:  # all subjects appear at once
        for k in range(int(count)):
            s = int(first_seed) + k
            r = synthesize(tmp / f"subject_{k:03d}", seed=s, **kw)
            r["case"] = str(outdir / f"subject_{k:03d}" / "case.json")
            out.append(r)
        _dump(tmp / "index.json", {"cases": [{"dir": f"subject_{k:03d}", "seed": int(first_seed) + k}
                                             for k in range(int(count))]})
    return out


def derive_case(src, dst, *, views, noise: float, seed: int = 0) -> Path:
    """A case with a subset of another synthetic case's photographs and fresh click noise.

    Clicks are the ground truth's noise-free projections (``ground_truth/cps.json``)
    plus ``N(0, noise^2)`` pixels, in the cameras named ``views`` only, for
    the CPs visible there (not in ``hidden``) whose noisy click stays in the
    image -- the same rule as :func:`click_points`.  The body, photographs
    and ground truth are referenced, not copied (``ground_truth`` is a
    symbolic link).  No ``points_3d``: clicks only.

    Parameters
    ----------
    src : path
        Folder of a case written by :func:`synthesize`.
    dst : path
        Folder of the new case (created; ``case.json`` is overwritten).
    views : sequence of str
        Camera names of ``src`` to keep.
    noise : float
        Click noise sigma, pixels.
    seed : int
        Noise stream.

    Returns
    -------
    Path
        ``dst / "case.json"``.
    """
    import os

    src, dst = Path(src), Path(dst)
    doc = json.loads((src / "case.json").read_text())
    gt = json.loads((src / "ground_truth" / "cps.json").read_text())
    missing = [v for v in views if v not in doc["cameras"]]
    if missing:
        raise InputError(f"derive_case: {src / 'case.json'} has no camera {missing[0]!r}")
    dst.mkdir(parents=True, exist_ok=True)
    rel = os.path.relpath(src, dst)
    rng = np.random.default_rng([int(seed), _CLICKS, 7])
    cams = {}
    clicks = {}
    for v in views:
        c = dict(doc["cameras"][v])
        if "image" in c:
            c["image"] = f"{rel}/{c['image']}"
        cams[v] = c
        hidden = set(gt["hidden"][v])
        pts = {}
        for name, uv in gt["projections"][v].items():
            q = np.asarray(uv, float) + (rng.normal(0.0, noise, 2) if noise > 0 else 0.0)
            if name not in hidden and -0.5 <= q[0] <= c["width"] - 0.5 and -0.5 <= q[1] <= c["height"] - 0.5:
                pts[name] = _r(q.tolist(), 4)
        clicks[v] = pts
    out = {**doc, "body": f"{rel}/{doc['body']}", "cameras": cams, "points_2d": clicks}
    _dump(dst / "case.json", out)
    link = dst / "ground_truth"
    if not link.exists():
        link.symlink_to(Path(rel) / "ground_truth")
    return dst / "case.json"
