"""The refine stage on the head's part of the body (issue 12): the whole body's arrays, bit for bit."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
import trimesh

from facelift.geometry.submesh import PartError, extract, faces_above, replace
from facelift.surgery import pipeline, subdivide


def _body(needle: bool):
    """An icosphere 'body' (1280 faces, y up) with its top cap as the head; ``needle``: a sliver in the cap."""
    s = trimesh.creation.icosphere(4)
    V, F = np.asarray(s.vertices, float).copy(), np.asarray(s.faces, np.int64)
    head = faces_above(V, F, [0, 1, 0], 0.75) & (V[F][:, :, 1] > 0.7).all(axis=1)
    if needle:  # a head vertex moved almost onto a neighbour: a needle the repair collapses
        f = np.flatnonzero(head)[len(np.flatnonzero(head)) // 2]
        a, b = F[f, 0], F[f, 1]
        V[a] = V[b] + 0.02 * (V[a] - V[b])
    return SimpleNamespace(V=V, F=F), head


def _whole(body, head, target):
    Vs, Fs, hs, slivers = subdivide.repair_slivers(body.V, body.F, head)
    r = subdivide.refine_region(Vs, Fs, hs, target, max_levels=3)
    return r, hs, slivers


@pytest.mark.parametrize("needle", [False, True])
def test_refine_on_the_part_is_the_whole_refine(needle):
    body, head = _body(needle)
    placed = SimpleNamespace(up=np.array([0.0, 1.0, 0.0]), target_edge=0.03)
    r, hs, slivers = _whole(body, head, placed.target_edge)
    assert r.levels >= 2  # the test subdivides (and, with the needle, repairs)
    assert (slivers["collapsed"] + slivers["flipped"] > 0) == needle
    part = pipeline._refine_part(body, head, placed, max_levels=3)
    assert part is not None
    assert np.array_equal(part.V, r.V) and np.array_equal(part.F, r.F) and np.array_equal(part.head1, r.region)
    assert np.array_equal(part.head, hs) and part.slivers == slivers
    assert part.refined.summary() == r.summary()


def test_refine_on_the_part_declines_when_the_head_reaches_its_rim(monkeypatch):
    body, head = _body(False)
    placed = SimpleNamespace(up=np.array([0.0, 1.0, 0.0]), target_edge=0.03)
    monkeypatch.setattr(pipeline, "REFINE_MARGIN", 0.0)  # the part's rim at the head's lowest point
    assert pipeline._refine_part(body, head, placed, max_levels=3) is None


def test_nothing_to_refine_hands_the_body_on_uncopied_and_read_only():
    body, head = _body(False)
    placed = SimpleNamespace(up=np.array([0.0, 1.0, 0.0]), target_edge=1.0)  # coarser than the body
    part = pipeline._refine_part(body, head, placed, max_levels=3)
    assert np.shares_memory(part.V, body.V) and not part.V.flags.writeable and not part.F.flags.writeable
    assert np.array_equal(part.head1, head) and part.refined.levels == 0


def test_replace_puts_children_in_their_parents_places_and_refuses_a_bad_origin():
    s = trimesh.creation.icosphere(2)
    V, F = np.asarray(s.vertices, float), np.asarray(s.faces, np.int64)
    region = faces_above(V, F, [0, 1, 0], 0.3)
    part = extract(V, F, region, lids=False)
    assert part.n_lid_faces == 0 and np.array_equal(part.vertices[part.F], F[region])
    q = len(part.faces)
    # own face 0 split into two at a new vertex, the others as they were
    a, b, c = part.F[0]
    n = len(part.V)
    Fo = np.vstack([[a, b, n], [n, b, c], part.F[1:]])
    Vo = np.vstack([part.V, [V[F[part.faces[0]]].mean(axis=0)]])
    origin = np.r_[0, 0, np.arange(1, q)]
    V2, F2, rows = replace(part, V, F, Vo, Fo, origin)
    g = part.faces[0]
    A, B, C = F[g]
    expect = np.vstack([F[:g], [[A, B, len(V)], [len(V), B, C]], F[g + 1:]])
    assert np.array_equal(F2, expect) and np.array_equal(V2[:len(V)], V) and len(V2) == len(V) + 1
    assert np.array_equal(F2[rows], np.vstack([[[A, B, len(V)], [len(V), B, C]], F[part.faces[1:]]]))
    with pytest.raises(PartError, match="origin"):
        replace(part, V, F, Vo, Fo, origin[::-1])


def test_input_facts_inline_or_beside_give_the_same_result(demo_result, monkeypatch):
    """The input's facts computed in the checks stage or in the thread beside the stages (by load): the same result."""
    from facelift.surgery.pipeline import run

    beside = "input_facts_background" in demo_result.report["timings_s"]
    monkeypatch.setattr(pipeline, "FACTS_BESIDE", not beside)  # the other way
    other = run(demo_result.case)
    assert ("input_facts_background" in other.report["timings_s"]) == (not beside)
    assert np.array_equal(other.mesh.V, demo_result.mesh.V) and np.array_equal(other.mesh.F, demo_result.mesh.F)
    import json

    assert json.dumps(other.report["checks"], sort_keys=True) == json.dumps(demo_result.report["checks"], sort_keys=True)
    assert demo_result.report["head_part"]["refine_on_part"]
