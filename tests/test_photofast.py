"""The photo stages' fixed cost made smaller without changing a bit (issue 12, session 14).

Each change is checked against the code it replaced, kept here: the backdrop's fit skipping rounds on the same
pixels (:func:`facelift.surgery.silhouette._backdrop`), the key reading the backdrop's float64 planes
(:func:`~facelift.surgery.silhouette._key` with ``planes``), the last :class:`~facelift.surgery.silhouette.Foreground`
kept per photograph and box, the outlier tests' row medians (:func:`~facelift.surgery.silhouette.row_nanmedian`),
the mask's topology kept (:func:`~facelift.surgery.silhouette._smoothness`) and the photographs' work on threads
(:func:`~facelift.surgery.silhouette.map_photos`): the pipeline's result with one thread and two.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from facelift.geometry.topology import uniform_laplacian, unique_edges
from facelift.surgery import silhouette as S
from facelift.surgery import stereo as ST


def _photo(seed=0, h=150, w=170, *, gradient=True):
    """A shaded backdrop (a gradient and vignetting), sensor noise and a person touching the bottom border."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:h, 0:w]
    u, v = 2 * xx / (w - 1) - 1, 2 * yy / (h - 1) - 1
    shade = (1.0 + 0.15 * u - 0.1 * v - 0.12 * (u * u + v * v)) if gradient else np.ones((h, w))
    img = shade[..., None] * np.array([60.0, 130.0, 190.0])
    blob = ((xx - w / 2) / (0.3 * w)) ** 2 + ((yy - 0.6 * h) / (0.33 * h)) ** 2 < 1.0
    img[blob] = (185.0, 145.0, 118.0)
    img[(yy > 0.88 * h) & (np.abs(xx - w / 2) < 0.18 * w)] = (175.0, 135.0, 108.0)
    img += rng.normal(0.0, 2.0, img.shape)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


def _backdrop_before(img, border, noise, degree=S.BACKDROP_DEGREE, rounds=6):
    """:func:`facelift.surgery.silhouette._backdrop` as it was before session 14 (every round fitted)."""
    H, W = img.shape[:2]
    B = S._border_pixels(img, border).astype(np.float64)
    yx = S._border_yx(H, W, border)
    u = 2.0 * yx[:, 1] / max(W - 1, 1) - 1.0
    v = 2.0 * yx[:, 0] / max(H - 1, 1) - 1.0
    A = np.stack([u ** i * v ** j for i, j in S._monomials(degree)], axis=1)
    fit = np.broadcast_to(np.median(B, axis=0), B.shape)
    coef = np.zeros((A.shape[1], 3))
    coef[0] = fit[0]
    for k in range(rounds):
        r = np.linalg.norm(B - fit, axis=1)
        if k < rounds // 2:
            inl = r <= np.median(r)
        else:
            inl = r <= max(3.0 * 1.4826 * float(np.median(r)), 3.0 * noise)
        if inl.sum() <= A.shape[1] * 4:
            break
        coef = np.linalg.lstsq(A[inl], B[inl], rcond=None)[0]
        fit = A @ coef
    r = np.linalg.norm(B - fit, axis=1)
    s = 1.4826 * float(np.median(r))
    inl = r <= max(3.0 * s, 3.0 * noise)
    share = float(inl.mean())
    res = (B - fit)[inl]
    C = np.cov(res.T) + noise ** 2 * np.eye(3) if inl.sum() > 3 else np.eye(3) * noise ** 2
    sigma = float(np.sqrt(np.trace(C) / 3.0))
    mu = fit[inl].mean(axis=0) if inl.any() else fit.mean(axis=0)
    return share, coef, C, sigma, mu


@pytest.mark.parametrize("seed", range(6))
def test_backdrop_skips_only_rounds_that_change_nothing(seed):
    img = _photo(seed, gradient=seed % 2 == 0)
    if seed >= 4:  # a busy border (a room): the inlier sets keep changing
        img[:8] = np.random.default_rng(seed).integers(0, 256, img[:8].shape)
    for border, noise, degree in ((6, 2.0, 2), (4, 3.0, 1), (6, 2.0, 0)):
        got = S._backdrop(img, border, noise, degree)
        old = _backdrop_before(img, border, noise, degree)
        assert got[0] == old[0] and got[3] == old[3]
        for a, b in zip(got[1:], old[1:]):
            if isinstance(a, np.ndarray):
                assert a.tobytes() == b.tobytes()


def test_the_fit_stops_early_on_the_same_pixels(monkeypatch):
    """The point of the change: a clean backdrop is fitted fewer than six times (the last rounds repeat)."""
    calls = []
    real = np.linalg.lstsq
    monkeypatch.setattr(np.linalg, "lstsq", lambda *a, **k: calls.append(1) or real(*a, **k))
    S._backdrop(_photo(1), 6, 2.0, 2)
    assert 1 <= len(calls) < 6


@pytest.mark.parametrize("shadow", [0.7, 1.0])
def test_key_from_the_backdrop_planes_is_the_key_from_its_image(shadow):
    rng = np.random.default_rng(3)
    img = _photo(2)
    share, coef, C, sigma, mu = S._backdrop(img, 6, 2.0, 2)
    Q = np.linalg.inv(C).astype(np.float32)
    H, W = img.shape[:2]
    for box in ((0, 0, W, H), (13, 7, 90, 101), (60, 40, 1, 30)):
        x0, y0, w, h = box
        E = S.backdrop_image(coef, box, W, H)
        P = S._backdrop_planes(coef, box, W, H)
        assert P.shape == (3, h, w) and P.flags.c_contiguous
        assert E.tobytes() == P.transpose(1, 2, 0).astype(np.float32).tobytes()  # backdrop_image as before
        crop = img[y0:y0 + h, x0:x0 + w]
        crop[:2, :2] = np.rint(0.85 * E[:2, :2])  # in its shadow
        m0, a0 = S._key_numpy(crop, E, Q, (3.0, 6.0), shadow)
        m1, a1 = S._key(crop, None, Q, (3.0, 6.0), shadow, planes=P)
        assert m1.tobytes() == m0.tobytes() and a1.tobytes() == a0.tobytes()
        f = crop.astype(np.float64) + rng.uniform(-0.4, 0.4, crop.shape)  # not 8-bit: numpy's path, from the planes
        m2, a2 = S._key(f, None, Q, (3.0, 6.0), shadow, planes=P)
        m3, a3 = S._key_numpy(f, E, Q, (3.0, 6.0), shadow)
        assert m2.tobytes() == m3.tobytes() and a2.tobytes() == a3.tobytes()


def test_the_last_person_is_kept_per_photograph_and_box():
    img = _photo(4)
    img.flags.writeable = False
    a = S.foreground(img, box=(10, 12, 120, 130))
    assert S.foreground(img, box=(10, 12, 120, 130)) is a  # the same photograph and box: kept
    assert not a.alpha.flags.writeable
    b = S.foreground(img, box=(10, 12, 120, 131))  # another box: keyed again
    c = S.foreground(img, box=(10, 12, 120, 130), key=(2.5, 6.0))  # other options: keyed again
    assert b is not a and c is not a
    whole = S.foreground(img)
    assert S.foreground(img) is not whole and whole.alpha.flags.writeable  # the whole photograph's: not kept
    fresh = S.foreground(img.copy(), box=(10, 12, 120, 130))  # writeable: never kept
    assert S.foreground(img, box=(10, 12, 120, 130)).alpha.tobytes() == fresh.alpha.tobytes() == a.alpha.tobytes()
    assert fresh.alpha.flags.writeable


def _nanmedian_rows(vals):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return np.nanmedian(vals, axis=1)


def test_row_nanmedian_is_numpys():
    rng = np.random.default_rng(7)
    for t in range(120):
        k, n = int(rng.integers(1, 14)), int(rng.integers(1, 300))
        v = rng.normal(size=(n, k)) * 10.0 ** rng.integers(-6, 3)
        if t % 3 == 0:
            v = np.round(v, 1)  # ties
        v[rng.random(v.shape) < rng.random()] = np.nan  # rows of none too
        got, want = S.row_nanmedian(v), _nanmedian_rows(v)
        assert np.array_equal(np.isnan(got), np.isnan(want))
        assert np.array_equal(got[~np.isnan(got)], want[~np.isnan(want)])  # (either zero for a zero)
    assert S.row_nanmedian(np.zeros((3, 0))).shape == (3,)


def _grid(g=9):
    idx = np.arange(g * g).reshape(g, g)
    F = np.concatenate([np.stack([idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[:-1, 1:].ravel()], 1),
                        np.stack([idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()], 1)])
    xx, yy = np.meshgrid(np.linspace(0, 0.05, g), np.linspace(0, 0.05, g))
    return np.stack([xx.ravel(), yy.ravel(), np.zeros(g * g)], 1), F


def test_the_masks_topology_is_kept_and_follows_its_faces():
    V, F = _grid()
    for mod, fmt in ((S, "silhouette"), (ST, "stereo")):
        L1, h1 = mod._smoothness(V, F)
        L2, h2 = mod._smoothness(V * 2.0, F.copy())  # the same faces, moved vertices: the same matrix, a new h
        assert L2 is L1 and h2 == pytest.approx(2 * h1)
        Lap = uniform_laplacian(F, len(V))
        fresh = Lap.T @ Lap
        assert abs(L1 - fresh).max() == 0
        E, _ = unique_edges(F)
        assert h1 == float(np.mean(np.linalg.norm(V[E[:, 0]] - V[E[:, 1]], axis=1)))
        L3, _ = mod._smoothness(V, F[::-1].copy())  # other faces: built again
        assert L3 is not L1


def test_map_photos_is_the_loop(monkeypatch):
    for n in ("1", "2", "3"):
        monkeypatch.setenv("FACELIFT_PHOTO_THREADS", n)
        assert S.photo_threads() == int(n)
        assert S.map_photos(lambda x: x * x, range(7)) == [x * x for x in range(7)]
        assert S.map_photos(lambda x: S.map_photos(lambda y: x + y, range(3)), range(3)) == \
            [[x + y for y in range(3)] for x in range(3)]  # nested: the plain loop inside

        def fail(x):
            if x in (2, 4):
                raise ValueError(f"item {x}")
            return x

        with pytest.raises(ValueError, match="item 2"):
            S.map_photos(fail, range(6))
    monkeypatch.setenv("FACELIFT_PHOTO_THREADS", "not a number")
    assert S.photo_threads() == S.PHOTO_THREADS


def test_the_pipeline_on_one_thread_and_two(monkeypatch):
    """The demo with one-view CPs (the re-read's silhouette fit and stereo too): bit-identical on 1 and 2 threads."""
    from conftest import demo_one_view

    from facelift.surgery.pipeline import run

    case, _ = demo_one_view()
    out = {}
    for n in ("1", "2"):
        monkeypatch.setenv("FACELIFT_PHOTO_THREADS", n)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            res = run(case)
        out[n] = (res.mesh.V.tobytes(), res.mesh.F.tobytes(), np.asarray(res.cp_xyz).tobytes(),
                  res.face_kind.tobytes(), res.report["silhouette"].get("photos_used"),
                  res.report.get("stereo", {}).get("photos_used"), res.report.get("looseness"))
    assert out["1"] == out["2"]
