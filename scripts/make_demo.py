#!/usr/bin/env python
"""Regenerate the bundled demo case ``examples/demo/`` (and, with --docs, the synth pictures).

    python scripts/make_demo.py            # examples/demo from seed 0, default settings
    python scripts/make_demo.py --docs     # also docs/img/synth_*.png and the numbers of docs/synth.md

The demo is a normal ``facelift synth`` case (binary PLY, PNG), small enough to
commit; the script prints every file's size.
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def sizes(folder: Path) -> int:
    total = 0
    for p in sorted(folder.rglob("*")):
        if p.is_file():
            n = p.stat().st_size
            total += n
            print(f"  {p.relative_to(folder)}: {n / 1024:.0f} KiB")
    print(f"  total: {total / 1024 / 1024:.2f} MiB")
    return total


def _mark(rgb: np.ndarray, uv: np.ndarray, color=(255, 0, 200), r: int = 5) -> np.ndarray:
    out = rgb.copy()
    h, w = out.shape[:2]
    for u, v in np.round(uv).astype(int):
        for d in range(-r, r + 1):
            for x, y in ((u + d, v), (u, v + d)):
                if 0 <= x < w and 0 <= y < h:
                    out[y, x] = color
    return out


def docs_pictures(case_dir: Path, out_dir: Path) -> dict:
    """Photo with clicks, and VH body (front + face close-up next to the true face)."""
    from PIL import Image

    from facelift.io.meshes import read_mesh
    from facelift.viz.render import render, save_png, view_camera

    case = json.loads((case_dir / "case.json").read_text())
    gt = json.loads((case_dir / "ground_truth" / "cps.json").read_text())
    studio = json.loads((case_dir / "ground_truth" / "studio.json").read_text())
    vh = read_mesh(case_dir / "body.ply")
    true = read_mesh(case_dir / "ground_truth" / "mesh.ply")
    out_dir.mkdir(parents=True, exist_ok=True)

    name = next(n for n in case["cameras"] if n.startswith("face_left"))
    rgb = np.asarray(Image.open(case_dir / case["cameras"][name]["image"]).convert("RGB"))
    clicks = np.array(list(case["points_2d"][name].values()))
    save_png(out_dir / "synth_photo_left.png", _mark(rgb, clicks))

    R = np.asarray(studio["makehuman_to_studio"]["R"])
    front = R @ [0.0, 0.0, 1.0]
    up = (0.0, 0.0, 1.0)
    cam = view_camera(vh.V, azimuth_deg=0, front=front, size=(520, 900), fov_deg=25)
    body_img, _ = render(vh.V, vh.F, cam)
    cps = np.array(list(gt["points"].values()))
    head = true.V[np.linalg.norm(true.V - cps.mean(0), axis=1) < 0.16]
    close = view_camera(head, azimuth_deg=25, elevation_deg=5, front=front, size=(450, 450), fov_deg=20)
    vh_face, _ = render(vh.V, vh.F, close, wireframe=True, wire_color=(0.25, 0.25, 0.3))
    vh_face_s, _ = render(vh.V, vh.F, close)
    true_face, _ = render(true.V, true.F, close)
    true_wire, _ = render(true.V, true.F, close, wireframe=True, wire_color=(0.25, 0.25, 0.3))
    # top: the VH face (wireframe, shaded); bottom: the true face (wireframe, shaded)
    right = np.concatenate([np.concatenate([vh_face, vh_face_s], 1), np.concatenate([true_wire, true_face], 1)], 0)
    # layout: body (520x900) | 2x2 grid of 450 squares (900 tall)
    panel = np.full((900, 520 + 900, 3), 255, np.uint8)
    panel[:, :520] = body_img
    panel[:, 520:] = right
    save_png(out_dir / "synth_vh_body.png", panel)
    return {"photo": name}


def measure(case_summary: dict, n_pairs: int = 8) -> dict:
    from facelift.capture import subjects

    Vs = [subjects.subject_vertices(subjects.random_params(s)) * 100.0 for s in range(n_pairs)]  # dm -> mm
    rig = [subjects.face_displacement(Vs[a], Vs[b]) for a, b in itertools.combinations(range(n_pairs), 2)]
    sim = [subjects.face_displacement(Vs[a], Vs[b], similarity=True)
           for a, b in itertools.combinations(range(n_pairs), 2)]
    out = {"face_rigid_mean_mm": float(np.mean([r["mean"] for r in rig])),
           "face_rigid_mean_range_mm": [float(min(r["mean"] for r in rig)), float(max(r["mean"] for r in rig))],
           "face_rigid_max_mm": float(np.mean([r["max"] for r in rig])),
           "face_similarity_mean_mm": float(np.mean([r["mean"] for r in sim])),
           "face_similarity_max_mm": float(np.mean([r["max"] for r in sim])),
           "pairs": len(rig)}
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=ROOT / "examples" / "demo")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--docs", action="store_true", help="also write docs/img/synth_*.png and print measurements")
    ap.add_argument("--bench", type=int, default=0, metavar="K", help="also time K more subjects (seeds 1..K)")
    args = ap.parse_args(argv)

    from facelift.capture.synth import synthesize

    t = time.perf_counter()
    summary = synthesize(args.out, seed=args.seed)
    print(f"wrote {args.out} in {time.perf_counter() - t:.1f} s")
    print(json.dumps({k: v for k, v in summary.items() if k != "case"}, indent=1))
    sizes(args.out)
    if args.docs:
        docs_pictures(args.out, ROOT / "docs" / "img")
        print(json.dumps(measure(summary), indent=1))
    if args.bench:
        import tempfile

        rows = []
        with tempfile.TemporaryDirectory() as tmp:
            for s in range(1, args.bench + 1):
                r = synthesize(Path(tmp) / f"s{s}", seed=s)
                rows.append(r)
                print(f"seed {s}: total {r['total_s']:.1f} s  {r['timings_s']}  VH {r['vh_triangles']} tris, "
                      f"true->VH mean {r['true_to_vh_mm']['mean']:.1f} p95 {r['true_to_vh_mm']['p95']:.1f} "
                      f"max {r['true_to_vh_mm']['max']:.1f} mm, face mean {r['face_true_to_vh_mm']['mean']:.1f} "
                      f"p95 {r['face_true_to_vh_mm']['p95']:.1f} max {r['face_true_to_vh_mm']['max']:.1f} mm, "
                      f"clicks {r['clicks']}")
        print("mean over seeds:")
        for key in ("true_to_vh_mm", "vh_to_true_mm", "face_true_to_vh_mm"):
            print(f"  {key}: " + ", ".join(f"{k} {np.mean([r[key][k] for r in rows]):.1f}" for k in ("mean", "p95", "max")))
        print(f"  triangles {np.mean([r['vh_triangles'] for r in rows]):.0f} "
              f"(min {min(r['vh_triangles'] for r in rows)}, max {max(r['vh_triangles'] for r in rows)})")
        for k in rows[0]["timings_s"]:
            print(f"  {k}: {np.mean([r['timings_s'][k] for r in rows]):.2f} s")
        print(f"  total: {np.mean([r['total_s'] for r in rows]):.2f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
