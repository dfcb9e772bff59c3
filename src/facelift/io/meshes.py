"""Mesh files in and out (PLY, OBJ, GLB) through trimesh and plyfile; never a hand-written parser.

Vertex order is kept exactly as in the file (``process=False``,
``maintain_order=True``) so that indices stay meaningful.  Binary PLY
triangle meshes, what ``facelift run`` reads and writes, go through
`plyfile <https://github.com/dranjan/python-plyfile>`_ (memory-mapped, about
5 ms to import) instead of trimesh (about 0.2-0.5 s to import with networkx
and scipy.optimize, issue 12); the arrays read and the bytes written are
trimesh's exactly (tests/test_io.py), and every other file goes through
trimesh as before.
"""

from __future__ import annotations

import io
import re
import warnings
from pathlib import Path

import numpy as np

from facelift.errors import InputError, MeshError
from facelift.geometry.mesh import Mesh
from facelift.io.atomic import atomic_write_bytes

__all__ = ["read_mesh", "write_mesh", "MESH_FORMATS"]

#: larger coordinates (in any unit) are a corrupt file, not a person
MAX_COORDINATE = 1e7

MESH_FORMATS = {".ply": "ply", ".obj": "obj", ".glb": "glb", ".gltf": "gltf", ".off": "off", ".stl": "stl"}


def read_mesh(path, *, name: str | None = None, drop_unreferenced: bool = True) -> Mesh:
    """Read a triangle mesh; polygons are triangulated by trimesh.

    Parameters
    ----------
    path : file path (.ply, .obj, .glb, .gltf, .off, .stl)
    name : how to name the file in error messages (default: the path)
    drop_unreferenced : drop vertices no face uses (with a warning); the
        remaining vertices keep their relative order.

    Raises
    ------
    InputError
        Missing file, unknown extension, unreadable content, no faces.
    """
    path = Path(path)
    label = name or str(path)
    if not path.is_file():
        raise InputError(f"{label}: no such file")
    ext = path.suffix.lower()
    if ext not in MESH_FORMATS:
        raise InputError(f"{label}: unsupported mesh format '{ext}' (use .ply, .obj or .glb)")
    light = read_ply_triangles(path) if ext == ".ply" else None
    if light is not None:
        V, F = light
    else:
        V, F = _read_trimesh(path, ext, label)
    return _checked(V, F, path, ext, label, drop_unreferenced)


def _read_trimesh(path: Path, ext: str, label: str) -> tuple[np.ndarray, np.ndarray]:
    """``(V, F)`` of any mesh file trimesh reads (polygons triangulated, scenes concatenated)."""
    import trimesh

    try:
        src = {"file_obj": str(path)}
        if ext == ".obj":
            data = path.read_bytes()
            if _OBJ_RELATIVE.search(data):  # trimesh counts negative indices from the file's end, not the line's
                src = {"file_obj": io.BytesIO(absolute_obj_indices(data)), "file_type": "obj"}
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            loaded = trimesh.load(**src, process=False, maintain_order=True, skip_materials=True)
    except PermissionError:
        raise InputError(f"{label}: cannot be read (permission denied)") from None
    except Exception:  # trimesh raises many types on bad content: say what is wrong with the file, not where it broke
        raise InputError(f"{label}: {_unreadable(path, ext)}") from None
    if isinstance(loaded, trimesh.Scene):
        geoms = [g for g in loaded.dump() if isinstance(g, trimesh.Trimesh)] if loaded.geometry else []
        if not geoms:
            raise InputError(f"{label}: the file holds no triangle mesh")
        loaded = trimesh.util.concatenate(geoms) if len(geoms) > 1 else geoms[0]
    if not isinstance(loaded, trimesh.Trimesh):
        raise InputError(f"{label}: the file holds no triangle mesh (found {type(loaded).__name__})")
    return np.asarray(loaded.vertices, dtype=np.float64), np.asarray(loaded.faces, dtype=np.int64).reshape(-1, 3)


#: an OBJ face line with a relative (negative) index
_OBJ_RELATIVE = re.compile(rb"^f[ \t][^\n]*-", re.M)


def absolute_obj_indices(data: bytes) -> bytes:
    """OBJ text with its faces' relative indices made absolute: ``-1`` is the latest ``v`` (``vt``, ``vn``) read so far
    (the OBJ specification's rule, which streaming exporters use); other lines unchanged."""
    counts = {b"v": 0, b"vt": 0, b"vn": 0}
    out = []
    for line in data.splitlines():
        w = line.split()
        if w and w[0] in counts:
            counts[w[0]] += 1
        elif w and w[0] == b"f" and b"-" in line:
            refs = [t.split(b"/") for t in w[1:]]
            line = b"f " + b" ".join(b"/".join(str(counts[k] + 1 + int(x)).encode() if x.startswith(b"-") else x
                                              for k, x in zip((b"v", b"vt", b"vn"), r)) for r in refs)
        out.append(line)
    return b"\n".join(out) + b"\n"


def _checked(V, F, path: Path, ext: str, label: str, drop_unreferenced: bool) -> Mesh:
    """:func:`read_mesh`'s checks of what a reader returned, and its unreferenced-vertex rule."""
    if len(F) == 0 or len(V) == 0:
        declared = _ply_declared(path) if ext == ".ply" else None
        if declared and declared.get("face", 0) > 0:
            raise InputError(f"{label}: {_unreadable(path, ext)}")
        raise MeshError(f"{label}: the mesh is empty (no faces)")
    if F.min() < 0 or F.max() >= len(V):
        bad = int(np.flatnonzero((F < 0).any(1) | (F >= len(V)).any(1))[0])
        raise MeshError(f"{label}: face {bad} uses vertex {int(F[bad][(F[bad] < 0) | (F[bad] >= len(V))][0])}, "
                        f"but the file has {len(V)} vertices")
    if not np.all(np.isfinite(V)):
        raise MeshError(f"{label}: vertex {int(np.argmin(np.isfinite(V).all(1)))} has a non-finite coordinate")
    if np.abs(V).max() > MAX_COORDINATE:
        raise MeshError(f"{label}: vertex {int(np.argmax(np.abs(V).max(1)))} lies {np.abs(V).max():.3g} units from "
                        f"the origin (more than {MAX_COORDINATE:g}); a corrupt file or the wrong units?")
    soup = len(F) > 1 and np.bincount(F.ravel()).max() == 1  # no vertex shared by two triangles
    if ext == ".stl" or soup:
        # STL (or an exporter that splits every vertex) stores every triangle on its own: identity is the position
        if ext != ".stl":
            warnings.warn(f"{label}: its {len(F):,} triangles share no vertex (a triangle soup); coincident vertices "
                          f"merged", stacklevel=3)
        V, F = _weld(V, F)
    if drop_unreferenced:
        used = np.zeros(len(V), bool)
        used[F.ravel()] = True
        if not used.all():
            warnings.warn(f"{label}: dropped {int((~used).sum())} unreferenced vertices", stacklevel=3)
            remap = np.cumsum(used) - 1
            V = V[used]
            F = remap[F]
    return Mesh(V, F)


#: the face list names trimesh reads (``trimesh.exchange.ply``), in its order of preference
_PLY_INDEX_NAMES = (b"vertex_index", b"vertex_indices")


def read_ply_triangles(path) -> tuple[np.ndarray, np.ndarray] | None:
    """``(V (n, 3) float64, F (m, 3) int64)`` of a binary PLY triangle mesh, read by plyfile; else None.

    The file is memory-mapped (``plyfile.PlyData.read(..., known_list_len=...)``, no Python loop over
    faces).  Only the layout trimesh reads the same way is taken: binary, a ``vertex`` element with
    ``x y z``, a ``face`` element whose only list is ``vertex_indices`` (or ``vertex_index``) of three
    entries on every face, and faces and vertices present.  Anything else (ASCII, polygons, other list
    properties, a damaged or truncated file) returns None, and :func:`read_mesh` reads it with trimesh,
    whose answers and error messages it keeps.
    """
    path = Path(path)
    with open(path, "rb") as fh:
        head = fh.read(65536)
    end = head.find(b"end_header")
    if not head.startswith(b"ply") or end < 0:
        return None
    lines = [ln.split() for ln in head[:end].splitlines()]
    if [b"format", b"ascii", b"1.0"] in lines:
        return None
    lists = [ln for ln in lines if ln[:2] == [b"property", b"list"]]
    if len(lists) != 1 or len(lists[0]) != 5 or lists[0][4] not in _PLY_INDEX_NAMES:
        return None
    import plyfile

    name = lists[0][4].decode()
    try:
        ply = plyfile.PlyData.read(str(path), known_list_len={"face": {name: 3}})
        vert, face = ply["vertex"].data, ply["face"].data
        if name not in face.dtype.names or len(vert) == 0 or len(face) == 0:
            return None
        V = np.column_stack([np.asarray(vert[k], np.float64) for k in ("x", "y", "z")])
        F = np.array(face[name], dtype=np.int64).reshape(-1, 3)  # (a copy: nothing keeps the map open)
    except Exception:  # damaged, truncated, another layout: trimesh reads it (or says what is wrong)
        return None
    return V, F


def write_ply_triangles(path, V: np.ndarray, F: np.ndarray) -> Path:
    """Write a binary little-endian PLY atomically, byte for byte the file trimesh's exporter writes.

    Vertices as float32 ``x y z``, faces as ``list uchar int vertex_indices`` (trimesh's layout and its
    header comment, so earlier results compare equal), the header made by plyfile and the two blocks of
    records as numpy structured arrays (what both libraries do for a list of fixed length).
    """
    import plyfile

    V = np.asarray(V)
    F = np.asarray(F)
    vert = np.empty(len(V), dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4")])
    vert["x"], vert["y"], vert["z"] = V[:, 0], V[:, 1], V[:, 2]
    face = np.empty(len(F), dtype=[("count", "u1"), ("vertex_indices", "<i4", (3,))])
    face["count"] = 3
    face["vertex_indices"] = F
    header = plyfile.PlyData(
        [plyfile.PlyElement.describe(vert, "vertex"),
         plyfile.PlyElement.describe(np.empty(len(F), dtype=[("vertex_indices", "<i4", (3,))]), "face",
                                     len_types={"vertex_indices": "u1"}, val_types={"vertex_indices": "i4"})],
        text=False, byte_order="<", comments=["https://github.com/mikedh/trimesh"]).header
    return atomic_write_bytes(path, b"".join([header.encode("ascii"), b"\n", vert.tobytes(), face.tobytes()]))


def _ply_declared(path: Path) -> dict[str, int] | None:
    """``{element: count}`` a PLY header declares (``vertex``, ``face``, ...), or None when there is no PLY header.

    Reads the header only (at most 64 KiB); for error messages, not for loading.
    """
    with open(path, "rb") as fh:
        head = fh.read(65536)
    if not head.startswith(b"ply"):
        return None
    end = head.find(b"end_header")
    lines = head[:end if end >= 0 else len(head)].decode("ascii", "replace").splitlines()
    out = {}
    for ln in lines:
        w = ln.split()
        if len(w) == 3 and w[0] == "element" and w[2].isdigit():
            out[w[1]] = int(w[2])
    return out if end >= 0 else {"_no_end_header": 1, **out}


def _plural(element: str, n: int) -> str:
    if n == 1:
        return element
    return {"vertex": "vertices"}.get(element, element + "s")


def _unreadable(path: Path, ext: str) -> str:
    """One line saying what is wrong with a mesh file the reader refused (no library internals)."""
    size = path.stat().st_size
    if size == 0:
        return "the file is empty (0 bytes)"
    if ext != ".ply":
        return f"cannot read it as {ext[1:].upper()} ({size:,} bytes): damaged, truncated, or not a mesh"
    declared = _ply_declared(path)
    if declared is None:
        return f"not a PLY file (it does not start with 'ply'; {size:,} bytes)"
    if declared.pop("_no_end_header", None):
        return f"truncated PLY: the header has no 'end_header' line ({size:,} bytes)"
    counts = " and ".join(f"{n:,} {_plural(k, n)}" for k, n in declared.items()) or "its elements"
    return f"truncated or damaged PLY: the header declares {counts}, but the data after it ({size:,} bytes in all) does not match"


def _weld(V, F):
    """Merge exactly coincident vertices (first occurrence order kept); for STL, which has no shared vertices."""
    _, first, inv = np.unique(V, axis=0, return_index=True, return_inverse=True)
    order = np.argsort(first)            # new index of each unique vertex, in order of first appearance
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    return V[np.sort(first)], rank[inv.reshape(-1)][F]


def write_mesh(path, mesh: Mesh, *, vertex_colors: np.ndarray | None = None) -> Path:
    """Write ``mesh`` atomically; the format follows the extension (binary PLY, OBJ, GLB).

    ``vertex_colors`` : optional (n, 3) or (n, 4) uint8.  A PLY without colours is written by
    :func:`write_ply_triangles` (the same bytes as trimesh's, without importing it).
    """
    path = Path(path)
    ext = path.suffix.lower()
    if ext not in (".ply", ".obj", ".glb", ".off", ".stl"):
        raise InputError(f"{path}: unsupported output format '{ext}'")
    if ext == ".ply" and vertex_colors is None:
        return write_ply_triangles(path, mesh.V, mesh.F)
    import trimesh

    tm = trimesh.Trimesh(np.asarray(mesh.V), np.asarray(mesh.F), process=False, validate=False)
    if vertex_colors is not None:
        tm.visual.vertex_colors = np.asarray(vertex_colors)
    if ext == ".ply":
        data = tm.export(file_type="ply", encoding="binary")
    elif ext == ".obj":
        data = tm.export(file_type="obj", include_normals=False, include_color=False, include_texture=False)
    else:
        data = tm.export(file_type=ext[1:])
    if isinstance(data, str):
        data = data.encode("utf-8")
    return atomic_write_bytes(path, data)
