"""The lower seam's evidence-based shore share (issue 11, benchmarks/results/seam4.md).

Known answers on a toy seam (a plane, the step along +z) for :func:`facelift.surgery.holes.evidence_share`, and
on the sewing fixture of ``test_bridge`` (a body sphere of radius 0.1 with a polar hole, a mask cap 2 mm inside
it) for :func:`facelift.surgery.holes.adapt_shores` with measured skin: evidence on the body -> the shore moves
all the way out, on the mask -> it stays, none -> halfway.
"""

from __future__ import annotations

import numpy as np
import pytest

from facelift.geometry.mesh import Mesh
from facelift.geometry.quality import mesh_checks
from facelift.geometry.topology import boundary_loops
from facelift.surgery import pipeline
from facelift.surgery.holes import adapt_shores, evidence_share, fill_holes
from facelift.surgery.kinds import FaceKind

from test_holes import bridged

EVIDENCE = {"sigma": 0.006, "reach": 0.02}


def _toy(k=5):
    """``k`` shore points along x on the plane z = 0, the step +4 mm along +z."""
    M = np.column_stack([np.linspace(0, 0.04, k), np.zeros(k), np.zeros(k)])
    N = np.tile([0.0, 0.0, 1.0], (k, 1))
    return M, N, np.full(k, 0.004)


@pytest.mark.parametrize("skin_z, share", [(0.004, 1.0), (0.0, 0.0), (0.002, 0.5), (0.001, 0.25), (0.009, 1.0),
                                           (-0.003, 0.0)])
def test_evidence_on_the_point_puts_the_meeting_point_at_the_skin(skin_z, share):
    M, N, b = _toy()
    got, conf = evidence_share(M, N, b, M + [0.0, 0.0, skin_z], **EVIDENCE)  # a reading at every point
    np.testing.assert_allclose(conf, 1.0)
    np.testing.assert_allclose(got, share, atol=1e-9)  # clipped to [0, 1]: never past a shore


@pytest.mark.parametrize("depth, share", [(0.0, 1.0), (0.004, 0.0), (0.002, 0.5), (-0.002, 1.0), (0.006, 0.0)])
def test_the_skins_depth_under_the_body_gives_the_share(depth, share):
    M, N, b = _toy()
    skin = M + [0.003, 0.0, 0.004]  # readings beside each point, on the body (the full step out)
    got, conf = evidence_share(M, N, b, skin, skin_depth=np.full(len(M), depth), **EVIDENCE)
    assert np.all(conf > 0.8)
    # share = conf * clip(1 - depth / b) + (1 - conf) * 0.5
    np.testing.assert_allclose(got, conf * share + (1 - conf) * 0.5, atol=1e-9)


def test_no_evidence_keeps_the_default_share():
    M, N, b = _toy()
    for skin in (np.zeros((0, 3)), M + [0.0, 0.5, 0.004]):  # none, or all far across the normal
        got, conf = evidence_share(M, N, b, skin, default=0.5, **EVIDENCE)
        np.testing.assert_allclose(got, 0.5)
        assert np.all(conf < 1e-6)


def test_evidence_fades_with_distance_across_the_normal():
    M, N, b = _toy(1)
    shares = [evidence_share(M, N, b, M + [rho, 0.0, 0.004], **EVIDENCE)[0][0] for rho in (0.0, 0.004, 0.008, 0.03)]
    assert shares[0] == pytest.approx(1.0) and shares[-1] == pytest.approx(0.5, abs=1e-6)
    assert np.all(np.diff(shares) < 0)  # nearer evidence, more say
    # a reading beyond ``reach`` along the normal is about another surface: ignored
    far = evidence_share(M, N, b, M + [0.0, 0.0, 0.03], **EVIDENCE)[0][0]
    assert far == pytest.approx(0.5)


def test_evidence_share_refuses_a_bad_default_and_mismatched_lengths():
    M, N, b = _toy()
    with pytest.raises(ValueError, match="default"):
        evidence_share(M, N, b, M, default=1.5)
    with pytest.raises(ValueError, match="normals"):
        evidence_share(M, N[:2], b, M)


def _mask_shore(F, side, cps):
    loop = boundary_loops(F[side == FaceKind.MASK])[0]
    return loop[~np.isin(loop, cps)]


def test_adapt_shores_follows_the_evidence_and_stays_closed():
    V, F, side, cps = bridged(step=0.02, gap=0.5)
    shore = _mask_shore(F, side, cps)
    full, *_ = adapt_shores(V, F, side, cps, falloff=0.0)
    half, *_ = adapt_shores(V, F, side, cps, falloff=0.0, step_share=0.5)
    r = np.linalg.norm(V[shore], axis=1, keepdims=True)
    on_body = V[shore] / r * 0.1  # the skin measured on the body sphere: outside the mask by the step
    step = 0.1 - np.linalg.norm(V[shore], axis=1)
    assert step.min() > 1.9e-3
    full_move = full[shore] - V[shore]

    def share_of(W):  # the share of the paper's full move each shore vertex made
        return np.einsum("ij,ij->i", W[shore] - V[shore], full_move) / np.einsum("ij,ij->i", full_move, full_move)

    np.testing.assert_allclose(share_of(half), 0.5, atol=1e-9)
    # the skin on the body (depth 0 under it): all the way out, the paper's full move
    out, F_out, *_ = adapt_shores(V, F, side, cps, falloff=0.0, step_share=0.5, skin=(on_body, np.zeros(len(shore))),
                                  evidence=EVIDENCE)
    np.testing.assert_allclose(share_of(out), 1.0, atol=0.005)
    # the skin where the mask is (the step's depth under the body): no move; a quarter of the way: a quarter
    stay, *_ = adapt_shores(V, F, side, cps, falloff=0.0, step_share=0.5, skin=(V[shore], step), evidence=EVIDENCE)
    np.testing.assert_allclose(share_of(stay), 0.0, atol=0.03)
    q, *_ = adapt_shores(V, F, side, cps, falloff=0.0, step_share=0.5, skin=(on_body, np.full(len(shore), 1.5e-3)),
                         evidence=EVIDENCE)
    np.testing.assert_allclose(share_of(q), 0.25, atol=0.03)
    # the skin points alone (no depths): the kernel mean on the curved shore (10 cm radius) falls short by about
    # rho^2 / 2R, a tenth or two of the 2 mm step
    pts, *_ = adapt_shores(V, F, side, cps, falloff=0.0, step_share=0.5, skin=on_body, evidence=EVIDENCE)
    assert share_of(pts).min() > 0.7 and share_of(pts).mean() > 0.85
    none, *_ = adapt_shores(V, F, side, cps, falloff=0.0, step_share=0.5, skin=np.zeros((0, 3)), evidence=EVIDENCE)
    np.testing.assert_array_equal(none, half)
    V2, F2, _ = fill_holes(out, F_out)
    checks = mesh_checks(V2, F2)
    assert checks["closed"] and checks["edge_manifold"] and checks["oriented"] and checks["self_intersections"] == 0


def test_the_pipelines_evidence_options_are_evidence_share_keywords():
    import inspect

    if pipeline.ADAPT_EVIDENCE is not None:
        assert set(pipeline.ADAPT_EVIDENCE) <= set(inspect.signature(evidence_share).parameters)


def test_looseness_skin_is_the_anchor_moved_in_by_the_reading():
    import trimesh

    s = trimesh.creation.icosphere(subdivisions=4, radius=0.1)
    A = np.array([[0.1, 0.0, 0.0], [0.0, 0.0, 0.1]])
    body = Mesh(np.asarray(s.vertices), np.asarray(s.faces))
    S = pipeline._looseness_skin(body, (A, np.array([0.003, -0.001])))  # a negative reading: no move
    np.testing.assert_allclose(np.linalg.norm(S, axis=1), [0.097, 0.1], atol=2e-4)
    assert pipeline._looseness_skin(body, None).shape == (0, 3)
