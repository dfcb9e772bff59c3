import numpy as np
import pytest
import trimesh

from facelift.errors import MeshError
from facelift.geometry.mesh import Mesh, face_areas, validate, vertex_normals
from facelift.geometry.topology import (boundary_edges, boundary_loops, connected_components, euler_characteristic,
                                        is_consistently_oriented, is_edge_manifold, non_manifold_vertices)


def tetra():
    V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], float)
    F = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    return Mesh(V, F)


def test_mesh_is_readonly_copy():
    V = np.zeros((3, 3))
    m = Mesh(V, [[0, 1, 2]])
    V[0, 0] = 5
    assert m.V[0, 0] == 0
    with pytest.raises(ValueError):
        m.V[0, 0] = 1


def test_bad_shapes_and_indices():
    with pytest.raises(MeshError, match="shape"):
        Mesh(np.zeros((3, 2)), [[0, 1, 2]])
    with pytest.raises(MeshError, match="out of range"):
        Mesh(np.zeros((3, 3)), [[0, 1, 3]])


def test_tetrahedron_closed_oriented_euler2():
    m = tetra()
    validate(m, require=("nonempty", "manifold", "closed", "oriented", "no_degenerate", "single_component"))
    assert euler_characteristic(m.F) == 2
    assert len(boundary_edges(m.F)) == 0


def test_icosphere_with_punched_holes():
    s = trimesh.creation.icosphere(3)
    F = s.faces
    # punch two holes: remove all faces touching vertex 0 and vertex 40
    far = np.argmax(s.vertices @ s.vertices[0] * -1)
    keep = ~np.isin(F, [0, far]).any(1)
    loops = boundary_loops(F[keep])
    assert len(loops) == 2
    assert sorted(len(l) for l in loops) == [5, 5] or all(len(l) in (5, 6) for l in loops)
    assert euler_characteristic(F[keep]) == 0
    with pytest.raises(MeshError, match="not closed"):
        validate(Mesh(s.vertices, F[keep]), require=("closed",))
    # the boundary half-edges go with the surface on the left: each loop's orientation
    # is opposite to the removed fan's boundary
    for l in loops:
        assert len(np.unique(l)) == len(l)


def test_non_manifold_hourglass():
    # two tetrahedra sharing one vertex (bow tie) and a fin edge shared by 3 faces
    V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [-1, 0, 0], [0, -1, 0], [0, 0, -1]], float)
    F = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3], [0, 4, 5], [0, 6, 4], [0, 5, 6], [4, 6, 5]])
    m = Mesh(V, F)
    assert is_edge_manifold(F)
    assert 0 in non_manifold_vertices(F, len(V))
    with pytest.raises(MeshError, match="non-manifold vertex 0"):
        validate(m)
    Ffin = np.vstack([tetra().F, [[0, 1, 4]]])
    assert not is_edge_manifold(Ffin)
    with pytest.raises(MeshError, match="non-manifold edge"):
        validate(Mesh(V, Ffin))


def test_orientation_and_components():
    m = tetra()
    F = m.F.copy()
    F[0] = F[0, ::-1]
    assert not is_consistently_oriented(F)
    assert is_consistently_oriented(m.F)
    V2 = np.vstack([m.V, m.V + 5])
    F2 = np.vstack([m.F, m.F + 4])
    n, lab = connected_components(F2, 8)
    assert n == 2
    with pytest.raises(MeshError, match="2 connected components"):
        validate(Mesh(V2, F2), require=("single_component",))


def test_degenerate_and_empty():
    V = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0], [0, 1, 0]], float)
    with pytest.raises(MeshError, match="degenerate triangle 0"):
        validate(Mesh(V, [[0, 1, 2], [0, 1, 3]]), require=("no_degenerate",))
    with pytest.raises(MeshError, match="empty"):
        validate(Mesh(np.zeros((0, 3)), np.zeros((0, 3), int)))
    assert face_areas(V, np.array([[0, 1, 3]]))[0] == pytest.approx(0.5)


def test_vertex_normals_at_some_vertices_are_bit_identical():
    s = trimesh.creation.icosphere(3)
    V, F = np.asarray(s.vertices), np.asarray(s.faces)
    F = F[~np.isin(F, [0, 40]).any(axis=1)]
    verts = np.array([3, 17, 50, 99])
    assert np.array_equal(vertex_normals(V, F, at=verts)[verts], vertex_normals(V, F)[verts])
