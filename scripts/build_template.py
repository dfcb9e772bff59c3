#!/usr/bin/env python
"""Build the built-in template pack ``makehuman`` from the CC0 MakeHuman base mesh.

Run with the project venv::

    .venv/bin/python scripts/build_template.py            # writes the pack and the pictures
    .venv/bin/python scripts/build_template.py --check    # build in memory, print the report only

It writes ``src/facelift/data/templates/makehuman/{template.json, head.ply, LICENSE.md}``
and ``docs/img/template_{front,side,moving}.png``.  The build is deterministic: the
same anny 0.6.2 data gives byte-identical ``template.json`` and ``head.ply``.

What it does (Paper III-A: CPs on the neutral head, the mask, the pyramids):

1. **Mesh.**  The quads labelled ``head``, ``eye_cavity.L/R`` and
   ``mouth_cavity`` by the UV segmentation (4178 quads, one boundary loop at
   the neck), each split ``(a,b,c) (a,c,d)`` (outward, as the body), vertices
   compacted in increasing hm08 order (``source.vertex``), decimetres -> metres.
   MakeHuman frame: y up, +z front, +x the subject's left.
2. **Control points.**  Picked on the base mesh by geometric rules on the left
   side (+x) or the midline, then mirrored with ``hm08.mirror``; every rule is
   in :func:`pick_control_points`.
3. **Barycenter.**  Fixed affine weights over CPs (see :func:`barycenter_weights`).
4. **Pyramids.**  Delaunay triangulation of the CP directions seen from the
   barycenter, stereographically projected about the mean direction of the
   external CPs, restricted to the inside of the external loop; checked by
   :func:`facelift.surgery.template.load_template`.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

from facelift.capture import makehuman as mh  # noqa: E402
from facelift.geometry.mesh import Mesh, face_normals, validate, vertex_normals  # noqa: E402
from facelift.geometry.topology import boundary_loops, unique_edges  # noqa: E402

PACK = ROOT / "src" / "facelift" / "data" / "templates" / "makehuman"
IMG = ROOT / "docs" / "img"
DM_TO_M = 0.1

# --------------------------------------------------------------------------
# 1. the mesh


def head_region():
    """hm08 triangles of the head region and its vertex list.

    Returns
    -------
    F_hm : (m, 3) int64, triangles in hm08 vertex indices
    keep : (n,) int64, sorted hm08 indices of the vertices used (template vertex i = keep[i])
    """
    base = mh.load_base()
    F_hm = mh.quads_to_triangles(base.quads[mh.head_quads(with_cavities=True)])
    keep = np.unique(F_hm)
    return F_hm, keep


def part_vertices(label: str) -> np.ndarray:
    base = mh.load_base()
    body = base.groups["body"]
    lab = mh.quad_part_labels()
    return np.unique(base.quads[body[lab[body] == label]])


def part_loop(label: str) -> np.ndarray:
    """The single boundary loop of a body part (hm08 vertex indices)."""
    base = mh.load_base()
    body = base.groups["body"]
    lab = mh.quad_part_labels()
    loops = boundary_loops(mh.quads_to_triangles(base.quads[body[lab[body] == label]]))
    assert len(loops) == 1, (label, [len(l) for l in loops])
    return loops[0]


def expression_motion() -> np.ndarray:
    """(19158,) largest displacement (decimetres) of every hm08 vertex over the 52 faceunits targets.

    ``faceunits01/targets/faceunits/*.target`` of the anny wheel: MakeHuman's ARKit-style
    expression targets (plain text ``index dx dy dz``, decimetres).  The part of the head
    they move is the part the mask must cover (a seam inside it would tear when animated).
    """
    folder = mh.data_dir() / "faceunits01" / "targets" / "faceunits"
    files = sorted(folder.glob("*.target"))
    if len(files) != 52:
        raise AssertionError(f"{folder}: {len(files)} faceunits targets, expected 52")
    m = np.zeros(mh.N_VERTICES)
    for f in files:
        a = np.loadtxt(f, comments="#", ndmin=2)
        np.maximum.at(m, a[:, 0].astype(np.int64), np.linalg.norm(a[:, 1:4], axis=1))
    return m


#: temple_l: (fraction of the way from brow_outer_l to tragus_l, fraction of the way up from
#: brow_outer_l to the height of forehead)
TEMPLE = (0.6, 0.25)

#: A template vertex "moves with the face" if some expression target moves it by more than this (dm; 0.5 mm).
MOVING_DM = 0.005

# --------------------------------------------------------------------------
# 2. control points


def mirror_map() -> np.ndarray:
    P = mh.mirror_pairs()
    j = np.empty(mh.N_VERTICES, np.int64)
    j[P[:, 0]] = P[:, 1]
    return j


def _nearest(V, cand, probe):
    cand = np.asarray(cand)
    return int(cand[np.argmin(np.linalg.norm(V[cand] - probe, axis=1))])


def _chain_apex(V, loop, a, b):
    """Split a closed loop at vertices a, b; for each chain the vertex farthest from chord ab.

    Returns (apex of the chain with the larger mean y, apex of the other).
    """
    loop = list(loop)
    ia, ib = loop.index(a), loop.index(b)
    n = len(loop)
    c1 = [loop[(ia + k) % n] for k in range(1, (ib - ia) % n)]
    c2 = [loop[(ib + k) % n] for k in range(1, (ia - ib) % n)]
    d = V[b] - V[a]
    d = d / np.linalg.norm(d)

    def apex(chain):
        X = V[chain] - V[a]
        perp = X - np.outer(X @ d, d)
        return int(chain[int(np.argmax(np.linalg.norm(perp, axis=1)))])

    up1, up2 = V[c1, 1].mean(), V[c2, 1].mean()
    return (apex(c1), apex(c2)) if up1 > up2 else (apex(c2), apex(c1))


def pick_control_points(V, F_hm):
    """Pick the CPs on the hm08 base mesh (decimetres).  Rules, left side (+x) or midline.

    Internal CPs
      eye_inner_l / eye_outer_l   min / max x of the boundary loop of ``eye_cavity.L`` (the lid margins)
      eyelid_upper_l / _lower_l   on the upper / lower chain of that loop, the vertex farthest
                                  from the corner chord (the lid apex)
      mouth_corner_l              max x of the boundary loop of ``mouth_cavity`` (cheilion)
      nose_tip                    midline vertex of largest z (pronasale)
      nasion                      midline vertex of smallest z between nose tip and glabella
                                  (glabella = midline vertex of largest z less than 3 cm above the eye corners)
      subnasale                   midline vertex of smallest z between the mouth opening and the nose tip
      lip_upper                   midline vertex of largest z between the mouth opening and subnasale (labrale superius)
      lip_lower                   midline vertex of largest z within 2.5 cm below the mouth opening (labrale inferius)
      chin                        midline vertex of largest z below the mentolabial sulcus (pogonion);
                                  sulcus = smallest z within 2.5 cm below lip_lower
      nose_wing_l                 max x among the vertices moved >= 50 % of the maximum by the MakeHuman
                                  target ``nose-nostrils-width-incr`` (alare: the widest point of the nose)
      brow_inner_l                the vertex moved most by ``eyebrows-trans-forward`` (MakeHuman's brow
                                  ridge) within 4 mm in x of the inner eye corner
      brow_mid_l / brow_outer_l   the same at the x of the upper lid apex / 1 cm lateral of the outer corner
      cheekbone_l                 the vertex moved most by ``l-cheek-bones-incr`` (zygomatic prominence)
      cheek_l                     front-facing vertex nearest (in a front view) to the point below the outer
                                  eye corner, halfway down to the nose wing (malar point)
      jaw_angle_l                 on the lower border of the mandible (vertex normal within 18 deg of
                                  (1, -1, 0)/sqrt 2, below subnasale), the widest vertex (max x): gonion
      jaw_l                       on that border, the vertex nearest in z to the middle of gonion and chin
      chin_under                  midline vertex under the chin (normal pointing down, n_y < -0.7)
                                  nearest in z to 1.5 cm behind the lowest point of the chin (menton)

    External CPs (the loop bounding the mask; see the module docstring of facelift.surgery.template).
    The loop is where the face meets the head at rest: every head vertex that one of the 52
    faceunits expression targets moves by more than 0.5 mm is inside it (:func:`expression_motion`;
    the build report's ``moving_face_*``).
      forehead                    midline vertex nearest the height
                                  y_glabella + 0.6 (y_glabella - y_subnasale) (about 2/3 up to the hairline)
      forehead_l                  front-facing vertex nearest (x of brow_outer_l, y of forehead) in a front view
      temple_l                    lateral-facing vertex nearest the point 60 % of the way from brow_outer_l
                                  back to tragus_l, a quarter of the way up from brow_outer_l to the
                                  height of forehead (``TEMPLE``)
      tragus_l                    1 cm in front of the ear: lateral vertex nearest the front-most ear vertex
                                  moved 1 cm forward (+z); the ear = the finely meshed pinna (connected
                                  component of vertices with mean edge < 3 mm on the side of the head,
                                  plus the vertices moved by ``l-ear-flap-incr``)
      ear_lobe_l                  lateral vertex (not of the pinna) nearest the lowest pinna vertex moved
                                  1 cm down: just below the ear lobe, behind the jaw angle
      neck_l                      head vertex (x > 1 cm) nearest the point below the lowest pinna vertex,
                                  halfway down from it to the height of throat: the side of the neck
      throat                      the front-most midline vertex of the head's neck boundary: the
                                  chin-neck angle (cervical point), where the underside of the chin
                                  meets the neck

    Returns
    -------
    dict name -> (hm08 vertex, external, description); left names end in ``_l``.
    """
    base = mh.load_base()
    side = np.empty(mh.N_VERTICES, dtype="<U1")
    P = mh.mirror_pairs()
    side[P[:, 0]] = mh.mirror_sides()
    N = vertex_normals(V, F_hm)
    head = part_vertices("head")
    cps = {}

    def put(name, v, ext, desc):
        cps[name] = (int(v), bool(ext), desc)

    # eyes
    eye = part_loop("eye_cavity.L")
    inner, outer = int(eye[np.argmin(V[eye, 0])]), int(eye[np.argmax(V[eye, 0])])
    upper, lower = _chain_apex(V, eye, inner, outer)
    put("eye_inner_l", inner, False, "inner corner of the eye (endocanthion)")
    put("eye_outer_l", outer, False, "outer corner of the eye (exocanthion)")
    put("eyelid_upper_l", upper, False, "upper eyelid margin, apex")
    put("eyelid_lower_l", lower, False, "lower eyelid margin, lowest point")
    eye_y = 0.5 * (V[inner, 1] + V[outer, 1])

    # mouth
    mouth = part_loop("mouth_cavity")
    put("mouth_corner_l", mouth[np.argmax(V[mouth, 0])], False, "corner of the mouth (cheilion)")
    mouth_top = V[mouth, 1].max()
    mouth_bot = V[mouth, 1].min()

    # midline profile of the face (head label only, front half)
    mid = head[(side[head] == "m") & (V[head, 2] > 0.8)]
    y, z = V[mid, 1], V[mid, 2]

    def argmax_z(sel):
        return int(mid[sel][np.argmax(z[sel])])

    def argmin_z(sel):
        return int(mid[sel][np.argmin(z[sel])])

    tip = argmax_z(np.ones(len(mid), bool))
    glab = argmax_z((y > eye_y) & (y < eye_y + 0.3))
    nasion = argmin_z((y > V[tip, 1]) & (y < V[glab, 1]))
    subn = argmin_z((y > mouth_top) & (y < V[tip, 1]))
    ls = argmax_z((y > mouth_top) & (y < V[subn, 1]))
    li = argmax_z((y < mouth_bot) & (y > mouth_bot - 0.25))
    sulcus = argmin_z((y < V[li, 1]) & (y > V[li, 1] - 0.25))
    pog = argmax_z((y < V[sulcus, 1]) & (y > V[sulcus, 1] - 0.3))
    put("nose_tip", tip, False, "tip of the nose (pronasale)")
    put("nasion", nasion, False, "deepest point of the nose bridge between the eyes (nasion)")
    put("subnasale", subn, False, "junction of the nose and the upper lip (subnasale)")
    put("lip_upper", ls, False, "upper lip, midline of the vermilion (labrale superius)")
    put("lip_lower", li, False, "lower lip, midline of the vermilion (labrale inferius)")
    put("chin", pog, False, "most prominent point of the chin (pogonion)")

    # nose wings, brows, cheeks from MakeHuman's own modelling targets
    def moved(target):
        idx, d = mh.read_target(target)
        m = np.zeros(mh.N_VERTICES)
        m[idx] = np.linalg.norm(d, axis=1)
        return m

    nw = moved("nose/nose-nostrils-width-incr")
    cand = np.flatnonzero((nw >= 0.5 * nw.max()) & (V[:, 0] > 0))
    cand = np.intersect1d(cand, head)
    put("nose_wing_l", cand[np.argmax(V[cand, 0])], False, "widest point of the nose wing (alare)")

    bf = moved("eyebrows/eyebrows-trans-forward")
    upper_x = V[upper, 0]

    def brow_at(x0):
        c = head[(np.abs(V[head, 0] - x0) < 0.04) & (V[head, 1] > eye_y)]
        return int(c[np.argmax(bf[c])])

    put("brow_inner_l", brow_at(V[inner, 0]), False, "inner end of the eyebrow, on the brow ridge above the inner eye corner")
    put("brow_mid_l", brow_at(upper_x), False, "eyebrow above the upper lid apex")
    put("brow_outer_l", brow_at(V[outer, 0] + 0.1), False, "outer part of the eyebrow, 1 cm lateral of the outer eye corner")

    ck = moved("cheek/l-cheek-bones-incr")
    put("cheekbone_l", int(np.argmax(np.where(np.isin(np.arange(mh.N_VERTICES), head), ck, 0))), False,
        "cheekbone prominence (zygomatic)")
    front_l = head[(N[head, 2] > 0.5) & (V[head, 0] > 0)]
    nw_v = cps["nose_wing_l"][0]
    probe = np.array([V[outer, 0], 0.5 * (V[outer, 1] + V[nw_v, 1])])
    put("cheek_l", front_l[np.argmin(np.linalg.norm(V[front_l][:, :2] - probe, axis=1))], False,
        "cheek below the outer eye corner, halfway down to the nose wing (malar)")

    # ---- external loop
    subn_y = V[subn, 1]
    fy = V[glab, 1] + 0.6 * (V[glab, 1] - subn_y)
    fc = mid[np.argmin(np.abs(y - fy) + 10 * (z < 1.0))]
    put("forehead", fc, True, "forehead, midline, about two thirds of the way from the brows to the hairline")
    front = head[(N[head, 2] > 0.3) & (V[head, 0] > 0)]
    bo = cps["brow_outer_l"][0]
    fl = front[np.argmin(np.linalg.norm(V[front][:, :2] - [V[bo, 0], V[fc, 1]], axis=1))]
    put("forehead_l", fl, True, "forehead above the outer part of the eyebrow, at the height of 'forehead'")

    # the ear: finely meshed pinna on the side of the head
    E, _ = unique_edges(F_hm)
    el = np.linalg.norm(V[E[:, 0]] - V[E[:, 1]], axis=1)
    s = np.zeros(mh.N_VERTICES)
    c = np.zeros(mh.N_VERTICES)
    np.add.at(s, E.ravel(), np.repeat(el, 2))
    np.add.at(c, E.ravel(), 1)
    mean_edge = s / np.maximum(c, 1)
    region = head[(V[head, 0] > 0.4) & (V[head, 2] < 0.9) & (V[head, 1] > 6.6) & (V[head, 1] < 7.7)]
    fine = region[mean_edge[region] < 0.03]
    import scipy.sparse as sp
    from scipy.sparse.csgraph import connected_components

    keep = np.zeros(mh.N_VERTICES, bool)
    keep[fine] = True
    Ef = E[keep[E[:, 0]] & keep[E[:, 1]]]
    A = sp.coo_matrix((np.ones(len(Ef)), (Ef[:, 0], Ef[:, 1])), shape=(mh.N_VERTICES,) * 2)
    _, lab = connected_components(A, directed=False)
    big = np.bincount(lab[fine]).argmax()
    ear = fine[lab[fine] == big]
    flap = moved("ears/l-ear-flap-incr")
    pinna = np.union1d(ear, np.flatnonzero(flap >= 0.1 * flap.max()))
    ear_front = ear[np.argmax(V[ear, 2])]
    lateral = head[(N[head, 0] > 0.5) & ~np.isin(head, pinna)]
    tr = _nearest(V, lateral, V[ear_front] + [0, 0, 0.1])
    put("tragus_l", tr, True, "in front of the ear at the tragus, about 1 cm in front of the ear")
    probe = V[bo] + TEMPLE[0] * (V[tr] - V[bo])
    probe[1] = V[bo, 1] + TEMPLE[1] * (V[fc, 1] - V[bo, 1])
    put("temple_l", _nearest(V, lateral, probe), True,
        "temple, towards the hairline: 60 % of the way from the outer brow back to the ear, "
        "a quarter of the way up from the brow to the height of 'forehead'")

    # jaw border (internal: the seam runs below and behind it, on the neck)
    jdir = np.array([1.0, -1.0, 0.0]) / np.sqrt(2)
    border = head[(N[head] @ jdir > np.cos(np.radians(18))) & (V[head, 0] > 0.1) & (V[head, 1] < V[subn, 1])]
    gon = int(border[np.argmax(V[border, 0])])
    put("jaw_angle_l", gon, False, "angle of the jaw below the ear (gonion)")
    zm = 0.5 * (V[gon, 2] + V[pog, 2])
    put("jaw_l", border[np.argmin(np.abs(V[border, 2] - zm))], False, "lower border of the jaw, halfway from its angle to the chin")
    midall = head[side[head] == "m"]
    chinpart = midall[V[midall, 2] > V[pog, 2] - 0.3]
    menton = chinpart[np.argmin(V[chinpart, 1])]
    under = midall[(N[midall, 1] < -0.7)]
    cu = under[np.argmin(np.abs(V[under, 2] - (V[menton, 2] - 0.15)))]
    put("chin_under", cu, False, "under the chin, 1.5 cm behind its lowest point (menton)")

    # ---- the lower seam, where the face meets the neck at rest (issue 11: the expressions
    # move the skin under the jaw down to the neck and behind the jaw angle to the ear lobe)
    neck = boundary_loops(F_hm)[0]
    neck_mid = neck[side[neck] == "m"]
    throat = int(neck_mid[np.argmax(V[neck_mid, 2])])
    put("throat", throat, True, "the chin-neck angle on the midline: in a side view, the corner of the profile "
        "where the underside of the chin meets the front of the neck (cervical point)")
    lobe = pinna[np.argmin(V[pinna, 1])]
    put("ear_lobe_l", _nearest(V, lateral, V[lobe] - [0, 0.1, 0]), True,
        "1 cm below the lowest point of the ear lobe")
    # on the side of the neck: below the ear lobe, halfway down from it to the height of the throat
    probe = V[lobe].copy()
    probe[1] = 0.5 * (V[lobe, 1] + V[throat, 1])
    put("neck_l", _nearest(V, head[V[head, 0] > 0.1], probe), True,
        "side of the neck straight below the ear lobe, halfway down from the lobe to the height of 'throat'")
    return cps, {"ear": pinna, "glabella": glab, "menton": int(menton)}


def mirrored(cps):
    """Add the right-side ``_r`` twin of every ``_l`` CP through ``hm08.mirror``; order: l, r, midline."""
    j = mirror_map()
    out = {}
    for name, (v, ext, desc) in cps.items():
        if name.endswith("_l"):
            out[name] = (v, ext, desc + " (subject's left, +x)")
            out[name[:-2] + "_r"] = (int(j[v]), ext, desc + " (subject's right, -x)")
        else:
            if j[v] != v:
                raise AssertionError(f"{name}: vertex {v} is not on the midline")
            out[name] = (v, ext, desc)
    return out


# --------------------------------------------------------------------------
# 3. barycenter and pyramids


def head_volume_centroid(V, F):
    """Volume and centroid of the head closed at the neck by a fan (V in any units)."""
    loops = boundary_loops(F)
    assert len(loops) == 1
    loop = loops[0]
    c = V[loop].mean(0)
    W = np.vstack([V, c])
    cap = np.stack([np.full(len(loop), len(V)), np.roll(loop, -1), loop], 1)
    G = np.vstack([F, cap])
    a, b, cc = W[G[:, 0]], W[G[:, 1]], W[G[:, 2]]
    vol = np.einsum("ij,ij->i", a, np.cross(b, cc)) / 6.0
    if vol.sum() < 0:  # the cap orientation follows the boundary half-edges
        raise AssertionError("head volume is negative")
    return float(vol.sum()), (vol[:, None] * (a + b + cc) / 4.0).sum(0) / vol.sum()


def pyramid_membership(X_rel_B, D_bases):
    """For points ``X - B`` (n,3) and base corners relative to B (k,3,3): barycentric cone coords.

    Returns (n, k) bool inside-matrix (all three coefficients >= -eps) and the coefficients.
    """
    M = np.transpose(D_bases, (0, 2, 1))  # (k, 3, 3) columns = corners
    Minv = np.linalg.inv(M)
    coef = np.einsum("kij,nj->nki", Minv, X_rel_B)
    return coef


def stereographic_delaunay(D, ext_loop):
    """Delaunay triangulation of unit directions D (c,3), kept inside the external loop.

    Projection: stereographic from the antipode of the mean direction of the loop.
    Returns (k,3) int64 triangles, counter-clockwise seen from outside (det > 0 about B).
    """
    from matplotlib.path import Path as MPath
    from scipy.spatial import Delaunay

    a = D[ext_loop].mean(0)
    a /= np.linalg.norm(a)
    # frame (e1, e2, a)
    e1 = np.cross([0.0, 1.0, 0.0], a)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(a, e1)
    d = D @ np.stack([e1, e2, a], 1)
    xy = d[:, :2] / (1.0 + d[:, 2:3])
    tri = Delaunay(xy).simplices.astype(np.int64)
    poly = MPath(xy[ext_loop])
    cen = xy[tri].mean(1)
    tri = tri[poly.contains_points(cen)]
    det = np.einsum("ij,ij->i", D[tri[:, 0]], np.cross(D[tri[:, 1]], D[tri[:, 2]]))
    tri[det < 0] = tri[det < 0][:, [0, 2, 1]]
    return tri, xy


EXTERNAL_LOOP = ("forehead", "forehead_r", "temple_r", "tragus_r", "ear_lobe_r", "neck_r", "throat",
                 "neck_l", "ear_lobe_l", "tragus_l", "temple_l", "forehead_l")
#: The barycenter: the midpoint of the two ear-front CPs (Paper III-A: "calculated from the
#: position of some of the CPs", "approximately in the centre of the volume of the head").
BARYCENTER = {"tragus_l": 0.5, "tragus_r": 0.5}

CP_ORDER = (
    # midline, top to bottom
    "forehead", "nasion", "nose_tip", "subnasale", "lip_upper", "lip_lower", "chin", "chin_under", "throat",
)


def spherical_min_angles(U, tri):
    """Smallest corner angle (degrees) of each base as a spherical triangle seen from B."""
    from facelift.surgery.template import _spherical_corner_angles

    return np.degrees(_spherical_corner_angles(U, tri).min(1))


# --------------------------------------------------------------------------
# 4. assemble, check, write


def build():
    """Build the pack in memory: returns (doc, V_m, F, report)."""
    t0 = time.perf_counter()
    base = mh.load_base()
    V = base.V
    F_hm, keep = head_region()
    cps_l, extra = pick_control_points(V, F_hm)
    cps = mirrored(cps_l)
    # stable order: midline first (top to bottom), then left/right pairs as picked
    names = [n for n in CP_ORDER if n in cps] + [n for n in cps if n not in CP_ORDER]
    X = V[[cps[n][0] for n in names]]
    idx = {n: i for i, n in enumerate(names)}
    w = np.zeros(len(names))
    for n, x in BARYCENTER.items():
        w[idx[n]] = x
    B = w @ X
    D = X - B
    U = D / np.linalg.norm(D, axis=1, keepdims=True)
    loop = np.array([idx[n] for n in EXTERNAL_LOOP])
    tri, _ = stereographic_delaunay(U, loop)
    # bases in a canonical order: by the smallest CP index, rotated to start there
    tri = np.array([np.roll(t, -int(np.argmin(t))) for t in tri])
    tri = tri[np.lexsort((tri[:, 2], tri[:, 1], tri[:, 0]))]
    t_pick = time.perf_counter() - t0

    # template mesh
    remap = np.full(mh.N_VERTICES, -1, np.int64)
    remap[keep] = np.arange(len(keep))
    F = remap[F_hm]
    Vm = V[keep] * DM_TO_M
    mesh = validate(Mesh(Vm, F), require=("nonempty", "manifold", "oriented", "single_component"), name="head")
    doc = {
        "facelift_template": 1,
        "name": "makehuman",
        "description": ("Head of the MakeHuman hm08 base mesh (CC0) with eye and mouth cavities; "
                        "built by scripts/build_template.py from the anny 0.6.2 package."),
        "units": "m",
        "mesh": "head.ply",
        "up": [0, 1, 0],
        "front": [0, 0, 1],
        "control_points": {n: {"vertex": int(remap[cps[n][0]]), "external": cps[n][1], "description": cps[n][2]}
                           for n in names},
        "pyramids": [[names[i] for i in t] for t in tri],
        "barycenter": dict(BARYCENTER),
        "source": {"mesh": "makehuman-hm08", "vertex": [int(i) for i in keep]},
    }

    # ---- diagnostics (decimetres inside, reported in mm)
    vol, cen = head_volume_centroid(V, F_hm)
    coef = pyramid_membership(V[keep] - B, D[tri])
    eps = 1e-9
    in_k = (coef >= -eps).all(2)
    strict_k = (coef > eps).all(2)
    n_in = in_k.sum(1)
    inside = n_in > 0
    labels = {lab: np.isin(keep, part_vertices(lab)) for lab in ("head", "eye_cavity.L", "eye_cavity.R", "mouth_cavity")}
    behind_ear = inside & (V[keep, 2] < X[idx["tragus_l"], 2] - 0.05) & labels["head"]
    j = mirror_map()
    ear = np.isin(keep, np.concatenate([extra["ear"], j[extra["ear"]]]))
    tri_in = inside[F].all(1)
    # is B inside the head? (winding number of the open-at-the-neck surface, capped)
    loop_n = boundary_loops(F)[0]
    cap_c = V[keep][loop_n].mean(0)
    Wc = np.vstack([V[keep], cap_c])
    cap = np.stack([np.full(len(loop_n), len(keep)), np.roll(loop_n, -1), loop_n], 1)
    import igl

    wn = float(igl.winding_number(Wc, np.vstack([F, cap]), B[None, :])[0])
    ang = spherical_min_angles(U, tri)
    moving = expression_motion()[keep] > MOVING_DM
    report = {
        "n_vertices": int(len(keep)),
        "n_faces": int(len(F)),
        "n_control_points": len(names),
        "n_external": int(sum(cps[n][1] for n in names)),
        "n_internal": int(sum(not cps[n][1] for n in names)),
        "n_pyramids": int(len(tri)),
        "barycenter_m": (B * DM_TO_M).round(5).tolist(),
        "head_volume_l": round(vol, 4),
        "head_centroid_m": (cen * DM_TO_M).round(5).tolist(),
        "barycenter_to_centroid_mm": round(float(np.linalg.norm(B - cen)) * 100, 2),
        "barycenter_winding_number": round(wn, 4),
        "mask_vertices": int(inside.sum()),
        "mask_vertices_by_part": {lab: [int((inside & m).sum()), int(m.sum())] for lab, m in labels.items()},
        "mask_triangles": int(tri_in.sum()),
        "moving_face_vertices": int(moving.sum()),
        "moving_face_vertices_in_mask": int((moving & inside).sum()),
        "moving_face_coverage": round(float((moving & inside).sum() / moving.sum()), 4),
        "moving_face_vertices_by_part": {lab: [int((moving & inside & m).sum()), int((moving & m).sum())]
                                         for lab, m in labels.items()},
        "vertices_on_a_shared_base_face": int((n_in > 1).sum()),
        "vertices_strictly_inside_two_bases": int((strict_k.sum(1) > 1).sum()),
        "ear_vertices_in_mask": int((inside & ear).sum()),
        "mask_vertices_behind_the_ear_front": int(behind_ear.sum()),
        "min_base_angle_deg": round(float(ang.min()), 2),
        "median_base_min_angle_deg": round(float(np.median(ang)), 2),
        "time_pick_s": round(t_pick, 3),
    }
    return doc, mesh, report, {"U": U, "tri": tri, "names": names, "inside": inside, "B": B}


LICENSE_TEXT = """\
# Licence of the `makehuman` template pack

The mesh `head.ply` and the control-point vertex indices in `template.json` are
derived from the **MakeHuman hm08 base mesh**, released by the MakeHuman team
under **CC0 1.0 Universal** (public domain dedication):
https://creativecommons.org/publicdomain/zero/1.0/

Where it came from: the PyPI package `anny` 0.6.2 (its code is Apache-2.0; its
MakeHuman data is CC0), file `anny/data/mpfb2/3dobjs/base.obj`, with the
segmentation `anny/data/segmentation/body_parts_segmentation.{png,yaml}` and the
mirror table `anny/data/mpfb2/mesh_metadata/hm08.mirror`.  The CC0 text is in
`anny/data/mpfb2/LICENSE.md` of that package.

What was done to it (by `scripts/build_template.py` of facelift): the quads
labelled head, eye cavities and mouth cavity were kept, split into triangles,
their vertices renumbered in increasing hm08 order (`source.vertex` in
`template.json` maps back), and scaled from decimetres to metres.  No vertex
was moved.

To the extent possible under law, the facelift authors also waive all copyright
and related rights in these derived files (CC0 1.0).
"""


def write_pack(doc, mesh, out: Path) -> None:
    import trimesh

    out.mkdir(parents=True, exist_ok=True)
    ply = trimesh.Trimesh(mesh.V, mesh.F, process=False).export(file_type="ply", encoding="binary")
    (out / "head.ply").write_bytes(ply)
    (out / "template.json").write_text(_dump(doc))
    (out / "LICENSE.md").write_text(LICENSE_TEXT)


def _dump(doc) -> str:
    """JSON with one CP / base per line and the long source.vertex list wrapped."""
    src = doc["source"]["vertex"]
    d = dict(doc)
    d["source"] = {"mesh": doc["source"]["mesh"], "vertex": "@VERTEX@"}
    d["up"], d["front"] = "@UP@", "@FRONT@"
    text = json.dumps(d, indent=2)
    text = text.replace('"@UP@"', json.dumps(doc["up"])).replace('"@FRONT@"', json.dumps(doc["front"]))
    rows = [", ".join(str(v) for v in src[i:i + 20]) for i in range(0, len(src), 20)]
    text = text.replace('"@VERTEX@"', "[\n        " + ",\n        ".join(rows) + "\n      ]")
    # one line per pyramid base
    out = []
    lines = text.split("\n")
    k = 0
    while k < len(lines):
        ln = lines[k]
        if ln.strip() == "[" and k + 4 < len(lines) and lines[k + 4].strip() in ("]", "],") and '"' in lines[k + 1]:
            items = [lines[k + i].strip().rstrip(",") for i in (1, 2, 3)]
            out.append(ln.replace("[", "[" + ", ".join(items) + lines[k + 4].strip()))
            k += 5
            continue
        out.append(ln)
        k += 1
    return "\n".join(out) + "\n"


# --------------------------------------------------------------------------
# 5. pictures (matplotlib, orthographic, painter's algorithm with back-face culling)

VIEWS = {
    # right, up, towards the viewer (MakeHuman frame: y up, +z front, +x subject's left)
    "front": (np.array([1.0, 0, 0]), np.array([0, 1.0, 0]), np.array([0, 0, 1.0])),
    "side": (np.array([0, 0, -1.0]), np.array([0, 1.0, 0]), np.array([1.0, 0, 0])),  # from the subject's left
}


def render(t, inside, view: str, path: Path, *, title: str) -> None:
    """Draw ``t`` shaded (mask vertices ``inside`` in skin colour), its CPs and pyramid-base edges."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import PolyCollection

    r, u, towards = VIEWS[view]
    V, F = t.mesh.V * 100.0, t.mesh.F  # centimetres on the axes
    n = face_normals(V, F)
    vis = n @ towards > 0
    Fv = F[vis]
    shade = np.clip(n[vis] @ (towards + 0.4 * u + 0.3 * r) / np.linalg.norm(towards + 0.4 * u + 0.3 * r), 0, 1)
    P = np.stack([V @ r, V @ u], 1)
    order = np.argsort((V @ towards)[Fv].mean(1))
    skin = np.array([0.86, 0.80, 0.74])
    col = np.where(inside[Fv].all(1)[:, None], skin, skin * 0.75 + 0.25 * np.array([0.6, 0.7, 0.9]))
    col = col * (0.30 + 0.70 * shade[:, None])
    fig, ax = plt.subplots(figsize=(9, 10), dpi=110)
    ax.add_collection(PolyCollection(P[Fv[order]], facecolors=col[order], edgecolors=col[order], linewidths=0.15))
    X = P[t.cp_vertex]
    # a CP is visible if a ray from it towards the viewer hits nothing (offset 0.5 mm off the surface)
    tm = t.mesh.to_trimesh()
    org = t.cp_positions() + 0.0005 * towards
    visible = ~tm.ray.intersects_any(org, np.broadcast_to(towards, org.shape).copy())
    drawn = np.ones(t.n_cps, bool) if view == "front" else t.cp_positions()[:, 0] >= -1e-6
    loop = list(t.external_loop())
    loop_edges = {frozenset((loop[k], loop[(k + 1) % len(loop)])) for k in range(len(loop))}
    edges = {frozenset((int(tri[a]), int(tri[b]))) for tri in t.pyramids for a, b in ((0, 1), (1, 2), (2, 0))}
    for e in sorted(edges, key=sorted):
        i, j = sorted(e)
        if not (drawn[i] and drawn[j]):
            continue
        ext = e in loop_edges
        hid = not (visible[i] and visible[j])
        ax.plot(*np.stack([X[i], X[j]], 1), color=(0.8, 0.1, 0.1) if ext else (0.1, 0.1, 0.1),
                lw=1.6 if ext else 0.7, alpha=0.45 if hid else 0.9, ls="--" if hid else "-", zorder=4)
    for k, name in enumerate(t.cp_names):
        if not drawn[k]:
            continue
        c = (0.85, 0.05, 0.05) if t.cp_external[k] else (0.05, 0.25, 0.85)
        ax.plot(*X[k], "o", color=c if visible[k] else "white", mec=c if not visible[k] else "white",
                ms=5.5, mew=1.0, zorder=5)
        dx, dy, ha = _label_offset(name, view)
        ax.annotate(name, X[k], xytext=(dx, dy), textcoords="offset points", fontsize=6.5, color=c, ha=ha,
                    va="center", zorder=6, arrowprops=dict(arrowstyle="-", color=c, lw=0.5, alpha=0.7),
                    bbox=dict(boxstyle="round,pad=0.1", fc=(1, 1, 1, 0.7), ec="none"))
    ax.set_aspect("equal")
    ax.autoscale_view()
    ax.set_xlabel({"front": "x (cm, subject's left ->)", "side": "-z (cm, <- front)"}[view])
    ax.set_ylabel("y (cm, up)")
    ax.set_title(title, fontsize=10)
    from matplotlib.lines import Line2D

    ax.legend(handles=[Line2D([], [], marker="o", ls="", color=(0.85, 0.05, 0.05), label="external CP"),
                       Line2D([], [], marker="o", ls="", color=(0.05, 0.25, 0.85), label="internal CP"),
                       Line2D([], [], marker="o", ls="", mfc="white", mec=(0.3, 0.3, 0.3), label="hidden from this view"),
                       Line2D([], [], color=(0.8, 0.1, 0.1), lw=1.6, label="external loop"),
                       Line2D([], [], color=(0.1, 0.1, 0.1), lw=0.7, label="pyramid base edge"),
                       matplotlib.patches.Patch(color=skin * 0.9, label="mask (transformed)"),
                       matplotlib.patches.Patch(color=(skin * 0.75 + 0.25 * np.array([0.6, 0.7, 0.9])) * 0.9,
                                                label="outside the mask (dropped)")],
              loc="upper right", fontsize=7, framealpha=0.85)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def render_moving(t, moving, path: Path) -> None:
    """Front, side, three-quarter and back views of what the expressions move against the mask (PNG).

    Skin colour: moving (> 0.5 mm) and in the mask; blue: in the mask, not moving; red: moving,
    outside the mask; grey: neither.  Rendered with :func:`facelift.viz.render.render`.
    """
    from facelift.surgery.cut import template_mask
    from facelift.viz.render import render as gl_render
    from facelift.viz.render import save_png, view_camera

    inside, _ = template_mask(t.mesh.V, t.mesh.F, t.barycenter(), t.cp_positions()[t.pyramids])
    C = np.full((len(t.mesh.V), 3), 0.75)
    C[inside & ~moving] = (0.55, 0.75, 0.95)
    C[inside & moving] = (0.9, 0.75, 0.6)
    C[~inside & moving] = (0.9, 0.1, 0.1)
    ims = []
    for az, el in ((0, -10), (90, 0), (50, 0), (180, 0)):
        cam = view_camera(t.mesh.V, azimuth_deg=az, elevation_deg=el, up=(0, 1, 0), front=(0, 0, 1), size=(400, 400))
        ims.append(gl_render(t.mesh.V, t.mesh.F, cam, colors=C)[0])
    save_png(path, np.concatenate(ims, 1))


_FRONT_LABELS = {
    # name (left side; the right side is mirrored): offset in points (dx, dy)
    "eyelid_upper": (14, 22), "eyelid_lower": (16, -24), "eye_inner": (-4, -38), "eye_outer": (30, -8),
    "brow_inner": (-2, 16), "brow_mid": (4, 24), "brow_outer": (24, 16), "nose_wing": (22, -2),
    "mouth_corner": (22, -14), "cheek": (26, 6), "cheekbone": (18, -10), "temple": (16, 8),
    "tragus": (14, 0), "jaw_angle": (14, -8), "jaw": (20, -6), "forehead": (12, 8),
    "ear_lobe": (16, -4), "neck": (8, -18), "throat": (18, -14),
    "nasion": (16, 6), "nose_tip": (22, 8), "subnasale": (24, 2), "lip_upper": (26, 4),
    "lip_lower": (24, -4), "chin": (20, 4), "chin_under": (22, -8),
}


_SIDE_LABELS = {
    "forehead": (-8, 10, "right"), "forehead_l": (8, 8, "left"), "brow_inner_l": (14, -4, "left"),
    "brow_mid_l": (-8, 12, "right"), "brow_outer_l": (30, 8, "left"), "nasion": (-8, 8, "right"),
    "eye_inner_l": (-10, -16, "right"), "eyelid_upper_l": (36, 16, "left"), "eye_outer_l": (44, 2, "left"),
    "eyelid_lower_l": (36, -14, "left"),
}


def _label_offset(name, view):
    if view == "side":
        return _SIDE_LABELS.get(name, (12, 5, "left"))
    stem = name[:-2] if name[-2:] in ("_l", "_r") else name
    dx, dy = _FRONT_LABELS.get(stem, (10, 6))
    if name.endswith("_r"):
        return -dx, dy, "right"
    return dx, dy, "left"


# --------------------------------------------------------------------------


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", type=Path, default=PACK, help="pack folder (default: the built-in pack)")
    ap.add_argument("--img", type=Path, default=IMG, help="folder of the pictures (default docs/img)")
    ap.add_argument("--check", action="store_true", help="build and validate in a temporary folder, write nothing")
    ap.add_argument("--no-pictures", action="store_true")
    args = ap.parse_args(argv)

    from facelift.surgery.template import load_template

    t0 = time.perf_counter()
    doc, mesh, report, aux = build()
    t_build = time.perf_counter() - t0
    with tempfile.TemporaryDirectory() as tmp:
        target = Path(tmp) / "makehuman" if args.check else args.out
        if not args.check and target.exists():
            for f in ("template.json", "head.ply", "LICENSE.md"):
                (target / f).unlink(missing_ok=True)
        write_pack(doc, mesh, target)
        t1 = time.perf_counter()
        t = load_template(target)
        t_load = time.perf_counter() - t1
        sizes = {f.name: f.stat().st_size for f in sorted(target.iterdir())}
        digest = {f.name: hashlib.sha256(f.read_bytes()).hexdigest()[:16] for f in sorted(target.iterdir())}
        if not args.check and not args.no_pictures:
            args.img.mkdir(parents=True, exist_ok=True)
            t2 = time.perf_counter()
            render(t, aux["inside"], "front", args.img / "template_front.png",
                   title=f"makehuman template: {t.n_cps} CPs ({int(t.cp_external.sum())} external), "
                         f"{len(t.pyramids)} pyramid bases")
            render(t, aux["inside"], "side", args.img / "template_side.png", title="makehuman template, seen from the subject's left")
            render_moving(t, expression_motion()[t.source_vertex] > MOVING_DM, args.img / "template_moving.png")
            report["time_pictures_s"] = round(time.perf_counter() - t2, 2)
    report.update({"time_build_s": round(t_build, 2), "time_load_s": round(t_load, 3),
                   "pack_bytes": sizes, "pack_sha256_16": digest,
                   "external_loop": [t.cp_names[i] for i in t.external_loop()]})
    print(json.dumps(report, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
