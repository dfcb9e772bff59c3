"""Visual hulls: a studio ring of cameras, silhouettes, voxel carving, marching cubes.

This builds the paper's *input*: "the intersection of the human-shaped cones
... after voxelizing the VH, a 3D mesh can be extracted using the marching
cubes algorithm" (Paper I).  Concavities such as the eye sockets cannot appear
in it, and light smoothing softens the face further, as in the paper's
Figure 1(a).

Carving samples a signed distance to the silhouettes rather than a 0/1
occupancy, so that marching cubes can put the surface where the cones really
cross between grid points instead of on voxel steps (the default, Taubin-
smoothed hull; :func:`mesh_grid` also makes the rougher kinds studios ship:
binary occupancy, blurred, Laplacian-smoothed, decimated)::

    d_c(x) = s_c(pi_c(x)) * z_c(x) / f_c          (metres, > 0 inside silhouette c)
    D(x)   = min_c d_c(x)                          (> 0 inside the visual hull)

with ``s_c`` the signed Euclidean distance (pixels) of an image point to the
boundary of silhouette ``c``, bilinearly interpolated, ``pi_c`` the projection,
``z_c`` the depth and ``f_c`` the focal length.  ``D >= 0`` exactly on the
visual hull; ``D`` is clipped to a few voxels.  Points outside an image count
as outside its silhouette (the capture volume is seen by every camera).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import igl
import numpy as np
import trimesh
import trimesh.smoothing
from skimage.measure import marching_cubes

from facelift.errors import MeshError
from facelift.geometry.cameras import Camera, look_at
from facelift.geometry.mesh import Mesh
from facelift.geometry.topology import connected_components, edge_groups, fans_per_vertex, is_consistently_oriented
from facelift.viz.render import Renderer

__all__ = ["HULL_FLAVOURS", "MC_METHODS", "VoxelGrid", "studio_ring", "signed_silhouette_distance", "carve",
           "visual_hull", "mesh_grid", "surface_distance"]

#: How a visual hull is meshed (:func:`mesh_grid`); studios ship all of these kinds.
HULL_FLAVOURS = ("taubin", "raw", "blur", "laplacian", "decimated", "raw-decimated")
#: scikit-image marching-cubes variants.
MC_METHODS = ("lewiner", "lorensen")


@dataclass(frozen=True, eq=False)
class VoxelGrid:
    """A carved grid.

    Attributes
    ----------
    sdf : (nx, ny, nz) float32
        ``D`` of the module docstring at the grid points, metres, clipped to
        ``[-clip, clip]``; positive inside the visual hull.
    origin : (3,) float64
        World position of grid point ``(0, 0, 0)``; point ``(i, j, k)`` is at
        ``origin + voxel * (i, j, k)``.
    voxel : float
        Grid spacing (metres).
    """

    sdf: np.ndarray
    origin: np.ndarray
    voxel: float

    @property
    def occupied(self) -> np.ndarray:
        """``(nx, ny, nz) bool``: grid points inside every silhouette."""
        return self.sdf >= 0

    @property
    def shape(self) -> tuple:
        return self.sdf.shape


def studio_ring(n_views: int = 12, *, radius: float = 3.0, heights=(0.6, 1.4, 2.3), f: float | None = None,
                width: int = 1200, height: int = 1600, center=(0.0, 0.0, 1.0), up=(0.0, 0.0, 1.0),
                volume_radius: float = 0.9, volume_height: float = 2.2, azimuth0_deg: float = 0.0,
                prefix: str = "ring") -> list[Camera]:
    """A ring of calibrated cameras around a standing capture volume.

    Parameters
    ----------
    n_views : int
        Number of cameras, evenly spaced in azimuth.
    radius : float
        Horizontal distance of each camera from ``center`` (metres).
    heights : sequence of float
        Camera heights along ``up`` (above the floor plane through the origin);
        camera ``i`` takes ``heights[i % len(heights)]``.
    f : float, optional
        Focal length in pixels; default: the largest that keeps the whole
        capture volume (a cylinder of ``volume_radius`` and ``volume_height``
        standing on the floor under ``center``) inside every image, with a 2 %
        margin.
    width, height : int
        Image size (portrait by default: people are tall).
    center : (3,) float
        Point every camera looks at.
    up : (3,) float
        World up (image-up of every camera); the floor is the plane through
        the origin orthogonal to it.

    Returns
    -------
    list of Camera
        Named ``{prefix}_00``, ``{prefix}_01``, ..., zero distortion,
        principal point at the image centre.
    """
    up = np.asarray(up, dtype=np.float64)
    up = up / np.linalg.norm(up)
    center = np.asarray(center, dtype=np.float64)
    e1 = np.cross(up, [1.0, 0.0, 0.0] if abs(up[0]) < 0.9 else [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(up, e1)
    hs = list(heights) or [float(center @ up)]
    foot = center - up * (center @ up)  # centre of the volume on the floor
    eyes = []
    for i in range(int(n_views)):
        a = np.radians(azimuth0_deg) + 2 * np.pi * i / n_views
        eyes.append(foot + radius * (np.cos(a) * e1 + np.sin(a) * e2) + hs[i % len(hs)] * up)
    if f is None:
        # sample the capture cylinder and fit it into the image with unit focal length
        t = np.linspace(0, 2 * np.pi, 72, endpoint=False)
        ring = np.cos(t)[:, None] * e1 + np.sin(t)[:, None] * e2
        pts = np.concatenate([foot + volume_radius * ring + h * up for h in (0.0, volume_height)])
        need = np.inf
        for eye in eyes:
            c = look_at("tmp", eye, center, up, f=1.0, width=width, height=height)
            X = c.to_camera(pts)
            if np.any(X[:, 2] <= 0):
                raise ValueError("studio_ring: a camera is inside the capture volume (increase radius)")
            x, y = X[:, 0] / X[:, 2], X[:, 1] / X[:, 2]
            fx = (0.5 * width * 0.98) / np.abs(x).max()
            fy = (0.5 * height * 0.98) / np.abs(y).max()
            need = min(need, fx, fy)
        f = float(need)
    return [look_at(f"{prefix}_{i:02d}", eye, center, up, f=float(f), width=width, height=height)
            for i, eye in enumerate(eyes)]


def signed_silhouette_distance(sil: np.ndarray) -> np.ndarray:
    """``(h, w) float32``: signed distance (pixels) of each pixel centre to the silhouette boundary.

    Positive inside, negative outside; the boundary is taken half-way between
    a silhouette pixel and its nearest background pixel.
    """
    s = np.ascontiguousarray(sil, dtype=np.uint8)
    din = cv2.distanceTransform(s, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    dout = cv2.distanceTransform(1 - s, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    return np.where(s > 0, din - 0.5, -(dout - 0.5)).astype(np.float32)


def _sample_bilinear(img: np.ndarray, u: np.ndarray, v: np.ndarray, outside: float) -> np.ndarray:
    """Bilinear lookup at pixel coordinates (centres at integers); ``outside`` beyond the image."""
    h, w = img.shape
    n = len(u)
    # cv2.remap handles at most 32767 columns; fold the points into a 2-D map
    cols = 4096
    rows = (n + cols - 1) // cols
    mu = np.full(rows * cols, -10.0, np.float32)
    mv = np.full(rows * cols, -10.0, np.float32)
    mu[:n] = u
    mv[:n] = v
    out = cv2.remap(img, mu.reshape(rows, cols), mv.reshape(rows, cols), cv2.INTER_LINEAR,
                    borderMode=cv2.BORDER_CONSTANT, borderValue=float(outside))
    return out.ravel()[:n]


def carve(cameras: list[Camera], silhouettes: list[np.ndarray], bounds, voxel: float, *,
          clip_voxels: float = 3.0, _distances: list | None = None) -> VoxelGrid:
    """Carve a grid with calibrated silhouettes (vectorised, one camera at a time).

    Parameters
    ----------
    cameras : list of Camera
    silhouettes : list of (h, w) bool
        One per camera, as rendered or segmented.
    bounds : (2, 3) float
        ``[min, max]`` corners of the volume to carve (metres).
    voxel : float
        Grid spacing (metres).
    clip_voxels : float
        ``D`` is clipped to this many voxels either side of zero.

    Returns
    -------
    VoxelGrid

    Notes
    -----
    ``D(x) = min_c s_c(pi_c(x)) z_c(x) / f_c`` (module docstring).  The grid is
    never materialised as points: camera coordinates are sums of per-axis
    terms, ``R (o + h (i, j, k)) + t = (R o + t) + h i R e_x + h j R e_y + h k R e_z``.
    """
    if len(cameras) != len(silhouettes) or not cameras:
        raise ValueError("carve: need one silhouette per camera (and at least one camera)")
    b = np.asarray(bounds, dtype=np.float64).reshape(2, 3)
    voxel = float(voxel)
    n = np.maximum(np.ceil((b[1] - b[0]) / voxel).astype(int) + 1, 2)
    origin = b[0]
    clip = np.float32(clip_voxels * voxel)
    D = np.full(tuple(n), clip, np.float32)
    ii = [np.arange(n[k], dtype=np.float64) * voxel for k in range(3)]
    corners = np.array([[b[i][0], b[j][1], b[k][2]] for i in (0, 1) for j in (0, 1) for k in (0, 1)])
    for ci, (cam, sil) in enumerate(zip(cameras, silhouettes)):
        sil = np.asarray(sil, dtype=bool)
        if sil.shape != (cam.height, cam.width):
            raise ValueError(f"carve: silhouette of {cam.name} is {sil.shape}, camera is {(cam.height, cam.width)}")
        K = cam.K
        fbar = 0.5 * (K[0, 0] + K[1, 1])
        zmin = max(float(cam.depth(corners).min()), 1e-6)
        margin = int(np.ceil(float(clip) * fbar / zmin)) + 2
        if _distances is not None and _distances[ci] is not None:
            sd, off = _distances[ci]
        else:
            sd, off = _cropped_distance(sil, margin)
        R, t = cam.R, cam.t
        base = R @ origin + t
        # camera coordinates of every grid point, float32, by broadcasting per-axis terms
        Xc = [(base[r] + (R[r, 0] * ii[0])[:, None, None] + (R[r, 1] * ii[1])[None, :, None]
               + (R[r, 2] * ii[2])[None, None, :]).astype(np.float32) for r in range(3)]
        z = Xc[2]
        front = z > 1e-6
        zs = np.where(front, z, np.float32(1.0))
        u = (np.float32(K[0, 0]) * Xc[0] + np.float32(K[0, 1]) * Xc[1]) / zs + np.float32(K[0, 2] - off[0])
        v = np.float32(K[1, 1]) * Xc[1] / zs + np.float32(K[1, 2] - off[1])
        s = _sample_bilinear(sd, u.ravel(), v.ravel(), outside=-1e4).reshape(D.shape)
        d = np.where(front, s * zs / np.float32(fbar), -clip)
        np.minimum(D, np.clip(d, -clip, clip), out=D)
    return VoxelGrid(sdf=D, origin=origin.copy(), voxel=voxel)


def _cropped_distance(sil: np.ndarray, margin: int) -> tuple[np.ndarray, tuple[int, int]]:
    """Signed distance on the silhouette's box grown by ``margin`` pixels, and the box offset ``(x0, y0)``.

    Outside the box the distance is below ``-margin`` pixels, which the caller clips anyway.
    """
    rows = np.flatnonzero(sil.any(1))
    cols = np.flatnonzero(sil.any(0))
    if len(rows) == 0:
        return np.full((1, 1), -1e4, np.float32), (0, 0)
    y0, y1 = max(rows[0] - margin, 0), min(rows[-1] + margin + 1, sil.shape[0])
    x0, x1 = max(cols[0] - margin, 0), min(cols[-1] + margin + 1, sil.shape[1])
    return signed_silhouette_distance(sil[y0:y1, x0:x1]), (int(x0), int(y0))


def _largest_component(V: np.ndarray, F: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Keep the faces of the largest vertex-connected component; drop unused vertices."""
    n = len(V)
    ncomp, lab = connected_components(F, n)
    if ncomp > 1:
        flab = lab[F[:, 0]]
        F = F[flab == np.bincount(flab, minlength=ncomp).argmax()]
    used = np.unique(F)
    remap = np.full(n, -1, np.int64)
    remap[used] = np.arange(len(used))
    return V[used], remap[F]


def _drop_coincident_pairs(F: np.ndarray) -> np.ndarray:
    """``F`` without the faces whose three vertices another face also has (both of each pair are dropped).

    Two faces on the same three vertices, wound oppositely, are a membrane of
    zero volume: an edge of it has four faces.  scikit-image's Lewiner
    marching cubes makes such pairs on binary occupancy where an ambiguous
    cube face is resolved differently by the two cubes sharing it (a 4^3
    voxel pattern in ``tests/test_hull_flavours.py``); fast-simplification
    leaves them where a collapse breaks the link condition.  Dropping both
    faces of a pair leaves each of its edges with the two faces around the
    membrane, consistently oriented.
    """
    _, inv, cnt = np.unique(np.sort(F, axis=1), axis=0, return_inverse=True, return_counts=True)
    return F[cnt[inv.ravel()] == 1]


def _check_closed_manifold(F: np.ndarray, n: int, name: str) -> None:
    """Raise :class:`MeshError` unless ``F`` is a closed, oriented 2-manifold.

    Every undirected edge must have exactly two faces traversing it in
    opposite directions, and the faces around every vertex must form one fan
    (``validate(..., ("manifold", "closed", "oriented"))`` from one sort of
    the half-edges, for meshes of 10^5 triangles).
    """
    groups = edge_groups(F, n)
    bad = groups.count != 2
    if np.any(bad):
        k = groups.keys[np.argmax(bad)]
        raise MeshError(f"{name}: edge ({k // n}, {k % n}) has {groups.count[bad][0]} faces (need 2: closed, manifold)")
    if not is_consistently_oriented(F):
        raise MeshError(f"{name}: faces are not consistently oriented")
    fans = fans_per_vertex(F, n, groups)
    if np.any(fans > 1):
        v = int(np.argmax(fans > 1))
        raise MeshError(f"{name}: non-manifold vertex {v} ({int((fans > 1).sum())} in all)")


def _signed_volume(V: np.ndarray, F: np.ndarray) -> float:
    a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)


def visual_hull(V: np.ndarray, F: np.ndarray, cameras: list[Camera], *, voxel: float = 0.008,
                smooth_iterations: int = 10, bounds=None, silhouettes=None,
                offset: float = 0.25, hull: str = "taubin", mc_method: str = "lewiner",
                blur_sigma: float = 0.8, decimate: float = 0.5) -> Mesh:
    """The visual-hull mesh of a closed mesh seen by calibrated cameras (Paper I, Fig. 1(a)).

    Silhouettes are rendered exactly (:func:`facelift.viz.render.silhouette`),
    carved on a grid (:func:`carve`, coarse-to-fine: a pass at four times the
    voxel finds the hull's box) and meshed by :func:`mesh_grid` in one of the
    :data:`HULL_FLAVOURS` (default ``"taubin"``: marching cubes on the signed
    distance, largest component, lightly smoothed with Taubin lambda/mu, which
    does not shrink).

    Parameters
    ----------
    V : (n, 3) float, F : (m, 3) int
        The true surface (metres).
    cameras : list of Camera
        The studio (e.g. :func:`studio_ring`).
    voxel : float
        Grid spacing (metres); the triangles come out about this size.
    smooth_iterations : int
        Taubin (or, for ``hull="laplacian"``, Laplacian) iterations (0: none).
    bounds : (2, 3) float, optional
        Volume to carve; default the box of ``V`` grown by half its size.
    silhouettes : list of (h, w) bool, optional
        Precomputed silhouettes (default: rendered from ``V, F``).
    offset : float
        Conservative carving, in voxels: the surface is put at ``D = -offset * voxel``,
        slightly outside the exact hull, so that parts thinner than a voxel
        (fingers) are not lost between grid points.
    hull, mc_method, blur_sigma, decimate
        How the grid is meshed: see :func:`mesh_grid`.

    Returns
    -------
    Mesh
        Closed, edge-manifold, consistently oriented (counter-clockwise seen
        from outside), one component.

    Raises
    ------
    MeshError
        If the carved hull is empty or marching cubes gives a non-manifold mesh.

    Notes
    -----
    The carved field is ``D(x) = min_c s_c(pi_c(x)) z_c(x) / f_c`` (module
    docstring); the inside is ``D(x) >= -offset * voxel``.
    """
    V = np.asarray(V, dtype=np.float64)
    if hull not in HULL_FLAVOURS:
        raise ValueError(f"visual_hull: hull must be one of {', '.join(HULL_FLAVOURS)}, got {hull!r}")
    if mc_method not in MC_METHODS:
        raise ValueError(f"visual_hull: mc_method must be one of {', '.join(MC_METHODS)}, got {mc_method!r}")
    if silhouettes is None:
        r = Renderer.get()
        silhouettes = [r.silhouette(V, F, c) for c in cameras]
    if bounds is None:
        lo, hi = V.min(0), V.max(0)
        pad = 0.5 * (hi - lo) + 4 * voxel
        bounds = np.stack([lo - pad, hi + pad])
    bounds = np.asarray(bounds, dtype=np.float64)
    clip_voxels = 3.0
    coarse_voxel = 4 * voxel
    corners = np.array([[bounds[i][0], bounds[j][1], bounds[k][2]] for i in (0, 1) for j in (0, 1) for k in (0, 1)])
    dists = []
    for cam, sil in zip(cameras, silhouettes):
        fbar = 0.5 * (cam.K[0, 0] + cam.K[1, 1])
        zmin = max(float(cam.depth(corners).min()), 1e-6)
        dists.append(_cropped_distance(np.asarray(sil, bool), int(np.ceil(clip_voxels * coarse_voxel * fbar / zmin)) + 2))
    coarse = carve(cameras, silhouettes, bounds, coarse_voxel, clip_voxels=clip_voxels, _distances=dists)
    occ = np.argwhere(coarse.occupied)
    if len(occ) == 0:
        raise MeshError("visual hull: no grid point is inside every silhouette")
    lo = coarse.origin + coarse.voxel * (occ.min(0) - 1.5)
    hi = coarse.origin + coarse.voxel * (occ.max(0) + 1.5)
    grid = carve(cameras, silhouettes, np.stack([lo, hi]), voxel, clip_voxels=clip_voxels, _distances=dists)
    return mesh_grid(grid, hull=hull, offset=offset, smooth_iterations=smooth_iterations, mc_method=mc_method,
                     blur_sigma=blur_sigma, decimate=decimate, clip_voxels=clip_voxels)


def mesh_grid(grid: VoxelGrid, *, hull: str = "taubin", offset: float = 0.25, smooth_iterations: int = 10,
              mc_method: str = "lewiner", blur_sigma: float = 0.8, decimate: float = 0.5,
              clip_voxels: float = 3.0) -> Mesh:
    """Mesh a carved grid as one of the kinds of visual hull studios ship.

    Parameters
    ----------
    grid : VoxelGrid
    hull : {"taubin", "raw", "blur", "laplacian", "decimated", "raw-decimated"}
        ``taubin``: marching cubes on the signed distance ``D`` at
        ``-offset * voxel``, then ``smooth_iterations`` Taubin steps (the
        default: smooth, no voxel steps).
        ``raw``: binary occupancy ``D >= -offset * voxel`` meshed at 0.5,
        nothing else -- voxel steps, slivers and whatever degenerate
        triangles marching cubes makes are kept.
        ``blur``: the binary occupancy blurred by a Gaussian of
        ``blur_sigma`` voxels, meshed at 0.5, no smoothing.
        ``laplacian``: the raw hull after ``smooth_iterations`` plain
        (shrinking) Laplacian steps, ``lambda = 0.5``.
        ``decimated``: the Taubin hull reduced by quadric edge collapse
        (fast-simplification, Garland-Heckbert) by the fraction ``decimate``
        of its triangles.
        ``raw-decimated``: the raw hull reduced by one plain quadric edge collapse (fast-simplification's
        defaults, as ``trimesh.Trimesh.simplify_quadric_decimation`` calls it), nothing repaired: on voxel
        steps it folds faces over their neighbours, leaving edges of four or six faces that do not pair into
        sheets and triangles that cross the body (trial 15), as a user's decimated hull does.  Not checked as
        a closed manifold: the case loader repairs what it can (:func:`facelift.io.case.load_case`).
    offset : float
        The inside is ``D >= -offset * voxel``.
    smooth_iterations : int
        Taubin / Laplacian iterations.
    mc_method : {"lewiner", "lorensen"}
        scikit-image's marching-cubes variant.
    blur_sigma : float
        Gaussian sigma in voxels (``hull="blur"``).
    decimate : float
        Fraction of the triangles removed (``hull="decimated"``), in ``[0, 1)``.
    clip_voxels : float
        The clip of ``grid.sdf`` (:func:`carve`), in voxels: the value the grid is padded with.

    Returns
    -------
    Mesh
        Largest component, oriented outwards (counter-clockwise seen from outside).

    Raises
    ------
    MeshError
        If the mesh is not a closed, oriented 2-manifold (``lorensen`` can
        leave cracks at ambiguous cube faces).

    Notes
    -----
    Taubin: ``x += lambda L(x)`` then ``x -= nu L(x)`` (``lambda = 0.5``,
    ``nu = 0.53``, ``L`` the umbrella Laplacian; ``trimesh.smoothing``).
    Laplacian: ``x += lambda L(x)`` only.
    """
    from skimage.measure import marching_cubes

    if hull not in HULL_FLAVOURS:
        raise ValueError(f"mesh_grid: hull must be one of {', '.join(HULL_FLAVOURS)}, got {hull!r}")
    if mc_method not in MC_METHODS:
        raise ValueError(f"mesh_grid: mc_method must be one of {', '.join(MC_METHODS)}, got {mc_method!r}")
    if hull in ("decimated", "raw-decimated") and not 0.0 <= decimate < 1.0:
        raise ValueError(f"mesh_grid: decimate must be in [0, 1), got {decimate}")
    level = np.float32(-offset * grid.voxel)
    if hull in ("taubin", "decimated"):
        field = np.pad(grid.sdf, 1, constant_values=-grid.voxel * clip_voxels)
        # a grid value exactly on the level gives degenerate triangles: nudge it
        field = np.where(field == level, level - np.float32(1e-7), field)
        iso = float(level)
    else:
        field = np.pad((grid.sdf >= level).astype(np.float32), 1, constant_values=0.0)
        if hull == "blur":
            from scipy.ndimage import gaussian_filter

            field = gaussian_filter(field, sigma=float(blur_sigma), mode="constant", cval=0.0)
        iso = 0.5
    verts, faces, _, _ = marching_cubes(field, level=iso, spacing=(grid.voxel,) * 3, method=mc_method,
                                        allow_degenerate=False)
    Vh = verts.astype(np.float64) + grid.origin - grid.voxel
    Fh = _drop_coincident_pairs(faces.astype(np.int64))
    Vh, Fh = _largest_component(Vh, Fh)
    if _signed_volume(Vh, Fh) < 0:
        Fh = Fh[:, ::-1].copy()
    if smooth_iterations > 0 and hull in ("taubin", "decimated", "laplacian"):
        tm = trimesh.Trimesh(Vh, Fh, process=False, validate=False)
        if hull == "laplacian":
            trimesh.smoothing.filter_laplacian(tm, lamb=0.5, iterations=int(smooth_iterations),
                                               volume_constraint=False)
        else:
            trimesh.smoothing.filter_taubin(tm, lamb=0.5, nu=0.53, iterations=int(smooth_iterations))
        Vh = np.asarray(tm.vertices, dtype=np.float64)
    _check_closed_manifold(Fh, len(Vh), "visual hull")
    if hull == "decimated" and decimate > 0:
        Vh, Fh = _decimate(Vh, Fh, decimate)
    if hull == "raw-decimated" and decimate > 0:
        import fast_simplification

        Vd, Fd = fast_simplification.simplify(np.array(Vh, dtype=np.float64), np.array(Fh, dtype=np.int32),
                                              target_reduction=float(decimate))
        Vh, Fh = np.asarray(Vd, dtype=np.float64), np.asarray(Fd, dtype=np.int64)
    return Mesh(Vh, Fh)


def _decimate(V: np.ndarray, F: np.ndarray, fraction: float) -> tuple[np.ndarray, np.ndarray]:
    """Quadric edge collapse (fast-simplification) removing ``fraction`` of the triangles.

    fast-simplification does not check the link condition: at times it
    leaves a pair of coincident faces (a fin, four faces on an edge).  Such
    pairs are dropped; if the mesh is still not a closed 2-manifold the
    decimation is redone less aggressively (``agg`` 3, then 1, then 0).

    Raises
    ------
    MeshError
        If no attempt gives a closed, oriented 2-manifold.
    """
    import fast_simplification

    err = None
    for agg in (3.0, 1.0, 0.0):
        Vd, Fd = fast_simplification.simplify(np.array(V, dtype=np.float64), np.array(F, dtype=np.int32),
                                              target_reduction=float(fraction), agg=agg)
        Vd = np.asarray(Vd, dtype=np.float64)
        Fd = np.asarray(Fd, dtype=np.int64)
        Fd = Fd[(Fd[:, 0] != Fd[:, 1]) & (Fd[:, 1] != Fd[:, 2]) & (Fd[:, 2] != Fd[:, 0])]
        Fd = _drop_coincident_pairs(Fd)
        Vd, Fd = _largest_component(Vd, Fd)
        if _signed_volume(Vd, Fd) < 0:
            Fd = Fd[:, ::-1].copy()
        try:
            _check_closed_manifold(Fd, len(Vd), "visual hull (decimated)")
        except MeshError as e:
            err = e
            continue
        return Vd, Fd
    raise err


def surface_distance(P: np.ndarray, mesh: Mesh) -> np.ndarray:
    """``(p,) float``: unsigned distance of points ``P`` to the surface of ``mesh``."""
    d2, _, _ = igl.point_mesh_squared_distance(np.asarray(P, dtype=np.float64), mesh.V, mesh.F)
    return np.sqrt(d2)
