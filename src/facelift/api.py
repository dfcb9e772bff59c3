"""The public entry points: load a case, run the pipeline, save the result.

``facelift.surgery.pipeline.run`` is the surgery itself and knows nothing of
reports or pictures; :func:`save_result` is where a finished result meets the
writers (meshes, landmarks) and, unless told otherwise, the report and viewer
of :mod:`facelift.viz`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from facelift.io.atomic import atomic_write_json, staged_dir
from facelift.io.case import load_case
from facelift.io.meshes import write_mesh
from facelift.surgery.pipeline import Result, run

__all__ = ["load_case", "run", "save_result", "Result"]


def save_result(res: Result, outdir, *, formats=(), report: bool = True) -> Path:
    """Write ``res`` into ``outdir`` atomically (a staged folder renamed at the end).

    Meshes and landmark positions are written in the case's units.
    Files: ``result.ply`` (binary), ``landmarks.json``, ``report.json``,
    ``input_body.ply`` (the body as read, for before/after views), optional
    ``result.obj`` / ``result.glb``, and unless ``report=False``:
    ``report.html``, ``viewer.html`` and ``fig_*.png``.
    """
    outdir = Path(outdir)
    T = res.case.template if res.case is not None else None
    scale = res.case.scale if res.case is not None else 1.0
    units = res.case.units if res.case is not None else "m"
    out_mesh = res.mesh.with_(V=res.mesh.V / scale)
    with staged_dir(outdir) as tmp:
        write_mesh(tmp / "result.ply", out_mesh)
        for f in formats:
            write_mesh(tmp / f"result.{f}", out_mesh)
        if res.case is not None:
            write_mesh(tmp / "input_body.ply", res.case.body.with_(V=res.case.body.V / scale))
        np.save(tmp / "face_kind.npy", res.face_kind)
        lm = {
            "facelift_landmarks": 1,
            "units": units,
            "template": T.name if T is not None else None,
            "landmarks": {n: {"vertex": int(i), "xyz": out_mesh.V[i].tolist(),
                              "external": bool(T.cp_external[T.cp_index(n)]) if T is not None else None}
                          for n, i in res.landmarks.items()},
        }
        atomic_write_json(tmp / "landmarks.json", lm)
        rep = dict(res.report)
        if report:
            try:
                from facelift.viz.report import build_report

                rep["figures"] = build_report(tmp, res)
            except ImportError:
                rep["figures"] = {}
        atomic_write_json(tmp / "report.json", rep)
    return outdir
