"""Closest points on one triangle mesh from an AABB tree built once per mesh (issue 12).

``igl.point_mesh_squared_distance`` builds libigl's AABB tree on every call: for a dozen points most of its time
(on the demo's head, 21k faces: 0.018 s of 0.018).  The surgery asks the same mesh several times: the external
CPs snapped onto the refined head (paper III-B, "the closest point in the original mesh", :func:`facelift.
surgery.cut.snap_external`) in the re-read's first pass and again in the final pass, and the CPs the cut looks
for on the same head.  :class:`MeshDistance` builds the tree (``igl.AABB``) once; :meth:`MeshDistance.closest`
is ``igl.point_mesh_squared_distance`` bit for bit (the same tree code, the same search).

:func:`mesh_distance` keeps the last :data:`MEMO_SIZE` meshes' trees, keyed by a digest of the arrays' bytes,
shapes and dtypes: a mesh with other bytes is another key, so a stale tree is never used.
"""

from __future__ import annotations

import hashlib
import threading
from collections import OrderedDict

import igl
import numpy as np

__all__ = ["MeshDistance", "mesh_distance", "mesh_digest", "MEMO_SIZE", "MEMO_MAX_FACES"]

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
