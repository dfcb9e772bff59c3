"""numba's cached-kernel loads in a fresh process: numba's own against :mod:`facelift.kernel_cache` (issue 12).

Each child is a fresh interpreter that runs ``facelift run`` on a case in-process (``facelift.cli.main``, the
report included unless ``--no-report``) with ``numba.core.dispatcher.Dispatcher.compile`` timed (the CPU
time of this thread inside it: loading a cached kernel, or compiling a missing one), and prints one JSON
line: the kernels loaded, the CPU in their loads, the process's CPU and wall.  The two modes alternate
(``FACELIFT_NUMBA_LOADS=numba``: numba's own loads; unset: facelift's), medians of ``--repeats`` each, with
the load average at each child's start (this machine is shared: compare the CPU columns).

    python benchmarks/bench_kernel_loads.py [--case examples/demo/case.json] [--repeats 5] [--no-report]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

CHILD = r"""
import json, resource, sys, time
c0, t0 = time.process_time(), time.perf_counter()
from numba.core import dispatcher
loads = []
_compile = dispatcher.Dispatcher.compile
def compile(self, sig):
    t = time.thread_time()
    try:
        return _compile(self, sig)
    finally:
        loads.append(time.thread_time() - t)
dispatcher.Dispatcher.compile = compile
from facelift.cli import main
rc = main(sys.argv[1:])
from facelift.kernel_cache import installed
ru = resource.getrusage(resource.RUSAGE_SELF)
print(json.dumps({"rc": rc, "kernels": len(loads), "loads_cpu_s": sum(loads), "cpu_s": ru.ru_utime + ru.ru_stime,
                  "wall_s": time.perf_counter() - t0, "fast": installed()}))
"""


def child(case: str, out: str, mode: str, report: bool, src: Path) -> dict:
    env = {k: v for k, v in os.environ.items() if k != "FACELIFT_NUMBA_LOADS"}
    env.update(PYTHONPATH=str(src), FACELIFT_BACKGROUND="0")
    if mode == "numba":
        env["FACELIFT_NUMBA_LOADS"] = "numba"
    args = ["run", case, "-o", out, "-q"] + ([] if report else ["--no-report"])
    load = os.getloadavg()[0]
    p = subprocess.run([sys.executable, "-c", CHILD, *args], env=env, capture_output=True, text=True)
    if p.returncode != 0:
        raise SystemExit(f"child failed ({mode}): {p.stderr[-1500:]}")
    got = json.loads(p.stdout.strip().splitlines()[-1])
    got["load"] = load
    return got


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--case", default=str(ROOT / "examples" / "demo" / "case.json"))
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--no-report", action="store_true")
    ap.add_argument("--src", default=str(ROOT / "src"), help="source tree the children import")
    a = ap.parse_args(argv)
    runs: dict[str, list[dict]] = {"numba": [], "facelift": []}
    with tempfile.TemporaryDirectory(prefix="bench-kernel-loads-") as tmp:
        child(a.case, f"{tmp}/warm", "numba", not a.no_report, Path(a.src))  # the kernels compiled and cached
        for i in range(a.repeats):
            for mode in ("numba", "facelift"):
                runs[mode].append(child(a.case, f"{tmp}/{mode}{i}", mode, not a.no_report, Path(a.src)))
    print(f"`facelift run` {'--no-report ' if a.no_report else ''}on {a.case}, {a.repeats} alternating fresh "
          f"processes per mode ({time.strftime('%H:%M', time.gmtime())} UTC)\n")
    print("| loads | kernels | load CPU s, each run | median load CPU s | median process CPU s | median wall s "
          "| load average |")
    print("|---|---:|---|---:|---:|---:|---|")
    med = {}
    for mode, rs in runs.items():
        med[mode] = {k: statistics.median(r[k] for r in rs) for k in ("loads_cpu_s", "cpu_s", "wall_s")}
        each = ", ".join(f"{r['loads_cpu_s']:.3f}" for r in rs)
        loads = ", ".join(f"{r['load']:.1f}" for r in rs)
        print(f"| {mode} | {rs[0]['kernels']} | {each} | {med[mode]['loads_cpu_s']:.3f} | {med[mode]['cpu_s']:.2f} "
              f"| {med[mode]['wall_s']:.2f} | {loads} |")
    r = {k: med["facelift"][k] / med["numba"][k] for k in med["numba"]}
    print(f"| facelift / numba | | | {r['loads_cpu_s']:.2f} | {r['cpu_s']:.2f} | {r['wall_s']:.2f} | |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
