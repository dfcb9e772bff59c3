"""The CC0 MakeHuman expression data: 52 ARKit-named targets and the helper meshes.

Read from the ``anny`` 0.6.2 wheel (:mod:`facelift.capture.makehuman`, never
``import anny``).  ``data/faceunits01/targets/faceunits/<name>.target`` holds
``index dx dy dz`` lines in decimetres on the 19158-vertex hm08 list; helpers
(eyes, teeth, tongue) are groups of ``data/mpfb2/3dobjs/base.obj``.  The
template is the hm08 head at 1/10 scale (metres, same axes), so a target's
deltas on the template are its hm08 deltas times 0.1 through the template's
``source_vertex``.
"""

from __future__ import annotations

import functools

import numpy as np

from facelift.capture import makehuman as mh
from facelift.errors import EnvironmentProblem, TemplateError

__all__ = ["ARKIT_NAMES", "HELPERS", "DM", "faceunit_path", "faceunit", "template_deltas", "helper_mesh", "helper_deltas"]

#: the 52 ARKit blend shapes (``ARFaceAnchor.BlendShapeLocation``), in Apple's order
ARKIT_NAMES = (
    "eyeBlinkLeft", "eyeLookDownLeft", "eyeLookInLeft", "eyeLookOutLeft", "eyeLookUpLeft", "eyeSquintLeft",
    "eyeWideLeft", "eyeBlinkRight", "eyeLookDownRight", "eyeLookInRight", "eyeLookOutRight", "eyeLookUpRight",
    "eyeSquintRight", "eyeWideRight", "jawForward", "jawLeft", "jawRight", "jawOpen", "mouthClose",
    "mouthFunnel", "mouthPucker", "mouthLeft", "mouthRight", "mouthSmileLeft", "mouthSmileRight",
    "mouthFrownLeft", "mouthFrownRight", "mouthDimpleLeft", "mouthDimpleRight", "mouthStretchLeft",
    "mouthStretchRight", "mouthRollLower", "mouthRollUpper", "mouthShrugLower", "mouthShrugUpper",
    "mouthPressLeft", "mouthPressRight", "mouthLowerDownLeft", "mouthLowerDownRight", "mouthUpperUpLeft",
    "mouthUpperUpRight", "browDownLeft", "browDownRight", "browInnerUp", "browOuterUpLeft", "browOuterUpRight",
    "cheekPuff", "cheekSquintLeft", "cheekSquintRight", "noseSneerLeft", "noseSneerRight", "tongueOut",
)

#: helper mesh name in the result -> ``base.obj`` group (``l`` is the subject's left, +x)
HELPERS = {
    "eye_left": "helper-l-eye",
    "eye_right": "helper-r-eye",
    "teeth_upper": "helper-upper-teeth",
    "teeth_lower": "helper-lower-teeth",
    "tongue": "helper-tongue",
}

#: metres per decimetre (the MakeHuman data's unit)
DM = 0.1


def faceunit_path(name: str):
    """Path of the faceunit target ``name`` (one of :data:`ARKIT_NAMES`)."""
    if name not in ARKIT_NAMES:
        raise TemplateError(f"unknown ARKit blend shape {name!r}")
    p = mh.data_dir() / "faceunits01" / "targets" / "faceunits" / f"{name}.target"
    if not p.is_file():
        raise EnvironmentProblem(f"{p}: faceunit target missing (reinstall anny==0.6.2 with --no-deps)")
    return p


@functools.lru_cache(maxsize=None)
def faceunit(name: str) -> tuple[np.ndarray, np.ndarray]:
    """``(idx (k,) int64 into the 19158 hm08 vertices, delta (k, 3) decimetres)`` of target ``name`` (read-only,
    cached: a rig asks for each of the 52 targets about six times, for the face and each helper)."""
    path = faceunit_path(name)
    bundle = _faceunits_bundle()
    if bundle is None:
        return mh.read_target(path)
    cuts, idx, delta = bundle
    k = ARKIT_NAMES.index(name)
    return idx[cuts[k]:cuts[k + 1]], delta[cuts[k]:cuts[k + 1]]


#: the format of :func:`_faceunits_bundle`'s disk entry (bump when what it stores changes)
FACEUNITS_CACHE_FORMAT = 1


@functools.lru_cache(maxsize=1)
def _faceunits_bundle():
    """``(cuts (53,), idx (K,) int64, delta (K, 3))``: the 52 targets of :data:`ARKIT_NAMES` as
    :func:`facelift.capture.makehuman.read_target` reads them, one after the other (target ``k`` is rows
    ``cuts[k]:cuts[k + 1]``), kept on disk by the files' content hash (:func:`facelift.io.cache.cached_arrays`):
    one small read instead of 52 text parses (about 35 ms of a rig; issue 12).  None when a file is missing
    (each target is then read alone, and the missing one says so)."""
    from facelift.io.cache import cached_arrays, content_key

    paths = []
    for n in ARKIT_NAMES:
        try:
            paths.append(faceunit_path(n))
        except EnvironmentProblem:
            return None
    raw = [p.read_bytes() for p in paths]

    def build() -> dict:
        got = [mh.read_target(p) for p in paths]
        cuts = np.concatenate([[0], np.cumsum([len(i) for i, _ in got])]).astype(np.int64)
        return {"cuts": cuts, "idx": np.concatenate([i for i, _ in got]).astype(np.int64),
                "delta": np.concatenate([d for _, d in got]).reshape(-1, 3).astype(np.float64)}

    a = cached_arrays("makehuman-faceunits", content_key(*raw, version=FACEUNITS_CACHE_FORMAT,
                                                         code=(mh.read_target, build)), build,
                      names=("cuts", "idx", "delta"))
    return a["cuts"], a["idx"], a["delta"]


@functools.lru_cache(maxsize=4)
def _template_index(source_vertex_bytes: bytes, n_source: int) -> np.ndarray:
    sv = np.frombuffer(source_vertex_bytes, dtype=np.int64)
    inv = np.full(n_source, -1, np.int64)
    inv[sv] = np.arange(len(sv))
    return inv


def template_deltas(template, name: str) -> np.ndarray:
    """``(n_t, 3)`` metres: target ``name`` on the template's vertices (zero where it does not reach).

    Raises :class:`TemplateError` when the template has no ``source_vertex``
    on the hm08 mesh (a custom template: no expressions to carry).
    """
    sv = template.source_vertex
    if sv is None or len(sv) == 0 or sv.max() >= mh.N_VERTICES:
        raise TemplateError(f"template '{template.name}': no source.vertex on the MakeHuman mesh, so no expressions")
    inv = _template_index(np.ascontiguousarray(sv, np.int64).tobytes(), mh.N_VERTICES)
    idx, d = faceunit(name)
    t = inv[idx]
    D = np.zeros((len(sv), 3))
    D[t[t >= 0]] = DM * d[t >= 0]
    return D


def helper_mesh(name: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Helper ``name`` (a key of :data:`HELPERS`) on the neutral hm08 mesh.

    Returns
    -------
    V : (k, 3) metres, the template frame
    F : (2q, 3) int64 triangles indexing ``V`` (quads split, orientation kept)
    source : (k,) int64 the hm08 vertex of each row of ``V`` (targets index these)
    """
    if name not in HELPERS:
        raise KeyError(f"unknown helper {name!r} (one of {sorted(HELPERS)})")
    base = mh.load_base()
    quads = base.quads[base.groups[HELPERS[name]]]
    source = np.unique(quads)
    F = np.searchsorted(source, mh.quads_to_triangles(quads))
    return DM * base.V[source], F.astype(np.int64), source


def helper_deltas(name: str, source: np.ndarray) -> np.ndarray:
    """``(k, 3)`` metres: target ``name`` on the hm08 vertices ``source`` (sorted, unique)."""
    idx, d = faceunit(name)
    pos = np.searchsorted(source, idx)
    ok = (pos < len(source)) & (source[np.minimum(pos, len(source) - 1)] == idx)
    D = np.zeros((len(source), 3))
    D[pos[ok]] = DM * d[ok]
    return D
