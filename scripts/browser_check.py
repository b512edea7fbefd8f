"""Load physrig's GLB with three.js and play its MP4, in headless Chromium; print what it saw.

    python scripts/browser_check.py anim.glb out.mp4 --three DIR [--chromium chromium]

``--three`` is an npm install of three (``npm install three``: the folder that holds
``node_modules/three``). The page, served from a local HTTP server that answers byte-range
requests (a ``<video>`` seeks by them), loads the GLB with GLTFLoader, counts its morph
targets and animation tracks, and plays the animation through an AnimationMixer, reading
every morph target's influence at 20 moments of the clip; then it loads the MP4 in a
``<video>``, seeks to the middle, waits for the seek, and plays a second. It prints one
JSON line: the counts, the influences' range per target over the clip (how far each
moved), jawOpen's values, the video's size and duration, where the seek landed and how
far it played. Chromium runs with --headless --no-sandbox --disable-gpu
--disable-background-networking --disable-component-update --disable-sync --no-first-run
and a fresh --user-data-dir.
"""

from __future__ import annotations

import argparse
import functools
import http.server
import json
import os
import re
import shutil
import subprocess
import tempfile
import threading
from pathlib import Path

PAGE = """<!doctype html><html><head><meta charset="utf-8">
<script type="importmap">{"imports": {"three": "./three/build/three.module.js", "three/addons/": "./three/examples/jsm/"}}</script>
</head><body><pre id="out">RUNNING</pre>
<script type="module">
import * as THREE from 'three';
import { GLTFLoader } from 'three/addons/loaders/GLTFLoader.js';
const out = {};
const done = () => { fetch('/result', {method: 'POST', body: JSON.stringify(out)}); };
const once = (el, name) => new Promise((ok) => el.addEventListener(name, ok, {once: true}));
new GLTFLoader().load('anim.glb', async (gltf) => {
  let mesh = null;
  gltf.scene.traverse((o) => { if (o.isMesh && !mesh) mesh = o; });
  out.meshes = 0; gltf.scene.traverse((o) => { if (o.isMesh) out.meshes += 1; });
  const names = Object.keys(mesh.morphTargetDictionary);
  out.morph_targets = names.length;
  out.animations = gltf.animations.length;
  out.tracks = gltf.animations[0].tracks.map((t) => t.name.split('.').pop());
  out.clip_seconds = gltf.animations[0].duration;
  const mixer = new THREE.AnimationMixer(gltf.scene);
  mixer.clipAction(gltf.animations[0]).play();
  const lo = names.map(() => Infinity), hi = names.map(() => -Infinity);
  out.times = []; out.jawOpen = [];
  for (let i = 0; i < 20; i++) {
    const t = out.clip_seconds * i / 19;
    mixer.setTime(t);
    out.times.push(t);
    names.forEach((n, k) => {
      const v = mesh.morphTargetInfluences[mesh.morphTargetDictionary[n]];
      lo[k] = Math.min(lo[k], v); hi[k] = Math.max(hi[k], v);
    });
    out.jawOpen.push(mesh.morphTargetInfluences[mesh.morphTargetDictionary['jawOpen']] ?? null);
  }
  out.influence_range = Object.fromEntries(names.map((n, k) => [n, hi[k] - lo[k]]));
  const v = document.createElement('video');
  v.muted = true; v.preload = 'auto'; v.src = 'out.mp4';
  v.onerror = () => { out.video_error = String(v.error && v.error.message); done(); };
  try {
    await once(v, 'loadedmetadata');
    out.video = {width: v.videoWidth, height: v.videoHeight, duration: v.duration};
    const target = v.duration / 2;
    v.currentTime = target;
    await once(v, 'seeked');
    out.video.seek_to = target; out.video.seeked_at = v.currentTime;
    await v.play();
    await new Promise((ok) => setTimeout(ok, 1000));
    out.video.played_to = v.currentTime;
    v.pause();
  } catch (e) { out.video_error = String(e); }
  done();
}, undefined, (e) => { out.error = String(e); done(); });
</script></body></html>
"""


class RangeHandler(http.server.SimpleHTTPRequestHandler):
    """A static file server that answers ``Range: bytes=a-b`` with 206 Partial Content (the
    standard library's answers every request with the whole file, and a ``<video>`` cannot
    seek in a file served so), and takes the page's POST of its result."""

    result: dict
    arrived: threading.Event

    def log_message(self, *a, **k):
        pass

    def end_headers(self):
        self.send_header("Accept-Ranges", "bytes")
        super().end_headers()

    def do_GET(self):
        match = re.fullmatch(r"bytes=(\d*)-(\d*)", self.headers.get("Range", "").strip())
        path = Path(self.translate_path(self.path))
        if match is None or not path.is_file():
            return super().do_GET()
        size = path.stat().st_size
        first, last = match.groups()
        start = int(first) if first else max(size - int(last), 0)
        end = min(int(last), size - 1) if first and last else size - 1
        if start >= size or start > end:
            self.send_response(416)
            self.send_header("Content-Range", f"bytes */{size}")
            self.end_headers()
            return
        self.send_response(206)
        self.send_header("Content-Type", self.guess_type(str(path)))
        self.send_header("Content-Range", f"bytes {start}-{end}/{size}")
        self.send_header("Content-Length", str(end - start + 1))
        self.end_headers()
        with open(path, "rb") as fh:
            fh.seek(start)
            remaining = end - start + 1
            while remaining > 0:
                block = fh.read(min(remaining, 1 << 16))
                if not block:
                    break
                try:
                    self.wfile.write(block)
                except (BrokenPipeError, ConnectionResetError):  # the browser has what it wanted
                    return
                remaining -= len(block)

    def do_POST(self):  # the page reports here
        self.result.update(json.loads(self.rfile.read(int(self.headers["Content-Length"]))))
        self.send_response(204)
        self.end_headers()
        self.arrived.set()


def check(glb: Path, mp4: Path, three: Path, chromium: str = "chromium", timeout: float = 120.0) -> dict:
    """What the page saw (see the module's notes); raises RuntimeError if it said nothing."""
    root = Path(tempfile.mkdtemp())
    profile = Path(tempfile.mkdtemp())
    try:
        shutil.copytree(three / "node_modules" / "three", root / "three")
        shutil.copy(glb, root / "anim.glb")
        shutil.copy(mp4, root / "out.mp4")
        (root / "index.html").write_text(PAGE)
        handler = type("Handler", (RangeHandler,), {"result": {}, "arrived": threading.Event()})
        server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), functools.partial(handler, directory=str(root)))
        threading.Thread(target=server.serve_forever, daemon=True).start()
        cmd = [chromium, "--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
               "--disable-component-update", "--disable-sync", "--no-first-run", f"--user-data-dir={profile}",
               "--autoplay-policy=no-user-gesture-required", "--remote-debugging-port=0",
               f"http://127.0.0.1:{server.server_address[1]}/index.html"]
        browser = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        ok = handler.arrived.wait(timeout=timeout)
        browser.kill()
        browser.wait()
        server.shutdown()
        if not ok:
            raise RuntimeError(f"the page reported nothing within {timeout:.0f} s")
        return handler.result
    finally:
        shutil.rmtree(root, ignore_errors=True)
        shutil.rmtree(profile, ignore_errors=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("glb", type=Path)
    ap.add_argument("mp4", type=Path)
    ap.add_argument("--three", type=Path, required=True, help="folder holding node_modules/three")
    ap.add_argument("--chromium", default=os.environ.get("CHROMIUM", "chromium"))
    args = ap.parse_args()
    try:
        print(json.dumps(check(args.glb, args.mp4, args.three, args.chromium)))
    except RuntimeError as exc:
        print(json.dumps({"error": str(exc)}))
        raise SystemExit(1)


if __name__ == "__main__":
    main()
