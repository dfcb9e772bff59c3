"""A part of the body removed with the face, and the verdict on it (the trial's hand at the chin, session 10).

For each case: the verdict (valid, the Euler numbers: the result's, the input's, the expected one, the
removed region's handles, the put-in part's handles), the self-intersecting pairs (the input's, the
inherited ones, the input's own near the face, the failing ones near the face) and what the cut removed,
measured against the new face (``report.json`` ``removed_with_face``: vertices, how many more than
``verdict.REMOVED_BEYOND_FACE`` in front of it, the largest depth in front, the largest distance at
all, beside the face included), with the result's sha1 (vertices, faces, face kinds) to show that the
geometry is what it was.

    PYTHONPATH=src .venv/bin/python benchmarks/bench_part.py CASE.json [CASE.json ...] [--keep-in-front 0] [--out FILE.md]

Cases are only read (``facelift.surgery.pipeline.run``, nothing written next to them).
"""

from __future__ import annotations

import argparse
import hashlib
import os
import resource
import sys
import time
import warnings
from pathlib import Path

import numpy as np


def measure(path: str) -> dict:
    from facelift.io.case import load_case
    from facelift.surgery import pipeline

    t0, c0 = time.perf_counter(), resource.getrusage(resource.RUSAGE_SELF).ru_utime
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        r = pipeline.run(load_case(path))
    wall, cpu = time.perf_counter() - t0, resource.getrusage(resource.RUSAGE_SELF).ru_utime - c0
    c, rem = r.report["checks"], r.report["removed_with_face"]
    m = r.mesh
    sha = hashlib.sha1(np.ascontiguousarray(m.V).tobytes() + np.ascontiguousarray(m.F).tobytes()
                       + r.face_kind.tobytes()).hexdigest()[:10]
    return {
        "case": Path(path).parent.name, "valid": c["valid"],
        "chi": f"{c['euler_characteristic']} / {c['input_euler_characteristic']} / {c['expected_euler_characteristic']}",
        "removed_handles": c["removed_region"]["handles"], "put_in_handles": c["put_in"]["handles"],
        "pairs": f"{c.get('self_intersections_input')} / {c.get('self_intersections_inherited')} / "
                 f"{c.get('self_intersections_inherited_near_face')} / {c.get('self_intersections_near_face')}",
        "removed": rem["vertices"], "beyond": rem["beyond_face"], "front_max_mm": rem.get("in_front_mm_max"),
        "dist_max_mm": rem.get("distance_mm_max"),
        "kept": f"{rem.get('kept_in_front_faces', 0)} + {rem.get('kept_in_front_cap_faces', 0)}",
        "components": f"{c['components']} / {c.get('input_components')}", "sha1": sha, "wall_s": round(wall, 1), "cpu_s": round(cpu, 1),
        "warned": any("removed with the face" in str(x.message) for x in w),
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("cases", nargs="+")
    ap.add_argument("--out", default=None, help="write the markdown table here too")
    ap.add_argument("--keep-in-front", type=float, default=None,
                    help="pipeline.KEEP_IN_FRONT for this run (metres; 0: the paper's cut)")
    a = ap.parse_args(argv)
    if a.keep_in_front is not None:
        from facelift.surgery import pipeline

        pipeline.KEEP_IN_FRONT = a.keep_in_front
    rows = [measure(p) for p in a.cases]
    head = ("case", "valid", "chi (result / input / expected)", "removed handles", "put-in handles",
            "pairs (input / inherited / own near face / failing near face)", "removed vertices",
            "> 6 cm in front", "in front max mm", "distance max mm", "kept in front (+ caps)", "components (result / input)",
            "sha1", "warned", "wall s", "cpu s")
    keys = ("case", "valid", "chi", "removed_handles", "put_in_handles", "pairs", "removed", "beyond", "front_max_mm",
            "dist_max_mm", "kept", "components", "sha1", "warned", "wall_s", "cpu_s")
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    lines += ["| " + " | ".join(str(r[k]) for k in keys) + " |" for r in rows]
    text = "\n".join(lines)
    print(f"load average {os.getloadavg()[0]:.1f}; KEEP_IN_FRONT {__import__('facelift.surgery.pipeline').surgery.pipeline.KEEP_IN_FRONT}")
    print(text)
    if a.out:
        from facelift.io.atomic import atomic_write_text

        atomic_write_text(Path(a.out), text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
