"""The one small mesh type, its validation, and geometry on plain arrays (normals, areas, edge lengths).

``V : (n, 3) float64`` and ``F : (m, 3) int64`` are wrapped in a frozen
:class:`Mesh` whose arrays are read-only copies.  Nothing here merges or
reorders vertices: CP indices stay valid.  Every function takes plain arrays
so that stages can use them without building a ``Mesh``.  Topology (edges,
boundaries, fans, components) is in :mod:`facelift.geometry.topology`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Iterable

import numpy as np

from facelift.errors import MeshError
from facelift.geometry.topology import (
    boundary_edges,
    vertex_adjacency,
    connected_components,
    edge_groups,
    faces_with_vertices,
    fans_per_vertex,
    is_consistently_oriented,
    unique_edges,
)

__all__ = [
    "Mesh",
    "tangent_frame",
    "face_normals",
    "face_areas",
    "vertex_normals",
    "mean_edge_length",
    "contact_pairs",
    "REQUIREMENTS",
    "validate",
]


def _readonly(a: np.ndarray) -> np.ndarray:
    """``a`` as an array nobody can write: ``a`` itself when it is read-only and owns its memory (an array
    only its owner could make writable again: another mesh's, or a stage's fresh output it froze), else a
    read-only copy (the caller may keep writing the original, or the base of a view).  Sharing instead of
    copying saved 0.2 s of the 1.14M-triangle surgery's ``compact`` (a 40 MB copy, mostly page faults;
    issue 12)."""
    if isinstance(a, np.ndarray) and type(a) is np.ndarray and a.flags.owndata and not a.flags.writeable:
        return a
    a = np.array(a, copy=True)
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class Mesh:
    """A triangle mesh.

    Attributes
    ----------
    V : (n, 3) float64
        Vertex positions.
    F : (m, 3) int64
        Triangles, counter-clockwise seen from outside.
    """

    V: np.ndarray
    F: np.ndarray
    attrs: dict = field(default_factory=dict, compare=False, repr=False)

    def __post_init__(self):
        V = np.asarray(self.V, dtype=np.float64)
        F = np.asarray(self.F, dtype=np.int64)
        if V.ndim != 2 or V.shape[1] != 3:
            raise MeshError(f"vertices must have shape (n, 3), got {V.shape}")
        if F.size == 0:
            F = F.reshape(0, 3)
        if F.ndim != 2 or F.shape[1] != 3:
            raise MeshError(f"faces must have shape (m, 3), got {F.shape}")
        if F.size and (F.min() < 0 or F.max() >= len(V)):
            raise MeshError(f"face index out of range 0..{len(V) - 1}")
        object.__setattr__(self, "V", _readonly(V))
        object.__setattr__(self, "F", _readonly(F))

    @property
    def n_vertices(self) -> int:
        return len(self.V)

    @property
    def n_faces(self) -> int:
        return len(self.F)

    def with_(self, V=None, F=None) -> "Mesh":
        """A new mesh with ``V`` and/or ``F`` replaced."""
        return Mesh(self.V if V is None else V, self.F if F is None else F, dict(self.attrs))

    def bbox_diagonal(self) -> float:
        if len(self.V) == 0:
            return 0.0
        return float(np.linalg.norm(self.V.max(0) - self.V.min(0)))

    def to_trimesh(self):
        import trimesh  # on use only: ``import facelift`` (which imports Mesh) stays light

        return trimesh.Trimesh(self.V, self.F, process=False, validate=False)


# --------------------------------------------------------------------------
# geometry on plain arrays


def tangent_frame(normal) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors ``(t1, t2)`` with ``(t1, t2, n)`` a right-handed orthonormal frame, ``n = normal / |normal|``."""
    n = np.asarray(normal, dtype=np.float64)
    n = n / max(float(np.linalg.norm(n)), 1e-300)
    t1 = np.cross(n, [1.0, 0.0, 0.0])
    if np.linalg.norm(t1) < 0.5:
        t1 = np.cross(n, [0.0, 1.0, 0.0])
    t1 /= np.linalg.norm(t1)
    return t1, np.cross(n, t1)


def face_normals(V: np.ndarray, F: np.ndarray, *, unit: bool = True) -> np.ndarray:
    """``(m, 3)`` face normals (right-hand rule); ``unit=False`` gives twice the area vector."""
    V = np.asarray(V)
    F = np.asarray(F)
    n = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    if unit:
        ln = np.linalg.norm(n, axis=1, keepdims=True)
        n = n / np.where(ln > 0, ln, 1.0)
    return n


def face_areas(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """``(m,)`` triangle areas."""
    return 0.5 * np.linalg.norm(face_normals(V, F, unit=False), axis=1)


def vertex_normals(V: np.ndarray, F: np.ndarray, *, at=None) -> np.ndarray:
    """``(n, 3)`` area-weighted unit vertex normals.

    ``at``: vertex indices; only the faces with a corner there are summed (in
    their order, so the normals at ``at`` are bit for bit those over all of
    ``F``; elsewhere they are partial).
    """
    if at is not None:
        F = np.asarray(F)[faces_with_vertices(F, at, len(V))]
    n = face_normals(V, F, unit=False)
    # the sums np.add.at makes corner by corner, in its order (so bit for bit the same), by bincount: ~10x faster
    idx = np.asarray(F).T.ravel()
    vn = np.stack([np.bincount(idx, weights=np.tile(n[:, c], 3), minlength=len(V)) for c in range(3)], axis=1)
    ln = np.linalg.norm(vn, axis=1, keepdims=True)
    return vn / np.where(ln > 0, ln, 1.0)


def mean_edge_length(V: np.ndarray, F: np.ndarray) -> float:
    """Mean length of the undirected edges of ``F`` (0 without edges)."""
    E, _ = unique_edges(F)
    if len(E) == 0:
        return 0.0
    return float(np.linalg.norm(V[E[:, 0]] - V[E[:, 1]], axis=1).mean())


def contact_pairs(V: np.ndarray, F: np.ndarray, *, eps: float, rings: int = 3) -> np.ndarray:
    """``(k, 2) int64``: vertex pairs closer than ``eps`` in space but more than ``rings`` edges apart.

    Two sheets of a surface that touch, or nearly, while far apart along it:
    the upper and lower lip across the mouth's slit, the eyelid margins at the
    eye's corners.  A deformation that moves the two sheets independently
    opens the slit (or closes it); the stages tie or hold such pairs.  Pairs
    ``i < j``, sorted.
    """
    from scipy.spatial import cKDTree

    V = np.asarray(V, dtype=np.float64)
    n = len(V)
    if n == 0:
        return np.zeros((0, 2), np.int64)
    pairs = cKDTree(V).query_pairs(eps, output_type="ndarray").astype(np.int64)
    if len(pairs) == 0:
        return np.zeros((0, 2), np.int64)
    import scipy.sparse as sp

    E, _ = unique_edges(F)
    A = vertex_adjacency(E, n)
    near = np.unique(pairs)
    R = sp.identity(n, format="csr")[near]  # the rings round the candidate vertices only
    for _ in range(rings):
        R = R + R @ A
    pos = np.full(n, -1)
    pos[near] = np.arange(len(near))
    R = R.tocsr()
    close = np.asarray(R[pos[pairs[:, 0]], pairs[:, 1]]).ravel() != 0
    far = np.sort(pairs[~close], axis=1)
    return far[np.lexsort((far[:, 1], far[:, 0]))]


REQUIREMENTS = ("nonempty", "manifold", "closed", "oriented", "no_degenerate", "single_component")


def validate(mesh: Mesh, require: Iterable[str] = ("nonempty", "manifold"), *, name: str = "mesh",
             degenerate_tol: float = 1e-12, groups=None) -> Mesh:
    """Check ``mesh`` against ``require`` and raise :class:`MeshError` naming ``name``.

    Requirements: ``nonempty``, ``manifold`` (edges with <= 2 faces and no
    bow-tie vertices), ``closed`` (no boundary edge), ``oriented``,
    ``no_degenerate`` (no triangle with area below ``degenerate_tol`` times
    the squared bounding-box diagonal), ``single_component``.
    ``groups``: :func:`~facelift.geometry.topology.edge_groups` of ``mesh.F`` if the caller has them
    (``manifold`` then sorts no edge again: one sort of ``3m`` keys, 0.3 s at 1M triangles).
    Returns the mesh unchanged, for chaining.
    """
    require = tuple(require)
    unknown = set(require) - set(REQUIREMENTS)
    if unknown:
        raise ValueError(f"unknown requirement(s) {sorted(unknown)}")
    F = mesh.F
    if "nonempty" in require and (mesh.n_faces == 0 or mesh.n_vertices == 0):
        raise MeshError(f"{name}: the mesh is empty")
    if "manifold" in require:
        g = edge_groups(F) if groups is None else groups
        c = g.count
        if np.any(c > 2):
            e = g.edges[np.argmax(c > 2)]
            raise MeshError(f"{name}: non-manifold edge ({int(e[0])}, {int(e[1])}) shared by {int(c.max())} faces")
        bad = np.flatnonzero(fans_per_vertex(F, mesh.n_vertices, g) > 1) if len(F) else np.zeros(0, np.int64)
        if len(bad):
            raise MeshError(f"{name}: non-manifold vertex {int(bad[0])} ({len(bad)} in all)")
    if "closed" in require:
        be = boundary_edges(F)
        if len(be):
            raise MeshError(f"{name}: the mesh is not closed ({len(be)} boundary edges, e.g. ({int(be[0, 0])}, {int(be[0, 1])}))")
    if "oriented" in require and not is_consistently_oriented(F):
        raise MeshError(f"{name}: faces are not consistently oriented")
    if "no_degenerate" in require:
        a = face_areas(mesh.V, F)
        tol = degenerate_tol * max(mesh.bbox_diagonal(), 1e-300) ** 2
        if np.any(a <= tol):
            raise MeshError(f"{name}: degenerate triangle {int(np.argmax(a <= tol))} ({int((a <= tol).sum())} in all)")
    if "single_component" in require:
        used = np.unique(F)
        _, lab = connected_components(F, mesh.n_vertices)
        if len(np.unique(lab[used])) > 1:
            raise MeshError(f"{name}: the mesh has {len(np.unique(lab[used]))} connected components")
    return mesh
