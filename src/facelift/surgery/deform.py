"""Ways to reshape the template's mask onto the person.

The paper's way is the pyramid transform (:mod:`facelift.surgery.pyramids`, paper
III-B).  The alternatives here are what a user could otherwise reach for; the
pipeline runs them through the *same* surgery (same mask, same cut, bridge,
shore adaptation and hole filling) so that only the deformation differs
(the benchmark against the alternatives, ``benchmarks/bench_accuracy.py``):

``pyramids``  paper III-B: per-pyramid coordinates (u, v, delta) re-evaluated
              with the person's CPs and barycenter.
``tps``       a thin-plate-spline warp of the template through the same CPs
              and barycenter (``scipy.interpolate.RBFInterpolator``): smooth,
              exact at the CPs, no notion of pyramids.
``nricp``     the template first warped by ``tps``, then registered onto the
              low-resolution body with non-rigid ICP (Amberg et al. 2007,
              ``trimesh.registration.nricp_amberg``) with the CPs as
              landmarks: it follows the visual hull, eye sockets and all.

All functions are pure: ``(P (n, 3), ...) -> P' (n, 3)``.
"""

from __future__ import annotations

import hashlib
import threading
from collections import OrderedDict
from dataclasses import dataclass

import igl
import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import dijkstra
from scipy.spatial import ConvexHull, QhullError, cKDTree

from facelift.errors import SurgeryError
from facelift.geometry.submesh import faces_reaching_box
from facelift.geometry.topology import boundary_loops, uniform_laplacian, unique_edges
from facelift.surgery.pyramids import transform_points

__all__ = ["DEFORMERS", "SEAMS", "pyramid_warp", "pyramids_hull_warp", "hull_offset_from_cps", "tps_warp", "nricp_warp",
           "seam_pull", "seam_pullable", "seam_pull_radii", "band_looseness_pull", "polyline_closest", "slice_tightness", "outward_pull",
           "local_looseness", "measured_spare", "tied_solve", "fused_move", "smooth_field", "Fairing", "smooth_normals"]

DEFORMERS = ("pyramids_hull", "pyramids", "tps", "nricp")

#: how the external CPs meet the body: ``snap`` (paper III-B: the CPs onto the body's closest point)
#: or ``pull`` (the body's seam band onto the measured CPs, :func:`seam_pull`)
SEAMS = ("pull", "snap")


def pyramid_warp(P, B, bases, B_new, bases_new):
    """The paper's pyramid transform (III-B, Fig. 3), continued to the points the cones miss.

    A point inside a pyramid of ``(B, bases)`` keeps its pyramid coordinates
    ``(u, v, delta)``, re-evaluated with ``(B_new, bases_new)``.  A point
    outside every cone but in front of ``B`` for some base (a mask pocket,
    e.g. the back of a mouth cavity) is not in the paper: here it follows the
    linear map of the nearest cone, continued beyond its sides
    (``extend=True`` of :func:`facelift.surgery.pyramids.pyramid_coordinates`).

    Returns
    -------
    P_new : (n, 3) float
    attached : (n,) bool
        Whether each point was given a pyramid; False only for points behind
        ``B`` for every base (or on it), which are returned unchanged.
    """
    return transform_points(P, B, bases, B_new, bases_new, extend=True)


def tps_warp(P, src, dst, *, smoothing: float = 0.0):
    """Thin-plate-spline warp ``f`` with ``f(src_i) = dst_i``, applied to ``P``.

    Parameters
    ----------
    P : (n, 3) points to move
    src, dst : (c, 3) corresponding control points (c >= 4, not coplanar)

    Notes
    -----
    ``f(x) = A x + b + sum_i w_i phi(|x - src_i|)`` with the polyharmonic
    kernel ``phi(r) = r^2 log r`` and an affine part, minimising bending
    energy (Bookstein 1989).  ``RBFInterpolator`` solves for ``w, A, b``.
    """
    from scipy.interpolate import RBFInterpolator  # (on use: not on the default run's path)

    src = np.asarray(src, float)
    dst = np.asarray(dst, float)
    if len(src) < 4:
        raise SurgeryError(f"tps warp needs at least 4 control points, got {len(src)}")
    rbf = RBFInterpolator(src, dst - src, kernel="thin_plate_spline", smoothing=smoothing, degree=1)
    P = np.asarray(P, float)
    return P + rbf(P)


def nricp_warp(V, F, src, dst, cp_vertex, target_V, target_F, *, steps=None):
    """TPS warp, then non-rigid ICP of the mask onto the body with CP landmarks.

    Parameters
    ----------
    V, F : the template mask (vertices to move and its faces; F indexes V)
    src, dst : (c, 3) CP correspondences for the initial TPS warp
    cp_vertex : (c,) vertex of each CP in ``V`` (landmarks)
    target_V, target_F : the body's head region to register onto

    Notes
    -----
    Amberg et al., *Optimal Step Nonrigid ICP Algorithms for Surface
    Registration*, CVPR 2007: per-vertex affine transforms, stiffness
    ``ws`` decreasing over steps, landmark weight ``wl``.
    """
    import trimesh  # (on use: ``import trimesh`` costs 0.2-0.5 s, issue 12)
    from trimesh.registration import nricp_amberg

    V0 = tps_warp(V, src, dst)
    src_mesh = trimesh.Trimesh(V0, F, process=False, validate=False)
    tgt = trimesh.Trimesh(target_V, target_F, process=False, validate=False)
    if steps is None:
        # (ws stiffness, wl landmarks, wn normals, max_iter): stiff to flexible
        steps = [[0.02, 10, 0.5, 10], [0.007, 5, 0.5, 10], [0.002, 2.5, 0.5, 10]]
    diag = float(np.linalg.norm(V0.max(0) - V0.min(0)))
    out = nricp_amberg(src_mesh, tgt, source_landmarks=np.asarray(cp_vertex, np.int64),
                       target_positions=np.asarray(dst, float)[:len(cp_vertex)], steps=steps,
                       distance_threshold=0.1 * diag)
    return np.asarray(out, float)


def _smoothstep(x):
    """``3 x^2 - 2 x^3`` on ``[0, 1]`` (clipped): 0 at 0, 1 at 1, flat at both ends."""
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


@dataclass(frozen=True)
class MaskGraph:
    """What :func:`outward_pull` and :func:`_outer_band_distance` read of the mask's faces ``F`` alone (its graph).

    ``loops``: :func:`~facelift.geometry.topology.boundary_loops`; ``E``: the unique edges; ``lap``: the uniform
    Laplacian on ``n`` vertices (csr) and ``lap_tl`` its ``L^T L`` (sparse; every array read-only).  The template's mask is the
    same faces in the re-read's first pass and in the final pass (and on every run of a batch): built once per
    faces' bytes by :func:`mask_graph`, the same arrays as computed each time (issue 12).
    """

    loops: tuple
    E: np.ndarray
    lap: sp.csr_matrix
    lap_tl: sp.spmatrix


#: :func:`mask_graph`'s memo: the last few masks' graphs, by a digest of ``F`` and ``n``
_GRAPHS: OrderedDict = OrderedDict()
_GRAPHS_SIZE = 4
_GRAPHS_LOCK = threading.Lock()


def _frozen(a):
    a = np.asarray(a)
    a.setflags(write=False)
    return a


def mask_graph(F, n: int) -> MaskGraph:
    """:class:`MaskGraph` of the faces ``F`` (m, 3) on ``n`` vertices, computed once per faces' bytes (memo of 4)."""
    F = np.ascontiguousarray(F, dtype=np.int64)
    h = hashlib.blake2b(repr((F.shape, int(n))).encode(), digest_size=20)
    h.update(memoryview(F).cast("B"))
    key = h.digest()
    with _GRAPHS_LOCK:
        got = _GRAPHS.get(key)
        if got is not None:
            _GRAPHS.move_to_end(key)
            return got
    loops = tuple(_frozen(np.array(loop, dtype=np.int64)) for loop in boundary_loops(F))
    E, _ = unique_edges(F)
    lap = uniform_laplacian(F, n)
    lap_tl = lap.T @ lap  # (as outward_pull formed it: the same format, the same sum below)
    for m in (lap, lap_tl):
        for a in (m.data, m.indices, m.indptr):
            a.setflags(write=False)
    got = MaskGraph(loops, _frozen(E), lap, lap_tl)
    with _GRAPHS_LOCK:
        _GRAPHS[key] = got
        while len(_GRAPHS) > _GRAPHS_SIZE:
            _GRAPHS.popitem(last=False)
    return got


def _outer_band_distance(P, F):
    """(n,) shortest edge-path length from each vertex of (P, F) to its longest boundary loop."""
    g = mask_graph(F, len(P))
    loops = g.loops
    if not loops:
        return np.full(len(P), np.inf)
    outer = max(loops, key=len)
    E = g.E
    w = np.linalg.norm(P[E[:, 0]] - P[E[:, 1]], axis=1)
    G = sp.coo_matrix((np.concatenate([w, w]), (np.concatenate([E[:, 0], E[:, 1]]), np.concatenate([E[:, 1], E[:, 0]]))),
                      shape=(len(P), len(P))).tocsr()
    return dijkstra(G, indices=np.asarray(outer), min_only=True)


def pyramids_hull_warp(V, F, B, bases, B_new, bases_new, body_V, body_F, *, body_faces=None, offset="auto",
                       clamp=True, band=0.0, cp_falloff=0.04, tightness=None, section_radius=None, outward=False,
                       outward_tol=0.001, outward_spread=0.008, outward_max=0.006, outward_cp_radius=0.006,
                       outward_kappa=0.015, outward_local=0.0, outward_hold=1.0, outward_ties=None,
                       looseness=None, looseness_width=0.02, looseness_weight=1.0, looseness_band=0.05, looseness_below=None,
                       hull_smooth=0.0, return_outward=False, outward_release_band=0.0, looseness_concave=0.0,
                       looseness_two_sided=0.0, looseness_two_sided_max=None, looseness_two_sided_drop=0.0,
                       looseness_measured=None, looseness_measured_radius=0.0, looseness_fuse=0.0,
                       chin_fuse=0.0, chin_below=None, chin_normal=(-0.1, 0.3), chin_max_excess=None,
                       chin_lateral=None):
    """Paper III-B pyramids, then the visual-hull constraint: no part of the face outside the hull.

    An improvement of ours (not in the paper).  A visual hull contains the
    person: every silhouette cone contains the body, so their intersection
    does (up to the carving's own tolerance).  The pyramids carry the
    template's generic shape between the CPs; where that shape sticks out of
    the hull (fuller cheeks, a wider jaw or forehead than the person's) it
    is certainly wrong, while inside the hull it may be right (the hull
    cannot see concavities: eye sockets, the sides of the nose, the mouth).
    So the mask is pulled *inwards only*, onto the hull, where it lies
    outside it; the CPs, measured in the photographs, keep their positions.

    Parameters
    ----------
    V : (n, 3) float
        Template mask vertices (the template's frame).
    F : (m, 3) int
        Mask faces indexing ``V`` (used only when ``band > 0``).
    B, bases : (3,), (k, 3, 3) float
        Template barycenter and pyramid bases (as :func:`pyramid_warp`).
    B_new, bases_new : (3,), (k, 3, 3) float
        The person's barycenter and bases (snapped CPs).
    body_V, body_F : (N, 3) float, (M, 3) int
        The (refined) visual-hull body, closed and outward oriented.
    body_faces : (M,) bool, optional
        Faces to project onto (the head region); default all.
    offset : float or "auto"
        How far the hull is known to lie outside the true surface (metres;
        conservative carving, e.g. a quarter voxel).  Points less than
        ``offset`` inside the hull are moved to depth ``offset``.  0: onto
        the hull surface itself (no assumption about the carving).
        ``"auto"`` (default): estimated from the CPs (see Notes); on synthetic
        captures it finds the carving's quarter voxel within about 0.3 mm
        for voxels of 5 to 15 mm.
    clamp : bool
        Apply the inward-only hull constraint (the method).  False leaves
        only the band pull (for comparison).
    band : float
        Width of an outer band of the mask, as a fraction of the mask's
        bounding-box diagonal, pulled onto the hull in *both* directions
        with a weight falling smoothly from 1 at the mask border to 0 at
        ``band``; 0 (default) disables it.  Measured not to help on
        synthetic captures (``benchmarks/README.md``).
    cp_falloff : float
        Radius, as a fraction of the mask diagonal, over which the
        correction fades to zero at every CP (the CPs are measured; a CP
        triangulated a millimetre outside the hull must not get a dimple
        around it).
    tightness, section_radius : (n,) float, optional
        :func:`slice_tightness` of each vertex of ``V`` (``outward`` needs the first).
    outward : bool
        Also pull the mask *outwards* where the hull is tight and the mask
        deeper than ``offset`` inside it (:func:`outward_pull`, needs ``F``
        and ``tightness``; ``outward_tol``, ``outward_spread``,
        ``outward_max`` and ``outward_cp_radius`` are its lengths in metres,
        ``outward_kappa`` the ring's looseness per unit ``section_radius``).
    outward_local : float
        Width (metres) of the CPs' local looseness for the outward pull
        (:func:`local_looseness`: the depths inside the hull of the CPs that
        lie where the template is tight, interpolated over the mask, shrunk
        to ``offset``); the pull's target depth is then at least that.  0
        (default): the global ``offset`` everywhere (measured: it eases the
        concavities and costs the convex cheekbones and brows as much,
        ``benchmarks/results/one_view_depth.md``).
    outward_hold : float
        Weight holding the mask where the template is concave (tightness
        above ``outward_tol``) at its pyramid position in the outward pull's
        solve (:func:`outward_pull`'s ``hold``): the pull spread from a tight
        nose ridge or cheek profile no longer drags the nose wings, nasion and
        flat cheek out with it.  Default 1 (chosen on the tuning captures of
        ``benchmarks/bench_accuracy_raw.py --tuning``: 1, 5 and 25 give the same
        face error there); 0: free (the release before).
    outward_ties : (k, 2) int, optional
        Vertex pairs of ``V`` whose outward moves are tied (:func:`outward_pull`'s ``ties``).
    looseness : ``(anchors (k, 3), depth (k,))``, optional
        The hull's looseness measured at points of its surface (metres;
        :func:`facelift.surgery.silhouette.hull_looseness`: on its outline in the
        photographs).  The clamp's depth (and the outward pull's target) at each
        point is then ``max(offset, L(p))``, ``L`` their :func:`local_looseness`
        (kernel ``looseness_width``, prior ``offset`` with weight
        ``looseness_weight``): where the photographs show the hull looser than the
        CPs say (the neck under the jaw), the face goes as deep.  Away from every
        anchor ``L`` falls back to ``offset``; ``depth`` is clipped at 0 (the hull
        contains the person) and at ``0.03 diag``.  Only in a band along the mask's
        border (it needs ``F``; without faces, as :meth:`Deformation.warp` calls it,
        nothing changes: the band's part is returned in the outward residual)::

            depth(p) = offset + S(1 - g(p) / looseness_band) B(p) max(L(p) - offset, 0)

        ``g`` the path length to the border, ``B(p) = S(((B_new - p) . up) / ramp)``
        with ``looseness_below = (up, ramp)`` (else 1): only below the barycenter.
    looseness_width, looseness_weight : the kernel's width (metres) and the prior's weight (:func:`local_looseness`)
    looseness_band : float, the band's width (metres, path length from the mask's border); 0: off
    looseness_below : ``(up (3,), ramp)``, optional, see ``looseness``
    hull_smooth : float
        Length (metres) below which the hull's own shape is not followed: the
        hull-driven displacement (the inward clamp and the outward pull, not
        the pyramids) is low-passed over the mask by :func:`smooth_field`
        with this length, then faded to zero at the CPs again.  A visual hull
        has no shape finer than its carving: meshed from binary voxels it has
        the voxels' steps, decimated it has flat facets, and a closest-point
        projection copies either into the face.  0 (default here): none;
        the pipeline passes the input hull's own facet size
        (``pipeline.HULL_SMOOTH`` times the median edge of the head's faces).
    looseness_concave : float, >= 0
        In the looseness band, the depth read on the hull's outline plus this many times the template's own
        depth inside its horizontal section's convex hull (``tightness``, scaled to the person by the bases'
        spread): ``L(p) + looseness_concave s t(p)``.  A ring of cameras carves each section of the head down
        towards its convex hull (Laurentini 1994), so where the hull's outline touches the person its
        looseness is the reading, and where the skin lies ``t`` inside the section's convex hull (the side of
        the neck under the jaw: 3-4 mm on the template) it lies that much deeper still.  0 (default): the
        reading alone; needs ``tightness`` (benchmarks/results/neck5.md)
    looseness_two_sided : float in [0, 1]
        In the looseness band, a mask point already deeper inside the hull than the band's depth is also moved
        out towards it, by this fraction of the band's weight: ``D += k beta(p) (1 - S(e / TWO_SIDED_MAX))
        (c - depth n - P)`` with ``e`` its excess depth (the inward clamp holds the band *at least* that deep;
        this holds it *at* that depth, so a strip a too-deep one-view neck CP dragged inside the person comes
        back; benchmarks/results/neck5.md's "next step", neck6.md).  Excess beyond ``TWO_SIDED_MAX`` (the throat,
        under the chin, where another part of the head spans the section) is left alone.  0 (default): off
    looseness_two_sided_max : float, optional
        The excess depth (metres) over which the two-sided move fades out (default :data:`TWO_SIDED_MAX`)
    looseness_two_sided_drop : float
        The two-sided move only this far (metres) below the barycenter and more, fading in over
        ``looseness_below``'s ramp (0: the band's own extent), to spare the ears (tragus, ear lobe; neck6.md)
    looseness_measured : (k, 3) float, optional
        Points whose depth the photographs measured (CPs triangulated from two or more photographs): near them
        the pyramids already carry a measured depth, so the band's priors (``looseness_concave``'s concavity and
        ``looseness_two_sided``'s outward move) give way to it, by :func:`measured_spare` (``S(d / r)``, ``d``
        the distance to the nearest such point, ``r`` = ``looseness_measured_radius``); the inward clamp at the
        reading stays (neck7.md: the band made the neck worse beside the triangulated neck CPs of an independent
        generator's captures)
    looseness_measured_radius : float
        ``r`` (metres); 0 (default): off
    looseness_fuse : float in [0, 1]
        Instead of ``looseness_two_sided``: the band's depth fused with the pyramids' own, weight ``k``.  The
        inward clamp holds the band at least at the reading ``L`` (the hull contains the person: a bound), and
        ``L + looseness_concave s t`` (the prior) is not a bound but one estimate of the skin's depth, the
        pyramids' depth ``d`` (from the CPs) the other; :func:`fused_move` moves each band point about to ``(1 -
        k w) d + k w (L' + c s t)`` (``w`` the band's weight times the ``looseness_two_sided_drop`` ramp and the
        ``_max`` fade, as for the two-sided band; ``L'`` and the concavity term tapered by the band weight, the
        concavity by the level normal and :data:`CONCAVE_MAX`).  The form is an inverse-variance fusion of two
        estimates; ``k = 0.5`` and ``c = 0.5`` were chosen on a grid (k 0.3 / 0.5 / 1, c 0 / 0.5 / 1) over 19
        choosing captures of two generators (neck7.md), not derived: the strip's measured depth RMS barely
        moved (1.66 -> 1.61 mm on ours), so the two estimates' errors are correlated.  0 (default): off
    outward_release_band : float in [0, 1]
        The outward pull's border hold released where the looseness band's weight ``S(1 - g /
        looseness_band) B(p)`` (below) exceeds this at the border (0: held everywhere, the default; e.g. 0.5:
        the lower seam, where the photographs measured the hull's looseness, is pulled out to that depth
        like the band's inside; benchmarks/results/neck5.md)
    chin_fuse : float in [0, 1]
        Below the chin, the mask's depth ``d`` inside the hull (after the clamp) fused with the hull's own looseness
        ``offset``: :func:`fused_move` to about ``(1 - k w) d + k w offset``, ``k = chin_fuse``, ``w`` the product
        of :func:`under_chin_weight` (``chin_below = (chin CP, up, ramp)``, ``chin_normal``) and, with
        ``chin_lateral = (axis, centre, width)`` in the template's frame, :func:`midline_weight` of ``V``; the
        band's fusion (``looseness_fuse``) gives way there (one fusion per point), and the move fades out over
        ``chin_max_excess`` of excess depth (default :data:`TWO_SIDED_MAX`).  Needs ``F`` (point by point: off).
        A ring of cameras sees the profile below the chin (its underside, the front of the neck) on its outline,
        so the hull is as tight there as at any rim (Laurentini 1994), while the template carries a slim
        person's chin-neck angle between the chin_under and throat CPs: on heavier and older necks the pyramids
        put the mask 3-5 mm inside the person there (issue 11, benchmarks/results/throat_s13.md).  0 (default
        here): off; the pipeline passes ``pipeline.CHIN_OPTIONS``
    chin_below, chin_normal, chin_max_excess, chin_lateral : see ``chin_fuse``
    return_outward : bool
        Also return the mask-wide part of the displacement: what the same call
        point by point (``F`` empty) lacks, the outward pull and the smoothing's
        change (zeros without either).

    Returns
    -------
    P_new : (n, 3) float

    Raises
    ------
    SurgeryError
        A mask vertex lies behind the barycenter (as for ``pyramids``).

    Notes
    -----
    With ``P`` the pyramid transform of a vertex (paper III-B, Fig. 3),
    ``c(P)`` its closest point on the hull, ``n`` the hull's outward
    (pseudo)normal there, ``s(P) = (P - c) . n`` the signed distance
    (positive outside) and ``S(x) = 3x^2 - 2x^3``::

        D_clamp = [s > -offset] (c - offset n - P)          (inward only)
        w_band  = S(1 - g(P) / (band * diag))               (g: path length to the mask border)
        D       = S(d_cp / (cp_falloff * diag)) (w_band (c - P) + (1 - w_band) D_clamp)
        P'      = P + D

    ``D`` is continuous (``D_clamp`` vanishes where ``s = -offset``), zero at
    every CP, and zero wherever the pyramids already put the face inside
    the hull (deeper than ``offset``).  With ``hull_smooth`` the clamp is
    low-passed before the CP fade, so these hold at the hull's own scale only:
    the clamp spreads a little onto vertices already inside, and a vertex
    may stay outside the hull by up to about the hull's facet amplitude (the
    demo: at most 0.33 mm); the cotangent Laplacian's negative weights
    (obtuse template triangles) may overshoot slightly.

    ``offset="auto"``: the first quartile of the depths ``max(0, -s)`` of the
    CPs that are not on the hull (the snapped external CPs are).  About a
    quarter of the internal CPs are convex points the silhouettes graze
    (nose tip, lips, chin, brows, cheekbones), where the hull is as tight as
    its carving allows, so their depth measures how much too big it is.
    It is capped at 3 % of the mask diagonal (about 7 mm on a face).
    """
    P, inside = transform_points(V, B, bases, B_new, bases_new, extend=True)  # = pyramid_warp
    if not inside.all():
        raise SurgeryError(f"{int((~inside).sum())} mask vertices lie behind the barycenter")
    body_V = np.ascontiguousarray(body_V, dtype=np.float64)
    body_F = np.asarray(body_F, dtype=np.int64)
    if body_faces is not None:
        body_F = body_F[np.asarray(body_faces, dtype=bool)]
    if len(body_F) == 0:
        raise SurgeryError("pyramids_hull: no body face to project onto")
    cps = np.unique(np.asarray(bases_new, dtype=np.float64).reshape(-1, 3), axis=0)
    if isinstance(offset, str) and offset != "auto":
        raise ValueError(f"offset must be a length or 'auto', got {offset!r}")
    # the mask's points and (for offset="auto") the CPs in one query: the hull's pseudonormals and tree
    # are built once (each point's answer does not depend on the others queried with it)
    Q = np.vstack([P, cps]) if isinstance(offset, str) else P
    S, _, C, N = igl.signed_distance(np.ascontiguousarray(Q), body_V, np.ascontiguousarray(body_F),
                                     sign_type=igl.SIGNED_DISTANCE_TYPE_PSEUDONORMAL)
    S_cps, (S, C, N) = S[len(P):], (S[:len(P)], C[:len(P)], N[:len(P)])
    N = N / np.maximum(np.linalg.norm(N, axis=1, keepdims=True), 1e-300)
    diag = float(np.linalg.norm(P.max(0) - P.min(0)))
    if isinstance(offset, str):
        offset = min(_offset_from_depths(S_cps, 1e-6 * diag), 0.03 * diag)  # = hull_offset_from_cps
    depth = offset
    release = None
    two = prior = None
    if looseness is not None and len(np.reshape(looseness[1], -1)) and len(F) and looseness_band > 0:
        g = _outer_band_distance(P, np.asarray(F, dtype=np.int64))  # path length to the mask's border (the seam)
        beta = _smoothstep(1.0 - g / looseness_band)
        if looseness_below is not None:  # (up (3,), ramp): only below the barycenter, fading over ``ramp``
            up, ramp = np.asarray(looseness_below[0], float), float(looseness_below[1])
            beta = beta * _smoothstep(((np.asarray(B_new, float) - P) @ up) / ramp)
        release = beta > outward_release_band if outward_release_band > 0 else None
        near = beta > 0
        L = np.full(len(P), float(offset))
        L[near] = local_looseness(P[near], looseness[0], np.clip(np.asarray(looseness[1], float), 0.0, 0.03 * diag),
                                  width=looseness_width, prior=offset, prior_weight=looseness_weight)
        spare = prior = None
        if looseness_measured is not None and looseness_measured_radius > 0:  # the priors give way to measurements
            spare = measured_spare(P, looseness_measured, looseness_measured_radius)
        if looseness_concave > 0 and tightness is not None:  # the section's concavity under its convex hull
            t = _spread_ratio(bases, bases_new) * np.asarray(tightness, float)[near]
            t = t * (1.0 - _smoothstep(t / CONCAVE_MAX - 1.0))  # deeper: another part spans the section (the chin)
            if spare is not None:  # (after the fade: sparing never brings back concavity the fade removed)
                t = t * spare[near]
            if looseness_below is not None:  # only where the horizontal sections carve it: the hull's normal level
                t = t * (1.0 - np.clip(N[near] @ up, -1.0, 1.0) ** 2) ** CONCAVE_LEVEL_POWER
            if looseness_fuse > 0:  # the concavity enters the prior only, not the bound
                prior = offset + beta * np.maximum(L - offset, 0.0)
                prior[near] = prior[near] + beta[near] * looseness_concave * t
            else:
                L[near] = L[near] + looseness_concave * t
        depth = offset + beta * np.maximum(L - offset, 0.0)
        if looseness_fuse > 0 and looseness_two_sided > 0:
            raise ValueError("looseness_fuse and looseness_two_sided are alternatives: give one")
        if looseness_fuse > 0 and prior is None:
            prior = depth
        if looseness_two_sided > 0 or looseness_fuse > 0:
            two = np.clip(float(looseness_two_sided or looseness_fuse), 0.0, 1.0) * beta
            if looseness_two_sided_drop > 0 and looseness_below is not None:  # only this far below the barycenter
                two = two * _smoothstep(((np.asarray(B_new, float) - P) @ up - looseness_two_sided_drop) / ramp)
            if spare is not None:
                two = two * spare
    depth_v = np.broadcast_to(np.asarray(depth, dtype=np.float64), S.shape)
    chin = None
    if clamp and chin_fuse > 0 and chin_below is not None and len(F):  # under the chin: the hull's rims
        chin = float(np.clip(chin_fuse, 0.0, 1.0)) * under_chin_weight(P, np.asarray(F, dtype=np.int64), chin_below,
                                                                       normal=chin_normal)
        if chin_lateral is not None:  # (axis, centre, width) in the template's frame: near the midline only
            chin = chin * midline_weight(V, *chin_lateral)
        if two is not None:  # one fusion per point: the band's gives way where the chin's applies
            two = two * (1.0 - chin / max(float(chin_fuse), 1e-12))
    D = np.zeros_like(P)
    if clamp:
        move = S > -depth_v
        D[move] = C[move] - depth_v[move, None] * N[move] - P[move]
        if two is not None and prior is not None:  # the band's prior and the pyramids' depth fused
            D = D + fused_move(np.maximum(-S, depth_v), N, prior, two, max_excess=looseness_two_sided_max)
        elif two is not None:  # the band held at its depth from both sides: deeper points come out to it
            D = D + two_sided_move(S, C, N, P, depth_v, two, max_excess=looseness_two_sided_max)
        if chin is not None:  # under the chin the mask's depth (after the clamp) fused with the hull's own, offset
            D = D + fused_move(np.maximum(-S, depth_v), N, np.full(len(P), float(offset)), chin,
                               max_excess=chin_max_excess)
    if band > 0:
        g = _outer_band_distance(P, np.asarray(F, dtype=np.int64))
        wb = _smoothstep(1.0 - g / (band * diag))[:, None]
        D = wb * (C - P) + (1.0 - wb) * D
    smooth = hull_smooth > 0 and len(F) > 0
    if smooth:  # the hull's steps and facets are not the person's shape
        F = np.asarray(F, dtype=np.int64)
        fairing = Fairing(P, F, hull_smooth)  # one factorisation for the clamp's and the pull's fields
        D = smooth_field(P, F, D, hull_smooth, fairing=fairing)
    fade = 1.0
    if cp_falloff > 0:
        d_cp, _ = cKDTree(cps).query(P)
        fade = _smoothstep(d_cp / (cp_falloff * diag))[:, None]  # (also for the point-wise clamp, below)
        D = D * fade
    D_out = np.zeros_like(P)
    if outward:
        if tightness is None or len(F) == 0:
            raise ValueError("pyramids_hull_warp: outward needs the mask's faces F and its tightness")
        loose = None if np.ndim(depth) == 0 else depth
        if outward_local > 0:
            Sc, _, _, _ = igl.signed_distance(cps, body_V, body_F, sign_type=igl.SIGNED_DISTANCE_TYPE_PSEUDONORMAL)
            _, vi = cKDTree(P).query(cps)
            use = (np.asarray(tightness, float)[vi] < outward_tol) & (np.abs(Sc) > 1e-6 * diag)
            loc = local_looseness(P, cps[use], np.maximum(-Sc[use], 0.0), width=outward_local, prior=offset)
            loose = loc if loose is None else np.maximum(loose, loc)
        D_out = outward_pull(P, F, S, C, N, tightness, offset, cps, tol=outward_tol, spread=outward_spread,
                             max_pull=outward_max, cp_radius=outward_cp_radius, radius=section_radius,
                             kappa=outward_kappa, looseness=loose, hold=outward_hold, ties=outward_ties,
                             release=release, order=fairing.order(len(P)) if smooth else None)
    if smooth and outward:
        D_out = fade * smooth_field(P, F, D_out, hull_smooth, fairing=fairing)
    if not return_outward:
        return P + D + D_out
    D0 = D  # the clamp as the point-wise warp (no F: no band depth, no low-pass) makes it
    if clamp and (np.ndim(depth) or smooth):
        D0 = np.zeros_like(P)
        m0 = S > -offset
        D0[m0] = C[m0] - offset * N[m0] - P[m0]
        D0 = D0 * fade
    return P + D + D_out, D_out + (D - D0)  # the mask-wide part: what the point-wise warp lacks


def smooth_field(V, F, X, length, *, fairing=None):
    """``X`` (n, k) low-passed over the mesh ``(V, F)`` at ``length``: ``(M - length^2 L) Y = M X``.

    The screened-Poisson (implicit heat-step) smoothing of a field on a surface
    (Desbrun et al. 1999, "Implicit fairing of irregular meshes", with the
    cotangent Laplacian ``L`` and the Voronoi mass matrix ``M`` of
    ``igl.cotmatrix`` / ``igl.massmatrix``): the response to a frequency ``w``
    along the surface is ``1 / (1 + (length w)^2)``, so detail shorter than
    about ``2 pi length`` is damped and the field's mean over the surface is
    kept.  Vertices no face uses keep their values.  ``length <= 0``: ``X``.

    ``fairing``: a :class:`Fairing` of the same ``(V, F, length)``, to low-pass
    several fields with one factorisation (the same answer as without it).
    """
    X = np.asarray(X, dtype=np.float64)
    if length <= 0 or len(F) == 0 or not np.any(X):
        return X.copy()
    fa = Fairing(V, F, length) if fairing is None else fairing
    return fa.apply(X)


class Fairing:
    """:func:`smooth_field`'s system ``(M - length^2 L)`` on ``(V, F)``, built and factorised once, when first used.

    ``apply(X)`` is ``smooth_field(V, F, X, length)`` bit for bit (the same
    SuperLU factorisation, COLAMD order, as ``spsolve``'s, solved for the
    same right-hand sides): :func:`pyramids_hull_warp` low-passes the inward
    clamp and the outward pull on the same mask.
    """

    def __init__(self, V, F, length):
        self.V, self.F, self.length = V, np.asarray(F, dtype=np.int64), float(length)
        self._lu = None

    def _factor(self):
        if self._lu is None:
            from scipy.sparse.linalg import splu

            used = np.unique(self.F)
            Vu = np.ascontiguousarray(np.asarray(self.V, dtype=np.float64)[used])
            Fu = np.ascontiguousarray(np.searchsorted(used, self.F))
            L = igl.cotmatrix(Vu, Fu)
            M = igl.massmatrix(Vu, Fu, igl.MASSMATRIX_TYPE_VORONOI)
            self._used, self._M = used, M
            self._lu = splu((M - self.length * self.length * L).tocsc())
        return self._used, self._M, self._lu

    def order(self, n: int):
        """``(n,)`` the vertices ``0..n-1`` in the elimination order of this system's factorisation (SuperLU's
        column order), those no face uses last; None before the first :meth:`apply` (nothing is factorised here).

        A fill-reducing order of the mask's graph for free (:func:`outward_pull`'s solve, :func:`tied_solve`: the
        same mask, the biharmonic's two rings instead of the Laplacian's one, as good an order on the demo; one
        computed for that system alone, :func:`graph_order`, cost as much as factorising it; issue 12)."""
        if self._lu is None:
            return None
        seq = self._used[np.argsort(self._lu.perm_c)]  # perm_c[i]: the position of column i
        rest = np.setdiff1d(np.arange(n), self._used)
        return np.concatenate([seq[seq < n], rest]).astype(np.int64)

    def apply(self, X):
        """``X`` (n, k) low-passed (:func:`smooth_field`)."""
        X = np.asarray(X, dtype=np.float64)
        if self.length <= 0 or len(self.F) == 0 or not np.any(X):
            return X.copy()
        used, M, lu = self._factor()
        Xu = X[used].reshape(len(used), -1)
        Y = X.copy()
        Y[used] = np.asarray(lu.solve(np.asarray(M @ Xu))).reshape(X[used].shape)
        return Y


def hull_offset_from_cps(cps, body_V, body_F, *, tol, depths=None):
    """How much too big the hull is, estimated from CPs: the first quartile of their depths inside it.

    Parameters
    ----------
    cps : (c, 3) float
        CP positions (snapped external CPs lie on the hull and are ignored).
    body_V, body_F : the hull (closed, outward oriented; a head region will do)
    tol : float
        CPs closer than this to the hull count as snapped.
    depths : (c,) float, optional
        The CPs' signed distances to the hull (pseudonormal sign) if already asked with other
        points (one query, one tree): then the hull is not asked again.

    Returns
    -------
    float, metres (0 if no CP is off the hull)
    """
    if depths is not None:
        return _offset_from_depths(np.asarray(depths, dtype=np.float64), tol)
    S, _, _, _ = igl.signed_distance(np.ascontiguousarray(cps, dtype=np.float64),
                                     np.ascontiguousarray(body_V, dtype=np.float64),
                                     np.ascontiguousarray(body_F, dtype=np.int64),
                                     sign_type=igl.SIGNED_DISTANCE_TYPE_PSEUDONORMAL)
    return _offset_from_depths(S, tol)


def _offset_from_depths(S, tol) -> float:
    """:func:`hull_offset_from_cps` from the CPs' signed distances ``S`` (c,) to the hull."""
    off = np.abs(S) > tol
    if not off.any():
        return 0.0
    return float(np.percentile(np.maximum(-S[off], 0.0), 25))


def slice_tightness(V, F, up, *, step: float = 0.001, arc: float = 0.01):
    """Depth of each vertex inside the convex hull of the mesh's horizontal section at its height, and that hull's radius.

    Where the visual hull is tight.  A camera whose viewing rays are (nearly)
    orthogonal to ``up`` carves, in each horizontal section, the strip
    between the two lines tangent to the person's section; a ring of them
    around the vertical axis leaves the intersection of those strips, which
    tends to the section's convex hull as the ring gets dense (Laurentini
    1994, *The visual hull concept for silhouette-based image
    understanding*, IEEE PAMI 16(2), per section here).  So the hull is close
    to the skin where the section is locally convex (depth ~0: chin front
    and underside, jaw line, cheeks' outer profile, forehead, nose ridge)
    and loose in the section's concavities (eye sockets, the sides of the
    nose, mouth corners).  The assumption: a ring of cameras around the
    person's vertical, at modest elevations; cameras looking down or up
    steeply carve other sections and are not modelled.

    Parameters
    ----------
    V, F : (n, 3) float, (m, 3) int
        A whole head (the template's, so that ears and the back of the head
        close the sections).
    up : (3,) float
        The ring's axis (the person's vertical).
    step : float
        Spacing of the sections (units of ``V``); a vertex between two is
        given the linear interpolation of its signed depths in both, so a
        sloped surface is not mistaken for a concavity.
    arc : float
        Half-length of the stretch of the section's hull over which its
        radius of curvature is measured (the circle through the hull's
        points at -arc, 0, +arc of arc length).

    Returns
    -------
    depth : (n,) float, >= 0, the units of ``V``
    radius : (n,) float, > 0
        Radius of curvature of the section's hull at the hull point nearest
        each vertex.  A ring of ``N`` cameras carves a polygon circumscribed
        about the section, so even where the hull is tight it stands off the
        skin by about ``radius (1 / cos(pi / N) - 1)`` between two cameras'
        tangents: flat stretches (the cheeks' sides) are looser than curved
        ones (chin, jaw angle, nose).
    """
    V = np.asarray(V, dtype=np.float64)
    up = np.asarray(up, dtype=np.float64)
    up = up / np.linalg.norm(up)
    e1 = np.cross(up, [1.0, 0.0, 0.0] if abs(up[0]) < 0.9 else [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    X = np.stack([V @ e1, V @ np.cross(up, e1)], axis=1)
    h = V @ up
    E, _ = unique_edges(np.asarray(F, dtype=np.int64))
    ha, hb = h[E[:, 0]], h[E[:, 1]]
    lo = np.minimum(ha, hb)
    hi = np.maximum(ha, hb)
    levels = h.min() + step * np.arange(int(np.ceil((h.max() - h.min()) / step)) + 2)
    k = np.clip(np.floor((h - levels[0]) / step).astype(np.int64), 0, len(levels) - 2)
    a = (h - levels[k]) / step
    d = np.zeros((len(V), 2))  # signed depth in the section below (0) and above (1)
    rho = np.full((len(V), 2), np.inf)
    for j, lev in enumerate(levels):
        cut = (lo <= lev) & (hi > lev)
        mine0, mine1 = np.flatnonzero(k == j), np.flatnonzero(k + 1 == j)
        if len(mine0) + len(mine1) == 0:
            continue
        t = ((lev - ha[cut]) / (hb[cut] - ha[cut]))[:, None]
        Q = (1 - t) * X[E[cut, 0]] + t * X[E[cut, 1]]
        try:
            H = ConvexHull(Q)
        except (QhullError, ValueError):  # no section (above the top, below the bottom) or a degenerate one
            continue
        R = _polygon_radius(Q[H.vertices], arc)  # 2-D hull vertices come counter-clockwise
        for col, mine in ((0, mine0), (1, mine1)):
            # H.equations: n . x + c <= 0 inside, |n| = 1: signed depth = min over facets of -(n . x + c)
            d[mine, col] = (-(X[mine] @ H.equations[:, :2].T + H.equations[:, 2])).min(axis=1)
            near = np.argmin(((X[mine][:, None, :] - Q[H.vertices][None]) ** 2).sum(-1), axis=1)
            rho[mine, col] = R[near]
    r0, r1 = rho[:, 0], rho[:, 1]
    with np.errstate(invalid="ignore"):
        radius = np.where(np.isinf(r0), r1, np.where(np.isinf(r1), r0, (1 - a) * r0 + a * r1))
    return np.maximum((1 - a) * d[:, 0] + a * d[:, 1], 0.0), np.where(np.isfinite(radius), radius, 1.0)


def _polygon_radius(Q, arc):
    """(k,) radius of the circle through the points at -arc, 0, +arc of arc length around each corner of a closed polygon."""
    L = np.linalg.norm(np.roll(Q, -1, axis=0) - Q, axis=1)
    s = np.concatenate([[0.0], np.cumsum(L)])
    total = s[-1]
    if total <= 0 or len(Q) < 3:
        return np.full(len(Q), np.inf)
    arc = min(arc, total / 3)
    Qc = np.vstack([Q, Q[:1]])

    def at(t):
        t = np.mod(t, total)
        return np.stack([np.interp(t, s, Qc[:, 0]), np.interp(t, s, Qc[:, 1])], axis=1)

    A, B, C = at(s[:-1] - arc), Q, at(s[:-1] + arc)
    a = np.linalg.norm(B - C, axis=1)
    b = np.linalg.norm(A - C, axis=1)
    c = np.linalg.norm(A - B, axis=1)
    area2 = np.abs((B[:, 0] - A[:, 0]) * (C[:, 1] - A[:, 1]) - (B[:, 1] - A[:, 1]) * (C[:, 0] - A[:, 0]))
    return np.where(area2 > 1e-18, a * b * c / np.maximum(2 * area2, 1e-300), np.inf)



def local_looseness(P, anchors, depth, *, width, prior, prior_weight=1.0):
    """(n,) how loose the visual hull is at each point: its CPs' depths inside it, interpolated, shrunk to a prior.

    An improvement of ours (not in the paper; issues 9 and 11).  A CP lies
    on the skin, so its depth inside the hull is the hull's looseness there;
    between CPs it is their Gaussian-weighted (Nadaraya-Watson) mean, which
    falls back to the global estimate ``prior``
    (:func:`hull_offset_from_cps`) away from every CP::

        L(p) = (w0 prior + sum_a K(p, a) d_a) / (w0 + sum_a K(p, a)),   K = exp(-|p - a|^2 / width^2)

    Parameters
    ----------
    P : (n, 3) float, the points
    anchors : (k, 3) float, CPs (k may be 0: ``prior`` everywhere)
    depth : (k,) float, >= 0, their depths inside the hull
    width : float, > 0, the kernel's width (units of ``P``)
    prior : float, the looseness away from every CP
    prior_weight : float, > 0, ``w0``: the prior's weight, in kernel units

    Returns
    -------
    (n,) float
    """
    P = np.asarray(P, dtype=np.float64)
    A = np.reshape(np.asarray(anchors, dtype=np.float64), (-1, 3))
    d = np.asarray(depth, dtype=np.float64).ravel()
    if not width > 0 or not prior_weight > 0:
        raise ValueError(f"width and prior_weight must be positive, got {width!r}, {prior_weight!r}")
    if len(A) != len(d):
        raise ValueError(f"anchors {A.shape} and depth {d.shape} disagree")
    if len(A) == 0:
        return np.full(len(P), float(prior))
    if len(P) * len(A) > _DENSE_KERNEL:  # many points and anchors: the kernel cut at 3 widths (e^-9), sparse
        i, j = _pairs_within(P, A, 3.0 * width)
        k = np.exp(-_pair_sq_dist(P, A, i, j) / (width * width))
        num = np.bincount(i, weights=k * d[j], minlength=len(P))
        den = np.bincount(i, weights=k, minlength=len(P))
        return (prior_weight * prior + num) / (prior_weight + den)
    K = np.exp(-np.sum((P[:, None, :] - A[None]) ** 2, axis=2) / (width * width))
    return (prior_weight * prior + K @ d) / (prior_weight + K.sum(axis=1))


def _pair_sq_dist(P, A, i, j):
    """``(p,)``: ``np.sum((P[i] - A[j]) ** 2, axis=1)`` bit for bit (the same differences, squares and sum
    ``(x^2 + y^2) + z^2``), a coordinate at a time: one-dimensional gathers, not two of ``(p, 3)`` rows (issue 12:
    the demo's neck band, 166k pairs, 9 -> 3 ms)."""
    s = None
    for c in range(3):
        x = P[:, c][i] - A[:, c][j]
        s = x * x if s is None else s + x * x
    return s


#: :func:`local_looseness` computes the whole kernel matrix below this many point-anchor pairs
_DENSE_KERNEL = 200_000


def _pairs_within(P, A, r):
    """``(i, j)``: the index pairs with ``|P_i - A_j| <= r``, in a k-d tree's order
    (:func:`facelift.surgery.neighbours.radius_pairs`)."""
    from facelift.surgery.neighbours import radius_pairs

    return radius_pairs(P, A, r)


#: :func:`outward_pull`'s weight tying the moves of touching sheets (``ties``) against the data weights (<= 1)
TIE_WEIGHT = 25.0


def _tie_matrix(P, ties, n: int) -> sp.csr_matrix:
    """``(3n, 3n)``, coordinate-major (row ``c n + i``): ``D^T M D = sum_(i, j) ((D_i - D_j) . u_ij)^2``.

    ``u_ij`` the unit vector between the pair's points ``P``: only the pair's
    distance is tied (to first order), so the sheets may still slide along
    each other (the lower lip forward with the chin, the upper lip not).
    """
    i, j = np.asarray(ties, dtype=np.int64).reshape(-1, 2).T
    u = P[i] - P[j]
    u = u / np.maximum(np.linalg.norm(u, axis=1, keepdims=True), 1e-300)
    rows, cols, vals = [], [], []
    for a in range(3):
        for b in range(3):
            uu = u[:, a] * u[:, b]
            rows += [a * n + i, a * n + j, a * n + i, a * n + j]
            cols += [b * n + i, b * n + j, b * n + j, b * n + i]
            vals += [uu, uu, -uu, -uu]
    return sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(3 * n, 3 * n))


#: :func:`pyramids_hull_warp`'s ``looseness_two_sided``: a band point deeper than the band's depth by more than this
#: (metres) is not moved out (smoothstep fade from 0): the throat and under the chin lie far deeper than any reading
TWO_SIDED_MAX = 0.008


def under_chin_weight(P, F, below, *, normal=(-0.1, 0.3)) -> np.ndarray:
    """``(n,)`` in [0, 1]: how much each mask vertex is the surface below the chin that a ring of cameras sees on its
    outline (the chin's underside and the front of the neck).

    ``P`` (n, 3) the mask's vertices (after the pyramids), ``F`` its faces (outward), ``below = (point (3,), up (3,),
    ramp)``: ``S(((point - P) . up) / ramp)`` (only below ``point``, the chin CP, fading in over ``ramp``), times
    ``S((-n . up - lo) / (hi - lo))`` with ``n`` the mask's unit vertex normal and ``(lo, hi) = normal``: none where
    the mask faces up (the lower lip's fold), all where it faces down by more than ``asin(hi)``.  ``S`` the
    smoothstep.  Not in the paper (issue 11: the throat under heavier and older necks).
    """
    from facelift.geometry.mesh import vertex_normals

    point, up, ramp = (np.asarray(below[0], float), np.asarray(below[1], float), float(below[2]))
    up = up / np.linalg.norm(up)
    n = vertex_normals(np.asarray(P, float), F)
    lo, hi = float(normal[0]), float(normal[1])
    down = _smoothstep(np.clip((-(n @ up) - lo) / max(hi - lo, 1e-12), 0.0, 1.0))
    return _smoothstep(np.clip(((point - np.asarray(P, float)) @ up) / max(ramp, 1e-12), 0.0, 1.0)) * down


def midline_weight(V, axis, centre, width) -> np.ndarray:
    """``(n,)`` in [0, 1]: ``1 - S(|(V - centre) . axis| / width)`` (``S`` the smoothstep): 1 on the plane through
    ``centre`` normal to the unit ``axis`` (the face's midline, in the template's frame), 0 from ``width`` on."""
    x = np.abs((np.asarray(V, float) - np.asarray(centre, float)) @ np.asarray(axis, float))
    return 1.0 - _smoothstep(np.clip(x / max(float(width), 1e-12), 0.0, 1.0))


def two_sided_move(S, C, N, P, depth, weight, *, max_excess: float | None = None):
    """``(n, 3)``: the outward move bringing points deeper inside the hull than ``depth`` back towards it.

    ``S`` (n,) signed distances to the hull (< 0 inside), ``C`` / ``N`` (n, 3) closest points and outward unit
    normals, ``P`` (n, 3) the points, ``depth`` (n,) the target depth, ``weight`` (n,) in [0, 1].  For a point with
    excess ``e = -S - depth > 0`` the move is ``weight (1 - S(e / max_excess)) (C - depth N - P)`` (``S`` the
    smoothstep; ``max_excess`` default :data:`TWO_SIDED_MAX`), zero elsewhere: the inward clamp's
    (:func:`pyramids_hull_warp`) mirror image, so that a band is held *at* its depth rather than at least that
    deep; it fades out for deep excess, where the skin is not the hull's (a concavity another part spans).
    """
    m = TWO_SIDED_MAX if max_excess is None else float(max_excess)
    S = np.asarray(S, float)
    depth = np.broadcast_to(np.asarray(depth, float), S.shape)
    e = -S - depth
    w = np.asarray(weight, float) * (e > 0) * (1.0 - _smoothstep(np.clip(e / m, 0.0, 1.0)))
    out = np.zeros_like(np.asarray(P, float))
    k = w > 0
    out[k] = w[k, None] * (C[k] - depth[k, None] * N[k] - P[k])
    return out


def fused_move(depth, N, target, weight, *, max_excess: float | None = None):
    """``(n, 3)``: the move taking points at ``depth`` inside the hull (after the inward clamp) a fraction of the
    way to ``target``: ``-weight f(e) (target - depth) N``, ``e = depth - target``, ``f = 1 - S(e / max_excess)``
    for ``e > 0`` (deeper than the target: the throat, under the chin, fade out) and 1 otherwise.

    ``depth`` (n,) the points' depths (metres, > 0 inside), ``N`` (n, 3) the hull's outward unit normals at their
    closest points, ``target`` (n,) the prior's depth, ``weight`` (n,) in [0, 1]: the prior's share ``k`` of a
    fusion of two estimates of the skin's depth in the form of an inverse-variance one, ``(1 - k) depth + k
    target`` (a Kalman update with gain ``k``; the gain chosen on captures, :func:`pyramids_hull_warp`'s
    ``looseness_fuse``).
    """
    m = TWO_SIDED_MAX if max_excess is None else float(max_excess)
    depth = np.asarray(depth, float)
    target = np.broadcast_to(np.asarray(target, float), depth.shape)
    e = depth - target
    f = 1.0 - _smoothstep(np.clip(e / m, 0.0, 1.0))
    w = np.asarray(weight, float) * f
    return -(w * (target - depth))[:, None] * np.asarray(N, float)


def measured_spare(P, measured, radius: float) -> np.ndarray:
    """``(n,)`` in [0, 1]: ``S(d / radius)``, ``d`` each point's distance to the nearest of ``measured`` (``S`` the
    smoothstep): 0 at a measured point, 1 from ``radius`` on; all 1 without measured points.

    :func:`pyramids_hull_warp`'s weight on the looseness band's priors (the template's concavity, the two-sided
    move): where two or more photographs triangulated a CP, the pyramids carry its measured depth, and a prior
    should not override it (an improvement of ours, not in the paper; benchmarks/results/neck7.md).
    """
    P = np.asarray(P, dtype=np.float64)
    M = np.reshape(np.asarray(measured, dtype=np.float64), (-1, 3))
    if not radius > 0:
        raise ValueError(f"radius must be positive, got {radius!r}")
    if len(M) == 0:
        return np.ones(len(P))
    d, _ = cKDTree(M).query(P)
    return _smoothstep(np.clip(d / float(radius), 0.0, 1.0))


#: :func:`pyramids_hull_warp`'s ``looseness_concave``: the concavity counts by ``(1 - (n . up)^2)`` to this power
#: (``n`` the hull's normal): where the hull faces up or down (under the chin) the horizontal sections do not carve it
CONCAVE_LEVEL_POWER = 1.0
#: ... and a concavity deeper than this (metres) fades out by twice it: the section's hull spanned by another part of
#: the head (under the chin, the throat: measured on t101-t104, the truth's excess depth over the reading follows
#: ``t`` up to 4-6 mm, not beyond; benchmarks/results/neck5.md)
CONCAVE_MAX = 0.005


def _spread_ratio(A, B) -> float:
    """The scale of the similarity from points ``A`` to ``B`` (same count): the ratio of their RMS spreads."""
    A = np.reshape(np.asarray(A, dtype=np.float64), (-1, 3))
    B = np.reshape(np.asarray(B, dtype=np.float64), (-1, 3))
    den = float(((A - A.mean(0)) ** 2).sum())
    return float(np.sqrt(((B - B.mean(0)) ** 2).sum() / den)) if den > 0 else 1.0


def outward_pull(P, F, S, C, N, tightness, offset, cps, *, tol, spread, max_pull, cp_radius, radius=None,
                 kappa=0.0, looseness=None, hold=0.0, ties=None, tie_weight: float = TIE_WEIGHT, release=None,
                 order=None):
    """(n, 3) smooth outward displacement of the mask where the visual hull is tight and the mask deep inside it.

    An improvement of ours (not in the paper; issue 9's c020 and issue 11).
    The hull contains the person and, where the person's horizontal slice is
    convex (:func:`slice_tightness`), lies within the carving's tolerance
    ``offset`` of the skin.  A mask vertex there that is deeper than
    ``offset`` inside the hull is too thin (the template's generic chin
    between the chin / chin_under / lip_lower CPs inside a prominent one):
    its target is depth ``offset + kappa radius`` (``C - depth N``; the
    ring's polygon stands off flat stretches more than curved ones).  The targets are
    spread to the neighbours by a screened biharmonic solve on the mask,
    with its border and the CPs held (paper III-B keeps the CPs)::

        w_i = S(1 - t_i / tol) S(d_cp,i / cp_radius) S((cos_i - 0.2) / 0.6) S(2 - e_i / max_pull)   (e_i > 0)
        min_D  sum_i w_i |D_i - T_i|^2 + mu |D|^2 + lam |L D|^2,   D = 0 on the border and at the CPs

    with ``t`` the tightness, ``e = -S - offset - kappa radius`` the excess depth, ``cos``
    the angle between the mask's normal and ``T``'s direction (the hull in
    front of the surface, not beside it), ``S(x) = 3x^2 - 2x^3`` clipped,
    ``L`` the uniform Laplacian, ``mu = 0.05`` and ``lam = mu k^4`` with
    ``k = spread / mean edge`` (the correction fades over about ``spread``).
    A vertex ``e`` deeper than ``2 max_pull`` is left alone (more likely a
    loose hull, e.g. too few cameras, than a template that wrong), and
    ``|D|`` is capped at ``max_pull``.

    Parameters
    ----------
    P : (n, 3) the mask after the pyramids; F : (m, 3) its faces
    S, C, N : the hull's signed distance (positive outside), closest point
        and outward unit normal at each vertex (``igl.signed_distance``)
    tightness : (n,) :func:`slice_tightness` depth of each vertex (template units)
    offset : the hull's estimated looseness where tight (:func:`hull_offset_from_cps`)
    radius, kappa : the section's radius of curvature at each vertex (:func:`slice_tightness`)
        and the ring's looseness per unit radius: the target depth is ``offset + kappa radius``
        (``1 / cos(pi / N) - 1`` at worst, about ``(pi / N)^2 / 6`` on average, for ``N`` cameras)
    cps : (c, 3) the CPs (held)
    tol, spread, max_pull, cp_radius : lengths (metres), see above
    looseness : (n,) float, optional, the hull's local looseness at each vertex
        (:func:`local_looseness`); the target depth is then
        ``max(offset, looseness) + kappa radius``
    hold : float, >= 0, weight ``h`` of a term ``h S((t_i - tol) / tol) |D_i|^2``
        that keeps the template's concavities (where the hull says nothing) in place
    release : (n,) bool, optional, border vertices left free (not held at zero): where the
        border's depth is measured (the looseness band below the face, :func:`pyramids_hull_warp`'s
        ``outward_release_band``), so that the pull reaches the seam; the CPs stay held
    ties : (k, 2) int, optional, vertex pairs of touching sheets (the lips across the mouth's slit,
        :func:`facelift.geometry.mesh.contact_pairs` of the template at rest): a term
        ``tie_weight sum ((D_i - D_j) . u_ij)^2`` (``u_ij`` the unit vector between the pair) keeps
        their distance, letting them slide along each other.  Without it the pull moves the lower
        lip with the chin and leaves the upper lip, so the slit opens: on the demo by up to 2.4 mm
        more than the person's (p90 +2.0 mm, the paper's pyramids +0.7)

    order : (n,) int, optional, a fill-reducing order of the vertices for the tied solve (:func:`tied_solve`;
        :meth:`Fairing.order` of the same mask); default :func:`graph_order`

    Returns
    -------
    D : (n, 3) float
    """
    P = np.asarray(P, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    n = len(P)
    D = np.zeros((n, 3))
    if n == 0 or len(F) == 0:
        return D
    base = offset if looseness is None else np.maximum(offset, np.asarray(looseness, float))
    depth = base if radius is None else base + kappa * np.minimum(np.asarray(radius, float), 0.2)
    depth = np.broadcast_to(depth, S.shape)  # the target depth inside the hull
    Tg = C - depth[:, None] * N - P
    e = -S - depth
    nrm = np.linalg.norm(Tg, axis=1)
    VN = igl.per_vertex_normals(np.ascontiguousarray(P), np.ascontiguousarray(F))
    cos = np.einsum("ij,ij->i", VN, Tg) / np.maximum(nrm, 1e-300)
    d_cp, _ = cKDTree(np.asarray(cps, dtype=np.float64)).query(P)
    w = (_smoothstep(1.0 - np.asarray(tightness, float) / tol) * _smoothstep(d_cp / cp_radius)
         * _smoothstep((cos - 0.2) / 0.6) * _smoothstep(2.0 - e / max_pull))
    w[e <= 0] = 0.0
    # no pull where the hull's closest point or normal is undefined (zero-area faces of a body whose coordinates
    # were rounded: trial 15), rather than a NaN row that makes the system singular
    bad = ~(np.isfinite(w) & np.all(np.isfinite(Tg), axis=1))
    w[bad] = 0.0
    Tg = np.where(bad[:, None], 0.0, Tg)
    if not np.any(w > 0):
        return D
    graph = mask_graph(F, n)
    held = np.zeros(n, dtype=bool)
    for loop in graph.loops:
        held[np.asarray(loop)] = True
    if release is not None:
        held &= ~np.asarray(release, dtype=bool)
    held |= d_cp < 1e-3 * cp_radius
    E = graph.E
    h = float(np.mean(np.linalg.norm(P[E[:, 0]] - P[E[:, 1]], axis=1)))
    mu = 0.05
    lam = mu * (spread / h) ** 4
    w_hold = hold * _smoothstep(np.asarray(tightness, float) / tol - 1.0) if hold > 0 else 0.0
    A = (sp.diags(w + w_hold + mu) + lam * graph.lap_tl).tocsr()
    free = np.flatnonzero(~held)
    rhs = (w[:, None] * Tg)[free]
    if ties is not None and len(ties) and tie_weight > 0:  # the coordinates are coupled (at the tied vertices only)
        D[free] = tied_solve(A, rhs, free, P, ties, tie_weight, order=graph_order(graph) if order is None else order)
    else:
        D[free] = spd_solve(A[free][:, free], rhs).reshape(len(free), 3)  # one factorisation, three right-hand sides
    m = np.linalg.norm(D, axis=1, keepdims=True)
    return D * np.minimum(1.0, max_pull / np.maximum(m, 1e-300))


def graph_order(graph: MaskGraph) -> np.ndarray:
    """(n,) a fill-reducing elimination order of the mask's vertices: SuperLU's minimum degree (``MMD_AT_PLUS_A``)
    of the pattern of ``graph.lap_tl`` (the biharmonic's two rings, :func:`outward_pull`'s system), computed once
    per graph (the re-read's first pass and the final pass share it; issue 12).  Restricted to a subset of the
    vertices (keeping their relative order) it orders that subset's system."""
    with _GRAPHS_LOCK:
        got = _ORDERS.get(id(graph))
        if got is not None and got[0] is graph:
            return got[1]
    from scipy.sparse.linalg import splu

    M = sp.csr_matrix(graph.lap_tl, copy=True)  # (the graph's arrays are read-only)
    M = (abs(M) + sp.identity(M.shape[0])).tocsc()  # SPD, with the pattern of the system's
    lu = splu(M, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0, options={"SymmetricMode": True})
    order = _frozen(np.argsort(lu.perm_c).astype(np.int64))  # perm_c[i]: the position of column i
    with _GRAPHS_LOCK:
        _ORDERS[id(graph)] = (graph, order)
        while len(_ORDERS) > _GRAPHS_SIZE:
            _ORDERS.pop(next(iter(_ORDERS)))
    return order


#: :func:`graph_order`'s memo, by the graph's identity (the graphs themselves are :func:`mask_graph`'s memo)
_ORDERS: dict = {}


def tied_solve(A, rhs, free, P, ties, tie_weight, *, order=None):
    """``(len(free), 3)``: :func:`outward_pull`'s coupled system solved through one factorisation of ``A`` (n, n).

    The system is ``(I_3 kron A + w T)[free3][:, free3] X = rhs``, coordinate-major, with ``T``
    :func:`_tie_matrix` of the ``ties`` (the lips' touching pairs) and ``free3`` the free vertices'
    rows of the three coordinates: only the tied free vertices' coordinates are coupled.  With those
    (``t``, m of them) ordered last, ``A_ff = A[free][:, free]`` factorises as ``L U`` whose trailing
    block is the Schur complement ``S = L_tt U_tt`` of the others (block Gaussian elimination; ``S^-1``
    is the ``t`` block of ``A_ff^-1``).  Per coordinate ``c`` the system reads ``A_ff X_c + E_t g_c =
    rhs_c`` with ``g = w T_tt X_t``, so with ``X0 = A_ff^-1 rhs``::

        (I_3 kron S + w T_tt) X_t = (I_3 kron S) X0_t          (3m dense unknowns)
        X_c = A_ff^-1 (rhs_c - E_t g_c)

    The same solution as the coupled ``3 n_free`` factorisation (:func:`spd_solve`) to rounding (about
    1e-16 m on the demo's mask), at a third of its cost: one factorisation of ``n_free`` unknowns shared by
    the three coordinates, two three-column solves and a dense ``3m`` one (m = 147 on the demo; issue 12).
    ``order``: a fill-reducing order of all ``n`` vertices (:func:`graph_order`); default minimum degree of ``A_ff``.
    """
    from scipy.sparse.linalg import splu

    A = sp.csr_matrix(A)
    n = A.shape[0]
    free = np.asarray(free, dtype=np.int64)
    nf = len(free)
    rhs = np.asarray(rhs, dtype=np.float64).reshape(nf, 3)
    pos = np.full(n, -1, dtype=np.int64)
    pos[free] = np.arange(nf)
    i, j = np.asarray(ties, dtype=np.int64).reshape(-1, 2).T
    keep = (pos[i] >= 0) | (pos[j] >= 0)  # a pair of two held vertices ties nothing
    i, j = i[keep], j[keep]
    if nf == 0:
        return np.zeros((0, 3))
    tied = np.zeros(nf, bool)
    tied[pos[i][pos[i] >= 0]] = True
    tied[pos[j][pos[j] >= 0]] = True
    t = np.flatnonzero(tied)  # free numbering
    m = len(t)
    Aff = A[free][:, free]
    if order is None:
        lu0 = splu(Aff.tocsc(), permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0, options={"SymmetricMode": True})
        seq = np.argsort(lu0.perm_c)  # free numbering, in elimination order
    else:
        seq = pos[np.asarray(order, dtype=np.int64)]
        seq = seq[seq >= 0]
    q = np.concatenate([seq[~tied[seq]], t])  # the untied free vertices in the fill-reducing order, the tied last
    Ap = sp.csc_matrix(Aff[q][:, q])
    try:
        lu = splu(Ap, permc_spec="NATURAL", diag_pivot_thresh=0.0, options={"SymmetricMode": True})
    except RuntimeError:  # not SPD after all: the coupled system, as before
        lu = None
    if lu is not None and m == 0:  # no free vertex tied: three independent coordinates
        X = np.empty((nf, 3))
        X[q] = lu.solve(np.ascontiguousarray(rhs[q]))
        return X
    if lu is None or not (np.array_equal(lu.perm_c[-m:], np.arange(nf - m, nf))
                                    and np.array_equal(lu.perm_r[-m:], np.arange(nf - m, nf))):
        A3 = (sp.kron(sp.identity(3), A) + tie_weight * _tie_matrix(P, np.column_stack([i, j]), n)).tocsr()
        free3 = np.concatenate([free + c * n for c in range(3)])
        return spd_solve(A3[free3][:, free3], rhs.T.ravel()).reshape(3, nf).T
    X0 = np.empty((nf, 3))
    X0[q] = lu.solve(np.ascontiguousarray(rhs[q]))
    S = lu.L[nf - m:, nf - m:].toarray() @ lu.U[nf - m:, nf - m:].toarray()  # the Schur complement of the untied
    tv = free[t]  # the tied free vertices, numbering of A
    T3 = _tie_matrix(P, np.column_stack([i, j]), n)
    t3 = np.concatenate([tv + c * n for c in range(3)])
    Ttt = tie_weight * T3[t3][:, t3].toarray()  # (3m, 3m), coordinate-major
    K = Ttt.copy()
    for c in range(3):
        K[c * m:(c + 1) * m, c * m:(c + 1) * m] += S
    Xt = np.linalg.solve(K, (S @ X0[t]).T.ravel())  # (3m,) coordinate-major
    g = (Ttt @ Xt).reshape(3, m).T  # (m, 3): the ties' force on the tied vertices
    b = rhs.copy()
    b[t] -= g
    X = np.empty((nf, 3))
    X[q] = lu.solve(np.ascontiguousarray(b[q]))
    return X


def spd_solve(M, rhs):
    """``M X = rhs`` for a sparse symmetric positive definite ``M`` (k, k); ``rhs`` (k,) or (k, r).

    SuperLU in its symmetric mode: a minimum-degree ordering of ``M + M^T`` and the
    diagonal as pivots (no row exchanges, which an SPD matrix does not need).  Half
    the time of ``spsolve``'s default (COLAMD, partial pivoting) on
    :func:`outward_pull`'s coupled system (8,685 unknowns on the demo: 0.12 -> 0.06 s),
    the same solution to rounding (1e-17 m there; issue 12).  A matrix it cannot factorise
    without pivoting (not SPD after all: a zero or non-finite pivot) goes to ``spsolve`` as before.
    """
    from scipy.sparse.linalg import splu, spsolve

    M = sp.csc_matrix(M)
    b = np.asarray(rhs, dtype=np.float64)
    try:
        lu = splu(M, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0, options={"SymmetricMode": True})
    except RuntimeError:  # "Factor is exactly singular"
        return spsolve(M, b)
    return lu.solve(b)


def polyline_closest(P, Q):
    """Closest point of a closed polyline to each point: ``(distance (n,), segment (n,), t (n,))``.

    Parameters
    ----------
    P : (n, 3) float
        Query points.
    Q : (k, 3) float
        Polyline corners, in order; segment ``j`` runs from ``Q[j]`` to
        ``Q[(j + 1) % k]`` (closed).

    Returns
    -------
    dist : (n,) float
    seg : (n,) int64, the nearest segment
    t : (n,) float in [0, 1], the position along it (0 at ``Q[seg]``)
    """
    P = np.asarray(P, dtype=np.float64)
    A = np.asarray(Q, dtype=np.float64)
    Bq = np.roll(A, -1, axis=0)
    AB = Bq - A  # (k, 3)
    L2 = np.maximum(np.einsum("kj,kj->k", AB, AB), 1e-300)
    t = np.clip(np.einsum("nkj,kj->nk", P[:, None, :] - A[None], AB) / L2, 0.0, 1.0)  # (n, k)
    C = A[None] + t[..., None] * AB[None]
    d2 = np.einsum("nkj,nkj->nk", P[:, None, :] - C, P[:, None, :] - C)
    seg = np.argmin(d2, axis=1)
    rows = np.arange(len(P))
    return np.sqrt(d2[rows, seg]), seg.astype(np.int64), t[rows, seg]


def seam_pull(V, region, cp_on_body, cp_measured, *, radius):
    """The body's band along the seam moved so that it passes through the measured external CPs.

    An improvement of ours (not in the paper).  The paper (III-B) snaps the
    external CPs onto the closest point of the body "to favor an eventual
    continuity between the mask and the original mesh".  On a visual hull
    that throws the measurement away where the hull is worst: the hull spans
    the concavity in front of the ear and under the jaw, and the snapped CPs
    land 3 to 10 mm from the true skin (tragus, ear lobe; median over 9
    captures, ``benchmarks/results/accuracy.md``), while the same CPs
    triangulated, or placed on their ray, are 0.5 to 3 mm off.  So the
    continuity is kept the other way round: the CPs keep their measured
    positions and the body around the seam is moved to meet them, by a
    displacement interpolated along the seam and fading smoothly away from it.

    Parameters
    ----------
    V : (n, 3) float
        Body vertices (the refined body).
    region : (n,) bool
        Vertices allowed to move (the head's); the others are returned unchanged.
    cp_on_body : (k, 3) float
        The external CPs snapped onto the body (its closest points), in seam
        (loop) order: the polyline the body's seam follows.
    cp_measured : (k, 3) float
        The same CPs where they were measured (triangulated or placed on their ray).
    radius : float, or (k,) float
        Width of the band (metres): the displacement fades from full on the
        seam to zero at this distance from it; per CP (seam order), it is
        interpolated along each segment as the displacement is (a CP far off
        the body pulled over a wider band: :func:`seam_pull_radii`).

    Returns
    -------
    V_new : (n, 3) float

    Notes
    -----
    With the seam polyline ``Q_j`` (snapped CPs), per-CP displacements
    ``d_j = X_j - Q_j``, a vertex's closest seam point on segment ``j`` at
    parameter ``t`` and distance ``r``, and ``S(x) = 3x^2 - 2x^3``::

        D(P) = S(1 - r / radius) ((1 - t) d_j + t d_{j+1})
        P'   = P + D(P)

    ``D`` is continuous (the nearest-segment switch happens where two
    segments are equidistant, and at a shared corner both give ``d_j``),
    equals ``d_j`` at each snapped CP, so the body passes through ``X_j``
    there, and vanishes beyond ``radius``.
    """
    V = np.asarray(V, dtype=np.float64)
    Q = np.asarray(cp_on_body, dtype=np.float64)
    X = np.asarray(cp_measured, dtype=np.float64)
    if Q.shape != X.shape or Q.ndim != 2 or Q.shape[1] != 3 or len(Q) < 2:
        raise ValueError(f"cp_on_body {Q.shape} and cp_measured {X.shape} must both be (k >= 2, 3)")
    per_cp = np.ndim(radius) > 0
    R = np.asarray(radius, dtype=np.float64)
    if per_cp and R.shape != (len(Q),):
        raise ValueError(f"radius {R.shape} must be a number or one per CP ({len(Q)},)")
    if not np.all(R > 0):
        raise ValueError(f"radius must be positive, got {radius!r}")
    out = V.copy()
    idx = np.flatnonzero(np.asarray(region, dtype=bool))
    reach = float(R.max())  # the widest band: the box tests below keep every vertex it can reach
    # only vertices in the seam's box widened by the radius can be nearer than it to the seam (a vertex
    # outside is farther than ``radius`` along one axis from every segment): one pass, then the polyline
    idx = idx[np.all((V[idx] >= Q.min(axis=0) - reach) & (V[idx] <= Q.max(axis=0) + reach), axis=1)]
    # and, of those, only vertices in some segment's own box widened by the radius (the seam's box holds the
    # whole face; the band is narrow): the others are farther than it from every segment
    Qn = np.roll(Q, -1, axis=0)
    seg_reach = np.maximum(R, np.roll(R, -1))[:, None] if per_cp else reach
    lo, hi = np.minimum(Q, Qn) - seg_reach, np.maximum(Q, Qn) + seg_reach
    P = V[idx]
    inside = np.zeros(len(idx), bool)
    for j in range(len(Q)):  # k segments (tens), each a vectorised box test
        inside |= np.all((P >= lo[j]) & (P <= hi[j]), axis=1)
    idx = idx[inside]
    if len(idx) == 0:
        return out
    dist, seg, t = polyline_closest(V[idx], Q)
    if per_cp:  # each vertex's band width, interpolated along its segment as the displacement is
        radius = (1.0 - t) * R[seg] + t * R[(seg + 1) % len(Q)]
    near = dist < radius
    idx, seg, t, dist = idx[near], seg[near], t[near], dist[near]
    if per_cp:
        radius = radius[near]
    d = X - Q
    D = (1.0 - t)[:, None] * d[seg] + t[:, None] * d[(seg + 1) % len(Q)]
    out[idx] += _smoothstep(1.0 - dist / radius)[:, None] * D
    return out


def seam_pullable(cp_on_body, cp_measured, radius, *, max_slope: float = 0.75):
    """(k,) bool: the external CPs :func:`seam_pull` may bring the body to (the others are snapped).

    The pull's displacement ``D`` changes by at most ``1.5 |d_j| / radius``
    per unit length across the band (the steepest slope of ``S``); it
    cannot fold the body while that stays below 1.  A CP farther from the
    body than ``max_slope * radius / 1.5`` (half the band width by default:
    about 15 mm on a face, against 0.5 to 10 mm measured on visual hulls)
    says the body is not the visual hull of the photographed person there
    (or the click is wrong): it is snapped as in the paper instead.
    """
    d = np.linalg.norm(np.asarray(cp_measured, float) - np.asarray(cp_on_body, float), axis=1)
    return d <= max_slope * radius / 1.5


def seam_pull_radii(cp_on_body, cp_measured, radius, trusted, *, max_slope: float = 0.75, max_widen: float = 2.7):
    """``(radii (k,), pullable (k,) bool)``: :func:`seam_pull`'s band width per CP, widened where a trusted CP is
    farther off the body than :func:`seam_pullable` allows at ``radius``.

    Not in the paper.  A CP measured in the photographs (``trusted``: the caller's judgement, e.g. triangulated, or
    placed on its ray, and off the body by several of its own standard deviations) that lies centimetres inside the
    hull says the hull is not the skin there (hair over the ears: 20-32 mm, trial 12), not that the click is wrong;
    snapping it onto the hull stretches the face out to the hair.  Its band is widened to ``1.5 d / max_slope``,
    which keeps the pull's radial slope at ``max_slope`` (no fold across the band), up to ``max_widen`` times
    ``radius``; a CP farther off than that, or one not ``trusted`` (predicted from the others), is snapped as before.  Where every CP is pullable at ``radius`` the radii are all ``radius``.
    """
    d = np.linalg.norm(np.asarray(cp_measured, float) - np.asarray(cp_on_body, float), axis=1)
    ok = d <= max_slope * radius / 1.5
    need = 1.5 * d / max_slope
    wide = ~ok & np.asarray(trusted, bool) & (need <= max_widen * radius)
    R = np.full(len(d), float(radius))
    R[wide] = need[wide]
    return R, ok | wide



def band_looseness_pull(V, N, inside, region, seam, depth, *, radius, below=None, B=None, coherence=None,
                        cp_fade=0.0, seam_distance=None):
    """The body's band beyond the seam held at least ``depth`` inside the visual hull, fading to nothing at ``radius``.

    An improvement of ours (not in the paper; issue 11: the neck).  A visual
    hull contains the person; where its looseness is measured
    (:func:`facelift.surgery.silhouette.hull_looseness`, interpolated by
    :func:`local_looseness`) the skin lies ``depth`` inside it.  The body's
    vertices within ``radius`` of the seam (the external CPs' polyline) are
    moved inwards along the hull's normal to that depth times a weight
    falling from 1 on the seam to 0 at ``radius``; a vertex already that
    deep (the seam pull may have put it there) does not move, and no vertex
    moves outwards::

        w(P) = S(1 - r(P) / radius)                       (r: distance to the seam polyline)
        P'   = P - max(0, w(P) depth(P) - s(P)) N(P)      (s: P's depth inside the hull, >= 0)

    Parameters
    ----------
    V : (n, 3) float, the body (after the seam pull); N : (n, 3) float, the hull's unit outward normals there
    inside : (n,) float, each vertex's depth inside the visual hull (``s``; negative: outside, taken as 0)
    region : (n,) bool, the vertices allowed to move (the others are returned unchanged)
    seam : (k, 3) float, the external CPs in loop order
    depth : (n,) float, the hull's looseness at each vertex (negative values count as 0)
    radius : float, > 0, the band's width (units of ``V``)
    below : ``(up (3,), ramp)``, optional: only below ``B`` along ``up``, fading over ``ramp``
    B : (3,) float, the barycenter (with ``below``)
    coherence : (n,) float, optional, :func:`smooth_normals`' coherence of ``N``: the weight is also
        ``S((coherence - 0.6) / 0.3)`` (nothing moves across a thin part, an ear, whose smoothed normal is noise)
    cp_fade : float, >= 0: the weight is also ``S(d / cp_fade)``, ``d`` the distance to the nearest seam CP: the
        mask is held at its CPs (:func:`pyramids_hull_warp`'s ``cp_falloff``), so the body beside them is too
        (without it, a 1.2 mm step across the seam beside a CP on the demo); 0: none
    seam_distance : (k,) float, optional, ``r`` of the ``region``'s vertices in ascending order (the caller's
        :func:`polyline_closest` distances to ``seam`` if it has them: each point's is its own, the same numbers)

    Returns
    -------
    D : (n, 3) float, the displacement (``V + D``); zero outside ``region``, beyond ``radius`` and where
    ``depth`` is 0
    """
    V = np.asarray(V, dtype=np.float64)
    D = np.zeros_like(V)
    if not radius > 0:
        raise ValueError(f"radius must be positive, got {radius!r}")
    idx = np.flatnonzero(np.asarray(region, dtype=bool))
    if len(idx) == 0:
        return D
    if seam_distance is None:
        r, _, _ = polyline_closest(V[idx], np.asarray(seam, dtype=np.float64))
    else:
        r = np.asarray(seam_distance, dtype=np.float64)
        if r.shape != idx.shape:
            raise ValueError(f"seam_distance {r.shape} must be one per region vertex {idx.shape}")
    w = _smoothstep(1.0 - r / radius)
    if below is not None:
        up, ramp = np.asarray(below[0], float), float(below[1])
        w = w * _smoothstep(((np.asarray(B, float) - V[idx]) @ up) / ramp)
    if coherence is not None:
        w = w * _smoothstep((np.asarray(coherence, dtype=np.float64)[idx] - 0.6) / 0.3)
    if cp_fade > 0:
        w = w * _smoothstep(cKDTree(np.asarray(seam, dtype=np.float64)).query(V[idx])[0] / cp_fade)
    target = w * np.maximum(np.asarray(depth, dtype=np.float64)[idx], 0.0)
    move = np.maximum(target - np.maximum(np.asarray(inside, dtype=np.float64)[idx], 0.0), 0.0)
    D[idx] = -move[:, None] * np.asarray(N, dtype=np.float64)[idx]
    return D


def smooth_normals(V, F, points, *, radius):
    """``(N (k, 3), coherence (k,))``: the area-weighted mean face normal of ``(V, F)`` within ``radius`` of each point.

    The direction :func:`band_looseness_pull` moves a visual hull's vertices
    along: a raw hull's own normals turn by 90 degrees across each voxel
    step, and moving neighbours millimetres along them crosses its faces
    (measured: 21 intersecting pairs on e201 with the vertex normals).  The
    mean over a disc of ``radius`` varies slowly, so a displacement of a few
    millimetres along it folds nothing where it is coherent;
    ``coherence = |sum a n| / sum a`` (1 on a flat or gently curved patch,
    near 0 across a thin part such as an ear, whose two sides cancel) says
    where it is.  Faces are taken by their centroids.
    """
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    Q = np.reshape(np.asarray(points, dtype=np.float64), (-1, 3))
    if len(Q) == 0 or len(F) == 0:
        return np.zeros((len(Q), 3)), np.zeros(len(Q))
    lo, hi = Q.min(axis=0) - radius, Q.max(axis=0) + radius
    # only the faces whose centroid lies in the points' box grown by ``radius`` can be within reach: kept in
    # their order, so each point's sums run over the same faces in the same order (the same answer); the
    # centroids computed only for the faces that may reach the box (a whole body read once, bytes per corner)
    F = F[faces_reaching_box(V, F, lo, hi)]
    c = V[F].mean(axis=1)
    inside = np.all((c >= lo) & (c <= hi), axis=1)
    F, c = F[inside], c[inside]  # (each centroid its own face's: the same numbers as computed again)
    An = 0.5 * np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])  # area times unit normal
    a = np.linalg.norm(An, axis=1)
    from facelift.surgery.neighbours import radius_sums

    # the sums over the faces within reach, in their order (a k-d tree's ball query's pairs times the areas:
    # the same as the sparse product, without the pairs in memory)
    St = radius_sums(Q, c, np.column_stack([An, a]), radius)
    S, tot = St[:, :3], St[:, 3]
    m = np.linalg.norm(S, axis=1)
    return S / np.maximum(m, 1e-300)[:, None], np.where(tot > 0, m / np.maximum(tot, 1e-300), 0.0)
