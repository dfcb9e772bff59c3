"""Speed of `facelift run`: per-stage medians on the default case, and how each stage grows
with the body's size (20k to 1M triangles).

The baseline, measured in the same run, is reading the body mesh itself (what any tool
must pay) and the smallest body size (each stage's growth factor is relative to it).

    .venv/bin/python benchmarks/bench_speed.py [--repeats 5] [--out benchmarks/results]

Bodies of different sizes are the same synthetic capture (seed 0) carved at 16 mm and
8 mm voxels, and the 8 mm and 5.6 mm bodies split 1-to-4 once (and the 8 mm body twice:
1.1M triangles) by flat midpoint subdivision, the same surface with 4x (16x) the
triangles; the clicks and cameras are shared.
"""

from __future__ import annotations

import argparse
import json
import shutil
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def make_cases(work: Path):
    import trimesh

    from facelift.capture.synth import synthesize

    cases = []
    for voxel, subdiv in ((0.016, 0), (0.008, 0), (0.008, 1), (0.0056, 1), (0.008, 2)):
        base = work / f"v{voxel * 1000:.1f}mm"
        if not (base / "case.json").is_file():
            synthesize(base, seed=0, voxel=voxel)
        d = base if subdiv == 0 else work / f"v{voxel * 1000:.1f}mm_x{4 ** subdiv}"
        if subdiv and not (d / "case.json").is_file():
            shutil.copytree(base, d, dirs_exist_ok=True)
            m = trimesh.load(base / "body.ply", process=False)
            V, F = m.vertices, m.faces
            for _ in range(subdiv):
                V, F = trimesh.remesh.subdivide(V, F)
            trimesh.Trimesh(V, F, process=False).export(d / "body.ply")
        cases.append(d / "case.json")
    return cases


def time_case(path: Path, repeats: int):
    from facelift.io.case import load_case
    from facelift.io.meshes import read_mesh
    from facelift.surgery.pipeline import run

    rows = []
    read_t = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        read_mesh(path.parent / "body.ply")
        read_t.append(time.perf_counter() - t0)
    case = load_case(path)
    for _ in range(repeats):
        res = run(case)
        rows.append(res.report["timings_s"])
    stages = list(rows[0])
    med = {s: statistics.median(r[s] for r in rows) for s in stages}
    return {"case": str(path), "faces": case.body.n_faces, "read_body_s": statistics.median(read_t),
            "stages_s": med, "valid": bool(res.ok), "result_faces": res.mesh.n_faces}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--work", default=str(ROOT / "benchmarks" / "work" / "speed"))
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results"))
    a = ap.parse_args(argv)
    work, out = Path(a.work), Path(a.out)
    work.mkdir(parents=True, exist_ok=True)
    out.mkdir(parents=True, exist_ok=True)
    # warm-up: imports, numba compilation, EGL context
    from facelift.surgery.pipeline import run

    demo = ROOT / "examples" / "demo" / "case.json"
    run(demo)
    results = [time_case(demo, a.repeats)]
    for c in make_cases(work):
        results.append(time_case(c, a.repeats))
    results[1:] = sorted(results[1:], key=lambda r: r["faces"])
    base = results[1]
    stages = [s for s in results[0]["stages_s"] if s != "total"] + ["total"]
    lines = ["| body | triangles | read body (baseline) | " + " | ".join(stages) + " | valid |",
             "|---|---:|---:|" + "---:|" * len(stages) + "---|"]
    for r in results:
        name = "demo" if r is results[0] else Path(r["case"]).parent.name
        lines.append(f"| {name} | {r['faces']} | {r['read_body_s']:.3f} | "
                     + " | ".join(f"{r['stages_s'].get(s, float('nan')):.3f}" for s in stages)
                     + f" | {r['valid']} |")
    lines.append("")
    lines.append(f"Growth from {base['faces']} to {results[-1]['faces']} triangles "
                 f"({results[-1]['faces'] / base['faces']:.1f}x):")
    for s in stages:
        g = results[-1]["stages_s"][s] / max(base["stages_s"][s], 1e-9)
        lines.append(f"- {s}: x{g:.1f}")
    table = "\n".join(lines)
    print(f"median of {a.repeats} runs per body, seconds\n")
    print(table)
    (out / "speed.md").write_text(f"Median of {a.repeats} runs per body, seconds.\n\n" + table + "\n")
    (out / "speed.json").write_text(json.dumps(results, indent=2))
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        scal = results[1:]
        n = [r["faces"] for r in scal]
        fig, ax = plt.subplots(figsize=(7, 4.5))
        for s in stages:
            ax.loglog(n, [max(r["stages_s"][s], 1e-4) for r in scal], "o-", label=s, lw=2 if s == "total" else 1)
        ax.loglog(n, [r["read_body_s"] for r in scal], "k--", label="read body (baseline)")
        ax.set_xlabel("body triangles")
        ax.set_ylabel("seconds (median)")
        ax.set_title("facelift run: time per stage vs body size")
        ax.legend(fontsize=7, ncol=2)
        ax.grid(True, which="both", alpha=0.3)
        fig.tight_layout()
        fig.savefig(out / "speed.png", dpi=120)
    except Exception as e:  # the table is the result; the plot is a convenience
        print(f"(no plot: {e})", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
