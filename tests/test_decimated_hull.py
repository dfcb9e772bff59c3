"""A visual hull meshed from binary voxels and then decimated by a plain quadric edge collapse (fast-simplification,
what ``trimesh.Trimesh.simplify_quadric_decimation`` runs) folds faces over their neighbours: edges of four or six
faces that do not pair into sheets, and triangles that cross the body.  Trial 15 (session 12): every such hull was
refused at load.  Now the folds are removed at load (``io.case._drop_folds``) and their holes closed by
``pipeline.close_body``, widened over the faces that already cross the body."""

import warnings
from pathlib import Path

import numpy as np
import pytest

from facelift.errors import CaseError
from facelift.geometry.mesh import Mesh
from facelift.geometry.topology import (boundary_edges, drop_membranes, edge_face_counts, fold_faces,
                                        is_consistently_oriented, non_manifold_vertices, split_non_manifold)


DATA = Path(__file__).parent / "data"


@pytest.fixture(scope="module")
def decimated_blob():
    """(V, F): the MakeHuman body as 12 mm binary voxels (``data/mh_body_occupancy_12mm.npz``: inside by libigl's
    winding number), meshed by marching cubes, 70 % of it decimated away as a user's decimator does."""
    import fast_simplification
    from skimage.measure import marching_cubes

    d = np.load(DATA / "mh_body_occupancy_12mm.npz")
    shape = tuple(int(x) for x in d["shape"])
    occ = np.unpackbits(d["bits"])[:np.prod(shape)].reshape(shape).astype(bool)
    V, F, _, _ = marching_cubes(np.pad(occ, 1).astype(np.float32), 0.5, spacing=(float(d["voxel"]),) * 3,
                                allow_degenerate=False)
    F = F[:, ::-1]  # outward
    Vd, Fd = fast_simplification.simplify(V.astype(np.float64), F.astype(np.int32), target_reduction=0.7)
    return np.asarray(Vd, np.float64), np.asarray(Fd, np.int64)


def test_the_fixture_has_folds(decimated_blob):
    V, F = decimated_blob
    F0 = drop_membranes(F)
    assert edge_face_counts(F0)[1].max() > 2
    assert fold_faces(V, F0).any()  # edges whose faces do not pair into sheets: split_non_manifold refuses them
    with pytest.raises(Exception, match="do not pair into sheets"):
        split_non_manifold(V, F0)


def test_two_voxels_touching_are_not_folds():
    import trimesh

    a, b = trimesh.creation.box(extents=(1, 1, 1)), trimesh.creation.box(extents=(1, 1, 1))
    b.apply_translation((1, 1, 0))
    m = trimesh.util.concatenate([a, b])
    m.merge_vertices()
    assert edge_face_counts(m.faces)[1].max() == 4 and not fold_faces(m.vertices, m.faces).any()


def test_folds_are_removed_at_load_with_one_warning(decimated_blob):
    from facelift.io.case import _split_sheets

    V, F = decimated_blob
    with pytest.warns(UserWarning, match=r"non-manifold \(repaired\).* faces folded over their neighbours"):
        body = _split_sheets(Mesh(V, F), "body")
    assert edge_face_counts(body.F)[1].max() <= 2 and len(non_manifold_vertices(body.F, body.n_vertices)) == 0
    assert len(boundary_edges(body.F)) > 0  # holes where the folds were, for the surgery's first stage
    assert len(body.F) > 0.98 * len(F)
    np.testing.assert_array_equal(body.V[:len(V)], V)  # no vertex moved or renumbered


def test_their_holes_close_without_crossing_the_body(decimated_blob):
    from facelift.geometry.intersections import self_intersections
    from facelift.io.case import _split_sheets
    from facelift.surgery.pipeline import close_body
    from facelift.surgery.verdict import confirmed_pairs

    V, F = decimated_blob
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        body = _split_sheets(Mesh(V, F), "body")
        closed, holes = close_body(body, up=np.array([0.0, 1.0, 0.0]))
    assert holes and len(boundary_edges(closed.F)) == 0
    assert edge_face_counts(closed.F)[1].max() == 2 and is_consistently_oriented(closed.F)
    # no patch crosses the body: every crossing pair left is the input's own (two faces of the decimated body)
    pairs = confirmed_pairs(closed.V, closed.F, self_intersections(closed.V, closed.F))[0]
    kept = {tuple(f) for f in np.sort(body.F, axis=1)}
    new = [p for p in pairs if not all(tuple(np.sort(closed.F[i])) in kept for i in p)]
    assert new == []


def test_more_folds_than_a_decimation_leaves_are_refused_naming_an_edge(decimated_blob, tmp_path, monkeypatch):
    import trimesh

    import facelift.io.case as case_mod
    from conftest import write_mini_case

    p = write_mini_case(tmp_path / "t")
    body = trimesh.load(p.parent / "body.ply", process=False)
    V, F = decimated_blob
    # the folded blob, moved beside the mini case's head-sized hull, as a second piece of the body
    Vb = V - V.mean(0) + np.asarray(body.vertices).mean(0) + [0.4, 0, 0]
    both = trimesh.Trimesh(np.vstack([body.vertices, Vb]), np.vstack([body.faces, F + len(body.vertices)]), process=False)
    both.export(p.parent / "body.ply")
    monkeypatch.setattr(case_mod, "FOLD_FACES_MAX", 0.0)
    with pytest.raises(CaseError, match=r"non-manifold edge .* a decimation or merge that broke the surface"):
        case_mod.load_case(p)
    monkeypatch.setattr(case_mod, "FOLD_FACES_MAX", 0.02)
    with pytest.warns(UserWarning, match="folded over their neighbours"):
        case = case_mod.load_case(p)
    assert case.body_boundary_edges > 0


def test_the_widening_is_capped_and_told(decimated_blob, monkeypatch):
    from facelift.errors import SurgeryError
    from facelift.io.case import _split_sheets
    from facelift.surgery import pipeline

    V, F = decimated_blob
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        body = _split_sheets(Mesh(V, F), "body")
    with pytest.warns(UserWarning, match=r"faces beside its holes removed .*: \d+ that already crossed the body .*, "
                                         r"\d+ on a hole's rim that its own patch crossed"):
        _, found = pipeline.close_body(body, up=np.array([0.0, 1.0, 0.0]))
    n_loops = len(found)
    assert n_loops > 0
    monkeypatch.setattr(pipeline, "CLOSE_WIDEN_MAX", 0.0)  # no widening: the folds' patches cross the body
    with pytest.raises(SurgeryError, match="without crossing the body's surface"):
        pipeline.close_body(body, up=np.array([0.0, 1.0, 0.0]))


def test_the_specks_the_fold_removal_cuts_loose_are_not_called_pieces_of_the_file():
    """Review of session 13: the other-pieces warning named a speck the loader's own fold removal cut loose (the
    file one piece); it counts the file as read.  85 % at aggressiveness 3 cuts one loose from this blob."""
    import fast_simplification
    from skimage.measure import marching_cubes

    from facelift.geometry.topology import count_components
    from facelift.io.case import _split_sheets, pieces_warning

    d = np.load(DATA / "mh_body_occupancy_12mm.npz")
    shape = tuple(int(x) for x in d["shape"])
    occ = np.unpackbits(d["bits"])[:np.prod(shape)].reshape(shape).astype(bool)
    V, F, _, _ = marching_cubes(np.pad(occ, 1).astype(np.float32), 0.5, spacing=(float(d["voxel"]),) * 3,
                                allow_degenerate=False)
    V, F = fast_simplification.simplify(V.astype(np.float64), F[:, ::-1].astype(np.int32), target_reduction=0.85,
                                        agg=3)
    V, F = np.asarray(V, np.float64), np.asarray(F, np.int64)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        body = _split_sheets(Mesh(V, F), "body")
    assert count_components(F, len(V)) == 1 and count_components(body.F, body.n_vertices) == 2
    assert pieces_warning(V, F, "body") is None
