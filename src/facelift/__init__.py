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


def _command_process(argv0: str, orig_argv) -> bool:
    """Whether this process is the ``facelift`` command: its script (``argv0``'s name ``facelift``) or
    ``python -m facelift[.x]`` (read from the interpreter's own arguments, ``sys.orig_argv``)."""
    import os

    if os.path.splitext(os.path.basename(argv0 or ""))[0] == "facelift":
        return True
    args = list(orig_argv or [])[1:]
    for k, a in enumerate(args):
        if a == "-m" or (a.startswith("-m") and len(a) > 2):
            mod = a[2:] if len(a) > 2 else (args[k + 1] if k + 1 < len(args) else "")
            return mod == "facelift" or mod.startswith("facelift.")
        if not a.startswith("-") or a == "-c":  # a script or -c: not the command
            return False
    return False


def _command_blas_threads() -> None:
    """``OPENBLAS_NUM_THREADS=1`` in the ``facelift`` command's own process, before numpy loads OpenBLAS.

    OpenBLAS's idle threads busy-wait (issue 12, ``benchmarks/results/speed.md``: the imports took
    0.35 s more CPU than wall on 2 cores, and a run 0.15-0.2 s more) while the surgery's BLAS calls are
    too small to gain from a second thread; one thread gives the same results bit for bit (checked on
    the demo and the studio-like captures).  Only for the command (:func:`_command_process`), before
    numpy is imported and when the variable is not set: a program that imports facelift keeps its
    BLAS as it set it, and ``OPENBLAS_NUM_THREADS=2 facelift run ...`` still chooses.
    """
    import os
    import sys

    if "numpy" in sys.modules or "OPENBLAS_NUM_THREADS" in os.environ:
        return
    if _command_process(sys.argv[0] if sys.argv else "", getattr(sys, "orig_argv", None)):
        os.environ["OPENBLAS_NUM_THREADS"] = "1"


_command_blas_threads()

from facelift.errors import FaceliftError  # (after the command's BLAS threads are set)

__version__ = "0.2.0"


def __getattr__(name):
    """``facelift.Mesh`` imported when first asked for (PEP 562): the mesh module brings numpy, scipy and numba
    (0.5-0.9 s), which ``facelift --help`` and a command refused for its input need not pay (issue 12)."""
    if name == "Mesh":
        from facelift.geometry.mesh import Mesh

        return Mesh
    raise AttributeError(f"module 'facelift' has no attribute {name!r}")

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
