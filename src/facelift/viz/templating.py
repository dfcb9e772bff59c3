"""Markup as package data: jinja2 templates with autoescape, and static files inlined into pages.

The report's HTML lives in ``facelift/viz/templates/`` and the viewer's page,
script and style in ``facelift/viz/static/``, as files a web developer edits
as HTML, CSS and JavaScript.  Every template renders with autoescape on, so a
value from a case file (a camera or control-point name, a path) is text in
the page, never markup; only values wrapped in :class:`markupsafe.Markup`
here (inlined CSS and script, script-safe JSON, data URIs) go in verbatim.
"""

from __future__ import annotations

from functools import lru_cache
from importlib import resources

__all__ = ["template", "inline_asset"]

_PACKAGE = "facelift.viz"


@lru_cache(maxsize=None)
def _environment(folder: str):
    import jinja2

    return jinja2.Environment(loader=jinja2.PackageLoader(_PACKAGE, folder), autoescape=True,
                              undefined=jinja2.StrictUndefined, trim_blocks=True, lstrip_blocks=True,
                              keep_trailing_newline=True)


def template(folder: str, name: str):
    """The jinja2 template ``facelift/viz/<folder>/<name>`` (autoescape on, undefined names are errors)."""
    return _environment(folder).get_template(name)


@lru_cache(maxsize=None)
def inline_asset(folder: str, name: str, *, closing: str) -> str:
    """The text of the package file ``facelift/viz/<folder>/<name>``, checked for inlining.

    ``closing`` is the tag that would end the element it is inlined into
    (``"</script"``, ``"</style"``); a file that contains it would break the
    page, so it is refused.
    """
    text = resources.files(_PACKAGE).joinpath(folder, name).read_text(encoding="utf-8")
    if closing.lower() in text.lower():
        raise ValueError(f"facelift/viz/{folder}/{name} contains '{closing}': it cannot be inlined")
    return text
