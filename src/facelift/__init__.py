"""facelift: a high-definition, animation-ready face for a low-resolution body.

Implements Pages, Arnaldo and Moran, *Face Lift Surgery for Reconstructed
Virtual Humans* (2011).  The pipeline and its stages are importable::

    import facelift
    result = facelift.run("case.json")
"""

from __future__ import annotations

from .errors import FaceliftError
from .mesh import Mesh

__version__ = "0.1.0"

__all__ = ["FaceliftError", "Mesh", "run", "__version__"]


def run(case, **options):
    """Run the whole pipeline on a case (path or loaded :class:`~facelift.io.case.Case`).

    See :func:`facelift.pipeline.run`.
    """
    from .pipeline import run as _run

    return _run(case, **options)
