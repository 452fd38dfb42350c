// The operator console: a live 3-D view (robot base frame, z up) of the selected headset's hand,
// EE target and twin; session state of every connected headset and ROS-TCP client; record /
// stop / discard; the dataset's episode list. State arrives as 'state' messages over the same
// session WebSocket the headsets use (client kind "console"); the episode list is fetched from
// GET /api/episodes whenever the server says it changed.
import * as THREE from 'three';
import { COLORS, Session, VirtualGripper, apiUrl, loadTwin, sceneMarkers, setTwinJoints, tintTwin } from './common.js';
import { baseFrameView } from './view3d.js';

const $ = (id) => document.getElementById(id);
const con = {
  connected: false,
  state: null,
  selected: null,
  episodes: [],
  episodesVersion: -1,
  replies: [],
  errors: [],
  robot: null,
  ready: false,
};
window.__console = con;

// ---- 3-D view --------------------------------------------------------------------------------
const host = $('view3d');
const canvas = $('view');
const renderer = new THREE.WebGLRenderer({ canvas, antialias: true, preserveDrawingBuffer: true });
renderer.setPixelRatio(Math.min(window.devicePixelRatio, 2));
const scene = new THREE.Scene();
scene.background = new THREE.Color(0x1e2328);
const { camera, controls } = baseFrameView(scene, canvas, [0.45, 0, 0.55]);

const handDots = new THREE.InstancedMesh(new THREE.SphereGeometry(0.007, 8, 6), new THREE.MeshBasicMaterial({ color: 0xffffff }), 25);
handDots.visible = false;
scene.add(handDots);
const target = new VirtualGripper();
target.setColor(COLORS.target);
target.visible = false;
scene.add(target);
const achieved = new THREE.Mesh(new THREE.SphereGeometry(0.012, 16, 12), new THREE.MeshBasicMaterial({ color: COLORS.ok }));
achieved.visible = false;
scene.add(achieved);
let markers = null;

function resize() {
  const w = host.clientWidth;
  const h = host.clientHeight;
  renderer.setSize(w, h, false);
  camera.aspect = w / Math.max(1, h);
  camera.updateProjectionMatrix();
}
window.addEventListener('resize', resize);
resize();
renderer.setAnimationLoop(() => { controls.update(); renderer.render(scene, camera); });

const tmpM = new THREE.Matrix4();
function showLive(h) {
  const live = h && h.live;
  if (!live) {
    handDots.visible = target.visible = achieved.visible = false;
    return;
  }
  if (con.robot) {
    setTwinJoints(con.robot, con.state.robot.joint_names, live.joints);
    tintTwin(con.robot, h.reason ? (h.reason === 'untracked' ? COLORS.untracked : COLORS.warn) : null);
  }
  target.position.fromArray(live.target.position);
  target.quaternion.fromArray(live.target.orientation); // x, y, z, w: three.js order
  target.setOpening(live.gripper ? 0.01 : 0.08);
  target.visible = true;
  achieved.position.fromArray(live.achieved.position);
  achieved.visible = true;
  if (live.hand) {
    live.hand.forEach((p, i) => { tmpM.makeTranslation(p[0], p[1], p[2]); handDots.setMatrixAt(i, tmpM); });
    handDots.instanceMatrix.needsUpdate = true;
    handDots.visible = true;
  } else {
    handDots.visible = false;
  }
}

// ---- tables ----------------------------------------------------------------------------------
const fmt = (v, d = 1) => (v === null || v === undefined || Number.isNaN(v) ? '–' : Number(v).toFixed(d));

function renderHeadsets() {
  const tbody = $('headsets').querySelector('tbody');
  tbody.innerHTML = '';
  const heads = con.state ? con.state.headsets : [];
  if (con.selected && !heads.find((h) => h.id === con.selected)) con.selected = null;
  if (!con.selected && heads.length) con.selected = heads[0].id;
  for (const h of heads) {
    const tr = document.createElement('tr');
    tr.dataset.session = h.id;
    if (h.id === con.selected) tr.className = 'selected';
    const state = h.recording ? `<span class="error">● REC ${h.samples}</span>` : (h.reason ? `<span class="warn">${h.reason}</span>` : '<span class="ok">ok</span>');
    tr.innerHTML = `<td><input type="radio" name="sel" ${h.id === con.selected ? 'checked' : ''}></td><td>${h.id}</td><td>${h.device || ''}</td>`
      + `<td class="num">${fmt(h.fps, 0)}</td><td class="num">${fmt(h.server_ms, 2)}</td><td class="num">${fmt(h.rtt_ms, 0)}</td>`
      + `<td class="num">${h.pos_error === null ? '–' : (h.pos_error * 1000).toFixed(1)}</td><td>${state}</td><td class="small">${h.episode || h.last_episode || ''}</td>`;
    tr.addEventListener('click', () => { con.selected = h.id; renderHeadsets(); });
    tbody.appendChild(tr);
  }
  const sel = heads.find((h) => h.id === con.selected);
  $('record').disabled = !sel || sel.recording;
  $('stop').disabled = !sel || !sel.recording;
  $('discard').disabled = !sel || !sel.recording;
  showLive(sel);
}

function renderRos() {
  const clients = con.state ? con.state.ros_clients : [];
  const port = con.state ? con.state.ros_port : null;
  if (!clients.length) { $('ros').textContent = port ? `listening on port ${port}; no clients` : 'ROS-TCP endpoint off'; return; }
  $('ros').innerHTML = clients.map((c) => `<div>${c.peer || c.host || JSON.stringify(c)}${c.recording ? ' <span class="error">● REC</span>' : ''}</div>`).join('');
}

function renderEpisodes() {
  const tbody = $('episodes').querySelector('tbody');
  tbody.innerHTML = '';
  for (const e of con.episodes) {
    const tr = document.createElement('tr');
    tr.dataset.episode = e.id;
    tr.innerHTML = `<td class="small">${e.id}</td><td>${e.task}</td><td>${e.source}</td><td class="num">${e.n_samples}</td>`
      + `<td class="num">${fmt(e.duration_s, 1)}</td><td>${e.complete ? '<span class="ok">yes</span>' : '<span class="warn">no</span>'}</td>`;
    tbody.appendChild(tr);
  }
}

async function refreshEpisodes() {
  const r = await fetch(apiUrl('/api/episodes'));
  if (!r.ok) return;
  const body = await r.json();
  con.episodes = body.episodes;
  con.episodesVersion = body.episodes_version;
  renderEpisodes();
}

// ---- session ---------------------------------------------------------------------------------
let session = null;
function send(action) {
  if (!con.selected) return;
  session.send({ type: 'record', action, session: con.selected });
}
$('record').addEventListener('click', () => send('start'));
$('stop').addEventListener('click', () => send('stop'));
$('discard').addEventListener('click', () => send('discard'));

async function connect() {
  session = new Session('console', 'operator console', {
    state: (msg) => {
      con.state = msg;
      $('summary').textContent = `task ${msg.task}${msg.operator ? ' · operator ' + msg.operator : ''} · dataset ${msg.dataset} · up ${fmt(msg.uptime_s, 0)} s · ${msg.headsets.length} headset(s)`;
      renderHeadsets();
      renderRos();
      if (msg.episodes_version !== con.episodesVersion) refreshEpisodes();
    },
    record_state: (msg) => {
      con.replies.push(msg);
      $('recmsg').textContent = msg.recording ? `recording ${msg.episode}` : (msg.last_episode ? `saved ${msg.last_episode}` : 'stopped (empty take)');
      refreshEpisodes();
    },
    error: (msg) => { con.errors.push(msg); $('recmsg').textContent = msg.message; },
    close: () => {
      con.connected = false;
      $('conn').textContent = 'disconnected; reconnecting…';
      setTimeout(() => connect().catch(() => {}), 2000);
    },
  });
  const welcome = await session.connect();
  con.connected = true;
  $('conn').textContent = `connected (protocol ${welcome.protocol})`;
  if (!con.robot) {
    con.robot = await loadTwin(welcome.robot.urdf);
    scene.add(con.robot);
    setTwinJoints(con.robot, welcome.robot.joint_names, welcome.robot.home);
    markers = sceneMarkers(welcome.scene || {});
    scene.add(markers);
  }
  con.ready = true;
  await refreshEpisodes();
}

connect().catch((e) => { $('conn').textContent = `cannot connect: ${e.message}`; });
