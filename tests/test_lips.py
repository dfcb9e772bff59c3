"""The lips' slit keeps its closure through the deformation (the mouth's contact pairs tied).

The template's lips lie 1.6-2.5 mm apart across the mouth's slit.  The
default deformer's outward hull pull moved the lower lip with the chin and
left the upper lip, so on the demo the slit opened by up to 2.7 mm more than
the person's (p90 +1.8 mm); the pull now ties the touching sheets
(:func:`facelift.geometry.mesh.contact_pairs`, ``outward_pull(ties=...)``).
"""

import numpy as np
import trimesh

from facelift.geometry.mesh import contact_pairs
from facelift.surgery.deform import outward_pull, slice_tightness
from facelift.surgery.silhouette import CONTACT_EPS
from facelift.surgery.template import load_template

from conftest import DEMO


def _sheets(gap):
    """Two 11 x 11 grids (2 mm spacing) ``gap`` apart, not connected: two touching sheets."""
    g = np.linspace(0.0, 0.02, 11)
    X, Y = np.meshgrid(g, g)
    P = np.column_stack([X.ravel(), Y.ravel(), np.zeros(X.size)])
    idx = np.arange(121).reshape(11, 11)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel()
    F = np.vstack([np.column_stack([a, b, d]), np.column_stack([a, d, c])])
    return np.vstack([P, P + [0, 0, gap]]), np.vstack([F, F + 121])


def test_contact_pairs_are_across_the_sheets_only():
    V, F = _sheets(0.002)
    pairs = contact_pairs(V, F, eps=0.0025)
    assert len(pairs) == 121  # each vertex with the one facing it only (the next one across is 2.8 mm off)
    assert np.all((pairs[:, 0] < 121) & (pairs[:, 1] >= 121))
    assert np.array_equal(pairs[:, 1] - pairs[:, 0], np.full(121, 121))
    assert len(contact_pairs(V[:121], F[:200], eps=0.0025)) == 0  # one sheet: every near vertex is a neighbour
    assert len(contact_pairs(*_sheets(0.003), eps=0.0025)) == 0


def test_outward_pull_moves_tied_vertices_together():
    """A sphere (r 75 mm) in a tight hull (80 mm): the pull moves it out ~4 mm; a vertex tied to a held one stays."""
    s = trimesh.creation.icosphere(4)
    V, F = np.asarray(s.vertices) * 0.075, np.asarray(s.faces, np.int64)
    # the hull's closest point, signed distance and normal of a sphere
    u = V / np.linalg.norm(V, axis=1, keepdims=True)
    S, C, N = np.linalg.norm(V, axis=1) - 0.080, u * 0.080, u
    t = slice_tightness(V, F, (0.0, 0.0, 1.0))[0]
    cp = V[[0]]  # one CP (held) at vertex 0
    kw = dict(tol=0.001, spread=0.008, max_pull=0.006, cp_radius=0.006)
    free = outward_pull(V, F, S, C, N, t, 0.001, cp, **kw)
    far = np.argmax(np.linalg.norm(V - V[0], axis=1))  # the antipode: pulled out freely
    assert np.linalg.norm(free[far]) > 0.003
    k = np.argmin(np.abs(V @ V[far]) + np.abs(V @ V[0]))  # a vertex 90 degrees from both (pulled out as freely)
    tied = outward_pull(V, F, S, C, N, t, 0.001, cp, ties=np.array([[k, far]]), **kw)
    u = (V[k] - V[far]) / np.linalg.norm(V[k] - V[far])  # only the distance is tied: the moves along u agree
    assert abs((tied[k] - tied[far]) @ u) < 0.1 * abs((free[k] - free[far]) @ u) + 1e-6
    tied0 = outward_pull(V, F, S, C, N, t, 0.001, cp, ties=np.array([[0, far]]), **kw)  # tied to the held CP
    u0 = (V[0] - V[far]) / np.linalg.norm(V[0] - V[far])
    assert abs(tied0[far] @ u0) < 0.1 * abs(free[far] @ u0)


def test_the_demo_keeps_the_persons_lip_slit(demo_result):
    """The lips' touching pairs, through ``template_vertex``, lie as far apart as on the true head (+-1.3 mm)."""
    T = load_template("makehuman")
    pairs = contact_pairs(T.mesh.V, T.mesh.F, eps=CONTACT_EPS)
    names = list(T.cp_names)
    mouth = T.mesh.V[T.cp_vertex[[names.index("mouth_corner_l"), names.index("mouth_corner_r")]]]
    w = np.linalg.norm(mouth[0] - mouth[1])
    lips = pairs[(np.linalg.norm(T.mesh.V[pairs[:, 0]] - mouth.mean(0), axis=1) < 0.6 * w)]
    assert len(lips) >= 50
    tv = demo_result.template_vertex
    where = np.full(len(T.mesh.V), -1)
    where[tv[tv >= 0]] = np.flatnonzero(tv >= 0)
    lips = lips[(where[lips] >= 0).all(1)]
    V = demo_result.mesh.V
    gap = np.linalg.norm(V[where[lips[:, 0]]] - V[where[lips[:, 1]]], axis=1)
    G = np.asarray(trimesh.load(DEMO.parent / "ground_truth" / "mesh.ply", process=False).vertices)
    sv = np.asarray(T.source_vertex)
    truth = np.linalg.norm(G[sv[lips[:, 0]]] - G[sv[lips[:, 1]]], axis=1)
    opening = (gap - truth) * 1000
    assert np.percentile(opening, 90) < 1.0 and opening.max() < 1.5, (np.percentile(opening, 90), opening.max())
