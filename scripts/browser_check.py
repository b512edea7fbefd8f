"""Load physrig's GLB with three.js and play its MP4, in headless Chromium; print what it saw.

    python scripts/browser_check.py anim.glb out.mp4 [--three DIR] [--chromium chromium]

``--three`` is an npm install of three (``npm install three``: the folder that holds
``node_modules/three``). The page, served from a local HTTP server, loads the GLB with
GLTFLoader, counts its morph targets and animation tracks, plays the animation to 1.5 s
with an AnimationMixer and reads jawOpen's influence, then plays the MP4 in a <video>
element for a second and reports its size, duration and how far it played. Chromium runs
with --headless --no-sandbox --disable-gpu --disable-background-networking
--disable-component-update --disable-sync --no-first-run and a fresh --user-data-dir.
"""

from __future__ import annotations

import argparse
import functools
import http.server
import json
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
new GLTFLoader().load('anim.glb', (gltf) => {
  let mesh = null;
  gltf.scene.traverse((o) => { if (o.isMesh && !mesh) mesh = o; });
  out.meshes = 0; gltf.scene.traverse((o) => { if (o.isMesh) out.meshes += 1; });
  out.morph_targets = Object.keys(mesh.morphTargetDictionary).length;
  out.animations = gltf.animations.length;
  out.tracks = gltf.animations[0].tracks.map((t) => t.name.split('.').pop());
  out.clip_seconds = gltf.animations[0].duration;
  const mixer = new THREE.AnimationMixer(gltf.scene);
  mixer.clipAction(gltf.animations[0]).play();
  mixer.update(1.5);
  out.jawOpen_at_1_5s = mesh.morphTargetInfluences[mesh.morphTargetDictionary['jawOpen']];
  const v = document.createElement('video');
  v.muted = true; v.src = 'out.mp4';
  v.onerror = () => { out.video_error = String(v.error && v.error.message); done(); };
  v.play().then(() => setTimeout(() => {
    out.video = {width: v.videoWidth, height: v.videoHeight, duration: v.duration, played_to: v.currentTime};
    done();
  }, 1500)).catch((e) => { out.video_error = String(e); done(); });
}, undefined, (e) => { out.error = String(e); done(); });
</script></body></html>
"""


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("glb", type=Path)
    ap.add_argument("mp4", type=Path)
    ap.add_argument("--three", type=Path, required=True, help="folder holding node_modules/three")
    ap.add_argument("--chromium", default="chromium")
    args = ap.parse_args()
    root = Path(tempfile.mkdtemp())
    shutil.copytree(args.three / "node_modules" / "three", root / "three")
    shutil.copy(args.glb, root / "anim.glb")
    shutil.copy(args.mp4, root / "out.mp4")
    (root / "index.html").write_text(PAGE)
    result: dict = {}
    arrived = threading.Event()

    class Handler(http.server.SimpleHTTPRequestHandler):
        def log_message(self, *a, **k):
            pass

        def do_POST(self):  # the page reports here
            result.update(json.loads(self.rfile.read(int(self.headers["Content-Length"]))))
            self.send_response(204)
            self.end_headers()
            arrived.set()

    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), functools.partial(Handler, directory=str(root)))
    threading.Thread(target=server.serve_forever, daemon=True).start()
    profile = Path(tempfile.mkdtemp())
    cmd = [args.chromium, "--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
           "--disable-component-update", "--disable-sync", "--no-first-run", f"--user-data-dir={profile}",
           "--autoplay-policy=no-user-gesture-required", "--remote-debugging-port=0",
           f"http://127.0.0.1:{server.server_address[1]}/index.html"]
    browser = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    ok = arrived.wait(timeout=120)
    browser.kill()
    browser.wait()
    server.shutdown()
    if not ok:
        print(json.dumps({"error": "the page reported nothing within 120 s"}))
        raise SystemExit(1)
    print(json.dumps(result))
    shutil.rmtree(root, ignore_errors=True)
    shutil.rmtree(profile, ignore_errors=True)


if __name__ == "__main__":
    main()
