"""Mesh quality: per-triangle shape numbers and one JSON-able report of a mesh's topology and quality.

These are checks, not repairs: nothing here changes a mesh.  :func:`mesh_checks`
is what the pipeline reports after the sewing stages (paper III-C): one
closed, edge-manifold, consistently oriented surface, without degenerate or
self-intersecting triangles.
"""

from __future__ import annotations

import numpy as np

from facelift.geometry.intersections import self_intersections as find_self_intersections
from facelift.geometry.topology import count_boundary_loops, topology_facts

__all__ = ["triangle_quality", "mesh_checks"]


def triangle_quality(V, F) -> dict:
    """Per-triangle shape numbers.

    Parameters
    ----------
    V : (n, 3) float
    F : (m, 3) int

    Returns
    -------
    dict of (m,) float64 arrays
        ``min_angle`` and ``max_angle``: the smallest and largest interior
        angle, in radians (the third angle is ``pi`` minus the other two, so a
        degenerate triangle has angles 0, 0 and ``pi``);
        ``q = 4 sqrt(3) A / (a^2 + b^2 + c^2)``: 1 for an equilateral
        triangle, 0 for a degenerate one;
        ``aspect = R / (2 r)`` (circumradius over twice the inradius): 1 for
        an equilateral triangle, ``inf`` for a degenerate one;
        ``area``: ``A``, in the squared units of ``V``.
    """
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    P = V[F]
    e0 = P[:, 2] - P[:, 1]  # opposite vertex 0
    e1 = P[:, 0] - P[:, 2]
    e2 = P[:, 1] - P[:, 0]
    a = np.linalg.norm(e0, axis=1)
    b = np.linalg.norm(e1, axis=1)
    c = np.linalg.norm(e2, axis=1)
    me1 = -e1
    twice_area = np.linalg.norm(np.cross(e2, me1), axis=1)
    A = 0.5 * twice_area

    def ang(u, v, num=None):
        if num is None:
            num = np.linalg.norm(np.cross(u, v), axis=1)
        den = np.einsum("ij,ij->i", u, v)
        return np.arctan2(num, den)

    a0 = ang(e2, me1, twice_area)
    a1 = ang(e0, -e2)
    a2 = np.pi - a0 - a1
    s2 = a * a + b * b + c * c
    with np.errstate(divide="ignore", invalid="ignore"):
        q = np.where(s2 > 0, 4.0 * np.sqrt(3.0) * A / s2, 0.0)
        s = 0.5 * (a + b + c)
        r_in = np.where(s > 0, A / s, 0.0)
        R = np.where(A > 0, a * b * c / (4.0 * A), np.inf)
        aspect = np.where(r_in > 0, R / (2.0 * r_in), np.inf)
    return {"min_angle": np.minimum(np.minimum(a0, a1), a2), "max_angle": np.maximum(np.maximum(a0, a1), a2), "q": q,
            "aspect": aspect, "area": A}


def mesh_checks(V, F, *, self_intersections=True, self_intersection_limit=None, area_tol=1e-12, angle_tol=1e-3) -> dict:
    """A JSON-able report of the topology and quality of a mesh.

    Parameters
    ----------
    V : (n, 3) float
    F : (m, 3) int
    self_intersections : bool
        Run the self-intersection test (the costliest check); ``False``
        reports ``None`` for it.
    self_intersection_limit : int, optional
        Passed to :func:`self_intersections` as ``max_pairs``.
    area_tol : float
        A face is degenerate by area if ``A < area_tol * diag^2``.
    angle_tol : float
        A face is degenerate by angle if its smallest angle is below this (radians).

    Returns
    -------
    dict
        ``n_vertices`` (referenced), ``n_vertices_total``, ``n_faces``,
        ``closed``, ``boundary_edges``, ``boundary_loops``, ``edge_manifold``,
        ``non_manifold_edges``, ``vertex_manifold``, ``non_manifold_vertices``,
        ``oriented``, ``degenerate_faces_area``, ``degenerate_faces_angle``,
        ``self_intersections``, ``euler_characteristic``, ``components``,
        ``genus`` (``None`` unless closed, manifold and oriented), ``min_angle_deg``,
        ``quality_mean``, ``quality_min``, ``aspect_mean``, ``aspect_p95``,
        ``aspect_max``.

    Notes
    -----
    For a closed orientable surface with ``c`` components,
    ``chi = V - E + F = 2c - 2g``, so ``g = c - chi / 2``.

    Every number is computed on the whole mesh.  The edge, orientation,
    manifoldness and component facts come from one sort of the half-edges
    (:func:`facelift.geometry.topology.topology_facts`); they are the numbers
    of the other :mod:`facelift.geometry.topology` helpers, each of which would
    sort the mesh again.
    """
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64).reshape(-1, 3)
    n_total = len(V)
    if len(F):
        topo = topology_facts(F, n_total)
        used = np.flatnonzero(topo.used)
        cnt = topo.edge_counts
        be = topo.boundary_halfedges
        nmv = topo.non_manifold_vertices
        oriented = topo.oriented
        chi = int(len(used) - topo.n_edges + len(F))
        comps = topo.components
    else:
        used = np.zeros(0, np.int64)
        cnt = np.zeros(0, np.int64)
        be = np.zeros((0, 2), np.int64)
        nmv = np.zeros(0, np.int64)
        oriented = True
        chi = 0
        comps = 0
    diag = float(np.linalg.norm(V[used].max(0) - V[used].min(0))) if len(used) else 0.0
    qual = triangle_quality(V, F)
    deg_area = int(np.sum(qual["area"] < area_tol * diag * diag))
    deg_angle = int(np.sum(qual["min_angle"] < angle_tol))
    si = find_self_intersections(V, F, max_pairs=self_intersection_limit) if self_intersections else None
    closed = len(be) == 0
    edge_manifold = bool(np.all(cnt <= 2))
    n_loops = count_boundary_loops(be)
    genus = None
    if closed and edge_manifold and oriented and len(nmv) == 0 and comps > 0:
        genus = int(comps - chi // 2)
    fin = np.isfinite(qual["aspect"])
    asp = qual["aspect"][fin] if fin.any() else np.array([np.inf])
    return {
        "n_vertices": int(len(used)),
        "n_vertices_total": int(n_total),
        "n_faces": int(len(F)),
        "closed": bool(closed),
        "boundary_edges": int(len(be)),
        "boundary_loops": n_loops,
        "edge_manifold": edge_manifold,
        "non_manifold_edges": int(np.sum(cnt > 2)),
        "vertex_manifold": bool(len(nmv) == 0),
        "non_manifold_vertices": int(len(nmv)),
        "oriented": oriented,
        "degenerate_faces_area": deg_area,
        "degenerate_faces_angle": deg_angle,
        "self_intersections": None if si is None else int(len(si)),
        "euler_characteristic": int(chi),
        "components": comps,
        "genus": genus,
        "min_angle_deg": float(np.degrees(qual["min_angle"].min())) if len(F) else None,
        "quality_mean": float(qual["q"].mean()) if len(F) else None,
        "quality_min": float(qual["q"].min()) if len(F) else None,
        "aspect_mean": float(asp.mean()),
        "aspect_p95": float(np.percentile(asp, 95)),
        "aspect_max": float(qual["aspect"].max()) if len(F) else None,
    }
