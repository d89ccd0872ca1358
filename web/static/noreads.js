// The web UI's No-reads page (#noreads): the camera's last frames that gave no read or no valid
// pose (GET /api/noreads, docs/http-api.md "No-read images") as a filmstrip, newest first,
// refreshed while the page is shown; one clicked is shown large with its overlay, to download.
// A classic script: it shares app.js's globals (index.html loads app.js first, main.js last).
'use strict';

CAMERA_SELECTORS.noreads = 'noreads-camera'; // the shared camera selector on this page too

// ids: the list shown (a refresh that finds the same leaves the page as it is, a click included);
// shown: the frame shown large (null: none).
const noreads = { camera: 1, timer: 0, ids: '', shown: null, frames: [] };
const NOREAD_REFRESH_MS = 2000;

// Why a frame failed, in words (server/pipeline/no_read_buffer.hpp's codes).
const NOREAD_REASONS = {
  no_marker: 'nothing marker-like in view',
  no_pattern: 'markers seen, no pattern read',
  pose_not_valid: 'pattern read, pose not valid',
};
const noReadReason = (f) => NOREAD_REASONS[f.reason] || f.reason || '-';

// The capture time as local time with milliseconds ("-" for a frame without one).
function noReadTime(ns) {
  if (typeof ns !== 'number' || ns <= 0) return '-';
  const d = new Date(ns / 1e6);
  return `${d.toLocaleDateString()} ${d.toLocaleTimeString()}.${String(d.getMilliseconds()).padStart(3, '0')}`;
}

const noReadUrl = (id, ext, query = '') => `/api/noreads/${encodeURIComponent(id)}.${ext}${query}`;

function showNoReadSummary(r) {
  const n = r.frames.length;
  let text = r.enabled
    ? `${n} of at most ${r.capacity} kept, ${(r.bytes / 1048576).toFixed(1)} of ${(r.max_bytes / 1048576).toFixed(0)} MB` +
      (r.recorded ? '; also written to the recordings folder' : '; in memory only (no recordings folder: download what you need)')
    : 'off (setting recordings.no_read_frames is 0)';
  if (r.stats && r.stats.write_failures) text += `; ${r.stats.write_failures} not written (disk space)`;
  $('noreads-summary').textContent = text;
}

function noReadThumb(f) {
  const button = el('button', { type: 'button', 'data-id': String(f.id), title: f.detail || '' },
    el('img', { src: noReadUrl(f.id, 'jpg'), alt: `frame ${f.sequence}`, width: '192', height: '108' }),
    el('span', { class: 'caption' },
      el('span', { class: 'when' }, `${noReadTime(f.capture_wall_ns)} · frame ${f.sequence}`), el('br'),
      noReadReason(f)));
  button.classList.toggle('current', noreads.shown !== null && noreads.shown.id === f.id);
  button.addEventListener('click', () => attempt(() => showNoRead(f)));
  return button;
}

async function refreshNoReads() {
  const k = noreads.camera;
  const r = await api('GET', `/api/noreads${cameraQuery(k)}`);
  if (current !== 'noreads' || k !== noreads.camera) return; // left, or another camera meanwhile
  showNoReadSummary(r);
  const ids = r.frames.map((f) => f.id).join(',');
  document.body.dataset.noreadsCount = String(r.frames.length);
  if (ids === noreads.ids) return;
  noreads.ids = ids;
  noreads.frames = r.frames;
  $('noreads-strip').replaceChildren(...r.frames.map(noReadThumb));
  $('noreads-empty').hidden = r.frames.length > 0;
  // The frame shown left the buffer (newer ones took its place, or cleared): it stays shown, its
  // image already drawn, but its downloads are gone.
  if (noreads.shown && !r.frames.some((f) => f.id === noreads.shown.id)) $('noreads-summary').textContent += '; the frame shown is no longer kept';
}

function loadNoReadImage(url) {
  return new Promise((resolve, reject) => {
    const img = new Image();
    img.onload = () => resolve(img);
    img.onerror = () => reject(new Error('the image could not be loaded (no longer kept?)'));
    img.src = url;
  });
}

// The overlay's colours, those of the live view: pattern outlines, Data Matrix, ArUco.
const NOREAD_COLORS = { pattern: '#00e5ff', dm: '#ffd400', aruco: '#ff3d9a' };

function noReadPolygon(ctx, pts, s, color, width) {
  if (!Array.isArray(pts) || pts.length < 2) return;
  ctx.strokeStyle = color;
  ctx.lineWidth = width;
  ctx.beginPath();
  pts.forEach((p, i) => (i ? ctx.lineTo(p[0] * s, p[1] * s) : ctx.moveTo(p[0] * s, p[1] * s)));
  ctx.closePath();
  ctx.stroke();
}

function noReadLabel(ctx, pts, s, color, text) {
  if (!Array.isArray(pts) || !pts.length || !text) return;
  ctx.fillStyle = color;
  ctx.fillText(text, pts[0][0] * s + 2, pts[0][1] * s - 3);
}

// The frame's overlay on the canvas (`s`: canvas pixels per frame pixel): its patterns with their
// sub-markers, every ArUco and Data Matrix decoded (with or without a pattern), and the reason.
function drawNoReadOverlay(ctx, meta, s) {
  ctx.font = '13px sans-serif';
  for (const d of meta.detections || []) {
    noReadPolygon(ctx, d.corners, s, NOREAD_COLORS.pattern, 2);
    noReadLabel(ctx, d.corners, s, NOREAD_COLORS.pattern, d.payload || '(no payload)');
    for (const [name, sub] of Object.entries(d.sub_markers || {}))
      noReadPolygon(ctx, sub.corners, s, name.startsWith('dm') ? NOREAD_COLORS.dm : NOREAD_COLORS.aruco, 1.5);
  }
  const found = meta.found || {};
  for (const a of found.arucos || []) {
    noReadPolygon(ctx, a.corners, s, NOREAD_COLORS.aruco, 1.5);
    noReadLabel(ctx, a.corners, s, NOREAD_COLORS.aruco, `id ${a.id}`);
  }
  for (const d of found.data_matrices || []) {
    noReadPolygon(ctx, d.corners, s, NOREAD_COLORS.dm, 1.5);
    noReadLabel(ctx, d.corners, s, NOREAD_COLORS.dm, (d.text || '').slice(0, 32));
  }
  ctx.font = '14px sans-serif';
  ctx.fillStyle = 'rgba(0, 0, 0, 0.7)';
  ctx.fillRect(0, 0, ctx.canvas.width, 22);
  ctx.fillStyle = '#fff';
  ctx.fillText(meta.detail || noReadReason(meta), 6, 16);
}

async function drawNoRead() {
  const f = noreads.shown;
  if (!f) return;
  const [meta, img] = await Promise.all([api('GET', noReadUrl(f.id, 'json')), loadNoReadImage(noReadUrl(f.id, 'png'))]);
  if (noreads.shown !== f) return; // another frame clicked meanwhile
  const canvas = $('noreads-canvas');
  const width = Math.min(img.naturalWidth, 960);
  canvas.width = width;
  canvas.height = Math.round(img.naturalHeight * width / Math.max(1, img.naturalWidth));
  const ctx = canvas.getContext('2d');
  ctx.drawImage(img, 0, 0, canvas.width, canvas.height);
  if ($('noreads-overlay').checked) drawNoReadOverlay(ctx, meta, width / Math.max(1, img.naturalWidth));
  $('noreads-detail').textContent = meta.detail || '-';
  document.body.dataset.noreadsShown = String(f.id);
}

async function showNoRead(f) {
  noreads.shown = f;
  for (const b of $('noreads-strip').children) b.classList.toggle('current', b.dataset.id === String(f.id));
  $('noreads-view').hidden = false;
  $('noreads-frame').textContent = `${f.sequence} (camera ${f.camera})`;
  $('noreads-time').textContent = noReadTime(f.capture_wall_ns);
  $('noreads-state').textContent = f.state + (f.first_of_run ? ', the first of its run' : '');
  $('noreads-reason').textContent = noReadReason(f);
  $('noreads-detail').textContent = f.detail || '-';
  $('noreads-size').textContent = `${f.width} x ${f.height}, ${(f.png_bytes / 1024).toFixed(0)} KB`;
  $('noreads-download-png').href = noReadUrl(f.id, 'png', '?download=1');
  $('noreads-download-overlay').href = noReadUrl(f.id, 'png', '?overlay=1&download=1');
  $('noreads-download-json').href = noReadUrl(f.id, 'json', '?download=1');
  await drawNoRead();
}

function closeNoRead() {
  noreads.shown = null;
  $('noreads-view').hidden = true;
  delete document.body.dataset.noreadsShown;
  for (const b of $('noreads-strip').children) b.classList.remove('current');
}

function startNoReadRefresh() {
  clearInterval(noreads.timer);
  // A failed refresh (the reader restarting) says nothing: the next one tries again.
  noreads.timer = setInterval(() => refreshNoReads().catch(() => {}), NOREAD_REFRESH_MS);
}

$('noreads-close').addEventListener('click', closeNoRead);
$('noreads-overlay').addEventListener('change', () => attempt(drawNoRead));
$('noreads-clear').addEventListener('click', async () => {
  if (!confirm(`Remove the no-read frames kept for ${cameraLabel(noreads.camera)}?`)) return;
  const r = await attempt(() => api('DELETE', `/api/noreads${cameraQuery(noreads.camera)}`), (x) => `${x.removed} frame(s) removed`);
  if (!r) return;
  closeNoRead();
  noreads.ids = '';
  await attempt(refreshNoReads);
});

loaders.noreads = async () => {
  const k = await showCameraSelector('noreads');
  if (k === null) return;
  noreads.camera = k;
  noreads.ids = '';
  closeNoRead();
  await attempt(refreshNoReads);
  if (current === 'noreads') startNoReadRefresh();
};
leavers.noreads = () => { clearInterval(noreads.timer); noreads.timer = 0; };
onCameraSelected('noreads', (k) => {
  noreads.camera = k;
  noreads.ids = '';
  closeNoRead();
  attempt(refreshNoReads);
});
