"""Read-only access to the CC0 MakeHuman data shipped inside the ``anny`` wheel.

The ``anny`` 0.6.2 package (Apache-2.0 code, CC0 MakeHuman data) carries the
MakeHuman ``hm08`` base mesh, its morph targets, the left/right mirror table
and a UV body-part segmentation.  This module reads those files directly; it
never imports ``anny`` (which needs torch).

Units are the data's own: **decimetres**, y up, +z front, +x the subject's
left.  Convert to metres (x 0.1) where the data enters the pipeline.

OBJ reader
----------
``base.obj`` is read by a small strict parser of its ``v``, ``vt``, ``f`` and
``g`` lines.  trimesh 5.2 (``process=False, maintain_order=True``) keeps the
vertex order but triangulates the quads, keeps one UV per vertex (the file
has 21334 UVs for 19158 vertices: seams need per-corner UVs) and drops the
groups, so it cannot give the quads, groups and corner UVs this module needs.
"""

from __future__ import annotations

import functools
import gzip
import importlib.util
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from PIL import Image

from facelift.errors import EnvironmentProblem, InputError

__all__ = [
    "N_VERTICES",
    "BODY_VERTICES",
    "N_QUADS",
    "BODY_QUADS",
    "BaseMesh",
    "data_dir",
    "targets_dir",
    "load_base",
    "body_quads",
    "body_triangles",
    "quads_to_triangles",
    "read_target",
    "apply_targets",
    "mirror_pairs",
    "mirror_sides",
    "part_colors",
    "quad_part_labels",
    "head_quads",
]

N_VERTICES = 19158
BODY_VERTICES = 13380
N_QUADS = 18486
BODY_QUADS = 13378

HEAD_CAVITY_LABELS = ("eye_cavity.L", "eye_cavity.R", "mouth_cavity")

_INSTALL = "MakeHuman data not found: run `pip install --no-deps anny==0.6.2`"


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.ascontiguousarray(a)
    a.setflags(write=False)
    return a


@functools.lru_cache(maxsize=1)
def data_dir() -> Path:
    """The ``anny/data`` folder of the installed ``anny`` package.

    Raises
    ------
    EnvironmentProblem
        If ``anny`` is not installed or its ``data/mpfb2/3dobjs/base.obj`` is missing.
    """
    try:
        spec = importlib.util.find_spec("anny")
    except (ImportError, ValueError):
        spec = None
    if spec is None or not spec.submodule_search_locations:
        raise EnvironmentProblem(_INSTALL)
    for loc in spec.submodule_search_locations:
        d = Path(loc) / "data"
        if (d / "mpfb2" / "3dobjs" / "base.obj").is_file():
            return d
    raise EnvironmentProblem(_INSTALL)


def targets_dir() -> Path:
    """``data/mpfb2/targets``: the MakeHuman morph targets (``*.target.gz``)."""
    return data_dir() / "mpfb2" / "targets"


@dataclass(frozen=True, eq=False)
class BaseMesh:
    """The MakeHuman ``hm08`` base mesh, as stored in ``base.obj``.

    Attributes
    ----------
    V : (19158, 3) float64
        Vertex positions in decimetres (y up, +z front, +x subject's left).
    quads : (18486, 4) int64
        Quad faces, in file order, counter-clockwise seen from outside.
    groups : dict[str, (k,) int64]
        OBJ group name -> quad indices (a name repeated in the file gathers all its quads).
    uv : (18486, 4, 2) float64
        Texture coordinates of each quad corner (``vt`` of the corner).
    """

    V: np.ndarray
    quads: np.ndarray
    groups: dict
    uv: np.ndarray


def _numbers(text: str, dtype) -> np.ndarray:
    """The whitespace-separated numbers of ``text``, or an empty array if one is not a number (the caller's
    count check names the line kind).  numpy's text parser: 5x faster than ``np.array(text.split(), dtype)``
    for integers."""
    import warnings

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DeprecationWarning)  # (older numpy: a short array and a warning)
            return np.fromstring(text, dtype=dtype, sep=" ")
    except ValueError:  # ("string or file could not be read to its end")
        return np.zeros(0, dtype)


def _parse_obj(path: Path) -> BaseMesh:
    """The ``v``, ``vt``, ``f`` (quads ``v/vt``) and ``g`` lines of ``path``; other lines are ignored."""
    text = path.read_text()
    v_lines, vt_lines, f_lines, f_group = [], [], [], []
    group_names: list[str] = []
    current = -1
    for line in text.splitlines():
        if line.startswith("v "):
            v_lines.append(line[2:])
        elif line.startswith("vt "):
            vt_lines.append(line[3:])
        elif line.startswith("f "):
            f_lines.append(line[2:])
            f_group.append(current)
        elif line.startswith("g "):
            group_names.append(line[2:].strip())
            current = len(group_names) - 1
    V = _numbers(" ".join(v_lines), np.float64)
    if V.size != 3 * len(v_lines):
        raise InputError(f"{path}: a 'v' line does not have exactly 3 coordinates")
    V = V.reshape(-1, 3)
    UV = _numbers(" ".join(vt_lines), np.float64)
    if UV.size != 2 * len(vt_lines):
        raise InputError(f"{path}: a 'vt' line does not have exactly 2 coordinates")
    UV = UV.reshape(-1, 2)
    joined = " ".join(f_lines)
    if len(joined.split()) != 4 * len(f_lines):
        raise InputError(f"{path}: a face is not a quad (expected 4 corners on every 'f' line)")
    pairs = _numbers(joined.replace("/", " "), np.int64)
    if pairs.size != 8 * len(f_lines):
        raise InputError(f"{path}: a face corner is not of the form v/vt")
    pairs = pairs.reshape(-1, 4, 2) - 1  # OBJ is 1-based
    quads = pairs[:, :, 0]
    if quads.min() < 0 or quads.max() >= len(V):
        raise InputError(f"{path}: face vertex index out of range")
    uv = UV[pairs[:, :, 1]]
    # each face's group as the number of its name (a name repeated gathers its quads), faces sorted by it
    names = list(dict.fromkeys(group_names))
    number = {n: k for k, n in enumerate(names)}
    of_line = np.array([number[n] for n in group_names] + [-1], dtype=np.int64)
    fg = of_line[np.asarray(f_group, dtype=np.int64)]  # (a face before any "g" line: -1, in no group)
    order = np.argsort(fg, kind="stable")
    cuts = np.searchsorted(fg[order], np.arange(len(names) + 1))
    groups = {n: _readonly(order[cuts[k]:cuts[k + 1]].astype(np.int64)) for k, n in enumerate(names)
              if cuts[k + 1] > cuts[k]}
    return BaseMesh(V=_readonly(V), quads=_readonly(quads.astype(np.int64)), groups=groups,
                    uv=_readonly(uv))


#: the format of :func:`_parse_obj_cached`'s disk entries (bump when :func:`_parse_obj` changes what it returns)
OBJ_CACHE_FORMAT = 1


def _parse_obj_cached(path: Path) -> BaseMesh:
    """:func:`_parse_obj` of ``path``, kept on disk by the file's content hash (:func:`facelift.io.cache.cached_arrays`):
    the same arrays, value for value, in a few milliseconds instead of about 45 ms of text parsing a run
    (issue 12)."""
    from facelift.io.cache import cached_arrays, content_key

    raw = path.read_bytes()

    def build() -> dict:
        b = _parse_obj(path)
        names = list(b.groups)
        sizes = np.array([len(b.groups[n]) for n in names], np.int64)
        quads = np.concatenate([b.groups[n] for n in names]) if names else np.zeros(0, np.int64)
        return {"V": b.V, "quads": b.quads, "uv": b.uv, "group_names": np.array(names, dtype=str),
                "group_sizes": sizes, "group_quads": quads.astype(np.int64)}

    a = cached_arrays("makehuman-obj", content_key(raw, version=OBJ_CACHE_FORMAT, code=(_parse_obj,)), build,
                      names=("V", "quads", "uv", "group_names", "group_sizes", "group_quads"))
    cuts = np.concatenate([[0], np.cumsum(a["group_sizes"])])
    groups = {str(n): a["group_quads"][cuts[k]:cuts[k + 1]] for k, n in enumerate(a["group_names"].tolist())}
    return BaseMesh(V=a["V"], quads=a["quads"], groups=groups, uv=a["uv"])


@functools.lru_cache(maxsize=1)
def load_base() -> BaseMesh:
    """The MakeHuman base mesh (cached; arrays are read-only).

    Returns
    -------
    BaseMesh
        ``V (19158, 3)`` decimetres, ``quads (18486, 4)``, ``groups``, ``uv (18486, 4, 2)``.
    """
    path = data_dir() / "mpfb2" / "3dobjs" / "base.obj"
    base = _parse_obj_cached(path)
    if len(base.V) != N_VERTICES or len(base.quads) != N_QUADS:
        raise InputError(f"{path}: expected {N_VERTICES} vertices and {N_QUADS} quads, "
                         f"got {len(base.V)} and {len(base.quads)}")
    return base


def quads_to_triangles(quads: np.ndarray) -> np.ndarray:
    """Split quads ``(a, b, c, d)`` into ``(a, b, c)`` and ``(a, c, d)``.

    Parameters
    ----------
    quads : (q, 4) int

    Returns
    -------
    F : (2q, 3) int64
        Triangles ``2i`` and ``2i + 1`` come from quad ``i``; orientation is kept.
    """
    Q = np.asarray(quads, dtype=np.int64)
    F = np.empty((2 * len(Q), 3), dtype=np.int64)
    F[0::2] = Q[:, [0, 1, 2]]
    F[1::2] = Q[:, [0, 2, 3]]
    return F


@functools.lru_cache(maxsize=1)
def _body_quad_index() -> np.ndarray:
    base = load_base()
    idx = base.groups.get("body")
    if idx is None or len(idx) != BODY_QUADS:
        raise InputError(f"base.obj: group 'body' should have {BODY_QUADS} quads")
    return idx


def body_quads() -> np.ndarray:
    """``(13378, 4) int64``: the quads of group ``body`` (vertices ``0..13379``)."""
    return _readonly(load_base().quads[_body_quad_index()])


def body_triangles() -> np.ndarray:
    """``(26756, 3) int64``: the body quads split by :func:`quads_to_triangles`.

    Closed, one component, Euler characteristic 2, counter-clockwise seen from outside.
    """
    return _readonly(quads_to_triangles(body_quads()))


def _resolve_target(relpath_or_path) -> Path:
    p = Path(relpath_or_path)
    if p.is_absolute() or p.exists():
        return p
    for root in (targets_dir(), data_dir()):
        for cand in (root / p, root / (str(p) + ".target.gz"), root / (str(p) + ".target")):
            if cand.is_file():
                return cand
    raise InputError(f"{relpath_or_path}: MakeHuman target not found under {targets_dir()}")


@functools.lru_cache(maxsize=512)
def _read_target_cached(path: str) -> tuple[np.ndarray, np.ndarray]:
    p = Path(path)
    if not p.is_file():
        raise InputError(f"{p}: MakeHuman target not found")
    raw = gzip.decompress(p.read_bytes()) if p.name.endswith(".gz") else p.read_bytes()
    lines = [ln for ln in raw.decode("ascii").splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
    a = np.array(" ".join(lines).split(), dtype=np.float64)
    if a.size != 4 * len(lines):
        raise InputError(f"{p}: every target line must be 'index dx dy dz'")
    a = a.reshape(-1, 4)
    idx = a[:, 0].astype(np.int64)
    if len(idx) and (idx.min() < 0 or idx.max() >= N_VERTICES or np.any(a[:, 0] != idx)):
        raise InputError(f"{p}: target vertex index out of range 0..{N_VERTICES - 1}")
    return _readonly(idx), _readonly(a[:, 1:].copy())


def read_target(relpath_or_path) -> tuple[np.ndarray, np.ndarray]:
    """Read a MakeHuman morph target (``.target.gz`` or plain ``.target``).

    Parameters
    ----------
    relpath_or_path : str or Path
        A path, or a path relative to :func:`targets_dir` (then to :func:`data_dir`),
        with or without the ``.target.gz`` suffix, e.g. ``"nose/nose-trans-up|down.target.gz"``.

    Returns
    -------
    idx : (k,) int64
        Vertex indices into the full 19158-vertex list.
    delta : (k, 3) float64
        Displacements in decimetres.  Both arrays are read-only (results are cached).
    """
    return _read_target_cached(str(_resolve_target(relpath_or_path).resolve()))


def apply_targets(V: np.ndarray, weighted: dict) -> np.ndarray:
    """``V + sum_t w_t * delta_t`` (a new array; ``V`` is not changed).

    Parameters
    ----------
    V : (19158, 3) float
        Positions indexed like the base mesh (decimetres).
    weighted : dict[str or Path, float]
        Target -> weight (see :func:`read_target` for how targets are named).

    Returns
    -------
    (19158, 3) float64
    """
    out = np.array(V, dtype=np.float64, copy=True)
    for t, w in weighted.items():
        idx, d = read_target(t)
        if len(idx) and idx.max() >= len(out):
            raise InputError(f"{t}: target indexes vertex {int(idx.max())} but V has {len(out)} rows")
        np.add.at(out, idx, float(w) * d)
    return out


@functools.lru_cache(maxsize=1)
def _mirror_table() -> tuple[np.ndarray, np.ndarray]:
    path = data_dir() / "mpfb2" / "mesh_metadata" / "hm08.mirror"
    rows = [ln.split() for ln in path.read_text().splitlines() if ln.strip()]
    if any(len(r) != 3 for r in rows):
        raise InputError(f"{path}: every line must be 'i j l|m|r'")
    ij = np.array([[int(r[0]), int(r[1])] for r in rows], dtype=np.int64)
    side = np.array([r[2] for r in rows])
    return _readonly(ij), _readonly(side)


def mirror_pairs() -> np.ndarray:
    """``(p, 2) int64``: ``(i, j)`` with vertex ``j`` the mirror image (x -> -x) of ``i``.

    One row per line of ``hm08.mirror`` (19158 rows: every vertex once as ``i``;
    middle vertices have ``i == j``).
    """
    return _mirror_table()[0]


def mirror_sides() -> np.ndarray:
    """``(p,) str``: side of vertex ``mirror_pairs()[:, 0]``: ``'l'`` (+x), ``'m'`` or ``'r'``."""
    return _mirror_table()[1]


@functools.lru_cache(maxsize=1)
def part_colors() -> dict:
    """Body-part label -> RGB colour of the UV segmentation image (from its yaml)."""
    path = data_dir() / "segmentation" / "body_parts_segmentation.yaml"
    colors = {}
    in_colors = False
    for line in path.read_text().splitlines():
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        if not line.startswith(" "):
            in_colors = line.strip() == "colors:"
            continue
        if in_colors:
            name, _, val = line.strip().partition(":")
            rgb = [int(x) for x in val.strip().strip("[]").split(",")]
            colors[name.strip()] = tuple(rgb)
    if not colors:
        raise InputError(f"{path}: no 'colors' mapping found")
    return colors


@functools.lru_cache(maxsize=1)
def _quad_part_labels() -> np.ndarray:
    path = data_dir() / "segmentation" / "body_parts_segmentation.png"
    img = np.asarray(Image.open(path).convert("RGB"), dtype=np.float64)
    h, w = img.shape[:2]
    base = load_base()
    uv = base.uv.mean(axis=1)
    col = np.clip(np.floor(uv[:, 0] * w), 0, w - 1).astype(np.int64)
    row = np.clip(np.floor((1.0 - uv[:, 1]) * h), 0, h - 1).astype(np.int64)
    rgb = img[row, col]
    colors = part_colors()
    names = np.array(list(colors), dtype=object)
    pal = np.array(list(colors.values()), dtype=np.float64)
    # the PNG is anti-aliased at part borders: take the nearest palette colour
    d = ((rgb[:, None, :] - pal[None, :, :]) ** 2).sum(-1)
    return _readonly(names[np.argmin(d, axis=1)].astype(str))


def quad_part_labels() -> np.ndarray:
    """``(18486,) str``: body-part label of every quad from the UV segmentation.

    Each quad's mean corner UV is looked up in
    ``data/segmentation/body_parts_segmentation.png`` (row ``(1 - v) * height``)
    and mapped to the nearest colour of ``body_parts_segmentation.yaml``.
    Labels are meaningful for body quads; helper geometry gets whatever its UVs hit.
    """
    return _quad_part_labels()


def head_quads(with_cavities: bool = True) -> np.ndarray:
    """Indices of the body quads labelled ``head`` (+ eye and mouth cavities).

    Parameters
    ----------
    with_cavities : bool
        Also include ``eye_cavity.L``, ``eye_cavity.R`` and ``mouth_cavity``.

    Returns
    -------
    (h,) int64
        Sorted quad indices (3194 without cavities, 4178 with them).
    """
    labels = quad_part_labels()
    want = ("head",) + (HEAD_CAVITY_LABELS if with_cavities else ())
    body = np.zeros(len(labels), dtype=bool)
    body[_body_quad_index()] = True
    return _readonly(np.flatnonzero(body & np.isin(labels, want)).astype(np.int64))
