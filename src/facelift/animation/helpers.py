"""Eyes, teeth and tongue placed into a result by the map that reshaped the template.

The MakeHuman helper meshes (:data:`facelift.animation.faceunits.HELPERS`)
sit in the template's eye sockets and mouth.  They follow the person's face
as the face did:

* **teeth and tongue** are placed through the pyramid map (paper III-B, Fig. 3),
  like every face vertex; their expression deltas (``jaw*`` move the lower teeth
  and the tongue, ``tongueOut``) are carried as the face's are
  (:func:`facelift.animation.blendshapes.carry_deltas`), so they stay inside the
  mouth as it moves (:func:`place_helpers` says what the similarity would do);
* **eyeballs** are not deformed (an eye squeezed out of round looks wrong and
  rolls wrong): the mapped eyeball's vertices are fitted with a sphere for its
  centre ``c'`` (algebraic least squares, Coope 1993) and the neutral eyeball is
  placed there by a similarity, ``x' = c' + (r'/r) R (x - c)``, with ``R`` the
  rotation of the template-to-person similarity of the CPs (Umeyama 1991), ``(c, r)``
  the neutral eyeball's own sphere and ``r' = r s_min`` with ``s_min`` the smallest
  singular value of the map's affine fit on the eyeball (:func:`inscribed_scale`): the
  round eye inscribed in the deformed one, so it does not poke through the deformed
  socket (measured on the demo: 160 eye-socket triangle crossings, the template's own
  128, against 277 with the best-fit radius);
* **eyeLook*** targets rotate the eyeball (as engines expect): the rotation
  the target gives the template's eyeball (Kabsch fit about its centre) is
  carried to the person's frame, ``R_w = R Q R^T``, and its delta at weight 1 is
  ``c' + R_w (x' - c') - x'``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from facelift.animation.blendshapes import carry_deltas
from facelift.animation.faceunits import ARKIT_NAMES, HELPERS, helper_deltas, helper_mesh

__all__ = ["Helper", "fit_sphere", "inscribed_scale", "rotation_between", "place_helpers", "EYES"]

EYES = ("eye_left", "eye_right")


@dataclass(frozen=True, eq=False)
class Helper:
    """One placed helper mesh.

    Attributes
    ----------
    name : str (a key of :data:`~facelift.animation.faceunits.HELPERS`)
    V : (k, 3) float, placed (the result's frame)
    F : (m, 3) int64
    morphs : dict ARKit name -> (k, 3) deltas at weight 1
    pivot : (3,) the eyeball's centre (eyes) or the centroid
    radius : the fitted eyeball radius (eyes), else NaN
    """

    name: str
    V: np.ndarray
    F: np.ndarray
    morphs: dict = field(default_factory=dict)
    pivot: np.ndarray = field(default_factory=lambda: np.zeros(3))
    radius: float = float("nan")

    def scaled(self, factor: float) -> "Helper":
        return Helper(self.name, self.V * factor, self.F, {k: v * factor for k, v in self.morphs.items()},
                      self.pivot * factor, self.radius * factor)


def fit_sphere(P) -> tuple[np.ndarray, float]:
    """Least-squares sphere through points ``P (n, 3)``: ``(centre (3,), radius)``.

    Notes
    -----
    The algebraic fit: ``|x|^2 = 2 c . x + (r^2 - |c|^2)`` is linear in
    ``(c, r^2 - |c|^2)``; solved by least squares (Coope 1993).
    """
    P = np.asarray(P, float)
    A = np.c_[2 * P, np.ones(len(P))]
    sol, *_ = np.linalg.lstsq(A, (P ** 2).sum(1), rcond=None)
    c = sol[:3]
    return c, float(np.sqrt(max(sol[3] + c @ c, 0.0)))


def inscribed_scale(X, Y) -> float:
    """The smallest singular value of the least-squares affine map ``X -> Y`` (both (n, 3)).

    A sphere of radius ``r`` mapped by that affine map is an ellipsoid whose smallest
    semi-axis is ``r`` times this: the largest round eyeball that fits inside the
    deformed one (and so inside the deformed socket, as the template's fits its own).
    """
    A, *_ = np.linalg.lstsq(np.c_[X, np.ones(len(X))], Y, rcond=None)
    return float(np.linalg.svd(A[:3], compute_uv=False).min())


def rotation_between(X, Y, centre) -> np.ndarray:
    """``(3, 3)`` rotation best taking ``X - centre`` to ``Y - centre`` (Kabsch)."""
    A, B = np.asarray(X) - centre, np.asarray(Y) - centre
    U, _, Wt = np.linalg.svd(B.T @ A)
    S = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Wt))])
    return U @ S @ Wt


def _eye(name, deformation, V, F, source, names):
    c, r = fit_sphere(V)
    M = deformation.pyramid_map(V)
    c2, _ = fit_sphere(M)
    r2 = r * inscribed_scale(V - c, M)
    _s, R, _t = deformation.similarity
    Vp = c2 + (r2 / r) * (V - c) @ R.T
    morphs = {}
    for n in names:
        d = helper_deltas(n, source)
        if not np.abs(d).max(initial=0) > 0:
            continue
        Q = rotation_between(V, V + d, c)
        Rw = R @ Q @ R.T
        morphs[n] = c2 + (Vp - c2) @ Rw.T - Vp
    return Helper(name, Vp, F, morphs, c2, r2)


def _mouth_part(name, deformation, V, F, source, names, method):
    M = deformation.pyramid_map(V)
    s, R, t = deformation.similarity
    behind = ~np.isfinite(M).all(1)  # behind the barycenter for every pyramid: the similarity carries them
    Vp = M.copy()
    Vp[behind] = s * V[behind] @ np.asarray(R).T + t
    ds = {n: d for n in names if np.abs(d := helper_deltas(n, source)).max(initial=0) > 0}
    m = "similarity" if behind.any() else method
    # every morph carried in one call (the map is point by point); the pyramid map's neutral is M, found above
    n_v = len(V)
    carried = carry_deltas(deformation, np.tile(V, (len(ds), 1)), np.concatenate(list(ds.values())) if ds
                           else np.zeros((0, 3)), method=m,
                           neutral=np.tile(M, (len(ds), 1)) if m == "pyramids" else None)
    morphs = {n: carried[k * n_v:(k + 1) * n_v] for k, n in enumerate(ds)}
    return Helper(name, Vp, F, morphs, Vp.mean(0))


def place_helpers(deformation, *, names=ARKIT_NAMES, method: str = "pyramids") -> dict:
    """Eyes, teeth and tongue in the person's frame: name -> :class:`Helper` (metres).

    Parameters
    ----------
    deformation : :class:`facelift.surgery.pipeline.Deformation`
    names : the expression targets to carry as the helpers' morphs
    method : how the teeth's and tongue's deltas are carried (see
        :func:`facelift.animation.blendshapes.carry_deltas`).  Default ``"pyramids"``, as the
        face's: measured on 5 subjects (``benchmarks/results/animation.md``) the CPs'
        similarity is closer to the synthetic truth for the lower teeth at jawOpen (0.93 mm
        off of 22.3, against 5.8 mm), but then the teeth no longer follow the face, which the
        pyramid map carries: on the demo they poke through the chin at jawOpen = 1 (seen in
        renders), which they do not with the map
    """
    out = {}
    for h in HELPERS:
        V, F, source = helper_mesh(h)
        if h in EYES:
            out[h] = _eye(h, deformation, V, F, source, names)
        else:
            out[h] = _mouth_part(h, deformation, V, F, source, names, method)
    return out
