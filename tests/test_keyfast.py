"""The keying's fixed cost made smaller without changing a bit (issue 12, session 15, h-key).

Each change is checked against the code it replaced, kept here: the key made a strip of rows at a time
(:func:`facelift.surgery.silhouette._key_box`, the backdrop's contraction per strip:
:func:`~facelift.surgery.silhouette._backdrop_rows`), the person's holes filled by one flood
(:func:`~facelift.surgery.silhouette._fill_holes`), the soft edge written in place
(:func:`~facelift.surgery.silhouette._person`), and the backdrop measured where the photograph is decoded
(:func:`~facelift.surgery.silhouette.backdrop_ahead`, :func:`facelift.surgery.pipeline._prefetch_photos`).
"""

from __future__ import annotations

from types import SimpleNamespace

import cv2
import numpy as np
import pytest

from facelift.surgery import silhouette as S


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
    hole = ((xx - w / 2) / (0.05 * w)) ** 2 + ((yy - 0.55 * h) / (0.05 * h)) ** 2 < 1.0  # backdrop seen through
    img[hole] = shade[hole][:, None] * np.array([60.0, 130.0, 190.0])
    img += rng.normal(0.0, 2.0, img.shape)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


def _fill_holes_before(person):
    """:func:`facelift.surgery.silhouette._fill_holes` as it was before session 15 (the backdrop's regions labelled)."""
    n, lab = cv2.connectedComponents((~person).astype(np.uint8), connectivity=4)
    edge = np.unique(np.concatenate([lab[0], lab[-1], lab[:, 0], lab[:, -1]]))
    hole = np.ones(n, bool)
    hole[edge] = False
    hole[0] = False
    return person | hole[lab]


def _person_before(m, alpha, key, share, mu, box, shape, *, whole, min_confidence):
    """:func:`facelift.surgery.silhouette._person` as it was before session 15."""
    x0, y0, bw, bh = box
    hard = (alpha >= 0.5).astype(np.uint8)
    hard = cv2.morphologyEx(hard, cv2.MORPH_OPEN, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (3, 3)))
    hard = cv2.morphologyEx(hard, cv2.MORPH_CLOSE, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (5, 5)))
    n, lab, stats, _ = cv2.connectedComponentsWithStats(hard, connectivity=8)
    if n < 2:
        return S.Foreground(np.zeros(shape, np.float32), 0.0, "no person in front of the backdrop", mu)
    person = lab == 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    person = _fill_holes_before(person)
    frac = float(person.sum()) / (bh * bw)
    if frac < 0.02 or (whole and frac > 0.9):
        return S.Foreground(np.zeros(shape, np.float32), 0.0,
                            f"the person covers {frac:.0%} of the {'photograph' if whole else 'box keyed'}", mu)
    k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (7, 7))
    inner = cv2.erode(person.astype(np.uint8), k).astype(bool)
    outer = cv2.dilate(person.astype(np.uint8), k).astype(bool)
    alpha = np.where(inner, np.float32(1.0), np.where(outer, alpha, np.float32(0.0)))
    full = np.zeros(shape, np.float32)
    full[y0:y0 + bh, x0:x0 + bw] = alpha
    edge = person & ~inner
    clear = float(np.mean(m[edge] >= key[1])) if edge.any() else 0.0
    conf = share * clear
    if conf < min_confidence:
        return S.Foreground(full, conf, f"the person's edge is hard to tell from the backdrop (confidence {conf:.2f})",
                            mu)
    return S.Foreground(full, conf, None, mu)


def _random_box(rng):
    W, H = int(rng.integers(20, 2200)), int(rng.integers(20, 2200))
    w, h = int(rng.integers(1, W + 1)), int(rng.integers(1, H + 1))
    return (int(rng.integers(0, W - w + 1)), int(rng.integers(0, H - h + 1)), w, h), W, H


def test_the_backdrops_rows_are_the_boxs_contraction():
    """Strips of 8 rows or more of either einsum path: the same bits as the whole box's planes."""
    rng = np.random.default_rng(11)
    paths = set()
    for _ in range(400):
        box, W, H = _random_box(rng)
        deg = int(rng.integers(0, 3))
        coef = rng.normal(size=((deg + 1) * (deg + 2) // 2, 3)) * rng.uniform(1, 100) + 100
        P = S._backdrop_planes(coef, box, W, H)
        Vp, M, Up = S._backdrop_factors(coef, box, W, H)
        paths.add(str(np.einsum_path(S._BACKDROP_EXPR, Vp, M, Up, optimize=True)[0]))
        rows = S._backdrop_rows(Vp, M, Up)
        for r0, r1 in S._strips(box[3], int(rng.integers(8, 100))):
            assert rows(r0, r1).transpose(2, 0, 1).tobytes() == P[:, r0:r1].tobytes()
    assert len(paths) == 2  # both of einsum's orders were met


@pytest.mark.parametrize("h", [1, 7, 8, 31, 32, 33, 39, 40, 41, 100])
def test_strips_cover_the_rows_once_and_none_is_short(h):
    got = S._strips(h, 32, 8)
    assert got[0][0] == 0 and got[-1][1] == h
    assert all(a[1] == b[0] for a, b in zip(got, got[1:]))
    assert all(r1 - r0 >= min(8, h) for r0, r1 in got)


@pytest.mark.parametrize("shadow", [0.7, 1.0])
def test_the_key_in_strips_is_the_key_of_the_boxs_planes(shadow, monkeypatch):
    monkeypatch.setattr(S, "KEY_ROWS", 16)  # several strips and a joined last one on these small boxes
    img = _photo(5, 260, 230)
    share, coef, C, sigma, mu = S._backdrop(img, 6, 2.0, 2)
    Q = np.linalg.inv(C).astype(np.float32)
    H, W = img.shape[:2]
    for box in ((0, 0, W, H), (13, 7, 90, 101), (60, 40, 1, 30), (5, 9, 200, 3), (20, 30, 150, 209)):
        x0, y0, w, h = box
        crop = img[y0:y0 + h, x0:x0 + w]
        m0, a0 = S._key(crop, None, Q, (3.0, 6.0), shadow, planes=S._backdrop_planes(coef, box, W, H))
        m1, a1 = S._key_box(crop, coef, box, W, H, Q, (3.0, 6.0), shadow)
        assert m1.tobytes() == m0.tobytes() and a1.tobytes() == a0.tobytes()
        f = crop.astype(np.float64) + 0.25  # not 8-bit: numpy's path, as before
        m2, a2 = S._key_box(f, coef, box, W, H, Q, (3.0, 6.0), shadow)
        m3, a3 = S._key(f, None, Q, (3.0, 6.0), shadow, planes=S._backdrop_planes(coef, box, W, H))
        assert m2.tobytes() == m3.tobytes() and a2.tobytes() == a3.tobytes()


def test_holes_filled_by_one_flood_are_the_labelled_ones():
    rng = np.random.default_rng(2)
    for t in range(300):
        h, w = (int(v) for v in rng.integers(1, 160, 2))
        p = rng.random((h, w)) < rng.uniform(0.05, 0.95)
        if t % 3 == 0:  # blobs with real holes
            p = cv2.morphologyEx(p.astype(np.uint8), cv2.MORPH_CLOSE, np.ones((3, 3), np.uint8)).astype(bool)
        assert np.array_equal(S._fill_holes(p), _fill_holes_before(p))


@pytest.mark.parametrize("seed", range(4))
def test_the_person_is_as_before(seed):
    img = _photo(seed, 240, 260, gradient=seed % 2 == 0)
    share, coef, C, sigma, mu = S._backdrop(img, 6, 2.0, 2)
    Q = np.linalg.inv(C).astype(np.float32)
    H, W = img.shape[:2]
    for box in ((0, 0, W, H), (40, 30, 180, 200), (100, 100, 60, 60), (0, 200, 260, 40)):
        x0, y0, w, h = box
        m, a = S._key_box(img[y0:y0 + h, x0:x0 + w], coef, box, W, H, Q, (3.0, 6.0), 0.7)
        for whole, conf in ((box == (0, 0, W, H), 0.5), (False, 0.99)):
            new = S._person(m, a, (3.0, 6.0), share, mu, box, (H, W), whole=whole, min_confidence=conf)
            old = _person_before(m, a, (3.0, 6.0), share, mu, box, (H, W), whole=whole, min_confidence=conf)
            assert new.alpha.tobytes() == old.alpha.tobytes()
            assert (new.confidence, new.reason) == (old.confidence, old.reason)


def test_the_backdrop_measured_ahead_is_the_one_the_key_measures(monkeypatch):
    img = _photo(3, 200, 220)
    img.flags.writeable = False
    fresh = S.foreground(img.copy(), box=(20, 20, 150, 160))  # writeable: measured in the call, never kept
    assert S.backdrop_ahead(img)
    calls = []
    real = S._backdrop
    monkeypatch.setattr(S, "_backdrop", lambda *a, **k: calls.append(1) or real(*a, **k))
    got = S.foreground(img, box=(20, 20, 150, 160))
    assert not calls  # measured ahead: the key only reads it
    assert got.alpha.tobytes() == fresh.alpha.tobytes() and got.confidence == fresh.confidence
    assert not S.backdrop_ahead(img.copy())  # an array that may change is not kept
    assert not S.backdrop_ahead(np.zeros((10, 10, 3), np.uint8))  # too small to key


def test_the_prefetched_photographs_come_measured(tmp_path, monkeypatch):
    from PIL import Image

    from facelift.surgery import pipeline

    Image.fromarray(_photo(1, 120, 140)).save(tmp_path / "a.png")
    cam = SimpleNamespace(name="a", image=tmp_path / "a.png", width=140, height=120)
    case = SimpleNamespace(cameras={"a": cam, "b": SimpleNamespace(name="b", image=None)}, raw={}, dir=tmp_path)
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(1) as pool:
        photos = pipeline._prefetch_photos(case, pool)
        assert set(photos) == {"a"}
        rgb = photos["a"].result()
    calls = []
    real = S._backdrop
    monkeypatch.setattr(S, "_backdrop", lambda *a, **k: calls.append(1) or real(*a, **k))
    S.foreground(rgb, box=(10, 10, 100, 100))
    assert not calls
