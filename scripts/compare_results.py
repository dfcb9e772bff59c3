#!/usr/bin/env python
"""Compare two facelift result folders: mesh, face kinds, landmarks and report numbers.

    python scripts/compare_results.py OLD_OUTDIR NEW_OUTDIR

Exits 0 when the results are identical (vertex positions bit for bit, faces,
face kinds, landmarks, and every number of ``report.json`` except timings,
paths and figure file names), 1 otherwise, printing the first differences.
Used to show that a refactoring changes no output.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import trimesh

#: report.json keys that legitimately differ between two runs of the same code
VOLATILE = {"timings_s", "figures", "case", "inputs", "created", "facelift_version"}


def _walk(a, b, path, out):
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(set(a) | set(b)):
            if "/" not in path and k in VOLATILE:
                continue
            if k not in a or k not in b:
                out.append(f"{path}/{k}: only in {'new' if k in b else 'old'}")
            else:
                _walk(a[k], b[k], f"{path}/{k}", out)
    elif isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            out.append(f"{path}: length {len(a)} != {len(b)}")
        for i, (x, y) in enumerate(zip(a, b)):
            _walk(x, y, f"{path}[{i}]", out)
    elif a != b and not (isinstance(a, float) and isinstance(b, float) and np.isnan(a) and np.isnan(b)):
        out.append(f"{path}: {a!r} != {b!r}")


def compare(old: Path, new: Path) -> list[str]:
    """Return the differences between two result folders (empty when identical)."""
    diffs: list[str] = []
    ma = trimesh.load(old / "result.ply", process=False)
    mb = trimesh.load(new / "result.ply", process=False)
    if ma.vertices.shape != mb.vertices.shape or not np.array_equal(ma.vertices, mb.vertices):
        diffs.append("result.ply: vertices differ")
    if ma.faces.shape != mb.faces.shape or not np.array_equal(ma.faces, mb.faces):
        diffs.append("result.ply: faces differ")
    if not np.array_equal(np.load(old / "face_kind.npy"), np.load(new / "face_kind.npy")):
        diffs.append("face_kind.npy differs")
    for name in ("landmarks.json", "report.json"):
        _walk(json.loads((old / name).read_text()), json.loads((new / name).read_text()), name, diffs)
    return diffs


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 2:
        print(__doc__.strip().splitlines()[2].strip())
        return 2
    diffs = compare(Path(argv[0]), Path(argv[1]))
    for d in diffs[:40]:
        print(d)
    print("identical" if not diffs else f"{len(diffs)} differences")
    return 0 if not diffs else 1


if __name__ == "__main__":
    sys.exit(main())
