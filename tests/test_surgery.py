import numpy as np
import pytest
import trimesh
from hypothesis import given, settings, strategies as st
from skimage.measure import marching_cubes

from facelift.geometry import mesh, topology
from facelift.errors import SurgeryError
from facelift.surgery.subdivide import refine_to_edge_length
from facelift.surgery.cut import (
    body_cut,
    closest_points,
    guillotine,
    head_region,
    snap_external,
    template_mask,
)


def _ico(level, r=1.0, c=(0.0, 0.0, 0.0)):
    m = trimesh.creation.icosphere(level)
    return np.asarray(m.vertices) * r + np.asarray(c, float), np.asarray(m.faces, dtype=np.int64)


def _cap_pyramids(r=0.1, polar_deg=35.0, n_ring=6, axis=+1):
    """A fan of ``n_ring`` pyramids around the +z (or -z) axis: apex at 0, base vertices on the sphere."""
    th = np.radians(polar_deg)
    phi = 2 * np.pi * np.arange(n_ring) / n_ring
    ring = r * np.stack([np.sin(th) * np.cos(phi), np.sin(th) * np.sin(phi), axis * np.cos(th) * np.ones(n_ring)], 1)
    pole = np.array([0.0, 0.0, axis * r])
    bases = np.array([[pole, ring[i], ring[(i + 1) % n_ring]] for i in range(n_ring)])
    if axis < 0:
        bases = bases[:, [0, 2, 1]]
    return np.zeros(3), bases


def _person_sdf_mesh(step=0.012):
    """Torso, neck and head, and an arm raised beside the head (hand above the chin plane)."""
    x = np.arange(-0.5, 0.5, step)
    z = np.arange(-0.45, 0.8, step)
    X, Y, Z = np.meshgrid(x, x, z, indexing="ij")
    P = np.stack([X, Y, Z], -1)

    def cap(a, b, r):
        a, b = np.asarray(a, float), np.asarray(b, float)
        ba = b - a
        h = np.clip(((P - a) @ ba) / (ba @ ba), 0, 1)
        return np.linalg.norm(P - a - h[..., None] * ba, axis=-1) - r

    d = np.minimum.reduce([
        np.linalg.norm(P, axis=-1) - 0.3,                          # torso
        cap((0, 0, 0.25), (0, 0, 0.42), 0.06),                    # neck
        np.linalg.norm(P - [0, 0, 0.5], axis=-1) - 0.12,          # head
        cap((0.22, 0, 0.15), (0.36, 0, 0.68), 0.04),              # raised arm, hand at z ~ 0.7
    ])
    V, F, _, _ = marching_cubes(d, 0.0, spacing=(step,) * 3)
    return V.astype(np.float64) + [x[0], x[0], z[0]], F.astype(np.int64)


# --------------------------------------------------------------------------
# guillotine and head region


def test_guillotine_known_answer_and_scale_invariance():
    V, F = _ico(3)
    got = guillotine(V, F, [0, 0, 0.2], [0, 0, 1])
    np.testing.assert_array_equal(got, (V[F][:, :, 2] > 0.2).all(axis=1))
    np.testing.assert_array_equal(guillotine(V, F, [5, -3, 0.2], [0, 0, 17.0]), got)
    # tilted plane
    up = np.array([1.0, 1.0, 0.0])
    got2 = guillotine(V, F, [0.1, 0, 0], up)
    np.testing.assert_array_equal(got2, (((V[F] - [0.1, 0, 0]) @ up) > 0).all(axis=1))
    with pytest.raises(SurgeryError, match="up vector"):
        guillotine(V, F, [0, 0, 0], [0, 0, 0])


def test_guillotine_is_strict():
    V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1.0]])
    F = np.array([[0, 2, 1], [0, 1, 3], [1, 2, 3], [2, 0, 3]])
    # plane through vertex 0 (z = 0): faces touching z = 0 are not above
    np.testing.assert_array_equal(guillotine(V, F, [0, 0, 0], [0, 0, 1]), [False] * 4)
    np.testing.assert_array_equal(guillotine(V, F, [0, 0, -1e-9], [0, 0, 1]), [True] * 4)


def test_head_region_keeps_only_the_connected_head():
    V, F = _person_sdf_mesh()
    mesh.validate(mesh.Mesh(V, F), require=("manifold", "closed", "oriented", "single_component"))
    chin = np.array([0.0, 0.05, 0.40])
    head = guillotine(V, F, chin, [0, 0, 1])
    cent = V[F].mean(1)
    hand = head & (cent[:, 0] > 0.25)
    assert hand.sum() > 20  # the raised hand is above the plane
    seeds = np.array([[0, 0.12, 0.5], [0.05, 0.11, 0.52], [-0.05, 0.11, 0.48]])
    region = head_region(V, F, head, seeds)
    assert not (region & hand).any()
    np.testing.assert_array_equal(region, head & (cent[:, 0] < 0.2))
    # a seed near the hand brings it back
    both = head_region(V, F, head, np.vstack([seeds, [[0.36, 0.0, 0.72]]]))
    np.testing.assert_array_equal(both, head)
    with pytest.raises(SurgeryError, match="guillotine"):
        head_region(V, F, np.zeros(len(F), bool), seeds)
    with pytest.raises(SurgeryError, match="seed"):
        head_region(V, F, head, np.zeros((0, 3)))


# --------------------------------------------------------------------------
# closest points and snapping


def test_closest_point_is_point_to_triangle_not_nearest_vertex():
    # one big triangle and a point above its interior
    V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0.0]])
    F = np.array([[0, 1, 2]])
    p = np.array([[0.3, 0.3, 0.25]])
    Q, face, dist = closest_points(p, V, F)
    np.testing.assert_allclose(Q, [[0.3, 0.3, 0.0]], atol=1e-15)
    np.testing.assert_allclose(dist, [0.25])
    assert face[0] == 0
    assert np.min(np.linalg.norm(V - Q[0], axis=1)) > 0.4  # not snapped to a vertex


def test_closest_points_with_a_face_mask_report_original_face_ids():
    V, F = _ico(3)
    mask = V[F].mean(1)[:, 0] > 0
    rng = np.random.default_rng(0)
    P = rng.normal(size=(200, 3))
    Q, face, dist = closest_points(P, V, F, face_mask=mask)
    assert mask[face].all()
    # Q lies on its face
    A, Bv, C = (V[F[face, i]] for i in range(3))
    n = np.cross(Bv - A, C - A)
    assert np.abs(np.einsum("ij,ij->i", Q - A, n / np.linalg.norm(n, axis=1, keepdims=True))).max() < 1e-12
    # agrees with trimesh's independent implementation on the masked submesh
    sub = trimesh.Trimesh(V, F[mask], process=False)
    Qt, dt, _ = trimesh.proximity.closest_point(sub, P)
    np.testing.assert_allclose(dist, dt, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(P - Q, axis=1), dist, atol=1e-12)
    with pytest.raises(SurgeryError, match="empty face mask"):
        closest_points(P, V, F, face_mask=np.zeros(len(F), bool))


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_property_snapping_lands_on_the_surface(seed):
    V, F = _ico(2, r=0.1)
    rng = np.random.default_rng(seed)
    cps = rng.normal(size=(12, 3)) * 0.05 + V[rng.integers(0, len(V), 12)]
    external = rng.random(12) < 0.5
    out = snap_external(cps, external, V, F)
    np.testing.assert_array_equal(out[~external], cps[~external])
    sub = trimesh.Trimesh(V, F, process=False)
    if external.any():
        _, d, _ = trimesh.proximity.closest_point(sub, out[external])
        assert d.max() < 1e-12 * 0.1
        # and it is the closest surface point of the original position: never farther than
        # trimesh's answer (which is sometimes a little farther: seed 38204359 gave 2.9e-6 more)
        _, d0, _ = trimesh.proximity.closest_point(sub, cps[external])
        assert np.all(np.linalg.norm(out[external] - cps[external], axis=1) <= d0 + 1e-12)


def test_snap_does_not_mutate_inputs():
    V, F = _ico(2)
    cps = np.array([[0, 0, 2.0], [0, 0, 0.5]])
    ext = np.array([True, False])
    c0 = cps.copy()
    out = snap_external(cps, ext, V, F)
    assert np.array_equal(cps, c0)
    assert abs(np.linalg.norm(out[0]) - 1) < 0.02 and np.array_equal(out[1], cps[1])


# --------------------------------------------------------------------------
# masks and cuts


def test_body_cut_removes_a_cap_only_and_leaves_one_boundary_loop():
    V, F = _ico(4, r=0.1)
    B, bases = _cap_pyramids(r=0.1, polar_deg=35)
    head = V[F].mean(1)[:, 2] > -0.02
    inside, keep = body_cut(V, F, head, B, bases)
    # the inside vertices are exactly those in the cap cone (hexagonal, inscribed in 35 deg)
    polar = np.degrees(np.arccos(np.clip(V[:, 2] / np.linalg.norm(V, axis=1), -1, 1)))
    assert inside[polar < 30].all()  # the hexagon's inscribed cone is ~31.6 deg
    assert not inside[polar > 35.5].any()
    dropped = ~keep
    assert dropped.sum() > 50
    assert (V[F[dropped]][:, :, 2] > 0.07).all()  # a cap near +z only
    Fk = F[keep]
    loops = topology.boundary_loops(Fk)
    assert len(loops) == 1
    assert topology.is_edge_manifold(Fk) and topology.euler_characteristic(Fk) == 1
    n, lab = topology.connected_components(Fk, len(V))
    assert len(np.unique(lab[np.unique(Fk)])) == 1


def test_body_cut_ignores_everything_outside_the_head_faces():
    V, F = _ico(4, r=0.1)
    B, up = _cap_pyramids(axis=+1)
    _, down = _cap_pyramids(axis=-1)
    bases = np.concatenate([up, down])
    head = guillotine(V, F, [0, 0, 0], [0, 0, 1])
    inside, keep = body_cut(V, F, head, B, bases)
    assert not inside[V[:, 2] < 0].any()  # the lower cone is infinite too, but not head
    assert keep[V[F].mean(1)[:, 2] < 0].all()
    assert (~keep).sum() > 50


def test_template_mask_keeps_faces_with_all_vertices_inside():
    V, F = _ico(3, r=0.1)
    B, bases = _cap_pyramids(r=0.1, polar_deg=40)
    inside, keep = template_mask(V, F, B, bases)
    np.testing.assert_array_equal(keep, inside[F].all(axis=1))
    assert keep.sum() > 10 and (~keep).sum() > 10
    assert len(topology.boundary_loops(F[keep])) == 1
    allowed = V[:, 0] > 0
    inside2, keep2 = template_mask(V, F, B, bases, allowed_vertices=allowed)
    np.testing.assert_array_equal(inside2, inside & allowed)
    assert keep2.sum() < keep.sum()


def test_refine_then_cut_pipeline_on_a_sphere_body():
    """The stages chained as the pipeline does: guillotine, refine, snap, cut."""
    V, F = _ico(3, r=0.1)
    B, bases = _cap_pyramids(r=0.1, polar_deg=35)
    cps = np.unique(bases.reshape(-1, 3), axis=0) * 1.03  # triangulated a bit off the surface
    lowest = cps[np.argmin(cps[:, 2])]
    head = guillotine(V, F, lowest - [0, 0, 0.03], [0, 0, 1])
    head = head_region(V, F, head, cps)
    e0 = mesh.mean_edge_length(V, F[head])
    V2, F2, head2, parent = refine_to_edge_length(V, F, head, e0 / 2)
    # triangles entirely below the plane are untouched (same vertices, same positions)
    below = ((V[F][:, :, 2] - (lowest[2] - 0.03)) <= 0).all(axis=1)
    nchild = np.bincount(parent, minlength=len(F))
    assert below.sum() > 100 and np.all(nchild[below] == 1)
    rows = np.flatnonzero(below[parent])
    np.testing.assert_array_equal(F2[rows], F[parent[rows]])
    assert np.array_equal(V2[: len(V)], V)
    external = np.ones(len(cps), bool)
    external[np.argmax(cps[:, 2])] = False  # the pole is internal
    snapped = snap_external(cps, external, V2, F2, face_mask=head2)
    sub = trimesh.Trimesh(V2, F2, process=False)
    assert trimesh.proximity.closest_point(sub, snapped[external])[1].max() < 1e-12
    _, keep = body_cut(V2, F2, head2, B, bases)
    assert len(topology.boundary_loops(F2[keep])) == 1
    mesh.validate(mesh.Mesh(V2, F2), require=("manifold", "closed", "oriented"))


def test_body_scale_known_answers():
    """guillotine, head_region, snap, body_cut and closest_points on an 82k-face sphere (a body's size).

    A sphere of radius 0.1 and a fan of 40 pyramids whose base vertices lie on it
    at 35 degrees from the pole; the answers are known in closed form.  (Their
    speed is measured in ``benchmarks/bench_kernels.py``.)
    """
    V, F = _ico(6, r=0.1)
    B, bases = _cap_pyramids(r=0.1, polar_deg=35, n_ring=40)
    cps = np.unique(bases.reshape(-1, 3), axis=0)
    head = guillotine(V, F, [0, 0, 0.07], [0, 0, 1])
    np.testing.assert_array_equal(head, (V[F][:, :, 2] > 0.07).all(axis=1))
    assert head_region(V, F, head, cps).tolist() == head.tolist()  # a cap is one piece
    snapped = snap_external(cps, np.ones(len(cps), bool), V, F, face_mask=head)
    Q, face, dist = closest_points(cps, V, F)
    np.testing.assert_array_equal(snapped, Q)  # the cap holds every CP's closest face
    assert head[face].all()
    # on the surface: within the sphere's sagitta (edge^2 / 8r) inside the true radius
    sag = mesh.mean_edge_length(V, F) ** 2 / (8 * 0.1)
    r = np.linalg.norm(Q, axis=1)
    assert np.all(r <= 0.1 + 1e-12) and np.all(r >= 0.1 - 1.5 * sag)
    np.testing.assert_allclose(dist, np.linalg.norm(cps - Q, axis=1), atol=1e-15)
    inside, keep = body_cut(V, F, head, B, bases)
    # the union of the cones is a 40-sided pyramid: its edges at 35 degrees, its faces' middles at 34.92
    polar = np.degrees(np.arccos(np.clip(V[:, 2] / np.linalg.norm(V, axis=1), -1, 1)))
    assert inside[polar < 34.9].all() and not inside[polar > 35.0 + 1e-6].any()
    np.testing.assert_array_equal(~keep, head & inside[F].any(axis=1))
    loops = topology.boundary_loops(F[keep])
    assert len(loops) == 1 and topology.euler_characteristic(F[keep]) == 1
