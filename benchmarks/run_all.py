"""Run every benchmark in turn: speed, kernel speed, accuracy against the alternatives, robustness sweep.

    .venv/bin/python benchmarks/run_all.py [--quick] [--only speed,kernels,accuracy,robustness]

Each benchmark runs in its own process (clean timings, no state shared), one
after the other (never in parallel: their times would disturb each other), and
writes its tables, JSON and plots into ``benchmarks/results/``.  Synthesised
cases are cached in ``benchmarks/work/`` (git-ignored), so a second run only
pays for the surgery.  ``--quick`` is a smoke test: fewer repeats, subjects and
configurations.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="smoke test: fewer repeats, subjects and configurations")
    ap.add_argument("--only", default="speed,kernels,accuracy,robustness", help="comma-separated subset to run")
    ap.add_argument("--out", default=str(HERE / "results"))
    a = ap.parse_args(argv)
    only = [x.strip() for x in a.only.split(",") if x.strip()]
    py = sys.executable
    jobs = {
        "speed": [py, str(HERE / "bench_speed.py"), "--out", a.out] + (["--repeats", "1"] if a.quick else []),
        "kernels": [py, str(HERE / "bench_kernels.py"), "--out", a.out] + (["--repeats", "1"] if a.quick else []),
        "accuracy": [py, str(HERE / "bench_accuracy.py"), "--out", a.out] + (["--subjects", "2"] if a.quick else []),
        "robustness": [py, str(HERE / "bench_robustness.py"), "--out", a.out] + (["--quick"] if a.quick else []),
    }
    unknown = set(only) - set(jobs)
    if unknown:
        ap.error(f"unknown benchmark(s) {sorted(unknown)}; known: {', '.join(jobs)}")
    status = 0
    for name in only:
        t0 = time.perf_counter()
        print(f"== {name}: {' '.join(jobs[name][1:])}", flush=True)
        rc = subprocess.call(jobs[name], cwd=ROOT)
        print(f"== {name}: exit {rc}, {time.perf_counter() - t0:.0f} s", flush=True)
        status = status or rc
    return status


if __name__ == "__main__":
    sys.exit(main())
