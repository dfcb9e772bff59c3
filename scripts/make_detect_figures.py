"""Pictures of automatic CP detection for the docs (issue 13).

    python scripts/make_detect_figures.py   # -> docs/img/detect_astronaut.png, detect_demo.png, detect_distorted.png,
                                            #    detect_reprojected.png
    python scripts/make_detect_figures.py reprojected   # only figure 4

1. ``skimage.data.astronaut()`` (a real photograph shipped by scikit-image):
   the landmark model's 478 points (grey) and the template's CPs it proposes
   (coloured by confidence), named.
2. The demo's 60-degree photograph: detections (coloured by confidence)
   against the true projections (white crosses).
3. A synthetic capture photographed through a strong lens (``synth
   --distortion strong``, seed 1) against the same capture without it:
   detections through the lens (``detect_case``) and the true projections.
4. Multi-view proposals: a 60-degree photograph of a synthetic capture (seed
   0), the model's own proposals (``detect_case(..., reproject=False)``)
   against ``facelift detect``'s, whose reprojected CPs (``reproject_missing``)
   are squares, and the true projections.
5. The ears from the frontal outline (``python scripts/make_detect_figures.py
   ears``, seed 2): the rows where the ear leaves and rejoins the head's
   outline in the frontal photograph, the heights they give the tragus and
   the ear lobe (``facelift.detection.ears``), and in the 30-degree
   photograph ``run --auto``'s proposals without them and with them
   (``auto_case(ear_outline=...)``) against the true projections.
6. The jaw angles and the neck's sides following the ears (``python
   scripts/make_detect_figures.py follow``, seed 2): ``run --auto``'s
   proposals in both 30-degree photographs without and with
   ``ears.follow_ears`` (``auto_case(ear_follow=...)``), the ear CPs moved by
   the frontal outline in both.
7. The forehead CPs at the heights of the frontal outline (``python
   scripts/make_detect_figures.py forehead``, seed 3): ``run --auto``'s
   frontal proposals without and with ``detect.forehead_from_outline``.
"""

from __future__ import annotations

import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def _draw(ax, rgb, det, names, *, truth=None, label=True, landmarks=None, crop=None):
    ax.imshow(rgb)
    if landmarks is not None:
        ax.scatter(landmarks[:, 0], landmarks[:, 1], s=1.5, c="0.75", lw=0)
    sel = np.flatnonzero(det.proposed)
    sc = ax.scatter(det.uv[sel, 0], det.uv[sel, 1], c=det.confidence[sel], cmap="RdYlGn", vmin=0, vmax=1, s=28,
                    edgecolors="k", linewidths=0.6, zorder=3)
    if truth is not None:
        T = np.array([truth[names[i]] for i in sel])
        ax.scatter(T[:, 0], T[:, 1], marker="x", c="w", s=22, linewidths=1.2, zorder=4)
        for i, t in zip(sel, T):
            ax.plot([det.uv[i, 0], t[0]], [det.uv[i, 1], t[1]], c="w", lw=0.7, zorder=2)
    if label:
        for i in sel:
            ax.annotate(names[i], det.uv[i], xytext=(3, -3), textcoords="offset points", fontsize=5.5, color="w",
                        zorder=5)
    if crop is not None:
        (x0, x1), (y0, y1) = crop
        ax.set_xlim(x0, x1)
        ax.set_ylim(y1, y0)
    ax.set_axis_off()
    return sc


def main() -> None:
    from skimage import data

    from facelift.detection.detect import detect_photo
    from facelift.detection.landmarks import detect_landmarks
    from facelift.detection.mapping import load_map
    from facelift.io.case import load_case
    from facelift.surgery.template import load_template

    lmap = load_map(load_template("makehuman"))
    names = lmap.names
    out = ROOT / "docs/img"
    # 1. the astronaut
    rgb = data.astronaut()
    det = detect_photo(rgb, lmap, camera="astronaut")
    L = detect_landmarks(rgb)
    fig, ax = plt.subplots(figsize=(6, 6), dpi=150)
    sc = _draw(ax, rgb, det, names, landmarks=L, crop=((130, 330), (20, 240)))
    fig.colorbar(sc, ax=ax, fraction=0.04, pad=0.01, label="confidence")
    ax.set_title(f"skimage.data.astronaut(): {int(det.proposed.sum())} CPs proposed, yaw {det.yaw_deg:.0f} deg",
                 fontsize=8)
    fig.savefig(out / "detect_astronaut.png", bbox_inches="tight")
    plt.close(fig)
    # 2. the demo's 60-degree photograph against the truth
    case = load_case(ROOT / "examples/demo/case.json")
    gt = json.loads((ROOT / "examples/demo/ground_truth/cps.json").read_text())
    fig, axes = plt.subplots(1, 2, figsize=(10, 5.2), dpi=150)
    for ax, v in zip(axes, ("face_right_30", "face_left_60")):
        from PIL import Image

        rgb = np.asarray(Image.open(case.cameras[v].image).convert("RGB"))
        det = detect_photo(rgb, lmap, camera=v)
        sc = _draw(ax, rgb, det, names, truth=gt["projections"][v], label=False, crop=((180, 840), (180, 840)))
        e = [np.linalg.norm(det.uv[i] - gt["projections"][v][names[i]]) for i in np.flatnonzero(det.proposed)]
        ax.set_title(f"demo {v}: {len(e)} CPs, median {np.median(e):.1f} px (white: true projection)", fontsize=8)
    fig.colorbar(sc, ax=axes, fraction=0.02, pad=0.01, label="confidence")
    fig.savefig(out / "detect_demo.png", bbox_inches="tight")
    plt.close(fig)
    distorted_figure(out / "detect_distorted.png", lmap)
    reprojected_figure(out / "detect_reprojected.png", lmap)
    print(f"wrote {out / 'detect_astronaut.png'}, {out / 'detect_demo.png'}, {out / 'detect_distorted.png'} and "
          f"{out / 'detect_reprojected.png'}")


def reprojected_figure(path: Path, lmap, *, seed: int = 0, view: str = "face_right_60") -> None:
    """Figure 4 (see the module docstring)."""
    import tempfile

    from facelift.capture.synth import capture, write_capture
    from facelift.detection.detect import detect_case
    from facelift.io.case import load_case

    names = lmap.names
    cap = capture(seed=seed, voxel=0.02, views=[-60, -30, 0, 30, 60], noise=0.0, ring_photos=False, holdout=False)
    truth, hidden = cap.cps["projections"][view], set(cap.cps["hidden"][view])
    with tempfile.TemporaryDirectory() as tmp:
        case = load_case(write_capture(Path(tmp) / "c", cap), require_clicks=False)
        dets = {False: detect_case(case, reproject=False), True: detect_case(case)}
    fig, axes = plt.subplots(1, 2, figsize=(11, 5.6), dpi=130)
    for ax, rep in zip(axes, (False, True)):
        det = dets[rep]
        ax.imshow(cap.photos[view])
        pts, conf = det.points_2d[view], det.confidence[view]
        mv = {r["cp"] for r in det.reprojected if r["camera"] == view}
        for n, uv in pts.items():
            t = truth[n]
            ax.plot([uv[0], t[0]], [uv[1], t[1]], c="w", lw=0.7, zorder=2)
        for marker, sel in (("o", [n for n in pts if n not in mv]), ("s", [n for n in pts if n in mv])):
            if sel:
                U = np.array([pts[n] for n in sel])
                sc = ax.scatter(U[:, 0], U[:, 1], c=[conf[n] for n in sel], cmap="RdYlGn", vmin=0, vmax=1, s=30,
                                marker=marker, edgecolors="k", linewidths=0.6, zorder=3)
        T = np.array([truth[n] for n in pts])
        ax.scatter(T[:, 0], T[:, 1], marker="x", c="w", s=22, linewidths=1.2, zorder=4)
        vis = [n for n in names if n not in hidden]
        e = [np.linalg.norm(np.subtract(pts[n], truth[n])) for n in vis if n in pts]
        ax.set_xlim(180, 860)
        ax.set_ylim(840, 160)
        ax.set_axis_off()
        what = (f"facelift detect: {len(mv)} multi-view proposals (squares)" if rep else "the model's own proposals")
        ax.set_title(f"seed {seed} {view}, {what}\n{len(e)} / {len(vis)} visible CPs, median {np.median(e):.1f} px "
                     "(white: true projection)", fontsize=8)
    fig.colorbar(sc, ax=axes, fraction=0.02, pad=0.01, label="confidence")
    fig.savefig(path, bbox_inches="tight")
    plt.close(fig)


def distorted_figure(path: Path, lmap) -> None:
    """Figure 3 (see the module docstring): 30 and 60 degrees, without and with the lens."""
    import tempfile

    from facelift.capture.synth import capture, write_capture
    from facelift.detection.detect import detect_case
    from facelift.io.case import load_case

    names = lmap.names
    fig, axes = plt.subplots(1, 4, figsize=(16, 4.6), dpi=110)
    with tempfile.TemporaryDirectory() as tmp:
        for k, dist in enumerate((None, "strong")):
            cap = capture(seed=1, voxel=0.02, views=[-60, -30, 0, 30, 60], noise=0.0, distortion=dist,
                          ring_photos=False, holdout=False)
            case = load_case(write_capture(Path(tmp) / f"c{k}", cap))
            det = detect_case(case)
            for j, v in enumerate(("face_left_30", "face_right_60")):
                ax = axes[2 * k + j]
                ph = det.photos[v]
                keep = np.array([n in det.points_2d[v] for n in names])
                ph = type(ph)(ph.camera, ph.found, ph.yaw_deg, ph.face_width_px, ph.uv, ph.confidence,
                              ph.proposed & keep, ph.expected_px)
                truth = cap.cps["projections"][v]
                sc = _draw(ax, cap.photos[v], ph, names, truth=truth, label=False, crop=((150, 870), (150, 870)))
                e = [np.linalg.norm(np.subtract(det.points_2d[v][n], truth[n])) for n in det.points_2d[v]
                     if n not in cap.cps["hidden"][v]]
                ax.set_title(f"{'distortion strong' if dist else 'no distortion'}, {v}: {len(e)} CPs, "
                             f"median {np.median(e):.1f} px", fontsize=8)
    fig.colorbar(sc, ax=axes, fraction=0.01, pad=0.01, label="confidence")
    fig.savefig(path, bbox_inches="tight")
    plt.close(fig)


def ears_figure(path: Path, *, seed: int = 2) -> None:
    """Figure 5 (see the module docstring)."""
    import dataclasses
    import tempfile

    from facelift.capture.synth import capture, write_capture
    from facelift.detection import ears
    from facelift.detection.detect import auto_case
    from facelift.io.case import load_case
    from facelift.surgery.silhouette import foreground

    cap = capture(seed=seed, voxel=0.02, views=[-60, -30, 0, 30, 60], noise=0.0, ring_photos=False, holdout=False)
    with tempfile.TemporaryDirectory() as tmp:
        case = dataclasses.replace(load_case(write_capture(Path(tmp) / "c", cap), require_clicks=False), points_2d={})
        runs = {on: auto_case(case, ear_outline=on) for on in (False, True)}
    det = runs[True][1]
    front = det.photos["face_front"]
    names = list(case.template.cp_names)
    targets = ears.ear_targets(foreground(cap.photos["face_front"]).alpha >= 0.5, front,
                               {n: front.uv[i] for i, n in enumerate(names)})
    cps = ("tragus_l", "ear_lobe_l", "tragus_r", "ear_lobe_r")
    fig, axes = plt.subplots(1, 2, figsize=(12, 5.2), dpi=120)
    ax = axes[0]
    ax.imshow(cap.photos["face_front"])
    for n, (u, v) in targets.items():
        ax.plot([u - 70, u + 70], [v, v], c="y", lw=1.0)
    T = np.array([cap.cps["projections"]["face_front"][n] for n in cps])
    ax.scatter(T[:, 0], T[:, 1], marker="x", c="w", s=26, linewidths=1.2, zorder=4)
    ax.set_xlim(150, 870)
    ax.set_ylim(700, 250)
    ax.set_title("frontal photograph: the heights the outline gives the tragi and ear lobes (yellow)\n"
                 "white: the true projections (hidden behind the ear in this view)", fontsize=8)
    ax = axes[1]
    view = "face_left_30"
    ax.imshow(cap.photos[view])
    for on, colour in ((False, "r"), (True, "y")):
        pts = runs[on][0].points_2d[view]
        U = np.array([pts[n] for n in cps if n in pts])
        ax.scatter(U[:, 0], U[:, 1], s=46, facecolors="none", edgecolors=colour, linewidths=1.4, zorder=3)
    T = np.array([cap.cps["projections"][view][n] for n in cps if n in runs[True][0].points_2d[view]])
    ax.scatter(T[:, 0], T[:, 1], marker="x", c="w", s=26, linewidths=1.2, zorder=4)
    ax.set_xlim(150, 870)
    ax.set_ylim(700, 250)
    ax.set_title(f"seed {seed} {view}: run --auto's tragus and ear lobe without (red) and with (yellow) the "
                 "outline's heights\nwhite: the true projections", fontsize=8)
    for a in axes:
        a.set_axis_off()
    fig.savefig(path, bbox_inches="tight")
    plt.close(fig)


def follow_figure(path: Path, *, seed: int = 2) -> None:
    """Figure 6: the jaw angles and the neck's sides following the ear rule (``ears.follow_ears``), seed 2."""
    import dataclasses
    import tempfile

    from facelift.capture.synth import capture, write_capture
    from facelift.detection.detect import auto_case
    from facelift.io.case import load_case

    cap = capture(seed=seed, voxel=0.02, views=[-60, -30, 0, 30, 60], noise=0.0, ring_photos=False, holdout=False)
    with tempfile.TemporaryDirectory() as tmp:
        case = dataclasses.replace(load_case(write_capture(Path(tmp) / "c", cap), require_clicks=False), points_2d={})
        runs = {on: auto_case(case, ear_follow=on)[0] for on in (False, True)}
    fig, axes = plt.subplots(1, 2, figsize=(12, 5.6), dpi=120)
    for ax, (view, side) in zip(axes, (("face_right_30", "_r"), ("face_left_30", "_l"))):
        cps = [b + side for b in ("tragus", "ear_lobe", "jaw_angle", "neck")]
        ax.imshow(cap.photos[view])
        for on, colour in ((False, "r"), (True, "y")):
            pts = runs[on].points_2d[view]
            U = np.array([pts[n] for n in cps if n in pts])
            ax.scatter(U[:, 0], U[:, 1], s=46, facecolors="none", edgecolors=colour, linewidths=1.4, zorder=3)
        T = np.array([cap.cps["projections"][view][n] for n in cps if n in runs[True].points_2d[view]])
        ax.scatter(T[:, 0], T[:, 1], marker="x", c="w", s=26, linewidths=1.2, zorder=4)
        for n in cps:
            if n in runs[True].points_2d[view]:
                u, v = cap.cps["projections"][view][n]
                ax.text(u + 12, v + 4, n, color="w", fontsize=7)
        ax.set_xlim(150, 870)
        ax.set_ylim(800, 300)
        ax.set_axis_off()
        ax.set_title(f"seed {seed} {view}: jaw angle and neck without (red) and with (yellow)\n"
                     "following half the ear CPs' move; white: the true projections", fontsize=8)
    fig.savefig(path, bbox_inches="tight")
    plt.close(fig)


def forehead_figure(path: Path, *, seed: int = 3) -> None:
    """Figure 7: the forehead CPs at the heights of the frontal outline (``forehead_from_outline``), seed 3."""
    import dataclasses
    import tempfile

    from facelift.capture.synth import capture, write_capture
    from facelift.detection.detect import auto_case
    from facelift.io.case import load_case

    cap = capture(seed=seed, voxel=0.02, views=[-60, -30, 0, 30, 60], noise=0.0, ring_photos=False, holdout=False)
    with tempfile.TemporaryDirectory() as tmp:
        case = dataclasses.replace(load_case(write_capture(Path(tmp) / "c", cap), require_clicks=False), points_2d={})
        runs = {on: auto_case(case, forehead_outline=on)[0] for on in (False, True)}
    view, cps = "face_front", ("forehead", "forehead_l", "forehead_r")
    fig, ax = plt.subplots(1, 1, figsize=(6.5, 5.6), dpi=120)
    ax.imshow(cap.photos[view])
    for on, colour in ((False, "r"), (True, "y")):
        pts = runs[on].points_2d[view]
        U = np.array([pts[n] for n in cps if n in pts])
        ax.scatter(U[:, 0], U[:, 1], s=46, facecolors="none", edgecolors=colour, linewidths=1.4, zorder=3)
    T = np.array([cap.cps["projections"][view][n] for n in cps])
    ax.scatter(T[:, 0], T[:, 1], marker="x", c="w", s=26, linewidths=1.2, zorder=4)
    ax.set_xlim(250, 780)
    ax.set_ylim(520, 120)
    ax.set_axis_off()
    ax.set_title(f"seed {seed} {view}: the forehead CPs without (red) and with (yellow) the heights\n"
                 "of the head's outline; white: the true projections", fontsize=8)
    fig.savefig(path, bbox_inches="tight")
    plt.close(fig)


if __name__ == "__main__":
    import sys

    if sys.argv[1:] == ["forehead"]:
        forehead_figure(ROOT / "docs/img/detect_forehead.png")
        sys.exit(0)
    if sys.argv[1:] == ["follow"]:
        follow_figure(ROOT / "docs/img/detect_follow.png")
        sys.exit(0)

    if sys.argv[1:] == ["ears"]:
        ears_figure(ROOT / "docs/img/detect_ears.png")
        sys.exit(0)

    if sys.argv[1:] == ["reprojected"]:
        from facelift.detection.mapping import load_map
        from facelift.surgery.template import load_template

        reprojected_figure(ROOT / "docs/img/detect_reprojected.png", load_map(load_template("makehuman")))
    else:
        main()
