// Review a take in the headset, right after STOP: the twin replays the recorded take in place (a
// second copy of the Fetch, where the live twin stands, moving through the recorded joints with
// the gripper opening and closing, looping) and two pinchable buttons appear above REC / CAL:
// ACCEPT (the take is accepted) and REDO (it is rejected with the reason "redo" and a new take
// starts at once). Starting a take any other way (REC) leaves the last one unreviewed.
//
// This module is loaded by headset.html beside headset.js and only reads the page's state
// (window.__ardemo: record states, the pinch, the twin and its scene); it needs no hook in
// headset.js. Per-frame work runs from onBeforeRender of an invisible ticker object, which
// three.js calls inside the WebXR frame loop too. Data: GET /api/review/episodes/<id>; verdicts:
// POST /api/review/episodes/<id>/verdict; the new take: POST /api/record (docs/protocol.md).
// window.__takeReview exposes the state for tests.
import * as THREE from 'three';
import { Label, VirtualGripper, apiUrl, loadTwin, setTwinJoints, tintTwin, twinJoints } from './common.js';

const BUTTON_REACH = 0.07; // m: as the page's own buttons
const ABOVE = new THREE.Vector3(0, 0.13, 0); // the review buttons sit this far above REC / CAL
const THUMB_TIP = 4;
const INDEX_TIP = 9;

const review = {
  state: 'idle', // idle | loading | replaying | sending | done
  episode: null,
  data: null,
  index: 0,
  replays: 0,
  decision: null,
  errors: [],
  buttons: {},
};
window.__takeReview = review;

function waitForPage() {
  return new Promise((resolve) => {
    const poll = () => (window.__ardemo && window.__ardemo.robot && window.__ardemo.robot.parent ? resolve(window.__ardemo) : setTimeout(poll, 50));
    poll();
  });
}

const app = await waitForPage();
const baseGroup = app.robot.parent; // robot base frame (its matrix = T_headset_base)
const scene = baseGroup.parent;
const ghost = await loadTwin(app.welcome.robot.urdf);
ghost.name = 'take-replay-twin';
ghost.visible = false;
tintTwin(ghost, 0x74b9ff);
baseGroup.add(ghost);
const grip = new VirtualGripper();
grip.setColor(0x74b9ff);
if (ghost.links.grip) ghost.links.grip.add(grip);

function makeButton(name, text, color) {
  const g = new THREE.Group();
  g.name = `review-button-${name}`;
  const ball = new THREE.Mesh(new THREE.SphereGeometry(0.025, 24, 16), new THREE.MeshStandardMaterial({ color }));
  const label = new Label(text, { width: 0.12 });
  label.position.set(0, 0.05, 0);
  g.add(ball, label);
  g.visible = false;
  scene.add(g);
  review.buttons[name] = g;
  return g;
}
const acceptButton = makeButton('accept', 'ACCEPT', 0x27ae60);
const redoButton = makeButton('redo', 'REDO', 0xe67e22);
const title = new Label('', { width: 0.3 });
title.visible = false;
scene.add(title);

function place() {
  const rec = app.buttonWorld('record');
  const cal = app.buttonWorld('calibrate');
  if (!rec || !cal) return;
  acceptButton.position.fromArray(rec).add(ABOVE);
  redoButton.position.fromArray(cal).add(ABOVE);
  title.position.copy(acceptButton.position).lerp(redoButton.position, 0.5).add(new THREE.Vector3(0, 0.1, 0));
}

function show(on, text = '') {
  place();
  acceptButton.visible = redoButton.visible = on;
  title.setText(text);
  title.visible = text !== '';
  ghost.visible = on;
  app.robot.visible = !on;
}

async function api(path, body) {
  const r = await fetch(apiUrl(path), body === undefined ? undefined : { method: 'POST', headers: { 'Content-Type': 'application/json' }, body: JSON.stringify(body) });
  const out = await r.json().catch(() => ({}));
  if (!r.ok) throw new Error(out.error || `HTTP ${r.status}`);
  return out;
}

async function begin(id) {
  review.state = 'loading';
  review.episode = id;
  review.decision = null;
  review.replays = 0;
  try {
    const d = await api(`/api/review/episodes/${encodeURIComponent(id)}`);
    if (review.episode !== id || review.state !== 'loading') return; // a new take started meanwhile
    review.data = d;
    review.index = 0;
    review.t0 = performance.now();
    review.state = 'replaying';
    show(true, 'replay of the take: accept or redo?');
  } catch (e) {
    review.errors.push(String(e.message || e));
    review.state = 'idle';
  }
}

function end(text = '') {
  review.state = review.decision ? 'done' : 'idle';
  show(false, text);
  if (text) setTimeout(() => { if (review.state !== 'replaying') title.visible = false; }, 1500);
}

async function decide(which) {
  if (review.state !== 'replaying') return;
  const id = review.episode;
  review.state = 'sending';
  try {
    if (which === 'accept') {
      await api(`/api/review/episodes/${encodeURIComponent(id)}/verdict`, { verdict: 'accepted', reason: '', by: 'headset' });
    } else {
      await api(`/api/review/episodes/${encodeURIComponent(id)}/verdict`, { verdict: 'rejected', reason: 'redo', by: 'headset' });
      await api('/api/record', { action: 'start', session: app.welcome.session });
    }
    review.decision = which;
    end(which === 'accept' ? 'take accepted ✓' : 'redo: recording a new take');
  } catch (e) {
    review.errors.push(String(e.message || e));
    review.state = 'replaying';
    title.setText(`could not ${which}: ${e.message || e}`);
  }
}

// ---- per frame ---------------------------------------------------------------------------------
let seenStates = app.recordStates.length;
let wasArmed = true;
const mA = new THREE.Matrix4();
const pA = new THREE.Vector3();
const pB = new THREE.Vector3();
const tmp = new THREE.Vector3();

function pinchPoint() {
  const dots = scene.children.find((o) => o.isInstancedMesh && o.count === 25);
  if (!dots || !dots.visible) return null;
  dots.getMatrixAt(THUMB_TIP, mA);
  pA.setFromMatrixPosition(mA);
  dots.getMatrixAt(INDEX_TIP, mA);
  pB.setFromMatrixPosition(mA);
  return pA.clone().lerp(pB, 0.5);
}

function tick() {
  // a take ended (STOP, saved) -> review it; a take started -> drop the review
  while (seenStates < app.recordStates.length) {
    const msg = app.recordStates[seenStates++];
    if (msg.action === 'stop' && msg.saved && msg.last_episode) begin(msg.last_episode);
    else if (msg.action === 'start' && review.state !== 'done') { review.episode = null; if (review.state !== 'idle') end(); }
  }
  if (review.state === 'replaying' && review.data) {
    const d = review.data;
    const t = d.time;
    const dur = t[t.length - 1];
    const now = ((performance.now() - review.t0) / 1000);
    review.replays = Math.floor(now / Math.max(dur, 1e-3));
    const tt = dur > 0 ? now % dur : 0;
    let i = review.index <= t.length - 1 && t[review.index] <= tt ? review.index : 0;
    while (i + 1 < t.length && t[i + 1] <= tt) i += 1;
    review.index = i;
    setTwinJoints(ghost, d.joint_names, d.joints[i]);
    review.gripper = d.gripper[i];
    grip.setOpening(d.gripper[i] ? 0.01 : 0.08);
  }
  const armed = app.pinch.armed;
  if (wasArmed && !armed && review.state === 'replaying') { // a pinch started
    const p = pinchPoint();
    if (p) {
      for (const [name, b] of Object.entries(review.buttons)) {
        if (b.getWorldPosition(tmp).distanceTo(p) <= BUTTON_REACH) { decide(name); break; }
      }
    }
  }
  wasArmed = armed;
}

const ticker = new THREE.Mesh(new THREE.BoxGeometry(0.001, 0.001, 0.001), new THREE.MeshBasicMaterial({ colorWrite: false, depthWrite: false }));
ticker.frustumCulled = false;
ticker.onBeforeRender = () => { // once per view (twice per XR frame): tick() is idempotent within a frame
  try { tick(); } catch (e) { review.errors.push(String(e.message || e)); }
};
scene.add(ticker);

// ---- test hooks ----------------------------------------------------------------------------------
review.buttonWorld = (name) => {
  const b = review.buttons[name];
  if (!b) return null;
  place();
  const p = b.getWorldPosition(new THREE.Vector3());
  return [p.x, p.y, p.z];
};
review.ghostJoints = () => twinJoints(ghost, review.data ? review.data.joint_names : app.jointNames);
review.ready = true;
