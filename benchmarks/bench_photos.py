"""The photo stages on photographs that are not ours (issue 11, session 13): keying, the stereo gate, the face error.

    .venv/bin/python benchmarks/bench_photos.py CASE_DIR [CASE_DIR ...] --out rows.jsonl [--variant NAME=JSON ...]
    .venv/bin/python benchmarks/bench_photos.py --table rows_a.jsonl rows_b.jsonl ...
    .venv/bin/python benchmarks/bench_photos.py --keying CASE_DIR [CASE_DIR ...]

Per capture (a folder with ``case.json`` and ``ground_truth/``, any generator) and variant (``run()``
keywords as JSON; ``default={}`` unless given): the default pipeline's face error (mean / p95 mm over the
visible true face, :func:`bench_accuracy_raw.face_samples`), the error by region (each sample to its nearest
template CP, left and right merged), how many photographs the silhouette fit used and why it skipped the
others, and the stereo stage's gate (each photograph's fine-texture level and ratio, the photographs used,
the agreement share).  One JSON line per capture and variant.  It uses only ``facelift``'s public run() and
evaluation, so the same script measures main (``PYTHONPATH`` at main's ``src``) and a branch in the same
session.  ``--table``: a markdown table of rows written before, the files in order (label = file stem).
``--keying``: what the keying decides on each whole photograph, and why.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))


def measure(d: Path, kw: dict) -> dict:
    """One capture ``d`` with ``run(case, **kw)``: the row (see the module's docstring)."""
    from bench_accuracy_raw import _base, face_samples

    from facelift.errors import FaceliftError
    from facelift.evaluation.bench import load_ground_truth
    from facelift.evaluation.evaluate import surface_distance
    from facelift.io.case import load_case
    from facelift.surgery.pipeline import run

    case = load_case(d / "case.json")
    gt = load_ground_truth(d, case)
    T = case.template
    P, near = face_samples(case, gt)
    groups = np.array([_base(n) for n in T.cp_names])
    row = {"capture": d.name}
    t0 = time.process_time()
    with warnings.catch_warnings(record=True) as told:
        warnings.simplefilter("always")
        try:
            res = run(case, **kw)
        except FaceliftError as e:
            return {**row, "error": str(e).splitlines()[0]}
    row["cpu_s"] = round(time.process_time() - t0, 2)
    row["valid"] = bool(res.ok)
    e = surface_distance(P, res.mesh.V, res.mesh.F) * 1000
    row.update(mean_mm=round(float(e.mean()), 4), p95_mm=round(float(np.percentile(e, 95)), 4))
    g = groups[near]
    row["region"] = {k: [round(float((g == k).mean()), 4), round(float(e[g == k].mean()), 3)]
                     for k in dict.fromkeys(groups) if (g == k).any()}
    sil = res.report.get("silhouette", {})
    row["silhouette_used"] = [u["camera"] for u in sil.get("photos_used", [])]
    row["silhouette_skipped"] = {k: v for k, v in sil.get("photos_skipped", {}).items() if v != "no photograph"}
    st = res.report.get("stereo", {})
    row["stereo_used"] = st.get("photos_used", [])
    row["stereo_texture"] = st.get("texture", {})
    row["stereo_disagree"] = st.get("disagree")
    row["stereo_consistent"] = st.get("consistent_share_by_pass", [])
    row["stereo_matched"] = st.get("matched_by_pass", [])
    row["stereo_seen"] = st.get("seen_by_pass", [])
    row["warnings"] = [str(w.message)[:200] for w in told]
    return row


def keying_rows(d: Path) -> list:
    """Per photograph of the capture ``d``: what :func:`facelift.surgery.silhouette.foreground` decides on the whole
    photograph and why (usable, confidence, reason)."""
    from facelift.io.case import load_case
    from facelift.io.textured import read_photo
    from facelift.surgery.silhouette import foreground

    case = load_case(d / "case.json")
    out = []
    for cam in case.cameras.values():
        if cam.image is None:
            continue
        fg = foreground(read_photo(cam))
        out.append({"capture": d.name, "camera": cam.name, "usable": fg.usable, "confidence": round(fg.confidence, 3),
                    "reason": fg.reason})
    return out


def table(files) -> str:
    rows = {}
    for f in files:
        for line in Path(f).read_text().splitlines():
            r = json.loads(line)
            rows.setdefault(r["capture"], {})[f"{Path(f).stem}:{r['variant']}"] = r
    labels = list(dict.fromkeys(k for v in rows.values() for k in v))
    out = ["| capture | " + " | ".join(f"{k} mean / p95 mm (sil. photos, stereo photos)" for k in labels) + " |",
           "|---" * (len(labels) + 1) + "|"]
    for c, v in rows.items():
        cells = []
        for k in labels:
            r = v.get(k)
            if r is None or "error" in r:
                cells.append("-" if r is None else r["error"][:40])
                continue
            cells.append(f"{r['mean_mm']:.3f} / {r['p95_mm']:.2f} ({len(r['silhouette_used'])}, {len(r['stereo_used'])})"
                         + ("" if r["valid"] else " invalid"))
        out.append(f"| {c} | " + " | ".join(cells) + " |")
    med = []
    for k in labels:
        ok = [v[k] for v in rows.values() if k in v and "error" not in v[k]]
        med.append(f"{statistics.median(r['mean_mm'] for r in ok):.3f} / {statistics.median(r['p95_mm'] for r in ok):.2f}"
                   if ok else "-")
    out.append("| median | " + " | ".join(med) + " |")
    return "\n".join(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("cases", nargs="*", type=Path)
    ap.add_argument("--out", type=Path)
    ap.add_argument("--variant", action="append", default=[], help="NAME=JSON run() keywords (default: default={})")
    ap.add_argument("--table", nargs="+", help="print a table of rows files")
    ap.add_argument("--keying", action="store_true", help="only the keying of each whole photograph (one line each)")
    a = ap.parse_args(argv)
    if a.table:
        print(table(a.table))
        return 0
    if a.keying:
        rows = [r for d in a.cases for r in keying_rows(d)]
        for r in rows:
            print(json.dumps(r), flush=True)
        print(f"usable {sum(r['usable'] for r in rows)} of {len(rows)}")
        return 0
    variants = dict(v.split("=", 1) for v in a.variant) or {"default": "{}"}
    for d in a.cases:
        for name, js in variants.items():
            row = {"variant": name, **measure(d, json.loads(js))}
            print(json.dumps({k: row.get(k) for k in ("capture", "variant", "mean_mm", "p95_mm", "silhouette_used",
                                                      "stereo_used", "error")}), flush=True)
            if a.out:
                with open(a.out, "a") as fh:
                    fh.write(json.dumps(row) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
