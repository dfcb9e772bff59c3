"""Case files, format v1 (see ``docs/formats.md``).

A case is one JSON file naming the body mesh, the template, the calibrated
cameras and the CP clicks.  Paths inside it are relative to the file.
Loading checks everything a run needs and raises :class:`CaseError` with a
one-line message naming the field at fault; nothing is half-loaded.
"""

from __future__ import annotations

import difflib
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from facelift.geometry.cameras import Camera, lens_coefficients, lens_fold
from facelift.errors import CaseError, FaceliftError, MeshError
from facelift.geometry.mesh import Mesh, validate
from facelift.geometry.topology import (drop_membranes, edge_face_counts, edge_groups, fold_faces,
                                       non_manifold_vertices, split_non_manifold, union_labels, unique_edges)
from facelift.geometry.units import UNITS
from facelift.io.case_json import (MAX_INT_DIGITS, MAX_JSON_DEPTH, case_document, case_schema,  # noqa: F401
                                    check_case_json, read_json_strict)
from facelift.io.case_json import check_length as _check_len
from facelift.io.images import exif_orientation
from facelift.io.meshes import read_mesh
from facelift.surgery.template import load_template

__all__ = ["Case", "load_case", "mask_paths", "case_schema", "UNITS", "check_case_json", "read_json_strict", "case_inputs",
           "placement_shortfall", "principal_extents", "MIN_ANCHORS", "MIN_SPAN"]

# A reconstructed person is between these heights (metres); used to catch a wrong "units".
PLAUSIBLE_HEIGHT_M = (0.3, 3.0)
# A click may lie at most this fraction of the image size outside the image.
IMAGE_MARGIN = 0.1
# Sane ranges, checked before any work (a wrong number must not become a traceback or a 2.7 TiB figure).
MAX_IMAGE_SIDE = 65_536       # pixels
MAX_IMAGE_PIXELS = 89_478_485  # PIL's decompression-bomb limit (Image.MAX_IMAGE_PIXELS), for photos and cameras
FOCAL_RANGE = (0.01, 1000.0)  # focal length / image size (fisheye ... long telephoto)
MAX_DIST_COEFF = 1e4          # |k1|, |k2|, |p1|, |p2|, |k3| and OpenCV's longer vector's terms
MAX_COORD_M = 1e4             # |t|, |points_3d| in metres (10 km)


#: :func:`_split_sheets` removes a decimation's folds (:func:`facelift.geometry.topology.fold_faces`) when they are
#: at most this share of the body's faces (trial 15: 0.3-0.5 % on binary-voxel hulls decimated by
#: fast-simplification); more is a broken surface, refused naming an edge
FOLD_FACES_MAX = 0.02
#: rounds of :func:`_drop_folds` (removing a fold's faces can leave a neighbour's edge unpaired)
FOLD_ROUNDS = 6


def _drop_folds(V, F):
    """``(F', n_removed, where (k, 3), split)``: ``F`` (membranes dropped) without a decimation's folds, in rounds
    until :func:`facelift.geometry.topology.split_non_manifold` leaves no edge of more than two faces: the faces on
    edges that do not pair into sheets (:func:`facelift.geometry.topology.fold_faces`), then those on edges that pair
    but stay shared once the sheets are split (a fold through its neighbours, not two voxels touching); ``where``:
    the removed faces' centroids; ``split``: :func:`~facelift.geometry.topology.split_non_manifold` of ``F'`` (None
    if it cannot pair them; computed once, for the caller).  The holes they leave are closed by the surgery's first stage
    (:func:`facelift.surgery.pipeline.close_body`).  ``F`` as it was when it has none."""
    gone, split = [], None
    for _ in range(FOLD_ROUNDS):
        bad = fold_faces(V, F)
        if not bad.any():
            try:
                split = split_non_manifold(V, F)
            except MeshError:
                break
            _, he_edge = unique_edges(split[1])
            bad = (np.bincount(he_edge)[he_edge] > 2).reshape(3, -1).any(axis=0)
            if not bad.any():
                break
            split = None
        gone.append(V[F[bad]].mean(axis=1))
        F = F[~bad]
    if split is None:  # the rounds ran out (or the sheets do not pair): split as it is, for the caller to judge
        try:
            split = split_non_manifold(V, F)
        except MeshError:
            pass
    where = np.vstack(gone) if gone else np.zeros((0, 3))
    return F, len(where), where, split


#: :func:`load_case` refuses a body more than this share of whose triangles have no area (coordinates rounded so
#: coarsely that vertices coincide: trial 15's ASCII PLY rounded to 1 cm, 48 %; raw binary-voxel hulls 0-0.3 %)
MAX_ZERO_AREA_SHARE = 0.1


def _check_precision(body: Mesh, name: str) -> None:
    """One line when most of the body's triangles collapsed: its coordinates were written with too few digits."""
    if body.n_faces == 0:
        return
    V, F = body.V, body.F
    a = np.linalg.norm(np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]), axis=1)
    zero = int((a <= 1e-12 * max(float(np.ptp(V, axis=0).max()), 1e-300) ** 2).sum())
    if zero <= MAX_ZERO_AREA_SHARE * len(F):
        return
    steps = [np.diff(np.unique(V[:, k])) for k in range(3)]
    step = min((float(d[d > 0].min()) for d in steps if (d > 0).any()), default=0.0)
    raise CaseError(f"{name}: {zero} of {len(F)} triangles ({100 * zero / len(F):.0f} %) have no area: its coordinates "
                    f"look rounded to {step * 1000:.3g} mm (vertices coincide); export the body with more digits "
                    f"(a binary PLY keeps them all)")


#: :func:`pieces_warning`: a piece nearer the person's surface than this (metres) is said to touch it
PIECE_TOUCH_M = 0.01
#: :func:`pieces_warning` measures distances to at most this many of the person's vertices (evenly taken)
PIECE_SAMPLE = 200_000


def pieces_warning(V: np.ndarray, F: np.ndarray, name: str) -> str | None:
    """One line on a body file's pieces besides the person's, or None when it is one piece.

    A visual hull carved from a studio's silhouettes holds whatever else the cameras saw (a stand, a prop, a second
    person, a speck the mesher left).  The surgery works on the person's piece (the one holding the head) and carries
    the others into the result; nothing in the paper's method needs them gone, but a user should know they are
    there.  Counted on the file as read (vertex-connected pieces), before the loader's own repairs split sheets or
    drop folded faces; the person is the largest piece.  Said: how many, the largest's triangles and longest side,
    and whether the nearest touches (within :data:`PIECE_TOUCH_M`) or lies inside the person's surface (facelift
    does not join them: where they meet near the face the result may not be valid), else how far it lies.
    """
    import igl
    from scipy.spatial import cKDTree

    F = np.asarray(F, np.int64)
    if len(F) == 0:
        return None
    lab = union_labels(len(V), np.concatenate([F[:, 0], F[:, 1]]), np.concatenate([F[:, 1], F[:, 2]]))
    pieces, inv, n_faces = np.unique(lab[F[:, 0]], return_inverse=True, return_counts=True)
    k = len(pieces) - 1
    if k == 0:
        return None
    person = int(np.argmax(n_faces))
    Fp = F[inv == person]
    Vp = V[np.unique(Fp)]
    tree = cKDTree(Vp[:: max(1, -(-len(Vp) // PIECE_SAMPLE))])
    order = [i for i in np.argsort(-n_faces, kind="stable") if i != person]
    big = order[0]
    across = float(np.ptp(V[np.unique(F[inv == big])], axis=0).max())
    near, inside = np.inf, False
    for i in order[:50]:  # the largest pieces (a speck cloud's distance is its nearest of those)
        vi = np.unique(F[inv == i])
        near = min(near, float(tree.query(V[vi], k=1)[0].min()))
        if not inside:
            w = igl.winding_number(np.ascontiguousarray(V, dtype=np.float64), np.ascontiguousarray(Fp),
                                   np.ascontiguousarray(V[vi[:1]], dtype=np.float64))
            inside = bool(np.abs(w[0]) > 0.5)
    what = f"{'the largest ' if k > 1 else ''}{int(n_faces[big])} triangles, {1e3 * across:.0f} mm across"
    s, are = ("s", "are") if k > 1 else ("", "is")
    if inside or near < PIECE_TOUCH_M:
        where = "lies inside the person's surface" if inside else "touches the person's surface"
        return (f"{name}: {k} separate piece{s} besides the person's ({what}; {'one' if k > 1 else 'it'} {where}): "
                f"facelift does not join them, so where they meet near the face the result may not be valid; "
                f"remove {'them' if k > 1 else 'it'} from the body if {'they are' if k > 1 else 'it is'} not part "
                f"of the person")
    return (f"{name}: {k} separate piece{s} besides the person's ({what}; the nearest {1e3 * near:.0f} mm from the "
            f"person) {are} kept unchanged in the result; remove {'them' if k > 1 else 'it'} from the body if "
            f"{'they are' if k > 1 else 'it is'} not part of the person")


def _split_sheets(body: Mesh, name: str) -> Mesh:
    """``body`` with edges of more than two faces and bow-tie vertices split into separate sheets
    (:func:`facelift.geometry.topology.split_non_manifold`: marching cubes on binary voxels makes them where two
    voxels touch along an edge or at a corner), told in one warning naming where; the body as it was if it has
    none, or if they cannot be paired (then the manifold check refuses it, naming the edge)."""
    F0 = drop_membranes(body.F)
    fins = len(body.F) - len(F0)
    F0, folds, where_folds, split = _drop_folds(body.V, F0)
    if folds > FOLD_FACES_MAX * len(body.F) or split is None:
        return body  # more than a few folds, or sheets that do not pair: refused as it is, naming the edge
    V, F, cut, copied = split
    if len(F) and (edge_face_counts(F)[1].max() > 2 or len(non_manifold_vertices(F, len(V)))):
        return body  # not two sheets touching: refused as it is, naming the edge
    where = V[len(body.V):]  # the copies (empty if only fins were dropped)
    at = ", ".join(f"({p[0]:.3g}, {p[1]:.3g}, {p[2]:.3g})" for p in where[:3])
    what = [f"{fins // 2} zero-thickness fins (face pairs back to back) dropped"] if fins else []
    if folds:
        at_f = ", ".join(f"({p[0]:.3g}, {p[1]:.3g}, {p[2]:.3g})" for p in where_folds[:3])
        what.append(f"{folds} faces folded over their neighbours (on edges of four or more faces that are not two sheets "
                    f"touching, as a decimation leaves them) removed, their holes closed by the surgery (at {at_f}"
                    f"{' ...' if len(where_folds) > 3 else ''} m)")
    if cut or copied:
        what.append(f"{cut} edges and {copied} vertices where two sheets touch split into separate sheets "
                    f"({len(V) - len(body.V)} vertices copied{', at ' + at if at else ''}{' ...' if len(where) > 3 else ''} m)")
    lead = ("non-manifold where two parts touch (as binary voxels meshed by marching cubes leave them)"
            if not folds else "non-manifold (repaired)")
    warnings.warn(f"{name}: {lead}: " + "; ".join(what))
    return body.with_(V=V, F=F)


def _did_you_mean(name: str, known) -> str:
    """``"; did you mean 'x'?"`` for the known name nearest a misspelt one (case and separators ignored), else ``""``."""
    def norm(s):
        return str(s).lower().replace("-", "_").replace(" ", "_")

    by_norm = {norm(k): k for k in known}
    if norm(name) in by_norm:
        return f"; did you mean '{by_norm[norm(name)]}'?"
    close = difflib.get_close_matches(norm(name), list(by_norm), n=1, cutoff=0.75)
    return f"; did you mean '{by_norm[close[0]]}'?" if close else ""

#: The fewest CPs with a 3D position from >= 2 photographs (or ``points_3d``)
#: that place the mask, and the least spread they need: the RMS extent of
#: their template positions along their second principal axis, as a fraction
#: of that of all the template's CPs.  Measured in ``benchmarks/bench_views.py``
#: (results/views.md): with fewer anchors, or anchors bunched together or
#: along a line (only the eyes: 0.08), the mean face error can exceed half the
#: visual hull's; 4 anchors spread >= 0.4 keep it within.  A plane of anchors
#: (the midline CPs) is enough.
MIN_ANCHORS = 4
MIN_SPAN = 0.4


def principal_extents(P: np.ndarray) -> np.ndarray:
    """(3,) singular values of the centred points / sqrt(n): RMS extents along the principal axes."""
    P = np.asarray(P, float)
    if len(P) == 0:
        return np.zeros(3)
    s = np.linalg.svd(P - P.mean(0), compute_uv=False) / np.sqrt(len(P))
    return np.pad(s, (0, 3 - len(s)))


def placement_shortfall(template_cps: np.ndarray, anchored: np.ndarray) -> str | None:
    """Why the anchored CPs cannot place the mask, or None when they can.

    Parameters
    ----------
    template_cps : (c, 3) float, the template's CP positions
    anchored : (c,) bool, CPs with a 3D position from >= 2 photographs or ``points_3d``

    Notes
    -----
    The template is placed by a similarity fitted to the anchors
    (:func:`facelift.surgery.triangulate.fit_template_predictor`); every other
    CP is put where it predicts (:func:`facelift.surgery.triangulate.place_cps`).
    That needs at least :data:`MIN_ANCHORS` anchors whose template positions
    are spread in two directions (a line of CPs leaves the rotation about it
    free; a bunch of CPs extrapolates badly): the RMS extent along their second
    principal axis at least :data:`MIN_SPAN` times that of all the CPs.
    """
    anchored = np.asarray(anchored, bool)
    k = int(anchored.sum())
    if k < MIN_ANCHORS:
        return f"{k} CP(s) have a 3D position from two or more photographs; at least {MIN_ANCHORS} are needed"
    full = principal_extents(template_cps)
    spread = principal_extents(np.asarray(template_cps)[anchored])[1] / max(full[1], 1e-300)
    if spread < MIN_SPAN:
        return (f"the {k} CPs seen in two or more photographs lie too close together or along a line "
                f"(spread {spread:.2f} of the face's, at least {MIN_SPAN:g} is needed)")
    return None


@dataclass(frozen=True)
class Case:
    """A loaded, checked case.  Lengths are metres.

    Attributes
    ----------
    path : the case file
    units : the unit declared in the file; ``scale`` converts it to metres
    body : the low-resolution body mesh (metres)
    template : :class:`facelift.surgery.template.Template`
    cameras : name -> :class:`Camera` (t in metres)
    points_2d : camera name -> {CP name -> (2,) pixels}
    points_3d : CP name -> (3,) metres (given positions skip triangulation)
    up : (3,) world up override, or None
    """

    path: Path
    units: str
    scale: float
    body: Mesh
    body_path: Path
    template: object
    cameras: dict
    points_2d: dict
    points_3d: dict
    up: np.ndarray | None = None
    raw: dict = field(default_factory=dict, repr=False, compare=False)
    #: the body's boundary edges (0: closed; None: not counted); a body with holes is closed by the surgery's first stage
    body_boundary_edges: int | None = field(default=None, repr=False, compare=False)
    #: ``id`` of the face array ``body_boundary_edges`` was counted on: a case whose body was replaced since
    #: (``dataclasses.replace``) has its count ignored (:meth:`body_known_closed`)
    counted_faces_id: int | None = field(default=None, repr=False, compare=False)

    def body_known_closed(self) -> bool:
        """Whether the body was counted closed at load and is still the body counted."""
        return self.body_boundary_edges == 0 and self.counted_faces_id == id(self.body.F)

    @property
    def dir(self) -> Path:
        return self.path.parent


def _check_camera(name, cam: dict, label: str, scale: float) -> Camera:
    where = f"{label}: cameras.{name}"
    K = np.asarray(cam["K"], float)
    R = np.asarray(cam["R"], float)
    t = np.asarray(cam["t"], float) * scale
    if not np.all(np.isfinite(K)) or not np.all(np.isfinite(R)) or not np.all(np.isfinite(t)):
        raise CaseError(f"{where}: K, R and t must be finite numbers")
    w, h = int(cam["width"]), int(cam["height"])
    if max(w, h) > MAX_IMAGE_SIDE or w * h > MAX_IMAGE_PIXELS:
        raise CaseError(f"{where}.width: a {w}x{h} image is beyond facelift's limits "
                        f"({MAX_IMAGE_SIDE} pixels a side, {MAX_IMAGE_PIXELS / 1e6:.0f} MP)")
    if K[0, 0] <= 0 or K[1, 1] <= 0:
        raise CaseError(f"{where}.K: focal lengths must be positive (fx={K[0, 0]:g}, fy={K[1, 1]:g})")
    size = max(w, h)
    lo, hi = FOCAL_RANGE
    for i, nm in ((0, "fx"), (1, "fy")):
        if not lo * size <= K[i, i] <= hi * size:
            raise CaseError(f"{where}.K: {nm} = {K[i, i]:g} px is not a camera's focal length for a {w}x{h} image "
                            f"(expected {lo * size:g} .. {hi * size:g})")
    if not (-w <= K[0, 2] <= 2 * w and -h <= K[1, 2] <= 2 * h) or abs(K[0, 1]) > K[0, 0]:
        raise CaseError(f"{where}.K: principal point ({K[0, 2]:g}, {K[1, 2]:g}) or skew {K[0, 1]:g} is far off "
                        f"a {w}x{h} image")
    if np.abs(t).max() > MAX_COORD_M:
        raise CaseError(f"{where}.t: {np.abs(t).max():.3g} m from the origin; is t in the case's units?")
    if not np.allclose(K[2], [0, 0, 1]) or abs(K[1, 0]) > 0 or abs(K[2, 0]) > 0:
        raise CaseError(f"{where}.K: must be upper triangular with last row [0, 0, 1]")
    if np.abs(R.T @ R - np.eye(3)).max() > 1e-5 or np.linalg.det(R) < 0:
        raise CaseError(f"{where}.R: not a rotation matrix (R^T R != I or det(R) = {np.linalg.det(R):.3f})")
    # re-orthonormalise the tiny residual so downstream math is exact
    U, _, Vt = np.linalg.svd(R)
    R = U @ Vt
    dist = cam.get("dist")
    if dist is not None:
        d = np.asarray(dist, float)
        if not np.all(np.isfinite(d)) or np.abs(d).max() > MAX_DIST_COEFF:
            raise CaseError(f"{where}.dist: coefficients must be finite and at most {MAX_DIST_COEFF:g} in size")
        try:
            full = lens_coefficients(d)
        except ValueError as e:
            raise CaseError(f"{where}.dist: {e}") from None
        if full.size > 5:  # the rational model's denominator must not reach 0 inside the photograph
            cx = (np.array([-0.5, w - 0.5]) - K[0, 2]) / K[0, 0]
            cy = (np.array([-0.5, h - 0.5]) - K[1, 2]) / K[1, 1]
            r2 = np.linspace(0.0, 1.05 * float(np.max(cx ** 2) + np.max(cy ** 2)), 512)
            k4, k5, k6 = full[5:8]
            if np.min(1 + r2 * (k4 + r2 * (k5 + r2 * k6))) <= 0:
                raise CaseError(f"{where}.dist: the rational model's denominator 1 + k4 r^2 + k5 r^4 + k6 r^6 reaches "
                                "0 inside the photograph: not a lens; check the coefficients' order")
    image = cam.get("image")
    out = Camera(name=name, K=K, R=R, t=t, width=int(cam["width"]), height=int(cam["height"]),
                 dist=None if dist is None else np.asarray(dist, float), image=image)
    fold = lens_fold(out)
    if fold is not None:
        raise CaseError(f"{where}.dist: the lens model folds back inside the photograph (two rays on one pixel, "
                        f"{fold:.2f} focal lengths from its centre): check the coefficients and their order")
    return out


def _check_photo(path: Path, width: int, height: int, where: str) -> int | None:
    """The photo opens, is no decompression bomb and has the camera's size; only its header is read.  Returns its
    EXIF orientation tag when it has one other than 1 (the pixels are used as stored; the caller tells), else None."""
    import warnings as _w

    from PIL import Image, UnidentifiedImageError

    _check_len(path, where)
    try:
        with _w.catch_warnings():
            _w.simplefilter("error", Image.DecompressionBombWarning)
            with Image.open(path) as im:
                w, h = im.size
                if w * h > MAX_IMAGE_PIXELS:
                    raise Image.DecompressionBombError("too many pixels")
                im.verify()  # structure and checksums, without decoding the pixels (first: Pillow's rule)
            with Image.open(path) as im:  # (the header again: a verified image cannot be read further)
                orientation = exif_orientation(im)
    except (Image.DecompressionBombError, Image.DecompressionBombWarning):
        raise CaseError(f"{where}: the photo claims more than {MAX_IMAGE_PIXELS} pixels (a decompression bomb?)") from None
    except UnidentifiedImageError:
        raise CaseError(f"{where}: '{path.name}' is not an image facelift can read") from None
    except PermissionError:
        raise CaseError(f"{where}: '{path.name}' cannot be read (permission denied)") from None
    except (OSError, SyntaxError, ValueError) as e:
        raise CaseError(f"{where}: '{path.name}' is damaged ({str(e).splitlines()[0][:80] if str(e) else type(e).__name__})") from None
    turned = orientation in (5, 6, 7, 8)  # EXIF orientations that swap width and height when shown
    if (w, h) != (width, height):
        if turned and (h, w) == (width, height):
            raise CaseError(f"{where}: the photo is {w}x{h} pixels as stored and {h}x{w} as shown (its EXIF "
                            f"orientation tag, {orientation}, turns it), and the camera says {width}x{height}: "
                            f"facelift reads the stored pixels; save the photo upright with its pixels turned "
                            f"(e.g. exiftran -ai, or Pillow's ImageOps.exif_transpose) or calibrate and click the "
                            f"stored pixels")
        raise CaseError(f"{where}: the photo is {w}x{h} pixels but the camera says width x height = {width}x{height}")
    return None if orientation in (1, None) else orientation


#: how viewers show a photo with each EXIF orientation tag (2-8; 1: as stored)
_ORIENTATION_SHOWN = {2: "mirrored", 3: "upside down", 4: "mirrored upside down", 5: "mirrored and turned",
                      6: "turned a quarter clockwise", 7: "mirrored and turned", 8: "turned a quarter anticlockwise"}


def _figure_name(name: str) -> str:
    """The file-name form of a camera name (as the report's ``fig_photo_<name>.png``): collisions are refused."""
    return "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in name).lower()


def _check_body_geometry(body: Mesh, cams: dict, label: str, bref: str) -> None:
    """The body is not inside out, and every camera looks at it."""
    V, F = body.V, body.F
    a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    centre = 0.5 * (V.max(0) + V.min(0))
    vol = float(np.einsum("ij,ij->i", a - centre, np.cross(b - centre, c - centre)).sum() / 6.0)
    if vol < 0:
        raise CaseError(f"{label}: body '{bref}': the mesh is inside out (its faces are wound clockwise seen from "
                        f"outside: signed volume {vol:.3g} m^3); flip its faces")
    for n, cam in cams.items():
        z = (cam.R @ centre + cam.t)[2]
        if z <= 0:
            raise CaseError(f"{label}: cameras.{n}.R: the body lies behind the camera (depth {z:.3g} m); "
                            "is R world-to-camera (OpenCV), not camera-to-world?")


def _check_enough_views(template, nviews: dict, p3: dict, p2: dict, label: str) -> None:
    """CPs seen in fewer than two photographs are placed by the pipeline; refuse only when too few are anchored.

    An anchor is a CP clicked in >= 2 photographs or given in ``points_3d``;
    :func:`placement_shortfall` says how many,
    spread how widely, place the mask.  The error names the CPs to click again.
    """
    names = template.cp_names
    anchored = np.array([cp in p3 or nviews[cp] >= 2 for cp in names])
    short = placement_shortfall(template.cp_positions(), anchored)
    if short is None:
        return
    views = [c for c in p2 if p2[c]]
    if len(views) < 2 and not p3:
        raise CaseError(f"{label}: points_2d: clicks in {len(views)} view(s); at least two calibrated views are needed")
    one = [cp for cp, a in zip(names, anchored) if not a and nviews[cp] == 1]
    none = [cp for cp, a in zip(names, anchored) if not a and nviews[cp] == 0]
    what = "; ".join(p for p in (("clicked in one photograph: " + ", ".join(one)) if one else "",
                                 ("clicked in none: " + ", ".join(none)) if none else "") if p)
    raise CaseError(f"{label}: points_2d: {short} to place the mask; click these CPs in a second photograph "
                    f"(or give them in points_3d): {what}")


def load_case(path, *, check_body: bool = True, require_clicks: bool = True) -> Case:
    """Read and check a case file.

    ``require_clicks=False`` accepts a case whose clicks cannot place the mask
    yet (none at all, say): ``facelift detect`` and ``run --auto`` add them.

    Raises
    ------
    CaseError
        For every malformed or inconsistent field (the message names it).
    """
    path, label, doc = case_document(path)
    units = doc["units"]
    scale = UNITS[units]
    base = path.parent

    # template
    tref = doc["template"]
    tpath = (base / tref) if ("/" in tref or tref.endswith(".json")) else tref
    try:
        template = load_template(tpath)
    except FaceliftError as e:
        raise CaseError(f"{label}: template: {e}") from None
    cp_names = set(template.cp_names)

    # cameras
    cams = {n: _check_camera(n, c, label, scale) for n, c in doc["cameras"].items()}
    seen = {}
    for n in cams:
        other = seen.setdefault(_figure_name(n), n)
        if other != n:
            raise CaseError(f"{label}: cameras.{n}: the name differs from camera '{other}' only by punctuation or "
                            "case; they would share files (fig_photo_*.png): rename one")
    tagged = {}
    for n, c in doc["cameras"].items():
        if "image" in c:
            _check_len(base / c["image"], f"{label}: cameras.{n}.image")
            if not (base / c["image"]).is_file():
                raise CaseError(f"{label}: cameras.{n}.image: no such file '{c['image']}'")
            o = _check_photo(base / c["image"], int(c["width"]), int(c["height"]), f"{label}: cameras.{n}.image")
            if o is not None:
                tagged[n] = o
        if "mask" in c:  # the person's silhouette, given (the silhouette fit's alternative to keying)
            _check_len(base / c["mask"], f"{label}: cameras.{n}.mask")
            if not (base / c["mask"]).is_file():
                raise CaseError(f"{label}: cameras.{n}.mask: no such file '{c['mask']}'")
            _check_photo(base / c["mask"], int(c["width"]), int(c["height"]), f"{label}: cameras.{n}.mask")
    if tagged:  # one line for all of them
        o = sorted(set(tagged.values()))
        warnings.warn(f"{label}: cameras: {len(tagged)} photo{'s carry' if len(tagged) > 1 else ' carries'} an EXIF "
                      f"orientation tag ({', '.join(f'{k}: viewers show it {_ORIENTATION_SHOWN[k]}' for k in o)}: "
                      f"{', '.join(sorted(tagged))}); facelift reads the pixels as stored, as the cameras' width and "
                      f"height say: their calibration and clicks must be of the stored pixels")
    cams = {n: (Camera(name=c.name, K=c.K, R=c.R, t=c.t, width=c.width, height=c.height, dist=c.dist,
                       image=str(base / c.image)) if c.image else c) for n, c in cams.items()}

    # clicks
    p2 = {}
    for cam_name, clicks in doc["points_2d"].items():
        if cam_name not in cams:
            raise CaseError(f"{label}: points_2d.{cam_name}: unknown camera '{cam_name}'{_did_you_mean(cam_name, cams)} "
                            f"(cameras: {', '.join(sorted(cams))})")
        cam = cams[cam_name]
        out = {}
        for cp, uv in clicks.items():
            if cp not in cp_names:
                raise CaseError(f"{label}: points_2d.{cam_name}.{cp}: unknown CP '{cp}'{_did_you_mean(cp, cp_names)} "
                                f"(template '{template.name}')")
            uv = np.asarray(uv, float)
            if not np.all(np.isfinite(uv)):
                raise CaseError(f"{label}: points_2d.{cam_name}.{cp}: not a finite pixel position")
            m = IMAGE_MARGIN * max(cam.width, cam.height)
            if not cam.in_image(uv[None], margin=m)[0]:
                raise CaseError(f"{label}: points_2d.{cam_name}.{cp}: ({uv[0]:g}, {uv[1]:g}) is far outside the "
                                f"{cam.width}x{cam.height} image")
            out[cp] = uv
        p2[cam_name] = out
    p3 = {}
    for cp, xyz in doc.get("points_3d", {}).items():
        if cp not in cp_names:
            raise CaseError(f"{label}: points_3d.{cp}: unknown CP '{cp}'{_did_you_mean(cp, cp_names)} "
                            f"(template '{template.name}')")
        p3[cp] = np.asarray(xyz, float) * scale
        if not np.all(np.isfinite(p3[cp])) or np.abs(p3[cp]).max() > MAX_COORD_M:
            raise CaseError(f"{label}: points_3d.{cp}: not a finite position within {MAX_COORD_M:g} m of the origin")
    nviews = {cp: sum(cp in c for c in p2.values()) for cp in template.cp_names}
    if require_clicks:
        _check_enough_views(template, nviews, p3, p2, label)
    up = None
    if "up" in doc:
        up = np.asarray(doc["up"], float)
        if not np.all(np.isfinite(up)) or np.abs(up).max() > 1e6:
            raise CaseError(f"{label}: up: must be a finite vector")
        up = up / np.abs(up).max() if np.abs(up).max() > 0 else up
        if np.linalg.norm(up) == 0:
            raise CaseError(f"{label}: up: must be a non-zero vector")
        up = up / np.linalg.norm(up)

    # body
    body_path = base / doc["body"]
    _check_len(body_path, f"{label}: body")
    try:
        body = read_mesh(body_path, name=f"{label}: body '{doc['body']}'")
    except FaceliftError as e:
        raise CaseError(str(e)) from None
    body = body.with_(V=body.V * scale)
    _check_precision(body, f"{label}: body '{doc['body']}'")
    groups = None
    if check_body:
        pieces = pieces_warning(body.V, body.F, f"{label}: body '{doc['body']}'")
        if pieces:
            warnings.warn(pieces)
        try:
            try:
                # (the body's edges grouped once: the checks and the boundary count below share them)
                groups = edge_groups(body.F)
                validate(body, require=("nonempty", "manifold"), name=f"{label}: body '{doc['body']}'", groups=groups)
            except MeshError as e:  # two sheets touching (binary voxels): split, checked again
                if "non-manifold" not in str(e):
                    raise
                body = _split_sheets(body, f"{label}: body '{doc['body']}'")
                groups = edge_groups(body.F)
                validate(body, require=("nonempty", "manifold"), name=f"{label}: body '{doc['body']}'", groups=groups)
        except FaceliftError as e:
            hint = ""
            if "non-manifold" in str(e):
                n_e = int((edge_face_counts(body.F)[1] > 2).sum())
                n_v = len(non_manifold_vertices(body.F, body.n_vertices))
                what = " and ".join(f"{n} {k}" for n, k in ((n_e, "such edges"), (n_v, "such vertices")) if n)
                folded = _drop_folds(body.V, drop_membranes(body.F))[1] if n_e else 0  # (the count only)
                if folded > FOLD_FACES_MAX * len(body.F):
                    what += (f" in all, {folded} faces folded over their neighbours: more than facelift removes "
                             f"({100 * FOLD_FACES_MAX:g} % of the body)")
                else:
                    what += " in all"
                hint = (f" ({what}: a decimation or merge that broke the surface; repair it first, e.g."
                        f" MeshLab's Repair non Manifold Edges and Vertices, or decimate preserving topology)")
            raise CaseError(str(e) + hint) from None
    n_boundary = int((groups.count == 1).sum()) if check_body else None
    ext = body.V.max(0) - body.V.min(0)
    height = float(ext.max())
    lo, hi = PLAUSIBLE_HEIGHT_M
    if not lo <= height <= hi:
        guess = [u for u, s in UNITS.items() if lo <= height / scale * s <= hi]
        hint = f"; did you mean \"{guess[0]}\"?" if guess else ""
        raise CaseError(f"{label}: units: with units \"{units}\" the body is {height:.3g} m tall, not a person{hint}")
    # cameras must be at a human distance from the body (catches t in other units)
    centre = 0.5 * (body.V.max(0) + body.V.min(0))
    for n, c in cams.items():
        d = float(np.linalg.norm(c.center - centre))
        if not 0.05 * height <= d <= 100 * height:
            raise CaseError(f"{label}: cameras.{n}.t: the camera is {d:.3g} m from a {height:.2f} m body; "
                            f"is t in \"{units}\"?")
    for cp, X in p3.items():
        if np.any(X < body.V.min(0) - 0.5 * height) or np.any(X > body.V.max(0) + 0.5 * height):
            raise CaseError(f"{label}: points_3d.{cp}: lies far outside the body; is it in \"{units}\"?")
    _check_body_geometry(body, cams, label, doc["body"])
    return Case(path=path, units=units, scale=scale, body=body, body_path=body_path, template=template,
                cameras=cams, points_2d=p2, points_3d=p3, up=up, raw=doc, body_boundary_edges=n_boundary,
                counted_faces_id=id(body.F) if n_boundary is not None else None)


def mask_paths(case) -> dict:
    """camera name -> the silhouette mask the case gives for it (``cameras.NAME.mask``, resolved), for the cameras
    that have one: the photo stages and the texture use it instead of keying the photograph."""
    raw = case.raw.get("cameras", {}) if isinstance(case.raw, dict) else {}
    return {n: case.dir / c["mask"] for n, c in raw.items() if isinstance(c, dict) and "mask" in c}


def case_inputs(case: Case) -> list:
    """``(what, path)`` of every file a run of ``case`` reads: an output folder must hold none of them."""
    out = [("the case", case.path), ("the body", case.body_path)]
    out += [(f"the photo of camera '{n}'", c.image) for n, c in case.cameras.items() if c.image]
    out += [(f"the mask of camera '{n}'", m) for n, m in mask_paths(case).items()]
    tpath = getattr(case.template, "path", None)
    if tpath is not None:
        out.append(("the template", tpath))
    return out
