"""Reading the images a case names besides its photographs (the person's silhouette masks)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from facelift.errors import CaseError

__all__ = ["read_mask", "exif_orientation"]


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
    """The EXIF orientation tag (274) of an open Pillow image, None when it has none or it cannot be read."""
    try:
        v = im.getexif().get(0x0112)
    except Exception:  # a damaged EXIF block: the photo's own check says what is wrong with it
        return None
    return int(v) if isinstance(v, int) and 1 <= v <= 8 else None
