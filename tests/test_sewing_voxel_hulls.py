"""The face arrives whole on raw and blurred voxel hulls: the repair stage cuts no mask face (issue 9, item 3).

Root causes, each fixed upstream and tested here:

* the body cut left strips of body under the mask's edge where the surface
  runs along the pyramids' rays (:func:`facelift.surgery.cut.body_under_mask`);
* the shore adaptation pushed neighbouring mask-shore vertices along the
  stepped normals of a voxel hull in crossing directions and twisted the
  holes (the fill guard of :func:`facelift.surgery.holes.adapt_shores`);
* long holes whose shores nearly touch in the middle were triangulated by
  chords reaching across the neck, through the mask (the split fallbacks of
  :func:`facelift.surgery.holes.fill_holes`);
* by the jaw the mask's edge reaches the guillotine plane, and body faces
  just below it (never head faces, so never cut) lay under the mask or were
  crossed by it (:func:`facelift.surgery.cut.body_at_mask_edge`; crops of
  captures u41 and c004_p5_n2 in ``tests/data/seam_crops.npz``).

The end-to-end checks synthesise two captures of the robustness sweep
(``benchmarks/bench_robustness.py``: c021, raw 8 mm; c022, blurred 10 mm
with 3 mm bumps) that lost 29 and 112 mask faces to the repair before (now none).
"""

from __future__ import annotations

import numpy as np
import pytest

from pathlib import Path

from facelift.geometry.intersections import self_intersections
from facelift.surgery.cut import body_at_mask_edge, body_crossing_mask, body_under_mask

CROPS = Path(__file__).resolve().parent / "data" / "seam_crops.npz"


def _grid(nx, ny, x0, x1, y0, y1, z):
    xs, ys = np.linspace(x0, x1, nx), np.linspace(y0, y1, ny)
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    V = np.stack([X.ravel(), Y.ravel(), np.full(X.size, z)], axis=1)
    i = np.arange(nx - 1)[:, None] * ny + np.arange(ny - 1)[None, :]
    i = i.ravel()
    F = np.concatenate([np.stack([i, i + ny, i + ny + 1], 1), np.stack([i, i + ny + 1, i + 1], 1)])
    return V, F


def test_body_under_mask_finds_the_covered_strip_only():
    V, F = _grid(21, 11, 0.0, 0.2, 0.0, 0.1, 0.0)  # body, 1 cm squares
    MV, MF = _grid(9, 11, -0.003, 0.077, -0.001, 0.101, 0.002)  # mask 2 mm above, up to x = 7.7 cm
    head = np.ones(len(F), bool)
    under = body_under_mask(V, F, head, MV, MF, 0.01)
    xmax = V[F].max(axis=1)[:, 0]
    xmin = V[F].min(axis=1)[:, 0]
    # a face with a vertex strictly under the mask's interior goes; a face wholly beyond its edge stays
    assert under[xmin < 0.07 - 1e-9].all()
    assert not under[xmin > 0.077].any()
    # only faces that may be cut, and only within tol
    assert not body_under_mask(V, F, np.zeros(len(F), bool), MV, MF, 0.01).any()
    assert not body_under_mask(V, F, head, MV, MF, 0.001).any()
    # a body point beyond the border projects onto the border: not under, however near
    assert not under[(xmin >= 0.08)].any() and (xmax > 0).all()


def test_body_crossing_mask_finds_the_faces_the_mask_passes_through():
    V, F = _grid(21, 11, 0.0, 0.2, 0.0, 0.1, 0.0)  # body, 1 cm squares
    MV, MF = _grid(7, 11, 0.05, 0.0795, -0.001, 0.101, 0.0)
    MV[:, 2] = 0.2 * (MV[:, 0] - 0.075)  # the mask's edge dips through the body along x = 7.5 cm
    xmin = V[F].min(axis=1)[:, 0]
    column = np.isclose(xmin, 0.07)  # the faces the line x = 7.5 cm runs through
    hit = body_crossing_mask(V, F, np.ones(len(F), bool), MV, MF)
    assert column.sum() == 20 and (hit == column).all()
    # only the faces asked about; none where every mask face is at a contact (snapped CPs)
    some = np.arange(len(F)) % 2 == 0
    assert (body_crossing_mask(V, F, some, MV, MF) == (column & some)).all()
    assert not body_crossing_mask(V, F, np.ones(len(F), bool), MV, MF, contacts=np.arange(len(MV))).any()
    # 2 mm higher, it crosses the column before; 6 mm higher it passes over the body (1 mm above)
    assert (body_crossing_mask(V, F, np.ones(len(F), bool), MV + [0, 0, 0.002], MF) == np.isclose(xmin, 0.06)).all()
    assert not body_crossing_mask(V, F, np.ones(len(F), bool), MV + [0, 0, 0.006], MF).any()


def _crop(name):
    d = np.load(CROPS)
    g = {k: d[f"{name}_{k}"] for k in ("V", "F", "head", "keep", "MV", "MF", "contacts", "tol")}
    g["F"], g["MF"], g["contacts"] = (g[k].astype(np.int64) for k in ("F", "MF", "contacts"))
    return g


def _mask_contacts(g, keep):
    """Kept body faces of the crop through a mask face (not at a snapped CP), and under the mask's interior."""
    V, F, MV = g["V"], g["F"], g["MV"]
    MF = g["MF"][~np.isin(g["MF"], g["contacts"]).any(axis=1)]
    W, G = np.vstack([V, MV]), np.vstack([F[keep], MF + len(V)])
    pairs = self_intersections(W, G, faces=np.arange(len(G)) >= keep.sum())
    side = pairs >= keep.sum()
    crossing = int((side[:, 0] != side[:, 1]).sum())
    under = int((keep & body_under_mask(V, F, np.ones(len(F), bool), MV, g["MF"], float(g["tol"]))).sum())
    return crossing, under


@pytest.mark.parametrize("name, crossing_before, under_before", [("u41", 5, 15), ("c004", 0, 13)])
def test_the_cut_leaves_no_body_face_under_or_through_the_mask_edge(name, crossing_before, under_before):
    # the body and the mask at the cut, around the seam where the repair cut 15 (capture u41, raw 10 mm,
    # 2 photographs) and 12 (sweep c004_p5_n2, decimated 5 mm) mask faces out
    g = _crop(name)
    V, F, head, keep = g["V"], g["F"], g["head"], g["keep"]
    before = keep & ~body_under_mask(V, F, head, g["MV"], g["MF"], float(g["tol"]))  # head faces only
    assert _mask_contacts(g, before) == (crossing_before, under_before)
    after = keep & ~body_at_mask_edge(V, F, head, keep, g["MV"], g["MF"], float(g["tol"]), contacts=g["contacts"])
    assert _mask_contacts(g, after) == (0, 0)
    assert (after <= before).all() and after.sum() >= before.sum() - 20  # a strip goes, not the neck


@pytest.fixture(scope="module")
def voxel_cases(tmp_path_factory):
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    import bench_robustness as br

    root = tmp_path_factory.mktemp("voxel")
    rows = {r["config"]: r for r in br.configurations(26, 4)}
    out = {}
    for name in ("c021_p2_n1", "c022_p3_n2"):
        row = rows[name]
        out[name] = br.run_config(root, row)
    return out


@pytest.mark.slow
@pytest.mark.parametrize("name", ["c021_p2_n1", "c022_p3_n2"])
def test_repair_removes_no_mask_face_on_voxel_hulls(voxel_cases, name):
    r = voxel_cases[name]
    assert r["outcome"] == "valid", r.get("independent")
    assert r["independent"]["fill_patches_in_mask"] == []
    # c022 lost 112 mask faces (and was INVALID: a patch inside the face), then 5 at the throat
    assert r["mask_repair"]["mask_faces_removed"] == 0, r["mask_repair"].get("mask_faces_removed_at")
