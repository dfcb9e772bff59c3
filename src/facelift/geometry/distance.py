"""Closest points and signed distances to a triangle mesh, with less of the mesh's set-up each time (issue 12).

``igl.point_mesh_squared_distance`` builds libigl's AABB tree on every call: for a dozen points most of its time
(on the demo's head, 21k faces: 0.018 s of 0.018).  The surgery asks the same mesh several times: the external
CPs snapped onto the refined head (paper III-B, "the closest point in the original mesh", :func:`facelift.
surgery.cut.snap_external`) in the re-read's first pass and again in the final pass.  :class:`MeshDistance`
builds the tree (``igl.AABB``) once; :meth:`MeshDistance.closest`
is ``igl.point_mesh_squared_distance`` bit for bit (the same tree code, the same search).

:func:`mesh_distance` keeps the last :data:`MEMO_SIZE` meshes' trees, keyed by a digest of the arrays' bytes,
shapes and dtypes: a mesh with other bytes is another key, so a stale tree is never used.

:func:`signed_distance` is ``igl.signed_distance`` (pseudonormal sign) on the faces that can hold the points'
closest points (:func:`near_faces`): the whole hull's answers for a few hundred points near the face, from 5-7 %
of its faces (the CPs' placement, :func:`facelift.surgery.triangulate.place_cps`).  (Not for the mask's thousands
of points on the head's faces: there the near faces are most of them.)
"""

from __future__ import annotations

import hashlib
import threading
from collections import OrderedDict

import igl
import numpy as np
from scipy.spatial import cKDTree

__all__ = ["MeshDistance", "mesh_distance", "mesh_digest", "near_faces", "MEMO_SIZE", "MEMO_MAX_FACES", "NEAR_SAMPLES"]

#: how many meshes' trees :func:`mesh_distance` keeps
MEMO_SIZE = 4

#: a mesh with more faces than this is not kept (its tree is built and dropped: memory, not time, at that size)
MEMO_MAX_FACES = 1_000_000

_MEMO: OrderedDict = OrderedDict()
_LOCK = threading.Lock()  # (the input's checks run in a thread beside the stages)


def mesh_digest(V, F) -> bytes:
    """A digest of the bytes, dtypes and shapes of ``V`` (float64) and ``F`` (int64)."""
    h = hashlib.blake2b(digest_size=20)
    for a in (np.ascontiguousarray(V, dtype=np.float64), np.ascontiguousarray(F, dtype=np.int64)):
        h.update(repr(a.shape).encode())
        h.update(memoryview(a).cast("B"))
    return h.digest()


class MeshDistance:
    """One triangle mesh ``(V, F)`` (copied, read-only) and its AABB tree, built once."""

    def __init__(self, V, F):
        self.V = np.array(V, dtype=np.float64, order="C", copy=True)  # (the caller's arrays stay writable)
        self.F = np.array(F, dtype=np.int64, order="C", copy=True)
        self.V.setflags(write=False)
        self.F.setflags(write=False)
        self._tree = igl.AABB()
        self._tree.init(self.V, self.F)

    def closest(self, points):
        """``(sqr_d (k,), face (k,), C (k, 3))``: ``igl.point_mesh_squared_distance(points, V, F)``."""
        P = np.ascontiguousarray(np.reshape(points, (-1, 3)), dtype=np.float64)
        if len(P) == 0:
            return np.zeros(0), np.zeros(0, np.int64), np.zeros((0, 3))
        sqr, I, C = self._tree.squared_distance(self.V, self.F, P)
        return np.asarray(sqr), np.asarray(I, np.int64), np.reshape(C, (-1, 3))


def mesh_distance(V, F) -> MeshDistance:
    """The :class:`MeshDistance` of ``(V, F)``, built once per mesh (the last :data:`MEMO_SIZE` meshes, by digest)."""
    if len(F) > MEMO_MAX_FACES:
        return MeshDistance(V, F)
    key = mesh_digest(V, F)
    with _LOCK:
        got = _MEMO.get(key)
        if got is not None:
            _MEMO.move_to_end(key)
            return got
    got = MeshDistance(V, F)  # (built outside the lock: two threads may build the same tree once each)
    with _LOCK:
        _MEMO[key] = got
        while len(_MEMO) > MEMO_SIZE:
            _MEMO.popitem(last=False)
    return got


#: :func:`near_faces` samples every k-th face's first vertex for its distance bounds, k = faces // this
NEAR_SAMPLES = 2048

#: :func:`signed_distance` asks the faces :func:`near_faces` keeps if they are at most this share of the mesh's
NEAR_MAX_SHARE = 0.5


def near_faces(V, F, Q) -> np.ndarray:
    """(m,) bool: the faces of ``(V, F)`` that can hold the closest point of any of ``Q`` (k, 3), and their
    vertices' other faces.

    Each point's distance to the mesh is at most its distance ``r`` to any vertex of a face (a sample of
    them, :data:`NEAR_SAMPLES`); a face holding a closest point lies within ``r`` of its point, so its
    bounding box meets the points' boxes widened by ``r`` (their union: one box).  The faces round those
    faces' vertices are added: a vertex's and an edge's pseudonormals (the sign's, Baerentzen & Aanaes 2005)
    are then summed over the same faces, in the same order, as on the whole mesh.
    """
    if len(F) == 0 or len(Q) == 0:
        return np.zeros(len(F), bool)
    sample = V[F[:: max(1, len(F) // NEAR_SAMPLES), 0]]
    r = cKDTree(sample).query(Q)[0] * (1.0 + 1e-9) + 1e-12
    lo, hi = (Q - r[:, None]).min(axis=0), (Q + r[:, None]).max(axis=0)
    # a face's box misses the box where all three of its vertices lie beyond one of its six sides: one bit a side
    side = ((V < lo) * np.array([1, 2, 4], np.uint8) + (V > hi) * np.array([8, 16, 32], np.uint8)).sum(axis=1, dtype=np.uint8)
    near = (side[F[:, 0]] & side[F[:, 1]] & side[F[:, 2]]) == 0
    mark = np.zeros(len(V), bool)
    mark[F[near]] = True
    return mark[F].any(axis=1)


def signed_distance(points, V, F):
    """``(S (k,), face (k,), C (k, 3), N (k, 3))``: ``igl.signed_distance(points, V, F, PSEUDONORMAL)`` on the faces
    near the points (:func:`near_faces`, when they are at most :data:`NEAR_MAX_SHARE` of them; ``face`` indexes ``F``).

    libigl builds its tree and the pseudonormals of every face it is given: for a few hundred points near the
    face on a whole body most of its time (t101, 693 points, 84k faces: 0.12 s).  On the near faces: the same
    distances and signs (the minimum over faces that hold every closest point; the pseudonormals of their
    vertices and edges over the same faces in the same order), and the same closest points, faces and
    normals but where a point is equally near two faces (at a shared edge or vertex: which face libigl's
    tree reports depends on the tree, and its closest point may then differ in the last bit, 1e-18 m).
    """
    Q = np.ascontiguousarray(np.reshape(points, (-1, 3)), dtype=np.float64)
    V = np.ascontiguousarray(V, dtype=np.float64)
    F = np.ascontiguousarray(F, dtype=np.int64)
    idx = None
    if len(Q) and len(F):
        near = near_faces(V, F, Q)
        if near.sum() <= NEAR_MAX_SHARE * len(F):
            idx = np.flatnonzero(near)
            F = np.ascontiguousarray(F[idx])
    S, I, C, N = igl.signed_distance(Q, V, F, sign_type=igl.SIGNED_DISTANCE_TYPE_PSEUDONORMAL)
    I = np.asarray(I, np.int64)
    return S, (idx[I] if idx is not None else I), np.reshape(C, (-1, 3)), np.reshape(N, (-1, 3))
