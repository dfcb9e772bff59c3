"""verdict.inherited_pairs with the pipeline's vertex provenance: two input faces that crossed, moved by hundredths
of a millimetre by the band along the seam and crossing still, are the input's defect, not the surgery's (trial 11:
a 6k-triangle decimated hull with 34 crossing pairs of its own was refused for 3 of them, moved 0.002-0.049 mm)."""

import numpy as np

from facelift.geometry.mesh import Mesh
from facelift.surgery.verdict import inherited_pairs


def _crossing():
    V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0],            # face 0 in z = 0
                  [0.2, 0.2, -0.5], [0.3, 0.2, 0.5], [0.2, 0.3, 0.5],  # face 1 piercing it
                  [5, 5, 5], [6, 5, 5], [5, 6, 5]], float)    # face 2 far away
    F = np.array([[0, 1, 2], [3, 4, 5], [6, 7, 8]])
    return Mesh(V, F)


def test_moved_faces_of_an_input_pair_stay_inherited_by_provenance():
    body = _crossing()
    moved = Mesh(body.V + np.array([2e-5, -1e-5, 3e-5]) * np.arange(1, 10)[:, None], body.F)
    pairs = np.array([[0, 1]])
    src = np.arange(body.n_vertices)
    assert not inherited_pairs(moved, body, pairs, pairs)[0]  # geometry alone: moved off the input's planes
    assert inherited_pairs(moved, body, pairs, pairs, source=src)[0]
    # the same faces by position: inherited either way
    assert inherited_pairs(body, body, pairs, pairs)[0] and inherited_pairs(body, body, pairs, pairs, source=src)[0]


def test_a_pair_the_input_did_not_have_is_new_whatever_the_provenance():
    body = _crossing()
    src = np.arange(body.n_vertices)
    assert not inherited_pairs(body, body, np.array([[0, 2]]), np.array([[0, 1]]), source=src)[0]
    # a face whose corners come from no single input face of the pairs (-1: made by the surgery)
    src2 = src.copy()
    src2[4] = -1
    moved = Mesh(body.V + 1e-5, body.F)
    assert not inherited_pairs(moved, body, np.array([[0, 1]]), np.array([[0, 1]]), source=src2)[0]
