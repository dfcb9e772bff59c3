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
