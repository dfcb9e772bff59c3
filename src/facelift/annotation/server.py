"""The annotation server: a small HTTP server on 127.0.0.1 for one case.

Security (a local tool, but other local users and web pages exist): it binds
127.0.0.1 only, on a random free port; every request must carry the token
(``?token=...``, 32 random bytes, ``secrets.token_urlsafe``), compared in
constant time; the ``Host`` header must be the server's own address (no DNS
rebinding); bodies are limited to :data:`MAX_BODY` bytes.  A request that
fails any check gets a 4xx with a one-line JSON ``{"error": ...}`` and never
changes the case: 403 wrong token or host, 404 unknown path or camera, 400
malformed JSON, 413 body too large, 422 unknown CP or camera, non-finite or
out-of-image coordinates.
"""

from __future__ import annotations

import hmac
import json
import math
import secrets
import threading
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib import resources
from pathlib import Path
from urllib.parse import parse_qs, urlsplit

import numpy as np

__all__ = ["AnnotationServer", "check_points", "handler_class", "cp_descriptions", "template_points", "RequestError",
           "MAX_BODY"]

#: the largest request body accepted (bytes): 45 CPs x 100 photographs fit many times over
MAX_BODY = 1 << 20


class RequestError(Exception):
    def __init__(self, status: int, message: str):
        super().__init__(message)
        self.status = status


def check_points(doc, cameras: dict, cp_names) -> dict:
    """``{"points_2d": {camera: {cp: [u, v]}}}`` checked against the case; the clean ``points_2d``.

    Raises :class:`RequestError` (422) naming the first bad camera, CP or coordinate.
    """
    if not isinstance(doc, dict) or not isinstance(doc.get("points_2d"), dict):
        raise RequestError(400, "the body must be a JSON object with a 'points_2d' object")
    out = {}
    names = set(cp_names)
    for cam, pts in doc["points_2d"].items():
        if cam not in cameras:
            raise RequestError(422, f"points_2d.{cam}: unknown camera")
        if not isinstance(pts, dict):
            raise RequestError(422, f"points_2d.{cam}: must be an object of CP -> [u, v]")
        c = cameras[cam]
        out[cam] = {}
        for cp, uv in pts.items():
            if cp not in names:
                raise RequestError(422, f"points_2d.{cam}.{cp[:40]}: unknown CP")
            if (not isinstance(uv, list) or len(uv) != 2
                    or not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in uv)):
                raise RequestError(422, f"points_2d.{cam}.{cp}: must be [u, v] numbers")
            u, v = float(uv[0]), float(uv[1])
            if not (math.isfinite(u) and math.isfinite(v)):
                raise RequestError(422, f"points_2d.{cam}.{cp}: not finite")
            if not (-0.5 <= u <= c.width - 0.5 and -0.5 <= v <= c.height - 0.5):
                raise RequestError(422, f"points_2d.{cam}.{cp}: ({u:g}, {v:g}) is outside the {c.width}x{c.height} image")
            out[cam][cp] = [u, v]
    return out


class AnnotationServer:
    """Serve the annotation page of ``case_path`` on 127.0.0.1 (``port=0``: a random free port).

    ``detect=True`` pre-places the detections of CPs the user has not clicked.
    ``url`` holds the token; :meth:`serve_in_thread` / :meth:`shutdown` for tests, :meth:`serve_forever` for the CLI.
    """

    def __init__(self, case_path, *, port: int = 0, detect: bool = True):
        from facelift.io.case import load_case

        self.case = load_case(case_path, require_clicks=False)
        self.case_path = Path(self.case.path)
        self.token = secrets.token_urlsafe(32)
        self.lock = threading.Lock()
        self.clicks = {v: {cp: [float(x) for x in uv] for cp, uv in p.items()}
                       for v, p in self.case.raw.get("points_2d", {}).items()}
        self.detected, self.confidence = {}, {}
        if detect:
            from facelift.detection.detect import detect_case

            det = detect_case(self.case)
            self.detected, self.confidence = det.points_2d, det.confidence
        self.httpd = ThreadingHTTPServer(("127.0.0.1", port), _handler(self))
        self.port = self.httpd.server_address[1]
        self.url = f"http://127.0.0.1:{self.port}/?token={self.token}"
        self._thread = None

    # --------------------------------------------------------------- state
    def state(self) -> dict:
        T = self.case.template
        cams = {n: {"width": c.width, "height": c.height, "photo": f"/photo/{n}" if c.image else None}
                for n, c in self.case.cameras.items()}
        return {"case": self.case_path.name, "cameras": cams, "cps": list(T.cp_names),
                "descriptions": dict(zip(T.cp_names, cp_descriptions(T))), "template": template_points(T),
                "clicks": self.clicks, "detected": self.detected, "confidence": self.confidence}

    def reprojection(self, points_2d: dict) -> dict:
        """CP -> {camera: px} reprojection errors of ``points_2d`` triangulated (CPs in >= 2 views)."""
        from facelift.errors import FaceliftError
        from facelift.surgery.triangulate import triangulate_cps

        pts = {v: {cp: np.asarray(uv, float) for cp, uv in p.items()} for v, p in points_2d.items() if p}
        try:
            tri = triangulate_cps(self.case.cameras, pts, drop_frac=0)  # show every click's own error
        except FaceliftError as e:
            return {"error": str(e)}
        return {n: {v: (None if np.isnan(tri.errors[i, j]) else round(float(tri.errors[i, j]), 2))
                    for j, v in enumerate(tri.views)} for i, n in enumerate(tri.names)}

    def save(self, points_2d: dict) -> dict:
        from facelift.detection.detect import write_points

        with self.lock:
            path, backup = write_points(self.case_path, points_2d)
            self.clicks = points_2d
        return {"saved": path.name, "backup": backup.name, "clicks": sum(len(p) for p in points_2d.values())}

    # --------------------------------------------------------------- serving
    def serve_forever(self) -> None:
        try:
            self.httpd.serve_forever()
        finally:
            self.httpd.server_close()

    def serve_in_thread(self) -> "AnnotationServer":
        self._thread = threading.Thread(target=self.httpd.serve_forever, daemon=True)
        self._thread.start()
        return self

    def shutdown(self) -> None:
        self.httpd.shutdown()
        self.httpd.server_close()


def template_points(T) -> dict:
    """The template for the page's small 3D view: vertices and CPs in a frame x right, y up, z toward the viewer
    (the template's ``up`` and ``front``), centred, unit half-height; rounded to 1e-3."""
    up = np.asarray(T.up, float)
    front = np.asarray(T.front, float)
    right = np.cross(up, front)
    B = np.stack([right, up, front])  # rows: the page's axes
    V = np.asarray(T.mesh.V) @ B.T
    c = 0.5 * (V.min(0) + V.max(0))
    s = 0.5 * float(np.ptp(V[:, 1])) or 1.0
    P = np.round((V - c) / s, 3)
    C = np.round((np.asarray(T.cp_positions()) @ B.T - c) / s, 3)
    return {"vertices": P.tolist(), "cps": C.tolist()}


def cp_descriptions(T) -> list[str]:
    try:
        doc = json.loads(Path(T.path).read_text())
        return [doc["control_points"][n].get("description", "") for n in T.cp_names]
    except Exception:  # a template without descriptions: names only
        return [""] * len(T.cp_names)


def _static(name: str) -> bytes:
    return resources.files("facelift.annotation").joinpath("static", name).read_bytes()


_TYPES = {"annotate.html": "text/html; charset=utf-8", "annotate.js": "text/javascript; charset=utf-8",
          "annotate.css": "text/css; charset=utf-8", "template.html": "text/html; charset=utf-8",
          "template.js": "text/javascript; charset=utf-8"}


def handler_class(srv, get, post):
    """A request handler for ``srv`` (with ``port`` and ``token``): the checks of the module docstring, then
    ``get(handler, path)`` / ``post(handler, path)``; both raise :class:`RequestError` for a 4xx.
    ``/static/*`` (code, no data) needs no token."""

    class Handler(BaseHTTPRequestHandler):
        server_version = "facelift-annotate"

        def log_message(self, fmt, *args):  # quiet: the terminal shows the URL, not every request
            pass

        def send(self, status: int, body: bytes, ctype: str) -> None:
            self.send_response(status)
            self.send_header("Content-Type", ctype)
            self.send_header("Content-Length", str(len(body)))
            self.send_header("Cache-Control", "no-store")
            self.send_header("X-Content-Type-Options", "nosniff")
            self.send_header("Content-Security-Policy", "default-src 'self'; img-src 'self'; style-src 'self'")
            self.end_headers()
            self.wfile.write(body)

        def json_reply(self, status: int, obj) -> None:
            self.send(status, json.dumps(obj).encode(), "application/json")

        def static(self, name: str) -> None:
            self.send(200, _static(name), _TYPES[name])

        def _host(self) -> None:
            if self.headers.get("Host", "") not in (f"127.0.0.1:{srv.port}", f"localhost:{srv.port}"):
                raise RequestError(403, "wrong Host header")

        def _check(self) -> str:
            url = urlsplit(self.path)
            self._host()
            tok = parse_qs(url.query).get("token", [""])[0]
            if not hmac.compare_digest(tok.encode(), srv.token.encode()):
                raise RequestError(403, "wrong or missing token")
            return url.path

        def body(self):
            try:
                n = int(self.headers.get("Content-Length", ""))
            except ValueError:
                raise RequestError(411, "Content-Length required") from None
            if n < 0 or n > MAX_BODY:
                raise RequestError(413, f"body larger than {MAX_BODY} bytes")
            raw = self.rfile.read(n)
            try:
                return json.loads(raw, parse_constant=lambda c: float("nan"))
            except (ValueError, UnicodeDecodeError):
                raise RequestError(400, "malformed JSON") from None

        def _guard(self, fn):
            try:
                fn()
            except RequestError as e:
                self.close_connection = True
                self.json_reply(e.status, {"error": str(e)})
            except Exception as e:  # never a traceback to the page; nothing is written
                self.json_reply(500, {"error": f"{type(e).__name__}: {str(e)[:200]}"})

        def do_GET(self):
            def go():
                url = urlsplit(self.path)
                if url.path.startswith("/static/") and url.path[8:] in _TYPES:
                    self._host()
                    return self.static(url.path[8:])
                return get(self, self._check())
            self._guard(go)

        def do_POST(self):
            self._guard(lambda: post(self, self._check()))

    return Handler



def photo_bytes(path: Path) -> tuple[bytes, str]:
    """``(bytes, content type)`` of a photograph as the page shows it: its stored pixels, which facelift's cameras
    and clicks use.  A browser turns a photo by its EXIF orientation tag; one that carries a tag other than 1 is
    sent as a PNG of its stored pixels without it (``load_case`` says so once per case), any other as its file."""
    from PIL import Image

    from facelift.io.images import exif_orientation

    with Image.open(path) as im:
        tagged = exif_orientation(im) not in (1, None)
        if tagged:
            import io

            buf = io.BytesIO()
            im.convert("RGB").save(buf, format="PNG")
            return buf.getvalue(), "image/png"
    return path.read_bytes(), "image/png" if path.suffix.lower() == ".png" else "image/jpeg"


def _handler(srv: AnnotationServer):
    def get(h, path):
        if path == "/":
            return h.static("annotate.html")
        if path == "/api/state":
            return h.json_reply(200, srv.state())
        if path.startswith("/photo/"):
            cam = srv.case.cameras.get(path[7:])
            if cam is None or not cam.image:
                raise RequestError(404, "no such photograph")
            return h.send(200, *photo_bytes(Path(cam.image)))
        raise RequestError(404, "no such page")

    def post(h, path):
        if path not in ("/api/save", "/api/reprojection"):
            raise RequestError(404, "no such endpoint")
        pts = check_points(h.body(), srv.case.cameras, srv.case.template.cp_names)
        if path == "/api/save":
            return h.json_reply(200, srv.save(pts))
        return h.json_reply(200, srv.reprojection(pts))

    return handler_class(srv, get, post)
