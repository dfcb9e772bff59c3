"""Face accuracy, validity and time of facelift against the alternatives (issue 5 section 3, issue 4).

    .venv/bin/python benchmarks/bench_accuracy.py [--subjects 10] [--first-seed 1] [--methods ...]

The same as ``facelift bench`` (:mod:`facelift.evaluation.bench`), with the repository's
folders as defaults: cases cached in ``benchmarks/work/cases``, results in
``benchmarks/results/accuracy.{md,json,png}`` and pictures of the worst
subject (``accuracy_worst_pyramids_*.png``).  Options: ``facelift bench --help``.
"""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def main(argv=None):
    from facelift.evaluation.bench import main as bench_main

    argv = list(sys.argv[1:] if argv is None else argv)
    if not any(a == "--work" or a.startswith("--work=") for a in argv):
        argv += ["--work", str(ROOT / "benchmarks" / "work" / "cases")]
    if not any(a == "--out" or a.startswith("--out=") for a in argv):
        argv += ["--out", str(ROOT / "benchmarks" / "results")]
    return bench_main(argv)


if __name__ == "__main__":
    sys.exit(main())
