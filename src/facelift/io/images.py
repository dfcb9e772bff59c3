"""Reading the images a case names besides its photographs (the person's silhouette masks)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from facelift.errors import CaseError

__all__ = ["read_mask", "exif_orientation", "png_chunks_after_pixels"]


def read_mask(path, width: int, height: int) -> np.ndarray:
    """``(height, width) float32`` in [0, 1]: a silhouette mask image (white = the person), as grey levels / 255.

    Any mode PIL reads (grey, RGB, with alpha: the alpha channel when there is one).
    """
    from PIL import Image

    path = Path(path)
    try:
        with Image.open(path) as im:
            a = np.asarray(im.getchannel("A") if "A" in im.getbands() else im.convert("L"), dtype=np.float32)
    except OSError as e:
        raise CaseError(f"{path}: cannot read the mask ({e})") from None
    if a.shape != (height, width):
        raise CaseError(f"{path}: the mask is {a.shape[1]}x{a.shape[0]} pixels, the camera {width}x{height}")
    return a / 255.0


def exif_orientation(im) -> int | None:
    """The EXIF orientation tag (274) of an open Pillow image, None when it has none or it cannot be read.

    Pillow's ``getexif`` of a PNG without an ``eXIf`` chunk before its pixels decodes the whole image to
    reach the chunks after them (0.06 s a demo photograph, the load stage's largest cost: issue 12); when
    :func:`png_chunks_after_pixels` finds nothing but pixel data there, the metadata read at open is all
    there is, and the tag is read from it without decoding (the same answer).
    """
    try:
        if _png_metadata_complete(im):
            from PIL import Image

            exif = Image.Image.getexif(im)  # (the base class's: what PngImageFile's gives after its load)
        else:
            exif = im.getexif()
        v = exif.get(0x0112)
    except Exception:  # a damaged EXIF block: the photo's own check says what is wrong with it
        return None
    return int(v) if isinstance(v, int) and 1 <= v <= 8 else None


def _png_metadata_complete(im) -> bool:
    """Whether ``im`` is a PNG whose chunks after its first ``IDAT`` are only ``IDAT`` and ``IEND`` (no EXIF,
    text or XMP Pillow would find by decoding it), read from the chunk headers."""
    if getattr(im, "format", None) != "PNG" or "exif" in im.info or not getattr(im, "tile", None):
        return False
    after = png_chunks_after_pixels(im.fp, im.tile[0][2] - 8)
    return after is not None and after <= {b"IDAT", b"IEND"}


def png_chunks_after_pixels(fp, first_idat: int) -> set[bytes] | None:
    """The chunk types of a PNG from its first ``IDAT`` chunk (header at offset ``first_idat`` of the file
    ``fp``) to its ``IEND``, seeking over the chunks' data; None when the file ends first or is not a chunk
    sequence there."""
    import struct

    seen = set()
    try:
        fp.seek(first_idat)
        while True:
            head = fp.read(8)
            if len(head) < 8:
                return None
            n, cid = struct.unpack(">I4s", head)
            if not cid.isalpha():
                return None
            seen.add(cid)
            if cid == b"IEND":
                return seen
            fp.seek(n + 4, 1)  # the data and its CRC
    except (OSError, ValueError, struct.error):
        return None
