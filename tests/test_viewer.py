"""The interactive viewer: payload checks in Python, and the page for real in headless Chromium.

The browser tests need the Debian packages ``chromium`` and ``chromium-driver``
and the PyPI package ``selenium``; they fail (never skip) when one is missing,
with a message that says what to install.  Chromium runs with a proxy that
does not exist, so any network access would show up as a console error.
"""

from __future__ import annotations

import io
import json
import re
import shutil
import time
from pathlib import Path

import numpy as np
import pytest
import trimesh

from facelift.errors import InputError
from facelift.geometry.mesh import Mesh
from facelift.viz.viewer import CHROMIUM_FLAGS as VIEWER_FLAGS
from facelift.viz.viewer import (KIND_COLORS, error_range, error_ticks, open_viewer, screenshot, viewer_payload,
                             write_viewer)

CP_NAMES = ("nose_tip", "eye_l_outer", "eye_r_outer", "mouth_l")


# ---------------------------------------------------------------- fixtures

def _fixture():
    """Icosphere body (before) and a result with a nose bump, regions, CPs and fake errors (z up, face to -y)."""
    s = trimesh.creation.icosphere(subdivisions=3, radius=0.1)
    V = np.asarray(s.vertices)
    F = np.asarray(s.faces)
    before = Mesh(V * 0.97, F)
    nose = np.array([0.0, -0.1, 0.0])
    d = np.linalg.norm(V - nose, axis=1)
    after = Mesh(V + (V / 0.1) * 0.025 * np.exp(-(d / 0.03) ** 2)[:, None], F)
    c = V[F].mean(1)
    kind = np.zeros(len(F), np.int8)
    front = c[:, 1] < -0.05
    kind[front] = 1
    kind[front & (np.abs(c[:, 2] + 0.06) < 0.01)] = 2
    kind[front & (c[:, 0] > 0.05)] = 3

    def at(p):
        return after.V[int(np.argmin(np.linalg.norm(V - p, axis=1)))]

    lm = {"nose_tip": at(nose), "eye_l_outer": at([0.045, -0.085, 0.035]), "eye_r_outer": at([-0.045, -0.085, 0.035]),
          "mouth_l": at([0.03, -0.09, -0.04])}
    err_after = np.where(V[:, 1] < 0, 2.0 + 20 * np.abs(V[:, 0]), np.nan)
    err_before = 40 * np.abs(V[:, 2])
    return dict(after=after, before=before, face_kind=kind, landmarks=lm, error_after=err_after, error_before=err_before)


@pytest.fixture(scope="module")
def fx():
    return _fixture()


@pytest.fixture(scope="module")
def viewer_html(tmp_path_factory, fx):
    return write_viewer(tmp_path_factory.mktemp("viewer") / "viewer.html", title="icosphere <test>", **fx)


@pytest.fixture(scope="module")
def bare_html(tmp_path_factory, fx):
    return write_viewer(tmp_path_factory.mktemp("bare") / "viewer.html", after=fx["after"])


# ---------------------------------------------------------------- Python side

def test_file_is_self_contained(viewer_html):
    text = viewer_html.read_text()
    assert not re.search(r"""(src|href)\s*=\s*["']?\s*(https?:)?//""", text), "external resource reference"
    assert "http://" not in text and "https://" not in text
    assert "<script src" not in text
    # the title is escaped, the data element is intact
    assert "icosphere &lt;test&gt;" in text
    m = re.search(r'<script id="facelift-data" type="application/json">(.*?)</script>', text, re.S)
    doc = json.loads(m.group(1))
    assert doc["after"]["n"] == 642 and doc["after"]["m"] == 1280
    assert doc["cps"]["names"] == list(CP_NAMES)
    assert doc["kinds"]["colors"] == list(KIND_COLORS)


def test_payload_round_trips_arrays(fx):
    import base64

    doc = viewer_payload(**fx)
    a = doc["after"]
    V = np.frombuffer(base64.b64decode(a["V"]["b64"]), "<f4").reshape(3, -1).T
    F = np.frombuffer(base64.b64decode(a["F"]["b64"]), "<u2").reshape(3, -1).T
    np.testing.assert_allclose(V, fx["after"].V, atol=1e-7)
    np.testing.assert_array_equal(F, fx["after"].F)
    k = np.frombuffer(base64.b64decode(a["kind"]["b64"]), "i1")
    np.testing.assert_array_equal(k, fx["face_kind"])
    assert a["kind_counts"] == np.bincount(fx["face_kind"], minlength=4).tolist()
    e = np.frombuffer(base64.b64decode(a["err"]["b64"]), "<f4")
    assert np.array_equal(np.isnan(e), np.isnan(fx["error_after"]))
    # CP markers are lifted off the surface along the normal, by less than two mean edges
    X = np.frombuffer(base64.b64decode(doc["cps"]["X"]["b64"]), "<f4").reshape(3, -1).T
    lift = np.linalg.norm(X - np.array([fx["landmarks"][n] for n in CP_NAMES]), axis=1)
    assert np.all(lift > 0) and np.all(lift < 0.02)
    # the face looks to -y (the mask's mean normal), orthogonal to up
    np.testing.assert_allclose(doc["front"], [0, -1, 0], atol=0.05)
    assert doc["error"]["max_mm"] == error_range(fx["error_after"], fx["error_before"])


def test_size_is_the_raw_arrays_in_base64():
    """The payload is the typed arrays in base64 (4/3 of the raw bytes) and little else."""
    for sub, idx in ((5, 2), (7, 4)):  # 10242 vertices -> uint16 indices; 163842 -> uint32
        s = trimesh.creation.icosphere(subdivisions=sub)
        m = Mesh(s.vertices, s.faces)
        doc = viewer_payload(after=m, face_kind=np.zeros(m.n_faces, np.int8))
        raw = 12 * m.n_vertices + 3 * idx * m.n_faces + m.n_faces
        n = len(json.dumps(doc))
        assert raw * 4 / 3 < n < raw * 4 / 3 * 1.01 + 4000, (sub, n, raw)
        if sub == 7:  # 327k triangles: 8.4 MB; a 150k-triangle result is about 3.8 MB
            assert n / m.n_faces < 26


def test_error_scale():
    assert error_range(np.array([0.1, 0.5, 3.7])) == 4.0
    assert error_range(np.array([6.2])) == 8.0
    assert error_range(None, np.array([np.nan, 0.045])) == pytest.approx(0.05)
    assert error_range(np.array([np.nan])) == 1.0
    assert error_range(np.r_[np.linspace(0, 2.0, 96), np.full(4, 40.0)], q=95.0) == 2.0  # the face, not the pockets


def test_error_scale_can_be_given(fx):
    """facelift eval gives the viewer the heat map figure's scale, so the two agree."""
    p = viewer_payload(**fx, error_max_mm=2.5)
    assert p["error"]["max_mm"] == 2.5 and p["error"]["ticks"][-1] == 2.5
    assert viewer_payload(**fx)["error"]["max_mm"] == error_range(fx["error_after"], fx["error_before"])
    assert error_ticks(5.0) == [0.0, 1.0, 2.0, 3.0, 4.0, 5.0]
    for m in (1.5, 2.5, 3.0, 4.0, 6.0, 8.0, 0.3):
        t = error_ticks(m)
        assert t[0] == 0 and t[-1] == pytest.approx(m) and 3 <= len(t) <= 7, (m, t)


def test_bad_inputs_name_the_field(fx, tmp_path):
    with pytest.raises(InputError, match="face_kind"):
        write_viewer(tmp_path / "v.html", after=fx["after"], face_kind=np.zeros(3, np.int8))
    with pytest.raises(InputError, match="face 0 is 7"):
        write_viewer(tmp_path / "v.html", after=fx["after"], face_kind=np.full(fx["after"].n_faces, 7))
    with pytest.raises(InputError, match="error_after"):
        write_viewer(tmp_path / "v.html", after=fx["after"], error_after=np.zeros(5))
    with pytest.raises(InputError, match="error_before given without"):
        write_viewer(tmp_path / "v.html", after=fx["after"], error_before=np.zeros(5))
    with pytest.raises(InputError, match="landmark 'x'"):
        write_viewer(tmp_path / "v.html", after=fx["after"], landmarks={"x": [0, np.nan, 0]})
    assert list(tmp_path.iterdir()) == []  # nothing half-written


def test_atomic_write_leaves_no_temporary(fx, tmp_path):
    p = write_viewer(tmp_path / "sub" / "viewer.html", after=fx["after"])
    assert p == tmp_path / "sub" / "viewer.html"
    assert [q.name for q in p.parent.iterdir()] == ["viewer.html"]


def _doc(path: Path) -> dict:
    return json.loads(re.search(r'type="application/json">(.*?)</script>', path.read_text(), re.S).group(1))


def test_open_viewer_builds_from_outdir(fx, tmp_path):
    """An output folder of `facelift run` (units cm) without viewer.html: it is built, in metres."""
    import base64

    from facelift.io.meshes import write_mesh

    after = fx["after"]
    write_mesh(tmp_path / "result.ply", after.with_(V=after.V * 100))
    write_mesh(tmp_path / "input_body.ply", fx["before"].with_(V=fx["before"].V * 100))
    np.save(tmp_path / "face_kind.npy", fx["face_kind"])
    (tmp_path / "landmarks.json").write_text(json.dumps({"facelift_landmarks": 1, "units": "cm", "landmarks": {
        "nose_tip": {"vertex": 5, "xyz": (after.V[5] * 100).tolist(), "external": True},
        "chin": {"xyz": [0.0, -5.0, -8.0]}}}))
    (tmp_path / "report.json").write_text(json.dumps({"case": "/x/subject_3/case.json", "units": "cm",
                                                      "place": {"up": [0, 0, 1]}}))
    p = open_viewer(tmp_path, browser=False)
    assert p == (tmp_path / "viewer.html").resolve() and p.is_file()
    doc = _doc(p)
    assert doc["title"] == "subject_3"
    assert doc["cps"]["names"] == ["nose_tip", "chin"]
    np.testing.assert_allclose(doc["cps"]["xyz_mm"][1], [0.0, -50.0, -80.0])
    V = np.frombuffer(base64.b64decode(doc["after"]["V"]["b64"]), "<f4").reshape(3, -1).T
    np.testing.assert_allclose(V, after.V, atol=1e-6)  # back in metres
    assert doc["before"]["n"] == fx["before"].n_vertices and doc["after"]["kind_counts"][1] > 0
    assert open_viewer(p, browser=False) == p  # an HTML file opens as is
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(InputError, match="no viewer.html and no result.ply"):
        open_viewer(empty, browser=False)
    with pytest.raises(InputError, match="no such folder"):
        open_viewer(tmp_path / "missing", browser=False)


def test_rebuild_viewer_adds_error_maps(fx, tmp_path):
    from facelift.io.meshes import write_mesh
    from facelift.viz.viewer import rebuild_viewer

    write_mesh(tmp_path / "result.ply", fx["after"])
    write_mesh(tmp_path / "input_body.ply", fx["before"])
    doc = _doc(rebuild_viewer(tmp_path, error_after=fx["error_after"], error_before=fx["error_before"]))
    assert doc["after"]["err_stats"]["n"] == int(np.isfinite(fx["error_after"]).sum())
    assert doc["before"]["err_stats"] is not None and doc["error"]["max_mm"] > 0


# ---------------------------------------------------------------- the page in headless Chromium

CHROMIUM_FLAGS = [*VIEWER_FLAGS,
                  "--proxy-server=127.0.0.1:9",  # no network: any request fails loudly
                  "--window-size=1000,720", "--force-device-scale-factor=1"]


def _find(names, paths):
    for n in names:
        w = shutil.which(n)
        if w:
            return w
    for p in paths:
        if Path(p).is_file():
            return p
    return None


@pytest.fixture(scope="module")
def browser(tmp_path_factory):
    try:
        from selenium import webdriver
        from selenium.webdriver.chrome.service import Service
    except ImportError:
        pytest.fail("the viewer tests need selenium: pip install selenium", pytrace=False)
    chrome = _find(["chromium", "chromium-browser"], ["/usr/bin/chromium", "/usr/lib/chromium/chromium"])
    driver = _find(["chromedriver"], ["/usr/bin/chromedriver", "/usr/lib/chromium/chromedriver"])
    if chrome is None or driver is None:
        pytest.fail("the viewer tests need headless Chromium and its driver: apt-get install chromium chromium-driver "
                    f"(found chromium={chrome}, chromedriver={driver})", pytrace=False)
    opts = webdriver.ChromeOptions()
    opts.binary_location = chrome
    for a in CHROMIUM_FLAGS:
        opts.add_argument(a)
    opts.add_argument(f"--user-data-dir={tmp_path_factory.mktemp('chromium-profile')}")
    opts.set_capability("goog:loggingPrefs", {"browser": "ALL", "performance": "ALL"})
    d = webdriver.Chrome(service=Service(driver), options=opts)
    d.set_script_timeout(30)
    try:
        yield d
    finally:
        d.quit()


def _open(d, path: Path, timeout=20.0):
    d.get_log("browser")  # drop entries of earlier pages
    d.get_log("performance")
    d.get(path.resolve().as_uri())
    return _settle(d, 0, timeout=timeout)


def _settle(d, after_frame: int, timeout=20.0) -> int:
    """Wait until a full-quality frame newer than ``after_frame`` is on screen; return its number."""
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        st = d.execute_script("var b = document.body; return b ? [b.dataset.ready || '', b.dataset.frame || '0', b.dataset.quality || ''] : null")
        if st and st[0] == "1" and int(st[1]) > after_frame and st[2] == "full":
            return int(st[1])
        time.sleep(0.05)
    logs = d.get_log("browser")
    raise AssertionError(f"the viewer did not draw a full frame within {timeout} s (state {st}; console {logs})")


def _canvas_image(d) -> np.ndarray:
    """What WebGL drew: a screenshot of the canvas with the HTML overlays (legend, hints) hidden."""
    from PIL import Image

    el = d.find_element("id", "gl")
    d.execute_script("document.querySelectorAll('.overlay').forEach(function (e) { e.style.visibility = 'hidden'; })")
    try:
        png = el.screenshot_as_png
    finally:
        d.execute_script("document.querySelectorAll('.overlay').forEach(function (e) { e.style.visibility = ''; })")
    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=np.float64)


def _frame(d) -> int:
    return int(d.execute_script("return +document.body.dataset.frame"))


def _click(d, button_id) -> np.ndarray:
    f = _frame(d)
    d.find_element("id", button_id).click()
    _settle(d, f)
    return _canvas_image(d)


def _severe(logs):
    return [e for e in logs if e.get("level") == "SEVERE"]


def test_page_loads_offline_without_console_errors(browser, viewer_html):
    _open(browser, viewer_html)
    logs = browser.get_log("browser")
    assert not _severe(logs), f"console errors: {_severe(logs)}"
    # no network request other than the file itself (performance log = DevTools network events)
    urls = []
    for e in browser.get_log("performance"):
        msg = json.loads(e["message"])["message"]
        if msg.get("method") == "Network.requestWillBeSent":
            urls.append(msg["params"]["request"]["url"])
    assert viewer_html.resolve().as_uri() in urls
    remote = [u for u in urls if u.startswith(("http:", "https:", "ws:", "wss:", "ftp:"))]
    assert not remote, f"the page fetched {remote}"
    st = json.loads(browser.execute_script("return document.body.dataset.state"))
    assert st == {"mesh": "after", "color": "regions", "wire": False, "cps": True, "labels": False}
    assert browser.execute_script("return window.faceliftViewer.renderer")  # WebGL 2 context came up


def test_canvas_is_not_blank(browser, viewer_html):
    _open(browser, viewer_html)
    img = _canvas_image(browser)
    h, w, _ = img.shape
    assert h > 300 and w > 500
    bg = np.median(np.concatenate([img[:5, :5].reshape(-1, 3), img[-5:, -5:].reshape(-1, 3)]), axis=0)
    covered = np.abs(img - bg).sum(-1) > 30
    assert 0.08 < covered.mean() < 0.8, covered.mean()  # the sphere fills part of the view
    assert img[covered].std(axis=0).mean() > 8  # shaded, not a flat silhouette
    # the mask colour (orange) is on screen in the Regions mode
    orange = np.array([int(KIND_COLORS[1][i:i + 2], 16) for i in (1, 3, 5)], float)
    hue = img[covered] / np.maximum(img[covered].sum(-1, keepdims=True), 1)
    assert (np.abs(hue - orange / orange.sum()).sum(-1) < 0.06).mean() > 0.05


def test_toggles_change_the_drawing(browser, viewer_html):
    _open(browser, viewer_html)
    base = _canvas_image(browser)

    def diff(a, b):
        return float(np.abs(a - b).mean())

    wire = _click(browser, "btn-wire")
    assert diff(wire, base) > 1.0, "the wireframe toggle did not change the picture"
    back = _click(browser, "btn-wire")
    assert diff(back, base) < 0.2 * diff(wire, base), "toggling the wireframe off did not restore the picture"

    before = _click(browser, "btn-before")
    assert diff(before, base) > 1.0, "the before/after toggle did not change the picture"
    assert json.loads(browser.execute_script("return document.body.dataset.state"))["mesh"] == "before"
    after = _click(browser, "btn-after")
    assert diff(after, base) < 0.2 * diff(before, base)

    err = _click(browser, "btn-error")
    assert diff(err, base) > 1.0, "the error toggle did not change the picture"
    assert browser.find_element("id", "colorbar").is_displayed()
    assert "error" in browser.find_element("id", "legend").text
    logs = browser.get_log("browser")
    assert not _severe(logs), _severe(logs)


def test_control_point_names_on_hover(browser, viewer_html):
    from selenium.webdriver.common.action_chains import ActionChains

    _open(browser, viewer_html)
    names = browser.execute_script("return window.faceliftViewer.controlPoints")
    assert names == list(CP_NAMES)
    canvas = browser.find_element("id", "gl")
    size = canvas.size
    for name in ("nose_tip", "eye_l_outer"):
        p = browser.execute_script("return window.faceliftViewer.screenOf(arguments[0])", name)
        assert p and p["facing"], f"{name} is not visible in the initial view: {p}"
        ActionChains(browser).move_to_element_with_offset(canvas, int(round(p["x"] - size["width"] / 2)),
                                                          int(round(p["y"] - size["height"] / 2))).perform()
        tip = browser.find_element("id", "tip")
        t0 = time.monotonic()
        while not (tip.is_displayed() and name in tip.text) and time.monotonic() - t0 < 5:
            time.sleep(0.05)
        assert tip.is_displayed() and name in tip.text, f"hovering {name} shows {tip.text!r}"
        assert "mm" in tip.text
    # "Names" writes every facing CP's name
    _click(browser, "btn-labels")
    labels = browser.execute_script(
        "return Array.from(document.querySelectorAll('#labels span')).filter(s => s.style.display !== 'none').map(s => s.textContent)")
    assert "nose_tip" in labels


def test_minimal_viewer(browser, bare_html):
    """Only the result: the page still works, and the toggles without data are disabled."""
    _open(browser, bare_html)
    assert not _severe(browser.get_log("browser"))
    for b in ("btn-before", "btn-error", "btn-cps", "btn-labels"):
        assert not browser.find_element("id", b).is_enabled(), b
    base = _canvas_image(browser)
    assert base.std(axis=(0, 1)).mean() > 5
    wire = _click(browser, "btn-wire")
    assert np.abs(wire - base).mean() > 1.0


def test_orbit_and_zoom_with_the_mouse(browser, viewer_html):
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.actions.wheel_input import ScrollOrigin

    _open(browser, viewer_html)
    canvas = browser.find_element("id", "gl")
    cam0 = browser.execute_script("return Object.assign({}, window.faceliftViewer.camera())")
    base = _canvas_image(browser)
    f = _frame(browser)
    ActionChains(browser).move_to_element(canvas).click_and_hold().move_by_offset(60, 0).move_by_offset(60, 20).release().perform()
    f = _settle(browser, f)
    cam1 = browser.execute_script("return Object.assign({}, window.faceliftViewer.camera())")
    assert cam1["az"] < cam0["az"] - 0.5 and cam1["el"] > cam0["el"]  # dragging right turns the model to the right
    assert np.abs(_canvas_image(browser) - base).mean() > 1.0
    ActionChains(browser).scroll_from_origin(ScrollOrigin.from_element(canvas), 0, 300).perform()
    _settle(browser, f)
    cam2 = browser.execute_script("return Object.assign({}, window.faceliftViewer.camera())")
    assert cam2["dist"] > 1.3 * cam1["dist"]  # wheel down zooms out
    assert not _severe(browser.get_log("browser"))


def _view(d, changes: dict, *, dist=None, az=None) -> np.ndarray:
    """The canvas after ``set(changes)`` with the camera at ``dist`` (scene units) and azimuth ``az`` (radians)."""
    f = _frame(d)
    d.execute_script("var v = window.faceliftViewer, c = v.camera(); if (arguments[1] !== null) c.dist = arguments[1];"
                     "if (arguments[2] !== null) c.az = arguments[2]; v.set(arguments[0]);", changes, dist, az)
    _settle(d, f)
    return _canvas_image(d)


def test_control_points_do_not_show_through_the_head(browser, viewer_html):
    """Review finding: CP markers drawn through the head (a depth bias of a fixed share of the depth range, with the
    near plane a hair from the eye once the camera is inside the scene's sphere).  Seen from behind, close up, the
    markers change no pixel; from the front they do."""
    _open(browser, viewer_html)
    az0 = browser.execute_script("return window.faceliftViewer.camera().az")
    R = browser.execute_script("return window.faceliftViewer.camera().dist")
    for dist in (0.65 * R, R):  # 0.65: the eye inside the scene's bounding sphere, yet outside the head
        back_on = _view(browser, {"cps": True}, dist=dist, az=az0 + np.pi)
        back_off = _view(browser, {"cps": False}, dist=dist, az=az0 + np.pi)
        assert np.abs(back_on - back_off).max() < 1, f"markers seen through the head from behind (dist {dist:.3g})"
        front_on = _view(browser, {"cps": True}, dist=dist, az=az0)
        front_off = _view(browser, {"cps": False}, dist=dist, az=az0)
        assert (np.abs(front_on - front_off).max(-1) > 40).sum() > 50, "no marker drawn from the front"
    assert not _severe(browser.get_log("browser"))


def test_screenshot_helper(browser, viewer_html, tmp_path):
    """facelift.viz.viewer.screenshot: the window's inner size and the applied state."""
    from PIL import Image

    p = screenshot(viewer_html, tmp_path / "shot.png", size=(900, 600), state={"wire": True}, hover="nose_tip")
    with Image.open(p) as im:
        assert im.size == (900, 600)
        a = np.asarray(im.convert("RGB"), dtype=np.float64)
    assert a.std(axis=(0, 1)).mean() > 10
    # the wireframe is on: many dark edge pixels on the mesh
    assert (a.max(-1) < 70).mean() > 0.006  # 0.019 with, 0.002 without (measured)


# ---------------------------------------------------------------- hostile names

HOSTILE_CP = '<img src=x onerror="window.__pwned=1">'
HOSTILE_TITLE = "</title><script>window.__pwned=2</script><!--"


@pytest.fixture(scope="module")
def hostile_html(tmp_path_factory, fx):
    lm = {(HOSTILE_CP if n == "nose_tip" else n): x for n, x in fx["landmarks"].items()}
    return write_viewer(tmp_path_factory.mktemp("hostile") / "viewer.html", after=fx["after"], face_kind=fx["face_kind"],
                        landmarks=lm, title=HOSTILE_TITLE)


def test_hostile_names_stay_data_in_the_file(hostile_html):
    """The title is escaped by the template; names in the data cannot end the data element or open a comment."""
    text = hostile_html.read_text()
    assert "<script>window.__pwned" not in text and "<img src=x" not in text and "<!--" not in text
    assert "<title>&lt;/title&gt;&lt;script&gt;window.__pwned=2&lt;/script&gt;&lt;!-- · facelift viewer</title>" in text
    assert text.count("<script") == 2  # the data element and the viewer's own script, nothing else
    doc = _doc(hostile_html)
    assert doc["cps"]["names"][0] == HOSTILE_CP and doc["title"] == HOSTILE_TITLE


def test_hostile_names_are_text_in_the_browser(browser, hostile_html):
    """Hovering a CP named like markup shows the name as text and runs nothing."""
    from selenium.webdriver.common.action_chains import ActionChains

    _open(browser, hostile_html)
    assert browser.title == HOSTILE_TITLE + " · facelift viewer"
    assert browser.execute_script("return window.faceliftViewer.controlPoints")[0] == HOSTILE_CP
    canvas = browser.find_element("id", "gl")
    size = canvas.size
    p = browser.execute_script("return window.faceliftViewer.screenOf(arguments[0])", HOSTILE_CP)
    assert p and p["facing"], p
    ActionChains(browser).move_to_element_with_offset(canvas, int(round(p["x"] - size["width"] / 2)),
                                                      int(round(p["y"] - size["height"] / 2))).perform()
    tip = browser.find_element("id", "tip")
    t0 = time.monotonic()
    while not (tip.is_displayed() and HOSTILE_CP in tip.text) and time.monotonic() - t0 < 5:
        time.sleep(0.05)
    assert HOSTILE_CP in tip.text, tip.text  # the literal name
    assert not tip.find_elements("tag name", "img")
    _click(browser, "btn-labels")
    time.sleep(0.3)
    assert browser.execute_script("return window.__pwned") is None
    assert not _severe(browser.get_log("browser"))


# ---------------------------------------------------------------- texture (issue 14)

@pytest.fixture(scope="module")
def textured_html(tmp_path_factory, fx):
    """The fixture result with spherical corner UVs and a red/blue atlas (top rows red: v up, so the upper half)."""
    m = fx["after"]
    P = m.V[m.F]
    u = 0.5 + np.arctan2(P[..., 1], P[..., 0]) / (2 * np.pi)
    v = 0.5 + np.arcsin(np.clip(P[..., 2] / np.linalg.norm(P, axis=-1), -1, 1)) / np.pi
    img = np.zeros((64, 128, 3), np.uint8)
    img[:32] = (230, 20, 20)
    img[32:] = (20, 20, 230)
    return write_viewer(tmp_path_factory.mktemp("textured") / "viewer.html", title="textured",
                        texture={"uv": np.stack([u, v], -1), "image": img}, **fx)


def _texture_ready(d, timeout=20.0):
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        if d.execute_script("return document.body.dataset.texture || ''") == "ready":
            return
        time.sleep(0.05)
    raise AssertionError(f"the texture did not load within {timeout} s (console {d.get_log('browser')})")


def test_texture_toggle_changes_the_canvas(browser, textured_html, viewer_html):
    _open(browser, textured_html)
    _texture_ready(browser)
    f = _frame(browser)
    browser.execute_script("window.faceliftViewer.set({})")  # a fresh frame, surely after the atlas is on the GPU
    _settle(browser, f)
    assert not _severe(browser.get_log("browser"))
    st = json.loads(browser.execute_script("return document.body.dataset.state"))
    assert st["color"] == "texture"  # a textured run opens on its texture
    tex = _canvas_image(browser)
    bg = np.median(np.concatenate([tex[:5, :5].reshape(-1, 3), tex[-5:, -5:].reshape(-1, 3)]), axis=0)
    cov = np.abs(tex - bg).sum(-1) > 30
    r, b = tex[..., 0] - tex[..., 2], tex[..., 2] - tex[..., 0]
    # both colours on the sphere, red above blue (v up: the atlas's top rows texture the upper hemisphere, z up)
    red, blue = cov & (r > 60), cov & (b > 60)
    assert red.sum() > 0.1 * cov.sum() and blue.sum() > 0.1 * cov.sum()
    assert np.nonzero(red)[0].mean() + 20 < np.nonzero(blue)[0].mean()
    reg = _click(browser, "btn-regions")
    assert float(np.abs(reg - tex).mean()) > 2.0, "the Regions button did not change the textured picture"
    back = _click(browser, "btn-texture")
    assert float(np.abs(back - tex).mean()) < 0.2 * float(np.abs(reg - tex).mean())
    # an untextured page: the Texture button is disabled and says why
    _open(browser, viewer_html)
    btn = browser.find_element("id", "btn-texture")
    assert not btn.is_enabled() and "facelift texture" in btn.get_attribute("title")


# ---------------------------------------------------------------- expressions (issue 15)

def _morphs(after):
    """Blendshapes on the fixture: ``jawOpen`` pulls the lower front (the chin) down and in, ``browInnerUp``
    lifts the upper front; neither reaches the back of the sphere."""
    from facelift.animation.blendshapes import Blendshapes

    V = after.V
    chin = np.flatnonzero((V[:, 1] < -0.05) & (V[:, 2] < -0.03))
    brow = np.flatnonzero((V[:, 1] < -0.05) & (V[:, 2] > 0.05))
    idx = {"jawOpen": chin, "browInnerUp": brow, "tongueOut": np.zeros(0, np.int64)}
    delta = {"jawOpen": np.tile([0.0, 0.01, -0.03], (len(chin), 1)), "browInnerUp": np.tile([0.0, 0.0, 0.01], (len(brow), 1)),
             "tongueOut": np.zeros((0, 3))}
    return Blendshapes(("browInnerUp", "jawOpen", "tongueOut"), idx, delta, after.n_vertices)


@pytest.fixture(scope="module")
def morph_html(tmp_path_factory, fx):
    return write_viewer(tmp_path_factory.mktemp("morphs") / "viewer.html", morphs=_morphs(fx["after"]), **fx)


def test_morph_block_lists_key_targets_first(fx, tmp_path):
    from facelift.viz.viewer import morph_block

    bs = _morphs(fx["after"])
    payload = viewer_payload(after=fx["after"])
    mb = morph_block(bs, payload)
    assert mb["names"] == ["jawOpen", "browInnerUp", "tongueOut"] and mb["key"] == ["jawOpen", "browInnerUp"]
    assert mb["count"] == [len(bs.index["jawOpen"]), len(bs.index["browInnerUp"]), 0]
    import base64

    idx = np.frombuffer(base64.b64decode(mb["index"]["b64"]), "<u4")
    d = np.frombuffer(base64.b64decode(mb["delta"]["b64"]), "<f4").reshape(-1, 3)
    assert np.array_equal(idx[:mb["count"][0]], bs.index["jawOpen"])
    assert np.allclose(d[:mb["count"][0]], bs.delta["jawOpen"])
    # another mesh's blendshapes are refused, naming the field
    from facelift.animation.blendshapes import Blendshapes

    with pytest.raises(InputError, match="morphs"):
        morph_block(Blendshapes(bs.names, bs.index, bs.delta, bs.n_vertices + 1), payload)
    # a page without morphs has no Expressions data
    assert "morphs" not in viewer_payload(after=fx["after"])


def test_expression_slider_moves_the_face_only(browser, morph_html, viewer_html):
    _open(browser, morph_html)
    assert browser.execute_script("return window.faceliftViewer.morphs") == ["jawOpen", "browInnerUp", "tongueOut"]
    base = _canvas_image(browser)
    f = _frame(browser)
    # the slider itself, as a user drags it: value, then an input event
    browser.execute_script("var r = document.querySelector('#morphs input[data-morph=\"jawOpen\"]');"
                           "r.value = '1'; r.dispatchEvent(new Event('input'));")
    _settle(browser, f)
    assert json.loads(browser.execute_script("return document.body.dataset.morphs")) == {"jawOpen": 1}
    opened = _canvas_image(browser)
    changed = np.abs(opened - base).sum(-1) > 30
    rows = np.flatnonzero(changed.any(1))
    h = changed.shape[0]
    assert changed.mean() > 0.005, "the jawOpen slider did not change the picture"
    # the chin moves (lower half of the picture); the top of the sphere, which no target reaches, does not
    assert rows.min() > 0.4 * h, (rows.min(), h)
    f = _frame(browser)
    browser.find_element("id", "btn-morph-reset").click()
    _settle(browser, f)
    back = _canvas_image(browser)
    assert float(np.abs(back - base).mean()) < 0.05 * float(np.abs(opened - base).mean()) + 0.05
    assert not _severe(browser.get_log("browser"))
    # a page without blendshapes has no panel
    _open(browser, viewer_html)
    assert browser.execute_script("return document.getElementById('morphs')") is None
