"""The photographs' silhouettes as a constraint on the reshaped mask (issue 11: the profile of nose, lips and chin).

An improvement of ours (not in the paper).  Between the CPs the mask keeps the
template's shape (warped by the pyramids, paper III-B, and held inside the visual
hull); the hull's 6-12 mm voxels cannot give the profile of the nose, the lips
or the chin.  The face photographs, the same ones the CPs are clicked in, show
that profile against the studio's backdrop at about 0.2 mm a pixel.  So the
mask's occluding contour in each photograph is moved onto the photograph's
silhouette: silhouette-based shape refinement as in Vlasic, Baran, Matusik and
Popovic, *Articulated mesh animation from multi-view silhouettes*, SIGGRAPH 2008
(contour vertices matched to the silhouette along the 2-D normal, moved along
the surface normal, the moves spread over the surface with a smoothness prior),
here with the CPs and the mask's border held.

Steps (:func:`refine_mask` runs them, 2-3 times, the contour moving each time):

1. :func:`foreground`: the person against the backdrop, keyed on the colour
   statistics of the image border, cleaned (morphology, largest component,
   holes filled), with a confidence; a busy backdrop is refused (the
   photograph is skipped).
2. :func:`occluding_contour`: the mask's contour generator in a view (the
   points of its edges where the normal is perpendicular to the viewing ray),
   kept where it is the outer silhouette of the mask rendered with the body
   (:func:`zbuffer`), not too near the mask's border.
3. :func:`match_silhouette`: each contour point's offset to the photograph's
   silhouette along its 2-D normal (sub-pixel, within a window, a clean step
   only), converted to a move along the surface normal, ``pixels / |J n|``.
4. :func:`spread_moves`: a screened biharmonic spread of the moves over the
   mask, with the mask's border and the CPs held, capped and never folding a face.

All functions are pure (inputs never modified); lengths are metres.
"""

from __future__ import annotations

import os
import threading
import weakref
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import cv2
import numba as nb
import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import spsolve
from scipy.spatial import cKDTree

from facelift.geometry.mesh import contact_pairs
from facelift.geometry.topology import boundary_loops, uniform_laplacian, unique_edges

__all__ = ["FIT_DEFAULTS", "Contour", "Foreground", "Layer", "View", "backdrop_ahead", "edge_faces", "face_unit_normals", "fit_photographs",
           "foreground", "hull_looseness", "make_view", "match_silhouette", "occluding_contour", "outer_contour", "outside_hull", "refine_mask",
           "spread_moves", "used_vertices", "view_box", "zbuffer", "zbuffer_layer", "map_photos", "photo_threads",
           "row_nanmedian", "topology_kept"]


#: threads the photo stages' per-photograph work runs on (:func:`map_photos`); the environment variable
#: ``FACELIFT_PHOTO_THREADS`` overrides it (1: one photograph after another).  2 since session 15: the keying no
#: longer makes box-sized temporaries (:func:`_key_box`), so the pool's thread's own malloc arena (glibc gives it
#: one, and :func:`facelift.allocator.tune_malloc` keeps what each arena freed) costs the demo's surgery 12 MB of
#: peak (398 -> 410; t101 444 -> 442), not session 14's 80-85; measured at a load of 14-17, the same code with 1
#: and 2 alternating: the demo's surgery x0.91 wall (CPU 3.13 -> 3.31 s), t101 x0.92 (4.49 -> 4.40 s), t102 (two
#: photographs) x1.01 (3.33 -> 3.40 s)
PHOTO_THREADS = 2

_PHOTO_POOL: list = []  # [threads, ThreadPoolExecutor], made on first use and kept (its threads idle between stages)
_IN_PHOTO_THREAD = threading.local()


def photo_threads() -> int:
    """The number of threads :func:`map_photos` uses (:data:`PHOTO_THREADS`, or ``FACELIFT_PHOTO_THREADS``)."""
    v = os.environ.get("FACELIFT_PHOTO_THREADS", "").strip()
    try:
        return max(1, int(v)) if v else PHOTO_THREADS
    except ValueError:
        return PHOTO_THREADS


def _photo_task(fn):
    def run(x):
        _IN_PHOTO_THREAD.on = True
        try:
            return fn(x)
        finally:
            _IN_PHOTO_THREAD.on = False
    return run


def map_photos(fn, items) -> list:
    """``[fn(x) for x in items]``, the items on :func:`photo_threads` threads at once (issue 12: both cores).

    For work done per photograph (keying, rendering, matching in one view): each call computes what it
    would alone (its numba kernels, OpenCV and numpy's array loops release the GIL), the results come
    back in ``items``' order and the first exception is raised as the loop would raise it, so the
    results are those of the plain loop, bit for bit.  ``fn`` must not write anything another item
    reads.  Called from inside such a thread it runs the plain loop (no pool waits on itself).
    """
    items = list(items)
    n = photo_threads()
    if n <= 1 or len(items) <= 1 or getattr(_IN_PHOTO_THREAD, "on", False):
        return [fn(x) for x in items]
    if not _PHOTO_POOL or _PHOTO_POOL[0] != n:
        _PHOTO_POOL[:] = [n, ThreadPoolExecutor(n - 1, thread_name_prefix="facelift-photo")]
    # the calling thread takes every n-th item itself (one thread fewer, one malloc arena fewer: glibc gives each
    # thread its own, and a tuned malloc keeps what each one freed)
    task = _photo_task(fn)
    futures = {i: _PHOTO_POOL[1].submit(task, x) for i, x in enumerate(items) if i % n}
    got = {}
    for i in range(0, len(items), n):
        try:
            got[i] = (True, task(items[i]))
        except Exception as e:  # noqa: BLE001 - raised below, in the items' order
            got[i] = (False, e)
    for i, f in futures.items():
        e = f.exception()
        got[i] = (True, f.result()) if e is None else (False, e)
    for i in range(len(items)):
        if not got[i][0]:
            raise got[i][1]
    return [got[i][1] for i in range(len(items))]


def _smoothstep(x):
    """``3 x^2 - 2 x^3`` on ``[0, 1]`` (clipped)."""
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


# --------------------------------------------------------------------------
# 1. the person in a photograph


@dataclass(frozen=True, eq=False)
class Foreground:
    """The person in one photograph.

    Attributes
    ----------
    alpha : (h, w) float32 in [0, 1]: 1 on the person, 0 on the backdrop, soft only along the edge
    confidence : float in [0, 1]: the share of the border that is backdrop times the share of the
        person's edge pixels whose colour is clearly not the backdrop's
    reason : why the photograph cannot be used (None: it can)
    backdrop : (3,) the backdrop's mean colour (0-255)
    """

    alpha: np.ndarray = field(repr=False)
    confidence: float
    reason: str | None = None
    backdrop: np.ndarray | None = None

    @property
    def usable(self) -> bool:
        return self.reason is None


def _border_pixels(img, b):
    """(k, c): the pixels of the ``b``-pixel strip along the image border (any channel count)."""
    c = img.shape[2]
    return np.concatenate([img[:b].reshape(-1, c), img[-b:].reshape(-1, c),
                           img[b:-b, :b].reshape(-1, c), img[b:-b, -b:].reshape(-1, c)])


def _border_yx(H, W, b):
    """(k, 2) int: the ``(row, column)`` of :func:`_border_pixels`' pixels, in its order (without an index image)."""
    rows = np.arange(H)
    cols = np.arange(W)
    top = np.stack(np.meshgrid(rows[:b], cols, indexing="ij"), axis=-1).reshape(-1, 2)
    bottom = np.stack(np.meshgrid(rows[-b:], cols, indexing="ij"), axis=-1).reshape(-1, 2)
    left = np.stack(np.meshgrid(rows[b:-b], cols[:b], indexing="ij"), axis=-1).reshape(-1, 2)
    right = np.stack(np.meshgrid(rows[b:-b], cols[-b:], indexing="ij"), axis=-1).reshape(-1, 2)
    return np.concatenate([top, bottom, left, right])


def _fill_holes(person):
    """(h, w) bool: ``person`` with the backdrop regions that do not touch the image border filled.

    The backdrop flooded (4-connected) from a one-pixel frame of backdrop round the image: a region touches
    the border exactly when the flood reaches it; the rest is the person and its holes (the same pixels as
    labelling the backdrop's regions and keeping those with a border pixel, in a tenth of the time)."""
    h, w = person.shape
    out = np.zeros((h + 2, w + 2), np.uint8)
    out[1:-1, 1:-1] = person
    cv2.floodFill(out, None, (0, 0), 2, flags=4)
    return out[1:-1, 1:-1] != 2


#: the backdrop's shading model: a polynomial of this degree in the image's normalised coordinates, per channel
#: (2: a linear gradient, a cyclorama's curve and a lens's vignetting, ``1 - k r^2``, exactly; :func:`_backdrop`)
BACKDROP_DEGREE = 2
#: the darkest shadow on the backdrop keyed as backdrop (a share of its brightness; :func:`foreground`)
BACKDROP_SHADOW = 0.7


def _monomials(degree: int):
    """``[(i, j)]``: the exponents of ``u^i v^j`` with ``i + j <= degree``."""
    return [(i, d - i) for d in range(degree + 1) for i in range(d, -1, -1)]


def _shading(coef, x, y, W, H):
    """``(k, 3)`` float64: the backdrop model ``coef`` (terms, 3) at pixels ``x``, ``y`` (k,) of a ``W x H`` image."""
    u = 2.0 * np.asarray(x, np.float64) / max(W - 1, 1) - 1.0
    v = 2.0 * np.asarray(y, np.float64) / max(H - 1, 1) - 1.0
    degree = int(round((np.sqrt(8 * len(coef) + 1) - 3) / 2))
    return np.stack([u ** i * v ** j for i, j in _monomials(degree)], axis=1) @ coef


def backdrop_image(coef, box, W, H) -> np.ndarray:
    """``(h, w, 3)`` float32: the keyed backdrop's expected colour in ``box`` (``x0, y0, w, h``) of a ``W x H`` photograph."""
    return _backdrop_planes(coef, box, W, H).transpose(1, 2, 0).astype(np.float32)


#: :func:`_backdrop_factors`' contraction: the backdrop's colour at row ``h``, column ``w``, channel ``c``
_BACKDROP_EXPR = "hj,cji,wi->hwc"


def _backdrop_factors(coef, box, W, H):
    """``(Vp (h, d + 1), M (3, d + 1, d + 1), Up (w, d + 1))``: the backdrop model ``coef`` in ``box`` as separable
    factors, ``E[h, w, c] = sum_ji Vp[h, j] M[c, j, i] Up[w, i]`` (``M[c, j, i]`` the coefficient of ``u^i v^j``)."""
    x0, y0, w, h = (int(b) for b in box)
    u = 2.0 * np.arange(x0, x0 + w, dtype=np.float64) / max(W - 1, 1) - 1.0
    v = 2.0 * np.arange(y0, y0 + h, dtype=np.float64) / max(H - 1, 1) - 1.0
    degree = int(round((np.sqrt(8 * len(coef) + 1) - 3) / 2))
    M = np.zeros((3, degree + 1, degree + 1))
    for k, (i, j) in enumerate(_monomials(degree)):
        M[:, j, i] = coef[k]
    Vp = v[:, None] ** np.arange(degree + 1)[None, :]
    Up = u[:, None] ** np.arange(degree + 1)[None, :]
    return Vp, M, Up


def _backdrop_planes(coef, box, W, H) -> np.ndarray:
    """``(3, h, w)`` float64, C-contiguous: :func:`backdrop_image` before its cast to float32, one plane a channel."""
    # separable: sum_k coef_k u^i v^j = V M U^T per channel, M[j, i] the coefficient of u^i v^j (two small
    # matrix products instead of a pass over the box per term: 60 -> 3 ms on a 600 x 700 box)
    E = np.einsum(_BACKDROP_EXPR, *_backdrop_factors(coef, box, W, H), optimize=True)
    P = E.transpose(2, 0, 1)  # (laid out channel by channel on small boxes; not on a photograph's head box)
    return P if P.flags.c_contiguous else np.ascontiguousarray(P)


#: :func:`_key_box` keys a box this many rows at a time (the backdrop's float64 colours of one strip, 0.5 MB for
#: a 700-pixel-wide box, instead of the box's and their C-ordered copy: 16 + 16 MB on the demo's looseness boxes)
KEY_ROWS = 32
#: ... the last strip at least this many rows (joined to the one before: one row would be a matrix-vector
#: product, whose sums are not the matrix product's)
KEY_MIN_ROWS = 8


def _strips(h: int, rows: int | None = None, least: int | None = None) -> list:
    """``[(r0, r1)]``: ``range(h)`` in strips of ``rows`` rows (:data:`KEY_ROWS`), the last one at least ``least``
    (:data:`KEY_MIN_ROWS`; joined to the one before otherwise)."""
    rows = KEY_ROWS if rows is None else rows
    least = KEY_MIN_ROWS if least is None else least
    starts = list(range(0, max(h, 1), max(rows, 1)))
    if len(starts) > 1 and h - starts[-1] < least:
        starts.pop()
    return list(zip(starts, starts[1:] + [h]))


def _key_box(crop, coef, box, W, H, Q, key, shadow):
    """``(m, alpha)`` (h, w) float32 of the box ``crop`` (h, w, 3) of a ``W x H`` photograph: :func:`_key` with the
    backdrop's planes (:func:`_backdrop_planes`), the same bits, a strip of :data:`KEY_ROWS` rows at a time.

    Each strip's backdrop is the box's contraction (``numpy.einsum`` along the path chosen for the whole box:
    the same products summed in the same order; matrix products of 8 rows or more sum each element as the
    whole box's does: ``test_photofast``), read and cast to float32 by the key as it comes (no copy)."""
    if crop.dtype != np.uint8 or crop.ndim != 3 or crop.shape[2] < 3:
        return _key(crop, None, Q, key, shadow, planes=_backdrop_planes(coef, box, W, H))
    Vp, M, Up = _backdrop_factors(coef, box, W, H)
    h, w = crop.shape[:2]
    m = np.empty((h, w), np.float32)
    alpha = np.empty((h, w), np.float32)
    if h == 0 or w == 0:
        return m, alpha
    strip = _backdrop_rows(Vp, M, Up)
    Qf = np.asarray(Q, np.float32)
    k0, ks, sh = np.float32(key[0]), np.float32(1.0 / (key[1] - key[0])), np.float32(shadow)
    for r0, r1 in _strips(h):
        _key_any_kernel(crop[r0:r1], strip(r0, r1), Qf, k0, ks, sh, m[r0:r1], alpha[r0:r1])
    return m, alpha


def _backdrop_rows(Vp, M, Up):
    """``(r0, r1) -> (r1 - r0, w, 3)`` float64: rows ``r0:r1`` of ``numpy.einsum(_BACKDROP_EXPR, Vp, M, Up,
    optimize=True)``, the same bits (rows of 8 or more; any layout).

    Along the path einsum chooses for the whole box; where it contracts the columns' factors first (every head
    box of a photograph: taller than a few rows) that product is made once, and each strip is einsum's second
    step, its ``tensordot``, alone (half a strip's time: einsum parses and plans on each call)."""
    path = np.einsum_path(_BACKDROP_EXPR, Vp, M, Up, optimize=True)[0]
    if list(path) == ["einsum_path", (1, 2), (0, 1)]:
        UM = np.einsum("wi,cji->cjw", Up, M, optimize=True)  # einsum's first step, as it makes it

        def rows(r0, r1):  # its second: tensordot(cjw, hj) over j, read as hwc
            return np.tensordot(UM, Vp[r0:r1], axes=((1,), (1,))).transpose(2, 1, 0)
        return rows
    return lambda r0, r1: np.einsum(_BACKDROP_EXPR, Vp[r0:r1], M, Up, optimize=path)


def _mahalanobis(Q, X):
    """(h, w) float32: ``sqrt(max(X^T Q X, 0))`` per pixel of the three float32 planes ``X`` (:func:`_key_numpy`)."""
    m2 = (Q[0, 0] * X[0] * X[0] + Q[1, 1] * X[1] * X[1] + Q[2, 2] * X[2] * X[2]
          + 2 * (Q[0, 1] * X[0] * X[1] + Q[0, 2] * X[0] * X[2] + Q[1, 2] * X[1] * X[2]))
    return np.sqrt(np.maximum(m2, 0.0))


def _key_numpy(crop, E, Q, key, shadow):
    """``(m, alpha)`` (h, w) float32: each pixel's Mahalanobis distance to the backdrop and its key (:func:`foreground`).

    ``E`` (h, w, 3) float32: the backdrop's expected colour at each pixel.  A pixel darker than it by a factor
    ``a`` in ``[shadow, 1)`` along its colour may be a shadow on it (Horprasert, Harwood and Davis, *A statistical
    approach for real-time robust background subtraction and shadow detection*, ICCV 1999 FRAME-RATE workshop): its
    distance to ``a E``, its colour alone, ``m_s``.  Where ``m_s`` is within the key's lower end ``key0`` the pixel
    is a shadow (``m = m_s``); from ``key1`` up it is not (``m``, the distance to ``E``, as without shadows), with a
    smoothstep between: so a pixel on the person's edge, part skin and part backdrop, keeps its plain distance
    and the outline's sub-pixel position does not move."""
    I = [crop[..., i].astype(np.float32) for i in range(3)]
    Ec = [E[..., i] for i in range(3)]
    dot = I[0] * Ec[0] + I[1] * Ec[1] + I[2] * Ec[2]
    ee = Ec[0] * Ec[0] + Ec[1] * Ec[1] + Ec[2] * Ec[2]
    with np.errstate(divide="ignore", invalid="ignore"):
        a = dot / ee
    one = np.float32(1.0)
    dark = (ee > 0) & (a < one)
    s = np.where(dark, np.maximum(a, np.float32(shadow)), one).astype(np.float32)
    m = _mahalanobis(Q, [I[i] - Ec[i] for i in range(3)])
    ms = _mahalanobis(Q, [I[i] - s * Ec[i] for i in range(3)])
    w = np.clip((ms - np.float32(key[0])) * np.float32(1.0 / (key[1] - key[0])), 0.0, 1.0)
    w = w * w * (np.float32(3.0) - np.float32(2.0) * w)
    m = np.where(dark, ms + w * (m - ms), m)
    x = np.clip((m - np.float32(key[0])) * np.float32(1.0 / (key[1] - key[0])), 0.0, 1.0)
    return m, x * x * (np.float32(3.0) - np.float32(2.0) * x)


@nb.njit(cache=True, nogil=True, inline="always")
def _key_pixel(i0, i1, i2, e0, e1, e2, q00, q11, q22, q01, q02, q12, k0, ks, shadow):  # pragma: no cover - compiled
    """``(m, alpha)`` of one pixel: :func:`_key_numpy`'s float32 operations, in its order."""
    two, three = np.float32(2.0), np.float32(3.0)
    zero, one = np.float32(0.0), np.float32(1.0)
    dot = i0 * e0 + i1 * e1 + i2 * e2
    ee = e0 * e0 + e1 * e1 + e2 * e2
    s = one
    dark = False
    if ee > zero:
        a = dot / ee
        if a < one:
            dark = True
            s = a if a > shadow else shadow
    x0 = i0 - e0
    x1 = i1 - e1
    x2 = i2 - e2
    m2 = (q00 * x0 * x0 + q11 * x1 * x1 + q22 * x2 * x2
          + two * (q01 * x0 * x1 + q02 * x0 * x2 + q12 * x1 * x2))
    if m2 < zero:  # np.maximum(m2, 0.0): m2 where m2 >= 0 (-0.0 too) or NaN, else 0
        m2 = zero
    mm = np.sqrt(m2)
    if dark:
        y0 = i0 - s * e0
        y1 = i1 - s * e1
        y2 = i2 - s * e2
        s2 = (q00 * y0 * y0 + q11 * y1 * y1 + q22 * y2 * y2
              + two * (q01 * y0 * y1 + q02 * y0 * y2 + q12 * y1 * y2))
        if s2 < zero:
            s2 = zero
        ms = np.sqrt(s2)
        t = (ms - k0) * ks
        t = zero if t < zero else (one if t > one else t)
        t = t * t * (three - two * t)
        mm = ms + t * (mm - ms)
    x = (mm - k0) * ks
    x = zero if x < zero else (one if x > one else x)
    return mm, x * x * (three - two * x)


@nb.njit(cache=True, nogil=True)
def _key_any_kernel(crop, E, Q, k0, ks, shadow, m, alpha):  # pragma: no cover - compiled
    # _key_kernel with the backdrop (h, w, 3) float64 in whatever layout it comes (a strip's contraction, the
    # planes of :func:`_backdrop_planes` seen as (h, w, 3)): each value cast to float32 as ``astype`` casts it
    h, w = m.shape
    q00, q11, q22, q01, q02, q12 = Q[0, 0], Q[1, 1], Q[2, 2], Q[0, 1], Q[0, 2], Q[1, 2]
    for i in range(h):
        for j in range(w):
            m[i, j], alpha[i, j] = _key_pixel(np.float32(crop[i, j, 0]), np.float32(crop[i, j, 1]),
                                              np.float32(crop[i, j, 2]), np.float32(E[i, j, 0]),
                                              np.float32(E[i, j, 1]), np.float32(E[i, j, 2]),
                                              q00, q11, q22, q01, q02, q12, k0, ks, shadow)


@nb.njit(cache=True, nogil=True)
def _key_kernel(crop, E, Q, k0, ks, shadow, m, alpha):  # pragma: no cover - compiled
    # _key_numpy's float32 operations, in its order, one pixel at a time (no plane temporaries)
    h, w = m.shape
    q00, q11, q22, q01, q02, q12 = Q[0, 0], Q[1, 1], Q[2, 2], Q[0, 1], Q[0, 2], Q[1, 2]
    for i in range(h):
        for j in range(w):
            m[i, j], alpha[i, j] = _key_pixel(np.float32(crop[i, j, 0]), np.float32(crop[i, j, 1]),
                                              np.float32(crop[i, j, 2]), E[i, j, 0], E[i, j, 1], E[i, j, 2],
                                              q00, q11, q22, q01, q02, q12, k0, ks, shadow)


def _key(crop, E, Q, key, shadow, *, planes=None):
    """:func:`_key_numpy`, compiled for 8-bit photographs (the same bits: float32 operations in the same order).

    ``planes``: the backdrop as :func:`_backdrop_planes` gives it (then ``E`` may be None): read and cast to
    float32 pixel by pixel, the same values as ``E = backdrop_image(...)`` without its two copies of the box."""
    if crop.dtype != np.uint8 or crop.ndim != 3 or crop.shape[2] < 3:
        if E is None:
            E = planes.transpose(1, 2, 0).astype(np.float32)
        return _key_numpy(crop, E, Q, key, shadow)
    h, w = crop.shape[:2]
    m = np.empty((h, w), np.float32)
    alpha = np.empty((h, w), np.float32)
    args = (np.asarray(Q, np.float32), np.float32(key[0]), np.float32(1.0 / (key[1] - key[0])), np.float32(shadow),
            m, alpha)
    if planes is not None:  # (h, w, 3) view of the planes, read and cast by the kernel as they come
        _key_any_kernel(crop, np.asarray(planes, np.float64).transpose(1, 2, 0), *args)
    else:
        _key_kernel(crop, np.ascontiguousarray(E, np.float32), *args)
    return m, alpha


#: id of a read-only photograph -> (weak reference to it, {(border, noise): its backdrop statistics}); an entry
#: goes with its photograph
_BACKDROPS: dict[int, tuple] = {}


def _backdrops(rgb) -> dict | None:
    """The backdrop statistics kept for ``rgb`` (:func:`foreground`; issue 12), or None for an array that may change.

    The looseness reading, the silhouette fit and the stereo refinement key the same photographs in boxes of
    their own (8-12 calls of :func:`foreground` a run); the backdrop's statistics depend on the image border
    alone, so they are measured once per photograph that nothing can write (:func:`_frozen`).  The pixels'
    keys were kept too at first: 5 bytes a pixel of the boxes, 15 MB more peak on the demo for 5-8 ms: not kept.
    The last :class:`Foreground` asked for is kept (``"person"``: its box and parameters, and it): the re-read's
    silhouette fit and the surgery's key the same boxes on most captures (session 14).
    """
    if not isinstance(rgb, np.ndarray) or not _frozen(rgb):
        return None
    k = id(rgb)
    hit = _BACKDROPS.get(k)
    if hit is not None and hit[0]() is rgb:
        return hit[1]
    try:
        ref = weakref.ref(rgb, lambda _r, k=k: _BACKDROPS.pop(k, None))
    except TypeError:
        return None
    _BACKDROPS[k] = (ref, {})
    return _BACKDROPS[k][1]


def _frozen(a) -> bool:
    """Whether nothing can write ``a``'s pixels: read-only down to an immutable owner (``bytes``, or an array
    owning its data read-only)."""
    while isinstance(a, np.ndarray):
        if a.flags.writeable:
            return False
        if a.base is None:
            return True
        a = a.base
    return isinstance(a, bytes)


def _backdrop(img, border, noise, degree: int = BACKDROP_DEGREE, rounds: int = 6):
    """``(share, coef (terms, 3), C (3, 3), sigma, mu (3,))``: the backdrop's shading model on the image border.

    A studio's backdrop is never one colour: light falls off across it, a cyclorama curves, the lens vignettes.
    Each channel is modelled as a polynomial of ``degree`` in the normalised pixel coordinates ``u, v`` in
    ``[-1, 1]``, fitted to the border strip robustly (Rousseeuw's least trimmed squares: ``rounds / 2``
    C-steps, each a least-squares fit to the half of the border nearest the last fit, the first "fit" the
    border's median colour; then the same on the pixels within ``max(3 s, 3 noise)`` of the last fit, ``s``
    1.4826 times the median residual), so that the person where they touch the border (shoulders, hair) and a
    gradient's far ends do not bend the fit.
    ``share``: the border's share within that distance of the final fit; ``C``: its residuals' covariance plus
    ``noise^2`` per channel; ``sigma``: ``sqrt(trace C / 3)``; ``mu``: the fit's mean colour over the border.
    """
    H, W = img.shape[:2]
    B = _border_pixels(img, border).astype(np.float64)
    yx = _border_yx(H, W, border)
    u = 2.0 * yx[:, 1] / max(W - 1, 1) - 1.0
    v = 2.0 * yx[:, 0] / max(H - 1, 1) - 1.0
    A = np.stack([u ** i * v ** j for i, j in _monomials(degree)], axis=1)
    fit = np.broadcast_to(np.median(B, axis=0), B.shape)
    coef = np.zeros((A.shape[1], 3))
    coef[0] = fit[0]
    last = None  # the pixels the last fit was made on
    r = np.linalg.norm(B - fit, axis=1)
    for k in range(rounds):
        if k < rounds // 2:  # least trimmed squares' C-steps: the better half of the border
            inl = r <= np.median(r)
        else:  # then the pixels within the noise of the fit
            inl = r <= max(3.0 * 1.4826 * float(np.median(r)), 3.0 * noise)
        if last is not None and np.array_equal(inl, last):
            continue  # the same pixels: the same fit, bit for bit (issue 12: the last 2 of 6 rounds on every capture)
        if inl.sum() <= A.shape[1] * 4:
            break
        coef = np.linalg.lstsq(A[inl], B[inl], rcond=None)[0]
        fit = A @ coef
        last = inl
        r = np.linalg.norm(B - fit, axis=1)
    s = 1.4826 * float(np.median(r))
    inl = r <= max(3.0 * s, 3.0 * noise)
    share = float(inl.mean())
    res = (B - fit)[inl]
    C = np.cov(res.T) + noise ** 2 * np.eye(3) if inl.sum() > 3 else np.eye(3) * noise ** 2
    sigma = float(np.sqrt(np.trace(C) / 3.0))
    mu = fit[inl].mean(axis=0) if inl.any() else fit.mean(axis=0)
    return share, coef, C, sigma, mu


def foreground(rgb, *, box=None, border: int = 6, key=(3.0, 6.0), noise: float = 2.0, min_backdrop_share: float = 0.6,
               max_backdrop_sigma: float = 12.0, min_confidence: float = 0.5, degree: int = BACKDROP_DEGREE,
               shadow: float = BACKDROP_SHADOW) -> Foreground:
    """The person in a studio photograph: the backdrop, estimated on the image border, keyed out.

    Chroma/luma keying with a Gaussian backdrop model (as in blue-screen
    matting, Smith and Blinn, *Blue screen matting*, SIGGRAPH 1996, with the
    backdrop's statistics measured rather than assumed) whose mean varies
    smoothly over the image (:func:`_backdrop`: a polynomial of ``degree``
    fitted to the border strip, so that a gradient, a cyclorama's curve or a
    lens's vignetting is the backdrop, not the person): each pixel's
    Mahalanobis distance ``m`` to the backdrop's expected colour there (a
    darker pixel of the backdrop's own colour down to ``shadow`` of its
    brightness is a shadow on it: only its colour counts, :func:`_key_numpy`);
    ``alpha = S((m - key0) / (key1 - key0))``.
    The hard mask ``alpha >= 0.5`` is cleaned (3 px opening, 5 px closing, the
    largest component, holes filled) and ``alpha`` is kept soft only within
    3 px of its edge.

    Parameters
    ----------
    rgb : (h, w, 3) uint8 (or float 0-255)
    box : ``(x0, y0, w, h)``: key only this part of the image (alpha is 0 elsewhere); the backdrop
        is still measured on the whole image's border
    border : width of the border strip (pixels) the backdrop is measured on
    key : Mahalanobis distances of full backdrop (alpha 0) and full person (alpha 1)
    noise : the camera's noise floor (levels), added to the backdrop's spread
    min_backdrop_share : the least share of the border that must match the backdrop
        (the person may touch the border: shoulders, the top of the head)
    max_backdrop_sigma : the largest colour spread (levels) of a backdrop about its shading model (more: a
        busy background, a room)
    min_confidence : below it the photograph is refused
    degree : the backdrop's shading model's degree (0: one colour, as before session 13)
    shadow : the darkest shadow keyed as backdrop, a share of its brightness (1: none)

    Returns
    -------
    :class:`Foreground` (``reason`` says why not, for a photograph that cannot be used)
    """
    img = np.asarray(rgb)  # converted to float only where it is looked at (the border, the box)
    if img.ndim != 3 or img.shape[2] < 3 or min(img.shape[:2]) < 4 * border:
        return Foreground(np.zeros(img.shape[:2], np.float32), 0.0, f"not an RGB image large enough ({img.shape})")
    kept = _backdrops(rgb)  # (a read-only photograph: its backdrop measured once)
    fk = ("person", None if box is None else tuple(int(v) for v in box), int(border), tuple(float(k) for k in key),
          float(noise), float(min_backdrop_share), float(max_backdrop_sigma), float(min_confidence), int(degree),
          float(shadow))
    if kept is not None and kept.get("person", (None,))[0] == fk:
        return kept["person"][1]  # the same photograph keyed in the same box (the re-read's fit, then the surgery's)
    fg = _foreground(img, kept, box, border, key, noise, min_backdrop_share, max_backdrop_sigma, min_confidence, degree,
                     shadow)
    if kept is not None and box is not None:  # (a whole photograph's person, as detection asks, is not kept: its
        fg.alpha.flags.writeable = False  # alpha's pages are all touched; a box's are the box's, :func:`_person`)
        kept["person"] = (fk, fg)  # the last box's only
    return fg


def _backdrop_kept(img, kept, border, noise, degree):
    """:func:`_backdrop` of ``img`` (h, w, 3), taken from or kept in ``kept`` (:func:`_backdrops`; None: not kept)."""
    sk = (int(border), float(noise), int(degree))
    if kept is not None and sk in kept:
        return kept[sk]
    share, coef, C, sigma, mu = _backdrop(img, border, noise, degree)
    if kept is not None:
        mu.flags.writeable = C.flags.writeable = coef.flags.writeable = False  # (shared by the calls' results)
        kept[sk] = (share, coef, C, sigma, mu)
    return share, coef, C, sigma, mu


def backdrop_ahead(rgb, *, border: int = 6, noise: float = 2.0, degree: int = BACKDROP_DEGREE) -> bool:
    """Measure the backdrop of a read-only photograph now, for :func:`foreground` with these keywords; whether kept.

    The backdrop's statistics depend on the image border alone (:func:`_backdrops`): the photo stages'
    photographs are decoded beside the first stages (:func:`facelift.surgery.pipeline._prefetch_photos`) and
    measured there too (issue 12: 40-60 ms of CPU a photograph, the looseness stage's largest part, off the
    stages' thread).  The same statistics, bit for bit, as :func:`foreground` measures when it is first asked.
    """
    img = np.asarray(rgb)
    if img.ndim != 3 or img.shape[2] < 3 or min(img.shape[:2]) < 4 * border:
        return False
    kept = _backdrops(rgb)
    if kept is None:
        return False
    _backdrop_kept(img[..., :3], kept, border, noise, degree)
    return True


def _foreground(img, kept, box, border, key, noise, min_backdrop_share, max_backdrop_sigma, min_confidence, degree,
                shadow) -> Foreground:
    """:func:`foreground` of ``img`` (its backdrop's statistics kept in ``kept``, a dict, or None: not kept)."""
    img = img[..., :3]
    share, coef, C, sigma, mu = _backdrop_kept(img, kept, border, noise, degree)
    H, W = img.shape[:2]
    x0, y0, bw, bh = (0, 0, W, H) if box is None else (int(v) for v in box)
    x1, y1 = min(x0 + bw, W), min(y0 + bh, H)  # the box clipped to the image (not moved into it)
    x0, y0 = max(x0, 0), max(y0, 0)
    bw, bh = x1 - x0, y1 - y0
    if bw <= 0 or bh <= 0:
        return Foreground(np.zeros((H, W), np.float32), 0.0, "the box keyed lies outside the photograph", mu)
    if share < min_backdrop_share:
        return Foreground(np.zeros((H, W), np.float32), 0.0, f"the backdrop is not uniform (only {share:.0%} of the "
                                                             f"image border matches its smooth shading)", mu)
    if sigma > max_backdrop_sigma:
        return Foreground(np.zeros((H, W), np.float32), 0.0, f"the backdrop is textured (colour spread {sigma:.0f} "
                                                             f"levels about its smooth shading)", mu)
    Q = np.linalg.inv(C).astype(np.float32)
    m, alpha = _key_box(img[y0:y0 + bh, x0:x0 + bw], coef, (x0, y0, bw, bh), W, H, Q, key, shadow)
    return _person(m, alpha, key, share, mu, (x0, y0, bw, bh), (H, W), whole=box is None, min_confidence=min_confidence)


def _person(m, alpha, key, share, mu, box, shape, *, whole, min_confidence) -> Foreground:
    """:func:`foreground`'s cleaning of the keyed box ``m``, ``alpha`` (h, w) into the person, and its confidence."""
    x0, y0, bw, bh = box
    H, W = shape
    hard = (alpha >= 0.5).view(np.uint8)
    hard = cv2.morphologyEx(hard, cv2.MORPH_OPEN, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (3, 3)))
    hard = cv2.morphologyEx(hard, cv2.MORPH_CLOSE, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (5, 5)))
    n, lab, stats, _ = cv2.connectedComponentsWithStats(hard, connectivity=8)
    if n < 2:
        return Foreground(np.zeros(shape, np.float32), 0.0, "no person in front of the backdrop", mu)
    person = lab == 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    person = _fill_holes(person)
    frac = float(person.sum()) / (bh * bw)  # of the keyed box (a full-body view's head box is 1 % of the photograph)
    if frac < 0.02 or (whole and frac > 0.9):
        return Foreground(np.zeros(shape, np.float32), 0.0,
                          f"the person covers {frac:.0%} of the {'photograph' if whole else 'box keyed'}", mu)
    k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (7, 7))
    p8 = person.view(np.uint8)  # (0 / 1: so are its erosion and dilation, read back as bool)
    inner = cv2.erode(p8, k).view(bool)
    outer = cv2.dilate(p8, k).view(bool)
    full = np.zeros(shape, np.float32)  # calloc: only the box's pages are touched (zeros_like writes them all)
    soft = full[y0:y0 + bh, x0:x0 + bw]  # 1 inside, alpha within 3 px of the edge, 0 beyond: in place
    np.copyto(soft, alpha, where=outer)
    soft[inner] = np.float32(1.0)
    edge = person & ~inner
    clear = float(np.mean(m[edge] >= key[1])) if edge.any() else 0.0
    conf = share * clear
    if conf < min_confidence:
        return Foreground(full, conf, f"the person's edge is hard to tell from the backdrop (confidence {conf:.2f})",
                          mu)
    return Foreground(full, conf, None, mu)


# --------------------------------------------------------------------------
# 2. rendering and the occluding contour


@nb.njit(cache=True, nogil=True, inline="always")
def _face_setup(uv, z, F, f, x0, y0, w, h):  # pragma: no cover - compiled
    """Face ``f`` in box pixels: ``(ok, ax, ay, bx, by, cx, cy, inv, lo_x, hi_x, lo_y, hi_y)`` (``ok`` False:
    a corner behind the camera or no area); the one setup of :func:`_zbuffer_kernel`, :func:`_face_grid` and
    :func:`_zbuffer_at_kernel`, so that they draw the same pixels with the same arithmetic."""
    a, b, c = F[f, 0], F[f, 1], F[f, 2]
    ax, ay = uv[a, 0] - x0, uv[a, 1] - y0
    bx, by = uv[b, 0] - x0, uv[b, 1] - y0
    cx, cy = uv[c, 0] - x0, uv[c, 1] - y0
    if z[a] <= 0.0 or z[b] <= 0.0 or z[c] <= 0.0:
        return False, ax, ay, bx, by, cx, cy, 0.0, 1, 0, 1, 0
    area = (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)
    if abs(area) < 1e-12:
        return False, ax, ay, bx, by, cx, cy, 0.0, 1, 0, 1, 0
    lo_x = max(int(np.ceil(min(ax, min(bx, cx)))), 0)
    hi_x = min(int(np.floor(max(ax, max(bx, cx)))), w - 1)
    lo_y = max(int(np.ceil(min(ay, min(by, cy)))), 0)
    hi_y = min(int(np.floor(max(ay, max(by, cy)))), h - 1)
    return True, ax, ay, bx, by, cx, cy, 1.0 / area, lo_x, hi_x, lo_y, hi_y


@nb.njit(cache=True, nogil=True, inline="always")
def _row_weights(ax, ay, bx, by, cx, cy, inv, py):  # pragma: no cover - compiled
    """``(r0, s0, r1, s1)``: along pixel row ``py`` the barycentric weights are ``w0 = r0 + s0 px``,
    ``w1 = r1 + s1 px``, ``w2 = 1 - w0 - w1`` (the edge functions are linear in ``px``)."""
    r0 = ((bx) * (cy - py) - (by - py) * (cx)) * inv
    s0 = (-(cy - py) + (by - py)) * inv
    r1 = ((cx) * (ay - py) - (cy - py) * (ax)) * inv
    s1 = (-(ay - py) + (cy - py)) * inv
    return r0, s0, r1, s1


@nb.njit(cache=True, nogil=True)
def _zbuffer_kernel(uv, z, F, x0, y0, ids, depth, first):  # pragma: no cover - compiled
    h, w = ids.shape
    for f in range(F.shape[0]):
        ok, ax, ay, bx, by, cx, cy, inv, lo_x, hi_x, lo_y, hi_y = _face_setup(uv, z, F, f, x0, y0, w, h)
        if not ok:
            continue
        za, zb, zc = z[F[f, 0]], z[F[f, 1]], z[F[f, 2]]
        for py in range(lo_y, hi_y + 1):
            r0, s0, r1, s1 = _row_weights(ax, ay, bx, by, cx, cy, inv, py)
            for px in range(lo_x, hi_x + 1):
                w0 = r0 + s0 * px
                w1 = r1 + s1 * px
                w2 = 1.0 - w0 - w1
                if w0 < -1e-9 or w1 < -1e-9 or w2 < -1e-9:
                    continue
                zz = w0 * za + w1 * zb + w2 * zc
                if zz < depth[py, px]:
                    depth[py, px] = zz
                    ids[py, px] = first + f


def zbuffer(uv, z, F, box, *, base=None, first: int = 0):
    """Face id and depth of the nearest triangle at each pixel centre of a box of the image.

    A plain z-buffer (Catmull 1974) of triangles given in pixels: pixel ``(i, j)``
    of the box is image pixel ``(x0 + j, y0 + i)`` (OpenCV: integer pixel
    centres); depth is interpolated linearly in the image (exact enough for
    triangles of a few pixels); triangles with a corner behind the camera are skipped.

    Parameters
    ----------
    uv : (n, 3 or 2) float, pixels; z : (n,) float, camera depth
    F : (m, 3) int
    box : ``(x0, y0, w, h)`` int
    base : ``(ids, depth)`` to draw over (copied), e.g. a body rendered once
    first : added to the face ids written (to tell two meshes apart)

    Returns
    -------
    ids : (h, w) int64, -1 where no triangle is; depth : (h, w) float64 (inf there)
    """
    x0, y0, w, h = (int(v) for v in box)
    if base is None:
        ids, depth = np.full((h, w), -1, np.int64), np.full((h, w), np.inf)
    else:
        ids, depth = base[0].copy(), base[1].copy()
    if len(F):
        _zbuffer_kernel(np.ascontiguousarray(uv[:, :2], dtype=np.float64), np.ascontiguousarray(z, dtype=np.float64),
                        np.ascontiguousarray(F, dtype=np.int64), float(x0), float(y0), ids, depth, int(first))
    return ids, depth


@nb.njit(cache=True, nogil=True)
def _face_grid(uv, z, F, x0, y0, w, h, cell):  # pragma: no cover - compiled
    """The faces :func:`_zbuffer_kernel` draws in a ``w`` x ``h`` box, binned by their pixel bounding boxes.

    ``(bbox (m, 4) lo_x hi_x lo_y hi_y (lo > hi: not drawn), inv (m,) 1 / area, start (cells + 1,),
    items)``: cell ``k`` (row-major, ``cell`` pixels a side) holds faces ``items[start[k]:start[k + 1]]``
    in index order.  The bounds and ``inv`` are the kernel's, computed the same way.
    """
    m = F.shape[0]
    gw = (w + cell - 1) // cell
    gh = (h + cell - 1) // cell
    bbox = np.empty((m, 4), np.int32)  # int32: half the memory (pixel bounds and face indices fit)
    inv = np.zeros(m)
    count = np.zeros(gw * gh + 1, np.int64)
    for f in range(m):
        bbox[f, 0], bbox[f, 1], bbox[f, 2], bbox[f, 3] = 1, 0, 1, 0
        ok, _ax, _ay, _bx, _by, _cx, _cy, iv, lo_x, hi_x, lo_y, hi_y = _face_setup(uv, z, F, f, x0, y0, w, h)
        if not ok or lo_x > hi_x or lo_y > hi_y:
            continue
        bbox[f, 0], bbox[f, 1], bbox[f, 2], bbox[f, 3] = lo_x, hi_x, lo_y, hi_y
        inv[f] = iv
        for gy in range(lo_y // cell, hi_y // cell + 1):
            for gx in range(lo_x // cell, hi_x // cell + 1):
                count[gy * gw + gx + 1] += 1
    start = np.empty_like(count)  # np.cumsum(count) as a loop: the same integers, and a kernel without numpy's
    acc = 0  # reductions loads without numba.np.arraymath (and its linalg: 0.06-0.1 s of a run's CPU, issue 12)
    for c in range(count.shape[0]):
        acc += count[c]
        start[c] = acc
    items = np.empty(start[-1], np.int32)
    fill = start[:-1].copy()
    for f in range(m):
        if bbox[f, 0] > bbox[f, 1]:
            continue
        for gy in range(bbox[f, 2] // cell, bbox[f, 3] // cell + 1):
            for gx in range(bbox[f, 0] // cell, bbox[f, 1] // cell + 1):
                k = gy * gw + gx
                items[fill[k]] = f
                fill[k] += 1
    return bbox, inv, start, items


@nb.njit(cache=True, nogil=True)
def _zbuffer_at_kernel(uv, z, F, x0, y0, cell, gw, bbox, inv, start, items, qi, qj, first, ids, depth):
    # pragma: no cover - compiled
    # at each query pixel (qi, qj) of the box: the faces of its cell, in index order, each tested and
    # interpolated exactly as _zbuffer_kernel draws that pixel, over what ``ids, depth`` hold on entry
    for q in range(qi.shape[0]):
        py, px = qi[q], qj[q]
        k = (py // cell) * gw + px // cell
        best = depth[q]
        bid = ids[q]
        for t in range(start[k], start[k + 1]):
            f = items[t]
            if px < bbox[f, 0] or px > bbox[f, 1] or py < bbox[f, 2] or py > bbox[f, 3]:
                continue
            a, b, c = F[f, 0], F[f, 1], F[f, 2]
            ax, ay = uv[a, 0] - x0, uv[a, 1] - y0
            bx, by = uv[b, 0] - x0, uv[b, 1] - y0
            cx, cy = uv[c, 0] - x0, uv[c, 1] - y0
            r0, s0, r1, s1 = _row_weights(ax, ay, bx, by, cx, cy, inv[f], py)
            w0 = r0 + s0 * px
            w1 = r1 + s1 * px
            w2 = 1.0 - w0 - w1
            if w0 < -1e-9 or w1 < -1e-9 or w2 < -1e-9:
                continue
            zz = w0 * z[a] + w1 * z[b] + w2 * z[c]
            if zz < best:
                best = zz
                bid = first + f
        depth[q] = best
        ids[q] = bid


def _cell_size(uv, F, *, lo: int = 8, hi: int = 64) -> int:
    """A grid cell (pixels, a power of two in ``[lo, hi]``) about the median extent of the faces' projections."""
    if len(F) == 0:
        return lo
    f = F[:: max(len(F) // 512, 1)]
    ext = np.max(uv[f, :2], axis=1) - np.min(uv[f, :2], axis=1)
    med = float(np.median(np.max(ext, axis=1)))
    if not np.isfinite(med) or med <= lo:
        return lo
    return int(min(2 ** int(np.ceil(np.log2(med))), hi))


class Layer:
    """A mesh's z-buffer in a box, over another's (``base``), evaluated only at the pixels looked up: :func:`zbuffer_layer`.

    ``lookup(uv)`` (and ``at(i, j)`` for box pixels) gives exactly what
    ``zbuffer(uv, z, F, box, base=base, first=first)`` holds there: at each such
    pixel the faces whose bounding box holds it (from a grid of cells about a
    face's size) are tested and interpolated in index order with the z-buffer
    kernel's own arithmetic, each replacing what is there only when strictly
    nearer, over the base's value (a ``(ids, depth)`` pair or a :class:`Layer`).
    Ray casting at the pixels the silhouette fit and the stereo visibility ask
    (a few thousand) instead of drawing the box's few hundred thousand.

    It is also the ``(ids, depth)`` pair itself (``layer[0]``, ``layer[1]``,
    ``ids, depth = layer``): the whole box is drawn (:func:`zbuffer`) the first
    time it is asked for, for callers that read the arrays.
    """

    def __init__(self, box, uv, z, F, *, base=None, first: int = 0):
        self.box = tuple(int(v) for v in box)
        x0, y0, w, h = self.box
        self.uv = np.ascontiguousarray(uv[:, :2], dtype=np.float64)
        self.z = np.ascontiguousarray(z, dtype=np.float64)
        self.F = np.ascontiguousarray(F, dtype=np.int64).reshape(-1, 3)
        self.base = base
        self.first = int(first)
        self.cell = _cell_size(self.uv, self.F)
        self.grid = (_face_grid(self.uv, self.z, self.F, float(x0), float(y0), w, h, self.cell)
                     if len(self.F) else None)
        self._drawn = None

    def at(self, i, j):
        """``(ids (k,) int64, depth (k,))`` at box pixels ``(i, j)`` (k,) int (rows, columns; inside the box)."""
        i = np.ascontiguousarray(i, dtype=np.int64)
        j = np.ascontiguousarray(j, dtype=np.int64)
        if self.base is None:
            ids, depth = np.full(len(i), -1, np.int64), np.full(len(i), np.inf)
        elif isinstance(self.base, Layer):
            ids, depth = self.base.at(i, j)
        else:
            ids, depth = self.base[0][i, j], np.array(self.base[1][i, j], dtype=np.float64)
        if self.grid is not None and len(i):
            x0, y0, w, _h = self.box
            bbox, inv, start, items = self.grid
            _zbuffer_at_kernel(self.uv, self.z, self.F, float(x0), float(y0), self.cell,
                               (w + self.cell - 1) // self.cell, bbox, inv, start, items, i, j, self.first, ids,
                               depth)
        return ids, depth

    def lookup(self, uv):
        """``(ids (k,) int64, depth (k,))`` at the pixels nearest ``uv`` (k, 2) image pixels (-1 / inf outside the box)."""
        x0, y0, w, h = self.box
        j = np.rint(uv[:, 0] - x0).astype(np.int64)
        i = np.rint(uv[:, 1] - y0).astype(np.int64)
        ok = (i >= 0) & (i < h) & (j >= 0) & (j < w)
        out_id = np.full(len(uv), -1, np.int64)
        out_d = np.full(len(uv), np.inf)
        out_id[ok], out_d[ok] = self.at(i[ok], j[ok])
        return out_id, out_d

    def _arrays(self):
        if self._drawn is None:
            base = self.base
            if isinstance(base, Layer):
                base = base._arrays()
            self._drawn = zbuffer(self.uv, self.z, self.F, self.box, base=base, first=self.first)
        return self._drawn

    def __getitem__(self, k):
        return self._arrays()[k]

    def __iter__(self):
        return iter(self._arrays())

    def __len__(self):
        return 2


def zbuffer_layer(uv, z, F, box, *, base=None, first: int = 0) -> Layer:
    """:func:`zbuffer` of ``F`` over ``base``, to look up at a few pixels (:class:`Layer`: the same answers there)."""
    return Layer(box, uv, z, F, base=base, first=first)


@dataclass(frozen=True, eq=False)
class Contour:
    """Points of a mesh's contour generator in one view, on its edges.

    Attributes
    ----------
    a, b : (k,) int, the edge's vertices; t : (k,) float, the point is ``(1 - t) V[a] + t V[b]``
    P : (k, 3) the points; N : (k, 3) unit surface normals there
    """

    a: np.ndarray
    b: np.ndarray
    t: np.ndarray
    P: np.ndarray
    N: np.ndarray

    def subset(self, keep) -> Contour:
        return Contour(self.a[keep], self.b[keep], self.t[keep], self.P[keep], self.N[keep])

    def __len__(self):
        return len(self.a)


def face_unit_normals(V, F):
    """(m, 3) unit normals of the faces (as :func:`hull_looseness` computes them: pass them as its ``normals``)."""
    return _face_normals(np.asarray(V, dtype=np.float64), np.asarray(F, dtype=np.int64))


def edge_faces(F):
    """``(E (k, 2), faces (k, 2))``: the edges shared by exactly two faces and those two faces."""
    F = np.asarray(F, dtype=np.int64)
    E, he_edge = unique_edges(F)
    m = len(F)
    order = np.argsort(he_edge, kind="stable")
    cnt = np.bincount(he_edge, minlength=len(E))
    start = np.concatenate([[0], np.cumsum(cnt)[:-1]])
    two = np.flatnonzero(cnt == 2)
    f = order[np.stack([start[two], start[two] + 1], axis=1)] % m
    return E[two], f


def occluding_contour(V, F, E, EF, center, *, samples=(0.25, 0.5, 0.75), normals=None) -> Contour:
    """The polygonal contour of a mesh seen from ``center``: its edges between a front- and a back-facing face.

    The silhouette a renderer draws (Hertzmann, *Introduction to 3D
    non-photorealistic rendering: silhouettes and outlines*, SIGGRAPH 1999 course
    notes): an edge is a contour edge when ``(n_1 . (x - c)) (n_2 . (x - c)) < 0``
    for its two faces' normals.  Each contour edge gives points at ``samples``
    along it, with the normal ``(n_1 + n_2) / |n_1 + n_2|`` (perpendicular to
    the viewing ray, near enough).  The interpolated-normal contour (Hertzmann
    and Zorin 2000) lies off this one on a mesh of a few pixels an edge, often hidden behind it.

    Parameters
    ----------
    V : (n, 3); F : (m, 3); E, EF : :func:`edge_faces` of ``F``; center : (3,) the camera centre
    normals : (m, 3) the faces' unit normals if already computed (``_face_normals(V, F)``)
    """
    V = np.asarray(V, dtype=np.float64)
    Fn = _face_normals(V, np.asarray(F, dtype=np.int64)) if normals is None else normals
    c = np.asarray(center, dtype=np.float64)
    mid = 0.5 * (V[E[:, 0]] + V[E[:, 1]])
    g1 = np.einsum("ij,ij->i", Fn[EF[:, 0]], mid - c)
    g2 = np.einsum("ij,ij->i", Fn[EF[:, 1]], mid - c)
    on = np.flatnonzero(g1 * g2 < 0)
    ts = np.asarray(samples, dtype=np.float64)
    k = len(ts)
    a = np.repeat(E[on, 0], k)
    b = np.repeat(E[on, 1], k)
    t = np.tile(ts, len(on))
    P = (1 - t)[:, None] * V[a] + t[:, None] * V[b]
    N = np.repeat(Fn[EF[on, 0]] + Fn[EF[on, 1]], k, axis=0)
    N /= np.maximum(np.linalg.norm(N, axis=1, keepdims=True), 1e-300)
    return Contour(a.astype(np.int64), b.astype(np.int64), t, P, N)


@dataclass(frozen=True, eq=False)
class View:
    """A photograph ready for fitting: its camera, the person's alpha and the body rendered once.

    ``box`` ``(x0, y0, w, h)``: the part of the image rendered (around the mask);
    ``body`` ``(ids, depth)``: the body's z-buffer there (None: no body; from :func:`make_view` a
    :class:`Layer`, looked up by ray casting and drawn whole only when its arrays are read).
    """

    camera: object
    alpha: np.ndarray = field(repr=False)
    box: tuple
    body: tuple | None = field(repr=False, default=None)


def _project(camera, X):
    """``(uv (n, 2), z (n,))`` of world points (with the camera's distortion)."""
    X = np.asarray(X, dtype=np.float64)
    both = getattr(camera, "project_depth", None)  # (one transform for both; a camera-like object may lack it)
    return both(X) if both is not None else (camera.project(X), camera.depth(X))


def _contour_image_normal(cam, V, c):
    """``(n2 (k, 2), rate (k,))``: the image normal of occluding-contour points ``c`` on the edges of ``V``, and
    the image speed along it of a move along their normal ``c.N`` (pixels per metre).

    The image normal is perpendicular to the projected contour edge, on the side ``N`` moves it to
    (:func:`_image_normal` gives the direction; the edge, the line the silhouette follows).
    """
    n2, rate = _image_normal(cam, c.P, c.N)
    de = cam.project(V[c.b]) - cam.project(V[c.a])
    perp = np.stack([-de[:, 1], de[:, 0]], axis=1) / np.maximum(np.linalg.norm(de, axis=1), 1e-300)[:, None]
    cosang = np.einsum("ij,ij->i", perp, n2)
    perp *= np.where(cosang < 0, -1.0, 1.0)[:, None]
    return perp, rate * np.abs(cosang)


def _image_normal(camera, P, N, eps=1e-4):
    """``(n2 (k, 2) unit, |J N| (k,) px per metre)``: the image direction and rate of a move along ``N`` at ``P``."""
    u0 = camera.project(P)
    u1 = camera.project(P + eps * N)
    d = (u1 - u0) / eps
    rate = np.linalg.norm(d, axis=1)
    return d / np.maximum(rate, 1e-300)[:, None], rate


def outer_contour(view: View, V, F, E, EF, *, first: int, held_distance, min_held_distance: float,
                  depth_tol: float = 0.008, step_px: float = 2.0, min_rate: float = 0.5, normals=None):
    """The mask's contour points in a view that are on the outer silhouette of the mask rendered with the body.

    A contour point is kept when the pixels ``step_px`` and ``2 step_px`` outside
    it (along its 2-D normal) see nothing and the pixel one pixel inside sees
    the mask no nearer than ``depth_tol`` in front of it (not occluded; a ray
    ``e`` pixels inside the silhouette of a surface of radius ``r`` enters it
    ``sqrt(2 r e)`` in front of the contour: 2-3 mm on a chin), and when it
    lies at least ``min_held_distance`` from the mask's border (the seam).

    ``normals``: the faces' unit normals (``_face_normals(V, F)``) if already computed.

    Returns the :class:`Contour`, its 2-D normals (k, 2), pixels (k, 2) and ``|J N|`` (k,), and the
    number of contour points before the visibility test.
    """
    cam = view.camera
    Fn = (_face_normals(np.asarray(V, dtype=np.float64), np.asarray(F, dtype=np.int64)) if normals is None
          else normals)  # for both uses below (the fit computes them once per pass for all its views)
    c = occluding_contour(V, F, E, EF, cam.center, normals=Fn)
    n_all = len(c)
    if n_all == 0:
        return c, np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0), 0
    far = ((1 - c.t) * held_distance[c.a] + c.t * held_distance[c.b]) >= min_held_distance
    c = c.subset(far)
    uv_m, z_m = _project(cam, V)
    # front faces only: the outer silhouette is theirs up to the contour edges (back faces show only at
    # the mask's open border, which is not used) and half the mask's faces are not drawn
    front = np.einsum("ij,ij->i", Fn, V[F[:, 0]] - cam.center) < 0
    drawn = zbuffer_layer(uv_m, z_m, F[front], view.box, base=view.body, first=first)
    uv, z = _project(cam, c.P)
    n2, rate = _contour_image_normal(cam, V, c)
    scale = float(np.median(np.abs(cam.K[0, 0]) / np.maximum(z, 1e-9))) if len(z) else 1.0
    k = len(uv)
    ids3, d3 = drawn.lookup(np.vstack([uv + step_px * n2, uv + 2 * step_px * n2, uv - n2]))  # one cast for the three
    out1, out2, inn, d_in = ids3[:k], ids3[k:2 * k], ids3[2 * k:], d3[2 * k:]
    x0, y0, w, h = view.box
    inside_box = ((uv[:, 0] - x0 > 3 * step_px) & (uv[:, 0] - x0 < w - 1 - 3 * step_px)
                  & (uv[:, 1] - y0 > 3 * step_px) & (uv[:, 1] - y0 < h - 1 - 3 * step_px))
    keep = (inside_box & (out1 < 0) & (out2 < 0) & (inn >= first) & (d_in >= z - depth_tol) & (z > 0)
            & (rate >= min_rate * scale))
    return c.subset(keep), n2[keep], uv[keep], rate[keep], n_all


# --------------------------------------------------------------------------
# 3. matching to the photograph's silhouette


def match_silhouette(alpha, uv, n2, window_px, *, step: float = 0.25, clean_px: float = 2.0):
    """Signed offset (pixels, along ``n2``, positive outwards) from each point to the photograph's silhouette.

    Along the line ``uv + s n2``, ``|s| <= window_px``, ``alpha`` (bilinear) is
    sampled every ``step`` pixels; the silhouette is the crossing of
    ``alpha = 0.5`` from person (inside) to backdrop (outside) nearest ``s = 0``,
    located linearly between samples.  A crossing is a clean step only if
    ``alpha >= 0.75`` at ``clean_px`` inside it and ``<= 0.25`` at ``clean_px`` outside.

    Parameters
    ----------
    alpha : (h, w) float32; uv : (k, 2) pixels; n2 : (k, 2) unit; window_px : (k,) or float

    Returns
    -------
    offset : (k,) float (nan where there is no clean crossing within the window)
    """
    uv = np.asarray(uv, dtype=np.float64)
    k = len(uv)
    if k == 0:
        return np.zeros(0)
    win = np.broadcast_to(np.asarray(window_px, dtype=np.float64), (k,))
    W = float(win.max()) + clean_px + step
    s = np.arange(-W, W + step / 2, step)
    X = (uv[:, 0:1] + s[None] * n2[:, 0:1]).astype(np.float32)
    Y = (uv[:, 1:2] + s[None] * n2[:, 1:2]).astype(np.float32)
    A = cv2.remap(np.ascontiguousarray(alpha, dtype=np.float32), X, Y, cv2.INTER_LINEAR,
                  borderMode=cv2.BORDER_CONSTANT, borderValue=-1.0)
    valid = A >= 0.0
    fg = A >= 0.5
    cr = fg[:, :-1] & ~fg[:, 1:] & valid[:, :-1] & valid[:, 1:]
    a0, a1 = A[:, :-1], A[:, 1:]
    sc = s[None, :-1] + (a0 - 0.5) / np.where(cr, a0 - a1, 1.0) * step
    sc = np.where(cr & (np.abs(sc) <= win[:, None]), sc, np.inf)
    j = np.argmin(np.abs(sc), axis=1)
    off = sc[np.arange(k), j]
    ok = np.isfinite(off)
    o = np.where(ok, off, 0.0)

    def at(x):  # alpha along each line at offsets x (k,), linear between samples
        f = np.clip((x - s[0]) / step, 0, len(s) - 1.001)
        i = np.floor(f).astype(np.int64)
        r = f - i
        return (1 - r) * A[np.arange(k), i] + r * A[np.arange(k), i + 1]

    ok &= (at(o - clean_px) >= 0.75) & (at(o + clean_px) <= 0.25) & (at(o + clean_px) >= 0.0)
    return np.where(ok, off, np.nan)


@nb.njit(cache=True, nogil=True)
def _row_nanmedian_kernel(vals, out):  # pragma: no cover - compiled
    # per row: the finite values sorted (insertion: a dozen at most), then numpy.ma.median's arithmetic
    # (the two middle values summed and halved; an odd count's middle one twice); NaN for a row of none
    k = vals.shape[1]
    buf = np.empty(k)
    for r in range(vals.shape[0]):
        c = 0
        for j in range(k):
            x = vals[r, j]
            if x == x:
                i = c
                while i > 0 and buf[i - 1] > x:
                    buf[i] = buf[i - 1]
                    i -= 1
                buf[i] = x
                c += 1
        if c == 0:
            out[r] = np.nan
        else:
            h = c // 2
            lo = buf[h] if c % 2 == 1 else buf[h - 1]
            out[r] = (lo + buf[h]) / 2.0


def row_nanmedian(vals) -> np.ndarray:
    """``np.nanmedian(vals, axis=1)`` of a (k, m) float array with few columns, the same values (issue 12: numpy
    takes its masked-array path for rows under 600 long, a third of the outlier tests' time), without its warning
    for a row of NaNs.  Equal values of either sign of zero may come back as the other zero."""
    vals = np.ascontiguousarray(vals, dtype=np.float64)
    out = np.empty(vals.shape[0])
    if vals.shape[1] == 0:
        out[:] = np.nan
        return out
    _row_nanmedian_kernel(vals, out)
    return out


def _consistent(P, delta, *, radius, tol, k: int = 12):
    """(k,) bool: moves within ``tol`` (or 3 MADs) of the median move of the ``k`` nearest contour points within ``radius``."""
    if len(P) < 3:
        return np.ones(len(P), bool)
    dist, idx = cKDTree(P).query(P, k=min(k, len(P)), distance_upper_bound=radius)
    vals = np.where(np.isfinite(dist), np.append(delta, np.nan)[np.minimum(idx, len(P))], np.nan)
    med = row_nanmedian(vals)  # the point itself is always among its neighbours
    dev = np.abs(delta - med)
    mad = 1.4826 * np.median(dev)
    return dev <= max(tol, 3.0 * mad)


# --------------------------------------------------------------------------
# 4. spreading the moves



def spread_moves(V, F, rows, cols, vals, targets, weights, held, *, spread: float, mu: float = 0.05,
                 max_move: float = 0.004, support: float = 3.0, smoothness=None):
    """(n, 3) smooth displacement of the mesh's vertices that meets moves given at points on its edges.

    A screened biharmonic fit (as :func:`facelift.surgery.deform.outward_pull`,
    here with targets at points between vertices), with ``A`` the (k, n)
    matrix of the points' barycentric weights (``rows, cols, vals``)::

        min_D  sum_k w_k |(A D)_k - T_k|^2 + mu |D|^2 + lam |L D|^2,   D = 0 at ``held``

    ``L`` the uniform Laplacian, ``lam = mu (spread / h)^4`` with ``h`` the mean
    edge (the move fades over about ``spread``).  Only vertices within
    ``support * spread`` of a target point are free (the others are 0: the
    spread has died out there).  ``|D|`` is capped at ``max_move``.
    ``smoothness``: ``(L^T L, h)`` of ``(V, F)`` if already known (:func:`_smoothness`).
    """
    V = np.asarray(V, dtype=np.float64)
    n = len(V)
    D = np.zeros((n, 3))
    k = len(targets)
    if k == 0:
        return D
    Pk = np.zeros((k, 3))
    np.add.at(Pk, rows, vals[:, None] * V[cols])
    d_near, _ = cKDTree(Pk).query(V, distance_upper_bound=support * spread)
    free = np.flatnonzero(np.isfinite(d_near) & ~held)
    if len(free) == 0:
        return D
    LtL, h = _smoothness(V, F) if smoothness is None else smoothness
    lam = mu * (spread / h) ** 4
    A = sp.csr_matrix((vals, (rows, cols)), shape=(k, n))
    Wd = sp.diags(np.asarray(weights, dtype=np.float64))
    M = (A.T @ Wd @ A + mu * sp.identity(n) + lam * LtL).tocsr()
    rhs = A.T @ (Wd @ np.asarray(targets, dtype=np.float64))
    D[free] = _spd_solve(M[free][:, free], rhs[free])
    m = np.linalg.norm(D, axis=1, keepdims=True)
    return D * np.minimum(1.0, max_move / np.maximum(m, 1e-300))


#: :func:`topology_kept`'s last entry: ``(key, value)``
_TOPOLOGY: dict = {}


def topology_kept(what: str, F, n: int, build):
    """``build()``, kept for the last faces ``F`` (by content) and vertex count ``n`` per ``what``.

    The mask's connectivity is the same in the re-read's passes and the surgery's silhouette fit and stereo
    refinement (session 14): its edges and squared Laplacian are built once (the same arrays: callers must not
    write them)."""
    import hashlib

    F = np.ascontiguousarray(F, dtype=np.int64)
    key = (int(n), F.shape, hashlib.blake2b(F.data, digest_size=16).digest())
    hit = _TOPOLOGY.get(what)
    if hit is not None and hit[0] == key:
        return hit[1]
    value = build()
    _TOPOLOGY[what] = (key, value)
    return value


def _smoothness(V, F):
    """``(L^T L, h)``: the squared uniform Laplacian of the mesh and its mean edge length."""
    F = np.asarray(F, dtype=np.int64)

    def build():
        Lap = uniform_laplacian(F, len(V))
        return unique_edges(F)[0], (Lap.T @ Lap).tocsr()

    E, LtL = topology_kept("silhouette", F, len(V), build)
    h = float(np.mean(np.linalg.norm(V[E[:, 0]] - V[E[:, 1]], axis=1)))
    return LtL, h


def _spd_solve(M, rhs, *, rtol: float = 1e-7):
    """``M X = rhs`` for a symmetric positive definite ``M`` (k, k) and ``rhs`` (k, 3).

    Jacobi-preconditioned conjugate gradients per column (``mu > 0`` bounds the
    condition number by about ``(mu + 16 lam + max w) / mu``: a few hundred
    iterations at most, 5x faster than a sparse LU here); a sparse LU where CG
    does not converge.
    """
    M = sp.csr_matrix(M)
    dinv = 1.0 / M.diagonal()
    out = np.zeros(rhs.shape)
    for j in range(rhs.shape[1]):
        x, info = _jacobi_cg(M, np.array(rhs[:, j], dtype=np.float64), dinv, rtol=rtol, maxiter=5000)
        if info != 0:  # symmetric: a minimum-degree ordering of A^T + A fills in far less than COLAMD
            x = spsolve(M.tocsc(), rhs[:, j], permc_spec="MMD_AT_PLUS_A")
        out[:, j] = x
    return out


def _jacobi_cg(M, b, dinv, *, rtol, maxiter):
    """``(x, info)``: ``scipy.sparse.linalg.cg(M, b, rtol=rtol, maxiter=maxiter, M=diags(dinv))``, step for step.

    Hestenes and Stiefel's conjugate gradients with a Jacobi preconditioner, the same
    operations in the same order as scipy's ``cg`` (1.17: ``atol = rtol |b|``, the
    residual's norm tested before each step, ``z = 0 + dinv r`` as its diagonal
    operator computes it), so the same bits, without its per-step operator wrappers
    (a third of the silhouette fit's solve on the demo).  ``info``: 0 converged, else ``maxiter``.
    """
    bnrm2 = np.linalg.norm(b)
    atol = max(0.0, float(rtol) * float(bnrm2))
    if bnrm2 == 0:
        return b, 0
    x = np.zeros(len(b))
    r = b.copy()
    rho_prev, p = None, None
    for iteration in range(maxiter):
        if np.linalg.norm(r) < atol:
            return x, 0
        z = dinv * r
        z += 0.0  # as the diagonal operator's ``y = 0; y += d x`` (no negative zeros)
        rho_cur = np.dot(r, z)
        if iteration > 0:
            beta = rho_cur / rho_prev
            p *= beta
            p += z
        else:
            p = np.empty_like(r)
            p[:] = z[:]
        q = M @ p
        alpha = rho_cur / np.dot(p, q)
        x += alpha * p
        r -= alpha * q
        rho_prev = rho_cur
    return x, maxiter


def _face_normals(V, F):
    n = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)


def _no_fold(V, F, D, *, min_cos: float = 0.5, tries: int = 4):
    """``(D, scale)``: ``D`` halved until no face's normal turns by more than ``acos(min_cos)`` (0 after ``tries``)."""
    N0 = _face_normals(V, F)
    scale = 1.0
    for _ in range(tries):
        if np.all(np.einsum("ij,ij->i", N0, _face_normals(V + scale * D, F)) >= min_cos):
            return scale * D, scale
        scale *= 0.5
    return np.zeros_like(D), 0.0


# --------------------------------------------------------------------------
# the whole fit


#: :func:`contact_vertices`' default distance (metres): the template's lips lie 1.6-2.5 mm apart across the
#: mouth's slit (MakeHuman, the 105 closest pairs), the eyelid margins as close at the eye's corners
CONTACT_EPS = 0.0025


def contact_vertices(V, F, *, eps: float = CONTACT_EPS, rings: int = 3) -> np.ndarray:
    """``(n,) bool``: vertices within ``eps`` of another vertex more than ``rings`` edges away.

    Where two sheets of the mask touch while far apart along the surface (the lips
    closed against each other, the mouth pocket between them): moved independently,
    a silhouette fit would open a gap there (the demo's lips 0.2 -> 1.2 mm apart at
    rest), so :func:`refine_mask` holds them, as it holds the CPs.  The pairs are
    :func:`facelift.geometry.mesh.contact_pairs`.  ``eps`` was 1.5 mm until
    session 7: that caught the mouth's corners only (``CHANGELOG``).
    """
    out = np.zeros(len(V), bool)
    out[contact_pairs(V, F, eps=eps, rings=rings).ravel()] = True
    return out


def _held_distance(V, F, held):
    """(n,) Euclidean distance of each vertex to the nearest held vertex (the border and the CPs)."""
    if not held.any():
        return np.full(len(V), np.inf)
    d, _ = cKDTree(V[held]).query(V)
    return d


def refine_mask(V, F, cp_vertex, views, *, iterations: int = 3, window: float = 0.003, spread: float = 0.012,
                max_move: float = 0.004, border_margin: float = 0.006, cp_radius: float = 0.004,
                consistency: float = 0.001, min_points: int = 5, measure: bool = False):
    """The mask's occluding contours moved onto the photographs' silhouettes (module docstring, steps 2-4).

    Parameters
    ----------
    V : (n, 3) the warped mask (world frame, metres); F : (m, 3) its faces
    cp_vertex : (c,) the CPs' vertices in ``V`` (held, with the mask's border)
    views : list of :class:`View` (usable photographs; the body rendered in each)
    iterations : fits, each from the contours of the last one's result
    measure : one more pass that only measures the offsets left (``median_offset_mm_by_pass`` then
        ends with them; without it, each entry is the offsets a fit started from)
    window : how far (metres, at the contour's depth) the silhouette is looked for
    spread : how far a move fades (metres, :func:`spread_moves`)
    max_move : the largest move of a vertex (metres)
    border_margin : contour points nearer the mask's border are not used (metres)
    cp_radius : moves fade to nothing at the CPs over this distance (metres)
    consistency : a move farther than this (or 3 MADs) from its neighbours' median is an outlier (metres)
    min_points : a view with fewer matched contour points gives no move

    Returns
    -------
    D : (n, 3) the displacement (``V + D`` is the refined mask); stats : dict (per view and overall counts)
    """
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    n = len(V)
    held = np.zeros(n, bool)
    for loop in boundary_loops(F):
        held[np.asarray(loop)] = True
    border = held.copy()
    held[np.asarray(cp_vertex, dtype=np.int64)] = True
    held |= contact_vertices(V, F)  # touching sheets (the closed lips) stay as they touch
    d_border = _held_distance(V, F, border)
    d_cp = _held_distance(V, F, np.isin(np.arange(n), cp_vertex))
    E, EF = edge_faces(F)
    smooth = _smoothness(V, F)  # the mesh's connectivity and scale do not change between passes
    D = np.zeros((n, 3))
    per_view = {v.camera.name: {"contour_points": 0, "outer": 0, "matched": 0, "rejected_no_match": 0,
                                "rejected_outlier": 0} for v in views}
    first_moves, residual = [], []
    last = iterations if measure else iterations - 1
    for it in range(last + 1):  # with ``measure``, the last pass only measures what is left

        X = V + D
        Fn_X = _face_normals(X, F)  # every view's contour is on the same mesh
        rows, cols, vals, T, Wt, left = [], [], [], [], [], []
        k0 = 0

        def one_view(view, X=X, Fn_X=Fn_X):
            """The view's outer contour on ``X``, its matches in the photograph and the consistent ones."""
            c, n2, uv, rate, n_all = outer_contour(view, X, F, E, EF, first=1 << 40, held_distance=d_border,
                                                   min_held_distance=border_margin, normals=Fn_X)
            off = match_silhouette(view.alpha, uv, n2, window * rate)
            delta = off / np.maximum(rate, 1e-300)
            ok = np.isfinite(delta)
            good = np.zeros(len(c), bool)
            if ok.sum() >= 3:
                good[np.flatnonzero(ok)[_consistent(c.P[ok], delta[ok], radius=2 * spread, tol=consistency)]] = True
            return c, n_all, delta, ok, good

        for view, (c, n_all, delta, ok, good) in zip(views, map_photos(one_view, views)):
            st = per_view[view.camera.name]
            if it == 0:
                st["contour_points"] += n_all
                st["outer"] += len(c)
                st["rejected_no_match"] += int((~ok).sum())
                st["rejected_outlier"] += int((ok & ~good).sum())
                st["matched"] += int(good.sum())
            if good.sum() < min_points:
                continue
            c, delta = c.subset(good), delta[good]
            left.append(np.abs(delta))
            if it == 0:
                first_moves.append(np.abs(delta))
            w = _smoothstep(((1 - c.t) * d_cp[c.a] + c.t * d_cp[c.b]) / cp_radius)
            k = len(c)
            idx = np.arange(k0, k0 + k)
            rows += [idx, idx]
            cols += [c.a, c.b]
            vals += [1 - c.t, c.t]
            T.append(delta[:, None] * c.N)
            Wt.append(w)
            k0 += k
        if left:
            residual.append(round(float(np.median(np.concatenate(left))) * 1000, 3))
        if k0 == 0 or it == iterations:
            break
        step = spread_moves(X, F, np.concatenate(rows), np.concatenate(cols), np.concatenate(vals), np.vstack(T),
                            np.concatenate(Wt), held, spread=spread, max_move=max_move, smoothness=smooth)
        step, _ = _no_fold(X, F, step)
        D = D + step
        m = np.linalg.norm(D, axis=1, keepdims=True)
        D = D * np.minimum(1.0, max_move / np.maximum(m, 1e-300))
    moved = np.linalg.norm(D, axis=1)
    fm = np.concatenate(first_moves) if first_moves else np.zeros(0)
    stats = {"views": per_view, "contour_points_matched": int(sum(s["matched"] for s in per_view.values())),
             "median_offset_mm": round(float(np.median(fm)) * 1000, 3) if len(fm) else 0.0,
             "median_offset_mm_by_pass": residual,
             "vertices_moved": int((moved > 1e-4).sum()),
             "median_move_mm": round(float(np.median(moved[moved > 1e-4])) * 1000, 3) if (moved > 1e-4).any() else 0.0,
             "max_move_mm": round(float(moved.max()) * 1000, 3) if n else 0.0}
    return D, stats


def view_box(camera, mask_V, *, pad: float = 0.02):
    """``(x0, y0, w, h)``: the image box around the mask's projection, ``pad`` metres wider (None: not in view)."""
    uv, z = _project(camera, mask_V)
    if len(z) == 0 or np.any(z <= 0):
        return None
    pad_px = pad * float(np.median(np.abs(camera.K[0, 0]) / z))
    lo = np.floor(uv.min(axis=0) - pad_px)
    hi = np.ceil(uv.max(axis=0) + pad_px)
    x0, y0 = int(max(lo[0], 0)), int(max(lo[1], 0))
    x1, y1 = int(min(hi[0], camera.width - 1)), int(min(hi[1], camera.height - 1))
    if x1 - x0 < 16 or y1 - y0 < 16:
        return None
    return (x0, y0, x1 - x0 + 1, y1 - y0 + 1)


def used_vertices(V, F):
    """``(V[used], F renumbered)``: the vertices the faces use, in their order (``V, F`` themselves if all are).

    The same faces in the same order on the same points, so a z-buffer of them is the same, bit for bit,
    at a fraction of the projections when ``F`` is a small part of a big body.
    """
    F = np.asarray(F, dtype=np.int64)
    used = np.zeros(len(V), bool)
    used[F.ravel()] = True
    idx = np.flatnonzero(used)
    if len(idx) == len(V):
        return V, F
    remap = np.zeros(len(V), np.int64)
    remap[idx] = np.arange(len(idx))
    return np.asarray(V)[idx], remap[F]


def make_view(camera, alpha, box, body_V=None, body_F=None) -> View:
    """A :class:`View`: the photograph's ``alpha`` and the body rendered in ``box`` (:func:`view_box`)."""
    body = None
    if body_V is not None and body_F is not None and len(body_F):
        body_V, body_F = used_vertices(body_V, body_F)  # only those are projected (a big body's head part)
        buv, bz = _project(camera, body_V)
        body = zbuffer_layer(buv, bz, body_F, box)  # looked up where asked; drawn whole only if its arrays are read
    return View(camera, alpha, box, body)


#: :func:`fit_photographs`' defaults (metres, counts), see :func:`refine_mask`
FIT_DEFAULTS = {"iterations": 3, "window": 0.003, "spread": 0.012, "max_move": 0.004, "border_margin": 0.006,
                "cp_radius": 0.004, "consistency": 0.001, "min_points": 5, "measure": False}


def outside_hull(view: View, body_V, extra_F=None, *, margin_px: int = 2, stride: int = 4) -> float:
    """Share of the person's pixels in ``view``'s box that no part of the visual hull covers.

    The visual hull contains the person, so in a photograph taken with the
    calibration given, the person's silhouette lies inside the hull's
    projection (up to the keying's edge: the person's mask is eroded by
    ``margin_px`` first).  A photograph given to the wrong camera, or a wrong
    calibration, puts part of the person where the hull has no room for them:
    7-8 % of the face's box with two of the demo's photographs swapped; at most
    0.9 % on every capture of the benchmarks measured (tuning, evaluation,
    robustness configurations with 5 mm bumps and 12 mm voxels).  The hull is
    the view's body z-buffer (:attr:`View.body`) with the faces ``extra_F`` of
    ``body_V`` over it (the head region the cut removes; :func:`used_vertices` of them spares projecting
    the rest), looked up (not drawn) at every ``stride``-th pixel of the eroded person in both directions.
    """
    x0, y0, w, h = view.box
    person = np.asarray(view.alpha)[y0:y0 + h, x0:x0 + w] > 0.5
    if margin_px > 0:
        k = 2 * int(margin_px) + 1
        person = cv2.erode(person.astype(np.uint8), np.ones((k, k), np.uint8)) > 0
    i, j = np.nonzero(person[::stride, ::stride])
    i, j = i * stride, j * stride
    if len(i) == 0 or view.body is None and (extra_F is None or len(extra_F) == 0):
        return 0.0
    covered = np.zeros(len(i), bool)
    if view.body is not None:
        b = view.body
        covered = (b.at(i, j)[0] if isinstance(b, Layer) else np.asarray(b[0])[i, j]) >= 0
    if extra_F is not None and len(extra_F) and not covered.all():
        uv, z = _project(view.camera, np.asarray(body_V, dtype=np.float64))  # pass the used vertices only
        rest = np.flatnonzero(~covered)
        covered[rest] = zbuffer_layer(uv, z, np.asarray(extra_F, dtype=np.int64), view.box).at(i[rest], j[rest])[0] >= 0
    return float((~covered).sum()) / len(i)


def fit_photographs(cameras, V, F, cp_vertex, body_V=None, body_F=None, *, masks=None, read_photo=None, read_mask=None,
                    warn=None, hull_F=None, **options):
    """The mask fitted to the silhouettes of every photograph it can use; ``(D (n, 3), report dict)``.

    Photographs that cannot be used are skipped with a reason (no image, not
    readable, a backdrop that cannot be keyed out, the mask not in view); with
    none left ``D`` is zero.  Each skip is told to ``warn`` (one line) if given.

    Parameters
    ----------
    cameras : iterable of :class:`facelift.geometry.cameras.Camera` (those with an ``image``)
    V, F, cp_vertex : the warped mask and its CPs (:func:`refine_mask`)
    body_V, body_F : the body faces the mask will be sewn into (rendered with it)
    masks : camera name -> the path of a silhouette mask given with the case (white = person): used
        instead of keying that camera's photograph (which then need not exist)
    read_photo : ``camera -> (h, w, 3) uint8`` (default :func:`facelift.io.textured.read_photo`)
    read_mask : ``(path, width, height) -> (h, w) float`` (default :func:`facelift.io.images.read_mask`)
    hull_F : faces of ``body_V`` that, with ``body_F``, make the whole visual hull (the head region the cut
        removes): each used photograph's :func:`outside_hull` share is reported (``outside_hull``); None: not measured
    options : :func:`refine_mask`'s keywords (:data:`FIT_DEFAULTS`)
    """
    if read_photo is None:
        from facelift.io.textured import read_photo
    if read_mask is None:
        from facelift.io.images import read_mask
    from facelift.errors import FaceliftError

    masks = dict(masks or {})

    opts = {**FIT_DEFAULTS, **options}
    views, used, skipped = [], [], {}
    hull = used_vertices(body_V, hull_F) if hull_F is not None and body_V is not None else None
    if body_V is not None and body_F is not None and len(body_F):
        body_V, body_F = used_vertices(body_V, body_F)  # once for every photograph

    def one_photo(cam):
        """``(view, used entry)`` of one camera, or ``(None, why it is skipped)``."""
        if cam.image is None and cam.name not in masks:
            return None, "no photograph"
        box = view_box(cam, V, pad=opts["window"] + 0.01)
        if box is None:
            return None, "the face is not in the photograph"
        try:
            if cam.name in masks:
                fg = Foreground(np.clip(read_mask(masks[cam.name], cam.width, cam.height), 0, 1).astype(np.float32),
                                1.0)
            else:
                fg = foreground(read_photo(cam), box=box)
        except (FaceliftError, OSError, ValueError) as e:
            return None, f"not readable ({e})"
        if not fg.usable:
            return None, fg.reason
        view = make_view(cam, fg.alpha, box, body_V, body_F)
        entry = {"camera": cam.name, "confidence": round(fg.confidence, 3),
                 "source": "mask" if cam.name in masks else "keyed"}
        if hull is not None:
            entry["outside_hull"] = round(outside_hull(view, *hull), 5)
        return view, entry

    cameras = list(cameras)
    for cam, (view, got) in zip(cameras, map_photos(one_photo, cameras)):  # each photograph on its own (both cores)
        if view is None:
            skipped[cam.name] = got
            continue
        views.append(view)
        used.append(got)
    if warn is not None:
        for name, why in skipped.items():
            if why != "no photograph":
                warn(f"photo '{name}': silhouette not used: {why}")
        if not views and any(why != "no photograph" for why in skipped.values()):
            # photographs were given but none could be used (a case without photographs is told nothing)
            warn("silhouette: no usable photograph; the mask is left as the deformation made it")
    report = {"photos_used": used, "photos_skipped": skipped}
    if not views:
        D = np.zeros((len(V), 3))
        report.update({"contour_points_matched": 0, "vertices_moved": 0, "median_move_mm": 0.0, "max_move_mm": 0.0})
        return D, report
    D, stats = refine_mask(V, F, cp_vertex, views, **opts)
    for u in used:
        u.update(stats["views"][u["camera"]])
    report.update({k: v for k, v in stats.items() if k != "views"})
    return D, report


# --------------------------------------------------------------------------
# 5. the visual hull's looseness, read on its own outline in the photographs (issue 11: the neck)


def hull_looseness(camera, alpha, V, F, box, *, window: float = 0.008, step_px: float = 2.0,
                   depth_tol: float = 0.008, min_rate: float = 0.5, edges=None, normals=None):
    """``(P (k, 3), N (k, 3), L (k,))``: how far the visual hull stands off the person along its own outline in a photograph.

    An improvement of ours (not in the paper).  A visual hull contains the
    person (Laurentini 1994), so along the hull's occluding contour in a
    photograph the person's silhouette lies at or inside the hull's
    projection; the gap, read along the contour's 2-D normal (sub-pixel,
    :func:`match_silhouette`) and divided by the image speed of a move along
    the hull's normal (``pixels / |J n|``, as the silhouette fit's), is the
    hull's looseness ``L`` at that contour point, in metres, at the
    photograph's resolution (about 0.2 mm a pixel against the hull's 6-12 mm
    voxels).  Where the hull's outline is the neck below the jaw or the
    underside of the chin (the band no photograph's contour of the *mask*
    reaches: it is hidden behind the jaw) this measures what the hull's
    carving left there.  Measured on the tuning captures (t101, t104): within
    0.2-0.4 mm (median) of the true distance from the hull to the person.

    A contour point is used where it is the outer silhouette of ``(V, F)``
    in the view (the pixels ``step_px`` and ``2 step_px`` outside it see no
    face, the pixel inside sees it no nearer than ``depth_tol`` in front:
    :func:`outer_contour`'s test) and the photograph shows one clean step
    within ``window`` (metres at the point's depth) of it.  Negative gaps (the
    person outside the hull: keying or calibration) are returned as they are.

    Parameters
    ----------
    camera : :class:`facelift.geometry.cameras.Camera`
    alpha : (h, w) float, the person in the photograph (:func:`foreground`)
    V, F : (n, 3) float, (m, 3) int, the visual hull (a part round the head will do: a face outside
        ``box`` is never a contour kept, but the faces that may occlude it must be there)
    box : ``(x0, y0, w, h)`` the image box looked at (:func:`view_box`)
    edges : optional, ``edge_faces(F)`` if already computed (the same hull in every photograph: computed
        once, the same answer)
    normals : optional (m, 3), the faces' unit normals (``_face_normals(V, F)``) if already computed (likewise)

    Returns
    -------
    P : (k, 3) float, contour points on the hull; N : (k, 3) float, the hull's normal there;
    L : (k,) float, the looseness (metres, positive: the person inside the hull)
    """
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    empty = (np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0))
    if len(F) == 0:
        return empty
    E, EF = edge_faces(F) if edges is None else edges
    Fn = _face_normals(V, F) if normals is None else normals
    c = occluding_contour(V, F, E, EF, camera.center, normals=Fn)
    if len(c) == 0:
        return empty
    uv_m, z_m = _project(camera, V)
    front = np.einsum("ij,ij->i", Fn, V[F[:, 0]] - camera.center) < 0
    drawn = zbuffer_layer(uv_m, z_m, F[front], box)
    uv, z = _project(camera, c.P)
    perp, rate = _contour_image_normal(camera, V, c)
    k = len(uv)
    ids3, d3 = drawn.lookup(np.vstack([uv + step_px * perp, uv + 2 * step_px * perp, uv - perp]))
    x0, y0, w, h = box
    inside_box = ((uv[:, 0] - x0 > 3 * step_px) & (uv[:, 0] - x0 < w - 1 - 3 * step_px)
                  & (uv[:, 1] - y0 > 3 * step_px) & (uv[:, 1] - y0 < h - 1 - 3 * step_px))
    scale = float(np.median(np.abs(camera.K[0, 0]) / np.maximum(z, 1e-9)))
    keep = (inside_box & (ids3[:k] < 0) & (ids3[k:2 * k] < 0) & (ids3[2 * k:] >= 0) & (d3[2 * k:] >= z - depth_tol)
            & (z > 0) & (rate >= min_rate * scale))
    if not keep.any():
        return empty
    off = match_silhouette(alpha, uv[keep], perp[keep], window * rate[keep])
    L = -off / rate[keep]
    ok = np.isfinite(L)
    return c.P[keep][ok], c.N[keep][ok], L[ok]
