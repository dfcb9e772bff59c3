"""The body's nearest-point and normal queries on the faces within reach (issue 12): the same answers as on all faces.

``submesh.faces_reaching_box`` (a superset of the faces with a point in a box) and ``submesh.faces_within_reach``
(the faces that can hold a closest point of given points) let the band pull's signed distances and
``deform.smooth_normals`` build their tree and sums on a few faces of a big body.  They are exact by
construction; these tests hold them to it, on a body with an arm raised beside the head (its hand above the chin
plane, a few centimetres from the face) and on the demo's whole surgery.
"""

from __future__ import annotations

import igl
import numpy as np
import pytest

from facelift.geometry import submesh
from facelift.geometry.submesh import faces_reaching_box, faces_within_reach
from facelift.surgery.deform import smooth_normals
from tests.test_surgery import _person_sdf_mesh


@pytest.fixture(scope="module")
def person():
    """Torso, neck, head (centre z 0.5, radius 0.12) and a raised arm whose hand is beside the head at z ~ 0.7."""
    return _person_sdf_mesh(step=0.02)


def _queries(rng, V, n, spread):
    """Points scattered round the face (in front of the head) and round the raised hand, in and out of the body."""
    face = np.array([0.0, 0.12, 0.5]) + rng.normal(0, spread, (n, 3))
    hand = np.array([0.33, 0.0, 0.64]) + rng.normal(0, spread, (n, 3))
    return np.vstack([face, hand])


def test_faces_reaching_box_keeps_every_face_with_its_centroid_or_a_corner_in_the_box(person):
    V, F = person
    rng = np.random.default_rng(3)
    c = V[F].mean(axis=1)
    for _ in range(20):
        lo = rng.uniform(V.min(0), V.max(0))
        hi = lo + rng.uniform(0.0, 0.3, 3)
        keep = faces_reaching_box(V, F, lo, hi)
        cen = np.all((c >= lo) & (c <= hi), axis=1)
        corner = np.all((V >= lo) & (V <= hi), axis=1)[F].any(axis=1)
        assert not (cen & ~keep).any() and not (corner & ~keep).any()
        # and it drops exactly the faces with all three corners beyond one side
        P = V[F]
        beyond = ((P < lo).all(axis=1) | (P > hi).all(axis=1)).any(axis=1)
        assert np.array_equal(keep, ~beyond)


def test_faces_reaching_box_keeps_a_centroid_on_the_side():
    # three corners just below the side, their centroid computed on it: kept (the box is widened by a rounding)
    V = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    F = np.array([[0, 1, 2]])
    lo = np.array([-1.0, -1.0, np.nextafter(0.0, 1.0)])
    assert faces_reaching_box(V, F, lo, [2.0, 2.0, 1.0]).all()
    assert not faces_reaching_box(V, F, [-1.0, -1.0, 1e-6], [2.0, 2.0, 1.0]).any()


@pytest.mark.parametrize("spread", [0.003, 0.03, 0.12])
def test_closest_points_within_reach_equal_the_whole_body_s(person, spread):
    V, F = person
    P = _queries(np.random.default_rng(int(spread * 1e4)), V, 25, spread)
    keep = faces_within_reach(V, F, P)
    assert keep.any()
    if spread < 0.01:  # round the face and the hand only: most of the body is left out
        assert keep.sum() < 0.5 * len(F)
    ids = np.flatnonzero(keep)
    d_all, _, C_all = igl.point_mesh_squared_distance(P, V, F)
    d_cut, _, C_cut = igl.point_mesh_squared_distance(P, V, F[ids])
    # the same distances; the closest point the same but where two faces tie at the edge they share (libigl's
    # tree, another on fewer faces, may take the other face: the point on that edge rounded in its frame)
    assert np.array_equal(d_all, d_cut) and np.abs(C_all - C_cut).max() <= 1e-15
    s_all = igl.signed_distance(P, V, F, sign_type=igl.SIGNED_DISTANCE_TYPE_PSEUDONORMAL)[0]
    s_cut = igl.signed_distance(P, V, F[ids], sign_type=igl.SIGNED_DISTANCE_TYPE_PSEUDONORMAL)[0]
    assert np.array_equal(s_all, s_cut)
    assert (s_all < 0).any() and (s_all > 0).any() or spread > 0.1  # points inside and outside the body


def test_faces_within_reach_respects_a_face_mask_and_samples_a_big_vertex_set(person, monkeypatch):
    V, F = person
    head = V[F].mean(axis=1)[:, 2] > 0.42  # the head and the raised hand above the chin plane
    P = _queries(np.random.default_rng(5), V, 10, 0.01)
    monkeypatch.setattr(submesh, "REACH_SAMPLE", 16)  # the two-step bound (a sample first) on this small body
    keep = faces_within_reach(V, F, P, faces=head)
    assert not (keep & ~head).any()
    ids = np.flatnonzero(head)
    d_all, _, C_all = igl.point_mesh_squared_distance(P, V, F[ids])
    kid = np.flatnonzero(keep)
    d_cut, _, C_cut = igl.point_mesh_squared_distance(P, V, F[kid])
    assert np.array_equal(d_all, d_cut) and np.abs(C_all - C_cut).max() <= 1e-15


def test_smooth_normals_equal_the_whole_body_centroid_filter(person):
    V, F = person
    Q = _queries(np.random.default_rng(11), V, 30, 0.01)
    N, coh = smooth_normals(V, F, Q, radius=0.03)
    # the formula before the prefilter: every face's centroid tested against the box
    from facelift.surgery.neighbours import radius_sums

    c = V[F].mean(axis=1)
    G = F[np.all((c >= Q.min(axis=0) - 0.03) & (c <= Q.max(axis=0) + 0.03), axis=1)]
    An = 0.5 * np.cross(V[G[:, 1]] - V[G[:, 0]], V[G[:, 2]] - V[G[:, 0]])
    St = radius_sums(Q, V[G].mean(axis=1), np.column_stack([An, np.linalg.norm(An, axis=1)]), 0.03)
    m = np.linalg.norm(St[:, :3], axis=1)
    assert np.array_equal(N, St[:, :3] / np.maximum(m, 1e-300)[:, None])
    assert np.array_equal(coh, np.where(St[:, 3] > 0, m / np.maximum(St[:, 3], 1e-300), 0.0))


def test_the_surgery_with_the_reach_gives_the_whole_body_queries_result(demo_result, monkeypatch):
    """The demo's surgery with every query on all its faces (no reach) gives the default run's result array for array."""
    from facelift.surgery import deform as deform_mod
    from facelift.surgery import pipeline

    monkeypatch.setattr(submesh, "faces_within_reach", lambda V, F, P, faces=None: np.ones(len(F), bool)
                        if faces is None else np.asarray(faces, bool).copy())
    monkeypatch.setattr(deform_mod, "faces_reaching_box", lambda V, F, lo, hi: np.ones(len(F), bool))
    whole = pipeline.run(demo_result.case)
    assert np.array_equal(whole.mesh.V, demo_result.mesh.V) and np.array_equal(whole.mesh.F, demo_result.mesh.F)
    assert np.array_equal(whole.face_kind, demo_result.face_kind)
    assert whole.landmarks == demo_result.landmarks
