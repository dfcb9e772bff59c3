"""The head part (issue 12): a region cut out, closed by lids, worked on alone and spliced back."""

from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh

from facelift.geometry.submesh import PartError, extract, faces_above, splice
from facelift.geometry.topology import boundary_edges, connected_components, is_consistently_oriented


def _sphere():
    s = trimesh.creation.icosphere(3)
    return np.asarray(s.vertices, float), np.asarray(s.faces, np.int64)


def test_a_cap_comes_out_closed_and_oriented_with_its_map_back():
    V, F = _sphere()
    region = faces_above(V, F, [0, 1, 0], 0.3)
    part = extract(V, F, region)
    assert part.n_apexes == 1 and part.n_lid_faces > 10
    assert len(boundary_edges(part.F)) == 0 and is_consistently_oriented(part.F)  # closed like the sphere
    assert connected_components(part.F, len(part.V))[0] == 1
    q = len(part.faces)
    assert np.array_equal(part.vertices[part.F[:q]], F[region])  # own faces: the region's, renumbered, in order
    assert np.array_equal(part.V[:len(part.vertices)], V[part.vertices])
    assert np.array_equal(part.to_whole([0, len(part.vertices), len(part.V) + 2], len(part.V)),
                          [part.vertices[0], -1, len(V) + 2])


def test_splice_of_an_untouched_part_gives_the_mesh_back_and_edits_land_in_place():
    V, F = _sphere()
    region = faces_above(V, F, [0, 1, 0], 0.3)
    part = extract(V, F, region)
    V2, F2, take = splice(part, V, F, part.V, part.F)
    assert np.array_equal(V2, V) and np.array_equal(F2, F)
    assert np.array_equal(np.sort(take[take < len(part.F)]), np.arange(len(part.faces)))
    # a stage drops one own face, edits another in place, moves a vertex at the top, appends a vertex and a face
    q = len(part.faces)
    top = int(np.argmax(part.V[:, 1]))
    Vo = np.vstack([part.V, [[0.0, 2.0, 0.0]]])
    Vo[top, 1] += 0.01
    Fo = np.vstack([part.F[:3], part.F[4:q], part.F[q:], [[top, len(part.V), part.F[0, 1]]]])
    Fo[1] = Fo[1, [0, 2, 1]]  # edited in place
    V2, F2, take = splice(part, V, F, Vo, Fo)
    g = np.flatnonzero(region)
    expect = np.delete(F.copy(), g[3], axis=0)
    expect[g[1]] = F[g[1], [0, 2, 1]]
    assert np.array_equal(F2[:-1], expect) and np.array_equal(F2[-1], [part.vertices[top], len(V), F[g[0], 1]])
    assert V2[part.vertices[top], 1] == V[part.vertices[top], 1] + 0.01 and len(V2) == len(V) + 1


def test_splice_refuses_a_result_that_reached_the_rim():
    V, F = _sphere()
    part = extract(V, F, faces_above(V, F, [0, 1, 0], 0.3))
    q = len(part.faces)
    rim_v = part.F[q, 0]
    with pytest.raises(PartError, match="rim"):
        Vo = part.V.copy()
        Vo[rim_v] += 0.001
        splice(part, V, F, Vo, part.F)
    with pytest.raises(PartError, match="lids"):
        splice(part, V, F, part.V, part.F[:q])
    with pytest.raises(PartError, match="rim"):
        splice(part, V, F, part.V, np.vstack([part.F, [[rim_v, 0, 1]]]))
    with pytest.raises(PartError, match="no rim"):
        extract(V, F, np.ones(len(F), bool))


def test_the_head_part_gives_the_whole_body_result(demo_result, monkeypatch):
    """The stages on the head's part, spliced back, give the whole-body stages' result array for array.

    The whole-body run here is the fallback: a splice that refuses the part's result makes the
    stages run again on the whole body (the path of ``run(..., head_part=False)``).
    """
    from facelift.geometry import submesh
    from facelift.surgery.pipeline import run

    assert demo_result.report["head_part"]["used"]
    assert demo_result.report["head_part"]["faces"] < 0.5 * demo_result.report["counts"]["refined_faces"]

    def refuse(*a, **k):
        raise PartError("part: refused by the test")

    monkeypatch.setattr(submesh, "splice", refuse)
    whole = run(demo_result.case)
    assert not whole.report["head_part"]["used"] and "refused by the test" in whole.report["head_part"]["note"]
    assert np.array_equal(whole.mesh.V, demo_result.mesh.V) and np.array_equal(whole.mesh.F, demo_result.mesh.F)
    assert np.array_equal(whole.face_kind, demo_result.face_kind)
    assert np.array_equal(whole.template_vertex, demo_result.template_vertex)
    assert whole.landmarks == demo_result.landmarks
    for k in ("cp_status", "checks", "counts"):  # (as JSON: NaN equals NaN there)
        assert json.dumps(whole.report[k], sort_keys=True) == json.dumps(demo_result.report[k], sort_keys=True)


def test_an_edited_face_after_a_dropped_one_keeps_its_place():
    """A face renamed in place (one corner merged into a new vertex) right after a dropped face lands where it was."""
    V, F = _sphere()
    region = faces_above(V, F, [0, 1, 0], 0.3)
    part = extract(V, F, region)
    q = len(part.faces)
    Vo = np.vstack([part.V, [[0.0, 2.0, 0.0]]])
    g = np.flatnonzero(region)
    i = int(np.flatnonzero(np.diff(g) > 1)[0])  # outside faces lie between own faces i and i + 1
    Fo = np.vstack([part.F[:i], part.F[i + 1:q], part.F[q:]])  # own face i dropped
    Fo[i, 1] = len(part.V)  # own face i + 1 (now row i) renamed at one corner: its other two stay in place
    V2, F2, _ = splice(part, V, F, Vo, Fo)
    expect = F.copy()
    expect[g[i + 1], 1] = len(V)
    assert np.array_equal(F2, np.delete(expect, g[i], axis=0))
