"""Fit the landmark -> CP map of a template on synthetic captures (issue 13).

    python scripts/fit_landmark_map.py collect --seeds 1000:1040 --cache /tmp/detect_train.npz
    python scripts/fit_landmark_map.py fit --cache /tmp/detect_train.npz [MORE.npz ...]

``collect`` makes captures with ``facelift.capture.synth.capture`` (seeds
disjoint from the benchmark's 0..9, nine views from -60 to +60 degrees, no
click noise: the targets are the true projections), runs the landmark model
on every photograph (as it is, and mirrored) and caches landmarks, true
projections and the hidden flags.  ``fit`` writes
``src/facelift/data/templates/makehuman/landmark_map.json`` through
:func:`facelift.detection.mapping.fit_map` (see its docstring for the method).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
VIEWS = [-60, -45, -30, -15, 0, 15, 30, 45, 60]


def _seeds(s: str) -> list[int]:
    a, _, b = s.partition(":")
    return list(range(int(a), int(b))) if b else [int(a)]


def collect(seeds, cache: Path, views=VIEWS, voxel=0.03) -> None:
    from facelift.capture.synth import capture
    from facelift.detection.landmarks import detect_landmarks
    from facelift.surgery.template import load_template

    names = load_template("makehuman").cp_names
    rows = {k: [] for k in ("lm", "lm_mirror", "proj", "hidden", "azimuth", "seed", "width")}
    t0 = time.time()
    for s in seeds:
        cap = capture(seed=s, voxel=voxel, views=views, noise=0.0, ring_photos=False, holdout=False)
        for cam_name, rgb in cap.photos.items():
            if cam_name not in cap.cps["projections"]:  # texturing cameras, if any
                continue
            az = float(cam_name.rsplit("_", 1)[-1]) if cam_name != "face_front" else 0.0
            az = -az if "_right_" in cam_name else az
            P, M = detect_landmarks(rgb), detect_landmarks(rgb, mirrored=True)
            nan = np.full((478, 3), np.nan)
            rows["lm"].append(nan if P is None else P)
            rows["lm_mirror"].append(nan if M is None else M)
            rows["proj"].append([cap.cps["projections"][cam_name][n] for n in names])
            rows["hidden"].append([n in cap.cps["hidden"][cam_name] for n in names])
            rows["azimuth"].append(az)
            rows["seed"].append(s)
            rows["width"].append(rgb.shape[1])
        print(f"seed {s}: {time.time() - t0:.0f} s", file=sys.stderr, flush=True)
        np.savez_compressed(cache, names=np.array(names), **{k: np.array(v) for k, v in rows.items()})


def _merge(caches) -> dict:
    """The rows of several caches; a seed present in a later cache replaces the earlier cache's rows."""
    keys = ("lm", "lm_mirror", "proj", "hidden", "azimuth", "seed", "width")
    out = {k: [] for k in keys}
    for i, d in enumerate(caches):
        later = {int(x) for c in caches[i + 1:] for x in c["seed"]}
        keep = np.array([int(x) not in later for x in d["seed"]])
        for k in keys:
            out[k].append(d[k][keep])
    return {"names": caches[-1]["names"], **{k: np.concatenate(v) for k, v in out.items()}}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="cmd", required=True)
    c = sub.add_parser("collect")
    c.add_argument("--seeds", default="1000:1040")
    c.add_argument("--cache", type=Path, required=True)
    f = sub.add_parser("fit")
    f.add_argument("--cache", type=Path, required=True, nargs="+",
                   help="one or more caches of `collect`; a subject in several is taken from the last")
    f.add_argument("--out", type=Path, default=ROOT / "src/facelift/data/templates/makehuman/landmark_map.json")
    a = p.parse_args(argv)
    if a.cmd == "collect":
        collect(_seeds(a.seeds), a.cache)
    else:
        from facelift.detection.mapping import fit_map, write_map

        d = _merge([np.load(c) for c in a.cache])
        m = fit_map(d["lm"], d["lm_mirror"], d["proj"], d["hidden"], d["azimuth"], d["seed"],
                    [str(n) for n in d["names"]], template="makehuman")
        write_map(a.out, m)
        print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
