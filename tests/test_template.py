"""Tests of template packs (facelift.surgery.template) and of the built-in ``makehuman`` pack."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
import trimesh

from facelift.capture import makehuman as mh
from facelift.errors import TemplateError
from facelift.geometry.mesh import validate
from facelift.geometry.topology import boundary_loops, is_consistently_oriented
from facelift.surgery.template import (
    Template,
    _arcs_cross,
    builtin_templates,
    export_template,
    load_template,
    solid_angles,
    template_summary,
)

# --------------------------------------------------------------------------
# helpers


@pytest.fixture(scope="module")
def mk():
    return load_template("makehuman")


def copy_pack(tmp_path, edit=None):
    """Copy the built-in pack to tmp_path/pack, apply ``edit(doc)`` to template.json."""
    src = load_template("makehuman").path.parent
    dst = tmp_path / "pack"
    shutil.copytree(src, dst)
    if edit is not None:
        doc = json.loads((dst / "template.json").read_text())
        edit(doc)
        (dst / "template.json").write_text(json.dumps(doc))
    return dst


def sphere_pack(tmp_path, *, ring=6, laps=1, drop=None, extra=None, bary=None, flip=None, units="m", scale=1.0):
    """A small synthetic pack on an icosphere: a fan of ``ring`` bases around the north CP.

    The external ring CPs sit at polar angles 50..70 deg; the barycenter is the sphere centre
    (B = 2 mean(ring) - north is not exact on an icosphere, so the weights are explicit).
    """
    ico = trimesh.creation.icosphere(subdivisions=3)
    V = np.asarray(ico.vertices)
    F = np.asarray(ico.faces)
    dirs = V / np.linalg.norm(V, axis=1, keepdims=True)

    def nearest(d):
        d = np.asarray(d, float)
        return int(np.argmax(dirs @ (d / np.linalg.norm(d))))

    n_ring = ring * laps
    cps = {"north": {"vertex": nearest([0, 0, 1]), "external": False}}
    names = []
    for k in range(n_ring):
        az = 2 * np.pi * k / ring
        pol = np.radians(50 + 20 * (k // ring))
        name = f"r{k}"
        names.append(name)
        cps[name] = {"vertex": nearest([np.sin(pol) * np.cos(az), np.sin(pol) * np.sin(az), np.cos(pol)]),
                     "external": True}
    pyr = [["north", names[k], names[(k + 1) % n_ring]] for k in range(n_ring)]
    if flip is not None:
        a, b, c = pyr[flip]
        pyr[flip] = [a, c, b]
    if drop is not None:
        pyr = [p for i, p in enumerate(pyr) if i not in drop]
    if extra is not None:
        pyr = pyr + extra
    # barycenter near the centre: north + opposite ring points, affine
    if bary is None:
        bary = {"north": -1.0, names[0]: 1.0, names[ring // 2]: 1.0}
    doc = {
        "facelift_template": 1, "name": "sphere", "units": units, "mesh": "m.ply",
        "up": [0, 0, 1], "front": [1, 0, 0], "control_points": cps, "pyramids": pyr, "barycenter": bary,
    }
    d = tmp_path / "sphere"
    d.mkdir(exist_ok=True)
    trimesh.Trimesh(V * scale, F, process=False).export(d / "m.ply")
    (d / "template.json").write_text(json.dumps(doc))
    return d


# --------------------------------------------------------------------------
# the built-in pack


def test_builtin_listed_and_loads(mk):
    assert "makehuman" in builtin_templates()
    assert isinstance(mk, Template)
    assert mk.name == "makehuman"
    assert mk.mesh.n_vertices == 4200 and mk.mesh.n_faces == 8356
    assert mk.n_cps >= 28
    assert mk.cp_external.sum() >= 8
    assert mk.pyramids.dtype == np.int64 and mk.pyramids.shape[1] == 3
    assert mk.bary_weights.sum() == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_allclose(mk.up, [0, 1, 0])
    np.testing.assert_allclose(mk.front, [0, 0, 1])
    assert mk.source_mesh == "makehuman-hm08"
    assert mk.source_vertex.shape == (4200,)
    assert not mk.cp_vertex.flags.writeable


def test_builtin_mesh_in_metres_and_matches_makehuman(mk):
    V = mk.mesh.V
    height = V[:, 1].max() - V[:, 1].min()
    assert 0.2 < height < 0.3  # head + upper neck, metres
    base = mh.load_base().V
    np.testing.assert_allclose(V, base[mk.source_vertex] * 0.1, atol=1e-6)  # float32 PLY
    assert np.all(np.diff(mk.source_vertex) > 0)
    validate(mk.mesh, require=("nonempty", "manifold", "oriented", "single_component", "no_degenerate"))
    loops = boundary_loops(mk.mesh.F)
    assert [len(l) for l in loops] == [42]  # the neck only: cavities are closed pockets


def test_builtin_outward_orientation(mk):
    V, F = mk.mesh.V, mk.mesh.F
    loop = boundary_loops(F)[0]
    c = V[loop].mean(0)
    W = np.vstack([V, c])
    cap = np.stack([np.full(len(loop), len(V)), np.roll(loop, -1), loop], 1)
    G = np.vstack([F, cap])
    assert is_consistently_oriented(G)
    vol = np.einsum("ij,ij->i", W[G[:, 0]], np.cross(W[G[:, 1]], W[G[:, 2]])).sum() / 6
    assert 0.003 < vol < 0.0045  # m^3: a 3.6 litre head


def test_builtin_cps_mirror_symmetric(mk):
    X = mk.cp_positions()
    for i, n in enumerate(mk.cp_names):
        if n.endswith("_l"):
            j = mk.cp_index(n[:-2] + "_r")
            np.testing.assert_allclose(X[j], X[i] * [-1, 1, 1], atol=1e-6)
            assert X[i, 0] > 0  # _l is the subject's left, +x
            assert mk.cp_external[i] == mk.cp_external[j]
        elif not n.endswith("_r"):
            assert abs(X[i, 0]) < 1e-6, n


def test_builtin_required_features(mk):
    for n in ("eye_inner_l", "eye_outer_r", "eyelid_upper_l", "eyelid_lower_r", "mouth_corner_l",
              "lip_upper", "lip_lower", "nose_tip", "subnasale", "nose_wing_l", "nasion", "chin",
              "brow_inner_l", "brow_outer_r", "tragus_l", "forehead", "chin_under"):
        mk.cp_index(n)
    X = mk.cp_positions()
    x = {n: X[mk.cp_index(n)] for n in mk.cp_names}
    # anatomical order, metres (y up, +z front)
    assert x["nose_tip"][2] == max(p[2] for p in X)
    assert x["forehead"][1] > x["brow_mid_l"][1] > x["eyelid_upper_l"][1] > x["eyelid_lower_l"][1]
    assert x["nasion"][1] > x["nose_tip"][1] > x["subnasale"][1] > x["lip_upper"][1] > x["lip_lower"][1]
    assert x["lip_lower"][1] > x["chin"][1] > x["chin_under"][1]
    assert x["eye_outer_l"][0] > x["eye_inner_l"][0] > 0
    # the ear-front CPs are in front of the ear and behind the eyes
    assert x["tragus_l"][2] < x["eye_outer_l"][2] - 0.04


def test_builtin_external_loop(mk):
    loop = mk.external_loop()
    names = [mk.cp_names[i] for i in loop]
    assert set(loop.tolist()) == set(np.flatnonzero(mk.cp_external).tolist())
    assert names[0] == mk.cp_names[int(loop.min())]
    # counter-clockwise seen from the front: from the forehead towards the subject's right (-x)
    X = mk.cp_positions()
    k = names.index("forehead")
    assert X[loop[(k + 1) % len(loop)], 0] < 0
    # and positive signed solid angle seen from the barycenter
    B = mk.barycenter()
    D = X[loop] - B
    c = D.sum(0)
    om = solid_angles(np.broadcast_to(c, D.shape), D, np.roll(D, -1, axis=0)).sum()
    assert 0 < om < 4 * np.pi


def test_builtin_barycenter_inside_and_mask(mk):
    import igl

    B = mk.barycenter()
    V, F = mk.mesh.V, mk.mesh.F
    loop = boundary_loops(F)[0]
    W = np.vstack([V, V[loop].mean(0)])
    cap = np.stack([np.full(len(loop), len(V)), np.roll(loop, -1), loop], 1)
    wn = igl.winding_number(W, np.vstack([F, cap]), B[None])[0]
    assert wn == pytest.approx(1.0, abs=1e-3)
    # barycenter() with explicit CPs is the affine combination
    X = mk.cp_positions() + [0.01, 0.02, 0.03]
    np.testing.assert_allclose(mk.barycenter(X), B + [0.01, 0.02, 0.03], atol=1e-12)
    # mask: the vertices inside some pyramid (cone coordinates >= 0)
    D0 = mk.cp_positions() - B
    M = np.linalg.inv(np.transpose(D0[mk.pyramids], (0, 2, 1)))
    coef = np.einsum("kij,nj->nki", M, V - B)
    inside = (coef >= -1e-9).all(2).any(1)
    assert 2500 < inside.sum() < 3300
    assert not inside[V[:, 2] < 0.0].any()  # nothing behind z = 0 (back of the skull)
    assert not inside[(np.abs(V[:, 0]) > 0.079)].any()  # ear rims are the widest points


def test_builtin_mask_covers_the_moving_face(mk):
    """Every head-surface vertex that an expression target (faceunits) moves by > 0.5 mm is in the mask.

    The seam must lie where the face meets the head at rest: a seam inside a
    moving region tears when the face is animated, and the body it is sewn to
    there is the visual hull.  Of the inner pockets, only the throat end of the
    mouth cavity (which the pipeline caps) may be left out.
    """
    from facelift.surgery.cut import template_mask

    folder = mh.data_dir() / "faceunits01" / "targets" / "faceunits"
    files = sorted(folder.glob("*.target"))
    assert len(files) == 52
    moved = np.zeros(mh.N_VERTICES)
    for f in files:
        a = np.loadtxt(f, comments="#", ndmin=2)
        np.maximum.at(moved, a[:, 0].astype(np.int64), np.linalg.norm(a[:, 1:4], axis=1) * 0.1)  # dm -> m
    moving = moved[mk.source_vertex] > 0.0005
    inside, _ = template_mask(mk.mesh.V, mk.mesh.F, mk.barycenter(), mk.cp_positions()[mk.pyramids])
    surface = np.isin(mk.source_vertex, np.unique(mh.load_base().quads[mh.head_quads(with_cavities=False)]))
    assert moving.sum() > 2500
    assert (moving & surface & ~inside).sum() == 0
    assert (moving & inside).sum() >= 0.98 * moving.sum()


def test_cp_index_unknown(mk):
    with pytest.raises(TemplateError, match="no control point 'nope'"):
        mk.cp_index("nope")


def test_summary_json(mk):
    s = template_summary(mk)
    text = json.dumps(s)
    back = json.loads(text)
    assert back["name"] == "makehuman"
    assert back["n_vertices"] == 4200
    assert len(back["control_points"]) == mk.n_cps
    assert back["control_points"][0]["name"] == mk.cp_names[0]
    assert len(back["pyramids"]) == len(mk.pyramids)
    assert sum(back["barycenter"]["weights"].values()) == pytest.approx(1.0)


def test_export(tmp_path, mk):
    p = export_template("makehuman", tmp_path / "out")
    assert p.name == "template.json"
    t = load_template(tmp_path / "out")
    np.testing.assert_array_equal(t.cp_vertex, mk.cp_vertex)
    with pytest.raises(TemplateError, match="not an empty folder"):
        export_template("makehuman", tmp_path / "out")
    (tmp_path / "empty").mkdir()
    export_template("makehuman", tmp_path / "empty")


def test_load_by_folder_and_file(tmp_path, mk):
    d = copy_pack(tmp_path)
    a = load_template(d)
    b = load_template(d / "template.json")
    np.testing.assert_array_equal(a.pyramids, b.pyramids)
    np.testing.assert_array_equal(a.pyramids, mk.pyramids)


def test_unknown_template_name():
    with pytest.raises(TemplateError, match="no such template"):
        load_template("no-such-template")


# --------------------------------------------------------------------------
# malformed packs: one TemplateError each, naming file and field


def _expect(path, fragment):
    with pytest.raises(TemplateError) as ei:
        load_template(path)
    msg = str(ei.value)
    assert fragment in msg, msg
    assert "template.json" in msg
    assert "\n" not in msg
    return msg


def test_bad_version(tmp_path):
    d = copy_pack(tmp_path, lambda doc: doc.update(facelift_template=2))
    _expect(d, "facelift_template: unsupported format version 2")


def test_unknown_unit(tmp_path):
    d = copy_pack(tmp_path, lambda doc: doc.update(units="inch"))
    _expect(d, "units: unknown unit 'inch'")


def test_not_json(tmp_path):
    d = copy_pack(tmp_path)
    (d / "template.json").write_text("{ nope")
    _expect(d, "template.json:1:3: invalid JSON")


def test_duplicate_key_in_template_is_refused(tmp_path):
    """Template files are read as strictly as case files: a key given twice is an error, not "the last wins"."""
    d = copy_pack(tmp_path)
    text = (d / "template.json").read_text()
    (d / "template.json").write_text(text.replace("{", '{"units": "m", ', 1))
    _expect(d, "units: the key appears twice")


def test_schema_missing_field(tmp_path):
    d = copy_pack(tmp_path, lambda doc: doc.pop("pyramids"))
    _expect(d, "'pyramids' is a required property")


def test_schema_wrong_type(tmp_path):
    def edit(doc):
        doc["control_points"]["nose_tip"]["external"] = "yes"

    _expect(copy_pack(tmp_path, edit), "control_points.nose_tip.external")


def test_vertex_out_of_range(tmp_path):
    def edit(doc):
        doc["control_points"]["nose_tip"]["vertex"] = 99999

    _expect(copy_pack(tmp_path, edit), "control_points.nose_tip.vertex: 99999 is out of range")


def test_unknown_cp_in_pyramid(tmp_path):
    def edit(doc):
        doc["pyramids"][3][1] = "foo"

    _expect(copy_pack(tmp_path, edit), "pyramids[3]: base CP 'foo' is not a control point")


def test_weights_not_summing_to_one(tmp_path):
    def edit(doc):
        doc["barycenter"] = {"tragus_l": 0.5, "tragus_r": 0.6}

    _expect(copy_pack(tmp_path, edit), "barycenter: weights sum to 1.1")


def test_unknown_cp_in_barycenter(tmp_path):
    def edit(doc):
        doc["barycenter"] = {"tragus_l": 0.5, "bogus": 0.5}

    _expect(copy_pack(tmp_path, edit), "barycenter: 'bogus' is not a control point")


def test_flipped_base(tmp_path):
    def edit(doc):
        a, b, c = doc["pyramids"][5]
        doc["pyramids"][5] = [a, c, b]

    msg = _expect(copy_pack(tmp_path, edit), "pyramids[5]: base")
    assert "not counter-clockwise seen from outside" in msg


def test_duplicate_base_overlaps(tmp_path):
    def edit(doc):
        a, b, c = doc["pyramids"][2]
        doc["pyramids"].append([b, c, a])

    _expect(copy_pack(tmp_path, edit), "overlap")


def test_missing_base_is_a_hole(tmp_path, mk):
    # remove a base none of whose edges is on the external loop: a hole inside the tiling
    loop = mk.external_loop()
    ext = set(loop.tolist())
    k = next(i for i, p in enumerate(mk.pyramids) if not (set(p.tolist()) & ext))

    def edit(doc):
        del doc["pyramids"][k]

    _expect(copy_pack(tmp_path, edit), "2 boundary loops (a hole or a gap)")


def test_missing_boundary_base_exposes_internal_cp(tmp_path, mk):
    loop = mk.external_loop()
    ext = set(loop.tolist())
    k = next(i for i, p in enumerate(mk.pyramids) if len(set(p.tolist()) & ext) == 2)

    def edit(doc):
        del doc["pyramids"][k]

    _expect(copy_pack(tmp_path, edit), "must be external")


def test_external_flag_wrong(tmp_path):
    def edit(doc):
        doc["control_points"]["nose_tip"]["external"] = True

    _expect(copy_pack(tmp_path, edit), "control_points.nose_tip: external CP is not on the outer loop")


def test_missing_mesh_file(tmp_path):
    d = copy_pack(tmp_path)
    (d / "head.ply").unlink()
    _expect(d, "mesh file 'head.ply' not found")


def test_source_vertex_length(tmp_path):
    def edit(doc):
        doc["source"]["vertex"] = doc["source"]["vertex"][:-1]

    _expect(copy_pack(tmp_path, edit), "source.vertex: has 4199 entries")


def test_shared_vertex(tmp_path):
    def edit(doc):
        doc["control_points"]["chin"]["vertex"] = doc["control_points"]["nose_tip"]["vertex"]

    _expect(copy_pack(tmp_path, edit), "share vertex")


# --------------------------------------------------------------------------
# geometric checks on a synthetic sphere pack


def test_sphere_pack_valid_and_units(tmp_path):
    t = load_template(sphere_pack(tmp_path))
    assert t.n_cps == 7 and len(t.pyramids) == 6
    assert np.linalg.norm(t.barycenter()) < 0.6  # inside the unit sphere, below the ring
    loop = t.external_loop()
    assert [t.cp_names[i] for i in loop] == [f"r{k}" for k in range(6)]
    d2 = tmp_path / "mm"
    d2.mkdir()
    t2 = load_template(sphere_pack(d2, units="mm", scale=1000.0))
    np.testing.assert_allclose(t2.mesh.V, t.mesh.V, atol=1e-6)


def test_sphere_flipped_base(tmp_path):
    _expect(sphere_pack(tmp_path, flip=2), "pyramids[2]: base ['north', 'r3', 'r2'] is not counter-clockwise")


def test_sphere_double_cover(tmp_path):
    # 12 external CPs winding twice around the north CP: every base is positive and the
    # bases form a disk, but they cover every direction twice
    msg = _expect(sphere_pack(tmp_path, laps=2), "pyramids:")
    assert "720.00 deg" in msg or "crosses itself" in msg


def test_sphere_gap(tmp_path):
    _expect(sphere_pack(tmp_path, drop={0}), "CP on the outer loop of the pyramid bases must be external")


def test_sphere_overlapping_extra_base(tmp_path):
    _expect(sphere_pack(tmp_path, extra=[["r0", "r2", "r4"]]), "pyramids")


def test_sphere_barycenter_outside_cone(tmp_path):
    # barycenter far above the CPs: every base is seen from behind
    _expect(sphere_pack(tmp_path, bary={"north": 3.0, "r0": -1.0, "r3": -1.0}), "not counter-clockwise")


# --------------------------------------------------------------------------
# geometry helpers


def test_solid_angles_known_answers():
    e = np.eye(3)
    om = solid_angles(e[[0]], e[[1]], e[[2]])
    assert om[0] == pytest.approx(np.pi / 2)
    assert solid_angles(e[[0]], e[[2]], e[[1]])[0] == pytest.approx(-np.pi / 2)
    # the 8 octants of the sphere, all outward: total 4 pi
    s = np.array([[i, j, k] for i in (1, -1) for j in (1, -1) for k in (1, -1)], float)
    A, B, C = s * [1, 0, 0], s * [0, 1, 0], s * [0, 0, 1]
    det = np.einsum("ij,ij->i", A, np.cross(B, C))
    B2 = np.where(det[:, None] > 0, B, C)
    C2 = np.where(det[:, None] > 0, C, B)
    assert solid_angles(A, B2, C2).sum() == pytest.approx(4 * np.pi)


def test_arcs_cross():
    n = lambda v: np.asarray(v, float) / np.linalg.norm(v)  # noqa: E731
    assert _arcs_cross(n([1, -0.2, 1]), n([1, 0.2, 1]), n([1, 0, 0.8]), n([1, 0, 1.2]))
    assert not _arcs_cross(n([1, -0.2, 1]), n([1, 0.2, 1]), n([1, 0, 1.3]), n([1, 0, 1.6]))
    # antipodal candidate: the great circles meet, the arcs do not
    assert not _arcs_cross(n([1, -0.2, 1]), n([1, 0.2, 1]), n([-1, 0, -0.8]), n([-1, 0, -1.2]))


def test_builtin_pyramids_mirror_symmetric(mk):
    def sw(n):
        return n[:-2] + {"_l": "_r", "_r": "_l"}[n[-2:]] if n[-2:] in ("_l", "_r") else n

    def canon(tri):
        k = int(np.argmin(tri))
        return tuple(np.roll(tri, -k).tolist())

    bases = {canon(np.array(p)) for p in mk.pyramids}
    for p in mk.pyramids:
        a, b, c = (mk.cp_index(sw(mk.cp_names[i])) for i in p)
        assert canon(np.array([a, c, b])) in bases  # mirroring reverses the orientation


def test_builtin_bases_well_shaped(mk):
    from facelift.surgery.template import _spherical_corner_angles

    B = mk.barycenter()
    D = mk.cp_positions() - B
    U = D / np.linalg.norm(D, axis=1, keepdims=True)
    ang = np.degrees(_spherical_corner_angles(U, mk.pyramids))
    assert ang.min() > 9.0
    np.testing.assert_allclose(ang.sum(1), 180.0, atol=40.0)  # small spherical excess


# --------------------------------------------------------------------------
# properties

from hypothesis import example, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402


def _rotation(q):
    q = np.asarray(q, float)
    q = q / np.linalg.norm(q)
    w, x, y, z = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


quats = st.lists(st.floats(-1, 1), min_size=4, max_size=4).filter(lambda q: np.linalg.norm(q) > 0.1)


@settings(max_examples=25, deadline=None)
@given(q=quats, s=st.floats(0.01, 100.0), t=st.lists(st.floats(-10, 10), min_size=3, max_size=3))
@example(q=[0.0622565269583355, 0.0, -1.0, -0.0622565269583355], s=64.44159101014021, t=[0.0, 0.0, 0.0])
def test_pyramid_checks_invariant_under_similarity(mk, q, s, t):
    from facelift.surgery.template import _check_pyramids

    X = s * mk.cp_positions() @ _rotation(q).T + np.asarray(t)
    raw = [[mk.cp_names[i] for i in p] for p in mk.pyramids]
    _check_pyramids("t.json", X, mk.pyramids, mk.cp_external, mk.bary_weights, mk.cp_names, raw)
    # a mirror image reverses every base
    with pytest.raises(TemplateError, match="not counter-clockwise"):
        _check_pyramids("t.json", X * [-1, 1, 1], mk.pyramids, mk.cp_external, mk.bary_weights, mk.cp_names, raw)


@settings(max_examples=25, deadline=None)
@given(p=st.lists(st.floats(-0.5, 0.5), min_size=3, max_size=3))
def test_solid_angles_of_closed_surface(p):
    ico = trimesh.creation.icosphere(subdivisions=1)
    V = np.asarray(ico.vertices) - np.asarray(p)
    F = np.asarray(ico.faces)
    assert solid_angles(V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]).sum() == pytest.approx(4 * np.pi, abs=1e-9)
    # seen from outside, a closed surface subtends nothing
    W = V + [3.0, 0, 0]
    assert solid_angles(W[F[:, 0]], W[F[:, 1]], W[F[:, 2]]).sum() == pytest.approx(0.0, abs=1e-9)


def test_mesh_not_oriented(tmp_path):
    d = copy_pack(tmp_path)
    m = trimesh.load(d / "head.ply", process=False)
    F = np.asarray(m.faces).copy()
    F[10] = F[10, [0, 2, 1]]
    trimesh.Trimesh(np.asarray(m.vertices), F, process=False).export(d / "head.ply")
    _expect(d, "mesh: head.ply: faces are not consistently oriented")


def test_arcs_on_one_great_circle_cross_only_where_they_overlap():
    """The template's temples and tragi lie in one plane through its barycenter: their arcs share a great circle,
    where the side tests only read rounding (the loop check failed at random under rotation and scale)."""
    from facelift.surgery.template import _arcs_cross

    def u(deg):
        a = np.radians(deg)
        return np.array([np.cos(a), np.sin(a), 0.0])

    assert not _arcs_cross(u(10), u(60), u(190), u(240))  # opposite sides of the circle
    assert _arcs_cross(u(10), u(60), u(40), u(90))  # overlapping
    assert not _arcs_cross(u(10), u(60), u(60), u(90))  # sharing an end only
    assert _arcs_cross(np.array([1.0, 0, 0]), np.array([0, 1.0, 0]),
                       np.array([0.6, 0.6, -0.5]) / np.linalg.norm([0.6, 0.6, -0.5]),
                       np.array([0.6, 0.6, 0.5]) / np.linalg.norm([0.6, 0.6, 0.5]))  # a plain crossing
