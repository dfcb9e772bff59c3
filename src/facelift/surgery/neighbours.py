"""The point pairs within a radius, as a k-d tree's ball query gives them, from a uniform grid (compiled).

``radius_pairs(P, A, r)`` is ``scipy.spatial.cKDTree(A).query_ball_point(P, r)``
flattened: the pairs ``(i, j)`` with ``|P_i - A_j| <= r``, ``i`` ascending and,
for each ``i``, ``j`` ascending (the tree's multi-point answer is sorted), the
same test on the same numbers (the squared distance summed in the tree's
order, ``((dx^2 + dy^2) + dz^2) <= r * r``), so a sum over each point's
neighbours in that order (:func:`facelift.surgery.deform.local_looseness`'s
kernel, :func:`facelift.surgery.deform.smooth_normals`' mean) is the same bit
for bit.  A grid of cells of half the radius (Bentley, Stanat and Williams
1977, "The complexity of finding fixed-radius near neighbors") is scanned only
in the rows and x ranges within reach of each point, without the tree's Python
lists; :func:`radius_sums` adds each point's rows of a field over its pairs in
that order without holding the pairs (scipy's CSR product's arithmetic).  On
the neck band's queries (``benchmarks/results/speed.md``, ninth pass): the
demo's 365k pairs 0.045 -> 0.021 s; at 1.14M triangles ``smooth_normals``' 7M
pairs 2.1 -> 0.3 s and no 0.4 GB of index arrays.  The tree's test is
``d <= r * r`` on the squared distance; a pair within a rounding of the radius
could in principle fall on the other side in the tree's own bound arithmetic
(its nodes wholly within reach are taken unchecked): not seen on any capture.
"""

from __future__ import annotations

import numba as nb
import numpy as np
from scipy.spatial import cKDTree

__all__ = ["CELLS_PER_RADIUS", "MAX_CELLS", "radius_pairs", "radius_sums"]

#: above this many grid cells (a radius tiny against the points' extent) the k-d tree answers instead
MAX_CELLS = 4_000_000
#: the grid's cells per radius: finer cells scan fewer points beyond the radius (2: about 2x fewer than 1)
CELLS_PER_RADIUS = 2.0


@nb.njit(cache=True, nogil=True, inline="always")
def _rows(p0, p1, p2, r, lo, cell, dims, rows):  # pragma: no cover - compiled
    # the point's grid rows within r (+ a margin) as (first q-run cell, last) into rows (m, 2): their count.
    # A conservative choice (the distance test decides): a point's cell is floor((a - lo) / cell), monotone in a
    nx, ny, nz = dims[0], dims[1], dims[2]
    eps = 1e-7 * cell
    reach = r + eps
    r2 = r * r
    m = 0
    z0 = max(np.int64(np.floor(min(max((p2 - reach - lo[2]) / cell, -2.0), nz + 1.0))), 0)
    z1 = min(np.int64(np.floor(min(max((p2 + reach - lo[2]) / cell, -2.0), nz + 1.0))), nz - 1)
    y0 = max(np.int64(np.floor(min(max((p1 - reach - lo[1]) / cell, -2.0), ny + 1.0))), 0)
    y1 = min(np.int64(np.floor(min(max((p1 + reach - lo[1]) / cell, -2.0), ny + 1.0))), ny - 1)
    for cz in range(z0, z1 + 1):
        bz0 = lo[2] + cz * cell
        dz = max(max(bz0 - p2, p2 - (bz0 + cell), 0.0) - eps, 0.0)
        for cy in range(y0, y1 + 1):
            by0 = lo[1] + cy * cell
            dy = max(max(by0 - p1, p1 - (by0 + cell), 0.0) - eps, 0.0)
            rest = r2 - dy * dy - dz * dz
            if rest < 0.0:
                continue
            w = np.sqrt(rest) + eps
            x0 = max(np.int64(np.floor(min(max((p0 - w - lo[0]) / cell, -2.0), nx + 1.0))), 0)
            x1 = min(np.int64(np.floor(min(max((p0 + w - lo[0]) / cell, -2.0), nx + 1.0))), nx - 1)
            if x0 > x1:
                continue
            row = nx * (cy + ny * cz)
            rows[m, 0] = row + x0
            rows[m, 1] = row + x1 + 1
            m += 1
    return m


@nb.njit(cache=True, nogil=True, inline="always")
def _within(As, q, p0, p1, p2, r2):  # pragma: no cover - compiled
    # the pair test of both kernels: the squared distance summed in the k-d tree's order, <= r * r
    d0 = As[q, 0] - p0
    d1 = As[q, 1] - p1
    d2 = As[q, 2] - p2
    s = 0.0 + d0 * d0
    s = s + d1 * d1
    s = s + d2 * d2
    return s <= r2


#: runs up to this long are insertion-sorted by :func:`_sort_ints`, longer ones radix-sorted
SHORT_RUN = 32


@nb.njit(cache=True, nogil=True, inline="always")
def _sort_ints(J, a, b, tmp, hist):  # pragma: no cover - compiled
    # J[a:b] (non-negative ints) sorted ascending in place: insertion sort when short, else a least-significant-
    # digit radix sort on 8-bit digits (Knuth, TAOCP 3, 5.2.5), tmp (>= b - a) and hist (257,) its buffers.
    # Integers: any correct sort gives the same array (numpy's sort did it before, 2x slower at 1.14M triangles)
    n = b - a
    if n <= SHORT_RUN:
        for x in range(a + 1, b):
            v = J[x]
            y = x - 1
            while y >= a and J[y] > v:
                J[y + 1] = J[y]
                y -= 1
            J[y + 1] = v
        return
    mx = 0
    for x in range(a, b):
        if J[x] > mx:
            mx = J[x]
    shift = 0
    in_j = True  # where the keys are now: J[a:b] or tmp[:n]
    while (mx >> shift) > 0:
        for h in range(257):
            hist[h] = 0
        if in_j:
            for x in range(a, b):
                hist[((J[x] >> shift) & 255) + 1] += 1
        else:
            for x in range(n):
                hist[((tmp[x] >> shift) & 255) + 1] += 1
        for h in range(256):
            hist[h + 1] += hist[h]
        if in_j:
            for x in range(a, b):
                d = (J[x] >> shift) & 255
                tmp[hist[d]] = J[x]
                hist[d] += 1
        else:
            for x in range(n):
                d = (tmp[x] >> shift) & 255
                J[a + hist[d]] = tmp[x]
                hist[d] += 1
        in_j = not in_j
        shift += 8
    if not in_j:
        for x in range(n):
            J[a + x] = tmp[x]


@nb.njit(cache=True, nogil=True)
def _sort_run_kernel(J, a, b):  # pragma: no cover - compiled
    # _sort_ints on its own (its test): J[a:b] sorted in place
    _sort_ints(J, a, b, np.empty(max(b - a, 1), np.int64), np.empty(257, np.int64))


@nb.njit(cache=True, nogil=True)
def _count_kernel(P, As, r, lo, cell, dims, start, cnt, rows):  # pragma: no cover - compiled
    # each point's pairs counted (the test: the squared distance summed in the k-d tree's order, <= r * r)
    r2 = r * r
    for i in range(P.shape[0]):
        p0, p1, p2 = P[i, 0], P[i, 1], P[i, 2]
        m = _rows(p0, p1, p2, r, lo, cell, dims, rows)
        k = 0
        for t in range(m):
            for q in range(start[rows[t, 0]], start[rows[t, 1]]):
                if _within(As, q, p0, p1, p2, r2):
                    k += 1
        cnt[i] = k


@nb.njit(cache=True, nogil=True)
def _fill_kernel(P, As, r, lo, cell, dims, start, items, cnt, J, X, out, rows):  # pragma: no cover - compiled
    # each point's pairs (the same test) sorted: X empty: written at J[offset:] (J: cnt.sum()); else
    # out[i] = the sum of X's rows over them in ascending order from 0 (a CSR product's), J a buffer of max(cnt)
    r2 = r * r
    sums = X.shape[0] > 0
    off = 0
    d = X.shape[1]
    most = 1  # max(cnt.max(), 1) as a loop: a kernel without numpy's reductions loads without numba.np.arraymath
    for i in range(cnt.shape[0]):  # (and its linalg: 0.06-0.1 s of a run's CPU, issue 12)
        most = max(most, cnt[i])
    tmp = np.empty(most, np.int64)
    hist = np.empty(257, np.int64)
    for i in range(P.shape[0]):
        p0, p1, p2 = P[i, 0], P[i, 1], P[i, 2]
        m = _rows(p0, p1, p2, r, lo, cell, dims, rows)
        k = off
        for t in range(m):
            for q in range(start[rows[t, 0]], start[rows[t, 1]]):
                if _within(As, q, p0, p1, p2, r2):
                    J[k] = items[q]
                    k += 1
        if k - off > 1:
            _sort_ints(J, off, k, tmp, hist)
        if sums:  # each column summed in ascending J from 0 (out is zeros): one pass over the row's pairs
            for u in range(k):
                j = J[u]
                for c in range(d):
                    out[i, c] += 1.0 * X[j, c]
        else:
            off = k


def _row_buffer():
    """The kernels' buffer of grid rows: at most ``(2 ceil(CELLS_PER_RADIUS) + 3)^2`` rows round a point."""
    return np.empty((int((2 * np.ceil(CELLS_PER_RADIUS) + 3) ** 2), 2), np.int64)


def _grid(P, A, r):
    """``(P, A, lo, cell, dims, start, items, As)`` for :func:`_pairs_kernel`, or None: the tree answers
    (no point, no radius, not finite, or more than :data:`MAX_CELLS` cells)."""
    P = np.ascontiguousarray(np.reshape(np.asarray(P, dtype=np.float64), (-1, 3)))
    A = np.ascontiguousarray(np.reshape(np.asarray(A, dtype=np.float64), (-1, 3)))
    cell = float(r) / CELLS_PER_RADIUS
    if len(P) == 0 or len(A) == 0 or not cell > 0 or not (np.isfinite(P).all() and np.isfinite(A).all()):
        return None
    lo, hi = A.min(axis=0), A.max(axis=0)
    dims = np.floor((hi - lo) / cell).astype(np.int64) + 1
    if float(np.prod(dims.astype(np.float64))) > MAX_CELLS:
        return None
    ijk = np.minimum(np.floor((A - lo) / cell).astype(np.int64), dims - 1)
    key = ijk[:, 0] + dims[0] * (ijk[:, 1] + dims[1] * ijk[:, 2])
    items = np.argsort(key, kind="stable").astype(np.int64)  # each cell's points in ascending order
    start = np.zeros(int(np.prod(dims)) + 1, np.int64)
    np.cumsum(np.bincount(key, minlength=int(np.prod(dims))), out=start[1:])
    return P, A, lo, cell, dims, start, items, np.ascontiguousarray(A[items])


def _tree_pairs(P, A, r):
    import itertools

    P = np.reshape(np.asarray(P, dtype=np.float64), (-1, 3))
    A = np.reshape(np.asarray(A, dtype=np.float64), (-1, 3))
    if len(P) == 0 or len(A) == 0 or not float(r) >= 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    near = cKDTree(A).query_ball_point(P, r)
    cnt = np.fromiter(map(len, near), dtype=np.int64, count=len(P))
    j = np.fromiter(itertools.chain.from_iterable(near), dtype=np.int64, count=int(cnt.sum()))
    return np.repeat(np.arange(len(P)), cnt), j


def radius_pairs(P, A, r):
    """``(i, j)`` int64: the pairs with ``|P_i - A_j| <= r``, in ``cKDTree(A).query_ball_point(P, r)``'s order.

    Parameters
    ----------
    P : (n, 3) float, the query points; A : (k, 3) float, the points searched
    r : float, >= 0, the radius (units of ``P``)

    Returns
    -------
    i : (p,) int64, ascending; j : (p,) int64, ascending within each ``i``
    """
    g = _grid(P, A, r)
    if g is None:
        return _tree_pairs(P, A, r)
    P, A, lo, cell, dims, start, items, As = g
    cnt = np.zeros(len(P), np.int64)
    _count_kernel(P, As, float(r), lo, cell, dims, start, cnt, _row_buffer())
    j = np.empty(int(cnt.sum()), np.int64)
    _fill_kernel(P, As, float(r), lo, cell, dims, start, items, cnt, j, np.zeros((0, 0)), np.zeros((0, 0)), _row_buffer())
    return np.repeat(np.arange(len(P)), cnt), j


def radius_sums(P, A, X, r):
    """``(n, d)``: for each ``P_i`` the sum of ``X``'s rows ``j`` with ``|P_i - A_j| <= r``.

    Bit for bit ``W @ X`` with ``W`` the CSR matrix of ones of :func:`radius_pairs` (scipy's product adds
    each row's terms in its column order, from 0), without the pairs held in memory: at 1.14M triangles
    the neck band's normals had 7M of them (:func:`facelift.surgery.deform.smooth_normals`).
    """
    X = np.ascontiguousarray(np.asarray(X, dtype=np.float64))
    X2 = X.reshape(len(X), -1)
    out = np.zeros((len(np.reshape(P, (-1, 3))), X2.shape[1]))
    g = _grid(P, A, r)
    if g is None:
        i, j = _tree_pairs(P, A, r)
        import scipy.sparse as sp

        indptr = np.concatenate([[0], np.cumsum(np.bincount(i, minlength=len(out)))])
        out = sp.csr_matrix((np.ones(len(j)), j, indptr), shape=(len(out), len(X2))) @ X2
        return np.asarray(out).reshape((len(out),) + X.shape[1:])
    P, A, lo, cell, dims, start, items, As = g
    cnt = np.zeros(len(P), np.int64)
    _count_kernel(P, As, float(r), lo, cell, dims, start, cnt, _row_buffer())
    if len(X2) and X2.shape[1]:
        _fill_kernel(P, As, float(r), lo, cell, dims, start, items, cnt, np.empty(max(int(cnt.max()), 1), np.int64),
                     X2, out, _row_buffer())
    return out.reshape((len(out),) + X.shape[1:])
