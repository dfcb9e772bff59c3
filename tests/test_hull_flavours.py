"""Every kind of visual hull studios ship: flavours, safe subdivision on each, sliver repair, the verdict.

Small hulls of a bumpy head-sized blob (seconds); the end-to-end subset at the
bottom synthesises two captures (slow).
"""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from facelift.capture.vh import HULL_FLAVOURS, carve, mesh_grid, studio_ring
from facelift.errors import MeshError
from facelift.geometry.intersections import self_intersections
from facelift.geometry.quality import mesh_checks
from facelift.geometry.mesh import Mesh
from facelift.geometry.topology import euler_characteristic
from facelift.surgery.subdivide import FALLBACK, refine_region, repair_slivers, safe_butterfly_subdivide

VOXEL = 0.02
#: the flavours synth checks as closed manifolds ("raw-decimated" is what a user's decimator leaves: folds kept,
#: repaired by the case loader: tests/test_decimated_hull.py)
MANIFOLD_FLAVOURS = tuple(h for h in HULL_FLAVOURS if h != "raw-decimated")


def _exact_pairs(V, F) -> np.ndarray:
    """Independent check: libigl's exact self-intersection finder."""
    import igl.predicates

    _, pairs, _ = igl.predicates.find_self_intersections(np.ascontiguousarray(V, dtype=np.float64),
                                                         np.ascontiguousarray(F, dtype=np.int64), False)
    return np.asarray(pairs).reshape(-1, 2)


@pytest.fixture(scope="module")
def grid():
    """A carved grid of a head-sized blob with a nose and ripples, seen by a studio ring."""
    from facelift.viz.render import silhouette

    m = trimesh.creation.icosphere(subdivisions=4, radius=0.25)
    V = np.asarray(m.vertices)
    u = V / np.linalg.norm(V, axis=1, keepdims=True)
    r = 1 + 0.25 * np.exp(-((u - [0, -1, 0.2]) ** 2).sum(1) / 0.05) + 0.06 * np.sin(7 * u[:, 0]) * np.sin(5 * u[:, 2])
    V = V * r[:, None] * [1.0, 1.0, 1.3] + [0, 0, 1.0]
    F = np.asarray(m.faces, np.int64)
    ring = studio_ring(12)
    sils = [silhouette(V, F, c) for c in ring]
    lo, hi = V.min(0) - 0.05, V.max(0) + 0.05
    return carve(ring, sils, np.stack([lo, hi]), VOXEL)


@pytest.fixture(scope="module")
def hulls(grid):
    return {h: mesh_grid(grid, hull=h) for h in HULL_FLAVOURS}


def _head(mesh):
    """The top part (a 'head'), as the region to refine."""
    return mesh.V[mesh.F].mean(axis=1)[:, 2] > 1.0


@pytest.mark.parametrize("flavour", MANIFOLD_FLAVOURS)
def test_every_flavour_is_a_closed_oriented_manifold(hulls, flavour):
    c = mesh_checks(hulls[flavour].V, hulls[flavour].F, self_intersections=False)
    assert c["closed"] and c["edge_manifold"] and c["vertex_manifold"] and c["oriented"]
    assert c["components"] == 1 and c["euler_characteristic"] == 2


def test_flavours_differ_as_advertised(grid, hulls):
    # marching cubes puts every vertex on a grid edge (two integer grid coordinates; it works in float32)
    def frac(h):
        g = (hulls[h].V - grid.origin) / grid.voxel
        f = np.abs(g - np.round(g))
        return f, (f < 1e-4).sum(axis=1) >= 2

    f, on_edges = frac("raw")
    assert on_edges.all()
    # raw: binary occupancy, so every vertex is at the middle of its grid edge -- voxel steps
    assert np.allclose(f.max(axis=1), 0.5, atol=1e-4)
    # blur: on the grid edges too, but anywhere along them (slivers where a vertex nears a grid point)
    f, on_edges = frac("blur")
    assert on_edges.all() and np.mean(np.abs(f.max(axis=1) - 0.5) < 1e-3) < 0.5
    q = mesh_checks(hulls["blur"].V, hulls["blur"].F, self_intersections=False)
    assert q["min_angle_deg"] < 5.0
    # taubin and laplacian are smoothed (vertices move off the grid edges)
    for h in ("taubin", "laplacian"):
        assert np.mean(frac(h)[1]) < 0.1
    # decimated: about half the triangles of the Taubin hull; raw-decimated: of the raw one
    assert 0.4 < hulls["decimated"].n_faces / hulls["taubin"].n_faces < 0.6
    assert 0.4 < hulls["raw-decimated"].n_faces / hulls["raw"].n_faces < 0.6


def test_lorensen_and_bad_options(grid):
    try:
        m = mesh_grid(grid, hull="raw", mc_method="lorensen")
    except MeshError as e:  # classic marching cubes may crack at ambiguous faces: then it says so
        assert "visual hull" in str(e)
    else:
        c = mesh_checks(m.V, m.F, self_intersections=False)
        assert c["closed"] and c["edge_manifold"] and c["oriented"]
    with pytest.raises(ValueError, match="hull"):
        mesh_grid(grid, hull="smooth")
    with pytest.raises(ValueError, match="mc_method"):
        mesh_grid(grid, mc_method="dual")


#: 4^3 voxels of a raw 9 mm hull (sweep capture c007) on which Lewiner marching cubes resolves an ambiguous
#: cube face differently in the two cubes sharing it: two pairs of coincident, oppositely wound triangles (3 edges with 4 faces)
MEMBRANE_VOXELS = np.array(
    [[[0, 0, 0, 1], [0, 0, 0, 1], [0, 0, 1, 1], [1, 1, 1, 1]],
     [[0, 0, 0, 1], [0, 0, 1, 1], [0, 1, 0, 1], [0, 1, 1, 1]],
     [[0, 0, 0, 1], [0, 0, 0, 1], [0, 0, 1, 1], [0, 0, 1, 1]],
     [[0, 0, 0, 0], [0, 0, 0, 1], [0, 0, 1, 1], [1, 1, 1, 1]]], dtype=bool)


def test_raw_hull_drops_lewiner_membranes():
    from skimage.measure import marching_cubes

    from facelift.capture.vh import VoxelGrid
    from facelift.geometry.topology import edge_groups

    field = np.pad(MEMBRANE_VOXELS.astype(np.float32), 1)
    v, f, _, _ = marching_cubes(field, level=0.5, method="lewiner", allow_degenerate=False)
    assert (edge_groups(f.astype(np.int64), len(v)).count == 4).sum() == 3  # the defect is still in skimage
    sdf = np.where(MEMBRANE_VOXELS, 0.01, -0.01).astype(np.float32)
    m = mesh_grid(VoxelGrid(sdf=sdf, origin=np.zeros(3), voxel=0.01), hull="raw")
    c = mesh_checks(m.V, m.F, self_intersections=False)
    assert c["closed"] and c["edge_manifold"] and c["vertex_manifold"] and c["oriented"]
    assert m.n_faces == len(f) - 4  # exactly the two pairs went (they share an edge)
    assert trimesh.Trimesh(m.V, m.F, process=False).volume > 0


# --------------------------------------------------------------------------
# subdivision that never folds


@pytest.mark.parametrize("flavour", MANIFOLD_FLAVOURS)
def test_safe_refinement_adds_no_self_intersection(hulls, flavour):
    h = hulls[flavour]
    region = _head(h)
    e0 = np.linalg.norm(h.V[h.F[:, 0]] - h.V[h.F[:, 1]], axis=1).mean()
    r = refine_region(h.V, h.F, region, e0 / 1.9, max_levels=1)
    assert r.levels == 1 and np.array_equal(r.V[: h.n_vertices], h.V)
    assert len(_exact_pairs(r.V, r.F)) == len(_exact_pairs(h.V, h.F)) == 0
    assert len(self_intersections(r.V, r.F)) == 0
    c = mesh_checks(r.V, r.F, self_intersections=False)
    assert c["closed"] and c["edge_manifold"] and c["oriented"] and c["euler_characteristic"] == 2
    s = r.summary()
    assert s["butterfly"] + s["fallback_limited"] + s["fallback_linear"] == s["new_vertices"] > 0
    if flavour in ("taubin", "laplacian"):  # smooth hulls keep the paper's butterfly everywhere
        assert s["fallback_linear"] == 0 and s["fallback_limited"] == 0


def test_plain_butterfly_folds_on_blurred_and_decimated_hulls(hulls):
    """Why the safe rule exists: the plain scheme folds these hulls (and the safe one does not)."""
    for flavour in ("blur", "decimated"):
        h = hulls[flavour]
        e0 = np.linalg.norm(h.V[h.F[:, 0]] - h.V[h.F[:, 1]], axis=1).mean()
        plain = refine_region(h.V, h.F, _head(h), e0 / 1.9, max_levels=1, safe=False)
        safe = refine_region(h.V, h.F, _head(h), e0 / 1.9, max_levels=1)
        assert len(_exact_pairs(plain.V, plain.F)) > 0
        assert len(_exact_pairs(safe.V, safe.F)) == 0
        assert safe.linear + safe.limited > 0


def test_linear_vertices_are_midpoints_and_limited_ones_are_capped(hulls):
    h = hulls["blur"]
    V2, F2, fp, ne, rule = safe_butterfly_subdivide(h.V, h.F, _head(h), max_displacement=0.2)
    new = V2[h.n_vertices:]
    mid = 0.5 * (h.V[ne[:, 0]] + h.V[ne[:, 1]])
    L = np.linalg.norm(h.V[ne[:, 1]] - h.V[ne[:, 0]], axis=1)
    lin = rule == FALLBACK["linear"]
    assert lin.any() and np.allclose(new[lin], mid[lin], atol=1e-15)
    d = np.linalg.norm(new - mid, axis=1)
    assert np.all(d <= 0.2 * L + 1e-12)
    assert np.any(rule == FALLBACK["butterfly"])


def test_safe_rule_keeps_butterfly_positions_on_a_smooth_sphere():
    from facelift.surgery.subdivide import butterfly_subdivide

    m = trimesh.creation.icosphere(3)
    V, F = np.asarray(m.vertices), np.asarray(m.faces, np.int64)
    mask = V[F].mean(1)[:, 2] > 0
    a = butterfly_subdivide(V, F, mask)
    b = safe_butterfly_subdivide(V, F, mask)
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
    assert np.all(b[4] == FALLBACK["butterfly"])


# --------------------------------------------------------------------------
# slivers of the input head


def test_repair_slivers_on_the_blurred_hull(hulls):
    h = hulls["blur"]
    region = _head(h)
    V2, F2, r2, counts = repair_slivers(h.V, h.F, region, min_angle_deg=5.0)
    assert counts["slivers_before"] > 0 and counts["slivers_after"] == 0
    assert counts["collapsed"] + counts["flipped"] > 0
    assert len(V2) == h.n_vertices and len(F2) == len(r2)
    c = mesh_checks(V2, F2, self_intersections=False)
    assert c["closed"] and c["edge_manifold"] and c["vertex_manifold"] and c["oriented"]
    assert euler_characteristic(F2) == euler_characteristic(h.F)
    assert len(_exact_pairs(V2, F2)) == 0
    # faces away from the region are untouched (same corners, same positions)
    far = np.flatnonzero(h.V[h.F].mean(axis=1)[:, 2] < 0.95)
    kept = {tuple(x) for x in np.round(V2[F2[~r2]].reshape(len(F2[~r2]), -1), 12).tolist()}
    assert all(tuple(x) in kept for x in np.round(h.V[h.F[far]].reshape(len(far), -1), 12).tolist())
    # nothing to do on a good mesh
    Vt, Ft, rt, ct = repair_slivers(hulls["taubin"].V, hulls["taubin"].F, _head(hulls["taubin"]), min_angle_deg=5.0)
    if ct["slivers_before"] == 0:
        assert np.array_equal(Ft, hulls["taubin"].F) and np.array_equal(Vt, hulls["taubin"].V)


# --------------------------------------------------------------------------
# the verdict: compared with the input body, by geometry


def _two_spheres():
    """Two overlapping spheres as one mesh: an input body with self-intersections (on the +x side)."""
    a = trimesh.creation.icosphere(2, radius=0.1)
    Va, Fa = np.asarray(a.vertices), np.asarray(a.faces, np.int64)
    V = np.vstack([Va, Va + [0.15, 0, 0]])
    F = np.vstack([Fa, Fa + len(Va)])
    return Mesh(V, F)


def test_inherited_pairs_are_found_by_geometry_not_labels():
    from facelift.surgery.verdict import confirmed_pairs as _confirmed_pairs, inherited_pairs as _inherited_pairs

    body = _two_spheres()
    pin, _ = _confirmed_pairs(body.V, body.F, self_intersections(body.V, body.F))
    assert len(pin) > 0
    # the result is the body as it was, faces reordered: every pair inherited
    perm = np.random.default_rng(0).permutation(body.n_faces)
    same = Mesh(body.V, body.F[perm])
    p = self_intersections(same.V, same.F)
    assert _inherited_pairs(same, body, p, pin).all()
    # a vertex of an intersecting face pushed out: the pairs of its faces are new
    V = np.array(body.V)
    v = int(body.F[pin[0, 0], 0])
    V[v] *= 1.05
    moved = Mesh(V, body.F)
    p2 = self_intersections(moved.V, moved.F)
    inh = _inherited_pairs(moved, body, p2, pin)
    touches = np.isin(moved.F[p2], v).any(axis=(1, 2)) if len(p2) else np.zeros(0, bool)
    assert touches.any() and not inh[touches].any() and inh[~touches].all()


def test_confirmed_pairs_drop_pairs_only_within_tolerance():
    from facelift.surgery.verdict import confirmed_pairs as _confirmed_pairs

    # two triangles sharing a vertex, the second lying flat on the first's plane, 1e-12 above it
    V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [-1, 0, 1e-12], [0, -1, 1e-12]], float)
    F = np.array([[0, 1, 2], [0, 3, 4]])
    fake = np.array([[0, 1]])
    kept, touching = _confirmed_pairs(V, F, fake)
    assert len(kept) == 0 and touching == 1
    # a real crossing is kept
    V2 = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0.2, 0.2, -0.5], [0.3, 0.2, 0.5], [0.2, 0.3, 0.5]], float)
    F2 = np.array([[0, 1, 2], [3, 4, 5]])
    kept, touching = _confirmed_pairs(V2, F2, np.array([[0, 1]]))
    assert len(kept) == 1 and touching == 0


def test_fill_patches_in_mask_are_detected():
    from facelift.surgery.pipeline import FACE_KIND
    from facelift.surgery.verdict import fill_patches_in_mask as _fill_patches_in_mask

    m = trimesh.creation.icosphere(2)
    F = np.asarray(m.faces, np.int64)
    c = np.asarray(m.vertices)[F].mean(1)
    kind = np.where(c[:, 2] > 0, FACE_KIND["mask"], FACE_KIND["body"]).astype(np.int8)
    assert _fill_patches_in_mask(F, kind) == []
    island = np.flatnonzero(np.linalg.norm(c - [0, 0, 1], axis=1) < 0.25)
    kind[island] = FACE_KIND["fill"]
    assert _fill_patches_in_mask(F, kind) == [len(island)]
    shore = np.flatnonzero(np.abs(c[:, 2]) < 0.1)
    kind2 = kind.copy()
    kind2[shore] = FACE_KIND["fill"]  # a fill on the shore touches the body: not an island
    assert _fill_patches_in_mask(F, kind2) == [len(island)]


# --------------------------------------------------------------------------
# end to end: the sweep's subset (two hull flavours, one with bumps, clicks only)


def _fill_islands(F, kind):
    """Independent of the pipeline's helper: fill faces whose edge-neighbourhood (flood fill) meets only mask."""
    from collections import defaultdict

    by_edge = defaultdict(list)
    for f, (a, b, c) in enumerate(F.tolist()):
        for u, v in ((a, b), (b, c), (c, a)):
            by_edge[(min(u, v), max(u, v))].append(f)
    nb = defaultdict(set)
    for fs in by_edge.values():
        for f in fs:
            nb[f].update(g for g in fs if g != f)
    seen, out = set(), []
    for f0 in np.flatnonzero(kind == 3).tolist():
        if f0 in seen:
            continue
        comp, stack, border = [], [f0], set()
        seen.add(f0)
        while stack:
            f = stack.pop()
            comp.append(f)
            for g in nb[f]:
                if kind[g] == 3 and g not in seen:
                    seen.add(g)
                    stack.append(g)
                elif kind[g] != 3:
                    border.add(int(kind[g]))
        if border == {1}:
            out.append(len(comp))
    return out


@pytest.fixture(scope="module")
def rough_captures(tmp_path_factory):
    from facelift.capture.synth import synthesize

    root = tmp_path_factory.mktemp("rough")
    out = {}
    for name, kw in (("raw_12mm", dict(seed=3, voxel=0.012, hull="raw")),
                     ("blur_10mm_bumps", dict(seed=4, voxel=0.010, hull="blur", bumps=0.003))):
        synthesize(root / name, min_views=0, **kw)
        out[name] = root / name
    return out


@pytest.mark.slow
@pytest.mark.parametrize("name", ["raw_12mm", "blur_10mm_bumps"])
def test_rough_hull_gives_a_valid_result_no_worse_than_its_input(rough_captures, name):
    from facelift.evaluation.bench import load_ground_truth
    from facelift.evaluation.evaluate import face_errors
    from facelift.io.case import load_case
    from facelift.surgery.pipeline import run

    case = load_case(rough_captures[name] / "case.json")
    res = run(case)
    assert res.ok, res.report["checks"]
    m = res.mesh
    c = mesh_checks(m.V, m.F, self_intersections=False)
    assert c["closed"] and c["edge_manifold"] and c["vertex_manifold"] and c["oriented"]
    assert len(_exact_pairs(m.V, m.F)) <= len(_exact_pairs(case.body.V, case.body.F))
    assert _fill_islands(m.F, res.face_kind) == []
    assert res.report["counts"]["mask_repair"]["tangled_pairs_left"] == 0
    sub = res.report["counts"]["subdivision"]
    # the default refines by midpoints (pipeline.REFINE_SCHEME): the body's surface kept, no fallback needed
    assert sub["scheme"] == "midpoint" and sub["midpoint"] == sub["new_vertices"] > 0
    assert sub["fallback_limited"] + sub["fallback_linear"] == 0
    gt = load_ground_truth(rough_captures[name], case)
    ev = face_errors(case.template, gt, m, case.body, cameras=list(case.cameras.values()))
    assert ev["result"]["mean_mm"] < 0.6 * ev["input"]["mean_mm"]


@pytest.mark.slow
def test_two_photographs_clicks_only_are_refused_in_one_line_or_valid(rough_captures, tmp_path):
    from facelift.capture.synth import derive_case
    from facelift.errors import FaceliftError
    from facelift.io.case import load_case
    from facelift.surgery.pipeline import run

    p = derive_case(rough_captures["blur_10mm_bumps"], tmp_path / "two", views=["face_left_30", "face_right_30"],
                    noise=1.0, seed=1)
    try:
        res = run(load_case(p))
    except FaceliftError as e:  # until one-view CPs are placed (issue 9, item 4): the CPs at fault are named
        msg = str(e)
        assert "\n" not in msg and "clicked in 1 view" in msg
    else:
        assert res.ok and len(_exact_pairs(res.mesh.V, res.mesh.F)) == 0


def test_verdict_allows_inherited_defects_only_away_from_the_face():
    from facelift.surgery.pipeline import FACE_KIND
    from facelift.surgery.verdict import verdict as _verdict

    m = trimesh.creation.icosphere(3, radius=0.1)
    V, F = np.array(m.vertices), np.asarray(m.faces, np.int64)
    c = V[F].mean(axis=1)

    def flatten(f):  # a zero-area face: one corner moved onto the opposite edge's midpoint
        W = V.copy()
        W[F[f, 0]] = 0.5 * (W[F[f, 1]] + W[F[f, 2]])
        return W

    kind = np.where(c[:, 2] > 0.07, FACE_KIND["mask"], FACE_KIND["body"]).astype(np.int8)
    cps = np.unique(F[kind == FACE_KIND["mask"]])[:3]
    south = int(np.argmin(c[:, 2]))
    body = Mesh(flatten(south), F)
    ok = _verdict(body, body, kind, cps, body.V[cps], near_face=0.03)
    assert ok["degenerate_faces_area"] >= 1 and ok["degenerate_faces_inherited"] == ok["degenerate_faces_area"]
    assert ok["valid"] and ok["self_intersections_new"] == 0
    # the same defect next to the face is not let through
    north = int(np.flatnonzero((kind == FACE_KIND["body"]) & (c[:, 2] > 0.05))[0])
    body2 = Mesh(flatten(north), F)
    bad = _verdict(body2, body2, kind, cps, body2.V[cps], near_face=0.03)
    assert bad["degenerate_faces_near_face"] >= 1 and not bad["valid"]
    # a result that folds a face through another, where the input did not: new, invalid
    W = V.copy()
    W[F[south, 0]] = -1.3 * W[F[south, 0]]  # through the sphere and out at the other pole
    folded = _verdict(Mesh(V, F), Mesh(W, F), kind, cps, V[cps], near_face=0.03)
    assert folded["self_intersections_new"] > 0 and not folded["valid"]
