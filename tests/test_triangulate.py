import numpy as np
import pytest

from facelift.geometry.cameras import look_at
from facelift.errors import TriangulationError
from facelift.surgery.triangulate import triangulate_cps


def rig(n, *, dist=False, radius=1.0):
    cams = {}
    for k, az in enumerate(np.linspace(-40, 40, n)):
        a = np.radians(az)
        eye = np.array([np.sin(a), 0.05 * k, np.cos(a)]) * radius
        d = [0.08, -0.02, 0.001, -0.0015, 0.003] if dist and k % 2 == 0 else None
        cams[f"v{k}"] = look_at(f"v{k}", eye, [0, 0, 0], [0, 1, 0], f=1400, width=1024, height=1024, dist=d)
    return cams


def points(c=28, seed=0):
    return np.random.default_rng(seed).normal(size=(c, 3)) * 0.08


def clicks(cams, X, noise=0.0, seed=1):
    rng = np.random.default_rng(seed)
    return {n: {f"cp{i}": c.project(X[i:i + 1])[0] + rng.normal(size=2) * noise for i in range(len(X))}
            for n, c in cams.items()}


@pytest.mark.parametrize("n", [2, 3, 5, 8, 16])
@pytest.mark.parametrize("dist", [False, True])
def test_exact_points_come_back(n, dist):
    cams = rig(n, dist=dist)
    X = points()
    tri = triangulate_cps(cams, clicks(cams, X))
    order = np.argsort([int(s[2:]) for s in tri.names])
    assert np.abs(tri.X[order] - X).max() <= 1e-9 * np.abs(X).max()
    assert np.nanmax(tri.errors) < 1e-6
    assert tri.warnings == []


def test_noise_consistent_with_geometry():
    cams = rig(2)
    X = points(200)
    tri = triangulate_cps(cams, clicks(cams, X, noise=1.0))
    order = np.argsort([int(s[2:]) for s in tri.names])
    err3d = np.linalg.norm(tri.X[order] - X, axis=1)
    # 1 px at f=1400 and 1 m is ~0.7 mm laterally; depth error ~ lateral / sin(angle) with 80 deg baseline
    assert np.median(err3d) < 2e-3
    assert err3d.max() < 8e-3
    # reprojection residuals: 2 views x 2 coords - 3 dof = 1 dof per point -> rms about 1/sqrt(2) px
    assert 0.4 < np.sqrt(np.nanmean(tri.errors ** 2)) < 1.0


def test_more_views_reduce_error():
    X = points(200)
    e = []
    for n in (2, 8):
        cams = rig(n)
        tri = triangulate_cps(cams, clicks(cams, X, noise=1.0))
        order = np.argsort([int(s[2:]) for s in tri.names])
        e.append(np.median(np.linalg.norm(tri.X[order] - X, axis=1)))
    assert e[1] < e[0]


def test_views_may_miss_points():
    cams = rig(4)
    X = points(10)
    pts = clicks(cams, X)
    del pts["v0"]["cp3"], pts["v1"]["cp3"]
    tri = triangulate_cps(cams, pts)
    i = tri.names.index("cp3")
    assert np.sum(~np.isnan(tri.errors[i])) == 2
    assert np.allclose(tri.X[i], X[3], atol=1e-9)


def test_errors_and_warnings():
    cams = rig(2)
    X = points(5)
    pts = clicks(cams, X)
    del pts["v1"]["cp2"]
    with pytest.raises(TriangulationError, match="'cp2' is clicked in 1 view"):
        triangulate_cps(cams, pts, names=[f"cp{i}" for i in range(5)])
    pts = clicks(cams, X)
    pts["v0"]["cp1"] = pts["v0"]["cp1"] + [0.0, 25.0]
    tri = triangulate_cps(cams, pts)
    assert any("cp1" in w and "reprojection error" in w for w in tri.warnings)
    with pytest.raises(TriangulationError, match="unknown camera"):
        triangulate_cps(cams, {"nope": {}})


def test_small_angle_warning_and_behind_camera():
    cams = {"a": look_at("a", [0, 0, 1], [0, 0, 0], [0, 1, 0], f=1000, width=800, height=800),
            "b": look_at("b", [0.01, 0, 1], [0, 0, 0], [0, 1, 0], f=1000, width=800, height=800)}
    X = np.array([[0.0, 0.01, 0.0]])
    tri = triangulate_cps(cams, clicks(cams, X))
    assert any("rays meet" in w for w in tri.warnings)
    # clicks consistent with a point behind both cameras
    Xb = np.array([[0.0, 0.0, 3.0]])
    ca, cb = cams["a"], cams["b"]
    pts = {"a": {"p": ca.K[:2, :2] @ (ca.to_camera(Xb)[0, :2] / ca.to_camera(Xb)[0, 2]) + ca.K[:2, 2]},
           "b": {"p": cb.K[:2, :2] @ (cb.to_camera(Xb)[0, :2] / cb.to_camera(Xb)[0, 2]) + cb.K[:2, 2]}}
    with pytest.raises(TriangulationError, match="behind camera"):
        triangulate_cps(cams, pts)
