// physrig studio's page: paint β and the boundary on the character, set the tissue, run the
// server's simulation and play what it streams, save the physics file.
import * as THREE from 'three';
import { OrbitControls } from 'three/addons/controls/OrbitControls.js';

const $ = (id) => document.getElementById(id);
const TISSUE = ['frequency', 'damping_ratio', 'density'];
const S = window.__studio = { ready: false, frames: [], frame: 0, playing: true, painted: new Set(), error: null,
  undo: [], redo: [], runs: 0 };

function status(text) { $('status').textContent = text; }

const data = await (await fetch('/api/character')).json();
const n = data.vertices.length / 3;
const neutral = new Float32Array(data.vertices);
S.n = n;
S.beta = new Float64Array(n).fill(1.0);
S.fixed = new Set(data.settings.fixed);
S.free = new Set(data.settings.free);
const defaultBoundary = new Set(data.boundary);
const skin = new Set(data.skin);

// ---------------------------------------------------------------- the scene
const canvas = $('view');
const renderer = new THREE.WebGLRenderer({ canvas, antialias: true, preserveDrawingBuffer: true });
renderer.setPixelRatio(1);
const scene = new THREE.Scene();
scene.background = new THREE.Color(0x30343c);
S.background = [0x30, 0x34, 0x3c];
const camera = new THREE.PerspectiveCamera(30, 1, 0.01, 10);
scene.add(new THREE.HemisphereLight(0xffffff, 0x404050, 1.6));
const key = new THREE.DirectionalLight(0xffffff, 1.8);
key.position.set(0.5, 0.6, 1.0);
scene.add(key);

const geometry = new THREE.BufferGeometry();
geometry.setAttribute('position', new THREE.BufferAttribute(neutral.slice(), 3));
geometry.setAttribute('color', new THREE.BufferAttribute(new Float32Array(n * 3), 3));
geometry.setIndex(data.faces);
geometry.computeVertexNormals();
geometry.computeBoundingSphere();
const mesh = new THREE.Mesh(geometry, new THREE.MeshStandardMaterial({ vertexColors: true, roughness: 0.7 }));
scene.add(mesh);
const inner = new THREE.BufferGeometry();
inner.setAttribute('position', new THREE.BufferAttribute(new Float32Array(data.inner), 3));
const innerPoints = new THREE.Points(inner, new THREE.PointsMaterial({ color: 0x6688aa, size: 0.0015 }));
innerPoints.visible = false;
scene.add(innerPoints);

const sphere = geometry.boundingSphere;
camera.position.set(sphere.center.x, sphere.center.y, sphere.center.z + sphere.radius * 4.2);
const controls = new OrbitControls(camera, canvas);
controls.target.copy(sphere.center);
controls.mouseButtons = { LEFT: null, MIDDLE: THREE.MOUSE.DOLLY, RIGHT: THREE.MOUSE.ROTATE };
controls.update();

function resize() {
  const w = canvas.clientWidth, h = canvas.clientHeight;
  renderer.setSize(w, h, false);
  camera.aspect = w / h;
  camera.updateProjectionMatrix();
}
window.addEventListener('resize', resize);
resize();

// ---------------------------------------------------------------- colours
function colour(i, out) {
  const mode = $('mode').value;
  if (mode === 'beta') {  // 0 blue, 1 white, higher towards red
    const b = S.beta[i], t = Math.min(b / 8, 1);
    if (b < 1) { out[0] = b; out[1] = b; out[2] = 1; } else { out[0] = 1; out[1] = 1 - t; out[2] = 1 - t; }
  } else {
    const fixed = S.fixed.has(i) || (defaultBoundary.has(i) && !S.free.has(i));
    out[0] = fixed ? 0.85 : 0.3; out[1] = fixed ? 0.3 : 0.45; out[2] = fixed ? 0.25 : 0.85;
    if (!skin.has(i)) { out[0] = out[1] = out[2] = 0.5; }
  }
}
function recolour() {
  const c = geometry.attributes.color.array, rgb = [0, 0, 0];
  for (let i = 0; i < n; i++) { colour(i, rgb); c[3 * i] = rgb[0]; c[3 * i + 1] = rgb[1]; c[3 * i + 2] = rgb[2]; }
  geometry.attributes.color.needsUpdate = true;
  innerPoints.visible = $('mode').value !== 'beta';
}

// ---------------------------------------------------------------- the settings and undo
function num(id) { const v = $(id).value; return v === '' ? null : Number(v); }
function settings() {
  const thickness = num('thickness');
  return { physrig: 'physics', version: 1, vertices: n,
    frequency: num('frequency-n'), damping_ratio: num('damping_ratio-n'), density: num('density-n'),
    stiffness: num('stiffness'), damping: num('damping'), thickness: thickness === null ? null : thickness / 1000,
    beta: Array.from(S.beta), fixed: [...S.fixed].sort((a, b) => a - b), free: [...S.free].sort((a, b) => a - b) };
}
function apply(s) {
  for (const k of TISSUE) { $(k).value = s[k]; $(k + '-n').value = s[k]; }
  $('stiffness').value = s.stiffness ?? ''; $('damping').value = s.damping ?? '';
  $('thickness').value = s.thickness === null ? '' : s.thickness * 1000;
  if (s.stiffness) $('stiffness-r').value = Math.log10(s.stiffness);
  if (s.thickness) $('thickness-r').value = s.thickness * 1000;
  if (Array.isArray(s.beta)) S.beta.set(s.beta); else S.beta.fill(s.beta);
  S.fixed = new Set(s.fixed); S.free = new Set(s.free);
  recolour();
}
function snapshot() { return JSON.stringify(settings()); }
function remember() { S.undo.push(snapshot()); S.redo = []; }
function restore(from, to) {
  if (!from.length) return;
  to.push(snapshot());
  apply(JSON.parse(from.pop()));
  changed();
}
$('undo').onclick = () => restore(S.undo, S.redo);
$('redo').onclick = () => restore(S.redo, S.undo);
window.addEventListener('keydown', (e) => {
  if (e.ctrlKey && e.key === 'z') restore(S.undo, S.redo);
  if (e.ctrlKey && (e.key === 'y' || e.key === 'Z')) restore(S.redo, S.undo);
});

// ---------------------------------------------------------------- painting
const raycaster = new THREE.Raycaster();
let painting = false;
function paintAt(event) {
  const r = canvas.getBoundingClientRect();
  const p = new THREE.Vector2(((event.clientX - r.left) / r.width) * 2 - 1, -((event.clientY - r.top) / r.height) * 2 + 1);
  raycaster.setFromCamera(p, camera);
  const hit = raycaster.intersectObject(mesh)[0];
  if (!hit) return;
  const radius = Number($('size').value) / 1000, strength = Number($('strength').value);
  const mode = $('mode').value, erase = $('erase').checked, value = Number($('value').value);
  const pos = geometry.attributes.position.array, q = hit.point;
  for (let i = 0; i < n; i++) {
    const dx = pos[3 * i] - q.x, dy = pos[3 * i + 1] - q.y, dz = pos[3 * i + 2] - q.z;
    const d = Math.sqrt(dx * dx + dy * dy + dz * dz);
    if (d > radius) continue;
    const fall = 0.5 + 0.5 * Math.cos(Math.PI * d / radius);
    if (mode === 'beta') {
      const target = erase ? 1.0 : value;
      S.beta[i] += Math.min(1, strength * fall * 2) * (target - S.beta[i]);
    } else if (erase) { S.fixed.delete(i); S.free.delete(i); }
    else if (mode === 'fixed') { S.fixed.add(i); S.free.delete(i); }
    else if (skin.has(i)) { S.free.add(i); S.fixed.delete(i); }
    S.painted.add(i);
  }
  recolour();
}
canvas.addEventListener('pointerdown', (e) => {
  if (e.button !== 0) return;
  remember();
  painting = true;
  canvas.setPointerCapture(e.pointerId);
  paintAt(e);
});
canvas.addEventListener('pointermove', (e) => { if (painting) paintAt(e); });
canvas.addEventListener('pointerup', () => { if (painting) { painting = false; changed(); } });
$('mode').onchange = recolour;

for (const name of ['all', ...Object.keys(data.regions)]) $('region').add(new Option(name, name));
$('apply-region').onclick = () => {
  remember();
  const name = $('region').value, value = Number($('value').value);
  const ids = name === 'all' ? [...Array(n).keys()] : data.regions[name];
  for (const i of ids) { S.beta[i] = value; S.painted.add(i); }
  recolour(); changed();
};

// ---------------------------------------------------------------- the tissue's controls
for (const k of TISSUE) {
  $(k).addEventListener('input', () => { $(k + '-n').value = $(k).value; });
  $(k + '-n').addEventListener('input', () => { $(k).value = $(k + '-n').value; });
  $(k).addEventListener('pointerdown', remember);
  $(k).addEventListener('change', changed);
  $(k + '-n').addEventListener('change', () => { remember(); changed(); });
}
for (const k of ['thickness', 'stiffness', 'damping']) $(k).addEventListener('change', () => { remember(); changed(); });
// The sliders of k (log10 N/m) and the thickness (mm) write their numbers.
$('stiffness-r').addEventListener('pointerdown', remember);
$('stiffness-r').addEventListener('input', () => { $('stiffness').value = (10 ** Number($('stiffness-r').value)).toPrecision(3); });
$('stiffness-r').addEventListener('change', changed);
$('thickness-r').addEventListener('pointerdown', remember);
$('thickness-r').addEventListener('input', () => { $('thickness').value = $('thickness-r').value; });
$('thickness-r').addEventListener('change', changed);
for (const [id, out] of [['size', 0], ['strength', 1]]) {
  const o = $(id).nextElementSibling, show = () => { o.textContent = $(id).value; };
  $(id).addEventListener('input', show); show();
}

// ---------------------------------------------------------------- the preview
for (const m of data.motions) $('motion').add(new Option(m, m));
const ws = new WebSocket(`ws://${location.host}/ws`);
ws.binaryType = 'arraybuffer';
let incoming = [];
ws.onmessage = (e) => {
  if (typeof e.data !== 'string') { incoming.push(new Float32Array(e.data)); return; }
  const m = JSON.parse(e.data);
  if (m.id !== S.asked) return;  // an older preview's, superseded
  if (m.type === 'start') { incoming = []; status('simulating…'); }
  else if (m.type === 'done') {
    S.frames = incoming; S.frame = 0; S.runs += 1; S.playing = true; $('play').textContent = 'pause';
    $('scrub').max = Math.max(0, S.frames.length - 1);
    status(`preview: ${S.frames.length} frames of the real simulation (${$('motion').value})`);
  } else if (m.type === 'error') { S.error = m.message; status('error: ' + m.message); }
};
function run() {
  if (ws.readyState !== WebSocket.OPEN) { ws.addEventListener('open', run, { once: true }); return; }
  S.error = null;
  S.asked = (S.asked || 0) + 1;
  ws.send(JSON.stringify({ type: 'preview', id: S.asked, motion: $('motion').value, seconds: num('seconds'),
    settings: settings() }));
}
let timer = null;
function changed() { if ($('auto').checked) { clearTimeout(timer); timer = setTimeout(run, 400); } }
$('run').onclick = run;
$('play').onclick = () => { S.playing = !S.playing; $('play').textContent = S.playing ? 'pause' : 'play'; };
$('scrub').addEventListener('input', () => { S.playing = false; $('play').textContent = 'play'; S.frame = Number($('scrub').value); show(); });

function show() {
  const f = S.frames[Math.floor(S.frame)];
  if (!f) return;
  geometry.attributes.position.array.set(f);
  geometry.attributes.position.needsUpdate = true;
  geometry.computeVertexNormals();
  $('scrub').value = Math.floor(S.frame);
  $('frame-n').textContent = Math.floor(S.frame);
}
S.displacement = (k) => {  // the largest vertex motion between frame 0 and frame k, metres
  const a = S.frames[0], b = S.frames[k];
  let most = 0;
  for (let i = 0; i < a.length; i += 3) most = Math.max(most, Math.hypot(b[i] - a[i], b[i + 1] - a[i + 1], b[i + 2] - a[i + 2]));
  return most;
};
S.shown = () => Array.from(geometry.attributes.position.array.slice(0, 30));
S.faceBox = () => {  // the character's bounding box on the canvas, pixels
  const box = new THREE.Box3().setFromObject(mesh), pts = [];
  for (const x of [box.min.x, box.max.x]) for (const y of [box.min.y, box.max.y]) for (const z of [box.min.z, box.max.z]) {
    const v = new THREE.Vector3(x, y, z).project(camera);
    pts.push([(v.x + 1) / 2 * canvas.width, (1 - v.y) / 2 * canvas.height]);
  }
  return { x0: Math.min(...pts.map(p => p[0])), x1: Math.max(...pts.map(p => p[0])),
    y0: Math.min(...pts.map(p => p[1])), y1: Math.max(...pts.map(p => p[1])) };
};

let last = performance.now();
function frame(now) {
  const dt = (now - last) / 1000; last = now;
  if (S.playing && S.frames.length) {
    S.frame += dt * 30 * Number($('speed').value);
    if (S.frame >= S.frames.length) S.frame = $('loop').checked ? 0 : S.frames.length - 1;
    show();
  }
  renderer.render(scene, camera);
  requestAnimationFrame(frame);
}
requestAnimationFrame(frame);

// ---------------------------------------------------------------- files
function files(list) { $('files').innerHTML = ''; for (const f of list) $('files').add(new Option(f, f)); }
files(data.files);
async function post(url, body) {
  const r = await fetch(url, { method: 'POST', headers: { 'content-type': 'application/json' }, body: JSON.stringify(body) });
  const out = await r.json();
  if (!r.ok) { S.error = out.error; status('error: ' + out.error); return null; }
  return out;
}
$('save').onclick = async () => {
  const out = await post('/api/save', { name: $('name').value, settings: settings() });
  if (out) { S.saved = out.path; files(out.files); status('saved ' + out.path); }
};
$('load').onclick = async () => {
  const out = await post('/api/load', { name: $('files').value });
  if (out) { remember(); apply(out.settings); changed(); status('loaded ' + $('files').value); }
};

apply(data.settings);
S.ready = true;
status(`${n} vertices; left-drag paints, right-drag turns, wheel zooms`);
run();
