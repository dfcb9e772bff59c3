"""A small drawing surface for the report's figures: Pillow text, antialiased marks, PNG out.

The figures are composed from the renderer's arrays at the size they are
shown, in pixels (no plotting library, no resampling of renders).  Text is
FreeType through Pillow in DejaVu Sans (the Debian package
``fonts-dejavu-core``; else the copy matplotlib ships, else Pillow's own
default font); sizes are given in points at 100 pixels per inch, the scale
the figures always had.  Lines, rings and crosses are drawn antialiased at
sub-pixel positions from their distance fields (:class:`Marks`), with pixel
``(0, 0)`` the centre of the top-left pixel as everywhere in facelift.
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import numpy as np

__all__ = ["DPI", "px", "font", "Canvas", "hex_rgb8"]

#: Pixels per inch of the figures: a size in points is ``pt * DPI / 72`` pixels.
DPI = 100.0

_FONT_DIRS = ("/usr/share/fonts/truetype/dejavu",)
_FONT_FILES = {False: "DejaVuSans.ttf", True: "DejaVuSans-Bold.ttf"}


def px(points: float) -> float:
    """Points -> pixels at :data:`DPI`."""
    return points * DPI / 72.0


def _font_file(bold: bool) -> str | None:
    name = _FONT_FILES[bold]
    for d in _FONT_DIRS:
        p = Path(d) / name
        if p.is_file():
            return str(p)
    try:  # matplotlib's bundled copy of the same font, when it is installed
        import importlib.util

        spec = importlib.util.find_spec("matplotlib")
        if spec is not None and spec.origin:
            p = Path(spec.origin).parent / "mpl-data" / "fonts" / "ttf" / name
            if p.is_file():
                return str(p)
    except (ImportError, ValueError):  # pragma: no cover
        pass
    return None


@lru_cache(maxsize=64)
def font(points: float, bold: bool = False):
    """A FreeType font of ``points`` size (DejaVu Sans, see the module docstring)."""
    from PIL import ImageFont

    size = max(1, int(round(px(points))))
    path = _font_file(bold)
    if path is not None:
        return ImageFont.truetype(path, size)
    return ImageFont.load_default(size)  # pragma: no cover - Pillow's built-in font


def hex_rgb8(color) -> tuple[int, int, int]:
    """``"#rrggbb"`` or an (r, g, b) float triple in [0, 1] -> 8-bit RGB."""
    if isinstance(color, str):
        h = color.lstrip("#")
        return tuple(int(h[i:i + 2], 16) for i in (0, 2, 4))
    return tuple(int(round(255 * float(np.clip(c, 0, 1)))) for c in color)


class Canvas:
    """An RGB image being composed: paste pictures, write text, draw antialiased marks.

    ``Canvas(w, h)`` starts white.  Coordinates are pixels from the top-left
    corner; for marks, ``(0, 0)`` is the centre of the top-left pixel.
    """

    def __init__(self, width: int, height: int, background=(255, 255, 255)):
        from PIL import Image, ImageDraw

        self.image = Image.new("RGB", (int(width), int(height)), tuple(background))
        self._draw = ImageDraw.Draw(self.image)

    @property
    def size(self) -> tuple[int, int]:
        return self.image.size

    # ------------------------------------------------------------ pictures

    def paste(self, rgb, x: int, y: int) -> None:
        """Put an ``(h, w, 3) uint8`` array (or a PIL image) with its top-left corner at ``(x, y)``."""
        from PIL import Image

        im = rgb if isinstance(rgb, Image.Image) else Image.fromarray(np.asarray(rgb, np.uint8))
        self.image.paste(im, (int(x), int(y)))

    def marks(self, x: int, y: int, w: int, h: int):
        """A :class:`Marks` layer over the box ``(x, y, w, h)``; call its ``done()`` to put it down."""
        return Marks(self, x, y, w, h)

    # ------------------------------------------------------------ text

    def text_size(self, s: str, points: float, *, bold: bool = False) -> tuple[int, int]:
        """Width and height (ascent + descent) of one line, pixels."""
        f = font(points, bold)
        left, _, right, _ = f.getbbox(s)
        ascent, descent = f.getmetrics()
        return right - left, ascent + descent

    def text(self, x: float, y: float, s: str, points: float, *, bold: bool = False, color="#000000",
             anchor: str = "la", halo: float = 0.0, halo_color="#ffffff") -> None:
        """Write one line of text; ``anchor`` as Pillow's (``"la"`` left/ascender, ``"mm"`` middle/middle...).

        ``halo`` (pixels) draws a ``halo_color`` outline under the glyphs, to
        keep names readable over a photograph.
        """
        kw = {}
        if halo > 0:
            kw = {"stroke_width": max(1, int(round(halo))), "stroke_fill": hex_rgb8(halo_color)}
        self._draw.text((x, y), s, font=font(points, bold), fill=hex_rgb8(color), anchor=anchor, **kw)

    def lines(self, x: float, y: float, rows, points: float, *, bold: bool = False, color="#000000",
              align: str = "m", line_gap: float = 1.2, bottom: bool = False) -> None:
        """Several lines centred (``align="m"``), left- or right-aligned at ``x``.

        ``y`` is the top of the first line, or with ``bottom=True`` the
        baseline region's bottom of the last line.
        """
        step = px(points) * line_gap
        rows = list(rows)
        top = y - step * len(rows) if bottom else y
        for i, r in enumerate(rows):
            self.text(x, top + i * step, r, points, bold=bold, color=color, anchor=f"{align}a")

    def vertical_text(self, x: float, y: float, s: str, points: float, *, color="#000000") -> None:
        """Text turned 90 degrees counter-clockwise (read bottom to top), centred at ``(x, y)``."""
        from PIL import Image, ImageDraw

        f = font(points)
        left, top, right, bottom = f.getbbox(s)
        w, h = right - left + 2, bottom - top + 2
        layer = Image.new("L", (w, h), 0)
        ImageDraw.Draw(layer).text((1 - left, 1 - top), s, font=f, fill=255)
        layer = layer.rotate(90, expand=True)
        solid = Image.new("RGB", layer.size, hex_rgb8(color))
        self.image.paste(solid, (int(round(x - layer.size[0] / 2)), int(round(y - layer.size[1] / 2))), layer)

    # ------------------------------------------------------------ boxes

    def rect(self, x0, y0, x1, y1, *, fill=None, outline=None, width: int = 1) -> None:
        """Axis-aligned rectangle, corners inclusive (pixel indices)."""
        self._draw.rectangle([x0, y0, x1, y1], fill=None if fill is None else hex_rgb8(fill),
                             outline=None if outline is None else hex_rgb8(outline), width=width)

    def blend_rect(self, x0, y0, x1, y1, *, fill, alpha: float, outline=None) -> None:
        """A rectangle of ``fill`` at opacity ``alpha`` over what is there (a legend box)."""
        a = np.asarray(self.image)
        x0, y0, x1, y1 = (int(round(v)) for v in (x0, y0, x1, y1))
        sub = a[y0:y1 + 1, x0:x1 + 1].astype(np.float64)
        sub = alpha * np.asarray(hex_rgb8(fill), float) + (1 - alpha) * sub
        self.paste(np.round(sub).astype(np.uint8), x0, y0)
        if outline is not None:
            self.rect(x0, y0, x1, y1, outline=outline)

    # ------------------------------------------------------------ out

    def png(self, path, *, compress_level: int = 1) -> Path:
        """Write the canvas as PNG (atomically; no timestamp, so equal canvases give equal bytes)."""
        from facelift.viz.render import save_png

        save_png(path, np.asarray(self.image), compress_level=compress_level)
        return Path(path)


class Marks:
    """Antialiased lines, rings and crosses at sub-pixel positions over a box of a :class:`Canvas`.

    Each mark is drawn from its exact distance field: a pixel whose centre
    is at distance ``d`` from the mark's centre line is covered by
    ``clip(width / 2 + 1/2 - d, 0, 1)`` and blended by that coverage, so
    widths are true to a fraction of a pixel and positions are not rounded.
    Positions are relative to the box, pixel centres at integers; put the
    layer down with :meth:`done`.
    """

    def __init__(self, canvas: Canvas, x: int, y: int, w: int, h: int):
        self.canvas, self.x, self.y = canvas, int(x), int(y)
        self.a = np.array(np.asarray(canvas.image)[self.y:self.y + int(h), self.x:self.x + int(w)])

    def _window(self, lo, hi):
        """Pixel grids (X, Y) and the slice of the box covering ``lo``..``hi`` (or None if outside)."""
        h, w = self.a.shape[:2]
        x0, y0 = max(int(np.floor(lo[0])), 0), max(int(np.floor(lo[1])), 0)
        x1, y1 = min(int(np.ceil(hi[0])) + 1, w), min(int(np.ceil(hi[1])) + 1, h)
        if x0 >= x1 or y0 >= y1:
            return None
        Y, X = np.mgrid[y0:y1, x0:x1].astype(np.float64)
        return X, Y, (slice(y0, y1), slice(x0, x1))

    def _blend(self, sl, cover: np.ndarray, color) -> None:
        c = np.asarray(hex_rgb8(color), dtype=np.float64)
        sub = self.a[sl].astype(np.float64)
        self.a[sl] = np.round(sub + cover[..., None] * (c - sub)).astype(np.uint8)

    @staticmethod
    def _segment_cover(X, Y, p, q, width: float, butt: bool) -> np.ndarray:
        """Coverage of a stroke of ``width`` along ``p``-``q``: round ends, or flat ones at ``p`` and ``q``."""
        p, q = np.asarray(p, float), np.asarray(q, float)
        d = q - p
        L = float(np.hypot(*d))
        if L == 0:
            return np.clip(width / 2 + 0.5 - np.hypot(X - p[0], Y - p[1]), 0.0, 1.0)
        along = ((X - p[0]) * d[0] + (Y - p[1]) * d[1]) / L  # distance along the segment from p
        if butt:
            across = np.abs((X - p[0]) * d[1] - (Y - p[1]) * d[0]) / L
            inside = np.clip(0.5 + np.minimum(along, L - along), 0.0, 1.0)
            return np.clip(width / 2 + 0.5 - across, 0.0, 1.0) * inside
        t = np.clip(along / L, 0.0, 1.0)
        dist = np.hypot(X - (p[0] + t * d[0]), Y - (p[1] + t * d[1]))
        return np.clip(width / 2 + 0.5 - dist, 0.0, 1.0)

    def _segments(self, segs, color, width: float, *, butt: bool = False) -> None:
        pts = np.array([pt for s in segs for pt in s], float)
        r = width / 2 + 1
        win = self._window(pts.min(0) - r, pts.max(0) + r)
        if win is None:
            return
        X, Y, sl = win
        cover = np.max([self._segment_cover(X, Y, p, q, width, butt) for p, q in segs], axis=0)
        self._blend(sl, cover, color)

    def line(self, p, q, color, width: float) -> None:
        """A straight line from ``p`` to ``q`` (round ends)."""
        self._segments([(p, q)], color, width)

    def circle(self, c, radius: float, color, width: float) -> None:
        """A ring of ``radius`` (to the middle of the stroke) and stroke ``width``."""
        r = radius + width / 2 + 1
        win = self._window((c[0] - r, c[1] - r), (c[0] + r, c[1] + r))
        if win is None:
            return
        X, Y, sl = win
        d = np.abs(np.hypot(X - c[0], Y - c[1]) - radius)
        self._blend(sl, np.clip(width / 2 + 0.5 - d, 0.0, 1.0), color)

    def cross(self, c, half: float, color, width: float) -> None:
        """An ``x``: two diagonals reaching ``half`` along each axis from ``c``, flat ends (drawn as one mark)."""
        cx, cy = float(c[0]), float(c[1])
        self._segments([((cx - half, cy - half), (cx + half, cy + half)),
                        ((cx - half, cy + half), (cx + half, cy - half))], color, width, butt=True)

    def done(self) -> None:
        self.canvas.paste(self.a, self.x, self.y)
