"""Issue 12, session 13: the re-read of the one-view CPs' depths made lighter, and the rays cast once."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

DEMO = Path(__file__).resolve().parents[1] / "examples" / "demo" / "case.json"


def _hits_per_ray(O, D, V, F):
    """The crossings as ``ray_mesh_hits`` computed them before session 13: every quantity per ray."""
    V = np.asarray(V, float)
    F = np.asarray(F, np.int64)
    A, B, C = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    ctr = (A + B + C) / 3.0
    rad = np.sqrt(np.max([np.einsum("ij,ij->i", P - ctr, P - ctr) for P in (A, B, C)], axis=0))
    e1, e2 = B - A, C - A
    size = float(np.ptp(V, axis=0).max())
    out = []
    for o, d in zip(O, D):
        w = ctr - o
        along = w @ d
        perp2 = np.einsum("ij,ij->i", w, w) - along ** 2
        cand = np.flatnonzero((perp2 <= (rad * (1 + 1e-9) + 1e-12) ** 2) & (along + rad > 0))
        p = np.cross(d, e2[cand])
        det = np.einsum("ij,ij->i", e1[cand], p)
        ok = np.abs(det) > 1e-300
        inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
        s = o - A[cand]
        u = np.einsum("ij,ij->i", s, p) * inv
        q = np.cross(s, e1[cand])
        v = (q @ d) * inv
        lam = np.einsum("ij,ij->i", e2[cand], q) * inv
        hit = ok & (u >= -1e-12) & (v >= -1e-12) & (u + v <= 1 + 1e-12) & (lam > 0)
        lam = np.sort(lam[hit])
        if len(lam) > 1:
            lam = lam[np.concatenate([[True], np.diff(lam) > 1e-9 * size])]
        out.append(lam)
    return out


def _rays(rng, k=40):
    """``k`` rays from three camera centres (several rays share each origin) towards points near a unit sphere."""
    centres = np.array([[0.0, 0.0, -4.0], [3.0, 0.5, -2.5], [-2.8, -0.3, -2.9]])
    O = centres[rng.integers(0, 3, k)]
    T = rng.normal(size=(k, 3)) * 0.5
    D = T - O
    return O, D / np.linalg.norm(D, axis=1, keepdims=True)


def test_ray_mesh_hits_are_the_per_ray_computations_bit_for_bit():
    import trimesh

    from facelift.surgery import triangulate as tr

    rng = np.random.default_rng(3)
    m = trimesh.creation.icosphere(4)
    V = np.asarray(m.vertices) + rng.normal(scale=0.01, size=m.vertices.shape)
    F = np.asarray(m.faces, np.int64)
    O, D = _rays(rng)
    tr._HITS_MEMO.clear()
    got = tr.ray_mesh_hits(O, D, V, F)
    want = _hits_per_ray(O, D, V, F)
    assert len(got) == len(want)
    assert sum(len(h) for h in got) > 20  # most rays cross the sphere twice
    for g, w in zip(got, want):
        assert g.shape == w.shape and np.array_equal(g, w)


def test_ray_mesh_hits_memo_answers_the_same_rays_again_and_computes_only_new_ones(monkeypatch):
    import trimesh

    from facelift.surgery import triangulate as tr

    rng = np.random.default_rng(5)
    m = trimesh.creation.icosphere(3)
    V, F = np.asarray(m.vertices, float), np.asarray(m.faces, np.int64)
    O, D = _rays(rng, 12)
    tr._HITS_MEMO.clear()
    first = tr.ray_mesh_hits(O, D, V, F)
    asked = []
    real = tr._ray_mesh_hits

    def counted(o, d, v, f):
        asked.append(len(o))
        return real(o, d, v, f)

    monkeypatch.setattr(tr, "_ray_mesh_hits", counted)
    order = rng.permutation(12)[:7]
    again = tr.ray_mesh_hits(O[order], D[order], V, F)  # the same rays, another order: none cast again
    assert asked == []
    for i, h in zip(order, again):
        assert np.array_equal(h, first[i])
    again[0][...] = -1.0  # the answers are copies: the memo is not changed through them
    assert np.array_equal(tr.ray_mesh_hits(O[order[:1]], D[order[:1]], V, F)[0], first[order[0]])
    O2 = np.vstack([O[:2], O[:1] + 0.01])
    new = tr.ray_mesh_hits(O2, D[:3], V, F)  # one new ray: only it is cast
    assert asked == [1]
    assert np.array_equal(new[2], _hits_per_ray(O2[2:], D[2:3], V, F)[0])
    V2 = V * 1.1  # another mesh: everything cast again on it
    other = tr.ray_mesh_hits(O[:3], D[:3], V2, F)
    assert asked == [1, 3]
    for g, w in zip(other, _hits_per_ray(O[:3], D[:3], V2, F)):
        assert np.array_equal(g, w)


def _demo_one_view():
    from conftest import demo_one_view

    return demo_one_view()


@pytest.fixture(scope="module")
def light_and_full():
    """``(case, one, X_true, cp, light, full, band_calls)``: the re-read with the default (light) first pass and with
    session 12's (the band pull and three silhouette fits), and the band pulls each first pass made."""
    from facelift.surgery import pipeline as P

    case, drop = _demo_one_view()
    T = case.template
    truth = json.loads((DEMO.parent / "ground_truth" / "cps.json").read_text())["points"]
    X_true = np.array([truth[n] for n in T.cp_names]) * case.scale
    one = np.array([T.cp_names.index(n) for n in drop])
    calls = {"light": 0, "full": 0}
    real_band, saved = P._band_pull, dict(P.REREAD_PASS)
    which = ["light"]

    def counted(*a, **k):
        calls[which[0]] += 1
        return real_band(*a, **k)

    P._band_pull = counted
    try:
        _, cp, light, _ = P.reread_cps(case)
        which[0] = "full"
        P.REREAD_PASS = {**saved, **P.REREAD_PASS_FULL}
        _, cp_f, full, _ = P.reread_cps(case)
    finally:
        P._band_pull, P.REREAD_PASS = real_band, saved
    assert np.array_equal(cp, cp_f)
    return case, one, X_true, cp, light, full, calls


def test_the_light_first_pass_places_the_one_view_cps_within_a_bound_of_the_full_one(light_and_full):
    """Issue 12: the re-read's first pass without the band pull below the seam and with one silhouette fit instead
    of three (:data:`facelift.surgery.pipeline.REREAD_PASS`) moves the CPs as session 12's did, to a fraction of a
    millimetre (measured on the demo at most 0.12 mm; the moves themselves 0.5-5 mm)."""
    case, one, X_true, cp, light, full, _ = light_and_full
    others = np.setdiff1d(np.arange(len(cp)), one)
    assert np.array_equal(light[others], cp[others]) and np.array_equal(full[others], cp[others])
    moved = np.linalg.norm(full[one] - cp[one], axis=1)
    assert moved.max() > 1e-3  # the re-read does move them (else the bound below says nothing)
    apart = np.linalg.norm(light[one] - full[one], axis=1)
    assert apart.max() < 3e-4, apart  # within 0.3 mm of the full first pass's
    e_light = np.linalg.norm(light[one] - X_true[one], axis=1).mean()
    e_full = np.linalg.norm(full[one] - X_true[one], axis=1).mean()
    e_placed = np.linalg.norm(cp[one] - X_true[one], axis=1).mean()
    assert e_light < e_full + 1e-4 and e_light < 0.9 * e_placed  # measured 2.74 / 2.73 / 3.39 mm


def test_the_light_first_pass_pulls_no_band_and_the_full_one_does(light_and_full):
    *_, calls = light_and_full
    assert calls["light"] == 0  # (the first pass only: reread_cps stops before the surgery)
    assert calls["full"] == 1
