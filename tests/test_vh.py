"""Visual hull: studio ring, silhouette distances, carving, marching cubes mesh."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from facelift.errors import MeshError
from facelift.geometry.mesh import Mesh, validate
from facelift.viz.render import silhouette
from facelift.capture.vh import (_check_closed_manifold, carve, signed_silhouette_distance, studio_ring,
                         surface_distance, visual_hull)


@pytest.fixture(scope="module")
def ball():
    m = trimesh.creation.icosphere(subdivisions=4, radius=0.3)
    return np.asarray(m.vertices) + [0.1, -0.05, 1.0], np.asarray(m.faces, dtype=np.int64)


@pytest.fixture(scope="module")
def ring():
    return studio_ring(12)


def _winding(mesh: Mesh, P: np.ndarray) -> np.ndarray:
    import igl

    return igl.winding_number(mesh.V, mesh.F, P)


def test_studio_ring_geometry(ring):
    assert len(ring) == 12
    assert [c.name for c in ring] == [f"ring_{i:02d}" for i in range(12)]
    heights = sorted({round(float(c.center[2]), 6) for c in ring})
    assert heights == [0.6, 1.4, 2.3]
    for c in ring:
        assert np.hypot(*c.center[:2]) == pytest.approx(3.0)
        assert np.allclose(c.project(np.array([[0.0, 0.0, 1.0]])), [(c.width - 1) / 2, (c.height - 1) / 2])
        assert c.K[0, 0] == c.K[1, 1] == ring[0].K[0, 0]
    # the default capture volume (radius 0.9 m, 2.2 m tall, on the floor) is inside every image
    t = np.linspace(0, 2 * np.pi, 36)
    pts = np.concatenate([np.stack([0.9 * np.cos(t), 0.9 * np.sin(t), np.full_like(t, h)], 1) for h in (0.0, 2.2)])
    for c in ring:
        assert c.in_image(c.project(pts)).all()
    # and the focal length is the largest that does it (some point within 3 % of an edge)
    margin = min(min(np.min(uv), c.width - np.max(c.project(pts)[:, 0]), c.height - np.max(c.project(pts)[:, 1]))
                 for c in ring for uv in [c.project(pts)])
    assert margin < 0.03 * ring[0].height
    with pytest.raises(ValueError):
        studio_ring(8, radius=0.5)  # cameras inside the volume


def test_signed_silhouette_distance_of_disk():
    h, w = 101, 121
    jj, ii = np.mgrid[0:h, 0:w]
    sil = (ii - 60) ** 2 + (jj - 50) ** 2 <= 30 ** 2
    sd = signed_silhouette_distance(sil)
    assert sd.dtype == np.float32
    assert sd[50, 60] == pytest.approx(30.5, abs=1.0)  # centre: the radius
    assert sd[50, 60 + 40] == pytest.approx(-9.5, abs=1.0)  # 10 px outside
    assert np.all(sd[sil] > 0) and np.all(sd[~sil] < 0)


def test_carve_keeps_the_object(ball, ring):
    V, F = ball
    sils = [silhouette(V, F, c) for c in ring]
    lo, hi = V.min(0) - 0.1, V.max(0) + 0.1
    g = carve(ring, sils, np.stack([lo, hi]), 0.02)
    assert g.sdf.dtype == np.float32 and g.voxel == 0.02
    idx = np.argwhere(np.ones(g.shape, bool))
    P = g.origin + g.voxel * idx
    r = np.linalg.norm(P - [0.1, -0.05, 1.0], axis=1)
    D = g.sdf.reshape(-1)
    # inside the ball: inside every cone; far outside: carved away
    assert np.all(D[r < 0.29] > 0)
    assert np.all(D[r > 0.45] < 0)
    # clipped to three voxels
    assert D.max() == pytest.approx(0.06) and D.min() == pytest.approx(-0.06)
    with pytest.raises(ValueError):
        carve(ring, sils[:3], np.stack([lo, hi]), 0.02)


def test_visual_hull_of_ball(ball, ring):
    V, F = ball
    vox = 0.01
    vh = visual_hull(V, F, ring, voxel=vox)
    validate(vh, require=("nonempty", "manifold", "closed", "oriented", "single_component"), name="vh")
    # contains the true surface: every vertex inside or within one voxel
    w = _winding(vh, V)
    d = surface_distance(V, vh)
    assert np.all((w > 0.5) | (d < vox))
    # outward orientation: positive volume, close to the ball's
    vol = vh.to_trimesh().volume
    assert 4 / 3 * np.pi * 0.3 ** 3 < vol < 1.25 * 4 / 3 * np.pi * 0.3 ** 3
    # a visual hull of a convex object is close to it (cone intersections only)
    d2 = surface_distance(vh.V, Mesh(V, F))
    assert d2.mean() < 0.6 * vox * 1.5 and d2.max() < 3 * vox
    # triangles about the voxel size
    e = np.linalg.norm(vh.V[vh.F[:, 0]] - vh.V[vh.F[:, 1]], axis=1)
    assert 0.3 * vox < np.median(e) < 1.2 * vox


def test_visual_hull_keeps_largest_component(ball, ring):
    V, F = ball
    small = trimesh.creation.icosphere(subdivisions=2, radius=0.05)
    V2 = np.concatenate([V, np.asarray(small.vertices) + [0.6, 0.5, 1.9]])
    F2 = np.concatenate([F, np.asarray(small.faces) + len(V)])
    vh = visual_hull(V2, F2, ring, voxel=0.02)
    validate(vh, require=("closed", "single_component"))
    assert vh.V[:, 2].max() < 1.4  # the small ball is gone


def test_visual_hull_uses_given_silhouettes(ball, ring):
    V, F = ball
    sils = [silhouette(V, F, c) for c in ring]
    a = visual_hull(V, F, ring, voxel=0.02, silhouettes=sils)
    b = visual_hull(V, F, ring, voxel=0.02)
    assert np.array_equal(a.F, b.F) and np.array_equal(a.V, b.V)
    c = visual_hull(V, F, ring, voxel=0.02, smooth_iterations=0, offset=0.0)
    assert not np.array_equal(a.V, c.V)


def test_empty_hull_raises(ball, ring):
    V, F = ball
    sils = [np.zeros((c.height, c.width), bool) for c in ring]
    with pytest.raises(MeshError, match="no grid point"):
        visual_hull(V, F, ring, voxel=0.05, silhouettes=sils)


def test_closed_manifold_check():
    tet = np.array([[0, 2, 1], [0, 1, 3], [1, 2, 3], [0, 3, 2]])
    _check_closed_manifold(tet, 4, "tet")
    with pytest.raises(MeshError, match="has 1 faces"):
        _check_closed_manifold(tet[:3], 4, "open")
    flipped = tet.copy()
    flipped[0] = flipped[0, ::-1]
    with pytest.raises(MeshError, match="oriented"):
        _check_closed_manifold(flipped, 4, "flip")
    bowtie = np.concatenate([tet, tet + 3])  # two tetrahedra sharing vertex 3
    with pytest.raises(MeshError, match="non-manifold vertex 3"):
        _check_closed_manifold(bowtie, 7, "bowtie")
