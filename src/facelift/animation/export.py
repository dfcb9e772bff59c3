"""A result and its rig as one animation-ready glTF binary (``result.glb``).

The face mesh carries the 52 ARKit morph targets (``mesh.extras.targetNames``),
eyes, teeth and tongue are meshes of their own (each eye's node sits at the
eyeball's centre, so an engine may also rotate it), the CPs are named nodes
under ``landmarks``, and the root node turns the case's frame into glTF's
(y up, +z out of the face, metres: :func:`facelift.io.gltf.frame_to_gltf`).
"""

from __future__ import annotations

import numpy as np

from facelift.geometry.mesh import vertex_normals
from facelift.io.gltf import VERTEX_MAP_ATTRIBUTE, frame_to_gltf, write_glb

__all__ = ["write_rig_glb"]


def write_rig_glb(path, V, F, rig, *, landmarks: dict | None = None, uv=None, texture=None, vertex=None):
    """Write the result ``(V, F)`` (metres) with ``rig``'s blendshapes and helpers as ``path`` (.glb).

    Parameters
    ----------
    V : (n, 3) metres, F : (m, 3) the result mesh (the rig's vertex order)
    rig : :class:`facelift.animation.rig.Rig`
    landmarks : CP name -> (3,) position in metres (named nodes)
    uv, texture : optional, passed to :func:`facelift.io.gltf.write_glb`
    vertex : optional (n,) int, the rig's vertex of each vertex of ``V`` when the mesh
        was split along UV seams (:func:`facelift.texture.atlas.per_vertex_uv`); the
        blendshapes follow that map, and it is written as the vertex attribute ``_FACELIFT_VERTEX``
    """
    bs = rig.blendshapes
    pick = slice(None) if vertex is None else np.asarray(vertex, dtype=np.int64)
    morphs = {n: bs.dense(n)[pick] for n in bs.names}
    extra = {}
    for n, h in rig.helpers.items():
        eye = np.isfinite(h.radius)
        extra[n] = {"vertices": h.V, "faces": h.F, "morph_targets": h.morphs, "pivot": h.pivot if eye else None}
        if eye:  # the iris as vertex colours (white sclera), as posed_scene draws it
            extra[n]["colors"] = rig.part_colors(n)
    return write_glb(path, V, F, normals=vertex_normals(V, F), uv=uv, texture=texture, morph_targets=morphs,
                     extra_meshes=extra, nodes=landmarks, root_matrix=frame_to_gltf(rig.up, rig.front),
                     extras={"facelift_rig": 1, "blendshape_method": rig.method, "units": "m",
                             **({"vertex_map": VERTEX_MAP_ATTRIBUTE} if vertex is not None else {})},
                     vertex_map=None if vertex is None else pick)
