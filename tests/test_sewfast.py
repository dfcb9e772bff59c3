"""The sewing's fixed cost (issue 12): questions asked once, answers bit for bit those asked again.

* :class:`facelift.surgery.cut.MaskQuery`: the mask's AABB tree built once and each body vertex's
  closest point kept, shared by :func:`~facelift.surgery.cut.body_under_mask` and
  :func:`~facelift.surgery.cut.faces_in_front` (the cut asked libigl three times about the same mask);
* :func:`facelift.surgery.holes.adapt_shores`' ``fill_out`` and :func:`~facelift.surgery.holes.fill_holes`'
  ``known``: the fill guard's last, clean round triangulates the very holes the ``fill`` stage fills, at the
  very positions; the stage takes its patches instead of triangulating them again, and, the guard having
  found none of them folded, does not look for folds again (:func:`~facelift.surgery.holes.guard_patches_hold`).
"""

from __future__ import annotations

import igl
import numpy as np
import pytest

from facelift.surgery import holes
from facelift.surgery.cut import MaskQuery, body_under_mask, faces_in_front


def _grid(nx, ny, x0, x1, y0, y1, z, *, bump=0.0, seed=0):
    xs, ys = np.linspace(x0, x1, nx), np.linspace(y0, y1, ny)
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    Z = np.full(X.shape, z) + bump * np.random.default_rng(seed).standard_normal(X.shape)
    V = np.stack([X.ravel(), Y.ravel(), Z.ravel()], axis=1)
    i = (np.arange(nx - 1)[:, None] * ny + np.arange(ny - 1)[None, :]).ravel()
    F = np.concatenate([np.stack([i, i + ny, i + ny + 1], 1), np.stack([i, i + ny + 1, i + 1], 1)])
    return V, F


@pytest.fixture
def body_and_mask():
    V, F = _grid(31, 17, 0.0, 0.2, 0.0, 0.1, 0.0, bump=0.002, seed=1)  # body, bumpy
    MV, MF = _grid(23, 19, -0.003, 0.12, -0.004, 0.104, 0.004, bump=0.001, seed=2)  # mask 4 mm above, to x = 12 cm
    return V, F, MV, MF


def test_mask_query_answers_as_libigl_whatever_is_asked_together(body_and_mask):
    V, F, MV, MF = body_and_mask
    q = MaskQuery(V, MV, MF)
    rng = np.random.default_rng(3)
    for idx in (rng.choice(len(V), 60, replace=False), np.arange(len(V))[::-1], np.array([5, 5, 7]),
                rng.choice(len(V), 200, replace=True)):
        got = q.closest(idx)
        want = igl.point_mesh_squared_distance(np.ascontiguousarray(V[idx]), MV, MF)
        for g, w in zip(got, want):
            assert np.asarray(g).tobytes() == np.asarray(w).astype(np.asarray(g).dtype).tobytes()
    # answers are kept: a second ask builds nothing and computes nothing new
    assert q._known.all()


def test_mask_query_matches_only_its_own_arrays(body_and_mask):
    V, F, MV, MF = body_and_mask
    q = MaskQuery(V, MV, MF)
    assert q.matches(V, MV, MF) and q.matches(V.copy(), MV.copy(), MF.copy())
    W = V.copy()
    W[3, 2] = np.nextafter(W[3, 2], 1.0)  # one ulp
    assert not q.matches(W, MV, MF)
    assert not q.matches(V, MV, MF[::-1])
    assert not q.matches(V[:-1], MV, MF)


def test_cut_questions_with_a_shared_query_are_those_without(body_and_mask):
    V, F, MV, MF = body_and_mask
    head = np.ones(len(F), bool)
    q = MaskQuery(V, MV, MF)
    for tol in (0.001, 0.006, 0.02):
        assert np.array_equal(body_under_mask(V, F, head, MV, MF, tol, query=q), body_under_mask(V, F, head, MV, MF, tol))
    some = np.zeros(len(F), bool)
    some[::3] = True
    for depth in (-0.01, 0.0, 0.003, 0.005):
        a = faces_in_front(V, F, some, MV, MF, depth=depth, query=q)
        b = faces_in_front(V, F, some, MV, MF, depth=depth)
        assert np.array_equal(a, b)
    assert faces_in_front(V, F, some, MV, MF, depth=-0.01).any()  # the test sees faces in front at all
    # a query of another body is not used (the answer is still the right one)
    W = V + [0.0, 0.0, 0.001]
    assert np.array_equal(body_under_mask(W, F, head, MV, MF, 0.006, query=q), body_under_mask(W, F, head, MV, MF, 0.006))


def _holed_sphere():
    import trimesh

    s = trimesh.creation.icosphere(4)
    V, F = np.asarray(s.vertices, float), np.asarray(s.faces, np.int64)
    c = V[F].mean(axis=1)
    keep = ~((c[:, 2] > 0.8) | (c[:, 0] > 0.85) | ((c[:, 1] < -0.6) & (c[:, 2] < -0.3)))
    return V, F[keep]


def test_fill_holes_takes_known_patches_only_when_they_hold():
    V, F = _holed_sphere()
    _, F2, filled = holes.fill_holes(V, F)
    patches = F2[filled]
    assert len(patches) > 0
    known = {"V": V.copy(), "F": F.copy(), "patches": patches, "weight": "equilateral"}
    V3, F3, filled3 = holes.fill_holes(V, F, known=known)
    assert np.array_equal(F3, F2) and np.array_equal(filled3, filled) and np.array_equal(V3, V)
    # known patches that do not hold for these very arrays and options are not used: a marker shows which
    marker = {**known, "patches": patches[::-1].copy()}
    assert np.array_equal(holes.fill_holes(V, F, known=marker)[1][filled], patches[::-1])  # held: used
    W = V.copy()
    W[0, 0] = np.nextafter(W[0, 0], 2.0)
    for kw in ({"V": W}, {"F": F[::-1].copy()}, {"weight": "liepa"}):
        assert np.array_equal(holes.fill_holes(V, F, known={**marker, **kw})[1][filled], patches)  # not used
    assert np.array_equal(holes.fill_holes(V, F, known=marker, split_above=50)[1][filled],
                          holes.fill_holes(V, F, split_above=50)[1][filled])
    a, b = holes.fill_holes(V, F, known=marker, refine=True), holes.fill_holes(V, F, refine=True)
    assert all(np.array_equal(x, y) for x, y in zip(a, b))  # refined patches: never the guard's


def test_adapt_guard_patches_are_the_fill_stages(demo_result):
    """On the demo the fill guard's last round is clean; its patches are what ``fill`` would triangulate."""
    from facelift.io.case import load_case
    from facelift.surgery import pipeline
    from conftest import DEMO

    seen = []
    orig = holes.fill_holes

    def spy(V, F, **kw):
        if kw.get("known"):
            plain = {k: v for k, v in kw.items() if k != "known"}
            seen.append((orig(V, F, **kw), orig(V, F, **plain)))
        return orig(V, F, **kw)

    mp = pytest.MonkeyPatch()
    mp.setattr(holes, "fill_holes", spy)
    try:
        res = pipeline.run(load_case(DEMO))
    finally:
        mp.undo()
    assert len(seen) == 1  # the fill stage was handed the guard's patches
    (a, b), = seen
    assert all(np.array_equal(x, y) for x, y in zip(a, b))
    # and the fill stage skips the unfolding: it has nothing to flip there
    F_unfolded, flips = holes.unfold_patches(b[0], b[1], b[2])
    assert flips == 0 and np.array_equal(F_unfolded, b[1])
    assert np.array_equal(res.mesh.F, demo_result.mesh.F) and np.array_equal(res.mesh.V, demo_result.mesh.V)


def _three_spheres():
    """A body sphere, a mask sphere through it and another mask sphere through that; some mask faces marked fill."""
    import trimesh

    from facelift.surgery.kinds import FaceKind

    parts, kinds = [], []
    for centre, r, kind in (((0, 0, 0), 1.0, FaceKind.BODY), ((0.9, 0, 0), 0.5, FaceKind.MASK),
                            ((1.25, 0.1, 0.05), 0.3, FaceKind.MASK)):
        s = trimesh.creation.icosphere(3)
        parts.append((np.asarray(s.vertices) * r + centre, np.asarray(s.faces, np.int64)))
        kinds.append(np.full(len(s.faces), int(kind), np.int8))
    V = np.concatenate([p[0] for p in parts])
    offs = np.cumsum([0] + [len(p[0]) for p in parts[:-1]])
    F = np.concatenate([p[1] + o for p, o in zip(parts, offs)])
    kind = np.concatenate(kinds)
    kind[np.flatnonzero(kind == FaceKind.MASK)[::7]] = FaceKind.FILL
    return V, F, kind


def test_one_search_of_the_sewn_faces_serves_untangle_and_repair():
    from facelift.surgery.kinds import FaceKind

    V, F, kind = _three_spheres()
    pairs = holes.sewn_pairs(V, F, kind)
    mask = kind == FaceKind.MASK
    assert mask[pairs].all(axis=1).any() and (~mask[pairs].all(axis=1)).any()  # mask-mask pairs and others
    fixed = np.array([0, 1])
    a = holes.untangle_mask(V, F, kind, fixed, pairs=pairs)
    b = holes.untangle_mask(V, F, kind, fixed)
    assert a[1] > 0 and all(np.array_equal(x, y) for x, y in zip(a, b))
    a = holes.repair_intersections(V, F, kind, pairs=pairs, protect_kinds=(FaceKind.BODY, FaceKind.MASK))
    b = holes.repair_intersections(V, F, kind, protect_kinds=(FaceKind.BODY, FaceKind.MASK))
    assert all(np.array_equal(x, y) for x, y in zip(a[:2], b[:2])) and a[2] == b[2]
    # nothing tangled: the shared search says so as the mask's own would
    untangled = holes.untangle_mask(V, F[~mask], kind[~mask], fixed, pairs=holes.sewn_pairs(V, F[~mask], kind[~mask]))
    assert untangled[1] == 0 and untangled[2] == 0
