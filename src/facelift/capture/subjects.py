"""Synthetic people: the MakeHuman base body with macro and local face targets.

A *subject* is described by a small JSON-able parameter dict::

    {
      "facelift_subject": 1,
      "macros": {"gender": 0.3, "age": 0.6, "muscle": 0.5, "weight": 0.45,
                 "height": 0.55, "proportions": 0.7, "cupsize": 0.5, "firmness": 0.5,
                 "african": 0.2, "asian": 0.3, "caucasian": 0.5},
      "modifiers": {"nose/nose-hump-decr|incr": 0.4, "eyes/r-eye-bag-decr|incr": -0.2,
                    "head/head-oval": 0.3}
    }

``macros`` are MakeHuman's macro sliders in ``[0, 1]`` (missing ones take the
MakeHuman default 0.5; the three race values are normalised to sum 1).
``modifiers`` are MakeHuman local modifiers named as in a ``.mhm`` file,
``group/negative|positive`` with a value in ``[-1, 1]`` (a negative value
applies the negative target with weight ``-value``) or ``group/target`` with a
value in ``[0, 1]``; the groups are the face parts nose, chin, mouth, eyes,
cheek, ears, forehead, head and eyebrows, with the modifiers of MakeHuman's
``targets/target.json``.

Macro combination (MakeHuman ``macrodetails/macro.json``)
---------------------------------------------------------
Each macro variable ``x`` in ``[0, 1]`` is split into interpolation weights of
its named anchors (piecewise-linear "hat" functions)::

    gender       female 0, male 1
    age          baby 0, child 0.1875, young 0.5, old 1
    muscle       minmuscle 0, averagemuscle 0.5, maxmuscle 1       (weight, cupsize, firmness alike)
    height       minheight 0, (none) 0.5, maxheight 1
    proportions  uncommonproportions 0, (none) 0.5, idealproportions 1
    race         african, asian, caucasian: the values divided by their sum

The anchors are the part bounds of ``macro.json`` (which pads them by 0.01 for
its open-interval tests) snapped to these values.  Every file of a
combination of ``macro.json`` (``racegenderage``, ``genderagemuscleweight``,
``...proportions``, ``...height``, ``...cupsizefirmness``) is applied with
the product of its factors' weights, e.g.
``w(universal-female-young-averagemuscle-minweight) = w_female w_young w_averagemuscle w_minweight``.
Combinations for which MakeHuman ships no file (proportions of babies,
breasts of males, the average cup with average firmness) contribute nothing.

Everything here is in the data's own frame and units (decimetres, y up, +z
front) except :func:`subject_body`, which returns metres.
"""

from __future__ import annotations

import functools
import json
import math
from pathlib import Path

import numpy as np

from facelift.capture import makehuman as mh
from facelift.errors import InputError
from facelift.io.case import read_json_strict
from facelift.geometry.mesh import Mesh

__all__ = [
    "FORMAT",
    "MACROS",
    "RACES",
    "FACE_GROUPS",
    "modifier_table",
    "macro_target_weights",
    "target_weights",
    "default_params",
    "random_params",
    "validate_params",
    "load_params",
    "save_params",
    "subject_vertices",
    "subject_body",
    "face_vertices",
    "face_displacement",
    "head_bumps",
    "hooded_lids",
    "LID_FLAVOURS",
]

FORMAT = 1
#: Macro sliders (all in [0, 1], default 0.5) other than the race values.
MACROS = ("gender", "age", "muscle", "weight", "height", "proportions", "cupsize", "firmness")
RACES = ("african", "asian", "caucasian")
FACE_GROUPS = ("nose", "chin", "mouth", "eyes", "cheek", "ears", "forehead", "head", "eyebrows")

# anchor values of the macro parts (macro.json bounds are these, padded for open intervals)
_ANCHORS = np.array([0.0, 0.1875, 0.5, 1.0])

# macro.json combination -> (folder, file prefix); MakeHuman's file naming
_COMBINATION_FILES = {
    "racegenderage": ("macrodetails", ""),
    "genderagemuscleweight": ("macrodetails", "universal-"),
    "genderagemuscleweightproportions": ("macrodetails/proportions", ""),
    "genderagemuscleweightheight": ("macrodetails/height", ""),
    "genderagemuscleweightcupsizefirmness": ("breast", ""),
}


# --------------------------------------------------------------------------
# MakeHuman tables


@functools.lru_cache(maxsize=1)
def _macro_config() -> tuple[dict, dict]:
    path = mh.targets_dir() / "macrodetails" / "macro.json"
    try:
        cfg = json.loads(path.read_text())
        macro = cfg["macrotargets"]
        comb = cfg["combinations"]
    except (OSError, ValueError, KeyError) as e:
        raise InputError(f"{path}: cannot read the MakeHuman macro configuration ({e})") from e
    parts = {}
    for var, spec in macro.items():
        anchors: dict[str, float] = {}
        for p in spec["parts"]:
            lo = float(_ANCHORS[np.argmin(np.abs(_ANCHORS - p["lowest"]))])
            hi = float(_ANCHORS[np.argmin(np.abs(_ANCHORS - p["highest"]))])
            anchors.setdefault(p["low"], lo)
            anchors.setdefault(p["high"], hi)
        parts[var] = sorted(anchors.items(), key=lambda kv: kv[1])
    return parts, comb


def _hat_weights(anchors: list[tuple[str, float]], x: float) -> dict[str, float]:
    """Piecewise-linear interpolation weights of named anchors at ``x`` (``''`` = no target)."""
    names = [a[0] for a in anchors]
    pos = np.array([a[1] for a in anchors])
    x = float(np.clip(x, pos[0], pos[-1]))
    w = {}
    k = int(np.clip(np.searchsorted(pos, x, side="right") - 1, 0, len(pos) - 2))
    t = (x - pos[k]) / (pos[k + 1] - pos[k])
    for name, val in ((names[k], 1.0 - t), (names[k + 1], t)):
        if name and val > 0:
            w[name] = w.get(name, 0.0) + val
    return w


def macro_target_weights(macros: dict) -> dict[str, float]:
    """MakeHuman macro files and their weights for the given macro values.

    Parameters
    ----------
    macros : dict
        Macro values (see :data:`MACROS`, :data:`RACES`); missing ones are 0.5
        (races 1/3 each).

    Returns
    -------
    dict[str, float]
        Target path relative to :func:`facelift.capture.makehuman.targets_dir` (without
        ``.target.gz``) -> weight, only files that exist and have a weight > 0.

    Notes
    -----
    ``w(file) = prod_k w_k(x_k)`` over the factors of its combination, ``w_k``
    the hat-function weight of the anchor named in the file (module docstring).
    """
    parts, comb = _macro_config()
    m = {k: 0.5 for k in MACROS}
    m.update({k: float(v) for k, v in macros.items() if k in MACROS})
    race = np.array([float(macros.get(r, 1.0 / 3.0)) for r in RACES])
    if race.sum() <= 0:
        race = np.ones(3)
    race = race / race.sum()
    factor_w = {var: _hat_weights(parts[var], m[var]) for var in parts}
    factor_w["race"] = {r: float(w) for r, w in zip(RACES, race) if w > 0}
    tdir = mh.targets_dir()
    out: dict[str, float] = {}
    for cname, factors in comb.items():
        if cname not in _COMBINATION_FILES:
            raise InputError(f"macro.json: unknown combination {cname!r}")
        folder, prefix = _COMBINATION_FILES[cname]
        combos = [((), 1.0)]
        for fac in factors:
            combos = [(names + (n,), w * fw) for names, w in combos for n, fw in factor_w[fac].items()]
        for names, w in combos:
            if w <= 0:
                continue
            rel = f"{folder}/{prefix}{'-'.join(names)}"
            if (tdir / (rel + ".target.gz")).is_file():
                out[rel] = out.get(rel, 0.0) + w
    return out


@functools.lru_cache(maxsize=1)
def modifier_table() -> dict:
    """Local face modifiers: name -> ``(negative_target or None, positive_target)``.

    Names follow MakeHuman (``"nose/nose-hump-decr|incr"``, ``"eyes/r-eye-bag-decr|incr"``,
    ``"head/head-oval"``); targets are paths relative to ``targets_dir()``.  A
    modifier with a negative target takes values in ``[-1, 1]``, one without in ``[0, 1]``.
    """
    path = mh.targets_dir() / "target.json"
    try:
        cfg = json.loads(path.read_text())
    except (OSError, ValueError) as e:
        raise InputError(f"{path}: cannot read the MakeHuman target list ({e})") from e
    table = {}

    def pair_name(neg, pos):
        k = 0
        while k < min(len(neg), len(pos)) and neg[k] == pos[k]:
            k += 1
        k = neg.rfind("-", 0, k) + 1  # cut at a dash
        return f"{neg[:k]}{neg[k:]}|{pos[k:]}"

    for group in FACE_GROUPS:
        for cat in cfg[group]["categories"]:
            opp = cat.get("opposites") or {}
            pairs = []
            if any(opp.values()):
                sides = ("left", "right") if cat["has_left_and_right"] else ("unsided",)
                for s in sides:
                    neg, pos = opp.get(f"negative-{s}", ""), opp.get(f"positive-{s}", "")
                    if neg and pos:
                        pairs.append((neg, pos))
                    elif pos or neg:
                        pairs.append((None, pos or neg))
            else:
                tg = list(cat["targets"])
                if len(tg) == 1:
                    pairs.append((None, tg[0]))
                else:  # sided pairs listed without opposites (eye-eyefold-concave-convex)
                    for side in ("l-", "r-"):
                        st = sorted(t for t in tg if t.startswith(side))
                        if len(st) == 2:
                            pairs.append((st[0], st[1]))
            for neg, pos in pairs:
                name = f"{group}/{pair_name(neg, pos)}" if neg else f"{group}/{pos}"
                table[name] = (f"{group}/{neg}" if neg else None, f"{group}/{pos}")
    tdir = mh.targets_dir()
    for name, (neg, pos) in table.items():
        for t in (neg, pos):
            if t is not None and not (tdir / (t + ".target.gz")).is_file():
                raise InputError(f"{path}: modifier {name!r} names a missing target {t!r}")
    return table


def target_weights(params: dict) -> dict[str, float]:
    """All targets (macro files and local modifiers) with their weights for ``params``."""
    params = validate_params(params)
    w = macro_target_weights(params["macros"])
    table = modifier_table()
    for name, v in params["modifiers"].items():
        neg, pos = table[name]
        if v > 0:
            w[pos] = w.get(pos, 0.0) + v
        elif v < 0 and neg is not None:
            w[neg] = w.get(neg, 0.0) - v
    return {k: v for k, v in w.items() if v != 0}


# --------------------------------------------------------------------------
# parameters


def default_params() -> dict:
    """The MakeHuman default person: every macro 0.5, races equal, no local modifier."""
    return {"facelift_subject": FORMAT,
            "macros": {**{k: 0.5 for k in MACROS}, **{r: round(1.0 / 3.0, 6) for r in RACES}},
            "modifiers": {}}


# modifiers pushed far in some subjects (big or small noses and chins)
_EXTREME = ("nose/nose-scale-vert-decr|incr", "nose/nose-scale-horiz-decr|incr", "nose/nose-scale-depth-decr|incr",
            "nose/nose-hump-decr|incr", "nose/nose-point-down|up", "nose/nose-volume-decr|incr", "nose/nose-width1-decr|incr", "chin/chin-prominent-decr|incr",
            "chin/chin-prognathism-decr|incr", "chin/chin-height-decr|incr", "chin/chin-width-decr|incr",
            "chin/chin-jaw-drop-decr|incr")


# random values of these modifiers stay in a narrower range: further, the true mesh
# self-intersects (moving the nose back pushes it through the mouth cavity)
_RANDOM_LIMITS = {"nose/nose-trans-backward|forward": (-0.1, 0.6)}


def random_params(seed: int) -> dict:
    """A random plausible adult for ``seed`` (deterministic, JSON-able, 4 decimals).

    Macros: gender uniform, age 0.45..0.95 (about 22 to 80 years), muscle and
    weight 0.25..0.85, height 0.3..0.7 (about 1.45 to 2.0 m), proportions 0.3..1, races from a
    Dirichlet(0.7) draw.  Local modifiers: each ``[-1, 1]`` modifier is set
    with probability 0.5 to ``N(0, 0.3)`` clipped to ``+-0.6`` (ears 0.2),
    left and right sides sharing one value plus ``N(0, 0.04)`` asymmetry;
    each one-sided head shape with probability 0.15 to ``U(0, 0.6)``; with
    probability 0.35 one or two nose/chin modifiers are pushed to
    ``+-U(0.7, 1)`` (extreme features).  Moving the whole nose back is kept
    above -0.1: beyond, the nose goes through the mouth cavity.
    """
    rng = np.random.default_rng([int(seed), 0xFACE])
    r4 = lambda x: round(float(x), 4)  # noqa: E731
    macros = {
        "gender": r4(rng.uniform(0.0, 1.0)),
        "age": r4(rng.uniform(0.45, 0.95)),
        "muscle": r4(rng.uniform(0.25, 0.85)),
        "weight": r4(rng.uniform(0.25, 0.85)),
        "height": r4(rng.uniform(0.3, 0.7)),
        "proportions": r4(rng.uniform(0.3, 1.0)),
        "cupsize": r4(rng.uniform(0.3, 0.8)),
        "firmness": r4(rng.uniform(0.3, 0.8)),
    }
    race = rng.dirichlet([0.7, 0.7, 0.7])
    macros.update({r: r4(v) for r, v in zip(RACES, race)})
    if sum(macros[r] for r in RACES) <= 0:
        macros["caucasian"] = 1.0
    table = modifier_table()
    mods: dict[str, float] = {}
    shared: dict[str, float] = {}
    for name in sorted(table):
        neg, _ = table[name]
        u, v, a = rng.uniform(), rng.normal(), rng.normal()
        if neg is None:
            if u < 0.15:
                mods[name] = r4(0.6 * rng.uniform())
            continue
        grp, mod = name.split("/", 1)
        sided = mod[:2] in ("l-", "r-")
        key = f"{grp}/{mod[2:]}" if sided else name
        if key not in shared:
            shared[key] = (0.2 if grp == "ears" else 0.3) * v if u < 0.5 else 0.0
        base = shared[key]
        if base == 0.0:
            continue
        val = base + (0.04 * a if sided else 0.0)
        lo, hi = _RANDOM_LIMITS.get(name, (-0.6, 0.6))
        mods[name] = r4(np.clip(val, lo, hi))
    if rng.uniform() < 0.35:
        k = 1 + int(rng.uniform() < 0.5)
        for name in rng.choice(_EXTREME, size=k, replace=False):
            mods[str(name)] = r4(rng.choice([-1.0, 1.0]) * rng.uniform(0.7, 1.0))
    mods = {k: v for k, v in sorted(mods.items()) if v != 0.0}
    return {"facelift_subject": FORMAT, "seed": int(seed), "macros": macros, "modifiers": mods}


def validate_params(params, *, source: str = "subject parameters") -> dict:
    """Check a parameter dict and return a normalised copy (all macros present).

    Raises
    ------
    InputError
        Naming ``source`` and the offending key: unknown keys, unknown
        modifiers, non-numbers, values out of range.
    """
    if not isinstance(params, dict):
        raise InputError(f"{source}: expected a JSON object, got {type(params).__name__}")
    allowed = {"facelift_subject", "seed", "macros", "modifiers", "note"}
    extra = sorted(set(params) - allowed)
    if extra:
        raise InputError(f"{source}: unknown key {extra[0]!r} (allowed: {', '.join(sorted(allowed))})")
    fmt = params.get("facelift_subject", FORMAT)
    if fmt != FORMAT:
        raise InputError(f"{source}: facelift_subject must be {FORMAT}, got {fmt!r}")

    def num(where, v, lo, hi):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise InputError(f"{source}: {where} must be a number, got {v!r}")
        if not lo <= v <= hi:
            raise InputError(f"{source}: {where} = {v} is outside [{lo}, {hi}]")
        return float(v)

    macros_in = params.get("macros", {})
    if not isinstance(macros_in, dict):
        raise InputError(f"{source}: macros must be an object")
    macros = dict(default_params()["macros"])
    for k, v in macros_in.items():
        if k not in MACROS and k not in RACES:
            raise InputError(f"{source}: unknown macro {k!r} (known: {', '.join(MACROS + RACES)})")
        macros[k] = num(f"macros.{k}", v, 0.0, 1.0)
    if sum(macros[r] for r in RACES) <= 0:
        raise InputError(f"{source}: macros.african + asian + caucasian must be > 0")
    mods_in = params.get("modifiers", {})
    if not isinstance(mods_in, dict):
        raise InputError(f"{source}: modifiers must be an object")
    table = modifier_table()
    mods = {}
    for k, v in mods_in.items():
        if k not in table:
            near = [n for n in table if n.split("/")[0] == str(k).split("/")[0]][:3]
            hint = f" (e.g. {', '.join(near)})" if near else f" (groups: {', '.join(FACE_GROUPS)})"
            raise InputError(f"{source}: unknown modifier {k!r}{hint}")
        lo = -1.0 if table[k][0] is not None else 0.0
        mods[k] = num(f"modifiers.{k}", v, lo, 1.0)
    out = {"facelift_subject": FORMAT, "macros": macros, "modifiers": dict(sorted(mods.items()))}
    if "seed" in params:
        out["seed"] = params["seed"]
    return out


def load_params(path) -> dict:
    """Read and validate a subject parameter file (JSON); errors name the file."""
    p = Path(path)
    try:  # strict: duplicate keys, NaN, absurd numbers or nesting are refused, as in case files
        data = read_json_strict(p, label=str(p))
    except OSError as e:
        raise InputError(f"{p}: cannot read ({e.strerror or e})") from e
    return validate_params(data, source=str(p))


def save_params(path, params: dict) -> None:
    """Write parameters as sorted, indented JSON (deterministic bytes)."""
    Path(path).write_text(json.dumps(params, indent=2, sort_keys=True) + "\n")


# --------------------------------------------------------------------------
# geometry


def subject_vertices(params: dict) -> np.ndarray:
    """All ``19158`` MakeHuman vertices of the subject (decimetres, MakeHuman frame).

    ``V = V_base + sum_t w_t delta_t`` over :func:`target_weights`; helpers
    (eyes, teeth, ...) move with the body.

    Returns
    -------
    (19158, 3) float64
    """
    w = target_weights(params)
    # a fixed order makes the floating-point sum reproducible
    return mh.apply_targets(mh.load_base().V, dict(sorted(w.items())))


def subject_body(params: dict, *, vertices: np.ndarray | None = None) -> Mesh:
    """The subject's body surface: vertices ``0..13379`` and the body triangles, in metres.

    Parameters
    ----------
    params : dict
        Subject parameters (ignored when ``vertices`` is given).
    vertices : (19158, 3) float, optional
        Precomputed :func:`subject_vertices` (decimetres).

    Returns
    -------
    Mesh
        ``(13380, 3)`` metres, MakeHuman frame (y up, +z front); ``(26756, 3)``
        triangles, closed, counter-clockwise seen from outside.  Vertex ``i`` is
        MakeHuman vertex ``i``.
    """
    V = subject_vertices(params) if vertices is None else np.asarray(vertices, dtype=np.float64)
    return Mesh(V[: mh.BODY_VERTICES] * 0.1, mh.body_triangles())


@functools.lru_cache(maxsize=1)
def _face_vertices() -> np.ndarray:
    labels = mh.quad_part_labels()
    base = mh.load_base()
    body = np.zeros(len(labels), bool)
    body[base.groups["body"]] = True
    head = np.unique(base.quads[body & (labels == "head")])
    V = base.V[head]
    # the face: the front part of the head (in front of the ears), MakeHuman frame
    ears_z = V[:, 2].min() + 0.55 * np.ptp(V[:, 2])
    keep = head[(V[:, 2] > ears_z) & (V[:, 1] < V[:, 1].max() - 0.25 * np.ptp(V[:, 1]))]
    keep.setflags(write=False)
    return keep


def face_vertices() -> np.ndarray:
    """``(k,) int64``: MakeHuman body vertices of the face (front of the head label, no cavities, no scalp)."""
    return _face_vertices()


def face_displacement(Va: np.ndarray, Vb: np.ndarray, *, similarity: bool = False) -> dict:
    """How different two subjects' faces are, after the best rigid (or similarity) alignment.

    Parameters
    ----------
    Va, Vb : (19158, 3) or (13380, 3) float
        Subject vertices (any one unit; results are in that unit).
    similarity : bool
        Also fit a uniform scale (removes plain head-size differences).

    Returns
    -------
    dict
        ``mean``, ``p95``, ``max`` distance between corresponding face vertices
        after aligning ``Va``'s face onto ``Vb``'s (Kabsch / Umeyama least squares).
    """
    idx = face_vertices()
    A = np.asarray(Va, dtype=np.float64)[idx]
    B = np.asarray(Vb, dtype=np.float64)[idx]
    ca, cb = A.mean(0), B.mean(0)
    A0, B0 = A - ca, B - cb
    U, S, Wt = np.linalg.svd(A0.T @ B0)
    d = np.sign(np.linalg.det(U @ Wt))
    D = np.diag([1.0, 1.0, d])
    R = (U @ D @ Wt).T
    s = float((S * np.diag(D)).sum() / (A0 ** 2).sum()) if similarity else 1.0
    r = np.linalg.norm(s * A0 @ R.T - B0, axis=1)
    return {"mean": float(r.mean()), "p95": float(np.percentile(r, 95)), "max": float(r.max())}


def head_bumps(vertices: np.ndarray, seed: int, amplitude: float, *, count: int = 14,
               radius: tuple[float, float] = (0.012, 0.025)) -> np.ndarray:
    """Smooth random bumps on the head, so that the face is no MakeHuman morph.

    A sum of ``count`` Gaussian bumps, each centred on a random head vertex
    (half of them on the face), pushing along the outward normal there::

        d(x) = sum_k a_k exp(-|x - c_k|^2 / (2 r_k^2)) n_k,
        a_k ~ U(-amplitude, amplitude),  r_k ~ U(radius)

    The field is smooth in space and applied to every vertex (helpers such as
    the eyes move with the lids around them); its gradient stays below
    ``amplitude / r_min * exp(-1/2)``, so for bumps of a few mm on radii of
    1-2.5 cm the map ``x -> x + d(x)`` folds nothing.

    Parameters
    ----------
    vertices : (19158, 3) float
        :func:`subject_vertices` (decimetres, MakeHuman frame).
    seed : int
    amplitude : float
        Largest bump height, metres (0: no bumps).
    count : int
    radius : (2,) float
        Range of the bump radii, metres.

    Returns
    -------
    (19158, 3) float
        The displacement, decimetres (add it to ``vertices``).
    """
    from facelift.geometry.mesh import vertex_normals

    V = np.asarray(vertices, dtype=np.float64)
    out = np.zeros_like(V)
    if amplitude <= 0 or count <= 0:
        return out
    rng = np.random.default_rng([int(seed), 5])
    base = mh.load_base()
    head = np.unique(base.quads[mh.head_quads(with_cavities=False)])
    face = np.intersect1d(head, face_vertices())
    n_face = count // 2
    centres = np.concatenate([rng.choice(face, n_face, replace=False), rng.choice(head, count - n_face, replace=False)])
    Vb = V[: mh.BODY_VERTICES]
    N = vertex_normals(Vb, mh.body_triangles())[centres]
    a = rng.uniform(-amplitude, amplitude, count) * 10.0  # metres -> decimetres
    r = rng.uniform(radius[0], radius[1], count) * 10.0
    for c, n, ak, rk in zip(Vb[centres], N, a, r):  # a few bumps, vectorised over vertices
        d2 = np.einsum("ij,ij->i", V - c, V - c)
        out += (ak * np.exp(-d2 / (2.0 * rk * rk)))[:, None] * n
    return out



#: ``facelift synth --lids``: the upper lids as MakeHuman makes them, or hooded (:func:`hooded_lids`)
LID_FLAVOURS = ("makehuman", "hooded")

#: MakeHuman body vertices of each eye (the makehuman template pack's ``source.vertex`` of its CPs):
#: inner corner, outer corner, upper lid margin apex, brow above it; left (+x) then right.
_EYE_ANCHORS = ((7796, 7782, 7774, 6996), (1104, 1090, 1082, 222))


def _smooth_bell(t: np.ndarray, peak: float) -> np.ndarray:
    """0 at ``t <= 0``, rising as ``sin^2`` to 1 at ``t = peak``, falling as ``cos^2`` to 0 at ``t >= 1`` (C1)."""
    t = np.asarray(t, dtype=np.float64)
    up = np.sin(0.5 * np.pi * np.clip(t / peak, 0.0, 1.0)) ** 2
    down = np.cos(0.5 * np.pi * np.clip((t - peak) / (1.0 - peak), 0.0, 1.0)) ** 2
    return np.where(t < peak, up, down) * ((t > 0.0) & (t < 1.0))


def hooded_lids(vertices: np.ndarray, strength: float, *, peak: float = 0.3, reach: float = 1.2,
                lateral_shift: float = 0.15, forward: float = 0.6) -> np.ndarray:
    """Hooded upper lids: the skin between the lid margin and the brow hangs forward and down over the lid.

    Older and hooded eyes have an upper lid whose skin fold (the crease and the skin below the brow) sags over
    the mobile lid, so that its front edge lies in front of and below the lid margin (the eyelid_upper CP),
    and the eye is a narrow slit under a fold.  MakeHuman's lids do not do this (nor do its ``eye-eyefold-*``
    targets, which move the fold up and down with the lid), so this is an extra, smooth displacement that is
    no MakeHuman morph: for the skin of each upper lid, in the eye's own frame (``h``: height above the lid
    margin apex over the margin-to-brow height, ``s``: lateral position over half the corner-to-corner width,
    shifted ``lateral_shift`` towards the outer corner, where hooding is heavier)::

        d(x) = strength * bell(h; peak) * cos^2(pi/2 * s / reach) * normalise(-up + forward * front)

    ``bell`` is 0 at the margin and at the brow and 1 at ``peak`` (the crease), so the margin and the brow
    stay where they are and the fold between them drops by up to ``strength`` over the lid.  Only the outer
    skin moves: the eye pockets' lining, the eyeballs and every other helper stay, and so does the skin
    behind the margin (faded out over 5 mm).  Not in the paper (test data: the upper-lid error of issue 11 on an independent
    generator's captures, ``benchmarks/results/eyelid.md``).  ``h`` counts from the margin itself (a
    parabola through the two eye corners and the apex), so that the fold drops over the lid along the whole eye
    and not into the opening at the corners.

    Parameters
    ----------
    vertices : (19158, 3) float
        :func:`subject_vertices` (decimetres, MakeHuman frame: y up, z front).
    strength : float
        The fold's largest move, metres (0: none; 0.003-0.006 look like mild to heavy hooding).
    peak, reach, lateral_shift, forward : float
        The bell's peak height (fraction of margin-to-brow), the lateral extent (in half eye widths), the
        shift of its centre towards the outer corner (half eye widths) and the forward share of the direction.

    Returns
    -------
    (19158, 3) float
        The displacement, decimetres (add it to ``vertices``).
    """
    V = np.asarray(vertices, dtype=np.float64)
    out = np.zeros_like(V)
    if not strength > 0:
        return out
    labels = mh.quad_part_labels()
    quads = mh.load_base().quads
    skin = np.zeros(len(V), bool)
    skin[: mh.BODY_VERTICES] = True
    skin[np.unique(quads[np.isin(labels, mh.HEAD_CAVITY_LABELS)])] = False
    up, front = np.array([0.0, 1.0, 0.0]), np.array([0.0, 0.0, 1.0])
    direction = (-up + forward * front) / np.hypot(1.0, forward)
    for inner, outer, apex, brow in _EYE_ANCHORS:
        across = V[outer] - V[inner]
        across[1] = 0.0
        half = 0.5 * np.linalg.norm(across)
        across /= 2.0 * half
        u = ((V - 0.5 * (V[inner] + V[outer])) @ across) / half  # -1 inner corner, +1 outer corner
        # the margin's height along the eye: a parabola through both corners and the apex, level beyond them
        uc = np.clip(u, -1.0, 1.0)
        y_in, y_out, y_apex = V[inner, 1], V[outer, 1], V[apex, 1]
        margin = 0.5 * (y_in + y_out) + 0.5 * (y_out - y_in) * uc
        margin = margin + (y_apex - 0.5 * (y_in + y_out)) * (1.0 - uc * uc)
        h = (V[:, 1] - margin) / float(V[brow, 1] - y_apex)
        # the skin behind the margin (the pocket's rim) stays: a smoothstep over the 5 mm behind it
        depth = np.clip(((V - V[apex]) @ front) / 0.05 + 1.0, 0.0, 1.0)
        lateral = np.cos(0.5 * np.pi * np.clip((u - lateral_shift) / reach, -1.0, 1.0)) ** 2
        w = _smooth_bell(h, peak) * lateral * depth * depth * (3.0 - 2.0 * depth) * skin
        out += (strength * 10.0) * w[:, None] * direction  # metres -> decimetres
    return out


def head_turn(vertices: np.ndarray, throat: int, yaw_deg: float, pitch_deg: float) -> np.ndarray:
    """The head turned against the body: yaw about the MakeHuman ``y`` axis, pitch about ``x`` (+: chin down).

    The rotation is blended over the neck with a smoothstep weight of the height, from 0 at 7.5 cm below the
    throat CP's vertex (the clavicles) to 1 at 1.5 cm above it (the jaw), about a pivot 2 cm below the throat
    on the neck's axis (the mean depth of the neck's section there): the head above moves rigidly, the body
    below stays, the neck between bends.  After the independent capture generator of a trial (not part of the
    repository), which found the case (predicted CPs' sigma under a pitched head, ``benchmarks/results/pitch.md``).  Not in the paper, whose subjects face the cameras.

    Parameters
    ----------
    vertices : (n, 3) float, :func:`subject_vertices` (decimetres, MakeHuman frame: y up, z front)
    throat : the vertex index of the throat CP
    yaw_deg, pitch_deg : degrees

    Returns
    -------
    (n, 3) float, decimetres
    """
    from scipy.spatial.transform import Rotation

    V = np.asarray(vertices, float)
    yt = float(V[int(throat), 1])
    y0, y1 = yt - 0.75, yt + 0.15
    sl = (np.abs(V[:, 1] - (yt - 0.2)) < 0.05) & (np.abs(V[:, 0]) < 0.8)
    piv = np.array([0.0, yt - 0.2, float(V[sl, 2].mean()) if sl.any() else 0.0])
    x = np.clip((V[:, 1] - y0) / (y1 - y0), 0.0, 1.0)
    w = x * x * (3.0 - 2.0 * x)
    R = Rotation.from_euler("yx", np.c_[w * np.radians(yaw_deg), w * np.radians(pitch_deg)]).as_matrix()
    return np.einsum("nij,nj->ni", R, V - piv) + piv
