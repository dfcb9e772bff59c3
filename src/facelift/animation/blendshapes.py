"""Expression targets carried from the template onto a result.

A faceunit target moves template vertices by ``d`` (template frame).  The
result's face is the template reshaped by a map ``f`` (paper III-B: the
pyramid transform, Fig. 3), so the expression on the person is

``D = f(P + d) - f(P)``                       (``method="pyramids"``: re-evaluate, the default)

or, to first order, ``D = J_f(P) d`` with the Jacobian of the pyramid map:
on the cone of pyramid ``j`` the map is linear, ``P' - B' = M'_j M_j^{-1} (P - B)``
with ``M_j = [A_0 - B, A_1 - B, A_2 - B]`` (``method="jacobian"``).  A third
choice re-evaluates the deformer exactly as run, visual-hull constraint
included (``method="deformer"``); it flattens every expression that moves
the face outwards against the hull.  The baseline ``method="similarity"``
carries no local map at all: ``D = s R d`` with the least-squares similarity of
the CPs.  ``benchmarks/bench_animation.py`` measures the four against ground
truth (``benchmarks/results/animation.md``, 5 subjects).  Measured:
``similarity`` is the closest to that truth (median relative delta error 0.05,
against 0.19 for ``pyramids``, 0.20 ``jacobian``, 0.22 ``deformer``: the synthetic
truth is MakeHuman's own additive model, the same deltas on every face) and closes
both the lids and the lips on every subject, but it ignores the person's shape:
on the demo its ``jawOpen`` folds the hole fills at the chin seam (faces of the
mask the intersection repair refilled), which the map-carried deltas do not.
``pyramids`` keeps every contact: the lids close at ``eyeBlink*`` = 1 (0.0 mm gap
on every subject) and the lips at ``jawOpen`` + ``mouthClose`` = 1 (0.0 mm median,
0.4 at worst), because ``mouthClose`` is carried in the ``jawOpen`` pose
(:data:`CORRECTIVES`; carried alone the pair left the lips 4.8 mm apart, median);
``jacobian`` keeps combinations but not every lid contact (up to 5 mm).
``pyramids`` is the default (it also beats the Jacobian on every key target).

The result's vertices from the template (``Result.template_vertex``) take
``D``; the bridges and fills between the face and the body, and the body
near them, follow through a harmonic extension over a band of graph radius
``radius`` around the face (uniform Laplacian, ``D`` fixed on the face and 0
beyond the band), so nothing tears at the seam; every vertex farther than
``radius`` from the face has exactly zero delta.

The seam can fold: under the chin a hole fill triangle folded flat back over
its neighbour leaves a mask triangle lying on the body (0 to 0.6 mm apart,
same orientation), the two sheets 5 to 10 mm apart *along the surface*, so the
graph falloff gives them different deltas and the mask passes through the
body at weight 1 (on the demo: jawForward, jawLeft, jawRight, mouthRollLower,
2 to 6 pairs).  The band is therefore solved with contact ties
(:mod:`facelift.animation.contacts`): a band or face vertex within
``contact`` of a triangle it is not a corner of moves with the point it lies
on (stiff springs in the band's energy), and the faces that still cross at
weight 1 of a single target or of :data:`COMBOS`, checked with the project's
own :func:`facelift.geometry.intersections.self_intersections`, tie their
free corners to the nearest face triangle's affine map and the band is solved
again (at most :data:`UNTANGLE_ROUNDS` times).  The face's own deltas are
never changed; ``benchmarks/results/animation.md`` counts the pairs before and
after on 7 subjects.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import dijkstra
from scipy.sparse.linalg import splu

from facelift.animation.faceunits import ARKIT_NAMES, template_deltas
from facelift.errors import SurgeryError
from facelift.geometry.topology import unique_edges, vertex_adjacency
from facelift.surgery.pyramids import pyramid_coordinates

__all__ = ["METHODS", "CORRECTIVES", "COMBOS", "Blendshapes", "carry_deltas", "cone_jacobians", "face_band", "band_solution",
           "face_neighbourhood",
           "extend_into_band", "blendshapes"]

METHODS = ("pyramids", "jacobian", "deformer", "similarity")

#: default band radius, as a fraction of the diagonal of the face's bounding box
BAND_FRACTION = 0.1

#: the combinations checked (and untangled) beside each single target, at these weights: both eyes, both
#: corners of the mouth, the brows together, the jaw with the mouth (visemes), the corrective pair
COMBOS = (
    {"eyeBlinkLeft": 1, "eyeBlinkRight": 1},
    {"mouthSmileLeft": 1, "mouthSmileRight": 1},
    {"mouthFrownLeft": 1, "mouthFrownRight": 1},
    {"browInnerUp": 1, "browOuterUpLeft": 1, "browOuterUpRight": 1},
    {"browDownLeft": 1, "browDownRight": 1},
    {"jawOpen": 1, "mouthClose": 1},
    {"jawOpen": 1, "mouthSmileLeft": 1, "mouthSmileRight": 1},
    {"jawOpen": 1, "mouthFunnel": 1},
    {"jawOpen": 1, "jawForward": 1},
    {"jawOpen": 1, "jawLeft": 1},
    {"jawOpen": 1, "jawRight": 1},
    {"mouthPucker": 1, "cheekPuff": 1},
    {"mouthRollLower": 1, "mouthRollUpper": 1},
)

#: re-solves of the band at most, each tying the faces that still cross (:func:`band_solution`)
UNTANGLE_ROUNDS = 4

#: default contact distance of the band's ties, as a fraction of the face's median edge length
CONTACT_FRACTION = 0.25


@dataclass(frozen=True, eq=False)
class Blendshapes:
    """Sparse per-target vertex deltas on a result mesh.

    Attributes
    ----------
    names : tuple of str, the targets (ARKit names)
    index : dict name -> (k,) int64, the vertices a target moves
    delta : dict name -> (k, 3) float64, their displacements (the result's frame and units)
    n_vertices : int, of the result mesh
    """

    names: tuple
    index: dict
    delta: dict
    n_vertices: int

    def dense(self, name: str) -> np.ndarray:
        """``(n, 3)``: target ``name``'s deltas on every vertex."""
        D = np.zeros((self.n_vertices, 3))
        D[self.index[name]] = self.delta[name]
        return D

    def apply(self, V, weights: dict) -> np.ndarray:
        """``V + sum_t w_t D_t`` (a new array); unknown names raise ``KeyError``."""
        out = np.array(V, dtype=np.float64, copy=True)
        for name, w in weights.items():
            if name not in self.index:
                raise KeyError(name)
            out[self.index[name]] += float(w) * self.delta[name]
        return out

    def scaled(self, factor: float) -> "Blendshapes":
        """The same targets with deltas times ``factor`` (e.g. metres -> the case's units)."""
        return Blendshapes(self.names, self.index, {k: v * factor for k, v in self.delta.items()}, self.n_vertices)


def cone_jacobians(B, bases, B_new, bases_new) -> np.ndarray:
    """``(k, 3, 3)``: the linear map of each pyramid's cone, ``J_j = M'_j M_j^{-1}`` (paper III-B, Fig. 3)."""
    M = np.transpose(np.asarray(bases) - np.asarray(B)[None, None], (0, 2, 1))
    Mn = np.transpose(np.asarray(bases_new) - np.asarray(B_new)[None, None], (0, 2, 1))
    return Mn @ np.linalg.inv(M)


def carry_deltas(deformation, P, d, *, method: str = "pyramids", neutral=None) -> np.ndarray:
    """``(n, 3)``: template displacements ``d`` at template points ``P`` carried through the map.

    Parameters
    ----------
    deformation : :class:`facelift.surgery.pipeline.Deformation`
    P, d : (n, 3) template points and their displacements (template frame, metres)
    method : ``"pyramids"`` ``f(P + d) - f(P)`` with the pyramid map; ``"jacobian"``
        ``J_f(P) d`` on each point's cone; ``"deformer"`` ``g(P + d) - g(P)`` with the deformer
        as run (falls back to the pyramid map where it has no point-wise form); ``"similarity"``
        ``s R d`` (the CPs' similarity, no local map)
    neutral : (n, 3), optional: ``f(P)`` (or ``g(P)``) when already known (it is not checked)
    """
    P = np.asarray(P, float)
    d = np.asarray(d, float)
    if len(P) == 0:
        return np.zeros((0, 3))
    dz = deformation
    if method == "pyramids" or (method == "deformer" and not dz.pointwise):
        out = dz.pyramid_map(P + d) - (dz.pyramid_map(P) if neutral is None else neutral)
    elif method == "deformer":
        out = dz.warp(P + d) - (dz.warp(P) if neutral is None else neutral)
    elif method == "similarity":
        sc, R, _ = dz.similarity
        out = sc * d @ np.asarray(R).T
    elif method == "jacobian":
        Pu, inv = np.unique(P, axis=0, return_inverse=True)  # each point's cone found once
        pyr = pyramid_coordinates(Pu, dz.B_src, dz.bases_src, extend=True)[0][inv.ravel()]
        J = cone_jacobians(dz.B_src, dz.bases_src, dz.B_dst, dz.bases_dst)
        out = np.einsum("nij,nj->ni", J[np.maximum(pyr, 0)], d)
        out[pyr < 0] = np.nan
    else:
        raise ValueError(f"unknown method {method!r} (one of {METHODS})")
    if not np.all(np.isfinite(out)):
        raise SurgeryError(f"{int((~np.isfinite(out).all(1)).sum())} moved template points lie behind the "
                           "barycenter: the pyramid map cannot carry them")
    return out


def _edge_graph(V, F):
    E, _ = unique_edges(F)
    w = np.linalg.norm(V[E[:, 0]] - V[E[:, 1]], axis=1)
    n = len(V)
    return vertex_adjacency(E, n, w)


def face_band(V, F, face, radius: float) -> np.ndarray:
    """``(n,)`` shortest edge-path length from each vertex to the ``face`` vertices (inf beyond ``radius``)."""
    src = np.flatnonzero(face)
    if len(src) == 0:
        return np.full(len(V), np.inf)
    return dijkstra(_edge_graph(V, F), indices=src, min_only=True, limit=radius)


def band_solution(V, F, face, D_face, radius: float, *, contact: float = 0.0, rounds: int = 0,
                  combos=()) -> tuple[np.ndarray, np.ndarray]:
    """The harmonic extension of :func:`extend_into_band`, sparse: ``(band (b,) int, X (b, 3, t))``.

    Parameters
    ----------
    V, F, face, radius : as :func:`extend_into_band`
    D_face : (f, 3, t) deltas on the vertices ``np.flatnonzero(face)``, in that order
    contact : band and face vertices within this distance of a triangle they are not a corner of are tied
        to it (:func:`facelift.animation.contacts.contact_ties`); 0 ties nothing
    rounds : at most this many re-solves, each adding :func:`~facelift.animation.contacts.crossing_ties` for
        the pairs of faces (one with a band vertex) that cross at weight 1 of a target or of ``combos``
    combos : (t,) weight vectors checked as well as each single target

    Notes
    -----
    With ties ``C x = 0`` (rows ``x_p - sum_i b_i x_{t_i}``) the band minimises the Dirichlet energy plus
    stiff springs, ``1/2 x'Lx + 1/2 k |C x|^2`` (``k`` = :data:`TIE_STIFFNESS`), over the band's ``x``:
    ``(L_uu + k C_u'C_u) x_u = -L_uf x_f - k C_u'C_f x_f``.  Without ties it is the harmonic
    ``L_uu x_u = -L_uf x_f``.
    """
    face = np.asarray(face, bool)
    if radius <= 0:
        return np.zeros(0, np.int64), np.zeros((0, *D_face.shape[1:]))
    used, sub = face_neighbourhood(V, F, face, radius + max(contact, 0.0))
    if len(used) < len(V):  # the same solve on the part of the mesh it can reach (renumbered in order)
        pos = np.full(len(V), -1, np.int64)
        pos[used] = np.arange(len(used))
        u, X = _band_solution(V[used], pos[F[sub]], face[used], D_face, radius, contact=contact, rounds=rounds,
                              combos=combos)
        return used[u], X
    return _band_solution(V, F, face, D_face, radius, contact=contact, rounds=rounds, combos=combos)


def face_neighbourhood(V, F, face, reach: float) -> tuple[np.ndarray, np.ndarray]:
    """``(vertices (k,) int sorted, faces (j,) int sorted)``: the faces whose bounding box meets the ``face``
    vertices' box grown by ``reach``, and their vertices with the ``face`` vertices.

    Every vertex within graph distance ``reach`` of the face lies within that Euclidean distance (a path is
    at least as long as the straight line), and so does every triangle within ``reach`` of such a vertex:
    the band, its Laplacian rows, its contacts and crossings are the same on this part of the mesh as on the
    whole, whose size then costs nothing (issue 12: the cost follows the head, not the body).
    """
    fv = np.flatnonzero(face)
    if len(fv) == 0 or len(F) == 0:
        return np.arange(len(V)), np.arange(len(F))
    P = V[fv]
    grow = reach * (1 + 1e-9) + 1e-12
    lo, hi = P.min(0) - grow, P.max(0) + grow
    X = V[F]
    sub = np.flatnonzero(((X.max(1) >= lo) & (X.min(1) <= hi)).all(1))
    return np.union1d(np.unique(F[sub]), fv), sub


def _band_solution(V, F, face, D_face, radius, *, contact, rounds, combos):
    """:func:`band_solution` on a mesh that holds the whole band (``radius > 0``)."""
    from facelift.animation.contacts import contact_ties, crossing_ties

    n = len(V)
    f = np.flatnonzero(face)
    g = face_band(V, F, face, radius)
    u = np.flatnonzero(~face & (g < radius))
    if len(u) == 0:
        return u, np.zeros((0, *D_face.shape[1:]))
    band = np.zeros(n, bool)
    band[u] = True
    E, _ = unique_edges(F)
    A = vertex_adjacency(E, n)
    L = (sp.diags(np.asarray(A.sum(1)).ravel()) - A).tocsr()
    Lu = L[u]
    Df = D_face.reshape(len(f), -1)
    ties = [np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, 3))]
    if contact > 0:
        p, t, b = contact_ties(V, F, np.flatnonzero(face | band), np.arange(len(F)), contact)
        keep = band[p] | band[F[t]].any(1)  # face on face (the template's own contacts: lips, lids) is left alone
        ties = [p[keep], t[keep], b[keep]]
    X = _tied_solve(Lu, u, f, Df, F, ties)
    anchors = np.flatnonzero(face[F].sum(1) >= 2)  # the face's triangles (a shore corner merged into the body's)
    shape = (len(u), *D_face.shape[1:])
    t = D_face.shape[2] if D_face.ndim == 3 else 1
    weights = [np.eye(t)[k] for k in range(t)] + [np.asarray(c, float) for c in combos]
    for _ in range(rounds):
        pairs = _band_crossings(V, F, face, band, u, D_face, X.reshape(shape), weights)
        if len(pairs) == 0:
            break
        ties = [np.concatenate(x) for x in zip(ties, crossing_ties(V, F, pairs, band, anchors, reach=radius / 2))]
        X_old, X = X, _tied_solve(Lu, u, f, Df, F, ties)
        # only the weightings the new ties changed can cross anew: the others are checked already
        change = np.abs((X - X_old).reshape(len(u), 3, t)).max((0, 1))
        weights = [w for w in weights if (change * np.abs(w)).max() > 1e-12]
    return u, X.reshape(shape)


#: weight of a contact tie against the uniform Laplacian's (a vertex's degree, about 6): ties hold to 1e-3
TIE_STIFFNESS = 1e6


def _tied_solve(Lu, u, f, Df, F, ties):
    """``(b, c)``: the band's deltas for the flattened face deltas ``Df`` (f, c), with the springs of ``ties``."""
    from facelift.animation.contacts import tie_matrix

    K = Lu[:, u]
    rhs = np.asarray(-(Lu[:, f] @ Df))
    if len(ties[0]):
        C = tie_matrix(F, *ties, Lu.shape[1])
        Cu = C[:, u]
        K = K + TIE_STIFFNESS * (Cu.T @ Cu)
        rhs = rhs - TIE_STIFFNESS * np.asarray(Cu.T @ (C[:, f] @ Df))
    X = np.zeros_like(rhs)
    cols = np.flatnonzero(np.abs(rhs).max(0) > 0)  # a target that is zero at the face's edge stays zero beyond
    if len(cols):
        X[:, cols] = _factor(K).solve(np.ascontiguousarray(rhs[:, cols]))
    return X


def _factor(K):
    """``splu`` of the band's system; if it is singular (a band part that no face vertex reaches, e.g. vertices
    joined to the rest by ties alone), screened by ``1e-9`` of its mean diagonal: such parts stay at rest."""
    K = sp.csc_matrix(K)
    try:
        return splu(K)
    except RuntimeError:  # "Factor is exactly singular"
        eps = 1e-9 * max(float(np.abs(K.diagonal()).mean()), 1.0)
        return splu(sp.csc_matrix(K + eps * sp.identity(K.shape[0], format="csc")))


def _band_crossings(V, F, face, band, u, D_face, X, weights) -> np.ndarray:
    """``(k, 2)`` faces (at least one with a band vertex) that cross at one of ``weights`` ((t,) each) and not at rest.

    Checked with the project's own finder (:func:`facelift.geometry.intersections.self_intersections`) on the
    faces that touch the face or the band, renumbered, each target's pairs among those with a moved corner
    (a new pair has one) and a band vertex: :func:`self_intersections`' subset mode walks the smaller of the
    two sets (the box around it) and the pairs are then filtered by the other, the same pairs either way.
    """
    from facelift.geometry.intersections import self_intersections

    S = np.flatnonzero((face | band)[F].any(1))
    used, FS = np.unique(F[S], return_inverse=True)
    FS = FS.reshape(-1, 3)
    VS = V[used]
    free = band[F[S]].any(1)  # only pairs with a band face are looked for (the face's own are the template's)
    pos = np.full(len(V), -1)
    pos[used] = np.arange(len(used))
    fi, ui = pos[np.flatnonzero(face)], pos[u]
    t = D_face.shape[2]
    W = np.stack(weights, 1) if weights else np.zeros((t, 0))
    DW = np.zeros((len(used), 3, W.shape[1]))
    DW[fi] = (D_face.reshape(-1, t) @ W).reshape(len(fi), 3, -1)  # every weighting at once (one product)
    DW[ui] = (X.reshape(-1, t) @ W).reshape(len(ui), 3, -1)
    found = []
    for k in range(W.shape[1]):
        D = np.ascontiguousarray(DW[:, :, k])
        moved = (np.abs(D).max(1) > 0)[FS].any(1)  # a new pair has a moved face
        if not moved.any():
            continue
        # a pair kept has a moved face and a band face: walk the smaller set, keep the pairs with one of the other
        walk, other = (moved, free) if moved.sum() <= free.sum() else (free, moved)
        P = self_intersections(VS + D, FS, faces=walk)
        P = P[other[P].any(1)]
        if len(P):
            R = self_intersections(VS, FS, faces=walk)  # (the pairs of P have a face of each set)
            rest = {tuple(p) for p in R.tolist()}
            P = np.array([p for p in P.tolist() if tuple(p) not in rest], np.int64).reshape(-1, 2)
            found.append(S[P])
    return np.unique(np.concatenate(found), axis=0) if found else np.zeros((0, 2), np.int64)


def extend_into_band(V, F, face, D_face, radius: float) -> np.ndarray:
    """``(n, 3, t)``: deltas ``D_face`` (fixed on ``face``) extended harmonically over the band.

    Parameters
    ----------
    V, F : the result mesh
    face : (n,) bool, the vertices whose deltas are given (from the template)
    D_face : (n, 3, t) deltas for ``t`` targets (only rows of ``face`` are read)
    radius : band width (graph distance, the mesh's units); 0 puts no band

    Notes
    -----
    Unknowns are the vertices ``u`` with ``0 < g(u) < radius`` (``g``: graph
    distance to the face).  With the uniform graph Laplacian ``L`` the band
    solves ``L_uu X_u = -L_uf D_f`` (the far side of the band is fixed to 0),
    so ``X`` is the discrete harmonic function equal to ``D`` on the face and
    0 at the band's edge: it falls off smoothly across bridges and fills, and
    every vertex beyond the band keeps exactly zero.
    """
    face = np.asarray(face, bool)
    D = np.zeros_like(D_face)
    D[face] = D_face[face]
    u, X = band_solution(V, F, face, D_face[face], radius)
    D[u] = X
    return D


#: ARKit targets meant on top of another (Apple: mouthClose closes the lips "while the jaw is open"),
#: carried in that target's pose so that the two together are the template's pair mapped, lips closed
CORRECTIVES = {"mouthClose": "jawOpen"}


def _carry_correctives(dz, P, T, tv_rows, names, moved, ds, Df, method) -> None:
    """Re-carry each corrective target ``c`` of base ``b`` as ``f(P + d_b + d_c) - f(P + d_b)`` (in place).

    The map is piecewise linear, so ``f(P + d_b) - f(P)`` plus ``f(P + d_c) - f(P)`` is not ``f(P + d_b + d_c)
    - f(P)``: carried one by one, ``jawOpen`` + ``mouthClose`` leave the lips apart (4.8 mm median on the
    benchmark's subjects).  Carried in the base's pose, the pair at weight 1 is the template's pair mapped.
    Only for the re-evaluating methods (``jacobian`` and ``similarity`` are linear: sums are kept).
    """
    if method not in ("pyramids", "deformer"):
        return
    warp = dz.warp if (method == "deformer" and dz.pointwise) else dz.pyramid_map
    idx = {n: k for k, n in enumerate(names)}
    for c, b in CORRECTIVES.items():
        if c not in idx or b not in idx or len(moved[idx[c]]) == 0:
            continue
        m = moved[idx[c]]
        base = P[m] + template_deltas(T, b)[tv_rows][m]
        Df[m, :, idx[c]] = warp(base + ds[idx[c]]) - warp(base)


def blendshapes(result, *, names=ARKIT_NAMES, method: str = "pyramids", radius: float | None = None,
                contact: float | None = None, rounds: int = UNTANGLE_ROUNDS, combos=COMBOS,
                tol: float = 1e-9) -> Blendshapes:
    """The faceunit targets ``names`` on ``result`` (metres, the case's world frame).

    Parameters
    ----------
    result : :class:`facelift.surgery.pipeline.Result` with ``template_vertex`` and ``deformation``
    names : targets to carry (default all 52 ARKit names)
    method : see :func:`carry_deltas` (the module notes say what each keeps, measured)
    radius : falloff band width in metres (default :data:`BAND_FRACTION` of the face's diagonal)
    contact : distance (metres) below which a band vertex lying on a triangle it is not a corner of is tied to
        it (:mod:`facelift.animation.contacts`; default :data:`CONTACT_FRACTION` of the face's median edge; 0: no ties)
    rounds, combos : the band is re-solved up to ``rounds`` times, tying the faces that cross at weight 1 of a
        single target or of one of ``combos`` (dicts name -> weight; names not carried are ignored); 0: no check
    tol : deltas shorter than this (metres) are dropped from the sparse lists
    """
    tv, dz = result.template_vertex, result.deformation
    if tv is None or dz is None:
        raise SurgeryError("this result keeps no template map (template_vertex / deformation): run it again")
    T = result.case.template
    V, F = result.mesh.V, result.mesh.F
    face = tv >= 0
    if radius is None:
        Vf = V[face]
        radius = BAND_FRACTION * float(np.linalg.norm(Vf.max(0) - Vf.min(0)))
    if contact is None:
        E = F[face[F].all(1)][:, [[0, 1], [1, 2], [2, 0]]].reshape(-1, 2)
        contact = CONTACT_FRACTION * float(np.median(np.linalg.norm(V[E[:, 0]] - V[E[:, 1]], axis=1))) if len(E) else 0.0
    rows = np.flatnonzero(face)
    P = T.mesh.V[tv[rows]]
    # every target's moved points carried in one call (the map is point by point)
    moved, ds = [], []
    for name in names:
        d = template_deltas(T, name)[tv[rows]]
        m = np.flatnonzero(np.abs(d).max(1) > 0)
        moved.append(m)
        ds.append(d[m])
    allm = np.concatenate(moved) if moved else np.zeros(0, np.int64)
    neutral = None
    if method in ("pyramids", "deformer") and len(allm):  # each face vertex mapped once, not once per target
        used = np.unique(allm)
        f0 = np.zeros((len(P), 3))
        f0[used] = dz.warp(P[used]) if (method == "deformer" and dz.pointwise) else dz.pyramid_map(P[used])
        neutral = f0[allm]
    carried = carry_deltas(dz, P[allm], np.concatenate(ds) if ds else np.zeros((0, 3)), method=method,
                           neutral=neutral)
    Df = np.zeros((len(rows), 3, len(names)))
    ends = np.cumsum([0] + [len(m) for m in moved])
    for k, m in enumerate(moved):
        Df[m, :, k] = carried[ends[k]:ends[k + 1]]
    _carry_correctives(dz, P, T, tv[rows], names, moved, ds, Df, method)
    idx = {n: k for k, n in enumerate(names)}
    wv = [np.array([c.get(n, 0.0) for n in names], float) for c in combos if set(c) <= set(idx)]
    u, X = band_solution(V, F, face, Df, radius, contact=contact, rounds=rounds, combos=wv)
    at = np.concatenate([rows, u])
    order = np.argsort(at)
    at, D = at[order], np.concatenate([Df, X])[order]
    index, delta = {}, {}
    for k, name in enumerate(names):
        Dk = D[:, :, k]
        keep = np.flatnonzero(np.einsum("ij,ij->i", Dk, Dk) > tol * tol)
        index[name] = at[keep]
        delta[name] = Dk[keep]
    return Blendshapes(tuple(names), index, delta, len(V))
