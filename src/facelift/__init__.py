"""facelift: a high-definition, animation-ready face for a low-resolution body.

Implements Pages, Arnaldo and Moran, *Face Lift Surgery for Reconstructed
Virtual Humans* (2011).  The package is laid out by job:

- :mod:`facelift.geometry`: the mesh type, topology, intersection and quality
  checks, cameras, units (no knowledge of faces or the paper);
- :mod:`facelift.surgery`: the paper's stages and :mod:`facelift.surgery.pipeline`,
  the only module that knows their order;
- :mod:`facelift.io`: case, template and mesh files, atomic writes;
- :mod:`facelift.viz`: rendering, the HTML report and the viewer;
- :mod:`facelift.capture`: synthetic captures with ground truth (test data);
- :mod:`facelift.evaluation`: accuracy against ground truth, benchmarks.

The public entry points::

    import facelift
    case = facelift.load_case("case.json")
    result = facelift.run(case)
    facelift.save_result(result, "out/")
"""

from __future__ import annotations

from facelift.errors import FaceliftError
from facelift.geometry.mesh import Mesh

__version__ = "0.2.0"

__all__ = ["FaceliftError", "Mesh", "load_case", "run", "save_result", "__version__"]


def load_case(path):
    """Read and validate a case file; see :func:`facelift.io.case.load_case`."""
    from facelift.io.case import load_case as _load_case

    return _load_case(path)


def run(case, **options):
    """Run the whole pipeline on a case (path or loaded :class:`~facelift.io.case.Case`).

    See :func:`facelift.surgery.pipeline.run`.
    """
    from facelift.surgery.pipeline import run as _run

    return _run(case, **options)


def save_result(res, outdir, **options):
    """Write a result folder; see :func:`facelift.api.save_result`."""
    from facelift.api import save_result as _save

    return _save(res, outdir, **options)
