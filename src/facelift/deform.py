"""Ways to reshape the template's mask onto the person.

The paper's way is the pyramid transform (:mod:`facelift.pyramids`, paper
III-B).  The alternatives here are what a user could otherwise reach for; the
pipeline runs them through the *same* surgery (same mask, same cut, bridge,
shore adaptation and hole filling) so that only the deformation differs
(issue 5, benchmark against the alternatives):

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

import numpy as np

from .errors import SurgeryError

__all__ = ["DEFORMERS", "pyramid_warp", "tps_warp", "nricp_warp"]

DEFORMERS = ("pyramids", "tps", "nricp")


def pyramid_warp(P, B, bases, B_new, bases_new):
    """Paper III-B pyramid transform with extension into pockets the cones miss.

    Returns ``(P' (n, 3), inside (n,) bool)``; see :func:`facelift.pyramids.transform_points`.
    """
    from .pyramids import transform_points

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
    from scipy.interpolate import RBFInterpolator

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
    import trimesh
    from trimesh.registration import nricp_amberg

    V0 = tps_warp(V, src, dst)
    src_mesh = trimesh.Trimesh(V0, F, process=False, validate=False)
    tgt = trimesh.Trimesh(target_V, target_F, process=False, validate=False)
    if steps is None:
        # (ws stiffness, wl landmarks, wn normals, max_iter): stiff to flexible
        steps = [[0.02, 10, 0.5, 10], [0.007, 5, 0.5, 10], [0.002, 2.5, 0.5, 10]]
    diag = float(np.linalg.norm(V0.max(0) - V0.min(0)))
    out = nricp_amberg(src_mesh, tgt, source_landmarks=np.asarray(cp_vertex, np.int64),
                       target_positions=np.asarray(dst, float), steps=steps,
                       distance_threshold=0.1 * diag)
    return np.asarray(out, float)
