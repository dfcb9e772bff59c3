"""Template packs: the neutral head, its control points and transformation pyramids.

A template pack is a folder with a ``template.json`` (format 1, JSON schema in
``facelift/schemas/template.schema.json``) and a triangle mesh.  It names the
control points (CPs) as vertices of the neutral head, marks the *external*
ones (the loop that bounds the mask), lists the pyramid bases (CP triples,
counter-clockwise seen from outside) and gives the barycenter (the common
apex) as affine weights over CPs.  Paper III-A, Fig. 2 and Fig. 3.

Loading validates the pack: schema, units, index ranges, weights summing to
one, and the geometry of the pyramids seen from the barycenter ``B``: every
base is positively oriented, the bases form a topological disk whose boundary
is exactly the external CPs, and their cones tile the cone of the external
loop once (no overlap, no gap).

Example
-------
>>> from facelift.surgery.template import load_template
>>> t = load_template("makehuman")
>>> t.cp_positions().shape[1]
3
"""

from __future__ import annotations

import hashlib
import importlib.resources
import json
import shutil
from dataclasses import dataclass, field
from pathlib import Path

import jsonschema
import numpy as np

from facelift.errors import InputError, MeshError, TemplateError
from facelift.geometry.mesh import Mesh, validate
from facelift.geometry.topology import boundary_loops, edge_face_counts, is_consistently_oriented, non_manifold_vertices
from facelift.geometry.units import UNITS

__all__ = [
    "FORMAT_VERSION",
    "UNITS",
    "Template",
    "load_template",
    "builtin_templates",
    "export_template",
    "template_summary",
    "solid_angles",
]

FORMAT_VERSION = 1

_TEMPLATE_FILE = "template.json"


# --------------------------------------------------------------------------
# the Template


@dataclass(frozen=True, eq=False)
class Template:
    """A loaded, validated template pack (metres).

    Attributes
    ----------
    name : str
    mesh : Mesh
        The neutral head, metres, vertex order as in the file.
    cp_names : tuple of str, length c
    cp_vertex : (c,) int64
        Mesh vertex of each CP.
    cp_external : (c,) bool
        True for the CPs of the external loop (they bound the mask).
    pyramids : (k, 3) int64
        Pyramid bases as indices into ``cp_names``, counter-clockwise seen from outside.
    bary_weights : (c,) float64
        Affine weights (sum 1) giving the barycenter ``B = bary_weights @ cp_xyz``.
    up, front : (3,) float64
        Unit vectors of the template's frame.
    source_mesh : str or None
        Name of the mesh the template was cut from (e.g. ``"makehuman-hm08"``).
    source_vertex : (n,) int64 or None
        Index of each template vertex in the source mesh.
    path : Path or None
        The ``template.json`` it was loaded from.
    units : str
        Units declared in the file (the arrays here are always metres).
    """

    name: str
    mesh: Mesh
    cp_names: tuple
    cp_vertex: np.ndarray
    cp_external: np.ndarray
    pyramids: np.ndarray
    bary_weights: np.ndarray
    up: np.ndarray
    front: np.ndarray
    source_mesh: str | None = None
    source_vertex: np.ndarray | None = None
    path: Path | None = None
    units: str = "m"
    _index: dict = field(default_factory=dict, repr=False, compare=False)

    def __post_init__(self):
        for name in ("cp_vertex", "cp_external", "pyramids", "bary_weights", "up", "front", "source_vertex"):
            a = getattr(self, name)
            if a is not None:
                a = np.array(a, copy=True)
                a.setflags(write=False)
                object.__setattr__(self, name, a)
        object.__setattr__(self, "_index", {n: i for i, n in enumerate(self.cp_names)})

    @property
    def n_cps(self) -> int:
        return len(self.cp_names)

    def cp_index(self, name: str) -> int:
        """Row of CP ``name`` in ``cp_names``; raises :class:`TemplateError` if unknown."""
        try:
            return self._index[name]
        except KeyError:
            raise TemplateError(f"template {self.name!r}: no control point {name!r}") from None

    def cp_positions(self) -> np.ndarray:
        """``(c, 3)`` CP positions on the template mesh (metres)."""
        return self.mesh.V[self.cp_vertex]

    def barycenter(self, cp_xyz: np.ndarray | None = None) -> np.ndarray:
        """The pyramids' common apex ``B = sum_i w_i CP_i`` (Paper III-A).

        Parameters
        ----------
        cp_xyz : (c, 3) float, optional
            CP positions in ``cp_names`` order (e.g. a person's); default the template's own.

        Returns
        -------
        (3,) float64
        """
        X = self.cp_positions() if cp_xyz is None else np.asarray(cp_xyz, dtype=np.float64)
        if X.shape != (self.n_cps, 3):
            raise ValueError(f"cp_xyz must have shape ({self.n_cps}, 3), got {X.shape}")
        return self.bary_weights @ X

    def external_loop(self) -> np.ndarray:
        """``(e,) int64`` CP indices of the external loop, in order.

        The boundary of the pyramid-base triangulation, counter-clockwise seen
        from outside (the bases on its left), starting at its lowest CP index.
        """
        loop = boundary_loops(self.pyramids)[0]
        return np.roll(loop, -int(np.argmin(loop)))


# --------------------------------------------------------------------------
# geometry of pyramids


def solid_angles(A: np.ndarray, B: np.ndarray, C: np.ndarray) -> np.ndarray:
    """Signed solid angles of triangles ``(A, B, C)`` seen from the origin.

    Van Oosterom & Strackee: ``tan(O/2) = det[a b c] / (abc + (a.b)c + (a.c)b + (b.c)a)``.

    Parameters
    ----------
    A, B, C : (k, 3) float
        Triangle corners relative to the viewpoint.

    Returns
    -------
    (k,) float64 in (-2 pi, 2 pi); positive when ``det[a b c] > 0``.
    """
    a, b, c = (np.asarray(x, dtype=np.float64) for x in (A, B, C))
    la, lb, lc = (np.linalg.norm(x, axis=-1) for x in (a, b, c))
    det = np.einsum("...i,...i->...", a, np.cross(b, c))
    den = (la * lb * lc + np.einsum("...i,...i->...", a, b) * lc
           + np.einsum("...i,...i->...", a, c) * lb + np.einsum("...i,...i->...", b, c) * la)
    return 2.0 * np.arctan2(det, den)


def _spherical_corner_angles(D: np.ndarray, T: np.ndarray) -> np.ndarray:
    """``(k, 3)`` angle of each spherical triangle ``T`` at each corner (unit directions ``D``)."""
    a, b, c = D[T[:, 0]], D[T[:, 1]], D[T[:, 2]]

    def ang(p, q, r):  # angle at p between great arcs p->q and p->r
        tq = q - p * np.einsum("ij,ij->i", p, q)[:, None]
        tr = r - p * np.einsum("ij,ij->i", p, r)[:, None]
        cosv = np.einsum("ij,ij->i", tq, tr)
        sinv = np.einsum("ij,ij->i", p, np.cross(tq, tr))
        return np.arctan2(np.abs(sinv), cosv)

    return np.stack([ang(a, b, c), ang(b, c, a), ang(c, a, b)], axis=1)


def _arcs_cross(p1, p2, q1, q2) -> bool:
    """Do great-circle arcs p1p2 and q1q2 (unit vectors, each < pi) cross?

    Arcs on one great circle (their planes through the centre the same, up to
    rounding: a symmetric template's temples and tragi lie in one plane through
    its barycenter) cross when they overlap; the side tests below would only
    read the rounding's signs there (the check failed at random under rotation
    and scale).
    """
    n1 = np.cross(p1, p2)
    n2 = np.cross(q1, q2)
    if np.linalg.norm(np.cross(n1, n2)) <= 1e-9 * np.linalg.norm(n1) * np.linalg.norm(n2):
        def ang(a, b):
            return float(np.arctan2(np.linalg.norm(np.cross(a, b)), np.dot(a, b)))

        def inside(r, a, b):  # strictly within arc ab
            return abs(ang(a, r) + ang(r, b) - ang(a, b)) < 1e-9 and ang(a, r) > 1e-9 and ang(r, b) > 1e-9

        return inside(q1, p1, p2) or inside(q2, p1, p2) or inside(p1, q1, q2) or inside(p2, q1, q2)
    s_q1, s_q2 = np.dot(n1, q1), np.dot(n1, q2)
    s_p1, s_p2 = np.dot(n2, p1), np.dot(n2, p2)
    if s_q1 * s_q2 >= 0 or s_p1 * s_p2 >= 0:
        return False
    # each arc crosses the other's great circle once, at +x or -x; an arc
    # shorter than pi has all its points on the side of its chord midpoint
    x = np.cross(n1, n2)
    return bool(np.sign(np.dot(x, p1 + p2)) == np.sign(np.dot(x, q1 + q2)) != 0)


# --------------------------------------------------------------------------
# loading


def _schema() -> dict:
    text = importlib.resources.files("facelift").joinpath("schemas", "template.schema.json").read_text()
    return json.loads(text)


def _json_path(parts) -> str:
    out = ""
    for p in parts:
        out += f"[{p}]" if isinstance(p, int) else (f".{p}" if out else str(p))
    return out or "(top level)"


def _builtin_root():
    return importlib.resources.files("facelift").joinpath("data", "templates")


def builtin_templates() -> list[str]:
    """Names of the template packs shipped with facelift (e.g. ``["makehuman"]``)."""
    root = _builtin_root()
    if not root.is_dir():
        return []
    return sorted(p.name for p in root.iterdir() if p.is_dir() and p.joinpath(_TEMPLATE_FILE).is_file())


def _resolve(name_or_path) -> Path:
    s = str(name_or_path)
    if isinstance(name_or_path, str) and s in builtin_templates():
        with importlib.resources.as_file(_builtin_root().joinpath(s, _TEMPLATE_FILE)) as p:
            return Path(p)
    p = Path(name_or_path)
    if p.is_dir():
        p = p / _TEMPLATE_FILE
    if not p.is_file():
        known = ", ".join(builtin_templates()) or "none"
        raise TemplateError(f"{name_or_path}: no such template (built-in templates: {known}; "
                            f"or give a path to a {_TEMPLATE_FILE} or its folder)")
    return p


def _read_mesh(path: Path, where: str) -> tuple[np.ndarray, np.ndarray]:
    if not path.is_file():
        raise TemplateError(f"{where}: mesh file {path.name!r} not found next to template.json")
    from facelift.io.meshes import read_ply_triangles  # (trimesh's import only when the light reader declines)

    light = read_ply_triangles(path) if path.suffix.lower() == ".ply" else None
    if light is not None:
        V, F = light
    else:
        import trimesh

        try:
            tm = trimesh.load(str(path), process=False, force="mesh")
        except Exception as e:  # trimesh raises many kinds
            raise TemplateError(f"{where}: cannot read mesh {path.name!r}: {e}") from None
        V = np.asarray(tm.vertices, dtype=np.float64)
        F = np.asarray(tm.faces, dtype=np.int64)
    if len(V) == 0 or len(F) == 0:
        raise TemplateError(f"{where}: mesh {path.name!r} is empty")
    return V, F


#: the SHA-256 of each built-in pack that passed every check of :func:`load_template` (:func:`pack_digest`):
#: a built-in pack whose files still hash to it skips the checks that cannot fail on those bytes (the JSON
#: schema, the mesh's manifold and orientation checks, the pyramids' geometry: 0.05 s of every run, issue 12);
#: the cheap checks that build the arrays still run.  ``tests/test_template.py`` checks the digest against the
#: shipped files and runs the full checks on them; after changing a pack, put its :func:`pack_digest` here.
VERIFIED_DIGESTS = {"makehuman": "0fcc8fcaaf353e17285b4a17329e8bb6b1bc7473452160d5188aa3cc8262ab0f"}


def pack_digest(path) -> str:
    """The SHA-256 (hex) of a pack's ``template.json``, the mesh it names and the schema it is checked against."""
    path = Path(path)
    h = hashlib.sha256()
    text = path.read_bytes()
    mesh = json.loads(text).get("mesh")
    for part in (text, (path.parent / str(mesh)).read_bytes(), _schema_bytes()):
        h.update(len(part).to_bytes(8, "little"))
        h.update(part)
    return h.hexdigest()


def _schema_bytes() -> bytes:
    return importlib.resources.files("facelift").joinpath("schemas", "template.schema.json").read_bytes()


def _verified(path: Path, doc: dict) -> bool:
    """Whether ``path`` (a ``template.json``, read as ``doc``) is a built-in pack whose files hash to its
    :data:`VERIFIED_DIGESTS` entry.  Only the packs inside facelift's own data folder: a digest is a record of
    checks this package ran, not something a pack can claim for itself."""
    name = path.parent.name
    want = VERIFIED_DIGESTS.get(name)
    if want is None or not isinstance(doc.get("mesh"), str):
        return False
    try:
        with importlib.resources.as_file(_builtin_root().joinpath(name, _TEMPLATE_FILE)) as own:
            if Path(own).resolve() != path.resolve():
                return False
        return pack_digest(path) == want
    except (OSError, ValueError):
        return False


def load_template(name_or_path, *, trust_verified: bool = True) -> Template:
    """Load and validate a template pack.

    Parameters
    ----------
    name_or_path : str or Path
        A built-in name (see :func:`builtin_templates`), a ``template.json`` or its folder.

    Returns
    -------
    Template
        In metres.

    Raises
    ------
    TemplateError
        One line naming the file and the field at fault, e.g.
        ``.../template.json: pyramids[3]: base CP 'foo' is not a control point``.

    Notes
    -----
    Paper III-A: the pyramids share the apex ``B = sum_i w_i CP_i`` and their
    bases are CP triangles.  A point ``P`` is in pyramid ``(CP1, CP2, CP3)``
    iff ``P - B = a (CP1 - B) + b (CP2 - B) + c (CP3 - B)`` with ``a, b, c >= 0``.
    Validation requires ``det[CP1 - B, CP2 - B, CP3 - B] > 0`` for every base
    (counter-clockwise seen from outside), a disk of bases whose boundary is
    the external CPs, spherical angles summing to ``2 pi`` around every
    internal CP, a simple external loop on the sphere of directions from
    ``B``, and ``sum(solid angle of bases) == solid angle of the external loop``.

    A built-in pack whose files are those shipped (:data:`VERIFIED_DIGESTS`) skips the schema, mesh and
    pyramid checks it is known to pass; ``trust_verified=False`` runs them anyway.
    """
    path = _resolve(name_or_path)
    where = str(path)
    try:  # strict: duplicate keys, NaN, absurd numbers or nesting are refused, as in case files
        from facelift.io.case import read_json_strict

        doc = read_json_strict(path, label=where)
    except OSError as e:
        raise TemplateError(f"{where}: cannot read: {e}") from None
    except InputError as e:
        raise TemplateError(str(e)) from None
    if not isinstance(doc, dict):
        raise TemplateError(f"{where}: top level must be a JSON object")

    # friendlier messages for the two fields users get wrong first
    ver = doc.get("facelift_template")
    if ver != FORMAT_VERSION:
        raise TemplateError(f"{where}: facelift_template: unsupported format version {ver!r} (this facelift reads {FORMAT_VERSION})")
    units = doc.get("units")
    if units not in UNITS:
        raise TemplateError(f"{where}: units: unknown unit {units!r} (expected one of {', '.join(UNITS)})")

    # a built-in pack as shipped: its schema, mesh and pyramid checks passed on these bytes
    verified = trust_verified and _verified(path, doc)
    if not verified:
        validator = jsonschema.Draft202012Validator(_schema())
        errors = sorted(validator.iter_errors(doc), key=lambda e: (len(e.absolute_path), list(map(str, e.absolute_path))))
        if errors:
            e = errors[0]
            raise TemplateError(f"{where}: {_json_path(e.absolute_path)}: {e.message}")

    scale = UNITS[units]
    V, F = _read_mesh(path.parent / doc["mesh"], f"{where}: mesh")
    n = len(V)
    V = V * scale
    try:
        mesh = Mesh(V, F) if verified else validate(Mesh(V, F), require=("nonempty", "manifold", "oriented"),
                                                    name=doc["mesh"])
    except MeshError as e:
        raise TemplateError(f"{where}: mesh: {e}") from None

    cps = doc["control_points"]
    cp_names = tuple(cps)
    cp_index = {c: i for i, c in enumerate(cp_names)}
    cp_vertex = np.array([cps[c]["vertex"] for c in cp_names], dtype=np.int64)
    cp_external = np.array([cps[c]["external"] for c in cp_names], dtype=bool)
    for c in cp_names:
        if cps[c]["vertex"] >= n:
            raise TemplateError(f"{where}: control_points.{c}.vertex: {cps[c]['vertex']} is out of range "
                                f"(mesh has {n} vertices)")
    u, cnt = np.unique(cp_vertex, return_counts=True)
    if np.any(cnt > 1):
        dup = [c for c in cp_names if cps[c]["vertex"] == int(u[cnt > 1][0])]
        raise TemplateError(f"{where}: control_points: {dup[0]!r} and {dup[1]!r} share vertex {int(u[cnt > 1][0])}")

    P = np.zeros((len(doc["pyramids"]), 3), dtype=np.int64)
    for k, base in enumerate(doc["pyramids"]):
        for j, c in enumerate(base):
            if c not in cp_index:
                raise TemplateError(f"{where}: pyramids[{k}]: base CP {c!r} is not a control point")
            P[k, j] = cp_index[c]
        if len(set(base)) != 3:
            raise TemplateError(f"{where}: pyramids[{k}]: base {base} repeats a CP")

    w = np.zeros(len(cp_names))
    for c, x in doc["barycenter"].items():
        if c not in cp_index:
            raise TemplateError(f"{where}: barycenter: {c!r} is not a control point")
        w[cp_index[c]] = float(x)
    if abs(w.sum() - 1.0) > 1e-6:
        raise TemplateError(f"{where}: barycenter: weights sum to {w.sum():.9g}, not 1 (affine combination)")

    def unit(field_name):
        v = np.asarray(doc[field_name], dtype=np.float64)
        ln = np.linalg.norm(v)
        if not np.isfinite(ln) or ln == 0:
            raise TemplateError(f"{where}: {field_name}: must be a non-zero vector")
        return v / ln

    up, front = unit("up"), unit("front")
    if abs(up @ front) > 1e-3:
        raise TemplateError(f"{where}: front: not perpendicular to up (cos = {up @ front:.3g})")

    source_mesh = source_vertex = None
    if "source" in doc:
        source_mesh = doc["source"]["mesh"]
        source_vertex = np.asarray(doc["source"]["vertex"], dtype=np.int64)
        if len(source_vertex) != n:
            raise TemplateError(f"{where}: source.vertex: has {len(source_vertex)} entries, mesh has {n} vertices")

    X = V[cp_vertex]
    if not verified:
        _check_pyramids(where, X, P, cp_external, w, cp_names, doc["pyramids"])

    return Template(name=doc["name"], mesh=mesh, cp_names=cp_names, cp_vertex=cp_vertex,
                    cp_external=cp_external, pyramids=P, bary_weights=w, up=up, front=front,
                    source_mesh=source_mesh, source_vertex=source_vertex, path=path, units=units)


def _check_pyramids(where, X, P, external, w, names, raw) -> None:
    """Geometric validation of the pyramid bases; see :func:`load_template`."""
    B = w @ X
    R = X - B
    scale = np.linalg.norm(R, axis=1)
    if np.any(scale <= 0):
        i = int(np.argmin(scale))
        raise TemplateError(f"{where}: barycenter: coincides with control point {names[i]!r}")
    D = R / scale[:, None]
    # 1. orientation seen from B
    det = np.einsum("ij,ij->i", D[P[:, 0]], np.cross(D[P[:, 1]], D[P[:, 2]]))
    tol = 1e-9
    bad = np.flatnonzero(det <= tol)
    if len(bad):
        k = int(bad[0])
        raise TemplateError(f"{where}: pyramids[{k}]: base {raw[k]} is not counter-clockwise seen from outside "
                            f"(det[CP1-B, CP2-B, CP3-B] = {det[k]:.3g} on unit directions; {len(bad)} of {len(P)} bases are not)")
    # 2. combinatorial disk
    E, cnt = edge_face_counts(P)
    if np.any(cnt > 2):
        e = E[np.argmax(cnt > 2)]
        raise TemplateError(f"{where}: pyramids: edge {names[e[0]]!r}-{names[e[1]]!r} is shared by {int(cnt.max())} bases (overlap)")
    if not is_consistently_oriented(P):
        he = np.concatenate([P[:, [0, 1]], P[:, [1, 2]], P[:, [2, 0]]])
        u, c = np.unique(he, axis=0, return_counts=True)
        e = u[np.argmax(c > 1)]
        raise TemplateError(f"{where}: pyramids: directed edge {names[e[0]]!r}->{names[e[1]]!r} appears in two bases (overlap)")
    used = np.unique(P)
    missing = np.setdiff1d(np.arange(len(names)), used)
    if len(missing):
        raise TemplateError(f"{where}: pyramids: control point {names[int(missing[0])]!r} is in no base")
    nm = non_manifold_vertices(P, len(names))
    if len(nm):
        raise TemplateError(f"{where}: pyramids: the bases around {names[int(nm[0])]!r} do not form a single fan (overlap or gap)")
    loops = boundary_loops(P)
    if len(loops) != 1:
        raise TemplateError(f"{where}: pyramids: the bases must form one disk with one outer loop, found "
                            f"{len(loops)} boundary loops (a hole or a gap)")
    chi = len(used) - len(E) + len(P)
    if chi != 1:
        raise TemplateError(f"{where}: pyramids: the bases do not form a disk (Euler characteristic {chi}, expected 1)")
    loop = loops[0]
    on_loop = np.zeros(len(names), bool)
    on_loop[loop] = True
    wrong = np.flatnonzero(on_loop != external)
    if len(wrong):
        i = int(wrong[0])
        if external[i]:
            raise TemplateError(f"{where}: control_points.{names[i]}: external CP is not on the outer loop of the pyramid bases")
        raise TemplateError(f"{where}: control_points.{names[i]}: CP on the outer loop of the pyramid bases must be external")
    # 3. no overlap / gap in directions from B
    ang = _spherical_corner_angles(D, P)
    around = np.zeros(len(names))
    np.add.at(around, P.ravel(), ang.ravel())
    inner = np.flatnonzero(~on_loop)
    off = np.abs(around[inner] - 2 * np.pi)
    if len(inner) and off.max() > 1e-6:
        i = int(inner[np.argmax(off)])
        raise TemplateError(f"{where}: pyramids: the bases around internal CP {names[i]!r} cover "
                            f"{np.degrees(around[i]):.2f} deg seen from the barycenter, not 360 (overlap or gap)")
    if np.any(around[loop] >= 2 * np.pi - 1e-9):
        i = int(loop[np.argmax(around[loop])])
        raise TemplateError(f"{where}: pyramids: the bases around external CP {names[i]!r} fold over "
                            f"({np.degrees(around[i]):.2f} deg seen from the barycenter)")
    e = len(loop)
    for a in range(e):
        for b in range(a + 2, e):
            if a == 0 and b == e - 1:
                continue
            if _arcs_cross(D[loop[a]], D[loop[(a + 1) % e]], D[loop[b]], D[loop[(b + 1) % e]]):
                raise TemplateError(f"{where}: pyramids: the external loop crosses itself seen from the barycenter "
                                    f"(edges {names[loop[a]]!r}-{names[loop[(a + 1) % e]]!r} and "
                                    f"{names[loop[b]]!r}-{names[loop[(b + 1) % e]]!r})")
    omega_bases = solid_angles(D[P[:, 0]], D[P[:, 1]], D[P[:, 2]]).sum()
    c = D[loop].sum(0)
    c = c / np.linalg.norm(c) if np.linalg.norm(c) > 1e-12 else D[loop[0]]
    nxt = np.roll(loop, -1)
    omega_loop = solid_angles(np.broadcast_to(c, (e, 3)), D[loop], D[nxt]).sum() % (4 * np.pi)
    if abs(omega_bases - omega_loop) > 1e-6 * 4 * np.pi:
        raise TemplateError(f"{where}: pyramids: the bases cover {omega_bases:.6f} sr seen from the barycenter but the "
                            f"external loop encloses {omega_loop:.6f} sr (overlap or gap)")


# --------------------------------------------------------------------------
# export and summary


def export_template(name: str, dest_dir) -> Path:
    """Copy a template pack (built-in name or path) into ``dest_dir``.

    Refuses (:class:`TemplateError`) if ``dest_dir`` exists and is not empty.
    Returns the path of the copied ``template.json``.
    """
    src = _resolve(name)
    load_template(src)  # never export a broken pack
    dest = Path(dest_dir)
    if dest.exists() and (not dest.is_dir() or any(dest.iterdir())):
        raise TemplateError(f"{dest}: destination exists and is not an empty folder; refusing to overwrite")
    dest.mkdir(parents=True, exist_ok=True)
    for f in src.parent.iterdir():
        if f.is_file():
            shutil.copy2(f, dest / f.name)
    return dest / _TEMPLATE_FILE


def template_summary(t: Template) -> dict:
    """A JSON-able description of ``t`` (for ``facelift template show``)."""
    X = t.cp_positions()
    B = t.barycenter()
    return {
        "name": t.name,
        "path": None if t.path is None else str(t.path),
        "units": t.units,
        "internal_units": "m",
        "n_vertices": t.mesh.n_vertices,
        "n_faces": t.mesh.n_faces,
        "up": t.up.tolist(),
        "front": t.front.tolist(),
        "n_control_points": t.n_cps,
        "n_external": int(t.cp_external.sum()),
        "control_points": [
            {"name": n, "vertex": int(t.cp_vertex[i]), "external": bool(t.cp_external[i]),
             "xyz": [float(x) for x in X[i]]}
            for i, n in enumerate(t.cp_names)
        ],
        "external_loop": [t.cp_names[i] for i in t.external_loop()],
        "pyramids": [[t.cp_names[i] for i in p] for p in t.pyramids],
        "barycenter": {
            "weights": {t.cp_names[i]: float(t.bary_weights[i]) for i in np.flatnonzero(t.bary_weights)},
            "xyz": [float(x) for x in B],
        },
        "source_mesh": t.source_mesh,
    }
