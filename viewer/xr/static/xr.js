// RockSupport WebXR page: the viewer's scene in three.js, with an "Enter VR" button only
// where navigator.xr supports immersive-vr. Data are Z-up (scene frame of the viewer);
// the `world` group turns them Y-up and shifts them so the user stands on the floor at a bolt.
import * as THREE from 'three';
import { GLTFLoader } from 'three/addons/loaders/GLTFLoader.js';
import { OrbitControls } from 'three/addons/controls/OrbitControls.js';

const params = new URLSearchParams(location.search);
const info = document.getElementById('info');
const xr = (window.__xr = { frames: 0, xrFrames: 0, session: false, state: null, selected: null,
                            grabbing: null, sent: 0, ready: false, errors: [] });

if (params.has('emulate')) {   // tests only: iwer emulates a headset (Chromium has no XR device)
  const { XRDevice, metaQuest3 } = await import('/vendor/iwer.module.js');
  const device = new XRDevice(metaQuest3);
  device.installRuntime({ forceInstall: true });
  window.__iwerDevice = device;
}

const renderer = new THREE.WebGLRenderer({ antialias: true, preserveDrawingBuffer: true });
renderer.setPixelRatio(window.devicePixelRatio);
renderer.setSize(window.innerWidth, window.innerHeight);
renderer.xr.enabled = true;
document.body.appendChild(renderer.domElement);

const scene = new THREE.Scene();
scene.background = new THREE.Color(0x202226);
scene.add(new THREE.HemisphereLight(0xffffff, 0x444444, 2.0));
const sun = new THREE.DirectionalLight(0xffffff, 1.5); sun.position.set(3, 10, 4); scene.add(sun);
const camera = new THREE.PerspectiveCamera(70, window.innerWidth / window.innerHeight, 0.05, 500);
camera.position.set(0, 1.7, 3);
const controls = new OrbitControls(camera, renderer.domElement);
controls.target.set(0, 2.5, 0);

const world = new THREE.Group();          // data frame (Z up) inside, turned Y-up
world.rotation.x = -Math.PI / 2;
scene.add(world);
const boltGroup = new THREE.Group(); world.add(boltGroup);
const boltMeshes = new Map();
const barGeom = new THREE.CylinderGeometry(0.03, 0.03, 1, 10).translate(0, 0.5, 0).rotateX(Math.PI / 2);

function toWorld(p) { return world.localToWorld(new THREE.Vector3(p[0], p[1], p[2])); }
function toData(v) { const q = world.worldToLocal(v.clone()); return [q.x, q.y, q.z]; }
xr.boltWorld = (id) => { const b = xr.state.bolts.find((x) => x.id === id);
  const h = toWorld(b.head), t = toWorld(b.tip); return { head: h.toArray(), tip: t.toArray() }; };

// ---- websocket to the viewer process ----
const ws = new WebSocket(`ws://${location.host}/ws`);
ws.onmessage = (ev) => { const m = JSON.parse(ev.data);
  if (m.type === 'state') applyState(m); else if (m.type === 'error') xr.errors.push(m.message); };
function send(msg) { if (ws.readyState === 1) { ws.send(JSON.stringify(msg)); xr.sent++; } }

let placed = false;
function applyState(s) {
  xr.state = s;
  if (!placed) {        // stand on the floor below the first (or selected) bolt
    world.position.set(-s.stand[0], -s.stand[2], s.stand[1]);
    placed = true;
    world.updateMatrixWorld(true);
    const look = toWorld(s.look);       // desktop view: eye height, facing the start bolt
    camera.position.set(0, 1.7, 0);
    controls.target.copy(look);
    camera.position.add(new THREE.Vector3(-look.x, 0, -look.z).setLength(0.01));
    controls.update(); placeGlb();
  }
  world.updateMatrixWorld(true);
  const seen = new Set();
  for (const b of s.bolts) {
    seen.add(b.id);
    let mesh = boltMeshes.get(b.id);
    if (!mesh) { mesh = new THREE.Mesh(barGeom, new THREE.MeshStandardMaterial()); mesh.userData.id = b.id;
                 boltGroup.add(mesh); boltMeshes.set(b.id, mesh); }
    const h = new THREE.Vector3(...b.head), t = new THREE.Vector3(...b.tip);
    mesh.position.copy(h); mesh.lookAt(t.clone().applyMatrix4(world.matrixWorld));
    mesh.scale.set(1, 1, h.distanceTo(t));
    mesh.material.color.setRGB(...b.color.map((c) => c / 255), THREE.SRGBColorSpace);
    mesh.material.emissive.setHex(b.id === s.selected ? 0x666600 : 0x000000);
  }
  for (const [id, mesh] of boltMeshes) if (!seen.has(id)) { boltGroup.remove(mesh); boltMeshes.delete(id); }
  xr.selected = s.selected;
  showInfo();
}

function showInfo() {
  const s = xr.state; if (!s) return;
  const b = s.bolts.find((x) => x.id === s.selected);
  const c = s.counts;
  let html = `<b>RockSupport XR</b> ${c.bolts} bolts, ${c.outside_all_cones} outside all cones, ` +
             `unsupported sets: ${c.unsupported_set_ids.join(', ') || 'none'}`;
  if (b) html += `<br><b>bolt ${b.id}</b> exposed ${b.exposed_cm} cm, deviation ${b.deviation_deg ?? '-'}°, ` +
                 `trend/plunge ${b.trend}/${b.plunge}<br>cones: ${b.inside.join(', ') || 'none'}; crosses planes: ${b.crossed.join(', ') || '-'}`;
  info.innerHTML = html;
  drawPanel(html.replace(/<br>/g, '\n').replace(/<[^>]+>/g, ''));
}

// ---- scene: LOD cloud and planes ----
async function loadScene() {
  const buf = await (await fetch('/cloud.bin')).arrayBuffer();
  const n = new Uint32Array(buf, 0, 1)[0];
  const xyz = new Float32Array(buf, 4, n * 3);
  const rgb = new Uint8Array(buf, 4 + n * 12, n * 3);
  const g = new THREE.BufferGeometry();
  g.setAttribute('position', new THREE.BufferAttribute(xyz, 3));
  g.setAttribute('color', new THREE.BufferAttribute(rgb, 3, true));
  world.add(new THREE.Points(g, new THREE.PointsMaterial({ size: 0.03, vertexColors: true })));
  const gltf = await new GLTFLoader().loadAsync('/scene.glb');
  gltf.scene.traverse((o) => { if (o.isPoints || /bolt/i.test(o.name)) o.visible = false;
    if (o.isMesh) { o.material.transparent = true; o.material.opacity = 0.5; o.material.side = THREE.DoubleSide; } });
  const off = (xr.state && xr.state.glb_offset) || [0, 0, 0];
  const holder = new THREE.Group();     // the glb is Y-up already: shift in world (Y-up) axes
  holder.add(gltf.scene); scene.add(holder);
  xr.glbHolder = holder; xr.glbOffset = off;
  placeGlb();
  xr.ready = true;
}
function placeGlb() { if (!xr.glbHolder) return; const o = xr.glbOffset;
  xr.glbHolder.position.set(world.position.x + o[0], world.position.y + o[2], world.position.z - o[1]); }

// ---- in-headset text panel ----
const panelCanvas = document.createElement('canvas'); panelCanvas.width = 512; panelCanvas.height = 192;
const panelTex = new THREE.CanvasTexture(panelCanvas);
const panel = new THREE.Mesh(new THREE.PlaneGeometry(0.4, 0.15), new THREE.MeshBasicMaterial({ map: panelTex, transparent: true }));
function drawPanel(text) {
  const ctx = panelCanvas.getContext('2d'); ctx.fillStyle = 'rgba(0,0,0,0.75)'; ctx.fillRect(0, 0, 512, 192);
  ctx.fillStyle = '#fff'; ctx.font = '22px sans-serif';
  const lines = [];
  for (const para of text.split('\n')) {   // wrap at the panel's width
    let cur = '';
    for (const w of para.split(' ')) {
      if (cur && ctx.measureText(cur + ' ' + w).width > 492) { lines.push(cur); cur = w; } else cur = cur ? cur + ' ' + w : w;
    }
    lines.push(cur);
  }
  lines.slice(0, 6).forEach((line, i) => ctx.fillText(line, 10, 28 + i * 30)); panelTex.needsUpdate = true;
}

// ---- controllers: ray select, grab-and-move on the rock, thumbstick fly, squeeze teleport ----
const raycaster = new THREE.Raycaster();
const rayGeom = new THREE.BufferGeometry().setFromPoints([new THREE.Vector3(0, 0, 0), new THREE.Vector3(0, 0, -1)]);
function controllerRay(ctrl) {
  const m = new THREE.Matrix4().extractRotation(ctrl.matrixWorld);
  raycaster.ray.origin.setFromMatrixPosition(ctrl.matrixWorld);
  raycaster.ray.direction.set(0, 0, -1).applyMatrix4(m);
  return raycaster;
}
function hitBolt(rc) { const hits = rc.intersectObjects([...boltMeshes.values()], false);
  return hits.length ? hits[0] : null; }

xr.controllers = [];
// tests and debugging: world pose of controller i and the bolt its ray hits (or null)
xr.controllerPose = (i) => { const c = xr.controllers[i]; c.updateMatrixWorld(true);
  const p = new THREE.Vector3(), q = new THREE.Quaternion(), s = new THREE.Vector3();
  c.matrixWorld.decompose(p, q, s); return { position: p.toArray(), quaternion: q.toArray() }; };
xr.rayHit = (i) => { const h = hitBolt(controllerRay(xr.controllers[i])); return h ? h.object.userData.id : null; };
for (let i = 0; i < 2; i++) {
  const ctrl = renderer.xr.getController(i);
  xr.controllers.push(ctrl);
  const line = new THREE.Line(rayGeom, new THREE.LineBasicMaterial({ color: 0xffff00 })); line.scale.z = 8;
  ctrl.add(line);
  if (i === 0) { ctrl.add(panel); panel.position.set(0, 0.12, -0.1); }
  ctrl.addEventListener('selectstart', () => {
    const h = hitBolt(controllerRay(ctrl));
    if (!h) return;
    const id = h.object.userData.id;
    send({ type: 'select', bolt: id });
    xr.grabbing = { ctrl, id, dist: h.distance, last: 0 };
    send({ type: 'move', bolt: id, phase: 'start', point: toData(h.point) });
  });
  ctrl.addEventListener('selectend', () => {
    if (!xr.grabbing || xr.grabbing.ctrl !== ctrl) return;
    const g = xr.grabbing; xr.grabbing = null;
    const rc = controllerRay(ctrl);
    send({ type: 'move', bolt: g.id, phase: 'end', point: toData(rc.ray.at(g.dist, new THREE.Vector3())) });
  });
  ctrl.addEventListener('squeezestart', () => {   // teleport to where the ray meets the floor
    const rc = controllerRay(ctrl);
    const t = -rc.ray.origin.y / rc.ray.direction.y;
    if (t > 0 && t < 50) { const p = rc.ray.at(t, new THREE.Vector3());
      world.position.x -= p.x; world.position.z -= p.z; placeGlb(); }
  });
  scene.add(ctrl);
}

function dragStep(time) {
  const g = xr.grabbing;
  if (!g || time - g.last < 50) return;     // ~20 Hz of moves at most
  g.last = time;
  const rc = controllerRay(g.ctrl);
  send({ type: 'move', bolt: g.id, phase: 'update', point: toData(rc.ray.at(g.dist, new THREE.Vector3())) });
}

function fly(frame, dt) {
  const session = renderer.xr.getSession(); if (!session) return;
  for (const src of session.inputSources) {
    const gp = src.gamepad; if (!gp || gp.axes.length < 4) continue;
    const ax = gp.axes[2], ay = gp.axes[3];
    if (Math.abs(ax) + Math.abs(ay) < 0.1) continue;
    const cam = renderer.xr.getCamera(); const dir = new THREE.Vector3(); cam.getWorldDirection(dir);
    const side = new THREE.Vector3().crossVectors(dir, new THREE.Vector3(0, 1, 0));
    const v = dir.multiplyScalar(-ay).add(side.multiplyScalar(ax)).multiplyScalar(2.0 * dt);   // 2 m/s
    world.position.sub(v); placeGlb();
  }
}

// ---- desktop: click a bolt to select it ----
renderer.domElement.addEventListener('click', (ev) => {
  const ndc = new THREE.Vector2((ev.clientX / window.innerWidth) * 2 - 1, -(ev.clientY / window.innerHeight) * 2 + 1);
  raycaster.setFromCamera(ndc, camera);
  const h = hitBolt(raycaster); if (h) send({ type: 'select', bolt: h.object.userData.id });
});

// ---- Enter VR, only where immersive-vr is supported ----
const button = document.getElementById('enter-vr');
if (navigator.xr && await navigator.xr.isSessionSupported('immersive-vr').catch(() => false)) {
  button.style.display = 'block';
  button.onclick = async () => {
    if (renderer.xr.getSession()) { await renderer.xr.getSession().end(); return; }
    const session = await navigator.xr.requestSession('immersive-vr', { optionalFeatures: ['local-floor'] });
    renderer.xr.setReferenceSpaceType('local-floor');
    await renderer.xr.setSession(session);
    xr.session = true; button.textContent = 'Exit VR';
    session.addEventListener('end', () => { xr.session = false; button.textContent = 'Enter VR'; });
  };
}

let last = performance.now();
renderer.setAnimationLoop((time, frame) => {
  const dt = Math.min((time - last) / 1000, 0.1); last = time;
  xr.frames++;
  if (frame) { xr.xrFrames++; fly(frame, dt); dragStep(time); }
  else controls.update();
  renderer.render(scene, camera);
});
window.addEventListener('resize', () => { camera.aspect = window.innerWidth / window.innerHeight;
  camera.updateProjectionMatrix(); renderer.setSize(window.innerWidth, window.innerHeight); });
loadScene().catch((e) => { xr.errors.push(String(e)); info.textContent = 'load failed: ' + e; });
