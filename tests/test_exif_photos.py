"""Photographs with an EXIF orientation tag (trial 16: a phone's portrait photos, calibrated upright, refused with
"the photo is 1333x1000 pixels but the camera says 1000x1333"): facelift reads the stored pixels; the error names
the tag, a tagged photo the cameras fit is said once per case, and the annotation page shows the stored pixels."""

import io
import json

import numpy as np
import pytest
from PIL import Image

from facelift.errors import CaseError


def _tag(path, orientation):
    im = Image.open(path).convert("RGB")
    exif = Image.Exif()
    exif[0x0112] = orientation
    im.save(path.with_suffix(".jpg"), exif=exif.tobytes(), quality=95)
    return path.with_suffix(".jpg")


def _case_with_photos(tmp_path, orientation, *, turn_camera=False):
    from conftest import write_mini_case

    p = write_mini_case(tmp_path / "c")
    doc = json.loads(p.read_text())
    for n, c in doc["cameras"].items():
        w, h = c["width"], c["height"]
        png = p.parent / f"{n}.png"
        Image.fromarray(np.full((h, w - 24, 3), 90, np.uint8)).save(png)  # not square: a turn shows
        c["width"] = w - 24
        c["image"] = _tag(png, orientation).name
        if turn_camera:
            c["width"], c["height"] = c["height"], c["width"]
    p.write_text(json.dumps(doc))
    return p


def test_a_photo_calibrated_as_shown_is_refused_naming_its_tag(tmp_path):
    from facelift.io.case import load_case

    p = _case_with_photos(tmp_path, 6, turn_camera=True)
    with pytest.raises(CaseError, match=r"cameras\.face_\w+\.image: the photo is 1000x1024 pixels as stored and "
                                        r"1024x1000 as shown \(its EXIF orientation tag, 6, turns it\)"):
        load_case(p)


def test_tagged_photos_the_cameras_fit_are_said_once(tmp_path):
    from facelift.io.case import load_case

    p = _case_with_photos(tmp_path, 6)
    with pytest.warns(UserWarning) as got:
        load_case(p)
    lines = [str(w.message) for w in got if "EXIF" in str(w.message)]
    assert len(lines) == 1
    assert "cameras: 2 photos carry an EXIF orientation tag (6: viewers show it turned a quarter clockwise" in lines[0]


def test_the_annotation_page_is_sent_the_stored_pixels(tmp_path):
    from facelift.annotation.server import photo_bytes

    src = tmp_path / "p.png"
    Image.fromarray(np.zeros((30, 50, 3), np.uint8)).save(src)
    data, kind = photo_bytes(_tag(src, 6))
    im = Image.open(io.BytesIO(data))
    assert kind == "image/png" and im.size == (50, 30) and im.getexif().get(0x0112) is None
    plain = tmp_path / "q.jpg"
    Image.fromarray(np.zeros((30, 50, 3), np.uint8)).save(plain)
    assert photo_bytes(plain) == (plain.read_bytes(), "image/jpeg")


def test_a_case_file_with_a_byte_order_mark_is_read(tmp_path):
    """Trial 16: a UTF-8 byte-order mark (Windows tools write one) was refused in Python's words."""
    from conftest import write_mini_case

    from facelift.io.case import load_case

    p = write_mini_case(tmp_path / "c")
    p.write_bytes(b"\xef\xbb\xbf" + p.read_bytes())
    assert load_case(p).units == "m"


def _png_chunk(cid: bytes, data: bytes) -> bytes:
    import struct
    import zlib

    return struct.pack(">I", len(data)) + cid + data + struct.pack(">I", zlib.crc32(cid + data) & 0xFFFFFFFF)


def _png_with_tail(path, tail: bytes, *, exif_before=None):
    """A PNG with ``tail`` (whole chunks) put between its last IDAT and its IEND."""
    kw = {}
    if exif_before is not None:
        e = Image.Exif()
        e[0x0112] = exif_before
        kw["exif"] = e.tobytes()
    Image.fromarray(np.full((40, 60, 3), 90, np.uint8)).save(path, **kw)
    b = path.read_bytes()
    path.write_bytes(b[:-12] + tail + b[-12:])  # IEND is the last 12 bytes
    return path


@pytest.mark.parametrize("where", ["none", "before", "eXIf after", "XMP after"])
def test_png_orientation_is_read_as_pillow_reads_it_and_without_decoding_when_nothing_follows(tmp_path, monkeypatch,
                                                                                            where):
    """issue 12: the orientation of a PNG is Pillow's ``getexif`` answer, whether the tag comes before the pixels,
    after them (eXIf, XMP) or not at all; with nothing after the pixels the image is not decoded."""
    from PIL import ImageFile

    from facelift.io.images import exif_orientation

    e = Image.Exif()
    e[0x0112] = 6
    xmp = b'XML:com.adobe.xmp\x00\x00\x00\x00\x00<x:xmpmeta><rdf:Description tiff:Orientation="8"/></x:xmpmeta>'
    tail = {"none": b"", "before": b"", "eXIf after": _png_chunk(b"eXIf", e.tobytes()[6:]),
            "XMP after": _png_chunk(b"iTXt", xmp)}[where]
    p = _png_with_tail(tmp_path / "p.png", tail, exif_before=6 if where == "before" else None)
    with Image.open(p) as im:
        v = im.getexif().get(0x0112)
    want = int(v) if isinstance(v, int) else None
    assert want == {"none": None, "before": 6, "eXIf after": 6, "XMP after": 8}[where]
    loads = []
    real = ImageFile.ImageFile.load
    monkeypatch.setattr(ImageFile.ImageFile, "load", lambda self: (loads.append(1), real(self))[1])
    with Image.open(p) as im:
        assert exif_orientation(im) == want
    assert bool(loads) == (where in ("eXIf after", "XMP after"))
