"""Speed of the geometric kernels at the sizes the pipeline meets, each against a baseline run beside it.

These were wall-clock assertions and printed timings in the tests (which flake on a
loaded machine); the tests keep the known answers, the times live here.  Every kernel
is timed ``--repeats`` times after a warm-up (imports, numba compilation), and its
median is compared with a baseline measured in the same run on the same input:

==============================  =================================================
kernel                          baseline
==============================  =================================================
pyramid_coordinates 8k x 40     the same systems by ``np.linalg.solve`` (direct)
guillotine / head_region /      one vectorised pass over the faces
snap / body_cut / closest       (``geometry.mesh.face_normals``) of the same mesh
self_intersections 82k          libigl ``predicates.find_self_intersections``
triangulate_hole 200-gon        the same DP on a 100-gon (ratio ~ 8 if cubic)
butterfly_subdivide cap         trimesh's flat 1-to-4 split of the same faces
render 82k at 1024^2            one triangle at the same size (clear + read back)
input facts / checks 1.3M       the numpy code the kernels replaced (``--only checks``: these alone)
==============================  =================================================

``budget_s`` is the limit the old test asserted (or none), for reference only.

    .venv/bin/python benchmarks/bench_kernels.py [--repeats 7] [--out benchmarks/results]

writes ``kernels.md`` and ``kernels.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def median_time(f, repeats: int) -> float:
    f()  # warm-up: imports, numba compilation, caches
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        f()
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts)


def _ico(level, r=1.0):
    import trimesh

    m = trimesh.creation.icosphere(level)
    return np.asarray(m.vertices) * r, np.asarray(m.faces, dtype=np.int64)


def _cap_pyramids(r=0.1, polar_deg=35.0, n_ring=40):
    th = np.radians(polar_deg)
    phi = 2 * np.pi * np.arange(n_ring) / n_ring
    ring = r * np.stack([np.sin(th) * np.cos(phi), np.sin(th) * np.sin(phi), np.cos(th) * np.ones(n_ring)], 1)
    pole = np.array([0.0, 0.0, r])
    return np.zeros(3), np.array([[pole, ring[i], ring[(i + 1) % n_ring]] for i in range(n_ring)])


def cases():
    """(name, kernel, baseline name, baseline, budget seconds or None) for every measured kernel."""
    from facelift.geometry.intersections import self_intersections
    from facelift.geometry.mesh import face_normals
    from facelift.surgery.cut import body_cut, closest_points, guillotine, head_region, snap_external
    from facelift.surgery.holes import triangulate_hole
    from facelift.surgery.pyramids import pyramid_coordinates
    from facelift.surgery.subdivide import butterfly_subdivide

    out = []
    rng = np.random.default_rng(5)
    B = np.zeros(3)
    bases = rng.normal(size=(40, 3, 3)) + np.array([0, 0, 3.0])
    P = rng.normal(size=(8000, 3))
    M = np.transpose(bases - B, (0, 2, 1))
    out.append(("pyramid_coordinates 8000 x 40", lambda: pyramid_coordinates(P, B, bases),
                "np.linalg.solve, same systems", lambda: np.linalg.solve(M[None], (P - B)[:, None, :, None]), None))

    V, F = _ico(6, r=0.1)
    Bc, cap = _cap_pyramids()
    cps = np.unique(cap.reshape(-1, 3), axis=0)
    head = guillotine(V, F, [0, 0, 0.07], [0, 0, 1])
    normals = ("face_normals, same mesh", lambda: face_normals(V, F))
    n = len(F)
    out += [
        (f"guillotine {n} faces", lambda: guillotine(V, F, [0, 0, 0.07], [0, 0, 1]), *normals, None),
        (f"head_region {n} faces", lambda: head_region(V, F, head, cps), *normals, None),
        (f"snap_external (head mask) {n} faces", lambda: snap_external(cps, np.ones(len(cps), bool), V, F,
                                                                        face_mask=head), *normals, None),
        (f"body_cut {n} faces", lambda: body_cut(V, F, head, Bc, cap), *normals, None),
        (f"closest_points (all faces) {n} faces", lambda: closest_points(cps, V, F), *normals, None),
    ]

    import igl.predicates

    Vc, Fc = np.ascontiguousarray(V), np.ascontiguousarray(F)
    out.append((f"self_intersections {n} faces", lambda: self_intersections(V, F),
                "libigl find_self_intersections", lambda: igl.predicates.find_self_intersections(Vc, Fc), 5.0))

    def polygon(k):
        t = np.linspace(0, 2 * np.pi, k, endpoint=False)
        return np.stack([np.cos(t), np.sin(t), np.zeros(k)], 1) + np.random.default_rng(0).normal(scale=0.01,
                                                                                                  size=(k, 3))

    P200, P100 = polygon(200), polygon(100)
    out.append(("triangulate_hole 200-gon", lambda: triangulate_hole(P200, np.arange(200)),
                "the same DP, 100-gon", lambda: triangulate_hole(P100, np.arange(100)), 1.0))

    import trimesh

    mask = V[F].mean(1)[:, 2] > 0.08
    idx = np.flatnonzero(mask)
    out.append((f"butterfly_subdivide {mask.sum()} of {n} faces", lambda: butterfly_subdivide(V, F, mask),
                "trimesh flat 1-to-4, same faces", lambda: trimesh.remesh.subdivide(V, F, face_index=idx), None))

    out += _photo_kernels()
    out += _checks_kernels()

    try:
        from facelift.geometry.cameras import look_at
        from facelift.viz.render import render

        cam = look_at("c", [0, -0.3, 0], [0, 0, 0], [0, 0, 1], f=1500, width=1024, height=1024)
        tri_V = np.array([[-0.01, 0, -0.01], [0.01, 0, -0.01], [0, 0, 0.01]])
        render(tri_V, np.array([[0, 1, 2]]), cam)
        out.append((f"render {n} triangles 1024x1024", lambda: render(V, F, cam),
                    "render 1 triangle 1024x1024", lambda: render(tri_V, np.array([[0, 1, 2]]), cam), None))
    except Exception as e:  # no EGL here: the other kernels still count
        print(f"(render skipped: {e})", file=sys.stderr)
    return out


def _photo_kernels():
    """The photo stages' kernels (issue 12) against the implementations they replaced, at the demo's sizes."""
    from facelift.geometry.cameras import look_at
    from facelift.surgery import silhouette as S

    out = []
    cam = look_at("c", [0, -0.6, 0], [0, 0, 0], [0, 0, 1], f=1900, width=1024, height=1024)
    Vb, Fb = _ico(5, r=0.1)  # the body near the head: 20k faces of ~20 px
    Vm, Fm = _ico(4, r=0.1)  # the mask: 5k faces of ~10 px, in front of the body
    Vm = Vm * np.array([0.8, 1.04, 0.8]) + np.array([0, -0.01, 0])
    box = S.view_box(cam, Vm, pad=0.013)
    buv, bz = cam.project(Vb), cam.depth(Vb)
    uv, z = cam.project(Vm), cam.depth(Vm)
    body = S.zbuffer(buv, bz, Fb, box)

    def layered():
        return S.zbuffer_layer(uv, z, Fm, box, base=S.zbuffer_layer(buv, bz, Fb, box), first=1 << 40).lookup(uv)

    def drawn():
        ids, depth = S.zbuffer(uv, z, Fm, box, base=S.zbuffer(buv, bz, Fb, box), first=1 << 40)
        return ids, depth

    out.append((f"zbuffer_layer: {len(Fm)} over {len(Fb)} faces, {len(uv)} look-ups", layered,
                f"zbuffer drawn, box {box[2]}x{box[3]}", drawn, None))
    del body

    rng = np.random.default_rng(3)
    crop = rng.integers(0, 256, (680, 510, 3), dtype=np.uint8)
    E = np.broadcast_to(np.array([120, 130, 140], np.float32), crop.shape).astype(np.float32)  # the backdrop's model
    Q = np.linalg.inv(np.cov(rng.normal(size=(3, 50))) * 30 + 4 * np.eye(3)).astype(np.float32)
    out.append(("foreground key 680x510", lambda: S._key(crop, E, Q, (3.0, 6.0), 0.7),
                "the numpy expressions (the same bits)", lambda: S._key_numpy(crop, E, Q, (3.0, 6.0), 0.7), None))
    return out


def _numpy_path(f):
    """``f`` run with every kernel of the checks switched off (``topology.COMPILED_MIN``): the numpy code."""
    from facelift.geometry import topology

    def g():
        old, topology.COMPILED_MIN = topology.COMPILED_MIN, 1 << 62
        try:
            return f()
        finally:
            topology.COMPILED_MIN = old

    return g


def _checks_kernels():
    """The input's facts and the incremental checks (issue 12, fourth surgery pass) at 1.3M faces: the compiled
    kernels (from ``COMPILED_MIN`` rows on) against the numpy code they replaced (the same bits)."""
    from facelift.geometry import quality, topology

    V, F = _ico(8)  # 1.31M faces, 655k vertices
    n = len(V)
    facts = quality.mesh_facts(V, F)
    W = V.copy()
    W[:2000] *= 1.01  # an edited copy: 2000 vertices moved (the face and the seam)
    out = []
    for name, f in ((f"triangle_quality {len(F)} faces", lambda: quality.triangle_quality(V, F)),
                    (f"topology_counts {len(F)} faces", lambda: topology.topology_counts(F, n)),
                    (f"vertex_faces {len(F)} faces", lambda: topology.vertex_faces(F, n)),
                    (f"mesh_facts {len(F)} faces", lambda: quality.mesh_facts(V, F)),
                    (f"incremental_checks {len(F)} faces, 2000 moved",
                     lambda: quality.incremental_checks(facts, W, F))):
        out.append((name, f, "the numpy code (the same bits)", _numpy_path(f), None))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results"))
    ap.add_argument("--only", choices=["checks"], help="only the checks' kernels (written to kernels_checks.md)")
    a = ap.parse_args(argv)
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    rows = []
    for name, f, bname, bf, budget in (_checks_kernels() if a.only == "checks" else cases()):
        t, tb = median_time(f, a.repeats), median_time(bf, a.repeats)
        rows.append({"kernel": name, "median_s": t, "baseline": bname, "baseline_median_s": tb,
                     "ratio": t / max(tb, 1e-12), "budget_s": budget})
        print(f"{name:<44} {1e3 * t:9.2f} ms   {bname:<34} {1e3 * tb:9.2f} ms   x{t / max(tb, 1e-12):6.2f}",
              flush=True)
    lines = [f"Median of {a.repeats} runs after a warm-up; baseline measured in the same run on the same input "
             f"({os.cpu_count()} cores, load average {load:.1f} at the start).", "",
             "| kernel | median (ms) | baseline | baseline median (ms) | ratio | former test budget (s) |",
             "|---|---:|---|---:|---:|---:|"]
    for r in rows:
        lines.append(f"| {r['kernel']} | {1e3 * r['median_s']:.2f} | {r['baseline']} | "
                     f"{1e3 * r['baseline_median_s']:.2f} | {r['ratio']:.2f} | "
                     f"{'—' if r['budget_s'] is None else format(r['budget_s'], 'g')} |")
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    stem = "kernels_checks" if a.only == "checks" else "kernels"
    (out / f"{stem}.md").write_text("# Kernel speed\n\n" + "\n".join(lines) + "\n")
    (out / f"{stem}.json").write_text(json.dumps({"repeats": a.repeats, "cores": os.cpu_count(), "load_average": load, "rows": rows}, indent=1))
    print("\n".join(lines))
    over = [r["kernel"] for r in rows if r["budget_s"] is not None and r["median_s"] > r["budget_s"]]
    if over:
        print(f"over the former test budget: {', '.join(over)}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
