"""The surface under the chin (issue 11's throat): variants of the under-chin fusion, per capture and per region.

    .venv/bin/python benchmarks/bench_throat.py OUT.jsonl CASE_DIR[,CASE_DIR...] [--variants base,chin]
    .venv/bin/python benchmarks/bench_throat.py --table OUT.jsonl [OUT2.jsonl ...] [--base base] [--cands chin]

Each ``CASE_DIR`` holds ``case.json`` and ``ground_truth/`` (``facelift synth``, ``bench_accuracy_raw.py``'s
captures, or another generator's with ``cps.json`` flat or under ``"points"``).  Per capture and variant
(:data:`VARIANTS`, run through :func:`facelift.surgery.pipeline.run` on the same case) it appends one JSON line:
validity, face error mean / p95 (the samples of ``bench_accuracy_raw.face_samples``) and, per region (each sample
attributed to its nearest template CP, left and right merged, as ``bench_accuracy_raw``), the mean error and the
mean signed error (> 0: the result outside the truth).  ``--table`` prints the Markdown tables of
``benchmarks/results/throat_s13.md`` from such files: medians per set of captures (by name prefix) and every
capture's row, the base and the candidates from the same run.
"""

from __future__ import annotations

import json
import statistics as st
import sys
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

#: name -> run() keywords (``"_pipeline"``: :mod:`facelift.surgery.pipeline` constants for the run, restored after)
VARIANTS = {
    "base": {"deform_options": {"chin_fuse": 0.0}},  # session 12's default: no fusion under the chin
    "chin": {},  # the default now (pipeline.CHIN_FUSE and its neighbours)
    "pyramids": {"deform": "pyramids"},  # the paper's method, unchanged
}

#: the regions printed in every row (the rest only when a median moves by more than 0.03 mm)
FOCUS = ("throat", "chin_under", "neck", "jaw", "chin", "jaw_angle")

#: name prefix -> set of captures
SETS = {"i11": "issue 11's kind, trial 15's generator (/tmp/lead/i11)", "t15": "trial 15's captures",
        "t10": "tuning t101-t104", "e2": "evaluation e201-e212", "s13": "own synth captures"}


def run(out: Path, cases, names) -> None:
    import bench_accuracy_raw as B
    from facelift.errors import FaceliftError
    from facelift.evaluation.bench import load_ground_truth
    from facelift.evaluation.evaluate import surface_distance
    from facelift.evaluation.tail import signed_errors
    from facelift.io.case import load_case
    from facelift.surgery import pipeline as pl

    warnings.simplefilter("ignore")
    for c in cases:
        d = Path(c)
        case = load_case(d / "case.json")
        gt = load_ground_truth(d, case)
        P, near, Nt = B.face_samples(case, gt, normals=True)
        groups = np.array([B._base(n) for n in case.template.cp_names])[near]
        for name in names:
            kw = json.loads(json.dumps(VARIANTS[name]))
            consts = kw.pop("_pipeline", {})
            saved = {k: getattr(pl, k) for k in consts}
            t0 = time.process_time()
            try:
                for k, v in consts.items():
                    setattr(pl, k, v)
                res = pl.run(case, **kw)
            except FaceliftError as e:
                row = {"case": d.name, "variant": name, "error": f"{type(e).__name__}: {str(e).splitlines()[0]}"}
            else:
                e = surface_distance(P, res.mesh.V, res.mesh.F) * 1000
                s = signed_errors(P, Nt, res.mesh.V, res.mesh.F) * 1000
                row = {"case": d.name, "variant": name, "valid": bool(res.ok), "mean": float(e.mean()),
                       "p95": float(np.percentile(e, 95)), "cpu": time.process_time() - t0,
                       "region": {g: [float(e[groups == g].mean()), float(s[groups == g].mean())]
                                  for g in dict.fromkeys(groups)}}
            finally:
                for k, v in saved.items():
                    setattr(pl, k, v)
            with out.open("a") as f:
                f.write(json.dumps(row) + "\n")
            print(json.dumps({k: row[k] for k in ("case", "variant", "mean", "p95", "valid") if k in row}), flush=True)


def table(files, base: str, cands) -> str:
    rows = [json.loads(line) for f in files for line in Path(f).read_text().splitlines() if line.strip()]
    by = {(r["case"], r["variant"]): r for r in rows if "region" in r}
    vs = [base] + list(cands)
    cases = sorted({c for c, v in by if v == base and all((c, w) in by for w in vs)})
    out = []
    for prefix, label in list(SETS.items()) + [("", "all")]:
        cs = [c for c in cases if c.startswith(prefix)]
        if not cs:
            continue
        out += [f"### {label} ({len(cs)} captures)", "",
                "| variant | median mean mm | median p95 mm | invalid | " + " | ".join(FOCUS) + " |",
                "|---|---:|---:|---:|" + "---:|" * len(FOCUS)]
        for v in vs:
            reg = [st.median(by[c, v]["region"][g][0] for c in cs) for g in FOCUS]
            out.append(f"| {v} | {st.median(by[c, v]['mean'] for c in cs):.3f} | "
                       f"{st.median(by[c, v]['p95'] for c in cs):.3f} | {sum(not by[c, v]['valid'] for c in cs)} | "
                       + " | ".join(f"{x:.2f}" for x in reg) + " |")
        moved = []
        for g in by[cs[0], base]["region"]:
            b = st.median(by[c, base]["region"][g][0] for c in cs)
            for v in cands:
                x = st.median(by[c, v]["region"][g][0] for c in cs)
                if g not in FOCUS and abs(x - b) > 0.03:
                    moved.append(f"{g} {v} {b:.2f} -> {x:.2f}")
        out += ["", "Other regions whose median moved by more than 0.03 mm: " + ("; ".join(moved) or "none") + ".", ""]
    out += ["### per capture (face mean / p95 mm; throat, chin_under mean / signed mm)", "",
            "| capture | " + " | ".join(vs) + " |", "|---|" + "---|" * len(vs)]
    for c in cases:
        cells = []
        for v in vs:
            r = by[c, v]
            t, u = r["region"]["throat"], r["region"]["chin_under"]
            cells.append(f"{r['mean']:.3f} / {r['p95']:.2f}; {t[0]:.2f} / {t[1]:+.2f}, {u[0]:.2f} / {u[1]:+.2f}"
                         + ("" if r["valid"] else " INVALID"))
        out.append(f"| {c} | " + " | ".join(cells) + " |")
    return "\n".join(out)


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] == "--table":
        files = [a for a in argv[1:] if not a.startswith("--") and a.endswith(".jsonl")]
        base = argv[argv.index("--base") + 1] if "--base" in argv else "base"
        cands = argv[argv.index("--cands") + 1].split(",") if "--cands" in argv else ["chin"]
        print(table(files, base, cands))
        return 0
    names = argv[argv.index("--variants") + 1].split(",") if "--variants" in argv else ["base", "chin"]
    unknown = [n for n in names if n not in VARIANTS]
    if len(argv) < 2 or unknown:
        print(__doc__ if not unknown else f"unknown variant(s) {unknown}: one of {list(VARIANTS)}", file=sys.stderr)
        return 2
    run(Path(argv[0]), argv[1].split(","), names)
    return 0


if __name__ == "__main__":
    sys.exit(main())
