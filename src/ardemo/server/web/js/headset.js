// The headset page: a WebXR immersive-ar session (immersive-vr as a fallback) with hand tracking.
// Every XR frame it sends the right hand's 25 joint poses and the head pose to the server, which
// answers with the IK joints and feasibility; the Fetch twin (anchored at the calibrated robot
// base) is posed from that answer, and the twin and the virtual gripper turn a warning colour
// with a short reason when the target is out of reach, at a joint limit or the IK error > 1 cm.
//
// Frames: hand joints are in the WebXR reference space (local-floor: y up, metres). The server's
// calibration T_base_headset maps them into the robot base frame (z up); the twin and the scene
// markers live in a group whose matrix is its inverse, so they appear where the robot stands.
//
// Testing: ?emulate=quest3 loads Meta's IWER from the server's node_modules as the WebXR runtime
// (an emulated Quest 3 with tracked hands) and exposes it as window.__iwer. Without the flag IWER
// is never loaded. window.__ardemo exposes the page state for tests and debugging (read only, but
// for one test that seeds inFlight, the table the send rule reads).
import * as THREE from 'three';
import {
  COLORS, Label, Session, VirtualGripper, loadTwin, matrixFromRows, query, sceneMarkers,
  setTwinJoints, tintTwin, twinJoints, lights,
} from './common.js';

// The 25 WebXR hand joints in the order of the WebXR Hand Input spec (the protocol's order).
const JOINTS = [
  'wrist',
  'thumb-metacarpal', 'thumb-phalanx-proximal', 'thumb-phalanx-distal', 'thumb-tip',
  'index-finger-metacarpal', 'index-finger-phalanx-proximal', 'index-finger-phalanx-intermediate', 'index-finger-phalanx-distal', 'index-finger-tip',
  'middle-finger-metacarpal', 'middle-finger-phalanx-proximal', 'middle-finger-phalanx-intermediate', 'middle-finger-phalanx-distal', 'middle-finger-tip',
  'ring-finger-metacarpal', 'ring-finger-phalanx-proximal', 'ring-finger-phalanx-intermediate', 'ring-finger-phalanx-distal', 'ring-finger-tip',
  'pinky-finger-metacarpal', 'pinky-finger-phalanx-proximal', 'pinky-finger-phalanx-intermediate', 'pinky-finger-phalanx-distal', 'pinky-finger-tip',
];
const THUMB_TIP = 4;
const INDEX_TIP = 9;
// A frame is skipped (not sent, not recorded) while the oldest unanswered one is older than
// SEND_WINDOW_MS, or MAX_IN_FLIGHT are unanswered. The window is a time, not a frame count: the XR
// loop runs at 60-120 Hz, and a Wi-Fi round trip or a pause of the server's machine can pass 50 ms;
// frames within the window wait on the socket and are recorded when answered instead of lost.
// (Until 2026-12-17 the rule was 3 frames, 25-50 ms: every such pause cost samples.)
const SEND_WINDOW_MS = 150;
const MAX_IN_FLIGHT = 32; // a guard on the queue; at 60-120 Hz the window binds first
const PINCH_PRESS = 0.015; // m: thumb–index distance that counts as a pinch (button press)
const PINCH_RELEASE = 0.03; // m: distance that re-arms the pinch
const BUTTON_REACH = 0.07; // m: pinch point within this of a button presses it
const BUTTON_OFFSET = new THREE.Vector3(0.22, -0.4, -0.38); // from the head at session start (head yaw frame)

const params = query();
const $ = (id) => document.getElementById(id);
const ui = { status: $('status'), task: $('task'), enter: $('enter'), error: $('error') };

// ---- optional emulation (tests) --------------------------------------------------------------
let iwer = null;
const emulate = params.get('emulate');
if (emulate) {
  const IWER = await import('iwer');
  const configs = { quest3: IWER.metaQuest3, quest2: IWER.metaQuest2, questpro: IWER.metaQuestPro };
  // '<device>-vr': the same headset without immersive-ar (a browser that offers VR only).
  const vrOnly = emulate.endsWith('-vr');
  let config = configs[emulate.replace(/-vr$/, '')] || IWER.metaQuest3;
  if (vrOnly) config = { ...config, supportedSessionModes: config.supportedSessionModes.filter((m) => m !== 'immersive-ar') };
  iwer = new IWER.XRDevice(config);
  // forceInstall: Chromium on a secure origin already has a native navigator.xr (no devices).
  iwer.installRuntime({ forceInstall: true });
  iwer.primaryInputMode = 'hand';
  window.__iwer = iwer;
}

// ---- page state ------------------------------------------------------------------------------
const app = {
  connected: false,
  welcome: null,
  ready: false, // welcome received and twin loaded
  mode: null, // 'immersive-ar' | 'immersive-vr' once in XR
  referenceSpace: null,
  jointNames: [],
  robot: null,
  seq: 0,
  inFlight: new Map(),
  rttMs: null,
  lastFeedback: null,
  twinSeq: -1,
  stats: { sent: 0, replies: 0, skipped: 0, untracked: 0, errors: 0, xrFrames: 0 },
  errors: [],
  recording: false,
  episode: null,
  lastEpisode: null,
  recordStates: [],
  tracked: false,
  pinch: { armed: true, distance: null },
  calibration: { active: false, points: [], next: 0, captured: [], result: null, message: '' },
  buttons: {},
  headPlaced: false,
};
window.__ardemo = app;

// ---- three.js scene --------------------------------------------------------------------------
const canvas = $('view');
// No MSAA and no preserved drawing buffer: with software GL (headless Chromium, some standalone
// browsers) each cost a large share of a frame (bench/page_fps.py); screenshots still work.
const renderer = new THREE.WebGLRenderer({ canvas, antialias: false, alpha: true });
renderer.setPixelRatio(Math.min(window.devicePixelRatio, 2));
renderer.setSize(window.innerWidth, window.innerHeight);
renderer.xr.enabled = true;
const scene = new THREE.Scene();
const camera = new THREE.PerspectiveCamera(70, window.innerWidth / window.innerHeight, 0.02, 20);
camera.position.set(0.0, 1.55, 0.25); // preview before XR: where a user would stand (local-floor)
camera.lookAt(0.05, 0.75, -0.75);
scene.add(camera);
lights(scene);
window.addEventListener('resize', () => {
  camera.aspect = window.innerWidth / window.innerHeight;
  camera.updateProjectionMatrix();
  renderer.setSize(window.innerWidth, window.innerHeight);
});

// Everything in the robot base frame hangs under baseGroup (matrix = T_headset_base).
const baseGroup = new THREE.Group();
baseGroup.name = 'robot-base';
baseGroup.matrixAutoUpdate = false;
scene.add(baseGroup);
const T_base_headset = new THREE.Matrix4();

function setCalibration(rows) {
  T_base_headset.copy(matrixFromRows(rows));
  baseGroup.matrix.copy(T_base_headset).invert();
  baseGroup.matrixWorldNeedsUpdate = true;
}

// Floor grid in the base frame (the robot's floor), a hint of where the base stands.
const grid = new THREE.GridHelper(2, 20, 0x556677, 0x334455);
grid.rotation.x = Math.PI / 2; // GridHelper lies in x-z; the base frame's floor is x-y
baseGroup.add(grid);

const gripper = new VirtualGripper();
gripper.visible = false;
baseGroup.add(gripper);

// Joints of the tracked hand (headset frame).
const handDots = new THREE.InstancedMesh(new THREE.SphereGeometry(0.006, 8, 6), new THREE.MeshBasicMaterial({ color: 0xffffff }), JOINTS.length);
handDots.visible = false;
scene.add(handDots);

const reasonLabel = new Label('', { width: 0.22, color: '#ffb142' });
scene.add(reasonLabel);
const hud = new Label('', { width: 0.34 });
hud.position.set(0, -0.16, -0.6);
camera.add(hud);
// Always-visible state where the user looks (WebXR has no DOM inside the session): the link to
// the server, the take, and whether the right hand is tracked; a small strip below the view centre.
const indicators = {};
[['link', -0.085], ['rec', 0], ['hand', 0.085]].forEach(([name, x]) => {
  const l = new Label('', { width: 0.08 });
  l.name = `indicator-${name}`;
  l.position.set(x, -0.215, -0.6);
  camera.add(l);
  indicators[name] = l;
});
function updateIndicators() {
  indicators.link.setText(app.connected ? '● LINK' : '○ LINK', app.connected ? '#2ecc71' : '#e74c3c');
  indicators.rec.setText(app.recording ? '● REC' : '○ REC', app.recording ? '#ff4d4d' : '#b2bec3');
  const hand = !app.mode || app.tracked;
  indicators.hand.setText(hand ? '● HAND' : '○ HAND', hand ? '#2ecc71' : '#ffb142');
}
app.indicators = () => Object.fromEntries(Object.entries(indicators).map(([k, l]) => [k, l.text]));

function makeButton(name, text, color) {
  const g = new THREE.Group();
  g.name = `button-${name}`;
  const ball = new THREE.Mesh(new THREE.SphereGeometry(0.025, 24, 16), new THREE.MeshStandardMaterial({ color, emissive: 0x000000 }));
  const label = new Label(text, { width: 0.12 });
  label.position.set(0, 0.05, 0);
  g.add(ball, label);
  g.userData = { ball, label, name };
  scene.add(g);
  app.buttons[name] = g;
  return g;
}
const recButton = makeButton('record', 'REC', 0xc0392b);
const calButton = makeButton('calibrate', 'CAL', 0x8e44ad);
function placeButtons(headPos, headQuat) {
  // Yaw of the head only, so the buttons stand upright in front-right-below of the user.
  const e = new THREE.Euler().setFromQuaternion(headQuat, 'YXZ');
  const yaw = new THREE.Quaternion().setFromAxisAngle(new THREE.Vector3(0, 1, 0), e.y);
  const p = BUTTON_OFFSET.clone().applyQuaternion(yaw).add(headPos);
  recButton.position.copy(p);
  calButton.position.copy(p).add(new THREE.Vector3(0.12, 0, 0).applyQuaternion(yaw));
}
placeButtons(new THREE.Vector3(0, 1.6, 0), new THREE.Quaternion());

const calibGroup = new THREE.Group();
calibGroup.name = 'calibration-markers';
scene.add(calibGroup);

// ---- session protocol ------------------------------------------------------------------------
const deviceName = iwer ? `IWER ${emulate} (emulated)` : (navigator.userAgent.match(/OculusBrowser|Quest|VisionOS|Edg\/|HoloLens|Chrome|Safari|Firefox/) || ['browser'])[0];
let session = null;

function setStatus(text, cls = '') {
  ui.status.textContent = text;
  ui.status.className = cls;
}

function showError(text) {
  app.errors.push(text);
  if (app.errors.length > 50) app.errors.shift();
  ui.error.textContent = text;
}

function updateHud() {
  let text = '';
  if (!app.connected) text = 'Disconnected from server — reconnecting…';
  else if (app.calibration.active) text = app.calibration.message;
  else if (app.recording) text = `● REC ${app.lastFeedback && app.lastFeedback.sample != null ? app.lastFeedback.sample + 1 : 0} samples`;
  else if (app.calibration.message) text = app.calibration.message;
  else if (!app.tracked && app.mode) text = 'Right hand not tracked';
  hud.setText(text, app.recording ? '#ff7675' : null);
  updateIndicators();
}

// The joints and tint the twin shows now (set from the replies).
const twinShown = { joints: null, tint: null };
function sameJoints(a, b) {
  if (a === null || a.length !== b.length) return false;
  for (let i = 0; i < a.length; i++) if (a[i] !== b[i]) return false;
  return true;
}

function oldestUnansweredMs(now) {
  for (const sentAt of app.inFlight.values()) return now - sentAt; // a Map keeps insertion (= seq) order
  return 0;
}

function onFeedback(msg) {
  const sent = app.inFlight.get(msg.seq);
  if (sent !== undefined) {
    app.rttMs = performance.now() - sent;
    app.inFlight.delete(msg.seq);
  }
  for (const s of app.inFlight.keys()) if (s < msg.seq) app.inFlight.delete(s); // answered out of order = lost
  app.stats.replies += 1;
  app.lastFeedback = msg;
  if (app.robot) {
    // Only what changed: a held hand answers the same joints frame after frame, and the tint
    // changes only with the warning state (each costs a walk over the twin's links).
    if (!sameJoints(twinShown.joints, msg.joints)) {
      setTwinJoints(app.robot, app.jointNames, msg.joints);
      twinShown.joints = msg.joints;
    }
    app.twinSeq = msg.seq;
    const tint = msg.warning ? (msg.reason === 'untracked' ? COLORS.untracked : COLORS.warn) : null;
    if (tint !== twinShown.tint) {
      tintTwin(app.robot, tint);
      twinShown.tint = tint;
    }
  }
  gripper.setColor(msg.warning ? (msg.reason === 'untracked' ? COLORS.untracked : COLORS.warn) : COLORS.ok);
  gripper.quaternion.fromArray(msg.target.orientation); // x, y, z, w: three.js order
  if (!app.tracked) gripper.position.fromArray(msg.target.position);
  gripper.setOpening(msg.gripper ? 0.01 : 0.08);
  reasonLabel.setText(msg.warning && msg.reason !== 'untracked' ? msg.reason : '');
  if (app.recording !== msg.recording) app.recording = msg.recording;
  updateHud();
}

function onRecordState(msg) {
  app.recordStates.push(msg);
  app.recording = msg.recording;
  app.episode = msg.episode;
  if (msg.last_episode) app.lastEpisode = msg.last_episode;
  recButton.userData.label.setText(app.recording ? 'STOP' : 'REC');
  recButton.userData.ball.material.emissive.setHex(app.recording ? 0x661111 : 0x000000);
  updateHud();
}

function onCalibration(msg) {
  const c = app.calibration;
  if (msg.state === 'points') {
    c.active = true;
    c.points = msg.points;
    c.next = 0;
    c.captured = [];
    c.result = null;
    calibGroup.clear();
    for (const p of msg.points) {
      const m = new THREE.Mesh(new THREE.SphereGeometry(0.016, 16, 12), new THREE.MeshBasicMaterial({ color: COLORS.calib }));
      m.position.fromArray(p.headset); // where the marker is under the current calibration
      const l = new Label(`${p.index + 1}`, { width: 0.06 });
      l.position.fromArray(p.headset).add(new THREE.Vector3(0, 0.04, 0));
      calibGroup.add(m, l);
    }
    c.message = calibPrompt();
  } else if (msg.state === 'captured') {
    c.captured.push(msg.index);
    const marker = calibGroup.children[2 * msg.index];
    if (marker) marker.material.color.setHex(COLORS.ok);
    c.next = msg.index + 1;
    if (c.next >= c.points.length) {
      session.send({ type: 'calibration', action: 'solve' });
      c.message = 'Solving calibration…';
    } else {
      c.message = calibPrompt();
    }
  } else if (msg.state === 'solved') {
    c.active = false;
    c.result = msg;
    setCalibration(msg.matrix);
    calibGroup.clear();
    c.message = `Calibrated: RMS ${(msg.residual_rms * 1000).toFixed(1)} mm, max ${(msg.residual_max * 1000).toFixed(1)} mm`;
    setTimeout(() => { if (!c.active) { c.message = ''; updateHud(); } }, 6000);
  } else if (msg.state === 'set') {
    setCalibration(msg.matrix);
  } else if (msg.state === 'cancelled') {
    c.active = false;
    calibGroup.clear();
    c.message = '';
  }
  updateHud();
}

function calibPrompt() {
  const c = app.calibration;
  const p = c.points[c.next];
  const b = p.base.map((v) => v.toFixed(2)).join(', ');
  return `Pinch marker ${c.next + 1}/${c.points.length} (base ${b} m)`;
}

function onError(msg) {
  app.stats.errors += 1;
  showError(`${msg.code}: ${msg.message}`);
  if (msg.code === 'calibration_error') {
    app.calibration.message = msg.message;
    updateHud();
  }
}

async function connect() {
  session = new Session('headset', deviceName, {
    feedback: onFeedback,
    record_state: onRecordState,
    calibration: onCalibration,
    error: onError,
    close: (ev) => {
      app.connected = false;
      app.inFlight.clear();
      app.recording = false;
      setStatus(`Disconnected (${ev.code}${ev.reason ? ': ' + ev.reason : ''}); reconnecting…`, 'warn');
      updateHud();
      setTimeout(() => connect().catch(() => {}), 2000);
    },
  });
  const welcome = await session.connect();
  app.connected = true;
  app.welcome = welcome;
  app.jointNames = welcome.robot.joint_names;
  app.recording = welcome.recording;
  setCalibration(welcome.calibration);
  // A reconnect is a new server session with the default calibration: re-apply ours.
  if (app.calibration.result) session.send({ type: 'calibration', action: 'set', matrix: app.calibration.result.matrix });
  ui.task.textContent = `Task: ${welcome.task}${welcome.operator ? ' — operator ' + welcome.operator : ''}`;
  setStatus('Connected', 'ok');
  if (!app.robot) {
    const robot = await loadTwin(welcome.robot.urdf);
    robot.name = 'fetch-twin';
    baseGroup.add(robot);
    app.robot = robot;
    setTwinJoints(robot, app.jointNames, welcome.robot.home);
    const markers = sceneMarkers(welcome.scene || {});
    baseGroup.add(markers);
  }
  app.ready = true;
  updateHud();
  return welcome;
}

// ---- XR session ------------------------------------------------------------------------------
async function enterXR() {
  if (!navigator.xr) throw new Error('WebXR is not available in this browser (it needs https:// or localhost).');
  const attempts = [
    ['immersive-ar', { requiredFeatures: ['hand-tracking'], optionalFeatures: ['local-floor'] }],
    ['immersive-vr', { requiredFeatures: ['hand-tracking'], optionalFeatures: ['local-floor'] }],
  ];
  let xrSession = null;
  let lastError = null;
  for (const [mode, init] of attempts) {
    let supported = false;
    try { supported = await navigator.xr.isSessionSupported(mode); } catch (e) { lastError = e; }
    if (!supported) continue;
    try {
      xrSession = await navigator.xr.requestSession(mode, init);
      app.mode = mode;
      break;
    } catch (e) { lastError = e; }
  }
  if (!xrSession) throw new Error(`no immersive session with hand tracking: ${lastError ? lastError.message : 'not supported'}`);
  let spaceType = 'local-floor';
  try { await xrSession.requestReferenceSpace('local-floor'); } catch (e) { spaceType = 'local'; }
  app.referenceSpace = spaceType;
  renderer.xr.setReferenceSpaceType(spaceType);
  await renderer.xr.setSession(xrSession);
  app.headPlaced = false;
  xrSession.addEventListener('end', () => {
    app.mode = null;
    ui.enter.disabled = false;
    document.body.classList.remove('in-xr');
    setStatus('XR session ended', 'warn');
  });
  ui.enter.disabled = true;
  document.body.classList.add('in-xr');
  setStatus(`In ${app.mode} (${spaceType})`, 'ok');
  if (spaceType !== 'local-floor') app.calibration.message = 'No floor-level space: run CAL to align the twin';
  return app.mode;
}
app.enterXR = enterXR;

ui.enter.addEventListener('click', () => {
  enterXR().catch((e) => showError(e.message));
});

// ---- per-frame work --------------------------------------------------------------------------
const tmpM = new THREE.Matrix4();
const tmpV = new THREE.Vector3();
const pinchPoint = new THREE.Vector3();

function readRightHand(frame, ref) {
  for (const src of frame.session.inputSources) {
    if (!src.hand || src.handedness !== 'right') continue;
    const rows = [];
    for (const name of JOINTS) {
      const space = src.hand.get(name);
      const pose = space ? frame.getJointPose(space, ref) : null;
      if (!pose) return null; // a joint without a pose: treat the hand as not tracked
      const p = pose.transform.position;
      const o = pose.transform.orientation;
      rows.push([p.x, p.y, p.z, o.x, o.y, o.z, o.w]); // x, y, z, w as WebXR gives them
    }
    return rows;
  }
  return null;
}

function pressButtons(point) {
  for (const b of Object.values(app.buttons)) {
    b.getWorldPosition(tmpV);
    if (tmpV.distanceTo(point) <= BUTTON_REACH) {
      onButton(b.userData.name);
      return true;
    }
  }
  return false;
}

function onButton(name) {
  if (name === 'record') {
    session.send({ type: 'record', action: app.recording ? 'stop' : 'start' });
  } else if (name === 'calibrate') {
    const c = app.calibration;
    if (!c.active) session.send({ type: 'calibration', action: 'begin' });
    else if (c.captured.length >= 3) session.send({ type: 'calibration', action: 'solve' });
    else session.send({ type: 'calibration', action: 'cancel' });
  }
}

function onPinch(point) {
  if (pressButtons(point)) return;
  const c = app.calibration;
  if (c.active && c.next < c.points.length) session.send({ type: 'calibration', action: 'capture', index: c.next });
}

// A pinch is acted on after this frame was sent, so the server's latest frame is the pinched one
// (calibration captures use the server's copy of the pinch point).
let pendingPinch = null;

function onXRFrame(time, frame) {
  streamFrame(time, frame);
  if (pendingPinch) {
    const p = pendingPinch;
    pendingPinch = null;
    if (app.connected) onPinch(p);
  }
}

function streamFrame(time, frame) {
  app.stats.xrFrames += 1;
  const ref = renderer.xr.getReferenceSpace();
  const viewer = frame.getViewerPose(ref);
  if (viewer && !app.headPlaced) {
    const t = viewer.transform;
    placeButtons(new THREE.Vector3(t.position.x, t.position.y, t.position.z), new THREE.Quaternion(t.orientation.x, t.orientation.y, t.orientation.z, t.orientation.w));
    app.headPlaced = true;
  }
  const rows = readRightHand(frame, ref);
  app.tracked = rows !== null;
  updateIndicators();
  if (rows) {
    for (let i = 0; i < rows.length; i++) {
      tmpM.makeTranslation(rows[i][0], rows[i][1], rows[i][2]);
      handDots.setMatrixAt(i, tmpM);
    }
    handDots.instanceMatrix.needsUpdate = true;
    handDots.visible = true;
    const a = rows[THUMB_TIP];
    const b = rows[INDEX_TIP];
    pinchPoint.set((a[0] + b[0]) / 2, (a[1] + b[1]) / 2, (a[2] + b[2]) / 2);
    const d = Math.hypot(a[0] - b[0], a[1] - b[1], a[2] - b[2]);
    app.pinch.distance = d;
    if (app.pinch.armed && d < PINCH_PRESS) {
      app.pinch.armed = false;
      pendingPinch = pinchPoint.clone();
    } else if (!app.pinch.armed && d > PINCH_RELEASE) {
      app.pinch.armed = true;
    }
    // The virtual gripper sits at the grasp point of the hand, in the target orientation.
    gripper.position.copy(pinchPoint).applyMatrix4(T_base_headset);
    gripper.visible = true;
    reasonLabel.position.copy(pinchPoint).add(tmpV.set(0, 0.09, 0));
  } else {
    handDots.visible = false;
    app.stats.untracked += 1;
  }
  if (!app.connected) return;
  if (app.inFlight.size >= MAX_IN_FLIGHT || oldestUnansweredMs(performance.now()) > SEND_WINDOW_MS) {
    app.stats.skipped += 1;
    return;
  }
  const seq = app.seq++;
  const msg = { type: 'frame', seq, t: time / 1000, hand: { handedness: 'right', tracked: rows !== null } };
  if (rows) msg.hand.joints = rows;
  if (viewer) {
    const t = viewer.transform;
    msg.head = { position: [t.position.x, t.position.y, t.position.z], orientation: [t.orientation.x, t.orientation.y, t.orientation.z, t.orientation.w] };
  }
  if (app.rttMs !== null) msg.rtt_ms = app.rttMs;
  if (session.send(msg)) {
    app.inFlight.set(seq, performance.now());
    app.stats.sent += 1;
  }
}

renderer.setAnimationLoop((time, frame) => {
  if (frame) onXRFrame(time, frame);
  renderer.render(scene, camera);
});

// ---- test / debug hooks (read-only views of the page state) -----------------------------------
app.twinJoints = () => (app.robot ? twinJoints(app.robot, app.jointNames) : null);
app.twinGripWorld = () => {
  if (!app.robot || !app.robot.links.grip) return null;
  app.robot.updateMatrixWorld(true);
  const p = new THREE.Vector3();
  app.robot.links.grip.getWorldPosition(p);
  return [p.x, p.y, p.z];
};
app.buttonWorld = (name) => {
  const b = app.buttons[name];
  if (!b) return null;
  const p = new THREE.Vector3();
  b.getWorldPosition(p);
  return [p.x, p.y, p.z];
};
app.baseToHeadset = (p) => {
  const v = new THREE.Vector3(p[0], p[1], p[2]).applyMatrix4(baseGroup.matrix);
  return [v.x, v.y, v.z];
};

// ---- start -----------------------------------------------------------------------------------
connect().then(async () => {
  let ok = false;
  try { ok = navigator.xr && ((await navigator.xr.isSessionSupported('immersive-ar')) || (await navigator.xr.isSessionSupported('immersive-vr'))); } catch (e) { ok = false; }
  ui.enter.disabled = !ok;
  if (!ok) setStatus('Connected — this browser offers no immersive WebXR session (preview only).', 'warn');
}).catch((e) => {
  showError(e.message);
  setStatus('Cannot connect to the server; retrying…', 'error');
});
