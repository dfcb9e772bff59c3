"""topology.split_non_manifold / drop_membranes: a visual hull meshed from binary voxels without smoothing has
edges of four faces and bow-tie vertices where two voxels touch; they are split into sheets, not refused."""

import numpy as np
import pytest
import trimesh

from facelift.geometry.topology import (boundary_edges, connected_components, drop_membranes, edge_face_counts,
                                        is_consistently_oriented, non_manifold_vertices, split_non_manifold)


def _touching_cubes(offset):
    a, b = trimesh.creation.box(extents=(1, 1, 1)), trimesh.creation.box(extents=(1, 1, 1))
    b.apply_translation(offset)
    m = trimesh.util.concatenate([a, b])
    m.merge_vertices()
    return np.asarray(m.vertices), np.asarray(m.faces, np.int64)


@pytest.mark.parametrize("offset, edges, copies", [((1, 1, 0), 1, 2), ((1, 1, 1), 0, 1)])
def test_two_voxels_touching_become_two_closed_sheets(offset, edges, copies):
    V, F = _touching_cubes(offset)
    assert edge_face_counts(F)[1].max() > 2 or len(non_manifold_vertices(F, len(V)))
    V2, F2, n_e, n_v = split_non_manifold(V, F)
    assert (n_e, n_v) == (edges, copies)
    assert len(V2) == len(V) + copies and np.array_equal(V2[:len(V)], V)  # copies appended, the rest kept
    assert edge_face_counts(F2)[1].max() == 2 and len(non_manifold_vertices(F2, len(V2))) == 0
    assert is_consistently_oriented(F2) and len(boundary_edges(F2)) == 0
    assert connected_components(F2, len(V2))[0] == 2  # each voxel its own sheet
    np.testing.assert_array_equal(V2[F2], V[F])  # the same triangles, in place


def test_a_manifold_mesh_comes_back_as_it_was():
    s = trimesh.creation.icosphere(2)
    V2, F2, n_e, n_v = split_non_manifold(s.vertices, s.faces)
    assert (n_e, n_v) == (0, 0) and np.array_equal(F2, s.faces) and len(V2) == len(s.vertices)


def test_membranes_are_dropped_same_orientation_repeats_kept():
    F = np.array([[0, 1, 2], [2, 1, 0], [3, 4, 5]])
    np.testing.assert_array_equal(drop_membranes(F), [[3, 4, 5]])
    G = np.array([[0, 1, 2], [1, 2, 0], [3, 4, 5]])
    np.testing.assert_array_equal(drop_membranes(G), G)


def test_a_case_whose_body_has_touching_voxels_loads_with_a_warning(tmp_path):
    from facelift.io.case import load_case
    from conftest import write_mini_case

    p = write_mini_case(tmp_path / "t")
    body = trimesh.load(p.parent / "body.ply", process=False)
    V, F = np.asarray(body.vertices), np.asarray(body.faces, np.int64)
    # a small box touching the body's lowest vertex only at one corner: a bow-tie vertex
    lo = V[np.argmin(V[:, 1])]
    c = trimesh.creation.box(extents=(0.02, 0.02, 0.02))
    c.apply_translation(lo - np.array([0.01, 0.01, 0.01]) - c.vertices.min(0) - 0.02)
    Vc = np.asarray(c.vertices)
    k = np.argmax(Vc @ [1, 1, 1])
    Vc = Vc + (lo - Vc[k])
    Fc = np.asarray(c.faces, np.int64) + len(V)
    Fc[Fc == k + len(V)] = int(np.argmin(V[:, 1]))
    trimesh.Trimesh(np.vstack([V, Vc]), np.vstack([F, Fc]), process=False).export(p.parent / "body.ply")
    with pytest.warns(UserWarning, match=r"non-manifold where two parts touch.*1 vertices .*split into separate sheets"):
        case = load_case(p)
    assert len(non_manifold_vertices(case.body.F, case.body.n_vertices)) == 0
