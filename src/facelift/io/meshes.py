"""Mesh files in and out (PLY, OBJ, GLB) through trimesh; never a hand-written parser.

Vertex order is kept exactly as in the file (``process=False``,
``maintain_order=True``) so that indices stay meaningful.
"""

from __future__ import annotations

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
    import trimesh

    path = Path(path)
    label = name or str(path)
    if not path.is_file():
        raise InputError(f"{label}: no such file")
    ext = path.suffix.lower()
    if ext not in MESH_FORMATS:
        raise InputError(f"{label}: unsupported mesh format '{ext}' (use .ply, .obj or .glb)")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            loaded = trimesh.load(str(path), process=False, maintain_order=True, skip_materials=True)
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
    V = np.asarray(loaded.vertices, dtype=np.float64)
    F = np.asarray(loaded.faces, dtype=np.int64).reshape(-1, 3)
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
    if ext == ".stl":
        # STL stores every triangle on its own (a "triangle soup"): vertex identity is the position
        V, F = _weld(V, F)
    if drop_unreferenced:
        used = np.zeros(len(V), bool)
        used[F.ravel()] = True
        if not used.all():
            warnings.warn(f"{label}: dropped {int((~used).sum())} unreferenced vertices", stacklevel=2)
            remap = np.cumsum(used) - 1
            V = V[used]
            F = remap[F]
    return Mesh(V, F)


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

    ``vertex_colors`` : optional (n, 3) or (n, 4) uint8.
    """
    import trimesh

    path = Path(path)
    ext = path.suffix.lower()
    if ext not in (".ply", ".obj", ".glb", ".off", ".stl"):
        raise InputError(f"{path}: unsupported output format '{ext}'")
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
