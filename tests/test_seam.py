"""The seam pull (facelift.surgery.deform.seam_pull): the body meets the measured external CPs."""

from __future__ import annotations

import numpy as np
import pytest

from facelift.surgery.deform import SEAMS, polyline_closest, seam_pull, seam_pull_radii, seam_pullable

SQUARE = np.array([[0.0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]])


def test_polyline_closest_known_answers():
    P = np.array([[0.5, -0.2, 0.0], [1.3, 0.25, 0.0], [0.0, 0.5, 0.4], [0.5, 0.5, 0.0]])
    dist, seg, t = polyline_closest(P, SQUARE)
    np.testing.assert_allclose(dist, [0.2, 0.3, 0.4, 0.5])
    assert seg[:3].tolist() == [0, 1, 3]  # segment 3 closes the loop: (0, 1) -> (0, 0)
    np.testing.assert_allclose(t[:3], [0.5, 0.25, 0.5])
    assert seg[3] in (0, 1, 2, 3)  # the centre: all four equidistant


def _grid(n=41):
    x = np.linspace(-0.5, 1.5, n)
    X, Y = np.meshgrid(x, x)
    return np.column_stack([X.ravel(), Y.ravel(), np.zeros(X.size)])


def test_seam_pull_meets_the_measured_cps_and_fades_out():
    V = _grid()
    measured = SQUARE + np.array([[0, 0, -0.01], [0, 0, -0.02], [0, 0, 0.005], [0, 0, -0.01]])
    radius = 0.2
    out = seam_pull(V, np.ones(len(V), bool), SQUARE, measured, radius=radius)
    # the corners (grid vertices) land on the measured CPs exactly
    for q, x in zip(SQUARE, measured):
        i = int(np.argmin(np.linalg.norm(V - q, axis=1)))
        np.testing.assert_allclose(out[i], x, atol=1e-12)
    # halfway along a segment: the mean of its two ends' displacements
    i = int(np.argmin(np.linalg.norm(V - [0.5, 0.0, 0.0], axis=1)))
    np.testing.assert_allclose(out[i, 2], -0.015, atol=1e-12)
    # beyond the band nothing moves; inside it never more than the largest displacement
    dist, _, _ = polyline_closest(V, SQUARE)
    moved = np.linalg.norm(out - V, axis=1)
    assert np.all(moved[dist >= radius] == 0)
    assert moved.max() <= 0.02 + 1e-12
    assert np.all(moved[(dist > 0) & (dist < radius)] < 0.02)


def test_seam_pull_moves_only_the_region_and_nothing_when_measured_equals_snapped():
    V = _grid()
    region = V[:, 0] < 0.5
    measured = SQUARE + [0.0, 0.0, 0.01]
    out = seam_pull(V, region, SQUARE, measured, radius=0.3)
    assert np.all(out[~region] == V[~region])
    assert np.any(out[region] != V[region])
    np.testing.assert_array_equal(seam_pull(V, region, SQUARE, SQUARE, radius=0.3), V)


def test_seam_pullable_stops_where_the_pull_could_fold():
    """A CP more than half the band width off the body is not pulled; the steepest slope stays below 1."""
    measured = SQUARE + np.array([[0, 0, 0.009], [0, 0, 0.011], [0, 0, -0.2], [0, 0, 0.0]])
    assert seam_pullable(SQUARE, measured, 0.02).tolist() == [True, False, False, True]
    V = _grid(201)
    ok = seam_pullable(SQUARE, measured, 0.02)
    out = seam_pull(V, np.ones(len(V), bool), SQUARE, np.where(ok[:, None], measured, SQUARE), radius=0.02)
    # along a line leaving the seam at a corner the displacement's slope is at most 0.75
    line = np.flatnonzero((np.abs(V[:, 1]) < 1e-9) & (V[:, 0] < 0) & (V[:, 0] > -0.05))
    x, z = V[line, 0], out[line, 2]
    assert np.max(np.abs(np.diff(z) / np.diff(x))) <= 0.75 + 1e-9


def test_a_trusted_cp_far_off_the_body_is_pulled_over_a_wider_band_without_a_steeper_slope():
    """Trial 12: hair over the ears put the hull 25-32 mm outside a measured tragus; snapped, the face followed the
    hair. A trusted CP beyond seam_pullable's reach gets a band wide enough for the same slope (up to max_widen)."""
    measured = SQUARE + np.array([[0, 0, 0.02], [0, 0, 0.0], [0, 0, 0.02], [0, 0, 0.2]])
    trusted = np.array([True, True, False, True])
    R, ok = seam_pull_radii(SQUARE, measured, 0.02, trusted, max_widen=3.0)
    # CP 0: 20 mm off, needs 1.5 * 0.02 / 0.75 = 40 mm; CP 2 is as far but not trusted; CP 3 beyond max_widen
    np.testing.assert_allclose(R, [0.04, 0.02, 0.02, 0.02])
    assert ok.tolist() == [True, True, False, False]
    # nothing far off: every radius the given one, the same verdict as seam_pullable
    R0, ok0 = seam_pull_radii(SQUARE, SQUARE, 0.02, trusted)
    assert np.all(R0 == 0.02) and ok0.all()
    V = _grid(401)
    out = seam_pull(V, np.ones(len(V), bool), SQUARE, np.where(ok[:, None], measured, SQUARE), radius=R)
    i = int(np.argmin(np.linalg.norm(V - SQUARE[0], axis=1)))
    np.testing.assert_allclose(out[i], measured[0], atol=1e-12)  # the body passes through the far CP
    for line in (np.flatnonzero((np.abs(V[:, 1]) < 1e-9) & (V[:, 0] <= 0) & (V[:, 0] > -0.06)),  # across the band
                 np.flatnonzero((np.abs(V[:, 0]) < 1e-9) & (V[:, 1] <= 0) & (V[:, 1] > -0.06))):
        x = V[line, 0] + V[line, 1]
        z = out[line, 2]
        assert np.max(np.abs(np.diff(z) / np.diff(x))) <= 0.75 + 1e-9
        assert abs(z[np.argmax(x)] - 0.02) < 1e-12 and abs(z[np.argmin(x)]) < 1e-12  # full at the CP, none at 60 mm
    # a scalar radius and the same radius per CP move the body alike
    same = seam_pull(V, np.ones(len(V), bool), SQUARE, measured, radius=np.full(4, 0.2))
    np.testing.assert_allclose(same, seam_pull(V, np.ones(len(V), bool), SQUARE, measured, radius=0.2), atol=1e-15)
    with pytest.raises(ValueError, match="one per CP"):
        seam_pull(V, np.ones(len(V), bool), SQUARE, measured, radius=np.full(3, 0.2))


def test_seam_pull_refuses_bad_input():
    V = _grid(5)
    with pytest.raises(ValueError, match="radius"):
        seam_pull(V, np.ones(len(V), bool), SQUARE, SQUARE, radius=0.0)
    with pytest.raises(ValueError, match="cp_measured"):
        seam_pull(V, np.ones(len(V), bool), SQUARE, SQUARE[:3], radius=0.1)


def test_pipeline_pull_keeps_the_measured_external_cps(demo_result):
    """Default seam (``pull``): the external CPs stay where they were measured, on the result."""
    from facelift.surgery.pipeline import person_cps

    res = demo_result
    assert res.report["seam"] == "pull" and "pull" in SEAMS and res.report["seam_snapped"] == []
    T = res.case.template
    measured = person_cps(res.case, res.triangulation)
    np.testing.assert_allclose(res.cp_xyz, measured, atol=1e-12)
    ext = np.flatnonzero(T.cp_external)
    lm = np.array([res.landmarks[T.cp_names[i]] for i in ext])
    np.testing.assert_allclose(res.mesh.V[lm], measured[ext], atol=1e-9)


def test_pipeline_snap_puts_the_external_cps_on_the_body(demo_result):
    """``seam="snap"`` (the paper; the default of ``deform="pyramids"``): the external CPs onto the body."""
    import igl

    from facelift.surgery.pipeline import run

    res = run(demo_result.case, deform="pyramids", check_intersections=False)
    assert res.report["seam"] == "snap"
    assert res.report["silhouette"] == {"enabled": False}  # the paper's method has no silhouette fit either
    assert demo_result.report["silhouette"]["enabled"]  # the default deformer has
    assert res.report["stereo"] == {"enabled": False}  # nor the stereo refinement (issue 11)
    assert demo_result.report["stereo"]["enabled"]
    T, body = res.case.template, res.case.body
    ext = np.flatnonzero(T.cp_external)
    d2, _, _ = igl.point_mesh_squared_distance(res.cp_xyz[ext], body.V, body.F.astype(np.int64))
    assert np.sqrt(d2).max() < 2e-3  # onto the refined body, within the subdivision's change of the surface
    internal = np.flatnonzero(~T.cp_external)
    np.testing.assert_allclose(res.cp_xyz[internal], demo_result.cp_xyz[internal], atol=1e-12)


def test_unknown_seam_is_refused_before_any_work(demo_result):
    from facelift.surgery.pipeline import run

    with pytest.raises(ValueError, match="seam 'glue'"):
        run(demo_result.case, seam="glue")
