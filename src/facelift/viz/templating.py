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


#: the environment's options (the compiled templates depend on them: they are part of the cache's file names)
_OPTIONS = dict(autoescape=True, trim_blocks=True, lstrip_blocks=True, keep_trailing_newline=True)


@lru_cache(maxsize=None)
def _environment(folder: str):
    import jinja2

    return jinja2.Environment(loader=jinja2.PackageLoader(_PACKAGE, folder), undefined=jinja2.StrictUndefined,
                              bytecode_cache=_bytecode_cache(), **_OPTIONS)


def _bytecode_cache():
    """jinja2's compiled templates kept between runs in :func:`facelift.io.cache.cache_dir`'s ``jinja2/``, or None
    (``FACELIFT_NO_CACHE``, no folder for it).

    Compiling the report's eleven templates took 0.05-0.09 s of CPU of every ``facelift run`` (issue 12,
    session 14); an entry holds the Python code jinja2 compiled, named by the template's name and file, the
    environment's options and facelift's version, and jinja2 reads it only when it was compiled from the same
    source text (its SHA-1) by the same jinja2 for the same Python.  Entries are written atomically by jinja2;
    an entry that cannot be read or written costs the cache, never the page.
    """
    import hashlib

    import jinja2

    from facelift import __version__
    from facelift.io.cache import cache_dir, cache_enabled

    class QuietCache(jinja2.FileSystemBytecodeCache):
        def load_bytecode(self, bucket):
            try:
                super().load_bytecode(bucket)
            except Exception:  # unreadable, truncated: compiled again (and written over)
                bucket.reset()

        def dump_bytecode(self, bucket):
            try:
                super().dump_bytecode(bucket)
            except OSError:  # a read-only or full disk
                pass

    if not cache_enabled():
        return None
    folder = cache_dir() / "jinja2"
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError:
        return None
    tag = hashlib.sha1(f"facelift {__version__} {sorted(_OPTIONS.items())} StrictUndefined".encode()).hexdigest()[:12]
    return QuietCache(str(folder), f"template-{tag}-%s.cache")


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
