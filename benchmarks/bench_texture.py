"""Texturing (issue 14): held-out photo-consistency, seams and time over synthetic subjects.

For each subject (seed), a synthetic capture (``facelift synth``: colour
photographs of a known skin texture, four face views, the twelve-camera
ring at half size, one spare frontal photograph) is run through the surgery
and textured from every photograph but the spare one; the result is
rendered from the spare camera and compared with it on the face
(PSNR, SSIM; :mod:`facelift.texture.evaluate`).  Baselines measured in the
same run on the same result: per-vertex colour from the best view, and
per-face best view without the smoothness term.

    .venv/bin/python benchmarks/bench_texture.py [--subjects 5] [--size 4096] [--work /tmp/bench_texture]
        [--out benchmarks/results]

Writes ``texture.md`` and ``texture.json`` (atomically) and the seam picture
of the first subject (``texture_seams.png``).
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def one_subject(seed: int, work: Path, size: int) -> dict:
    from facelift.api import save_result, texture_output
    from facelift.capture.synth import synthesize
    from facelift.io.case import load_case
    from facelift.surgery.pipeline import run

    case_dir = work / f"subject_{seed:03d}"
    if not (case_dir / "texture.json").is_file():
        synthesize(case_dir, seed=seed)
    out = work / f"run_{seed:03d}"
    if not (out / "template_vertex.npy").is_file():
        res = run(load_case(case_dir / "case.json"))
        save_result(res, out, report=False)
    t0 = time.perf_counter()
    block = texture_output(out, size=size, figures=(seed == 0), no_smoothness_baseline=True)
    block["wall_s"] = round(time.perf_counter() - t0, 2)
    block["seed"] = seed
    block["out"] = str(out)
    return block


def table(rows: list[dict]) -> str:
    cols = [("seed", "seed", "{}"), ("faces", "triangles", "{}"), ("photos", "photos", "{}"),
            ("holdout_psnr_db", "texture PSNR dB", "{:.2f}"), ("baseline_psnr_db", "per-vertex PSNR dB", "{:.2f}"),
            ("holdout_psnr_db_with_eyes", "texture PSNR dB, face with eyes", "{:.2f}"),
            ("no_smoothness_psnr_db", "no-smoothness PSNR dB", "{:.2f}"), ("holdout_ssim", "texture SSIM", "{:.3f}"),
            ("baseline_ssim", "per-vertex SSIM", "{:.3f}"), ("no_smoothness_ssim", "no-smoothness SSIM", "{:.3f}"),
            ("seam_edges_face", "face seam edges", "{}"), ("no_smoothness_seam_edges_face", "face seam edges, no smoothness", "{}"),
            ("unseen_faces", "unseen faces", "{}"), ("texture_s", "texturing s", "{:.1f}")]
    for r in rows:
        r["photos"] = len(r["photographs"])
        r["texture_s"] = r["timings_s"]["total"]
    lines = ["| " + " | ".join(c[1] for c in cols) + " |", "|" + "---|" * len(cols)]
    for r in rows:
        lines.append("| " + " | ".join(c[2].format(r[c[0]]) if r.get(c[0]) is not None else "-" for c in cols) + " |")
    med = {c[0]: statistics.median([r[c[0]] for r in rows if r.get(c[0]) is not None]) for c in cols[1:]
           if any(r.get(c[0]) is not None for r in rows)}
    lines.append("| **median** | " + " | ".join(c[2].format(med[c[0]]) if c[0] in med else "-" for c in cols[1:]) + " |")
    return "\n".join(lines), med


def diffs(rows: list[dict]) -> str:
    """Per-subject PSNR gains of the texture over both baselines, and their medians."""
    out = []
    for key, name in (("baseline_psnr_db", "per-vertex colour"), ("no_smoothness_psnr_db", "no smoothness")):
        d = [r["holdout_psnr_db"] - r[key] for r in rows if r.get(key) is not None]
        if d:
            out.append(f"Texture minus {name}, PSNR per subject: {', '.join(f'{x:+.2f}' for x in d)} dB "
                       f"(median {statistics.median(d):+.2f} dB).")
    return "\n".join(out) + "\n"


def regions(rows: list[dict]) -> str:
    """Median PSNR and share of the squared error per region of the held-out face (texture, per-vertex colour)."""
    lines = ["| method | " + " | ".join(f"{k} PSNR dB | {k} error share" for k in ("band", "seam", "interior")) + " |",
             "|" + "---|" * 7]
    for key, name in (("holdout_regions", "texture"), ("baseline_regions", "per-vertex colour")):
        rs = [r[key] for r in rows if r.get(key)]
        if not rs:
            continue
        cells = []
        for k in ("band", "seam", "interior"):
            cells.append(f"{statistics.median([x[k]['psnr_db'] for x in rs]):.2f}")
            cells.append(f"{statistics.median([x[k]['error_share'] for x in rs]):.2f}")
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--subjects", type=int, default=5)
    ap.add_argument("--size", type=int, default=4096)
    ap.add_argument("--work", default="/tmp/bench_texture")
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results"))
    a = ap.parse_args(argv)
    work, out = Path(a.work), Path(a.out)
    work.mkdir(parents=True, exist_ok=True)
    rows = []
    for seed in range(a.subjects):
        r = one_subject(seed, work, a.size)
        rows.append(r)
        print(f"seed {seed}: texture {r.get('holdout_psnr_db')} dB / per-vertex {r.get('baseline_psnr_db')} dB / "
              f"no smoothness {r.get('no_smoothness_psnr_db')} dB; face seams {r.get('seam_edges_face')} vs "
              f"{r.get('no_smoothness_seam_edges_face')}; {r['timings_s']}", flush=True)
    md, med = table(rows)
    steps = {k: statistics.median([r["timings_s"][k] for r in rows]) for k in rows[0]["timings_s"]}
    from facelift.io.atomic import atomic_write_bytes, atomic_write_json, atomic_write_text

    load = open("/proc/loadavg").read().split()[0] if Path("/proc/loadavg").exists() else "?"
    text = (f"# Texturing benchmark (issue 14)\n\n{a.subjects} synthetic subjects (seeds 0..{a.subjects - 1}), atlas "
            f"{a.size}, every photograph but the held-out frontal one; PSNR / SSIM on the face of the held-out "
            f"photograph after a per-channel gain fit (the held-out camera's exposure is its own).  Baselines in "
            f"the same run on the same result: per-vertex colour from the best view; per-face best view without "
            f"the smoothness term.\n\n{md}\n\nMedian seconds per step: "
            + ", ".join(f"{k} {v:.2f}" for k, v in steps.items())
            + f" (load average {load} on 2 cores while measuring).\n\n"
            + diffs(rows)
            + "\nWhere the held-out error is (medians over the subjects; band: within 10 px of the face mask's "
              "border; seam: within 2 px of a face on a seam of the texture; interior: the rest):\n\n"
            + regions(rows))
    atomic_write_text(out / "texture.md", text)
    atomic_write_json(out / "texture.json", {"rows": rows, "median": med, "median_steps_s": steps})
    seams = Path(rows[0]["out"]) / "fig_texture_seams.png"
    if seams.exists():
        atomic_write_bytes(out / "texture_seams.png", seams.read_bytes())
    views = Path(rows[0]["out"]) / "fig_texture_views.png"
    if views.exists():
        atomic_write_bytes(out / "texture_views.png", views.read_bytes())
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
