"""Inputs trial 15 (session 12) found mishandled: a body whose coordinates were rounded to 1 cm (an internal error
after 86 s), two nearly parallel photographs (30 warning lines, then an invalid result), and the NaN rows the
hull pull took from a degenerate hull."""

import numpy as np
import pytest
import trimesh

from facelift.errors import CaseError


def test_a_body_rounded_to_a_centimetre_is_refused_in_one_line(tmp_path):
    from conftest import write_mini_case

    from facelift.io.case import load_case

    p = write_mini_case(tmp_path / "r")
    body = trimesh.load(p.parent / "body.ply", process=False)
    load_case(p)  # as written: fine
    V = np.round(np.asarray(body.vertices) / 0.02) * 0.02  # coordinates with too few digits
    trimesh.Trimesh(V, body.faces, process=False).export(p.parent / "body.ply")
    with pytest.raises(CaseError, match=r"body 'body.ply': \d+ of \d+ triangles \(\d+ %\) have no area: its "
                                        r"coordinates look rounded to 20 mm"):
        load_case(p)


def test_nearly_parallel_photographs_are_refused_in_one_line():
    from facelift.api import MIN_MEDIAN_RAY_ANGLE_DEG, _check_baseline
    from facelift.surgery.triangulate import Triangulation

    def tri(angles):
        k = len(angles)
        return Triangulation(tuple(f"c{i}" for i in range(k)), ("a", "b"), np.zeros((k, 3)), np.zeros((k, 2)),
                             np.asarray(angles, float))

    with pytest.raises(CaseError, match=r"case.json: cameras: the photographs are nearly parallel: .* median 4.0 degrees"):
        _check_baseline(tri([4.0] * 20), "case.json")
    _check_baseline(tri([MIN_MEDIAN_RAY_ANGLE_DEG + 20] * 20), "case.json")  # a rig 25 degrees apart: fine
    _check_baseline(tri([4.0, 4.0, 60.0]), "case.json")  # too few CPs to say


def test_the_hull_pull_skips_vertices_whose_hull_point_is_undefined():
    from facelift.surgery.deform import outward_pull, slice_tightness

    s = trimesh.creation.icosphere(3)
    V, F = np.asarray(s.vertices) * 0.075, np.asarray(s.faces, np.int64)
    u = V / np.linalg.norm(V, axis=1, keepdims=True)
    S, C, N = np.linalg.norm(V, axis=1) - 0.080, u * 0.080, u.copy()
    t = slice_tightness(V, F, (0.0, 0.0, 1.0))[0]
    kw = dict(tol=0.001, spread=0.008, max_pull=0.006, cp_radius=0.006)
    ref = outward_pull(V, F, S, C, N, t, 0.001, V[[0]], **kw)
    bad = np.argmax(np.linalg.norm(V - V[0], axis=1))
    C[bad], N[bad] = np.nan, np.nan  # a zero-area hull face's normal
    D = outward_pull(V, F, S, C, N, t, 0.001, V[[0]], **kw)
    assert np.all(np.isfinite(D))
    assert np.linalg.norm(D[bad]) > 0  # carried by its neighbours (no pull of its own)
    far = np.linalg.norm(V - V[bad], axis=1) > 0.05
    np.testing.assert_allclose(D[far], ref[far], atol=2e-4)  # the rest of the mask pulled as before
