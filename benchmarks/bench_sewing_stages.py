"""The sewing stages' CPU (cut, bridge, adapt, fill, repair, compact, checks), base code against this tree's.

    .venv/bin/python benchmarks/bench_sewing_stages.py --base-src /tmp/base/src --cases examples/demo/case.json,... [--repeats 6]

Each run is a fresh process (``pipeline.run`` once, as ``facelift run`` runs it); base and new alternate run by
run (the order flipped every other repeat), so that the machine's load falls on both.  Per stage: the median
main-thread CPU seconds (``time.thread_time`` between the pipeline's progress calls: the stage's own work, not the
threads beside it); and the sewing's sum as main-thread CPU, process CPU (every thread) and wall, the whole
surgery's process CPU and wall, the load average at the runs.  Issue 12 (the sewing's fixed cost); not a test.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SEW = ["cut", "bridge", "adapt", "fill", "repair", "compact", "checks"]

CHILD = r"""
import json, sys, time, warnings
warnings.simplefilter("ignore")
from facelift.io.case import load_case
from facelift.surgery import pipeline
acc, cur = {}, {}
def progress(stage, what, dt=None):
    if what == "start":
        cur[stage] = (time.thread_time(), time.process_time())
    else:
        t0, p0 = cur[stage]
        a = acc.setdefault(stage, [0.0, 0.0, 0.0])
        a[0] += time.thread_time() - t0; a[1] += time.process_time() - p0; a[2] += dt
c0 = time.process_time()
r = pipeline.run(load_case(sys.argv[1]), progress=progress)
print(json.dumps({"stages": acc, "surgery_cpu": time.process_time() - c0, "total": r.report["timings_s"]["total"],
                  "valid": r.ok}))
"""


def _run(case, src):
    env = {**os.environ, "PYTHONPATH": str(src)}
    load = os.getloadavg()[0]
    p = subprocess.run([sys.executable, "-c", CHILD, str(case)], capture_output=True, text=True, env=env, cwd="/tmp")
    if p.returncode != 0 or not p.stdout.strip():
        raise RuntimeError(f"{case} with {src}: {p.stderr[-2000:]}")
    d = json.loads(p.stdout.strip().splitlines()[-1])
    d["load"] = load
    return d


def _medians(R) -> dict:
    m = {s: float(np.median([r["stages"].get(s, [0.0])[0] for r in R])) for s in SEW}
    for k, i in (("sew_thread", 0), ("sew_process", 1), ("sew_wall", 2)):
        m[k] = float(np.median([sum(r["stages"].get(s, [0.0, 0.0, 0.0])[i] for s in SEW) for r in R]))
    m["surgery_cpu"] = float(np.median([r["surgery_cpu"] for r in R]))
    m["surgery_wall"] = float(np.median([r["total"] for r in R]))
    m["load"] = (min(r["load"] for r in R), max(r["load"] for r in R))
    m["valid"] = all(r["valid"] for r in R)
    return m


def compare(cases, base_src, repeats) -> str:
    """The markdown table: per capture, base and new medians and new / base."""
    srcs = {"base": Path(base_src), "new": ROOT / "src"}
    rows = []
    for c in cases:
        res = {"base": [], "new": []}
        for i in range(repeats):
            for code in (("base", "new") if i % 2 == 0 else ("new", "base")):
                res[code].append(_run(c, srcs[code]))
        med = {code: _medians(R) for code, R in res.items()}
        name = Path(c).parent.name
        for code in ("base", "new"):
            m = med[code]
            rows.append(f"| {name} | {code} | " + " | ".join(f"{m[s]:.3f}" for s in SEW)
                        + f" | {m['sew_thread']:.3f} | {m['sew_process']:.3f} | {m['sew_wall']:.3f} | "
                          f"{m['surgery_cpu']:.2f} | {m['surgery_wall']:.2f} | {m['load'][0]:.1f}-{m['load'][1]:.1f} | "
                          f"{m['valid']} |")
        b, n = med["base"], med["new"]
        rows.append("| | new / base | " + " | ".join(f"{n[s] / max(b[s], 1e-9):.2f}" for s in SEW) + " | "
                    + " | ".join(f"{n[k] / max(b[k], 1e-9):.2f}" for k in
                                 ("sew_thread", "sew_process", "sew_wall", "surgery_cpu", "surgery_wall")) + " | | |")
        print(f"{name}: done", file=sys.stderr, flush=True)
    head = ("| capture | code | " + " | ".join(SEW) + " | sewing main-thread CPU | sewing process CPU | sewing wall | "
            "surgery process CPU | surgery wall | load | valid |")
    return "\n".join([head, "|---|---|" + "---:|" * (len(SEW) + 5) + "---|---|", *rows])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--base-src", required=True, help="the base code's source tree (e.g. main's, from git archive)")
    ap.add_argument("--cases", default=str(ROOT / "examples" / "demo" / "case.json"),
                    help="case.json files, comma-separated")
    ap.add_argument("--repeats", type=int, default=6)
    a = ap.parse_args(argv)
    print(compare(a.cases.split(","), a.base_src, a.repeats))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
