"""Compile and cache every numba kernel of facelift once, ahead of a user's first run (``scripts/setup.sh``).

facelift's kernels are ``@numba.njit(cache=True)``: the first process that calls one compiles it (0.1-3 s
each, about 30 s for all of them) and writes its machine code to numba's on-disk cache; later processes load
it (:mod:`facelift.kernel_cache`).  Setup used to warm the cache with one ``facelift run --no-report`` of the
bundled demo, which never reaches the kernels that only arrays of :data:`facelift.geometry.topology.COMPILED_MIN`
rows or more go through (the checks' and the splice's kernels: a 1M-triangle body), nor the ones of two-photograph
captures (the re-read of one-view CPs) or of the report: session 14 found ``quality._sheet_pairs_of_rows`` and
``topology._count_components`` compiling on a user's first run (20 s once).

:func:`warm_up` runs, in this process, with every kernel used at every size (``COMPILED_MIN = 0``; the kernels
and the numpy code they replace give the same answers bit for bit: ``tests/test_kernels_surg4.py``):
``facelift run`` of the demo with its report, the same capture cut down to two photographs (one-view CPs, their
re-read), and ``facelift texture`` of the first output; then :func:`entry_kernels` lists every kernel called from
Python and :func:`uncached` the ones with no cache entry still.  ``python -m facelift.warmup`` exits 1 when one
is left (``--check``: only list them).
"""

from __future__ import annotations

import ast
import importlib
import json
import os
import sys
import tempfile
from pathlib import Path

__all__ = ["entry_kernels", "uncached", "compiled_here", "warm_up", "main"]

_PKG = Path(__file__).resolve().parent


def _is_njit(dec: ast.expr) -> bool:
    """Whether a decorator is numba's ``njit``/``jit`` (``nb.njit(...)``, ``numba.njit``, ``njit``)."""
    f = dec.func if isinstance(dec, ast.Call) else dec
    name = f.attr if isinstance(f, ast.Attribute) else getattr(f, "id", None)
    return name in ("njit", "jit")


def _inline_always(dec: ast.expr) -> bool:
    return isinstance(dec, ast.Call) and any(
        k.arg == "inline" and isinstance(k.value, ast.Constant) and k.value.value == "always" for k in dec.keywords)


def _kernels_of(tree: ast.Module) -> dict[str, bool]:
    """{module-level kernel name: inlined (``inline="always"``)} of one module's syntax tree."""
    out = {}
    for node in tree.body:
        if isinstance(node, ast.FunctionDef):
            decs = [d for d in node.decorator_list if _is_njit(d)]
            if decs:
                out[node.name] = any(_inline_always(d) for d in decs)
    return out


def _python_names(tree: ast.Module, kernels: set[str]) -> set[str]:
    """Names (plain or attribute) read by the module's Python code: everything outside its kernels' bodies."""
    names: set[str] = set()

    def visit(node, in_kernel: bool):
        if isinstance(node, ast.FunctionDef) and node.name in kernels and any(_is_njit(d) for d in node.decorator_list):
            return
        if isinstance(node, ast.Name):
            names.add(node.id)
        elif isinstance(node, ast.Attribute):
            names.add(node.attr)
        elif isinstance(node, ast.alias):
            names.add(node.asname or node.name)
        for child in ast.iter_child_nodes(node):
            visit(child, in_kernel)

    visit(tree, False)
    return names


def entry_kernels() -> list[tuple[str, str]]:
    """``[(module, kernel)]``: facelift's numba kernels that Python code calls (read from the source, nothing
    imported).  Each has its own entry in numba's cache; a kernel only other kernels call is compiled into
    theirs, and one inlined (``inline="always"``) has no machine code of its own."""
    trees, kernels = {}, {}
    for path in sorted(_PKG.rglob("*.py")):
        text = path.read_text(encoding="utf-8")
        if "jit" not in text:
            trees[path] = None
            continue
        tree = ast.parse(text, str(path))
        trees[path] = tree
        mod = ".".join(("facelift",) + path.relative_to(_PKG).with_suffix("").parts)
        for name, inline in _kernels_of(tree).items():
            if not inline:
                kernels[(mod.removesuffix(".__init__"), name)] = True
    called: set[str] = set()
    all_names = {k for _, k in kernels}
    for path, tree in trees.items():
        if tree is None:
            tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
        called |= _python_names(tree, all_names) & all_names
    return sorted(k for k in kernels if k[1] in called)


def _dispatcher(mod: str, name: str):
    return getattr(importlib.import_module(mod), name)


def cache_index(mod: str, name: str) -> Path:
    """The path of a kernel's index file in numba's cache (where this process's numba looks: ``NUMBA_CACHE_DIR``,
    else the module's ``__pycache__`` or the user-wide cache)."""
    return Path(_dispatcher(mod, name)._cache._cache_file._index_path)


def uncached(kernels=None) -> list[tuple[str, str]]:
    """The kernels of ``kernels`` (default :func:`entry_kernels`) whose cache index file is missing."""
    return [k for k in (entry_kernels() if kernels is None else kernels) if not cache_index(*k).is_file()]


def compiled_here() -> list[tuple[str, str]]:
    """The kernels of facelift's loaded modules that this process compiled (no cached machine code for the
    argument types it called them with: numba's cache misses); after :func:`warm_up`, a run compiles none."""
    from numba.core.registry import CPUDispatcher

    out = []
    for mod, m in sorted(sys.modules.items()):
        if not mod.startswith("facelift.") or m is None:
            continue
        for name, d in sorted(vars(m).items()):
            if isinstance(d, CPUDispatcher) and d.__module__ == mod and sum(d.stats.cache_misses.values()):
                out.append((mod, name))
    return out


def _two_view_case(case_path: Path, out: Path, views: int = 2) -> Path:
    """``case_path`` with its first and last of ``views`` cameras only (paths made absolute), written to ``out``."""
    doc = json.loads(case_path.read_text())
    root = case_path.parent
    names = sorted(doc["cameras"])
    keep = [names[0], names[-1]] if views == 2 else names[:views]
    doc["cameras"] = {n: doc["cameras"][n] for n in keep}
    doc["points_2d"] = {n: doc["points_2d"][n] for n in keep if n in doc["points_2d"]}
    for c in doc["cameras"].values():
        if c.get("image"):
            c["image"] = str((root / c["image"]).resolve())
    doc["body"] = str((root / doc["body"]).resolve())
    out.write_text(json.dumps(doc))
    return out


def _demo_case() -> Path | None:
    for root in (_PKG.parent.parent, Path.cwd()):
        p = root / "examples" / "demo" / "case.json"
        if p.is_file():
            return p
    return None


def warm_up(case: Path | None = None, *, texture: bool = True, quiet: bool = True) -> list[tuple[str, str]]:
    """Run the work that calls every kernel (module docstring) on ``case`` (default: the bundled demo), in this
    process; return :func:`uncached` after it."""
    from facelift import cli
    from facelift.geometry import topology

    case = Path(case) if case is not None else _demo_case()
    if case is None:
        raise FileNotFoundError("warm-up: no case (examples/demo/case.json not found)")
    saved = topology.COMPILED_MIN
    topology.COMPILED_MIN = 0  # every size through the kernels (the same answers)
    q = ["-q"] if quiet else []
    try:
        with tempfile.TemporaryDirectory(prefix="facelift-warmup-") as tmp:
            tmp = Path(tmp)
            cli.main(["run", str(case), "-o", str(tmp / "run")] + q)
            two = _two_view_case(case, tmp / "two.json")
            cli.main(["run", str(two), "-o", str(tmp / "two")] + q)
            if texture:
                cli.main(["texture", str(tmp / "run"), "--texture-size", "512"] + q)
        _branch_kernels()
    finally:
        topology.COMPILED_MIN = saved
    return uncached()


def _branch_kernels() -> None:
    """The kernels behind a branch the data choose (none of the runs above may take it), each called once on
    a tiny input of the argument types their Python callers pass (read-only or not as there: numba compiles
    one machine code per kind): the folded sheets' two sweeps (:func:`facelift.geometry.quality.folded_pairs`),
    the silhouette's keying against a backdrop image and its z-buffer of a layer drawn over another."""
    import numpy as np

    from facelift.geometry import quality
    from facelift.geometry.topology import frozen
    from facelift.surgery import silhouette

    V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1e-3], [1, 0, 1e-3], [0, 1, 1e-3]], np.float64)
    F = np.array([[0, 1, 2], [3, 5, 4]], np.int64)
    N = np.array([[0, 0, 1.0], [0, 0, -1.0]])
    lo, hi = np.ascontiguousarray(V[F].min(1)), np.ascontiguousarray(V[F].max(1))
    for Vk in (V, frozen(V)):  # (a mesh's own array is read-only, a stage's copy is not)
        for sub in (np.zeros(0, bool), np.ones(2, bool)):
            quality._sheet_pairs(Vk, F.copy(), N.copy(), lo.copy(), hi.copy(), sub, -0.9, 0.01)
        quality._sheet_pairs_of_rows(Vk, F.copy(), N.copy(), lo.copy(), hi.copy(), np.flatnonzero(np.ones(2, bool)),
                                     np.ones(2, bool), -0.9, 0.01, 1.0)
    img = np.zeros((6, 6, 3), np.uint8)
    silhouette._key(img[1:5, 1:5], np.zeros((4, 4, 3), np.float32), np.eye(3, dtype=np.float32), (1.0, 2.0), 0.5)
    silhouette._key(img[1:5, 1:5], None, np.eye(3, dtype=np.float32), (1.0, 2.0), 0.5, planes=np.zeros((3, 4, 4)))
    uv = np.array([[1.0, 1.0, 1.0], [4.0, 1.0, 1.0], [1.0, 4.0, 1.0]])
    silhouette.zbuffer(uv, np.ones(3), np.array([[0, 1, 2]], np.int64), (0, 0, 6, 6))


def main(argv=None) -> int:
    import argparse

    p = argparse.ArgumentParser(prog="python -m facelift.warmup", description=__doc__.splitlines()[0])
    p.add_argument("--case", type=Path, help="the case to run (default: examples/demo/case.json)")
    p.add_argument("--check", action="store_true", help="only list the kernels with no cache entry")
    p.add_argument("--no-texture", action="store_true", help="leave out `facelift texture`")
    p.add_argument("-v", "--verbose", action="store_true")
    a = p.parse_args(argv)
    left = uncached() if a.check else warm_up(a.case, texture=not a.no_texture, quiet=not a.verbose)
    n = len(entry_kernels())
    for mod, name in left:
        print(f"warm-up: no cache entry for {mod}.{name}", file=sys.stderr)
    if a.verbose or left:
        print(f"warm-up: {n - len(left)} of {n} kernels cached", file=sys.stderr)
    return 1 if left else 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
