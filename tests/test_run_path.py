"""The `facelift run` path around the surgery (issue 12, third pass): each shortcut gives the long way's answer."""

from __future__ import annotations

import numpy as np
import pytest


def _png(path, value, size=(6, 4)):
    from PIL import Image

    Image.fromarray(np.full((size[1], size[0], 3), value, np.uint8)).save(path)
    return path


def test_photos_are_decoded_once_inside_decoded_photos_and_again_when_changed(tmp_path):
    import os

    from facelift.io.textured import decoded_photos, read_rgb

    p = _png(tmp_path / "a.png", 10)
    a, b = read_rgb(p), read_rgb(p)
    assert a is not b and np.array_equal(a, b) and not a.flags.writeable  # outside: decoded each time
    with decoded_photos():
        a = read_rgb(p)
        assert read_rgb(p) is a and read_rgb(str(p)) is not None
        with decoded_photos():  # (nested: its own)
            assert read_rgb(p) is not a
        assert read_rgb(p) is a
        _png(p, 20, size=(7, 4))  # the file changed: read again
        st = os.stat(p)
        os.utime(p, ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))
        c = read_rgb(p)
        assert c.shape == (4, 7, 3) and int(c[0, 0, 0]) == 20
        assert not c.flags.writeable
    assert read_rgb(p) is not c  # let go at the end
    with pytest.raises(OSError):
        read_rgb(tmp_path / "missing.png")


def test_run_as_its_own_process_ends_at_once_with_its_output_whole(mini_case, tmp_path):
    """`python -m facelift run` ends by os._exit after flushing (cli._exit_now): its code, its last lines, its files."""
    import json
    import os
    import subprocess
    import sys
    from pathlib import Path

    src = str(Path(__file__).resolve().parents[1] / "src")
    # an atexit handler in every child (sitecustomize): the interpreter's teardown runs it, os._exit does not
    site = tmp_path / "site"
    site.mkdir()
    marker = tmp_path / "teardown-ran"
    (site / "sitecustomize.py").write_text(
        "import atexit, pathlib\n"
        f"atexit.register(lambda: pathlib.Path({str(marker)!r}).write_text('x'))\n")
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(site), src, os.environ.get("PYTHONPATH", "")]))
    env.pop("FACELIFT_FAST_EXIT", None)
    out = tmp_path / "out"
    r = subprocess.run([sys.executable, "-m", "facelift", "run", str(mini_case), "-o", str(out), "--no-report",
                        "--no-silhouette", "--no-stereo"], capture_output=True, text=True, env=env, timeout=300)
    assert r.returncode in (0, 1), r.stderr
    assert r.stdout.splitlines()[-1].startswith(f"wrote {out} in ")  # (flushed before the exit)
    assert json.loads((out / "report.json").read_text())["checks"]["n_faces"] > 0
    assert not list(tmp_path.glob(".*staged*"))
    assert not marker.exists()  # ended at once, no teardown
    r = subprocess.run([sys.executable, "-m", "facelift", "run", str(tmp_path / "none.json"), "-o", str(out)],
                       capture_output=True, text=True, env=env, timeout=300)
    assert r.returncode == 2 and r.stderr.startswith("facelift: error: ") and r.stderr.endswith("\n")
    assert not marker.exists()
    # FACELIFT_FAST_EXIT=0: the orderly exit (profilers, coverage and atexit handlers write their output)
    r = subprocess.run([sys.executable, "-m", "facelift", "run", str(tmp_path / "none.json"), "-o", str(out)],
                       capture_output=True, text=True, env={**env, "FACELIFT_FAST_EXIT": "0"}, timeout=300)
    assert r.returncode == 2 and marker.exists()


def test_the_built_in_pack_is_the_one_verified_and_passes_the_full_checks():
    """VERIFIED_DIGESTS names the shipped bytes (else every run pays the checks again), which pass every check."""
    from facelift.surgery.template import VERIFIED_DIGESTS, _verified, load_template, pack_digest

    full = load_template("makehuman", trust_verified=False)
    assert pack_digest(full.path) == VERIFIED_DIGESTS["makehuman"], (
        "the built-in pack changed: put its facelift.surgery.template.pack_digest in VERIFIED_DIGESTS")
    import json

    assert _verified(full.path, json.loads(full.path.read_text()))
    fast = load_template("makehuman")
    for k in ("name", "cp_names", "units", "source_mesh", "path"):
        assert getattr(fast, k) == getattr(full, k), k
    for k in ("cp_vertex", "cp_external", "pyramids", "bary_weights", "up", "front", "source_vertex"):
        assert np.array_equal(getattr(fast, k), getattr(full, k)), k
    assert np.array_equal(fast.mesh.V, full.mesh.V) and np.array_equal(fast.mesh.F, full.mesh.F)


def test_a_copied_or_edited_pack_is_checked_in_full(tmp_path):
    import json
    import shutil

    from facelift.errors import TemplateError
    from facelift.io.meshes import read_mesh, write_mesh
    from facelift.surgery.template import _verified, load_template

    src = load_template("makehuman").path.parent
    dst = tmp_path / "makehuman"  # (the same folder name, bytes and all, outside facelift's data)
    shutil.copytree(src, dst)
    doc = json.loads((dst / "template.json").read_text())
    assert not _verified(dst / "template.json", doc)
    m = read_mesh(dst / doc["mesh"], drop_unreferenced=False)
    write_mesh(dst / doc["mesh"], m.with_(F=np.vstack([m.F[:1, ::-1], m.F[1:]])))  # one face flipped
    with pytest.raises(TemplateError, match="oriented"):
        load_template(dst)


def _png_rows_filters(data: bytes, h: int) -> set:
    """The filter byte of each row of an 8-bit PNG (its IDAT chunks inflated)."""
    import struct
    import zlib

    pos, idat, width, ch = 8, b"", 0, 0
    while pos < len(data):
        n = struct.unpack(">I", data[pos:pos + 4])[0]
        kind, body = data[pos + 4:pos + 8], data[pos + 8:pos + 8 + n]
        if kind == b"IHDR":
            width, ch = struct.unpack(">I", body[:4])[0], {0: 1, 2: 3, 6: 4}[body[9]]
        elif kind == b"IDAT":
            idat += body
        pos += 12 + n
    raw = zlib.decompress(idat)
    stride = width * ch + 1
    assert len(raw) == h * stride
    return {raw[i * stride] for i in range(h)}


def test_figure_pngs_are_the_pixels_given_with_the_up_filter_and_the_same_bytes_each_time():
    import io

    import cv2
    from PIL import Image

    from facelift.viz.render import _png_pillow, png_bytes

    rng = np.random.default_rng(1)
    smooth = np.cumsum(rng.integers(0, 3, (40, 50, 3)), axis=0).astype(np.uint8)  # rows alike: "Up" pays
    for a in (smooth, smooth[..., 0].copy(), np.dstack([smooth, smooth[..., :1]]), smooth[:1]):
        data = png_bytes(a, compress_level=3)
        assert np.array_equal(np.asarray(Image.open(io.BytesIO(data))), a)
        assert png_bytes(a, compress_level=3) == data
        if hasattr(cv2, "IMWRITE_PNG_FILTER"):  # (older OpenCV: Pillow's adaptive filter)
            assert _png_rows_filters(data, a.shape[0]) <= {0, 2}  # (libpng may write the first row unfiltered)
    assert len(png_bytes(smooth, compress_level=3)) < 1.05 * len(_png_pillow(smooth, 3))
    with pytest.raises(ValueError, match="uint8"):
        png_bytes(smooth.astype(np.float32))
