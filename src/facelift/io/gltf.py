"""Binary glTF 2.0 (``.glb``) with morph targets, extra meshes and named nodes, through pygltflib.

What engines need from an animation-ready face (Khronos glTF 2.0 spec, sections
3.7 "Geometry", 3.7.2.2 "Morph Targets", 3.6.2.3 "Sparse Accessors"):

* the mesh, its normals, UVs and base-colour texture when there are any;
* one morph target per expression, its name in ``mesh.extras.targetNames``
  (the convention three.js and Blender read); the deltas are written as
  *sparse* accessors (only the vertices a target moves), so 52 expressions on
  an 85k-vertex body cost a few MB, not 50;
* extra meshes (eyes, teeth, tongue) as meshes and nodes of their own, each
  with its own morph targets and a pivot (the node's translation: an eyeball
  node rotates about the eye's centre);
* named empty nodes (the CPs) under a ``landmarks`` node;
* a root node whose ``matrix`` carries the data's frame to glTF's (y up,
  +z front, metres), so the vertex data stays in the caller's frame.

Written atomically (:func:`facelift.io.atomic.atomic_write_bytes`).
"""

from __future__ import annotations

import io as _io
from pathlib import Path

import numpy as np

from facelift.errors import InputError
from facelift.io.atomic import atomic_write_bytes

__all__ = ["write_glb", "read_glb_targets", "frame_to_gltf"]

_FLOAT, _UINT32 = 5126, 5125
_ARRAY, _ELEMENTS = 34962, 34963

#: (r, g, b, a) base colours of the built-in materials
COLORS = {"skin": (0.80, 0.62, 0.52, 1.0), "eye": (0.95, 0.95, 0.93, 1.0), "teeth": (0.93, 0.90, 0.80, 1.0),
          "tongue": (0.75, 0.35, 0.38, 1.0)}


def frame_to_gltf(up, front) -> np.ndarray:
    """``(4, 4)`` rotation taking ``up`` to glTF's +y and ``front`` (made orthogonal to it) to +z."""
    y = np.asarray(up, float)
    y = y / np.linalg.norm(y)
    z = np.asarray(front, float) - (np.asarray(front, float) @ y) * y
    if not np.linalg.norm(z) > 1e-9:
        raise InputError("frame_to_gltf: front is parallel to up")
    z /= np.linalg.norm(z)
    M = np.eye(4)
    M[:3, :3] = np.stack([np.cross(y, z), y, z])  # rows: the new axes in the old frame
    return M


class _Blob:
    """The GLB's binary chunk, built view by view (each 4-byte aligned)."""

    def __init__(self, gl):
        self.gl, self.data = gl, bytearray()

    def view(self, arr: np.ndarray | bytes, target=None) -> int:
        import pygltflib as g

        b = arr if isinstance(arr, (bytes, bytearray)) else np.ascontiguousarray(arr).tobytes()
        self.data += b"\0" * (-len(self.data) % 4)
        self.gl.bufferViews.append(g.BufferView(buffer=0, byteOffset=len(self.data), byteLength=len(b), target=target))
        self.data += b
        return len(self.gl.bufferViews) - 1

    def accessor(self, arr, *, kind, target=None, minmax=False, sparse=None) -> int:
        import pygltflib as g

        arr = np.asarray(arr)
        comp = _UINT32 if arr.dtype.kind in "ui" else _FLOAT
        arr = arr.astype(np.uint32 if comp == _UINT32 else np.float32)
        acc = g.Accessor(componentType=comp, count=int(len(arr)) if sparse is None else sparse, type=kind)
        if sparse is None:
            acc.bufferView = self.view(arr, target)
        if minmax:
            a = arr.reshape(len(arr), -1) if len(arr) else np.zeros((1, 3), np.float32)
            acc.min, acc.max = a.min(0).astype(float).tolist(), a.max(0).astype(float).tolist()
        self.gl.accessors.append(acc)
        return len(self.gl.accessors) - 1

    def sparse_target(self, D: np.ndarray, tol: float = 0.0) -> int:
        """A morph-target POSITION accessor of ``D (n, 3)``: zeros, plus the rows that move, sparse."""
        import pygltflib as g

        D = np.asarray(D, np.float32)
        rows = np.flatnonzero(np.abs(D).max(1) > tol).astype(np.uint32)
        acc = g.Accessor(componentType=_FLOAT, count=int(len(D)), type="VEC3", byteOffset=None)  # no bufferView: zeros
        full = D[rows] if len(rows) == len(D) else np.vstack([D[rows], np.zeros((1, 3), np.float32)])
        acc.min, acc.max = full.min(0).astype(float).tolist(), full.max(0).astype(float).tolist()
        if len(rows):
            acc.sparse = g.Sparse(count=int(len(rows)),
                                  indices=g.AccessorSparseIndices(bufferView=self.view(rows), componentType=_UINT32),
                                  values=g.AccessorSparseValues(bufferView=self.view(D[rows])))
        self.gl.accessors.append(acc)
        return len(self.gl.accessors) - 1


def _check_mesh(label, V, F, n_targets_dict):
    V = np.asarray(V, float)
    F = np.asarray(F)
    if V.ndim != 2 or V.shape[1] != 3 or not np.all(np.isfinite(V)):
        raise InputError(f"{label}: vertices must be a finite (n, 3) array, got shape {V.shape}")
    if F.ndim != 2 or F.shape[1] != 3 or (F.size and (F.min() < 0 or F.max() >= len(V))):
        raise InputError(f"{label}: faces must be (m, 3) indices into {len(V)} vertices")
    for name, D in (n_targets_dict or {}).items():
        if np.shape(D) != V.shape or not np.all(np.isfinite(D)):
            raise InputError(f"{label}: morph target '{name}' must be a finite {V.shape} array, got {np.shape(D)}")
    return V, F.astype(np.uint32)


def _texture_png(texture) -> bytes:
    from PIL import Image

    if isinstance(texture, (bytes, bytearray)):
        img = Image.open(_io.BytesIO(texture))
    elif isinstance(texture, (str, Path)):
        img = Image.open(texture)
    else:
        a = np.asarray(texture)
        if a.dtype != np.uint8 or a.ndim not in (2, 3):
            raise InputError(f"texture: an (h, w[, 3|4]) uint8 image expected, got {a.dtype} {a.shape}")
        img = Image.fromarray(a)
    buf = _io.BytesIO()
    img.save(buf, format="PNG")
    return buf.getvalue()


def _material(gl, blob, name, color, texture=None) -> int:
    import pygltflib as g

    pbr = g.PbrMetallicRoughness(baseColorFactor=list(color), metallicFactor=0.0, roughnessFactor=0.6)
    if texture is not None:
        gl.images.append(g.Image(bufferView=blob.view(_texture_png(texture)), mimeType="image/png", name=name))
        gl.samplers.append(g.Sampler(magFilter=9729, minFilter=9987, wrapS=33071, wrapT=33071))
        gl.textures.append(g.Texture(sampler=len(gl.samplers) - 1, source=len(gl.images) - 1))
        pbr.baseColorTexture = g.TextureInfo(index=len(gl.textures) - 1)
        pbr.baseColorFactor = [1.0, 1.0, 1.0, 1.0]
    gl.materials.append(g.Material(name=name, pbrMetallicRoughness=pbr, doubleSided=False))
    return len(gl.materials) - 1


def _unit_normals(N, n):
    N = np.asarray(N, float)
    if N.shape != (n, 3):
        raise InputError(f"normals: shape {N.shape}, expected ({n}, 3)")
    L = np.linalg.norm(N, axis=1, keepdims=True)
    return np.where(L > 1e-12, N / np.maximum(L, 1e-300), [0.0, 0.0, 1.0])


#: the vertex attribute naming, per glTF vertex, its vertex in ``result.ply`` when the mesh was split along UV seams
#: (glTF 2.0, 3.7.2.1: application-specific semantics start with an underscore; FLOAT: exact below 2^24 vertices)
VERTEX_MAP_ATTRIBUTE = "_FACELIFT_VERTEX"


def _add_mesh(gl, blob, name, V, F, *, normals=None, uv=None, colors=None, targets=None, material=None,
              vertex_map=None) -> int:
    import pygltflib as g

    attrs = g.Attributes(POSITION=blob.accessor(V, kind="VEC3", target=_ARRAY, minmax=True))
    if vertex_map is not None:
        M = np.asarray(vertex_map)
        if M.shape != (len(V),) or M.dtype.kind not in "ui" or (len(M) and (M.min() < 0 or M.max() >= 2 ** 24)):
            raise InputError(f"{name}: vertex_map must be ({len(V)},) non-negative integers below 2^24, got {M.dtype} {M.shape}")
        setattr(attrs, VERTEX_MAP_ATTRIBUTE, blob.accessor(M.astype(np.float32), kind="SCALAR", target=_ARRAY))
    if colors is not None:
        C = np.asarray(colors, float)
        if C.shape != (len(V), 3) or not (np.all(C >= 0) and np.all(C <= 1)):
            raise InputError(f"{name}: colors must be ({len(V)}, 3) in [0, 1], got shape {C.shape}")
        attrs.COLOR_0 = blob.accessor(C, kind="VEC3", target=_ARRAY)
    if normals is not None:
        attrs.NORMAL = blob.accessor(_unit_normals(normals, len(V)), kind="VEC3", target=_ARRAY)
    if uv is not None:
        U = np.asarray(uv, float)
        if U.shape != (len(V), 2):
            raise InputError(f"{name}: uv has shape {U.shape}, expected ({len(V)}, 2)")
        attrs.TEXCOORD_0 = blob.accessor(U, kind="VEC2", target=_ARRAY)
    prim = g.Primitive(attributes=attrs, indices=blob.accessor(F.ravel(), kind="SCALAR", target=_ELEMENTS),
                       material=material)
    names = list(targets or {})
    prim.targets = [g.Attributes(POSITION=blob.sparse_target(targets[t])) for t in names]
    mesh = g.Mesh(name=name, primitives=[prim])
    if names:
        mesh.weights = [0.0] * len(names)
        mesh.extras = {"targetNames": names}
    gl.meshes.append(mesh)
    return len(gl.meshes) - 1


def _add_node(gl, node) -> int:
    gl.nodes.append(node)
    return len(gl.nodes) - 1


def _extra_mesh(name, spec):
    """``(V, F, morphs, pivot, kind, colors)`` of an ``extra_meshes`` entry: ``(V, F)``, ``(V, F, morphs)`` or a dict."""
    if isinstance(spec, dict):
        return (spec["vertices"], spec["faces"], spec.get("morph_targets"), spec.get("pivot"),
                spec.get("material", _kind_of(name)), spec.get("colors"))
    if len(spec) not in (2, 3):
        raise InputError(f"extra_meshes['{name}']: (V, F), (V, F, morph_targets) or a dict expected")
    return spec[0], spec[1], spec[2] if len(spec) == 3 else None, None, _kind_of(name), None


def _kind_of(name: str) -> str:
    n = name.lower()
    return "eye" if "eye" in n else "teeth" if "teeth" in n else "tongue" if "tongue" in n else "skin"


def write_glb(path, vertices, faces, *, normals=None, uv=None, texture=None, morph_targets=None, extra_meshes=None,
              nodes=None, root_matrix=None, name: str = "result", extras: dict | None = None, vertex_map=None) -> Path:
    """Write a mesh with morph targets, extra meshes and named nodes as a binary glTF (``.glb``), atomically.

    Parameters
    ----------
    path : output file (``.glb``)
    vertices : (n, 3) float, faces : (m, 3) int (counter-clockwise seen from outside)
    normals : (n, 3) float, optional (normalised on write)
    uv : (n, 2) float, optional; glTF's convention (origin top-left of the image)
    texture : optional base-colour image: (h, w[, 3|4]) uint8 array, encoded bytes or an image path
    morph_targets : dict name -> (n, 3) deltas (ARKit names for a face); names in ``mesh.extras.targetNames``
    extra_meshes : dict name -> ``(V, F)``, ``(V, F, morph_targets)`` or ``{"vertices", "faces",
        "morph_targets", "pivot", "material", "colors"}``; each a mesh and node of its own (a ``pivot``
        becomes the node's translation, the vertices are written relative to it; ``colors`` (k, 3) in
        [0, 1] are vertex colours, ``COLOR_0``, e.g. an eye's iris)
    nodes : dict name -> (3,) position: empty named nodes (the CPs) under a ``landmarks`` node
    root_matrix : (4, 4) the root node's transform (e.g. :func:`frame_to_gltf`); default identity
    name : the main mesh's and node's name
    extras : JSON-able dict put in the root node's extras
    vertex_map : (n,) int, optional: each vertex's index in the mesh it was split from (along UV seams), written as
        the vertex attribute :data:`VERTEX_MAP_ATTRIBUTE`, so that indices into that mesh (``landmarks.json``) still apply

    Returns
    -------
    Path written
    """
    import pygltflib as g

    path = Path(path)
    V, F = _check_mesh(name, vertices, faces, morph_targets)
    gl = g.GLTF2(asset=g.Asset(generator="facelift", version="2.0"))
    gl.buffers.append(g.Buffer())
    blob = _Blob(gl)
    children = []
    mat = _material(gl, blob, "skin", COLORS["skin"], texture)
    m = _add_mesh(gl, blob, name, V, F, normals=normals, uv=uv, targets=morph_targets, material=mat, vertex_map=vertex_map)
    children.append(_add_node(gl, g.Node(name=name, mesh=m)))
    mats = {}
    for hname, spec in (extra_meshes or {}).items():
        hV, hF, hT, pivot, kind, hC = _extra_mesh(hname, spec)
        hV, hF = _check_mesh(hname, hV, hF, hT)
        piv = np.zeros(3) if pivot is None else np.asarray(pivot, float)
        if kind not in mats:
            mats[kind] = _material(gl, blob, kind, COLORS.get(kind, COLORS["skin"]))
        hm = _add_mesh(gl, blob, hname, hV - piv, hF, normals=_vertex_normals(hV, hF), colors=hC, targets=hT,
                       material=mats[kind])
        children.append(_add_node(gl, g.Node(name=hname, mesh=hm, translation=piv.tolist() if pivot is not None else None)))
    if nodes:
        kids = [_add_node(gl, g.Node(name=str(k), translation=np.asarray(x, float).tolist())) for k, x in nodes.items()]
        children.append(_add_node(gl, g.Node(name="landmarks", children=kids)))
    root = g.Node(name="facelift", children=children, extras=dict(extras or {}))
    if root_matrix is not None and not np.allclose(root_matrix, np.eye(4)):
        root.matrix = np.asarray(root_matrix, float).T.ravel().tolist()  # glTF: column-major
    gl.scenes.append(g.Scene(name="facelift", nodes=[_add_node(gl, root)]))
    gl.scene = 0
    gl.buffers[0].byteLength = len(blob.data) + (-len(blob.data) % 4)
    gl.set_binary_blob(bytes(blob.data) + b"\0" * (-len(blob.data) % 4))
    return atomic_write_bytes(path, b"".join(gl.save_to_bytes()))


def _vertex_normals(V, F) -> np.ndarray:
    """Area-weighted vertex normals (unit; +z where a vertex has no face)."""
    V = np.asarray(V, float)
    F = np.asarray(F, np.int64)
    fn = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    N = np.zeros_like(V)
    for k in range(3):
        np.add.at(N, F[:, k], fn)
    return _unit_normals(N, len(V))


def read_glb_targets(path) -> dict:
    """Mesh name -> ``{"targetNames", "n_vertices"}`` of a ``.glb`` (for checks and tests)."""
    import pygltflib as g

    gl = g.GLTF2().load(str(path))
    out = {}
    for m in gl.meshes:
        p = m.primitives[0]
        out[m.name] = {"targetNames": list((m.extras or {}).get("targetNames", [])),
                       "n_vertices": gl.accessors[p.attributes.POSITION].count, "n_targets": len(p.targets or [])}
    return out
