// FiMa-Reader's web UI: one page per hash (#live, #camera, ...), talking to the reader's own
// HTTP API (docs/http-api.md). Plain JavaScript, no framework, no CDN: the appliance runs offline.
// This file: the API, the pages' routing and session, the camera selector shared by pages. Each
// page's code is its own script (live.js, camera.js, ...; index.html loads them in order), and
// main.js, last, starts the UI once every page has registered its loader.
'use strict';

const session = { user: '', role: '', csrf: '' };
const pages = ['setup', 'login', 'live', 'camera', 'calibration', 'markers', 'noreads', 'logs', 'backup', 'users'];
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
  watchSettingsBanner();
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

// ---- the camera chosen ----

// One camera selector component, on the live view, the Camera and light page and the Calibration
// page (shown with more than one camera): each camera by number and name (GET /api/cameras). The
// choice is the same on every page and kept in the browser's local storage (a reload keeps it), so
// the operator stays on one camera (docs/http-api.md "Pages").
const CAMERA_KEY = 'fima.live.camera';
const CAMERA_SELECTORS = { live: 'live-camera', camera: 'settings-camera', calibration: 'calibration-camera' };
const cameras = { list: [{ number: 1, name: '' }] }; // the reader's, as the last GET /api/cameras said

function storedCamera() {
  let k = NaN;
  try { k = Number(localStorage.getItem(CAMERA_KEY)); } catch (e) { /* no storage: camera 1 */ }
  return Number.isInteger(k) && k >= 1 && k <= 4 ? k : 1;
}
function storeCamera(k) {
  try { localStorage.setItem(CAMERA_KEY, String(k)); } catch (e) { /* kept for this page only */ }
}
// "camera 2 (rear)"; "the camera" with one camera.
function cameraLabel(k) {
  if (cameras.list.length < 2) return 'the camera';
  const c = cameras.list.find((x) => x.number === k);
  return c ? `camera ${k} (${c.name})` : `camera ${k}`;
}
// ?camera=K for the API's routes that take it (docs/http-api.md: camera 1 without it).
const cameraQuery = (k, sep = '?') => `${sep}camera=${encodeURIComponent(k)}`;

// Fills page `page`'s selector with the reader's cameras, on the camera chosen (camera 1 when the
// reader no longer runs the one stored), hidden with one camera. Resolves to that camera, or null
// when the user went to another page meanwhile.
async function showCameraSelector(page) {
  const r = await attempt(() => api('GET', '/api/cameras'));
  if (current !== page) return null;
  if (r && Array.isArray(r.cameras) && r.cameras.length) cameras.list = r.cameras;
  const list = cameras.list;
  let k = storedCamera();
  if (!list.some((c) => c.number === k)) k = 1;
  const select = $(CAMERA_SELECTORS[page]);
  select.replaceChildren(...list.map((c) => el('option', { value: String(c.number) }, `${c.number}: ${c.name}`)));
  select.value = String(k);
  $(CAMERA_SELECTORS[page] + '-choice').hidden = list.length < 2;
  return k;
}
// onChange(k) when page `page`'s selector picks camera k, the choice stored for every page.
function onCameraSelected(page, onChange) {
  const select = $(CAMERA_SELECTORS[page]);
  select.addEventListener('change', () => {
    const k = Number(select.value);
    storeCamera(k);
    onChange(k);
  });
}

// ---- what the settings wait for (a banner on every page) ----

// Under the header: the stored settings that wait for a restart (GET /api/restart), with an
// admin's Restart now, and a camera change after which the read rate fell (GET /api/read-rate),
// with an admin's Revert (the values stored before it, stored again). Polled while logged in.
const banner = { timer: 0, restarting: false, pending: [] };

function watchSettingsBanner() {
  clearInterval(banner.timer);
  showSettingsBanner();
  if (session.user) banner.timer = setInterval(showSettingsBanner, 5000);
}

async function showSettingsBanner() {
  const box = $('settings-banner');
  if (!session.user) { box.hidden = true; return; }
  if (banner.restarting) return;
  let restart, rate;
  try {
    [restart, rate] = await Promise.all([api('GET', '/api/restart'), api('GET', '/api/read-rate')]);
  } catch (e) { return; } // the next poll
  const admin = session.role === 'admin';
  const value = (v) => (typeof v === 'string' ? (v === '' ? '(empty)' : v) : JSON.stringify(v));
  const lines = [];
  const pending = restart.pending || [];
  banner.pending = pending;
  if (pending.length) {
    const what = pending.map((p) => `${p.label}${p.camera > 1 ? ' of ' + cameraLabel(p.camera) : ''} ` +
      `(${value(p.stored)} stored, ${value(p.effective)} in effect)`).join(', ');
    const line = el('p', { id: 'restart-banner' },
      `${pending.length} setting${pending.length > 1 ? 's wait' : ' waits'} for a restart: ${what}. `);
    if (admin && restart.can_restart) line.append(el('button', { type: 'button', id: 'restart-now', onclick: restartNow }, 'Restart now'));
    else line.append(el('span', { class: 'hint' }, admin ? 'Restart the service to apply them.' : 'An admin restarts the reader.'));
    lines.push(line);
  }
  for (const w of rate.warnings || []) {
    const line = el('p', { class: 'rate-warning' }, `${cameras.list.length > 1 ? cameraLabel(w.camera) + ': ' : ''}${w.text}. `);
    if (admin) line.append(el('button', { type: 'button', class: 'rate-revert', onclick: () => revertCamera(w) }, 'Revert'));
    lines.push(line);
  }
  box.replaceChildren(...lines);
  box.hidden = !lines.length;
}

// POST /api/restart, then wait for the reader to go and come back (a lower uptime), and reload:
// the session is in the store, so the page comes back logged in.
async function restartNow() {
  const uptime = async () => {
    const r = await fetch('/api/status', { credentials: 'same-origin', cache: 'no-store' });
    return r.ok ? (await r.json()).service.uptime_s : null;
  };
  let before = null;
  try { before = await uptime(); } catch (e) { /* asked anyway */ }
  if (!(await attempt(() => api('POST', '/api/restart', {})))) return;
  banner.restarting = true;
  // A new web port: the page cannot ask the new origin (the CSP allows its own only), so it goes
  // there after a moment; the session cookie holds for the host whatever the port.
  const port = banner.pending.find((p) => p.key === 'web.port' && p.camera === 1);
  if (port) {
    const there = `${location.protocol}//${location.hostname}:${port.stored}/${location.hash}`;
    $('settings-banner').replaceChildren(el('p', { id: 'restart-banner' }, `The reader is restarting on port ${port.stored}: this page goes to ${there} in 5 s.`));
    setTimeout(() => { location.href = there; }, 5000);
    return;
  }
  $('settings-banner').replaceChildren(el('p', { id: 'restart-banner' }, 'The reader is restarting: this page reloads when it is back.'));
  let down = false;
  for (const until = Date.now() + 90000; Date.now() < until;) {
    await new Promise((r) => setTimeout(r, 500));
    try {
      const now = await uptime();
      if (now !== null && (down || (before !== null && now < before))) break;
    } catch (e) { down = true; }
  }
  location.reload();
}

async function revertCamera(w) {
  const q = w.camera > 1 ? cameraQuery(w.camera) : '';
  if (await attempt(() => api('PUT', '/api/settings' + q, w.previous), `${cameraLabel(w.camera)}: the values before the change are stored again`)) {
    showSettingsBanner();
    if (current === 'camera' && loaders.camera) loaders.camera();
  }
}
