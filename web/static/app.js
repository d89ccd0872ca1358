// FiMa-Reader's web UI: one page per hash (#live, #camera, ...), talking to the reader's own
// HTTP API (docs/http-api.md). Plain JavaScript, no framework, no CDN: the appliance runs offline.
'use strict';

const session = { user: '', role: '', csrf: '' };
const pages = ['setup', 'login', 'live', 'camera', 'calibration', 'markers', 'logs', 'backup', 'users'];
const $ = (id) => document.getElementById(id);

// ---- talking to the API ----

class ApiError extends Error {
  constructor(status, message) { super(message); this.status = status; }
}

async function api(method, path, body, contentType) {
  const options = { method, headers: {}, credentials: 'same-origin' };
  if (body !== undefined) {
    if (contentType) {
      options.headers['Content-Type'] = contentType;
      options.body = body;
    } else {
      options.headers['Content-Type'] = 'application/json';
      options.body = JSON.stringify(body);
    }
  }
  if (method !== 'GET' && session.csrf) options.headers['X-CSRF-Token'] = session.csrf;
  const res = await fetch(path, options);
  const type = res.headers.get('Content-Type') || '';
  const data = type.includes('application/json') ? await res.json() : await res.text();
  if (!res.ok) {
    if (res.status === 401 && !path.startsWith('/api/auth/')) { await start(); }
    throw new ApiError(res.status, (data && data.error) || res.statusText);
  }
  return data;
}

function say(text, isError) {
  const m = $('message');
  m.textContent = text;
  m.className = isError ? 'error' : '';
  m.hidden = false;
  clearTimeout(say.timer);
  say.timer = setTimeout(() => { m.hidden = true; }, isError ? 10000 : 4000);
}

// Runs an action, showing its error (the server's message) instead of throwing.
async function attempt(action, success) {
  try {
    const result = await action();
    if (success) say(typeof success === 'function' ? success(result) : success, false);
    return result;
  } catch (e) {
    say(e.message, true);
    return undefined;
  }
}

function el(tag, attrs, ...children) {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs || {})) {
    if (k === 'class') e.className = v;
    else if (k.startsWith('on')) e.addEventListener(k.slice(2), v);
    else e.setAttribute(k, v);
  }
  for (const c of children) e.append(c instanceof Node ? c : document.createTextNode(String(c)));
  return e;
}

const fixed = (v, n) => (typeof v === 'number' ? v.toFixed(n) : '-');

// ---- pages ----

let current = '';
const loaders = {};
const leavers = {};

function showPage(name) {
  // Already on the live view with its socket open (a login's route, then a #live link or hash):
  // nothing to leave or load; closing and opening the socket again would only drop a frame.
  if (name === current && name === 'live' && live.ws) return;
  if (current && leavers[current]) leavers[current]();
  current = name;
  for (const p of pages) $('page-' + p).hidden = p !== name;
  for (const a of document.querySelectorAll('nav a')) a.classList.toggle('current', a.dataset.page === name);
  if (loaders[name]) loaders[name]();
}

function route() {
  if (!session.user) return;
  const name = location.hash.replace('#', '') || 'live';
  showPage(pages.includes(name) && name !== 'setup' && name !== 'login' ? name : 'live');
}

async function start() {
  const s = await api('GET', '/api/auth/state');
  session.user = s.logged_in ? s.user : '';
  session.role = s.logged_in ? s.role : '';
  session.csrf = s.logged_in ? s.csrf_token : '';
  $('nav').hidden = !s.logged_in;
  $('who').hidden = !s.logged_in;
  $('who-name').textContent = s.logged_in ? `${s.user} (${s.role})` : '';
  document.body.classList.toggle('viewer-only', s.logged_in && s.role !== 'admin');
  if (s.setup_required) return showPage('setup');
  if (!s.logged_in) return showPage('login');
  route();
}

// The message bar cleared: the last page's message is not the next page's.
function clearMessage() {
  $('message').hidden = true;
  clearTimeout(say.timer);
}

function loggedIn(grant) {
  session.user = grant.user;
  session.role = grant.role;
  session.csrf = grant.csrf_token;
  clearMessage(); // a refused attempt before this one is over
  start();
}

// "abcd efgh", "ABCDEFGH" -> "ABCD-EFGH": the code as the reader printed it.
function setupCode(text) {
  const c = text.toUpperCase().replace(/[^A-Z0-9]/g, '');
  return c.length === 8 ? `${c.slice(0, 4)}-${c.slice(4)}` : text.trim();
}

$('setup-form').addEventListener('submit', async (ev) => {
  ev.preventDefault();
  if ($('setup-password').value !== $('setup-password2').value) return say('the two passwords differ', true);
  const grant = await attempt(() => api('POST', '/api/auth/setup', { user: $('setup-user').value, password: $('setup-password').value, code: setupCode($('setup-code').value) }));
  if (grant) loggedIn(grant);
});

$('login-form').addEventListener('submit', async (ev) => {
  ev.preventDefault();
  const grant = await attempt(() => api('POST', '/api/auth/login', { user: $('login-user').value, password: $('login-password').value }));
  if (grant) { $('login-password').value = ''; loggedIn(grant); }
});

// Any user's own password, with the current one as proof (PUT /api/auth/password).
$('my-password-open').addEventListener('click', () => { $('my-password-form').hidden = false; $('my-password-current').focus(); });
$('my-password-cancel').addEventListener('click', () => { $('my-password-form').reset(); $('my-password-form').hidden = true; });
$('my-password-form').addEventListener('submit', async (ev) => {
  ev.preventDefault();
  if ($('my-password-new').value !== $('my-password-new2').value) return say('the two new passwords differ', true);
  const done = await attempt(() => api('PUT', '/api/auth/password', { current: $('my-password-current').value, password: $('my-password-new').value }));
  if (!done) return;
  $('my-password-form').reset();
  $('my-password-form').hidden = true;
  // Every session of the user ended with the change, this one too: to the login page, said why.
  session.user = '';
  await start();
  say('your password is changed: log in with the new one', false);
});

$('logout').addEventListener('click', async () => {
  await attempt(() => api('POST', '/api/auth/logout', {}));
  session.user = '';
  start();
});

// A page the user goes to starts without the last page's message (one page's error is not the next's).
window.addEventListener('hashchange', () => {
  clearMessage();
  route();
});

// ---- live view ----

const live = { ws: null, frames: 0, times: [], history: [], statusTimer: 0, axes: [], meta: null };
const COLORS = { pattern: '#00e5ff', dm: '#ffd400', aruco: '#ff3d9a' };

function drawPolygon(ctx, pts, s, color, width) {
  if (!pts || pts.length < 2) return;
  ctx.strokeStyle = color;
  ctx.lineWidth = width;
  ctx.beginPath();
  pts.forEach((p, i) => (i ? ctx.lineTo(p[0] * s, p[1] * s) : ctx.moveTo(p[0] * s, p[1] * s)));
  ctx.closePath();
  ctx.stroke();
}

const AXIS_COLORS = { x: '#ff4040', y: '#40ff40', z: '#4080ff' };

// The pattern frame's axes (docs/pose.md: x right, y up, z out of the print), as the server
// projected them through the intrinsics and lens distortion that pose was computed with
// (docs/http-api.md, "Live view"): the browser only scales and draws. The segments drawn are
// kept in live.axes (the browser test reads them).
function drawAxes(ctx, axes, s) {
  if (!axes || !axes.origin) return;
  const o = axes.origin;
  for (const name of ['x', 'y', 'z']) {
    const e = axes[name];
    if (!e) continue;
    ctx.strokeStyle = AXIS_COLORS[name];
    ctx.lineWidth = 3;
    ctx.beginPath();
    ctx.moveTo(o[0] * s, o[1] * s);
    ctx.lineTo(e[0] * s, e[1] * s);
    ctx.stroke();
    live.axes.push({ axis: name, from: [o[0] * s, o[1] * s], to: [e[0] * s, e[1] * s] });
  }
}

function drawOverlay(ctx, meta) {
  const s = meta.image.jpeg_width / Math.max(1, meta.image.width);
  live.axes = [];
  ctx.font = '14px sans-serif';
  (meta.detections || []).forEach((d, i) => {
    drawPolygon(ctx, d.corners, s, COLORS.pattern, 2);
    for (const [name, sub] of Object.entries(d.sub_markers || {})) {
      const color = name.startsWith('dm') ? COLORS.dm : COLORS.aruco;
      drawPolygon(ctx, sub.corners, s, color, 1.5);
      if (sub.corners && sub.corners.length) {
        const label = sub.id !== undefined ? `id ${sub.id}` : (sub.text || '');
        ctx.fillStyle = color;
        ctx.fillText(label, sub.corners[0][0] * s + 2, sub.corners[0][1] * s - 3);
      }
    }
    if (d.corners && d.corners.length) {
      ctx.fillStyle = COLORS.pattern;
      ctx.fillText(d.payload || '(no payload)', d.corners[3][0] * s, d.corners[3][1] * s + 16);
    }
    const p = (meta.poses || [])[i];
    if (p) drawAxes(ctx, p.axes_px, s);
  });
}

// Why a pose is not valid, in words (docs/pose.md "When a pose is valid").
const POSE_STATUS = {
  too_few_points: 'fewer than 4 corners', degenerate: 'the corners are degenerate', behind_camera: 'behind the camera',
  high_error: 'the corners do not fit a flat pattern', not_converged: 'no solution', uncertain: 'too uncertain (noisy corners)',
  few_corners: 'too few corners, or spanning too little of the pattern', ambiguous: 'two solutions fit alike',
  track_disagrees: 'disagrees with the track',
};

function showReadout(meta) {
  const d = (meta.detections || [])[0];
  const p = (meta.poses || [])[0];
  $('live-payload').textContent = d ? (d.payload || '(none)') : '-';
  $('live-state').textContent = meta.state;
  $('live-readby').textContent = d ? (d.read_by || '-') : '-';
  $('live-latency').textContent = `${fixed(meta.latency_ms, 1)} ms`;
  // A pose is shown as the reader's only when valid; otherwise why not, and its values greyed
  // (what a PLC reads then is 0: docs/modbus.md).
  const pose = p && p.pose;
  const valid = !!(pose && pose.valid);
  $('live-pose-status').textContent = !pose ? '-' : (valid ? 'valid' : `not valid: ${POSE_STATUS[pose.status] || pose.status}`);
  $('live-pose-status').className = pose && !valid ? 'problem' : '';
  for (const id of ['live-xyz', 'live-rpy', 'live-sd', 'live-dock', 'live-dock-sd']) $(id).className = valid ? '' : 'stale';
  if (pose && pose.translation_mm) {
    const t = pose.translation_mm, e = pose.euler_deg, sd = pose.translation_sd_mm, rd = pose.rotation_sd_deg;
    $('live-xyz').textContent = `${fixed(t[0], 1)} / ${fixed(t[1], 1)} / ${fixed(t[2], 1)} mm`;
    $('live-rpy').textContent = `${fixed(e.roll, 2)} / ${fixed(e.pitch, 2)} / ${fixed(e.yaw, 2)} deg`;
    $('live-sd').textContent = `${fixed(Math.max(...sd), 2)} mm, ${fixed(Math.max(...rd), 2)} deg (${pose.points} corners)`;
    const dk = p.docking;
    $('live-dock').textContent = dk ? `${fixed(dk.x_mm, 1)} mm, ${fixed(dk.y_mm, 1)} mm, ${fixed(dk.theta_deg, 2)} deg${dk.valid ? '' : ' (not valid: too uncertain)'}` : '-';
    $('live-dock-sd').textContent = dk ? `${fixed(dk.x_sd_mm, 2)} mm, ${fixed(dk.y_sd_mm, 2)} mm, ${fixed(dk.theta_sd_deg, 2)} deg` : '-';
    if (valid) live.history.push({ t: performance.now(), x: t[0], y: t[1], z: t[2], yaw: e.yaw });
  } else {
    for (const id of ['live-xyz', 'live-rpy', 'live-sd', 'live-dock', 'live-dock-sd']) $(id).textContent = '-';
  }
  const cutoff = performance.now() - 60000;
  while (live.history.length && live.history[0].t < cutoff) live.history.shift();
}

function drawPlot(id, key) {
  const c = $(id), ctx = c.getContext('2d');
  ctx.clearRect(0, 0, c.width, c.height);
  const h = live.history;
  if (h.length < 2) return;
  let lo = Infinity, hi = -Infinity;
  for (const p of h) { lo = Math.min(lo, p[key]); hi = Math.max(hi, p[key]); }
  if (hi - lo < 1e-6) { hi += 1; lo -= 1; }
  const now = performance.now();
  ctx.strokeStyle = '#0b6bcb';
  ctx.beginPath();
  h.forEach((p, i) => {
    const x = c.width * (1 - (now - p.t) / 60000);
    const y = c.height - 4 - (c.height - 18) * (p[key] - lo) / (hi - lo);
    i ? ctx.lineTo(x, y) : ctx.moveTo(x, y);
  });
  ctx.stroke();
  ctx.fillStyle = '#5b6775';
  ctx.font = '11px sans-serif';
  ctx.fillText(`${hi.toFixed(1)}`, 2, 11);
  ctx.fillText(`${lo.toFixed(1)}`, 2, c.height - 4);
}

async function onLiveMessage(ev) {
  const buf = ev.data;
  const view = new DataView(buf);
  const n = view.getUint32(0);
  const meta = JSON.parse(new TextDecoder().decode(new Uint8Array(buf, 4, n)));
  const jpeg = new Blob([new Uint8Array(buf, 4 + n)], { type: 'image/jpeg' });
  const canvas = $('live-canvas');
  if (jpeg.size > 0) {
    const bitmap = await createImageBitmap(jpeg);
    if (canvas.width !== bitmap.width || canvas.height !== bitmap.height) {
      canvas.width = bitmap.width;
      canvas.height = bitmap.height;
    }
    const ctx = canvas.getContext('2d');
    ctx.drawImage(bitmap, 0, 0);
    bitmap.close();
    if ($('live-overlay').checked) drawOverlay(ctx, meta);
    live.meta = meta;
  }
  live.frames += 1;
  document.body.dataset.liveFrames = String(live.frames);
  $('live-frames').textContent = String(live.frames);
  const now = performance.now();
  live.times.push(now);
  while (live.times.length && live.times[0] < now - 2000) live.times.shift();
  $('live-fps').textContent = (live.times.length / 2).toFixed(1);
  showReadout(meta);
  for (const [id, key] of [['plot-x', 'x'], ['plot-y', 'y'], ['plot-z', 'z'], ['plot-yaw', 'yaw']]) drawPlot(id, key);
}

// Why frames get no pose (a calibration made for another image size, none at all), as the
// service says in /api/status; shown on the live view and the camera page.
function showPoseProblem(element, v) {
  // A camera lost, a replay finished, a degraded image: the frame shown is not current, or gives
  // no valid pose (docs/pose.md "A degraded image").
  const camera = v.camera_state && v.camera_state !== 'reading'
    ? `the camera is ${v.camera_state}: the values shown are the last frame's, not current` : '';
  const problem = v.pose_problem || camera || (v.image_degraded ? v.image_problem : '') || '';
  element.hidden = !problem;
  element.textContent = problem ? `No pose: ${problem}` : '';
}

async function pollStatus() {
  try {
    const s = await api('GET', '/api/status');
    const v = s.service || {};
    showPoseProblem($('live-pose-problem'), v);
    if (v.camera_state && v.camera_state !== 'reading') {
      for (const id of ['live-pose-status', 'live-xyz', 'live-rpy', 'live-sd', 'live-dock', 'live-dock-sd']) $(id).className = 'stale';
    }
    if (v.frame_size) $('live-image-size').textContent = `${v.frame_size.width} x ${v.frame_size.height}`;
    $('live-reader-fps').textContent = fixed(v.fps, 1);
    if (typeof v.latency_ms_p50 === 'number') $('live-latency').title = `p50 ${fixed(v.latency_ms_p50, 1)} ms, p99 ${fixed(v.latency_ms_p99, 1)} ms`;
  } catch (e) { /* shown by the next page load */ }
}

// The live view's WebSocket. Each frame, once drawn, is acknowledged (docs/http-api.md): the server
// sends at most two unacknowledged frames, so a page that draws slowly gets fewer, newer frames
// rather than a backlog. One that closes while the page is on the live view is opened again a
// second later (the status timer goes on as it is); body data-live-last-close says the last
// close's code and reason.
function openLiveSocket() {
  const proto = location.protocol === 'https:' ? 'wss:' : 'ws:';
  const ws = new WebSocket(`${proto}//${location.host}/api/live`);
  ws.binaryType = 'arraybuffer';
  let drawing = Promise.resolve();
  ws.onmessage = (ev) => {
    // One frame drawn at a time, in the order they came; a frame that fails to draw is the page's
    // error (reportError) and is acknowledged all the same.
    drawing = drawing.then(() => onLiveMessage(ev)).catch((e) => reportError(e)).then(() => {
      if (ws.readyState === WebSocket.OPEN) ws.send('ack');
    });
  };
  ws.onclose = (ev) => {
    document.body.dataset.liveLastClose = `${ev.code} ${ev.reason}`.trim();
    setTimeout(() => { if (current === 'live' && live.ws === ws) openLiveSocket(); }, 1000);
  };
  live.ws = ws;
}

loaders.live = () => {
  openLiveSocket();
  pollStatus();
  clearInterval(live.statusTimer);
  live.statusTimer = setInterval(pollStatus, 2000);
};
leavers.live = () => {
  clearInterval(live.statusTimer);
  if (live.ws) { const ws = live.ws; live.ws = null; ws.close(); }
};

// ---- camera and light, all settings ----

// The camera page's form: the settings of these groups that apply live (the schema says which).
const CAMERA_GROUPS = ['camera', 'light', 'web'];
const inputId = (key) => 'set-' + key.replace(/\./g, '-');

async function loadCameraState() {
  const v = (await api('GET', '/api/status')).service || {};
  $('camera-id').textContent = v.camera || '-';
  const f = v.camera_format;
  $('camera-format').textContent = f ? `${f.width} x ${f.height} at ${fixed(f.fps, 1)} fps` : '-';
  const z = v.frame_size;
  $('camera-frame-size').textContent = z ? `${z.width} x ${z.height}` : '-';
  const pose = $('camera-pose');
  pose.textContent = v.pose_ok ? 'computed' : `none: ${v.pose_problem || ''}`;
  pose.className = v.pose_ok ? '' : 'problem';
}

async function loadSettings() {
  attempt(loadCameraState);
  const { settings } = await api('GET', '/api/settings');
  const form = $('camera-form');
  form.replaceChildren();
  const shown = settings.filter((s) => CAMERA_GROUPS.includes(s.group) && s.applies === 'live');
  const readers = new Map();
  for (const s of shown) {
    const { input, read } = settingInput(s, inputId(s.key));
    readers.set(s.key, read);
    form.append(el('div', { class: 'row' }, el('label', { for: inputId(s.key), title: s.key }, `${s.label}${s.unit ? ' (' + s.unit + ')' : ''}`),
      input, el('span', { class: 'rule' }, `${s.rule}; applies ${s.applies === 'live' ? 'at once' : 'at the next start'}`)));
  }
  form.append(el('button', { type: 'submit', id: 'camera-save', 'data-admin': '' }, 'Store and apply'));
  form.onsubmit = async (ev) => {
    ev.preventDefault();
    const change = {};
    for (const s of shown) {
      let v;
      try { v = readers.get(s.key)(); } catch (e) { return say(`${s.label}: ${e.message}`, true); }
      if (v !== s.value) change[s.key] = v;
    }
    if (!Object.keys(change).length) return say('nothing changed', false);
    const r = await attempt(() => api('PUT', '/api/settings', change), (res) => {
      const labelOf = (k) => (settings.find((x) => x.key === k) || { label: k }).label;
      const liveKeys = Object.entries(res.applies).filter(([, a]) => a === 'live').map(([k]) => labelOf(k));
      const later = Object.entries(res.applies).filter(([, a]) => a !== 'live').map(([k]) => labelOf(k));
      return `Stored. ${liveKeys.length ? 'Applied now: ' + liveKeys.join(', ') + '. ' : ''}${later.length ? 'At the next start: ' + later.join(', ') + '.' : ''}${res.note ? ' Note: ' + res.note + '.' : ''}`;
    });
    if (r) loadSettings();
    else attempt(loadCameraState);
  };
  const body = $('settings-table').tBodies[0];
  body.replaceChildren();
  let group = null;
  for (const s of settings) {
    if (s.group !== group) { // the schema's groups, in its order
      group = s.group;
      body.append(el('tr', { class: 'group' }, el('th', { colspan: '5' }, s.group_label)));
    }
    const { input, read } = settingInput(s, 'json-' + inputId(s.key));
    const save = el('button', { type: 'button', 'data-admin': '', onclick: async () => {
      let value;
      try { value = read(); } catch (e) { return say(`${s.label}: ${e.message}`, true); }
      if (await attempt(() => api('PUT', '/api/settings', { [s.key]: value }), `${s.label} stored`)) loadSettings();
    } }, 'Store');
    const reset = el('button', { type: 'button', 'data-admin': '', onclick: async () => {
      if (await attempt(() => api('DELETE', '/api/settings/' + encodeURIComponent(s.key)), `${s.label} back to its default`)) loadSettings();
    } }, 'Default');
    body.append(el('tr', { 'data-key': s.key },
      el('td', {}, el('strong', {}, s.label), el('br'), el('span', { class: 'hint' }, s.description), el('br'), el('code', { class: 'hint' }, s.key)),
      el('td', {}, input, s.unit ? ` ${s.unit}` : ''),
      el('td', {}, s.rule + (s.is_default ? '' : ` (default ${formatSetting(s, s.default)})`) +
        (s.problem ? ` (stored value refused: ${s.problem})` : '')),
      el('td', {}, s.applies === 'live' ? 'at once' : 'at the next start'),
      el('td', {}, save, ' ', reset)));
  }
}
loaders.camera = () => attempt(loadSettings);

// A setting's value as a person reads it: strings bare, booleans as yes/no, JSON compact.
function formatSetting(s, v) {
  if (s.type === 'bool') return v ? 'yes' : 'no';
  if (s.type === 'string' || s.type === 'enum') return v === '' ? '(empty)' : String(v);
  return s.type === 'json' ? JSON.stringify(v) : String(v);
}

// The input for one setting (the camera form's and the All-settings table's), by its type in the
// schema, and how to read a value from it: a checkbox, a choice, a number within its range, plain
// text; JSON only for JSON settings.
function settingInput(s, id) {
  if (s.type === 'bool') {
    const input = el('input', { type: 'checkbox', id });
    input.checked = s.value === true;
    return { input, read: () => input.checked };
  }
  if (s.type === 'enum') {
    const input = el('select', { id }, ...s.allowed.map((a) => el('option', { value: a }, a)));
    input.value = s.value;
    return { input, read: () => input.value };
  }
  if (s.type === 'int' || s.type === 'double') {
    const input = el('input', { type: 'number', id, min: String(s.min), max: String(s.max), step: s.type === 'int' ? '1' : 'any', value: String(s.value) });
    return { input, read: () => {
      if (input.value.trim() === '' || !Number.isFinite(Number(input.value))) throw new Error('a number is needed');
      return Number(input.value);
    } };
  }
  if (s.type === 'json') {
    const input = el('textarea', { id, rows: '2', cols: '40', spellcheck: 'false' });
    input.value = JSON.stringify(s.value);
    return { input, read: () => {
      try { return JSON.parse(input.value); } catch (e) { throw new Error(`not JSON: ${e.message}`); }
    } };
  }
  const input = el('input', { id, size: '28', value: s.value });
  return { input, read: () => input.value };
}

// ---- calibration ----

function wizardShow(w) {
  $('wizard-board').value = w.board;
  const spec = encodeURIComponent(w.board);
  $('board-pdf').href = `/api/generate/board?format=pdf&spec=${spec}`;
  $('board-svg').href = `/api/generate/board?format=svg&spec=${spec}`;
  $('board-png').href = `/api/generate/board?format=png&spec=${spec}`;
  const body = $('wizard-views').tBodies[0];
  body.replaceChildren();
  for (const v of w.views) {
    const error = v.rms_px !== undefined ? (v.used ? fixed(v.rms_px, 3) : `not used: ${v.problem || ''}`) : '';
    body.append(el('tr', {}, el('td', {}, v.id), el('td', {}, v.source), el('td', { class: 'num' }, v.markers),
      el('td', { class: 'num' }, v.corners), el('td', { class: 'num' }, error),
      el('td', {}, el('button', { type: 'button', 'data-admin': '', onclick: async () => {
        const r = await attempt(() => api('DELETE', `/api/calibration/wizard/views/${v.id}`));
        if (r) wizardShow(r);
      } }, 'Delete'))));
  }
  const out = $('wizard-result');
  out.replaceChildren();
  $('wizard-accept').disabled = !w.result;
  $('wizard-download').hidden = !w.result;
  if (w.result) {
    const r = w.result;
    out.append(el('p', { id: 'wizard-rms' }, `RMS ${fixed(r.rms_px, 3)} px; fx ${fixed(r.fx, 1)}, fy ${fixed(r.fy, 1)}, cx ${fixed(r.cx, 1)}, cy ${fixed(r.cy, 1)}; coverage ${(100 * r.coverage.fraction).toFixed(0)} % of the image`));
    out.append(el('pre', { class: 'coverage' }, r.coverage.map.join('\n')));
  } else {
    out.append(el('p', { class: 'hint' }, `${w.views.length} views; at least ${w.min_views} with the board are needed.`));
  }
}

async function loadCalibrations() {
  const { calibrations } = await api('GET', '/api/calibrations');
  const body = $('calibrations').tBodies[0];
  body.replaceChildren();
  for (const c of calibrations) {
    body.append(el('tr', {}, el('td', {}, c.name), el('td', { class: 'num' }, fixed(c.fx, 1)), el('td', { class: 'num' }, fixed(c.fy, 1)),
      el('td', { class: 'num' }, fixed(c.rms_px, 3)), el('td', {}, c.active ? 'active' : ''),
      el('td', {}, el('a', { href: `/api/calibrations/${c.id}` }, 'Download'), ' ',
        el('button', { type: 'button', 'data-admin': '', onclick: async () => {
          if (await attempt(() => api('POST', `/api/calibrations/${c.id}/activate`, {}), `${c.name} is active`)) loadCalibrations();
        } }, 'Activate'), ' ',
        el('button', { type: 'button', 'data-admin': '', onclick: async () => {
          if (await attempt(() => api('DELETE', `/api/calibrations/${c.id}`), `${c.name} deleted`)) loadCalibrations();
        } }, 'Delete'))));
  }
  const geometry = (await api('GET', '/api/settings')).settings.find((s) => s.key === 'docking.geometry');
  if (geometry) $('docking-geometry').value = JSON.stringify(geometry.value, null, 2);
  $('docking-geometry').readOnly = session.role !== 'admin'; // a viewer reads it, an admin edits it
}

loaders.calibration = async () => {
  const w = await attempt(() => api('GET', '/api/calibration/wizard'));
  if (w) wizardShow(w);
  attempt(loadCalibrations);
};

$('wizard-start').addEventListener('click', async () => {
  const w = await attempt(() => api('POST', '/api/calibration/wizard/start', { board: $('wizard-board').value }), 'wizard started over');
  if (w) wizardShow(w);
});
$('wizard-capture').addEventListener('click', async () => {
  const w = await attempt(() => api('POST', '/api/calibration/wizard/capture', {}), (r) => `view captured: ${r.views[r.views.length - 1].corners} corners`);
  if (w) wizardShow(w);
});
$('wizard-upload').addEventListener('change', async (ev) => {
  let w;
  for (const file of ev.target.files) {
    w = await attempt(() => api('POST', `/api/calibration/wizard/upload?name=${encodeURIComponent(file.name)}`, file, file.type || 'application/octet-stream'));
    if (!w) break;
  }
  ev.target.value = '';
  if (w) { wizardShow(w); say(`${w.views.length} views`, false); }
});
$('wizard-compute').addEventListener('click', async () => {
  say('computing...', false);
  const w = await attempt(() => api('POST', '/api/calibration/wizard/compute', {}), (r) => `calibrated: RMS ${fixed(r.result.rms_px, 3)} px`);
  if (w) wizardShow(w);
});
$('wizard-accept').addEventListener('click', async () => {
  if (await attempt(() => api('POST', '/api/calibration/wizard/accept', { name: $('wizard-name').value, activate: true }), 'stored and active')) loadCalibrations();
});
$('calibration-file').addEventListener('change', async (ev) => {
  const file = ev.target.files[0];
  if (!file) return;
  let calibration;
  try { calibration = JSON.parse(await file.text()); } catch (e) { ev.target.value = ''; return say(`${file.name}: not JSON`, true); }
  const name = file.name.replace(/\.json$/, '');
  if (await attempt(() => api('POST', '/api/calibrations', { name, calibration }), `${name} stored`)) loadCalibrations();
  ev.target.value = '';
});
$('docking-save').addEventListener('click', async () => {
  let value;
  try { value = JSON.parse($('docking-geometry').value); } catch (e) { return say(`not JSON: ${e.message}`, true); }
  if (await attempt(() => api('PUT', '/api/settings', { 'docking.geometry': value }), 'docking geometry stored (applied live, from the next frame)')) loadCalibrations();
});

// ---- markers ----

function markerUrl(format) {
  const p = encodeURIComponent($('marker-payload').value);
  const size = encodeURIComponent($('marker-size').value);
  return `/api/generate/marker?payload=${p}&size_mm=${size}&format=${format}${format === 'png' ? '&dpi=600' : ''}`;
}

// The downloads and "Add to the registry" always belong to the marker shown: cleared when a
// preview fails or the form changes, set by the next preview that succeeds (a print of the
// previous payload after a failed preview would dock a robot at the wrong station).
let previewed = null; // the payload shown, or null
function clearPreview() {
  previewed = null;
  $('marker-img').removeAttribute('src');
  for (const id of ['marker-svg', 'marker-pdf', 'marker-png']) {
    $(id).removeAttribute('href');
    $(id).setAttribute('aria-disabled', 'true');
  }
  $('marker-register').disabled = true;
  $('marker-preview-state').textContent = 'preview the marker to download or register it';
}

async function previewMarker() {
  const url = markerUrl('svg');
  const payload = $('marker-payload').value;
  clearPreview();
  const res = await fetch(url, { credentials: 'same-origin' });
  if (!res.ok) { const e = await res.json(); return say(e.error, true); }
  $('marker-img').src = URL.createObjectURL(await res.blob());
  $('marker-svg').href = url;
  $('marker-pdf').href = markerUrl('pdf');
  $('marker-png').href = markerUrl('png');
  for (const id of ['marker-svg', 'marker-pdf', 'marker-png']) $(id).removeAttribute('aria-disabled');
  $('marker-register').disabled = false;
  previewed = payload;
  $('marker-preview-state').textContent = `shown: ${payload}`;
}

async function loadMarkers() {
  const r = await api('GET', '/api/markers');
  const body = $('marker-table').tBodies[0];
  body.replaceChildren();
  for (const m of r.markers) {
    body.append(el('tr', {}, el('td', {}, m.payload), el('td', {}, m.name), el('td', {}, m.note),
      el('td', {}, m.ids ? m.ids.join(' / ') : ''),
      el('td', {}, el('button', { type: 'button', 'data-admin': '', onclick: async () => {
        if (await attempt(() => api('DELETE', '/api/markers/' + encodeURIComponent(m.payload)), `${m.payload} removed`)) loadMarkers();
      } }, 'Delete'))));
  }
  $('marker-collisions').textContent = r.collisions.length
    ? `Warning: ${r.collisions.length} id pair(s) shared by several payloads: ` + r.collisions.map((c) => c.payloads.join(' = ')).join('; ')
    : `${r.markers.length} stations, no id collisions (K = ${r.id_count}).`;
}

$('marker-form').addEventListener('submit', (ev) => { ev.preventDefault(); previewMarker(); });
$('marker-form').addEventListener('input', clearPreview);
$('marker-register').addEventListener('click', async () => {
  if (previewed === null) return;
  const payload = previewed;
  if (await attempt(() => api('POST', '/api/markers', { payload }), `${payload} added to the registry`)) loadMarkers();
});
$('marker-add-form').addEventListener('submit', async (ev) => {
  ev.preventDefault();
  const entry = { payload: $('reg-payload').value, name: $('reg-name').value, note: $('reg-note').value };
  if (await attempt(() => api('POST', '/api/markers', entry), `${entry.payload} added`)) { $('marker-add-form').reset(); loadMarkers(); }
});
$('marker-csv').addEventListener('change', async (ev) => {
  const file = ev.target.files[0];
  if (!file) return;
  const update = $('marker-csv-update').checked ? '?update=1' : '';
  if (await attempt(() => api('POST', '/api/markers/import' + update, file, 'text/csv'), (r) => `imported: ${r.added} added, ${r.updated} updated`)) loadMarkers();
  ev.target.value = '';
});
loaders.markers = () => { previewMarker(); attempt(loadMarkers); };

// ---- logs and counters ----

function logQuery() {
  const q = new URLSearchParams({ level: $('log-level').value });
  if ($('log-search').value) q.set('q', $('log-search').value);
  return q;
}

let logRequests = 0;
async function loadLogs() {
  const mine = ++logRequests; // a slower, older answer must not overwrite a newer one
  const q = logQuery();
  $('log-csv').href = `/api/events/export?format=csv&level=${q.get('level')}`;
  $('log-jsonl').href = `/api/events/export?format=jsonl&level=${q.get('level')}`;
  const { events } = await api('GET', '/api/events?' + q.toString());
  if (mine !== logRequests) return;
  const body = $('log-table').tBodies[0];
  body.replaceChildren();
  for (const e of events) {
    // The plant's own clock (the browser's time zone); the reader's UTC stamp on hover.
    const when = new Date(e.time_ms).toLocaleString(undefined, { hour12: false });
    body.append(el('tr', { class: 'level-' + e.level }, el('td', { title: `${e.time_utc} UTC` }, when), el('td', {}, e.level), el('td', {}, e.source), el('td', {}, e.message)));
  }
  const s = await api('GET', '/api/status');
  const c = s.counters || {};
  const v = s.service || {};
  const reads = c.reads || 0, noReads = c.no_reads || 0;
  const rate = reads + noReads ? (100 * reads / (reads + noReads)).toFixed(2) + ' %' : '-';
  const rows = [['Reads (stored)', reads], ['No-reads (stored)', noReads], ['Read rate', rate], ['Valid poses', c.valid_poses || 0],
    ['Frames', c.frames || 0], ['Dropped frames', c.dropped_frames || 0], ['Since start: reads / no-reads', `${v.reads ?? '-'} / ${v.no_reads ?? '-'}`],
    ['Reader fps', fixed(v.fps, 1)], ['Latency p50 / p99', `${fixed(v.latency_ms_p50, 1)} / ${fixed(v.latency_ms_p99, 1)} ms`],
    ['Camera', `${v.camera_state ?? '-'}${v.camera_problem ? ': ' + v.camera_problem : ''}`],
    ['Since start: frames skipped (corrupt)', `${v.skipped_frames ?? '-'}${v.last_skipped ? ', the last: ' + v.last_skipped.what : ''}`]];
  const cb = $('counters').tBodies[0];
  cb.replaceChildren();
  for (const [k, val] of rows) cb.append(el('tr', {}, el('th', {}, k), el('td', { class: 'num' }, val)));
}
$('log-level').addEventListener('change', () => attempt(loadLogs));
$('log-search').addEventListener('input', () => { clearTimeout(loadLogs.timer); loadLogs.timer = setTimeout(() => attempt(loadLogs), 250); });
$('log-refresh').addEventListener('click', () => attempt(loadLogs));
loaders.logs = () => { attempt(loadLogs); logAutoRefresh(); };
// With "auto-refresh" ticked, the page reads the log again every 5 s while it is shown.
function logAutoRefresh() {
  clearInterval(logAutoRefresh.timer);
  if (!$('log-auto').checked) return;
  logAutoRefresh.timer = setInterval(() => { if (current === 'logs') attempt(loadLogs); else clearInterval(logAutoRefresh.timer); }, 5000);
}
$('log-auto').addEventListener('change', logAutoRefresh);

// ---- backup ----

$('restore-file').addEventListener('change', async (ev) => {
  const file = ev.target.files[0];
  if (!file) return;
  let doc;
  try { doc = JSON.parse(await file.text()); } catch (e) { ev.target.value = ''; return say(`${file.name}: not JSON`, true); }
  // What the restore replaces, said before it does: the file's parts against the store's now.
  const count = (x) => (Array.isArray(x) ? x.length : (x && typeof x === 'object' ? Object.keys(x).length : 0));
  let now = null;
  try {
    const [settings, calibrations, markers] = await Promise.all([
      api('GET', '/api/settings'), api('GET', '/api/calibrations'), api('GET', '/api/markers')]);
    now = { settings: settings.settings.filter((x) => !x.is_default).length,
      calibrations: count(calibrations.calibrations), markers: count(markers.markers) };
  } catch (e) { /* the summary goes without the store's side */ }
  const part = (name) => `${count(doc[name])} ${name} from the file` + (now ? ` (${now[name]} stored now)` : '');
  const exported = Number.isFinite(doc.exported_ms) ? ` exported ${new Date(doc.exported_ms).toLocaleString()}` : '';
  const question = `Restore ${file.name}${exported}?\n\nIt replaces everything stored: ${part('settings')}, ` +
    `${part('calibrations')}, ${part('markers')}. All or nothing; the service applies it at its next start.`;
  if (!window.confirm(question)) { ev.target.value = ''; return say('restore cancelled: nothing changed'); }
  await attempt(() => api('POST', '/api/config/restore', doc), 'configuration restored: it applies at the next start');
  ev.target.value = '';
});

// ---- users (admin) ----

async function loadUsers() {
  const { users } = await api('GET', '/api/users');
  const body = $('users-table').tBodies[0];
  body.replaceChildren();
  const admins = users.filter((u) => u.role === 'admin').length;
  for (const u of users) {
    const password = el('input', { type: 'password', autocomplete: 'new-password', minlength: '8', id: `user-password-${u.user}`, placeholder: 'at least 8 characters' });
    const change = el('button', { type: 'button', id: `user-password-set-${u.user}`, onclick: async () => {
      if (password.value.length < 8) return say('a password has at least 8 characters', true);
      if (await attempt(() => api('PUT', `/api/users/${encodeURIComponent(u.user)}/password`, { password: password.value }), `password of ${u.user} changed`)) {
        if (u.user === session.user) return start(); // our own sessions ended with it
        loadUsers();
      }
    } }, 'Change password');
    const lastAdmin = u.role === 'admin' && admins <= 1;
    const remove = el('button', { type: 'button', id: `user-delete-${u.user}`, onclick: async () => {
      if (!window.confirm(`Delete the user ${u.user}?`)) return;
      if (await attempt(() => api('DELETE', `/api/users/${encodeURIComponent(u.user)}`), `${u.user} deleted`)) loadUsers();
    } }, 'Delete');
    if (lastAdmin) { remove.disabled = true; remove.title = 'the last admin cannot be deleted'; }
    body.append(el('tr', { 'data-user': u.user }, el('td', {}, u.user), el('td', {}, u.role),
      el('td', {}, new Date(u.created_ms).toISOString().replace('T', ' ').slice(0, 19)), el('td', {}, password, ' ', change), el('td', {}, remove)));
  }
}

$('user-add-form').addEventListener('submit', async (ev) => {
  ev.preventDefault();
  const user = $('user-add-name').value, role = $('user-add-role').value;
  if (await attempt(() => api('POST', '/api/users', { user, password: $('user-add-password').value, role }), `${role} ${user} added`)) {
    $('user-add-form').reset();
    loadUsers();
  }
});
loaders.users = () => {
  if (session.role !== 'admin') {
    $('users-table').tBodies[0].replaceChildren();
    return say('only an admin manages users', true);
  }
  return attempt(loadUsers);
};

start().catch((e) => say(e.message, true));
