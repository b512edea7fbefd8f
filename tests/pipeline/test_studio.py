"""``physrig studio``: its guard (token, Host, Origin, body size, the files it may touch),
the page end to end in a real browser (Playwright driving Debian's Chromium, headless),
and the physics file it saves driving ``physrig animate --physics``."""

from __future__ import annotations

import json
import shutil
import threading
import time

import numpy as np
import pytest

from pipeline._studio import StudioConfig


@pytest.fixture(scope="module")
def served(tmp_path_factory):
    """The studio on the default head, running in a thread of this process."""
    from pipeline._studio_app import make_server

    root = tmp_path_factory.mktemp("studio")
    studio, server, sock, url = make_server(StudioConfig(save_dir=root / "saved", port=0, open_browser=False))
    thread = threading.Thread(target=server.run, kwargs={"sockets": [sock]}, daemon=True)
    thread.start()
    deadline = time.time() + 30
    while not server.started and time.time() < deadline:
        time.sleep(0.05)
    yield studio, url, root
    server.should_exit = True
    thread.join(timeout=10)


def _client(studio):
    from starlette.testclient import TestClient

    from pipeline._studio_app import build_app

    return TestClient(build_app(studio), base_url=f"http://127.0.0.1:{studio.port}")


def test_every_request_needs_the_token_and_the_apps_own_host_and_origin(served):
    studio, url, root = served
    client = _client(studio)
    token = {"token": studio.token}
    for path in ("/", "/api/character", "/static/studio.js", "/three/build/three.module.js"):
        assert client.get(path).status_code == 403
        assert client.get(path, params={"token": "wrong"}).status_code == 403
    assert client.get("/", params=token).status_code == 200
    assert client.get("/static/studio.js").status_code == 200  # the cookie the page got carries the token
    assert client.get("/", params=token, headers={"host": "evil.example:80"}).status_code == 403  # DNS rebinding
    forged = client.post("/api/save", params=token, headers={"origin": "http://evil.example"},
                         json={"name": "x", "settings": {}})
    assert forged.status_code == 403 and not (root / "saved").exists()  # CSRF
    big = client.post("/api/save", params=token, content=b" " * (9 << 20))
    assert big.status_code == 413
    chunked = client.post("/api/save", params=token, content=(b" " * (1 << 20) for _ in range(9)))  # no length
    assert chunked.status_code == 413


def test_the_app_serves_and_writes_only_its_own_files(served):
    studio, url, root = served
    client = _client(studio)
    client.get("/", params={"token": studio.token})
    for path in ("/three/../../package.json", "/three/src/Three.js", "/static/../_studio.py", "/static/%2e%2e/cli.py"):
        assert client.get(path).status_code == 404, path
    settings = {"physrig": "physics", "version": 1, "vertices": studio.rig.n_vertices}
    for name in ("../escape", "/etc/x", "a" * 65, ""):
        r = client.post("/api/save", json={"name": name, "settings": settings})
        assert r.status_code == 400 and "name" in r.json()["error"], name
    bad = client.post("/api/save", json={"name": "ok", "settings": dict(settings, frequency=-1)})
    assert bad.status_code == 400 and "frequency" in bad.json()["error"]
    assert client.post("/api/save", json={"name": "ok", "settings": settings}).status_code == 200
    assert sorted(p.name for p in (root / "saved").iterdir()) == ["ok.json"]


def test_the_websocket_needs_the_token(served):
    from starlette.testclient import WebSocketDisconnect

    studio, url, root = served
    client = _client(studio)
    with pytest.raises(WebSocketDisconnect) as info:
        with client.websocket_connect("/ws") as ws:
            ws.receive_text()
    assert info.value.code == 1008


def _preview_end(ws) -> tuple[int, dict]:
    """The frames a page's running preview still sends, and its closing message."""
    frames = 0
    while (message := ws.receive()).get("text") is None:
        frames += 1
    return frames, json.loads(message["text"])


def test_one_page_going_away_stops_only_its_own_preview(served):
    # Two pages of one studio: the second previews briefly and is closed while the first's
    # long preview runs. The first must still run to its end, every frame sent.
    studio, url, root = served
    client = _client(studio)
    settings = {"physrig": "physics", "version": 1, "vertices": studio.rig.n_vertices}
    ws = f"ws://127.0.0.1:{studio.port}/ws?token={studio.token}"
    with client.websocket_connect(ws) as first:
        first.send_json({"type": "preview", "id": 1, "settings": settings, "motion": "turn", "seconds": 10.0})
        assert first.receive_json()["type"] == "start"
        first.receive_bytes()  # it is running
        with client.websocket_connect(ws) as second:
            second.send_json({"type": "preview", "id": 2, "settings": settings, "motion": "turn", "seconds": 0.2})
            assert second.receive_json()["type"] == "start"
            assert _preview_end(second) == (6, {"type": "done", "id": 2, "frames": 6})
        frames, end = _preview_end(first)
    assert end == {"type": "done", "id": 1, "frames": 300} and frames + 1 == 300, (end, frames)


@pytest.fixture(scope="module")
def browser():
    from playwright.sync_api import sync_playwright

    chromium = shutil.which("chromium")
    assert chromium, "the studio's browser test needs Debian's chromium (scripts/system-deps.sh installs it)"
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=chromium, headless=True,
                              args=["--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader"])
        yield b
        b.close()


@pytest.mark.slow
@pytest.mark.browser
def test_paint_tune_preview_scrub_and_save_in_a_browser(served, browser, physrig, tmp_path):
    import cv2

    from export import read_pc2
    from rig import PhysicsSettings, primitive_vertices, write_physics

    studio, url, root = served
    page = browser.new_page(viewport={"width": 1100, "height": 700})
    errors = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.goto(url)
    page.wait_for_function("window.__studio && window.__studio.ready && window.__studio.runs >= 1", timeout=120_000)
    page.screenshot(path=str(tmp_path / "1-loaded.png"))

    # The canvas shows the character: inside its box, pixels unlike the background.
    box = page.evaluate("window.__studio.faceBox()")
    shot = cv2.imdecode(np.frombuffer(page.locator("#view").screenshot(), np.uint8), cv2.IMREAD_COLOR)[..., ::-1]
    region = shot[int(box["y0"]):int(box["y1"]), int(box["x0"]):int(box["x1"])].astype(int)
    background = np.array(page.evaluate("window.__studio.background"))
    assert region.size and (np.abs(region - background).sum(axis=2) > 30).mean() > 0.3

    # A β stroke across the cheeks, undone and redone, saved.
    page.select_option("#mode", "beta")
    page.fill("#value", "8")
    view = page.locator("#view").bounding_box()
    cx, cy = view["x"] + (box["x0"] + box["x1"]) / 2, view["y"] + box["y0"] + 0.55 * (box["y1"] - box["y0"])
    page.mouse.move(cx - 60, cy)
    page.mouse.down()
    for k in range(13):
        page.mouse.move(cx - 60 + 10 * k, cy)
    page.mouse.up()
    painted = page.evaluate("[...window.__studio.painted]")
    assert len(painted) > 20
    stroke = np.array(page.evaluate("Array.from(window.__studio.beta)"))
    page.click("#undo")
    assert np.allclose(page.evaluate("Array.from(window.__studio.beta)"), 1.0)
    page.click("#redo")
    np.testing.assert_allclose(page.evaluate("Array.from(window.__studio.beta)"), stroke)
    page.fill("#name", "painted")
    page.click("#save")
    page.wait_for_function("window.__studio.saved", timeout=30_000)
    saved = json.loads((root / "saved" / "painted.json").read_text())
    changed = np.flatnonzero(np.abs(np.asarray(saved["beta"]) - 1.0) > 1e-6)
    assert set(changed) <= set(painted) and len(changed) >= 0.8 * len(painted)  # the painted ones, no others

    # The stiffness slider moved: the preview runs again, with that k.
    runs = page.evaluate("window.__studio.runs")
    page.fill("#stiffness-r", "-0.5")
    page.dispatch_event("#stiffness-r", "input")
    page.dispatch_event("#stiffness-r", "change")
    page.wait_for_function(f"window.__studio.runs > {runs}", timeout=120_000)
    frames = page.evaluate("window.__studio.frames.length")
    assert frames == 60  # 2 s of the head turn at 30 fps
    assert page.evaluate(f"window.__studio.displacement({frames - 1})") > 0.01  # a 20-degree turn moves the face
    page.screenshot(path=str(tmp_path / "2-preview.png"))

    # Scrub: the frame shown is the one asked for.
    page.fill("#scrub", "5")
    page.dispatch_event("#scrub", "input")
    assert page.evaluate("document.getElementById('frame-n').textContent") == "5"
    shown = np.array(page.evaluate("window.__studio.shown()"))
    fifth = np.array(page.evaluate("Array.from(window.__studio.frames[5].slice(0, 30))"))
    np.testing.assert_allclose(shown, fifth, atol=1e-7)

    page.fill("#name", "tuned")
    page.evaluate("window.__studio.saved = null")
    page.click("#save")
    page.wait_for_function("window.__studio.saved", timeout=30_000)
    assert json.loads((root / "saved" / "tuned.json").read_text())["stiffness"] == pytest.approx(10 ** -0.5, rel=0.01)
    page.select_option("#files", "painted")  # loaded back: the file's k (none) and β
    page.click("#load")
    page.wait_for_function("document.getElementById('stiffness').value === ''", timeout=30_000)
    np.testing.assert_allclose(page.evaluate("Array.from(window.__studio.beta)"), saved["beta"], atol=1e-6)
    page.screenshot(path=str(tmp_path / "3-loaded-back.png"))
    assert errors == []
    print(f"screenshots: {sorted(str(p) for p in tmp_path.glob('*.png'))}")
    page.close()

    # The file saved drives animate: the PC2 differs from a plain file's where painted, nowhere else.
    write_physics(tmp_path / "plain.json", PhysicsSettings(studio.rig.n_vertices))
    assert physrig("synth", "-o", tmp_path / "sy", "--seconds", "1.5", "--size", "320x240").returncode == 0
    for name, path in (("plain", tmp_path / "plain.json"), ("painted", root / "saved" / "painted.json")):
        proc = physrig("animate", tmp_path / "sy" / "video.mp4", "--layout", "render", "--physics", path,
                       "-o", tmp_path / f"{name}.mp4", "--pc2", tmp_path / f"{name}.pc2")
        assert proc.returncode == 0, proc.stderr
    a, b = read_pc2(tmp_path / "plain.pc2")[0], read_pc2(tmp_path / "painted.pc2")[0]
    moved = primitive_vertices(studio.rig)[np.flatnonzero(np.abs(a - b).max(axis=(0, 2)) > 1e-6)]
    assert len(moved) > 0.3 * len(changed) and set(moved) <= set(changed)


def test_a_physics_file_changes_animate_only_where_painted(physrig, tmp_path):
    """animate --physics: a β painted on the left cheek changes the PC2 there and nowhere else."""
    from export import read_pc2
    from pipeline import default_rig_path
    from rig import PhysicsSettings, load_rig, primitive_vertices, write_physics

    assert physrig("synth", "-o", tmp_path / "sy", "--seconds", "1.5", "--size", "320x240", "--random-state", "4").returncode == 0
    rig = load_rig(default_rig_path())
    n = rig.n_vertices
    skin = rig.vertices_of_part("skin")
    side = skin[rig.neutral[skin, 0] > 0.035]
    centre = rig.neutral[side[np.argmax(rig.neutral[side, 2])]]  # the front of the left cheek
    cheek = np.flatnonzero(np.linalg.norm(rig.neutral - centre, axis=1) < 0.025)
    beta = np.ones(n)
    beta[cheek] = 8.0
    write_physics(tmp_path / "plain.json", PhysicsSettings(n))
    write_physics(tmp_path / "painted.json", PhysicsSettings(n, beta=beta))
    for name in ("plain", "painted"):
        proc = physrig("animate", tmp_path / "sy" / "video.mp4", "--layout", "render", "--physics", tmp_path / f"{name}.json",
                       "-o", tmp_path / f"{name}.mp4", "--pc2", tmp_path / f"{name}.pc2")
        assert proc.returncode == 0, proc.stderr
    a, b = read_pc2(tmp_path / "plain.pc2")[0], read_pc2(tmp_path / "painted.pc2")[0]
    moved = primitive_vertices(rig)[np.flatnonzero(np.abs(a - b).max(axis=(0, 2)) > 1e-6)]
    assert len(cheek) > 50 and len(moved) > 0.3 * len(cheek)
    assert set(moved) <= set(cheek)


def test_ctrl_c_stops_the_studio_keeping_what_it_saved(tmp_path):
    """The studio is stopped with Ctrl-C: exit 0, one line, and the --physics file it saved
    to stays (it is the user's work, not a partial output)."""
    import os
    import re
    import signal
    import subprocess
    import sys
    import urllib.request

    physics = tmp_path / "mine.json"
    proc = subprocess.Popen([sys.executable, "-m", "pipeline", "studio", "--no-browser", "--port", "0", "--physics",
                             str(physics), "--save-dir", str(tmp_path / "saved")], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=dict(os.environ, DISPLAY=""))
    url = re.search(r"open (\S+)", proc.stdout.readline()).group(1)
    with urllib.request.urlopen(url.replace("/?", "/api/character?"), timeout=60) as r:
        n = json.load(r)["settings"]["vertices"]
    body = json.dumps({"name": "(command line)", "settings": {"physrig": "physics", "version": 1, "vertices": n}})
    request = urllib.request.Request(url.replace("/?", "/api/save?"), body.encode(), {"content-type": "application/json"})
    with urllib.request.urlopen(request, timeout=60) as r:
        assert json.load(r)["path"] == str(physics)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 0 and err.strip().splitlines() == ["physrig studio: stopped"], err
    assert json.loads(physics.read_text())["vertices"] == n
