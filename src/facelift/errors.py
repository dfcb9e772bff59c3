"""Typed errors.  Every error a user can cause is a :class:`FaceliftError`.

The CLI turns any ``FaceliftError`` into one line on stderr and exit code 2;
anything else is a bug and keeps its traceback.
"""

from __future__ import annotations

__all__ = [
    "FaceliftError",
    "InputError",
    "CaseError",
    "TemplateError",
    "MeshError",
    "TriangulationError",
    "SurgeryError",
    "EnvironmentProblem",
]


class FaceliftError(Exception):
    """Base class of every error that names a faulty input or environment."""

    exit_code = 2

    def __init__(self, message: str = "", *args):
        # one line, always: a name taken from user input may hold a newline
        super().__init__(str(message).replace("\r", "\\r").replace("\n", "\\n"), *args)


class InputError(FaceliftError):
    """A file that cannot be read or has the wrong kind of content."""


class CaseError(InputError):
    """A case file (``case.json``) field is missing, malformed or inconsistent."""


class TemplateError(InputError):
    """A template pack (``template.json`` + mesh) is malformed."""


class MeshError(InputError):
    """A mesh is empty, non-manifold, open where it must be closed, ..."""


class TriangulationError(FaceliftError):
    """Control points cannot be triangulated from the given views."""


class SurgeryError(FaceliftError):
    """A surgery stage cannot proceed on these inputs (names the input at fault)."""


class EnvironmentProblem(FaceliftError):
    """Something the machine lacks (an EGL driver, a package); says what to install."""

    exit_code = 3
