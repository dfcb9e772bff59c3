"""Issue 12, session 15 (h-reread): the triangulation's and the re-read's repeated work done once."""

from __future__ import annotations

import dataclasses
import warnings
from pathlib import Path

import numpy as np
import pytest

from facelift.surgery import triangulate as tr

DEMO = Path(__file__).resolve().parents[1] / "examples" / "demo" / "case.json"


@pytest.fixture(scope="module")
def demo():
    from facelift.io.case import load_case

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return load_case(DEMO)


def _table_per_element(tri) -> list[dict]:
    """``Triangulation.table`` as it was before session 15: element by element, the RMS recomputed per row."""
    rows = []
    for i, n in enumerate(tri.names):
        per = {v: (None if np.isnan(tri.errors[i, j]) else float(tri.errors[i, j])) for j, v in enumerate(tri.views)}
        num = lambda x: None if np.isnan(float(x)) else float(x)
        rows.append({"cp": n, "xyz": [float(x) for x in tri.X[i]], "n_views": int(np.sum(~np.isnan(tri.errors[i]))),
                     "rms_px": num(tri.rms_px[i]), "angle_deg": num(tri.angle_deg[i]), "source": tri.source[i],
                     "sigma_mm": num(tri.sigma_mm[i]), "errors_px": per})
    return rows


def _same(a, b) -> bool:
    """Equal, NaN-free JSON-like values of the same types (floats by their exact repr)."""
    if isinstance(a, dict):
        return isinstance(b, dict) and list(a) == list(b) and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, list):
        return isinstance(b, list) and len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    return type(a) is type(b) and repr(a) == repr(b)


def test_table_is_the_per_element_table(demo):
    from conftest import demo_one_view
    from facelift.surgery.pipeline import triangulate_case

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        one, _ = demo_one_view()
        tris = [triangulate_case(demo), triangulate_case(one)]
    rng = np.random.default_rng(1)
    t = tris[1]
    err = t.errors.copy()
    err[rng.random(err.shape) < 0.3] = np.nan  # views not clicked, CPs clicked nowhere
    sig = t.sigma_mm.copy()
    sig[::3] = np.nan
    tris.append(dataclasses.replace(t, errors=err, sigma_mm=sig, X=t.X.astype(np.float32)))
    tris.append(dataclasses.replace(t, names=(), X=np.zeros((0, 3)), errors=np.zeros((0, len(t.views))),
                                    angle_deg=np.zeros(0), source=(), sigma_mm=np.zeros(0)))
    for tri in tris:
        assert _same(tri.table(), _table_per_element(tri))


def test_swapped_pairs_and_the_camera_leave_outs_are_asked_once_per_clicks(demo, monkeypatch):
    """``check_case`` and ``run`` ask both of the same clicks: the second answer is the first's; other clicks (or
    another camera) are computed again, and the answer is the function's own."""
    calls = {"swapped": 0, "leave": 0}
    swapped, leave = tr._swapped_pairs, tr._leave_camera_out

    def count_swapped(*a, **k):
        calls["swapped"] += 1
        return swapped(*a, **k)

    def count_leave(*a, **k):
        calls["leave"] += 1
        return leave(*a, **k)

    monkeypatch.setattr(tr, "_swapped_pairs", count_swapped)
    monkeypatch.setattr(tr, "_leave_camera_out", count_leave)
    monkeypatch.setattr(tr, "_MEMO", {})
    T = demo.template
    first = tr.swapped_pairs(demo.cameras, demo.points_2d, T.cp_names, T.cp_positions())
    first_bad = tr.inconsistent_cameras(demo.cameras, demo.points_2d, hull=demo.body)
    again = tr.swapped_pairs(demo.cameras, demo.points_2d, T.cp_names, T.cp_positions())
    again_bad = tr.inconsistent_cameras(demo.cameras, demo.points_2d, hull=demo.body)
    assert (first, first_bad) == (again, again_bad) and calls == {"swapped": 1, "leave": 1}
    # one pair swapped in one photograph: other clicks, computed (and found)
    v = sorted(demo.points_2d)[0]
    p2 = {w: dict(p) for w, p in demo.points_2d.items()}
    p2[v]["eye_outer_l"], p2[v]["eye_outer_r"] = demo.points_2d[v]["eye_outer_r"], demo.points_2d[v]["eye_outer_l"]
    p2[v]["mouth_corner_l"], p2[v]["mouth_corner_r"] = (demo.points_2d[v]["mouth_corner_r"],
                                                        demo.points_2d[v]["mouth_corner_l"])
    found = tr.swapped_pairs(demo.cameras, p2, T.cp_names, T.cp_positions())
    assert calls["swapped"] == 2 and v in found
    found[v].clear()  # the caller's own lists: the kept answer is not changed through them
    assert tr.swapped_pairs(demo.cameras, p2, T.cp_names, T.cp_positions())[v] and calls["swapped"] == 2
    # a camera moved 2 cm: computed again, and named as the uncached function names it
    cam = demo.cameras[v]
    moved = {**demo.cameras, v: dataclasses.replace(cam, t=cam.t + np.array([0.02, 0.0, 0.0]))}
    got = tr.inconsistent_cameras(moved, demo.points_2d, hull=demo.body)
    assert calls["leave"] == 2
    monkeypatch.setattr(tr, "_MEMO", {})
    assert got == tr.inconsistent_cameras(moved, demo.points_2d, hull=demo.body)


def _loo_and_spread_per_fit(T, X, Q, method):
    """Session 14's leave-one-out residuals and jackknife spread: each refit made where it is used."""
    width = tr._RBF_WIDTH * float(np.sqrt(np.mean(np.sum((T - T.mean(0)) ** 2, axis=1))))
    loo = np.zeros_like(X)
    P = []
    for i in range(len(T)):
        keep = np.arange(len(T)) != i
        try:
            loo[i] = X[i] - tr._fitted(T[keep], X[keep], method, width, None)(T[i:i + 1])[0]
        except tr.FaceliftError:
            loo[i] = np.nan
        try:
            P.append(tr._fitted(T[keep], X[keep], method, width, None)(Q))
        except tr.FaceliftError:
            continue
    P = np.asarray(P)
    n = len(P)
    return loo, np.sqrt((n - 1) / n * np.sum((P - P.mean(axis=0)) ** 2, axis=(0, 2)) / 3.0)


@pytest.mark.parametrize("method", ["rbf", "similarity"])
def test_the_refits_are_made_once_for_the_residuals_and_the_spread(demo, method, monkeypatch):
    T = demo.template.cp_positions()[:30]
    rng = np.random.default_rng(7)
    X = 1.1 * T @ np.linalg.qr(rng.normal(size=(3, 3)))[0].T + rng.normal(scale=0.002, size=T.shape)
    Q = demo.template.cp_positions()[30:]
    monkeypatch.setattr(tr, "_MEMO", {})
    made = []
    fitted = tr._fitted
    monkeypatch.setattr(tr, "_fitted", lambda *a: made.append(1) or fitted(*a))
    _, loo = tr.fit_template_predictor(T, X, method=method)
    spread = tr.prediction_spread(T, X, Q, method=method)
    assert len(made) == 1 + len(T)  # the full fit, then each refit once for both
    monkeypatch.setattr(tr, "_fitted", fitted)
    loo0, spread0 = _loo_and_spread_per_fit(T, X, Q, method)
    assert loo.tobytes() == loo0.tobytes() and spread.tobytes() == spread0.tobytes()
    # other anchors: refitted, not the kept fits
    X2 = X.copy()
    X2[3] += 0.004
    _, loo2 = tr.fit_template_predictor(T, X2, method=method)
    assert loo2.tobytes() == _loo_and_spread_per_fit(T, X2, Q, method)[0].tobytes()


@pytest.mark.parametrize("spread", [0.05, 0.4, 1.5])
def test_rays_of_one_origin_tested_on_the_faces_in_their_cone_cross_the_same_faces(spread):
    """``_in_cone`` keeps every face a ray can cross: the crossings are the per-ray computations over every face bit
    for bit, for tight and wide bundles (over 60 degrees: no cone), origins far, near and inside the mesh."""
    import trimesh

    from test_speed10 import _hits_per_ray

    rng = np.random.default_rng(11)
    a = trimesh.creation.icosphere(subdivisions=4)
    b = trimesh.creation.box(extents=(0.6, 0.4, 0.5))
    b.apply_translation((1.4, -0.3, 0.2))
    V = np.vstack([a.vertices * (1 + 0.05 * rng.normal(size=(len(a.vertices), 1))), b.vertices])
    F = np.vstack([a.faces, b.faces + len(a.vertices)])
    O, D = [], []
    for c in ([0.0, 0.0, -4.0], [3.0, 0.5, -2.5], [0.2, 0.1, 0.3], [0.0, 0.0, -1.02]):
        c = np.asarray(c)
        axis = -c / max(np.linalg.norm(c), 1e-9) if np.linalg.norm(c) > 0.5 else np.array([0.0, 0.0, 1.0])
        for _ in range(12):
            d = axis + spread * rng.normal(size=3)
            O.append(c)
            D.append(d / np.linalg.norm(d))
        # a ray through a vertex and one along an edge's line (crossings at shared features)
        for p in (V[F[5, 0]], 0.5 * (V[F[7, 0]] + V[F[7, 1]])):
            O.append(c)
            D.append((p - c) / np.linalg.norm(p - c))
    O, D = np.array(O), np.array(D)
    new = tr._ray_mesh_hits(O, D, V, F)
    old = _hits_per_ray(O, D, V, F)
    assert sum(len(h) for h in old) > 40
    assert all(x.shape == y.shape and x.tobytes() == y.tobytes() for x, y in zip(new, old))


def test_the_cone_keeps_few_faces_of_a_far_bundle():
    rng = np.random.default_rng(2)
    ctr = rng.normal(size=(5000, 3))
    ctr[:, 2] += 10.0
    ww = np.einsum("ij,ij->i", ctr, ctr)
    reach2 = np.full(len(ctr), 0.01 ** 2)
    D = np.array([[0.0, 0.0, 1.0], [0.01, 0.0, 1.0]])
    D /= np.linalg.norm(D, axis=1, keepdims=True)
    sub = tr._in_cone(ctr, ww, reach2, D)
    assert sub is not None and 0 < len(sub) < 0.05 * len(ctr)
    assert tr._in_cone(ctr, ww, reach2, np.array([[0.0, 0.0, 1.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])) is None


def test_the_first_pass_unties_the_lips_and_moves_the_one_view_cps_by_micrometres(monkeypatch):
    """``REREAD_PASS["deform_options"]``: the first pass's outward pull solves the mask's three coordinates apart
    (no lip ties, one factorisation of the mask's size); the re-read CPs stay within 10 um of the tied pass's (measured
    at most 1.3 um on t101-t104, x02, x04), while the re-read itself moves them by millimetres."""
    from conftest import demo_one_view
    from facelift.surgery import deform
    from facelift.surgery import pipeline as P

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        case, drop = demo_one_view()
    ties = []
    pull = deform.outward_pull
    monkeypatch.setattr(deform, "outward_pull", lambda *a, **k: ties.append(k.get("ties")) or pull(*a, **k))
    _, cp, untied, _ = P.reread_cps(case)
    monkeypatch.setattr(P, "REREAD_PASS", {**P.REREAD_PASS, "deform_options": {}})
    _, cp_t, tied, _ = P.reread_cps(case)
    assert np.array_equal(cp, cp_t)
    assert ties[0] is None and ties[-1] is not None and len(ties[-1]) > 0
    one = [case.template.cp_names.index(n) for n in drop]
    assert np.linalg.norm(tied[one] - cp[one], axis=1).max() > 1e-3
    assert np.linalg.norm(untied - tied, axis=1).max() < 1e-5
