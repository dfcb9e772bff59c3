"""The hooded-lid flavour of the synthetic captures (issue 11: upper lids that are not MakeHuman's)."""

import json

import numpy as np
import pytest

from facelift.capture import makehuman as mh
from facelift.capture.subjects import _EYE_ANCHORS, hooded_lids, random_params, subject_vertices
from facelift.errors import InputError


@pytest.fixture(scope="module")
def person():
    return subject_vertices(random_params(3))


def test_no_strength_no_move(person):
    assert not hooded_lids(person, 0.0).any()


def test_the_fold_hangs_forward_and_down_over_the_lid(person):
    d = hooded_lids(person, 0.008) * 0.1  # metres
    n = np.linalg.norm(d, axis=1)
    assert 0.005 < n.max() <= 0.008 + 1e-12
    moved = n > 1e-4
    assert (d[moved, 1] < 0).all() and (d[moved, 2] > 0).all()  # down (MakeHuman y) and forward (z)
    assert not moved[mh.BODY_VERTICES:].any()  # eyeballs and every other helper stay
    cavity = np.unique(mh.load_base().quads[np.isin(mh.quad_part_labels(), mh.HEAD_CAVITY_LABELS)])
    assert not moved[cavity].any()  # the pockets' lining stays
    for inner, outer, apex, brow in _EYE_ANCHORS:
        assert n[[inner, outer, apex, brow]].max() < 1e-4  # the CPs' vertices: the margin, corners and brow stay
        # the moved skin lies between the margin and the brow, above the apex's margin height at most 2 cm away
        near = np.linalg.norm(person[:, [0, 2]] - person[apex, [0, 2]], axis=1) < 0.25
        assert n[near].max() > 0.004
    far = np.linalg.norm(person[: mh.BODY_VERTICES] - person[_EYE_ANCHORS[0][2]], axis=1) > 0.45  # 4.5 cm
    far &= np.linalg.norm(person[: mh.BODY_VERTICES] - person[_EYE_ANCHORS[1][2]], axis=1) > 0.45
    assert n[: mh.BODY_VERTICES][far].max() < 1e-9


def test_the_hooded_head_crosses_itself_nowhere_new(person):
    from facelift.geometry.intersections import self_intersections

    F = mh.body_triangles()
    V0 = person[: mh.BODY_VERTICES] * 0.1
    near = np.linalg.norm(V0 - V0[_EYE_ANCHORS[0][2]], axis=1) < 0.08  # 8 cm round the left lid: both eyes
    sub = F[near[F].all(axis=1)]
    assert len(sub) > 1000
    base = {tuple(p) for p in self_intersections(V0, sub)}  # MakeHuman's own (the lashes' ring, the mouth's pocket)
    for strength in (0.008, 0.012):
        V = (person + hooded_lids(person, strength))[: mh.BODY_VERTICES] * 0.1
        assert {tuple(p) for p in self_intersections(V, sub)} == base


def test_synth_refuses_bad_lids_in_one_line(tmp_path):
    from facelift.capture.synth import synthesize

    with pytest.raises(InputError, match="lids must be one of"):
        synthesize(tmp_path / "a", seed=1, lids="droopy")
    with pytest.raises(InputError, match="lid strength"):
        synthesize(tmp_path / "b", seed=1, lids="hooded", lid_strength=0.05)


def test_a_hooded_capture_says_so_and_moves_the_truth(tmp_path):
    from facelift.capture.synth import synthesize
    from facelift.io.meshes import read_mesh

    small = dict(voxel=0.02, image_size=384, n_ring=6, ring_photos=False, holdout=False, views=[-40, 0, 40])
    synthesize(tmp_path / "plain", seed=2, **small)
    synthesize(tmp_path / "hooded", seed=2, lids="hooded", lid_strength=0.006, **small)
    st = json.loads((tmp_path / "hooded" / "ground_truth" / "studio.json").read_text())
    assert st["lids"] == {"flavour": "hooded", "strength_m": 0.006}
    assert "lids" not in json.loads((tmp_path / "plain" / "ground_truth" / "studio.json").read_text())
    a = read_mesh(tmp_path / "plain" / "ground_truth" / "mesh.ply").V
    b = read_mesh(tmp_path / "hooded" / "ground_truth" / "mesh.ply").V
    moved = np.linalg.norm(np.asarray(a) - np.asarray(b), axis=1)
    assert 0.003 < moved.max() <= 0.006 + 1e-9
    assert (moved > 1e-4).sum() > 50
