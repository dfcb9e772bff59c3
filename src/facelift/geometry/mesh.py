"""The one small mesh type, and topology nouns on plain arrays.

``V : (n, 3) float64`` and ``F : (m, 3) int64`` are wrapped in a frozen
:class:`Mesh` whose arrays are read-only copies.  Nothing here merges or
reorders vertices: CP indices stay valid.  Every function takes plain arrays
so that stages can use them without building a ``Mesh``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Iterable

import numpy as np
import scipy.sparse as sp

from facelift.errors import MeshError

__all__ = [
    "Mesh",
    "edges_of",
    "unique_edges",
    "edge_face_counts",
    "boundary_edges",
    "boundary_loops",
    "trace_boundary",
    "tangent_frame",
    "face_normals",
    "face_areas",
    "vertex_normals",
    "euler_characteristic",
    "is_edge_manifold",
    "is_consistently_oriented",
    "connected_components",
    "mean_edge_length",
    "validate",
]


def _readonly(a: np.ndarray) -> np.ndarray:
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
        import trimesh

        return trimesh.Trimesh(self.V, self.F, process=False, validate=False)


# --------------------------------------------------------------------------
# topology on plain arrays


def edges_of(F: np.ndarray) -> np.ndarray:
    """Directed half-edges of every face: ``(3m, 2)``, face ``f`` gives rows ``f, m+f, 2m+f``.

    Row order: all edges (0,1), then all (1,2), then all (2,0).
    """
    F = np.asarray(F)
    return np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]], axis=0)


def _edge_keys(E: np.ndarray) -> tuple[np.ndarray, int]:
    """1-D int64 keys of (k, 2) vertex pairs (fast unique/sort instead of ``axis=0``)."""
    n = int(E.max()) + 1 if E.size else 1
    return E[:, 0].astype(np.int64) * n + E[:, 1], n


def unique_edges(F: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Undirected edges.

    Returns
    -------
    E : (k, 2) int64, sorted per row (E[:,0] < E[:,1]) and lexicographically
    he_to_edge : (3m,) int64, index into E for each half-edge of :func:`edges_of`.
    """
    he = np.sort(edges_of(F), axis=1)
    key, n = _edge_keys(he)
    u, inv = np.unique(key, return_inverse=True)
    E = np.stack([u // n, u % n], axis=1)
    return E, inv.ravel()


def edge_face_counts(F: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Undirected edges and how many faces use each: ``(E, counts)``."""
    E, inv = unique_edges(F)
    return E, np.bincount(inv, minlength=len(E))


def boundary_edges(F: np.ndarray) -> np.ndarray:
    """Directed boundary half-edges ``(b, 2)``, oriented as in their one face.

    Walking them head-to-tail goes around each hole with the surface on the
    left (counter-clockwise faces give clockwise holes seen from outside).
    """
    he = edges_of(F)
    key, _ = _edge_keys(np.sort(he, axis=1))
    _, inv, counts = np.unique(key, return_inverse=True, return_counts=True)
    return he[counts[inv.ravel()] == 1]


def boundary_loops(F: np.ndarray) -> list[np.ndarray]:
    """Boundary loops as vertex-index arrays, each in half-edge order.

    Raises :class:`MeshError` if a boundary vertex has more than one outgoing
    boundary edge (a non-manifold boundary vertex), since loops are then
    ambiguous.
    """
    be = boundary_edges(F)
    if len(be) == 0:
        return []
    starts = be[:, 0]
    if len(np.unique(starts)) != len(starts):
        u, c = np.unique(starts, return_counts=True)
        raise MeshError(f"non-manifold boundary at vertex {int(u[c > 1][0])}")
    return trace_boundary(be)


def trace_boundary(be: np.ndarray) -> list[np.ndarray]:
    """Loops of directed boundary half-edges ``be (b, 2)`` (each start vertex unique), in half-edge order."""
    nxt = dict(zip(be[:, 0].tolist(), be[:, 1].tolist()))
    loops = []
    seen = set()
    for s in be[:, 0].tolist():
        if s in seen:
            continue
        loop = [s]
        seen.add(s)
        v = nxt[s]
        while v != s:
            if v in seen or v not in nxt:
                raise MeshError(f"boundary does not close at vertex {v}")
            loop.append(v)
            seen.add(v)
            v = nxt[v]
        loops.append(np.array(loop, dtype=np.int64))
    return loops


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


def vertex_normals(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """``(n, 3)`` area-weighted unit vertex normals."""
    n = face_normals(V, F, unit=False)
    vn = np.zeros((len(V), 3))
    for k in range(3):
        np.add.at(vn, F[:, k], n)
    ln = np.linalg.norm(vn, axis=1, keepdims=True)
    return vn / np.where(ln > 0, ln, 1.0)


def euler_characteristic(F: np.ndarray, n_vertices: int | None = None) -> int:
    """``V - E + F`` counting only vertices referenced by faces (unless ``n_vertices``)."""
    F = np.asarray(F)
    nv = len(np.unique(F)) if n_vertices is None else n_vertices
    E, _ = unique_edges(F)
    return int(nv - len(E) + len(F))


def is_edge_manifold(F: np.ndarray) -> bool:
    """Every undirected edge has one or two faces."""
    _, c = edge_face_counts(F)
    return bool(np.all(c <= 2))


def is_consistently_oriented(F: np.ndarray) -> bool:
    """No directed half-edge appears twice (neighbours traverse shared edges oppositely)."""
    he = edges_of(F)
    key, _ = _edge_keys(he)
    return len(np.unique(key)) == len(he)


def connected_components(F: np.ndarray, n_vertices: int) -> tuple[int, np.ndarray]:
    """Vertex connectivity components: ``(count, label per vertex)``.

    Unreferenced vertices are their own components.
    """
    from scipy.sparse.csgraph import connected_components as cc

    E, _ = unique_edges(F) if len(F) else (np.zeros((0, 2), np.int64), None)
    A = sp.coo_matrix((np.ones(len(E)), (E[:, 0], E[:, 1])), shape=(n_vertices, n_vertices))
    return cc(A, directed=False)


def mean_edge_length(V: np.ndarray, F: np.ndarray) -> float:
    E, _ = unique_edges(F)
    if len(E) == 0:
        return 0.0
    return float(np.linalg.norm(V[E[:, 0]] - V[E[:, 1]], axis=1).mean())


def non_manifold_vertices(F: np.ndarray, n_vertices: int) -> np.ndarray:
    """Vertices whose faces form more than one fan (bow-tie / hourglass vertices).

    Corners (face, vertex) around the same vertex are joined when their faces
    share an edge incident to that vertex; a manifold vertex has one group.
    Edges with more than two faces are reported by :func:`edge_face_counts`.
    """
    from scipy.sparse.csgraph import connected_components as cc

    F = np.asarray(F, dtype=np.int64)
    m = len(F)
    if m == 0:
        return np.zeros(0, np.int64)
    he = edges_of(F)  # row r: face r % m, local corner r // m (start vertex), next corner
    face = np.tile(np.arange(m), 3)
    k0 = np.repeat(np.arange(3), m)
    k1 = (k0 + 1) % 3
    key = np.sort(he, axis=1)
    k1d, _ = _edge_keys(key)
    order = np.argsort(k1d, kind="stable")
    ks = k1d[order]
    same = ks[1:] == ks[:-1]
    i, j = order[:-1][same], order[1:][same]  # half-edge pairs on the same undirected edge
    # corner ids: face * 3 + local index
    def corner(r, k):
        return face[r] * 3 + k[r]
    a_i = np.where(he[i, 0] == key[i, 0], corner(i, k0), corner(i, k1))  # corner of the smaller vertex in face i
    a_j = np.where(he[j, 0] == key[j, 0], corner(j, k0), corner(j, k1))
    b_i = np.where(he[i, 0] == key[i, 1], corner(i, k0), corner(i, k1))
    b_j = np.where(he[j, 0] == key[j, 1], corner(j, k0), corner(j, k1))
    rows = np.concatenate([a_i, b_i])
    cols = np.concatenate([a_j, b_j])
    A = sp.coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(3 * m, 3 * m))
    _, lab = cc(A, directed=False)
    cv = F.ravel()  # corner id f*3+k -> vertex F[f,k]
    pk = cv.astype(np.int64) * (3 * m) + lab
    pv = np.unique(pk) // (3 * m)
    fans = np.bincount(pv, minlength=n_vertices)
    return np.flatnonzero(fans > 1)


REQUIREMENTS = ("nonempty", "manifold", "closed", "oriented", "no_degenerate", "single_component")


def validate(mesh: Mesh, require: Iterable[str] = ("nonempty", "manifold"), *, name: str = "mesh",
             degenerate_tol: float = 1e-12) -> Mesh:
    """Check ``mesh`` against ``require`` and raise :class:`MeshError` naming ``name``.

    Requirements: ``nonempty``, ``manifold`` (edges with <= 2 faces and no
    bow-tie vertices), ``closed`` (no boundary edge), ``oriented``,
    ``no_degenerate`` (no triangle with area below ``degenerate_tol`` times
    the squared bounding-box diagonal), ``single_component``.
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
        E, c = edge_face_counts(F)
        if np.any(c > 2):
            e = E[np.argmax(c > 2)]
            raise MeshError(f"{name}: non-manifold edge ({int(e[0])}, {int(e[1])}) shared by {int(c.max())} faces")
        bad = non_manifold_vertices(F, mesh.n_vertices)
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
        n, lab = connected_components(F, mesh.n_vertices)
        if len(np.unique(lab[used])) > 1:
            raise MeshError(f"{name}: the mesh has {len(np.unique(lab[used]))} connected components")
    return mesh
