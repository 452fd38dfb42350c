// The episode review page: pick an episode (filters by task / operator / source / verdict), see
// its EE path with key points and grasp/release marks in 3-D, the Fetch twin moving through the
// recorded joints along a timeline (play / pause / speed / scrub), joints and gripper over time,
// the quality flags and the replay video, and accept or reject it (with a reason).
// Keyboard: j / k next / previous episode, a accept, r reject (asks for the reason first), space
// play / pause, arrow keys step one sample.
//
// Data: GET /api/review/episodes (the list) and /api/review/episodes/<id> (one episode: positions
// in the robot base frame, z up, metres; joints in rad; quaternions x, y, z, w; null = unknown),
// POST /api/review/episodes/<id>/verdict. window.__episode exposes the page state for tests.
import * as THREE from 'three';
import { VirtualGripper, apiUrl, loadTwin, query, sceneMarkers, setTwinJoints, twinJoints } from './common.js';
import { baseFrameView } from './view3d.js';

const $ = (id) => document.getElementById(id);
const KEY_COLORS = { turn_dense: 0xd62728, grasp: 0x2ca02c, release: 0xff7f0e, endpoint: 0x1f3fff };
const JOINT_COLORS = ['#e6194b', '#3cb44b', '#ffe119', '#4363d8', '#f58231', '#911eb4', '#46f0f0'];

const page = {
  ready: false,
  list: [],
  filters: {},
  data: null,
  loaded: null,
  index: 0,
  playing: false,
  speed: 1,
  errors: [],
  robot: null,
};
window.__episode = page;
window.addEventListener('error', (e) => page.errors.push(String(e.message)));

// ---- 3-D view --------------------------------------------------------------------------------
const host = $('view3d');
const renderer = new THREE.WebGLRenderer({ canvas: $('view'), antialias: true, preserveDrawingBuffer: true });
renderer.setPixelRatio(Math.min(window.devicePixelRatio, 2));
const scene = new THREE.Scene();
scene.background = new THREE.Color(0x1e2328);
const { camera, controls } = baseFrameView(scene, $('view'), [0.5, 0, 0.5]);
const episodeGroup = new THREE.Group();
scene.add(episodeGroup);
const cursor = new THREE.Mesh(new THREE.SphereGeometry(0.012, 16, 12), new THREE.MeshBasicMaterial({ color: 0xffffff }));
cursor.visible = false;
scene.add(cursor);
const gripper = new VirtualGripper();
gripper.visible = false;

function resize() {
  renderer.setSize(host.clientWidth, host.clientHeight, false);
  camera.aspect = host.clientWidth / Math.max(1, host.clientHeight);
  camera.updateProjectionMatrix();
  drawPlots();
}
window.addEventListener('resize', resize);

let lastFrame = null;
let playTime = 0;
renderer.setAnimationLoop((now) => {
  const dt = lastFrame === null ? 0 : (now - lastFrame) / 1000;
  lastFrame = now;
  if (page.playing && page.data) {
    const t = page.data.time;
    playTime += dt * page.speed;
    if (playTime >= t[t.length - 1]) { playTime = t[t.length - 1]; setPlaying(false); }
    let i = page.index;
    while (i + 1 < t.length && t[i + 1] <= playTime) i += 1;
    if (i !== page.index) seek(i, false);
  }
  controls.update();
  renderer.render(scene, camera);
});

function clearEpisode() {
  while (episodeGroup.children.length) {
    const o = episodeGroup.children.pop();
    o.traverse((c) => { if (c.geometry) c.geometry.dispose(); });
  }
}

function drawEpisode(d) {
  clearEpisode();
  const pts = d.ee_pos.filter((p) => p[0] !== null).map((p) => new THREE.Vector3(p[0], p[1], p[2]));
  const path = new THREE.Line(new THREE.BufferGeometry().setFromPoints(pts), new THREE.LineBasicMaterial({ color: 0x4c9be8 }));
  path.name = 'ee-path';
  episodeGroup.add(path);
  for (const k of d.keys) {
    const m = new THREE.Mesh(new THREE.SphereGeometry(0.009, 12, 8), new THREE.MeshBasicMaterial({ color: KEY_COLORS[k.kind] || 0x999999 }));
    m.position.fromArray(d.ee_pos[k.index]);
    m.name = `key-${k.kind}`;
    episodeGroup.add(m);
  }
  for (const e of d.events) { // grasp / release marks: a ring around the path where the gripper changed
    const ring = new THREE.Mesh(new THREE.TorusGeometry(0.022, 0.004, 8, 24), new THREE.MeshBasicMaterial({ color: KEY_COLORS[e.kind] }));
    ring.position.fromArray(d.ee_pos[e.index]);
    ring.name = `event-${e.kind}`;
    episodeGroup.add(ring);
  }
  episodeGroup.add(sceneMarkers(d.scene || {}));
  if (pts.length) { // look at the demonstration, from the front-right of the robot
    const box = new THREE.Box3().setFromPoints(pts);
    const c = box.getCenter(new THREE.Vector3());
    const r = Math.max(0.25, box.getSize(new THREE.Vector3()).length());
    controls.target.copy(c);
    camera.position.set(c.x + 1.6 * r, c.y - 1.9 * r, c.z + 1.1 * r);
  }
}

// ---- plots (2-D canvas) ----------------------------------------------------------------------
function plotFrame(canvas) {
  const w = canvas.clientWidth;
  const h = canvas.clientHeight;
  canvas.width = w * (window.devicePixelRatio || 1);
  canvas.height = h * (window.devicePixelRatio || 1);
  const ctx = canvas.getContext('2d');
  ctx.setTransform(window.devicePixelRatio || 1, 0, 0, window.devicePixelRatio || 1, 0, 0);
  ctx.fillStyle = '#1e2328';
  ctx.fillRect(0, 0, w, h);
  return { ctx, w, h, left: 34, right: 6, top: 16, bottom: 16 };
}

function xOf(f, t, tmax) { return f.left + (f.w - f.left - f.right) * (tmax > 0 ? t / tmax : 0); }

function drawSeries(f, t, ys, lo, hi, color, step = false) {
  const { ctx } = f;
  const yOf = (v) => f.top + (f.h - f.top - f.bottom) * (1 - (v - lo) / Math.max(1e-9, hi - lo));
  const tmax = t[t.length - 1];
  ctx.strokeStyle = color;
  ctx.lineWidth = 1.3;
  ctx.beginPath();
  let pen = false;
  for (let i = 0; i < t.length; i++) {
    if (ys[i] === null) { pen = false; continue; }
    const x = xOf(f, t[i], tmax);
    const y = yOf(ys[i]);
    if (!pen) { ctx.moveTo(x, y); pen = true; } else if (step) { ctx.lineTo(x, yOf(ys[i - 1])); ctx.lineTo(x, y); } else ctx.lineTo(x, y);
  }
  ctx.stroke();
}

function decorate(f, d, title, lo, hi) {
  const { ctx } = f;
  const t = d.time;
  const tmax = t[t.length - 1];
  ctx.fillStyle = '#bbb';
  ctx.font = '11px sans-serif';
  ctx.fillText(title, f.left, 11);
  ctx.fillText(hi.toFixed(1), 2, f.top + 8);
  ctx.fillText(lo.toFixed(1), 2, f.h - f.bottom);
  ctx.fillText(`${tmax.toFixed(1)} s`, f.w - 40, f.h - 3);
  for (const e of d.events) {
    ctx.strokeStyle = e.kind === 'grasp' ? '#2ca02c' : '#ff7f0e';
    ctx.setLineDash([3, 3]);
    const x = xOf(f, e.t, tmax);
    ctx.beginPath(); ctx.moveTo(x, f.top); ctx.lineTo(x, f.h - f.bottom); ctx.stroke();
    ctx.setLineDash([]);
  }
  const x = xOf(f, t[page.index], tmax); // the cursor
  ctx.strokeStyle = '#ffffff';
  ctx.beginPath(); ctx.moveTo(x, f.top); ctx.lineTo(x, f.h - f.bottom); ctx.stroke();
}

function drawPlots() {
  const d = page.data;
  for (const id of ['plot-joints', 'plot-gripper']) {
    const f = plotFrame($(id));
    if (!d) continue;
    const t = d.time;
    if (id === 'plot-joints') {
      let lo = Infinity; let hi = -Infinity;
      for (const q of d.joints) for (const v of q) { if (v !== null) { lo = Math.min(lo, v); hi = Math.max(hi, v); } }
      d.joint_names.forEach((n, j) => {
        drawSeries(f, t, d.joints.map((q) => q[j]), lo, hi, JOINT_COLORS[j % JOINT_COLORS.length]);
        f.ctx.fillStyle = JOINT_COLORS[j % JOINT_COLORS.length];
        f.ctx.fillText(n.replace('_joint', ''), f.left + 70 + 62 * j, 11);
      });
      decorate(f, d, 'joints (rad)', lo, hi);
    } else {
      // untracked samples shaded, gripper (1 = closed) as a step, pinch distance (cm / 10)
      const tmax = t[t.length - 1];
      f.ctx.fillStyle = 'rgba(136,136,136,0.25)';
      for (let i = 0; i < t.length - 1; i++) if (!d.tracked[i]) f.ctx.fillRect(xOf(f, t[i], tmax), f.top, Math.max(1, xOf(f, t[i + 1], tmax) - xOf(f, t[i], tmax)), f.h - f.top - f.bottom);
      drawSeries(f, t, d.pinch.map((p) => (p === null ? null : Math.min(1.2, p * 10))), -0.1, 1.2, '#74b9ff');
      drawSeries(f, t, d.gripper, -0.1, 1.2, '#ffeaa7', true);
      decorate(f, d, 'gripper (yellow, 1 = closed) · pinch dm (blue) · grey = untracked', -0.1, 1.2);
    }
  }
}

for (const id of ['plot-joints', 'plot-gripper']) {
  $(id).addEventListener('click', (ev) => {
    if (!page.data) return;
    const r = $(id).getBoundingClientRect();
    const frac = Math.max(0, Math.min(1, (ev.clientX - r.left - 34) / (r.width - 40)));
    const t = page.data.time;
    const target = frac * t[t.length - 1];
    let i = 0;
    while (i + 1 < t.length && t[i + 1] <= target) i += 1;
    seek(i);
  });
}

// ---- timeline --------------------------------------------------------------------------------
function seek(i, fromUser = true) {
  const d = page.data;
  if (!d) return;
  page.index = Math.max(0, Math.min(d.n_samples - 1, i));
  if (fromUser) playTime = d.time[page.index];
  $('scrub').value = String(page.index);
  $('tlabel').textContent = `${d.time[page.index].toFixed(2)} / ${d.time[d.n_samples - 1].toFixed(2)} s · sample ${page.index + 1}/${d.n_samples}${d.tracked[page.index] ? '' : ' · untracked'}`;
  if (page.robot) setTwinJoints(page.robot, d.joint_names, d.joints[page.index]);
  gripper.setOpening(d.gripper[page.index] ? 0.01 : 0.08);
  gripper.visible = true;
  const p = d.ee_pos[page.index];
  cursor.visible = p[0] !== null;
  if (cursor.visible) cursor.position.fromArray(p);
  const video = $('video');
  if (fromUser && !$('video-box').hidden && video.readyState > 0) video.currentTime = Math.min(video.duration || 0, d.time[page.index]);
  drawPlots();
}
page.seek = (i) => seek(i);
page.twinJoints = () => (page.robot && page.data ? twinJoints(page.robot, page.data.joint_names) : null);

function setPlaying(on) {
  page.playing = on && !!page.data;
  if (page.playing && page.index >= page.data.n_samples - 1) seek(0);
  $('play').textContent = page.playing ? '❚❚' : '▶';
}
$('play').addEventListener('click', () => setPlaying(!page.playing));
$('speed').addEventListener('change', () => { page.speed = Number($('speed').value); });
$('scrub').addEventListener('input', () => { setPlaying(false); seek(Number($('scrub').value)); });

// ---- list and details ------------------------------------------------------------------------
const pct = (v) => (v === null || v === undefined ? '–' : `${Math.round(v * 100)}%`);
const esc = (s) => String(s ?? '').replace(/[&<>"]/g, (c) => ({ '&': '&amp;', '<': '&lt;', '>': '&gt;', '"': '&quot;' }[c]));
const verdictHtml = (v) => (v === 'accepted' ? '<span class="ok">accepted</span>' : v === 'rejected' ? '<span class="error">rejected</span>' : '<span class="small">unreviewed</span>');

function fillFilter(id, values, label) {
  const sel = $(id);
  const cur = sel.value;
  sel.innerHTML = `<option value="">${label}</option>` + values.map((v) => `<option value="${esc(v)}">${esc(v)}</option>`).join('');
  sel.value = values.includes(cur) ? cur : '';
}

async function api(path, options) {
  const r = await fetch(apiUrl(path), options);
  const body = await r.json().catch(() => ({ error: `HTTP ${r.status}` }));
  if (!r.ok) throw new Error(body.error || `HTTP ${r.status}`);
  return body;
}

async function refreshList() {
  const f = { task: $('f-task').value, operator: $('f-operator').value, source: $('f-source').value, verdict: $('f-verdict').value };
  const qs = Object.entries(f).filter(([, v]) => v).map(([k, v]) => `${k}=${encodeURIComponent(v)}`).join('&');
  const body = await api(`/api/review/episodes${qs ? `?${qs}` : ''}`);
  page.list = body.episodes;
  page.filters = body.filters;
  fillFilter('f-task', body.filters.task, 'all tasks');
  fillFilter('f-operator', body.filters.operator, 'all operators');
  fillFilter('f-source', body.filters.source, 'all sources');
  renderList();
}
for (const id of ['f-task', 'f-operator', 'f-source', 'f-verdict']) $(id).addEventListener('change', () => refreshList().catch(showError));

function renderList() {
  const tbody = $('list').querySelector('tbody');
  tbody.innerHTML = '';
  for (const e of page.list) {
    const q = e.quality || {};
    const tr = document.createElement('tr');
    tr.dataset.episode = e.id;
    if (e.id === page.loaded) tr.className = 'selected';
    const ok = q.success === true ? '<span class="ok">ok</span>' : q.success === false ? '<span class="error">fail</span>' : '–';
    tr.innerHTML = `<td class="small">${esc(e.id)}</td><td>${esc(e.task)}</td><td>${esc(e.source)}</td><td class="num">${e.duration_s.toFixed(1)}</td>`
      + `<td class="num">${pct(q.tracked_fraction)}</td><td>${ok}</td><td>${verdictHtml(e.verdict)}</td>`;
    tr.addEventListener('click', () => load(e.id).catch(showError));
    tbody.appendChild(tr);
  }
}

function renderDetail() {
  const d = page.data;
  $('detail').hidden = !d;
  if (!d) return;
  $('d-title').textContent = d.id;
  $('d-meta').textContent = `${d.task} · ${d.source}${d.operator ? ` · ${d.operator}` : ''}${d.device ? ` · ${d.device}` : ''} · ${d.created} · ${d.n_samples} samples · ${d.duration_s.toFixed(2)} s${d.complete ? '' : ' · INCOMPLETE'}`;
  const q = d.quality;
  const rows = q ? [
    ['tracked', pct(q.tracked_fraction)], ['reachable', pct(q.reachable_fraction)],
    ['IK error p95', q.ik_error_p95_m === null ? '–' : `${(q.ik_error_p95_m * 1000).toFixed(1)} mm`],
    ['velocity-limited', pct(q.velocity_limited_fraction)], ['duration', `${q.duration_s.toFixed(2)} s`],
    ['replay in ardemo\'s judge', q.success === null ? `– ${esc(q.judge_error)}` : (q.success ? '<span class="ok">success</span>' : '<span class="error">failure</span>') + (q.final_distance_m === null ? '' : ` (${(q.final_distance_m * 100).toFixed(1)} cm)`)],
  ] : [['quality flags', 'not computed yet (ardemo review DATASET --assess)']];
  $('quality').querySelector('tbody').innerHTML = rows.map(([k, v]) => `<tr><td>${k}</td><td class="num">${v}</td></tr>`).join('');
  $('d-verdict').innerHTML = verdictHtml(d.verdict);
  $('d-reason').textContent = d.verdict ? `${d.verdict_reason ? `“${d.verdict_reason}” ` : ''}${d.verdict_by ? `by ${d.verdict_by} ` : ''}${d.verdict_at || ''}` : '';
  const vb = $('video-box');
  vb.hidden = !d.video;
  if (d.video) $('video').src = apiUrl(`/api/review/episodes/${encodeURIComponent(d.id)}/video`);
  else $('video').removeAttribute('src');
}

async function load(id) {
  setPlaying(false);
  const d = await api(`/api/review/episodes/${encodeURIComponent(id)}`);
  page.data = d;
  page.loaded = d.id;
  $('empty').hidden = true;
  $('scrub').max = String(d.n_samples - 1);
  drawEpisode(d);
  renderDetail();
  renderList();
  $('vmsg').textContent = '';
  $('reason').value = d.verdict === 'rejected' ? d.verdict_reason : '';
  history.replaceState(null, '', `${location.pathname}?${new URLSearchParams({ ...Object.fromEntries(query()), id: d.id })}`);
  seek(0);
}

async function judge(verdict) {
  const d = page.data;
  if (!d) return;
  const reason = $('reason').value.trim();
  if (verdict === 'rejected' && !reason) {
    $('vmsg').textContent = 'type why it is rejected, then press Enter or Reject';
    $('reason').focus();
    return;
  }
  const out = await api(`/api/review/episodes/${encodeURIComponent(d.id)}/verdict`, {
    method: 'POST', headers: { 'Content-Type': 'application/json' },
    body: JSON.stringify({ verdict, reason: verdict === 'rejected' ? reason : '', by: 'console' }),
  });
  Object.assign(d, out);
  $('vmsg').textContent = `${out.verdict} ✓`;
  renderDetail();
  await refreshList();
}
$('accept').addEventListener('click', () => judge('accepted').catch(showError));
$('reject').addEventListener('click', () => judge('rejected').catch(showError));
$('reason').addEventListener('keydown', (ev) => {
  if (ev.key === 'Enter') { ev.preventDefault(); judge('rejected').catch(showError); $('reason').blur(); }
  if (ev.key === 'Escape') $('reason').blur();
});

function step(delta) {
  if (!page.list.length) return;
  const i = page.list.findIndex((e) => e.id === page.loaded);
  const j = i < 0 ? 0 : Math.max(0, Math.min(page.list.length - 1, i + delta));
  load(page.list[j].id).catch(showError);
}

document.addEventListener('keydown', (ev) => {
  if (ev.target && (ev.target.tagName === 'INPUT' && ev.target.type === 'text')) return;
  if (ev.key === 'j') step(1);
  else if (ev.key === 'k') step(-1);
  else if (ev.key === 'a') judge('accepted').catch(showError);
  else if (ev.key === 'r') judge('rejected').catch(showError);
  else if (ev.key === ' ') { ev.preventDefault(); setPlaying(!page.playing); }
  else if (ev.key === 'ArrowRight') { setPlaying(false); seek(page.index + 1); }
  else if (ev.key === 'ArrowLeft') { setPlaying(false); seek(page.index - 1); }
  else return;
  if (ev.target && ev.target.tagName === 'INPUT') ev.preventDefault();
});

function showError(e) {
  page.errors.push(String(e.message || e));
  $('vmsg').textContent = String(e.message || e);
}

// ---- start -----------------------------------------------------------------------------------
$('console-link').href = apiUrl('/console');
resize();
(async () => {
  page.robot = await loadTwin('/robot/fetch.urdf');
  scene.add(page.robot);
  if (page.robot.links.grip) page.robot.links.grip.add(gripper);
  await refreshList();
  const want = query().get('id');
  if (want) await load(want);
  page.ready = true;
})().catch((e) => { showError(e); page.ready = true; });
