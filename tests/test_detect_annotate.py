"""`facelift annotate`: the server's checks over HTTP, and the page for real in headless Chromium (Selenium).

Like the viewer tests, the browser test needs ``chromium``, ``chromium-driver`` and ``selenium`` and fails (never
skips) without them.
"""

from __future__ import annotations

import http.client
import json
import shutil
import time
from pathlib import Path

import numpy as np
import pytest

from conftest import DEMO

CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
                  "--disable-component-update", "--disable-sync", "--no-first-run",
                  "--proxy-server=127.0.0.1:9",  # no network beyond the loopback server
                  "--window-size=1200,900", "--force-device-scale-factor=1"]


@pytest.fixture(scope="module")
def served(tmp_path_factory):
    from facelift.annotation.server import AnnotationServer

    d = tmp_path_factory.mktemp("annotate") / "demo"
    d.mkdir()
    shutil.copy(DEMO.parent / "body.ply", d)
    shutil.copytree(DEMO.parent / "photos", d / "photos")
    shutil.copy(DEMO, d / "case.json")
    srv = AnnotationServer(d / "case.json", detect=False).serve_in_thread()
    try:
        yield srv
    finally:
        srv.shutdown()


def _request(srv, method, path, *, body=None, token=True, host=None, length=None):
    c = http.client.HTTPConnection("127.0.0.1", srv.port, timeout=10)
    url = path + (f"?token={srv.token}" if token is True else f"?token={token}" if token else "")
    headers = {"Host": host or f"127.0.0.1:{srv.port}", "Content-Type": "application/json"}
    data = body if isinstance(body, bytes) or body is None else json.dumps(body).encode()
    if length is not None:
        headers["Content-Length"] = str(length)
        c.putrequest(method, url, skip_host=True)
        for k, v in headers.items():
            c.putheader(k, v)
        c.endheaders()
        c.send(data or b"")
    else:
        c.request(method, url, body=data, headers=headers)
    r = c.getresponse()
    out = r.status, r.read()
    c.close()
    return out


def test_state_and_photos_need_the_token(served):
    st, body = _request(served, "GET", "/api/state")
    assert st == 200 and set(json.loads(body)["cameras"]) == set(served.case.cameras)
    assert _request(served, "GET", "/api/state", token=False)[0] == 403
    assert _request(served, "GET", "/api/state", token="x" * 43)[0] == 403
    assert _request(served, "GET", "/photo/face_left_30", token=False)[0] == 403
    st, png = _request(served, "GET", "/photo/face_left_30")
    assert st == 200 and png[:4] == b"\x89PNG"
    assert _request(served, "GET", "/photo/..%2Fcase.json")[0] == 404
    assert _request(served, "GET", "/api/state", host="evil.example:80")[0] == 403  # DNS rebinding


@pytest.mark.parametrize("body, status", [
    (b"{not json", 400),
    ({"nothing": 1}, 400),
    ({"points_2d": {"no_such_camera": {}}}, 422),
    ({"points_2d": {"face_left_30": {"nose_tpi": [1, 2]}}}, 422),
    ({"points_2d": {"face_left_30": {"nose_tip": [5000, 2]}}}, 422),
    ({"points_2d": {"face_left_30": {"nose_tip": [1, -40]}}}, 422),
    (b'{"points_2d": {"face_left_30": {"nose_tip": [NaN, 2]}}}', 422),
    ({"points_2d": {"face_left_30": {"nose_tip": ["1", 2]}}}, 422),
    ({"points_2d": {"face_left_30": {"nose_tip": [1, 2, 3]}}}, 422),
])
def test_hostile_saves_are_4xx_and_change_nothing(served, body, status):
    before = served.case_path.read_bytes()
    st, out = _request(served, "POST", "/api/save", body=body)
    assert st == status, out
    assert "error" in json.loads(out)
    assert served.case_path.read_bytes() == before


def test_wrong_token_huge_body_and_unknown_path(served):
    before = served.case_path.read_bytes()
    ok = {"points_2d": {"face_left_30": {"nose_tip": [300.0, 400.0]}}}
    assert _request(served, "POST", "/api/save", body=ok, token="wrong")[0] == 403
    assert _request(served, "POST", "/api/save", body=ok, host="evil.example:80")[0] == 403
    assert _request(served, "POST", "/api/save", body=b"{}", length=50_000_000)[0] == 413
    assert _request(served, "POST", "/api/delete", body=ok)[0] == 404
    assert served.case_path.read_bytes() == before


def test_reprojection_reports_every_view(served):
    st, out = _request(served, "POST", "/api/reprojection", body={"points_2d": served.case.raw["points_2d"]})
    err = json.loads(out)
    assert st == 200 and set(err["nose_tip"]) == set(served.case.cameras)
    assert max(v for v in err["nose_tip"].values() if v is not None) < 5  # the demo's clicks: 1 px noise


@pytest.fixture(scope="module")
def browser(tmp_path_factory):
    try:
        from selenium import webdriver
        from selenium.webdriver.chrome.service import Service
    except ImportError:
        pytest.fail("the annotation tests need selenium: pip install selenium", pytrace=False)
    chrome = shutil.which("chromium") or "/usr/bin/chromium"
    driver = shutil.which("chromedriver") or "/usr/bin/chromedriver"
    if not (Path(chrome).is_file() and Path(driver).is_file()):
        pytest.fail("the annotation tests need headless Chromium: apt-get install chromium chromium-driver",
                    pytrace=False)
    opts = webdriver.ChromeOptions()
    opts.binary_location = chrome
    for a in CHROMIUM_FLAGS:
        opts.add_argument(a)
    opts.add_argument(f"--user-data-dir={tmp_path_factory.mktemp('chromium-profile')}")
    d = webdriver.Chrome(service=Service(driver), options=opts)
    try:
        yield d
    finally:
        d.quit()


def _wait(fn, timeout=20.0):
    t = time.time()
    while time.time() - t < timeout:
        v = fn()
        if v:
            return v
        time.sleep(0.1)
    raise AssertionError("timed out")


def test_drag_a_point_and_save(served, browser):
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.by import By

    d = browser
    d.get(served.url)
    _wait(lambda: d.execute_script("return document.body.dataset.ready === '1'"))
    old_doc = json.loads(served.case_path.read_text())
    old = np.array(old_doc["points_2d"]["face_left_30"]["nose_tip"])
    sel = "svg[data-cam='face_left_30'] circle[data-cp='nose_tip']"
    from selenium.common.exceptions import StaleElementReferenceException

    for attempt in range(5):  # the page may redraw the view between finding the marker and pressing it (a loaded
        try:                  # machine): find it again, nothing was moved yet
            el = _wait(lambda: d.find_elements(By.CSS_SELECTOR, sel))[0]
            svg = d.find_element(By.CSS_SELECTOR, "svg[data-cam='face_left_30']")
            px_per_screen = 1024 / svg.rect["width"]
            ActionChains(d).click_and_hold(el).perform()
            break
        except StaleElementReferenceException:
            if attempt == 4:
                raise
    ActionChains(d).move_by_offset(15, 10).move_by_offset(15, 10).release().perform()
    d.find_element(By.ID, "save").click()
    _wait(lambda: d.find_element(By.ID, "status").text.startswith("saved"))
    new_doc = json.loads(served.case_path.read_text())
    new = np.array(new_doc["points_2d"]["face_left_30"]["nose_tip"])
    np.testing.assert_allclose(new - old, np.array([30, 20]) * px_per_screen, atol=2 * px_per_screen)
    # every other click as it was, and the previous file kept
    for cam, pts in old_doc["points_2d"].items():
        for cp, uv in pts.items():
            if (cam, cp) != ("face_left_30", "nose_tip"):
                np.testing.assert_allclose(new_doc["points_2d"][cam][cp], uv, atol=1e-9)
    bak = served.case_path.with_name("case.json.bak")
    assert json.loads(bak.read_text())["points_2d"]["face_left_30"]["nose_tip"] == old.tolist()
    # every view's title shows the moved CP's reprojection error; the table its worst (it now disagrees)
    title = d.find_element(By.CSS_SELECTOR, "div.view[data-cam='face_left_30'] h3").text
    assert "nose_tip" in title and title.endswith(" px")
    _wait(lambda: any("nose_tip" in r.text and float(r.text.split()[-1]) > 5
                      for r in d.find_elements(By.CSS_SELECTOR, "#cptable tr.sel") if r.text.split()[-1] != "-"))


def test_keyboard_delete_removes_the_selected_cp(served, browser):
    from selenium.webdriver.common.by import By
    from selenium.webdriver.common.keys import Keys

    d = browser
    d.get(served.url)
    _wait(lambda: d.execute_script("return document.body.dataset.ready === '1'"))
    body = d.find_element(By.TAG_NAME, "body")
    first = d.execute_script("return S.cps[0]")
    sel = f"svg[data-cam='{list(served.case.cameras)[0]}'] circle[data-cp='{first}']"
    _wait(lambda: d.find_elements(By.CSS_SELECTOR, sel))
    body.send_keys(Keys.DELETE)
    _wait(lambda: not d.find_elements(By.CSS_SELECTOR, sel))
    body.send_keys(Keys.ARROW_DOWN)
    assert d.find_element(By.ID, "cpname").text == d.execute_script("return S.cps[1]")


# ---------------------------------------------------------------- annotate --template MESH -o PACK

@pytest.fixture
def tpl_served(tmp_path):
    from facelift.annotation.template_server import TemplateAnnotationServer
    from facelift.surgery.template import load_template

    base = load_template("makehuman")
    mesh = tmp_path / "my_head.ply"
    shutil.copy(base.path.parent / "head.ply", mesh)  # a user's head mesh: here the base's own
    srv = TemplateAnnotationServer(mesh, tmp_path / "pack").serve_in_thread()
    try:
        yield srv, base
    finally:
        srv.shutdown()


def test_template_pack_from_placed_vertices(tpl_served):
    from facelift.surgery.template import load_template

    srv, base = tpl_served
    cps = {n: int(v) for n, v in zip(base.cp_names, base.cp_vertex)}
    st, out = _request(srv, "POST", "/api/save", body={"control_points": cps})
    assert st == 200, out
    t = load_template(srv.out_dir / "template.json")
    assert t.cp_names == base.cp_names
    np.testing.assert_allclose(t.cp_positions(), base.cp_positions(), atol=1e-6)
    assert (srv.out_dir / "landmark_map.json").is_file()  # the pack can be detected too


@pytest.mark.parametrize("mutate, status", [
    (lambda c: c.pop("nose_tip"), 422),                                   # a CP not placed
    (lambda c: c.update(nose_tip=10 ** 7), 422),                          # no such vertex
    (lambda c: c.update(nose_tip="12"), 422),                             # not an integer
    (lambda c: c.update(nose_tpi=3), 422),                                # unknown CP
    (lambda c: c.update(eye_outer_l=c["eye_outer_r"], eye_outer_r=c["eye_outer_l"]), 422),  # pyramids flip
])
def test_bad_template_saves_write_nothing(tpl_served, mutate, status):
    srv, base = tpl_served
    cps = {n: int(v) for n, v in zip(base.cp_names, base.cp_vertex)}
    mutate(cps)
    st, out = _request(srv, "POST", "/api/save", body={"control_points": cps})
    assert st == status, out
    assert not srv.out_dir.exists()
    assert _request(srv, "POST", "/api/save", body={"control_points": {}}, token="bad")[0] == 403


def test_template_page_places_a_cp_by_clicking(tpl_served, browser):
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.by import By

    srv, base = tpl_served
    d = browser
    d.get(srv.url)
    _wait(lambda: d.execute_script("return document.body.dataset.ready === '1'"))
    cv = d.find_element(By.ID, "mesh3d")
    ActionChains(d).move_to_element_with_offset(cv, 0, -120).click().perform()  # the forehead, seen from the front
    v = _wait(lambda: d.execute_script("return placed['forehead']"))
    V = np.asarray(base.mesh.V)
    assert V[v, 1] > base.cp_positions()[base.cp_names.index("nasion"), 1]  # above the eyes, on the front
    assert d.find_element(By.ID, "cpname").text == base.cp_names[1]  # the next CP is selected
    d.find_element(By.ID, "save").click()
    _wait(lambda: "not placed yet" in d.find_element(By.ID, "status").text)
    assert not srv.out_dir.exists()
