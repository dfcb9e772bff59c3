"""The package layout's import rule, read from the source with ``ast`` (imports inside functions included).

DESIGN.md, "Layout": the surgery imports only geometry, io and errors;
capture and viz are reached from the CLI, ``api.save_result`` and evaluation
only; io touches disk and sits below the surgery; no module reaches into
another module's private names.  Rules, each a (importer, imported) pattern:

* ``surgery.*`` and ``geometry.*`` import none of ``capture``, ``viz``,
  ``evaluation``, ``cli``, ``api``;
* ``geometry.*`` imports no ``surgery``;
* ``io.*`` imports none of ``viz``, ``capture``, ``evaluation``, nor
  ``surgery`` (io is below the surgery: surgery -> io -> surgery is a cycle);
* ``interop`` (camera importers) imports only geometry, io and errors, and
  is imported only by ``cli``, ``api`` and ``batch``; ``batch`` (Dask runs)
  imports no ``cli`` and is imported only by ``cli``;
* ``capture`` and ``viz`` are imported only by ``cli``, ``api``,
  ``evaluation`` and themselves (capture renders its photographs with viz;
  ``texture`` draws on viz's one EGL context); ``animation`` may read the
  MakeHuman data through ``capture``;
* ``texture`` (issue 14) imports no ``capture``, ``surgery``, ``evaluation``,
  ``cli`` or ``api``, and is imported only by those above it (``cli``,
  ``api``, ``evaluation``, ``capture``: synth photographs with its raster);
* ``animation`` (expressions, eyes, teeth, tongue on a result) imports none of
  ``viz``, ``evaluation``, ``cli``, ``api``, and nothing below it imports it;
* no module imports another module's private name (``from facelift.x import
  _y``, ``x._y`` on an imported facelift module, or a private module
  ``facelift.x._m`` from outside ``facelift.x``).  Tests may.

The violations of today's tree that other branches are fixing are listed in
:data:`KNOWN`: each has a strict xfail test that turns red when it is fixed
(then delete its entry), and any violation not listed fails
:func:`test_no_violation_beyond_the_known_ones`.
"""

from __future__ import annotations

import ast
import os
import subprocess
import sys
import textwrap
from dataclasses import dataclass
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src"

# importer prefix -> imported prefixes it must not import, and why
FORBIDDEN = (
    ("facelift.surgery", ("facelift.capture", "facelift.viz", "facelift.evaluation", "facelift.cli", "facelift.api",
                          "facelift.detection", "facelift.annotation", "facelift.texture",
                          "facelift.animation"),
     "the surgery imports only geometry, io and errors"),
    ("facelift.geometry", ("facelift.capture", "facelift.viz", "facelift.evaluation", "facelift.cli", "facelift.api",
                           "facelift.surgery", "facelift.detection", "facelift.annotation", "facelift.texture",
                           "facelift.animation"),
     "geometry knows nothing of faces or the paper"),
    ("facelift.io", ("facelift.viz", "facelift.capture", "facelift.evaluation", "facelift.surgery",
                     "facelift.detection", "facelift.annotation", "facelift.texture", "facelift.animation"),
     "io reads and writes files; it sits below the surgery"),
    ("facelift.detection", ("facelift.capture", "facelift.viz", "facelift.evaluation", "facelift.cli", "facelift.api",
                            "facelift.annotation"),
     "detection (a later room) depends downward only: geometry, io, surgery and errors"),
    ("facelift.annotation", ("facelift.capture", "facelift.viz", "facelift.evaluation", "facelift.cli",
                             "facelift.api"),
     "annotation depends downward only: detection, geometry, io, surgery and errors"),
    ("facelift.interop", ("facelift.surgery", "facelift.capture", "facelift.viz", "facelift.evaluation", "facelift.cli",
                          "facelift.api", "facelift.batch"),
     "interop turns other tools' files into cameras and cases: it sits beside io"),
    ("facelift.batch", ("facelift.cli",), "batch runs cases through the api; the CLI sits above it"),
    ("facelift.texture", ("facelift.capture", "facelift.evaluation", "facelift.cli", "facelift.api",
                          "facelift.surgery"),
     "texturing works on a mesh and photographs: it draws with viz, reads and writes through the callers"),
    ("facelift.animation", ("facelift.viz", "facelift.evaluation", "facelift.cli", "facelift.api"),
     "animation sits on the surgery's result (and the MakeHuman data of capture); pictures are the CLI's"),
)
# imported prefix -> the only importers allowed
REACHED_ONLY_FROM = (
    ("facelift.capture", ("facelift.cli", "facelift.api", "facelift.evaluation", "facelift.capture",
                          "facelift.animation")),
    ("facelift.viz", ("facelift.cli", "facelift.api", "facelift.evaluation", "facelift.viz", "facelift.capture",
                      "facelift.texture")),
    ("facelift.interop", ("facelift.cli", "facelift.api", "facelift.batch", "facelift.interop")),
    ("facelift.batch", ("facelift.cli", "facelift.batch")),
    ("facelift.texture", ("facelift.cli", "facelift.api", "facelift.evaluation", "facelift.capture",
                          "facelift.texture")),
)


@dataclass(frozen=True, order=True)
class Import:
    importer: str  # module doing the import
    target: str  # the facelift module imported (or whose attribute is imported)
    name: str | None  # the attribute imported from ``target`` (None: the module itself)
    line: int


@dataclass(frozen=True, order=True)
class Violation:
    importer: str
    imported: str  # "facelift.x" or "facelift.x:name"
    rule: str

    def __str__(self):
        return f"{self.importer} imports {self.imported} ({self.rule})"


def _within(mod: str, prefix: str) -> bool:
    return mod == prefix or mod.startswith(prefix + ".")


def _private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


def package_sources(root: Path = SRC / "facelift") -> dict[str, str]:
    """Module name -> source text of every module of the package (``__init__`` as the package name)."""
    out = {}
    for p in sorted(root.rglob("*.py")):
        parts = ("facelift",) + p.relative_to(root).with_suffix("").parts
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = p.read_text()
    return out


def _is_package(mod: str, modules) -> bool:
    return any(m.startswith(mod + ".") for m in modules)


def imports_of(mod: str, source: str, modules) -> list[Import]:
    """Every facelift import of ``mod``, module level or not; attribute access ``alias._x`` as a name import."""
    tree = ast.parse(source)
    package = mod if _is_package(mod, modules) else mod.rpartition(".")[0]
    found: list[Import] = []
    aliases: dict[str, str] = {}  # local name -> facelift module
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                if _within(a.name, "facelift"):
                    found.append(Import(mod, a.name, None, node.lineno))
                    if a.asname:
                        aliases[a.asname] = a.name
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:  # relative: resolve against the importing package
                up = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                base = ".".join(up + ([base] if base else []))
            if not _within(base, "facelift"):
                continue
            for a in node.names:
                sub = f"{base}.{a.name}"
                if sub in modules:  # ``from facelift.surgery import deform``: a module
                    found.append(Import(mod, sub, None, node.lineno))
                    aliases[a.asname or a.name] = sub
                else:
                    found.append(Import(mod, base, a.name, node.lineno))
    if any(i.name is None and "." in i.target for i in found):
        aliases.setdefault("facelift", "facelift")  # ``import facelift.x.y`` binds ``facelift``
    for node in ast.walk(tree):  # ``deform_mod._helper`` or ``facelift.x.y._helper`` on an imported module
        if isinstance(node, ast.Attribute) and _private(node.attr):
            base = _dotted(node.value)
            if base is not None and base.split(".")[0] in aliases:
                root, _, rest = base.partition(".")
                target = aliases[root] + ("." + rest if rest else "")
                if target in modules:
                    found.append(Import(mod, target, node.attr, node.lineno))
    return found


def _dotted(node) -> str | None:
    """``a.b.c`` for a chain of attributes on a name, else None."""
    parts = []
    while isinstance(node, ast.Attribute):
        parts.append(node.attr)
        node = node.value
    if not isinstance(node, ast.Name):
        return None
    return ".".join([node.id, *reversed(parts)])


def violations(sources: dict[str, str]) -> list[Violation]:
    """The layout rule's violations in ``sources`` (module name -> source text)."""
    modules = set(sources)
    out = set()
    for mod, src in sources.items():
        for imp in imports_of(mod, src, modules):
            what = imp.target if imp.name is None else f"{imp.target}:{imp.name}"
            for importer, banned, why in FORBIDDEN:
                if _within(mod, importer) and any(_within(imp.target, b) for b in banned):
                    out.add(Violation(mod, what, why))
            for target, allowed in REACHED_ONLY_FROM:
                if _within(imp.target, target) and not any(_within(mod, a) for a in allowed):
                    out.add(Violation(mod, what, f"{target} is reached only from {', '.join(allowed)}"))
            if imp.name is not None and _private(imp.name) and imp.target != mod:
                out.add(Violation(mod, what, "private name of another module"))
            priv = [i for i, part in enumerate(imp.target.split(".")) if _private(part)]
            if priv:
                owner = ".".join(imp.target.split(".")[: priv[0]])
                if not _within(mod, owner):
                    out.add(Violation(mod, what, f"private module of {owner}"))
    return sorted(out)


#: violations in today's tree, each a strict xfail; remove an entry when its fix lands
KNOWN = {
    Violation("facelift.io.case", "facelift.surgery.template:load_template",
              "io reads and writes files; it sits below the surgery"),
    # setup's warm-up calls the kernels behind data-chosen branches directly (h-run, session 15); fixed when
    # their modules give it a public way to compile them
    Violation("facelift.warmup", "facelift.geometry.quality:_sheet_pairs", "private name of another module"),
    Violation("facelift.warmup", "facelift.geometry.quality:_sheet_pairs_of_rows", "private name of another module"),
    Violation("facelift.warmup", "facelift.surgery.silhouette:_key", "private name of another module"),
}


@pytest.fixture(scope="module")
def tree_violations():
    return violations(package_sources())


def test_the_tree_is_read():
    """The reader sees every subpackage and the imports inside functions (the pipeline's are all local)."""
    sources = package_sources()
    for pkg in ("geometry", "surgery", "capture", "viz", "io", "evaluation", "detection", "annotation", "interop",
                "batch", "texture", "animation"):
        assert f"facelift.{pkg}" in sources
    imps = imports_of("facelift.surgery.pipeline", sources["facelift.surgery.pipeline"], set(sources))
    assert any(i.target == "facelift.surgery.subdivide" and i.name is None for i in imps)


def test_no_violation_beyond_the_known_ones(tree_violations):
    new = [str(v) for v in tree_violations if v not in KNOWN]
    assert not new, "layout rule broken:\n" + "\n".join(new)


@pytest.mark.parametrize("v", [pytest.param(v, id=f"{v.importer}->{v.imported}",
                                            marks=pytest.mark.xfail(strict=True, reason=f"known: {v}"))
                               for v in sorted(KNOWN)])
def test_known_violation_is_fixed(v, tree_violations):
    """Each known violation, one strict xfail: XPASS (red) when it is fixed; then delete it from KNOWN."""
    assert v not in tree_violations


def test_surgery_and_geometry_load_no_capture_or_viz_at_import():
    """The same rule at run time: importing the product's modules loads no viz, capture, evaluation, cli or api."""
    code = textwrap.dedent("""
        import importlib, pkgutil, sys
        import facelift.geometry, facelift.surgery, facelift.io
        for pkg in (facelift.geometry, facelift.surgery, facelift.io):
            for m in pkgutil.iter_modules(pkg.__path__, pkg.__name__ + "."):
                importlib.import_module(m.name)
        bad = ("facelift.viz", "facelift.capture", "facelift.evaluation", "facelift.cli", "facelift.api")
        print(" ".join(sorted(m for m in sys.modules if m.startswith(bad))))
    """)
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       env={**os.environ, "PYTHONPATH": str(SRC)})
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == ""


# ---------------------------------------------------------------- the checker can fail

def _fake(mod: str, source: str) -> dict[str, str]:
    """A fake package: every module name of the real one (empty, so ``from facelift.x import y`` resolves) and
    ``mod`` with ``source``."""
    fake = {m: "" for m in package_sources()}
    fake[mod] = source
    return fake


@pytest.mark.parametrize("mod, source, imported, rule", [
    ("facelift.surgery.cut", "import numpy as np\n\ndef f():\n    from facelift.viz.render import render\n",
     "facelift.viz.render:render", "the surgery"),
    ("facelift.surgery.cut", "def f():\n    import facelift.capture.synth\n", "facelift.capture.synth", "the surgery"),
    ("facelift.surgery.cut", "from facelift import api\n", "facelift.api", "the surgery"),
    ("facelift.surgery.cut", "from ..evaluation import evaluate\n", "facelift.evaluation.evaluate", "the surgery"),
    ("facelift.geometry.mesh", "from facelift.surgery.holes import fill_holes\n",
     "facelift.surgery.holes:fill_holes", "geometry"),
    ("facelift.geometry.mesh", "from facelift.cli import main\n", "facelift.cli:main", "geometry"),
    ("facelift.detection.detect", "def f():\n    from facelift.capture.synth import capture\n",
     "facelift.capture.synth:capture", "detection"),
    ("facelift.surgery.cut", "from facelift.detection import detect\n", "facelift.detection.detect", "the surgery"),
    ("facelift.detection.detect", "from facelift.annotation.server import AnnotationServer\n",
     "facelift.annotation.server:AnnotationServer", "detection"),
    ("facelift.io.meshes", "class A:\n    def m(self):\n        from facelift.viz import viewer\n",
     "facelift.viz.viewer", "io"),
    ("facelift.io.meshes", "from facelift.surgery.template import load_template\n",
     "facelift.surgery.template:load_template", "io"),
    ("facelift.geometry.checks", "from facelift.viz.viewer import KIND_COLORS\n", "facelift.viz.viewer:KIND_COLORS",
     "reached only from"),
    ("facelift.surgery.bridge", "from facelift.surgery.holes import _boundary_loops\n",
     "facelift.surgery.holes:_boundary_loops", "private name"),
    ("facelift.surgery.bridge", "from . import holes as h\n\ndef f(F):\n    return h._boundary_loops(F)\n",
     "facelift.surgery.holes:_boundary_loops", "private name"),
    ("facelift.surgery.bridge", "import facelift.surgery.holes\n\ndef f(F):\n"
                                "    return facelift.surgery.holes._boundary_loops(F)\n",
     "facelift.surgery.holes:_boundary_loops", "private name"),
    ("facelift.viz.report", "from facelift.geometry._kernels import fast\n", "facelift.geometry._kernels:fast",
     "private module"),
])
def test_checker_catches_a_violating_source(mod, source, imported, rule):
    found = [v for v in violations(_fake(mod, source)) if v.importer == mod]
    assert any(v.imported == imported and rule in v.rule for v in found), found


@pytest.mark.parametrize("mod, source", [
    ("facelift.surgery.cut", "from facelift.geometry.mesh import unique_edges\nfrom facelift.io.case import load_case\n"
                             "from facelift.errors import SurgeryError\nfrom . import pyramids\n"),
    ("facelift.surgery.holes", "from facelift.surgery.holes import fill_holes\n\ndef _own():\n    return _own\n"),
    ("facelift.viz.report", "from facelift import __version__\nfrom facelift.viz.viewer import write_viewer\n"),
    ("facelift.evaluation.bench", "from facelift.capture.synth import synthesize\nfrom facelift.viz import report\n"),
    ("facelift.geometry.mesh", "import numpy._core as c\nfrom numpy.linalg import _umath_linalg\n"),
    ("facelift.geometry._kernels", "from facelift.geometry._kernels import _fast\n"),
    ("facelift.geometry.checks", "from facelift.geometry._kernels import fast\n"),
    ("facelift.surgery.holes", "import numpy as np\nfrom facelift.surgery import cut\n\ndef f(x, new):\n"
                               "    new._patches = np._core\n    return cut.body_cut, x._private\n"),
])
def test_checker_accepts_allowed_imports(mod, source):
    src = _fake(mod, source)
    assert [v for v in violations(src) if v.importer == mod] == []
