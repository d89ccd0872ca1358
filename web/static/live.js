// The web UI's live view (#live): the WebSocket's frames drawn with their overlay at the size and
// rate the viewer chose (with what they cost), zoomed and panned or full screen; the pose, the
// docking plots of the last minute (paused, exported as CSV), the reads and why not; the status
// polled.
// A classic script: it shares app.js's globals (index.html loads app.js first, main.js last).
'use strict';

// camera: the camera shown (1..N; docs/http-api.md "Live view"), kept in the browser's storage.
// choice: the size and rate asked for ('' each: the reader's web.stream_width and web.stream_fps).
// view: the zoom (1: the whole image) and the centre shown, in camera pixels; roi: the region the
// socket asks for ('' for the whole frame). bitmap: the last frame, drawn again on zoom and pan.
const live = {
  ws: null, frames: 0, times: [], history: [], statusTimer: 0, axes: [], meta: null, camera: 1,
  choice: { width: '', fps: '' }, view: { zoom: 1, cx: 0, cy: 0 }, roi: '', roiTimer: 0, bitmap: null,
  paused: false, pausedAt: 0, outcomes: [], shownAt: 0,
};
const COLORS = { pattern: '#00e5ff', dm: '#ffd400', aruco: '#ff3d9a' };
const STREAM_KEY = 'fima.live.stream';
const LIVE_WIDTHS = [320, 480, 640, 960, 1280, 1920]; // the server's (docs/http-api.md "Live view")
const WINDOW_MS = 60000;
const MAX_ZOOM = 16;

function loadStreamChoice() {
  try {
    const c = JSON.parse(localStorage.getItem(STREAM_KEY) || '{}');
    const width = c.width === 'full' || LIVE_WIDTHS.includes(Number(c.width)) ? String(c.width) : '';
    const fps = Number.isInteger(Number(c.fps)) && Number(c.fps) >= 1 && Number(c.fps) <= 30 ? String(c.fps) : '';
    return { width, fps };
  } catch (e) { return { width: '', fps: '' }; }
}
function storeStreamChoice() {
  try { localStorage.setItem(STREAM_KEY, JSON.stringify(live.choice)); } catch (e) { /* this page only */ }
}

// ---- geometry: camera pixels, the JPEG's, the canvas's ----

// The canvas's size for frames of `meta`: the width chosen (the reader's default, or the camera's
// own for "full"), at most the camera's, the height in proportion. A zoom keeps it.
function canvasSize(meta) {
  const W = Math.max(1, meta.image.width), H = Math.max(1, meta.image.height);
  const c = live.choice.width;
  const asked = c === 'full' ? W : (Number(c) || (meta.encoding && meta.encoding.default_width) || meta.image.jpeg_width || W);
  const w = Math.max(1, Math.min(asked, W));
  return [w, Math.max(1, Math.round(H * w / W))];
}

// The part of the frame shown, in camera pixels: the whole frame at zoom 1, else 1/zoom of it
// around the centre, kept inside the frame.
function viewRegion(meta) {
  const W = meta.image.width, H = meta.image.height, z = live.view.zoom;
  if (z <= 1) return { x: 0, y: 0, w: W, h: H };
  const w = W / z, h = H / z;
  const cx = Math.min(Math.max(live.view.cx, w / 2), W - w / 2);
  const cy = Math.min(Math.max(live.view.cy, h / 2), H - h / 2);
  live.view.cx = cx;
  live.view.cy = cy;
  return { x: cx - w / 2, y: cy - h / 2, w, h };
}

// The region to ask the server for: the view with a margin (a small pan needs no new one), on a
// grid of 16 px (viewers zoomed alike share an encoding); '' at zoom 1.
function roiFor(meta) {
  if (live.view.zoom <= 1) return '';
  const v = viewRegion(meta), W = meta.image.width, H = meta.image.height;
  const mx = v.w * 0.2, my = v.h * 0.2;
  const x0 = Math.max(0, Math.floor((v.x - mx) / 16) * 16), y0 = Math.max(0, Math.floor((v.y - my) / 16) * 16);
  const x1 = Math.min(W, Math.ceil((v.x + v.w + mx) / 16) * 16), y1 = Math.min(H, Math.ceil((v.y + v.h + my) / 16) * 16);
  return `${x0},${y0},${Math.max(16, x1 - x0)},${Math.max(16, y1 - y0)}`;
}

// Whether the region `roi` ('x,y,w,h') holds all of the view.
function roiCovers(roi, v) {
  if (!roi) return false;
  const [x, y, w, h] = roi.split(',').map(Number);
  return v.x >= x && v.y >= y && v.x + v.w <= x + w && v.y + v.h <= y + h;
}

// ---- labels: placed so that no two overlap ----

const overlaps = (a, b) => a.x < b.x + b.w && b.x < a.x + a.w && a.y < b.y + b.h && b.y < a.y + a.h;
const inside = (a, bounds) => a.x >= bounds.x && a.y >= bounds.y && a.x + a.w <= bounds.x + bounds.w && a.y + a.h <= bounds.y + bounds.h;
const contains = (outer, inner) => inner.x >= outer.x && inner.y >= outer.y && inner.x + inner.w <= outer.x + outer.w && inner.y + inner.h <= outer.y + outer.h;

// Where each label goes: items [{w, h, box: {x, y, w, h} (its region's bounding box)}] in the order
// of their importance, bounds the canvas. Greedy: each takes the first of the candidate places
// around its region (above, below, beside, then further out) that is inside the bounds, overlaps
// no label placed before, and covers no other region (one around its own excepted); failing that,
// the first that overlaps no label; failing that, it is not drawn. Returns, for each item, its
// rectangle {x, y, w, h}, or null. A pure function (the browser test calls it).
function placeLabels(items, bounds) {
  const placed = [];
  const regions = items.map((it) => it.box);
  return items.map((it) => {
    const { w, h } = it, b = it.box, g = 3;
    const spots = [];
    for (let k = 0; k < 6; k++) {
      const up = k * (h + 2);
      spots.push([b.x, b.y - h - g - up], [b.x + b.w - w, b.y - h - g - up], [b.x, b.y + b.h + g + up],
        [b.x + b.w - w, b.y + b.h + g + up], [b.x + b.w + g, b.y + up], [b.x - w - g, b.y + up],
        [b.x + b.w + g, b.y + b.h - h - up], [b.x - w - g, b.y + b.h - h - up]);
    }
    spots.push([b.x + g, b.y + g], [b.x + b.w - w - g, b.y + b.h - h - g]);
    const rects = spots.map(([x, y]) => ({ x: Math.round(x), y: Math.round(y), w, h }));
    const free = (r) => inside(r, bounds) && !placed.some((p) => overlaps(p, r));
    const clear = (r) => !regions.some((o) => o !== b && !contains(o, b) && overlaps(o, r));
    const pick = rects.find((r) => free(r) && clear(r)) || rects.find(free) || null;
    if (pick) placed.push(pick);
    return pick;
  });
}

function boundingBox(pts, map) {
  const q = pts.map(map);
  const xs = q.map((p) => p[0]), ys = q.map((p) => p[1]);
  const x = Math.min(...xs), y = Math.min(...ys);
  return { x, y, w: Math.max(...xs) - x, h: Math.max(...ys) - y };
}

// ---- drawing ----

function drawPolygon(ctx, pts, map, color, width) {
  if (!pts || pts.length < 2) return;
  ctx.strokeStyle = color;
  ctx.lineWidth = width;
  ctx.beginPath();
  pts.map(map).forEach((p, i) => (i ? ctx.lineTo(p[0], p[1]) : ctx.moveTo(p[0], p[1])));
  ctx.closePath();
  ctx.stroke();
}

const AXIS_COLORS = { x: '#ff4040', y: '#40ff40', z: '#4080ff' };

// The pattern frame's axes (docs/pose.md: x right, y up, z out of the print), as the server
// projected them through the intrinsics and lens distortion that pose was computed with
// (docs/http-api.md, "Live view"): the browser only maps and draws. The segments drawn are kept
// in live.axes (the browser test reads them).
function drawAxes(ctx, axes, map) {
  if (!axes || !axes.origin) return;
  const o = map(axes.origin);
  for (const name of ['x', 'y', 'z']) {
    if (!axes[name]) continue;
    const e = map(axes[name]);
    ctx.strokeStyle = AXIS_COLORS[name];
    ctx.lineWidth = 3;
    ctx.beginPath();
    ctx.moveTo(o[0], o[1]);
    ctx.lineTo(e[0], e[1]);
    ctx.stroke();
    live.axes.push({ axis: name, from: o, to: e });
  }
}

// The regions, the axes and one label each: the pattern's payload once (its own label), each
// ArUco its id, each Data Matrix "DM" (its text is the payload's). The labels placed
// (placeLabels) are kept in window.fimaOverlay.labels, those left out counted in .dropped.
function drawOverlay(ctx, meta, map, bounds) {
  live.axes = [];
  ctx.font = '14px sans-serif';
  const labels = [];
  (meta.detections || []).forEach((d, i) => {
    drawPolygon(ctx, d.corners, map, COLORS.pattern, 2);
    if (d.corners && d.corners.length) {
      labels.push({ text: d.payload || '(no payload)', color: COLORS.pattern, box: boundingBox(d.corners, map), order: 0 });
    }
    for (const [name, sub] of Object.entries(d.sub_markers || {})) {
      const color = name.startsWith('dm') ? COLORS.dm : COLORS.aruco;
      drawPolygon(ctx, sub.corners, map, color, 1.5);
      if (sub.corners && sub.corners.length) {
        labels.push({ text: sub.id !== undefined ? `id ${sub.id}` : 'DM', color, box: boundingBox(sub.corners, map), order: 1 });
      }
    }
    const p = (meta.poses || [])[i];
    if (p) drawAxes(ctx, p.axes_px, map);
  });
  labels.sort((a, b) => a.order - b.order); // the payloads first
  for (const l of labels) { l.w = Math.ceil(ctx.measureText(l.text).width) + 6; l.h = 18; }
  const rects = placeLabels(labels, bounds);
  const shown = [];
  labels.forEach((l, i) => {
    const r = rects[i];
    if (!r) return;
    ctx.fillStyle = 'rgba(0, 0, 0, 0.65)';
    ctx.fillRect(r.x, r.y, r.w, r.h);
    ctx.fillStyle = l.color;
    ctx.fillText(l.text, r.x + 3, r.y + 14);
    shown.push({ text: l.text, x: r.x, y: r.y, w: r.w, h: r.h });
  });
  window.fimaOverlay = { placeLabels, labels: shown, dropped: labels.length - shown.length };
}

// The last frame, in the part of it the view shows, and its overlay: each camera pixel (u, v) is at
// ((u - view.x) * canvas / view.w, ...); the JPEG covers the region image.roi of the frame.
function render() {
  const meta = live.meta, bmp = live.bitmap;
  if (!meta || !bmp) return;
  const canvas = $('live-canvas');
  const [cw, ch] = canvasSize(meta);
  if (canvas.width !== cw || canvas.height !== ch) { canvas.width = cw; canvas.height = ch; }
  const ctx = canvas.getContext('2d');
  const v = viewRegion(meta);
  const [rx, ry, rw, rh] = meta.image.roi || [0, 0, meta.image.width, meta.image.height];
  const kx = bmp.width / Math.max(1, rw), ky = bmp.height / Math.max(1, rh);
  const sx = cw / v.w, sy = ch / v.h;
  ctx.fillStyle = '#000';
  ctx.fillRect(0, 0, cw, ch);
  // A zoom shows the pixels as they are, not smoothed.
  ctx.imageSmoothingEnabled = live.view.zoom <= 1;
  const x0 = Math.max(v.x, rx), y0 = Math.max(v.y, ry), x1 = Math.min(v.x + v.w, rx + rw), y1 = Math.min(v.y + v.h, ry + rh);
  if (x1 > x0 && y1 > y0) {
    ctx.drawImage(bmp, (x0 - rx) * kx, (y0 - ry) * ky, (x1 - x0) * kx, (y1 - y0) * ky,
      (x0 - v.x) * sx, (y0 - v.y) * sy, (x1 - x0) * sx, (y1 - y0) * sy);
  }
  if ($('live-overlay').checked) {
    drawOverlay(ctx, meta, (p) => [(p[0] - v.x) * sx, (p[1] - v.y) * sy], { x: 0, y: 0, w: cw, h: ch });
  } else {
    window.fimaOverlay = { placeLabels, labels: [], dropped: 0 };
  }
  $('live-zoom').textContent = live.view.zoom <= 1 ? 'whole image'
    : `${live.view.zoom.toFixed(1)}x: ${Math.round(v.w)} x ${Math.round(v.h)} px of ${meta.image.width} x ${meta.image.height}` +
      (bmp.width >= rw - 1 && rw < meta.image.width ? ', native pixels' : '');
}

// ---- zoom and pan ----

// Where the pointer is across the canvas's picture, 0..1 each (a full screen letterboxes it).
function canvasFraction(ev) {
  const c = $('live-canvas'), r = c.getBoundingClientRect();
  const s = Math.min(r.width / c.width, r.height / c.height);
  const w = c.width * s, h = c.height * s;
  const ox = r.left + (r.width - w) / 2, oy = r.top + (r.height - h) / 2;
  return [Math.min(1, Math.max(0, (ev.clientX - ox) / w)), Math.min(1, Math.max(0, (ev.clientY - oy) / h))];
}

// Zooms by `factor` keeping the camera point at fraction (fx, fy) of the view where it is.
function zoomBy(factor, fx = 0.5, fy = 0.5) {
  const meta = live.meta;
  if (!meta) return;
  const v = viewRegion(meta);
  const px = v.x + fx * v.w, py = v.y + fy * v.h;
  const maxZoom = Math.min(MAX_ZOOM, meta.image.width / 32);
  const z = Math.min(maxZoom, Math.max(1, live.view.zoom * factor));
  const w = meta.image.width / z, h = meta.image.height / z;
  live.view = { zoom: z, cx: px - fx * w + w / 2, cy: py - fy * h + h / 2 };
  viewChanged();
}

// A new view: drawn now from the frame held, and once it settles the server asked for its region
// at native pixels (a new socket) when the region the socket has does not hold it.
function viewChanged() {
  render();
  clearTimeout(live.roiTimer);
  live.roiTimer = setTimeout(() => {
    if (!live.meta || current !== 'live') return;
    const want = live.view.zoom <= 1 ? '' : (roiCovers(live.roi, viewRegion(live.meta)) ? live.roi : roiFor(live.meta));
    if (want !== live.roi) { live.roi = want; openLiveSocket(); }
  }, 300);
}

function setUpZoom() {
  const c = $('live-canvas');
  c.addEventListener('wheel', (ev) => {
    ev.preventDefault();
    const [fx, fy] = canvasFraction(ev);
    zoomBy(ev.deltaY < 0 ? 1.25 : 0.8, fx, fy);
  }, { passive: false });
  let drag = null;
  c.addEventListener('pointerdown', (ev) => {
    if (live.view.zoom <= 1) return;
    drag = { x: ev.clientX, y: ev.clientY };
    c.setPointerCapture(ev.pointerId);
  });
  c.addEventListener('pointermove', (ev) => {
    if (!drag || !live.meta) return;
    const r = c.getBoundingClientRect(), v = viewRegion(live.meta);
    const s = Math.min(r.width / c.width, r.height / c.height) * c.width / v.w; // screen px per camera px
    live.view.cx -= (ev.clientX - drag.x) / s;
    live.view.cy -= (ev.clientY - drag.y) / s;
    drag = { x: ev.clientX, y: ev.clientY };
    viewChanged();
  });
  const end = () => { drag = null; };
  c.addEventListener('pointerup', end);
  c.addEventListener('pointercancel', end);
  $('live-zoom-in').addEventListener('click', () => zoomBy(2));
  $('live-zoom-out').addEventListener('click', () => zoomBy(0.5));
  $('live-zoom-reset').addEventListener('click', () => { live.view = { zoom: 1, cx: 0, cy: 0 }; viewChanged(); });
  $('live-fullscreen').addEventListener('click', () => {
    if (document.fullscreenElement) document.exitFullscreen();
    else $('live-image').requestFullscreen().catch((e) => say(`Full screen: ${e.message}`, true));
  });
  document.addEventListener('fullscreenchange', () => {
    $('live-fullscreen').textContent = document.fullscreenElement ? 'Leave full screen' : 'Full screen';
  });
}

// ---- the size and rate, and what they cost ----

// What a JPEG of jw x jh costs a message, from the server's own measures (meta.encoding.costs): its
// size's, else the nearest size's scaled by the pixels; null before any is measured.
function costOf(meta, jw, jh) {
  const costs = (meta.encoding && meta.encoding.costs) || [];
  if (!costs.length) return null;
  const exact = costs.find((c) => c.jpeg_width === jw && c.jpeg_height === jh);
  if (exact) return { ms: exact.encode_ms, bytes: exact.bytes, estimated: false };
  const px = jw * jh;
  let near = costs[0];
  for (const c of costs) if (Math.abs(c.jpeg_width * c.jpeg_height - px) < Math.abs(near.jpeg_width * near.jpeg_height - px)) near = c;
  const k = px / Math.max(1, near.jpeg_width * near.jpeg_height);
  return { ms: near.encode_ms * k, bytes: near.bytes * k, estimated: true, from: `${near.jpeg_width}x${near.jpeg_height}` };
}

// The rate a viewer gets: the one chosen, at most the reader's web.stream_fps.
function streamFps(meta) {
  const max = (meta.encoding && meta.encoding.max_fps) || 10;
  return Math.min(Number(live.choice.fps) || max, max);
}

function costText(meta, width) {
  const W = meta.image.width, H = meta.image.height;
  const w = Math.min(width, W), h = Math.round(H * w / W);
  const fps = streamFps(meta), c = costOf(meta, w, h);
  const cost = c ? `~${(c.ms * fps).toFixed(0)} ms CPU/s, ~${(c.bytes * fps / 1000).toFixed(0)} kB/s${c.estimated ? ' (estimated)' : ''}` : 'cost not measured yet';
  return `${w}x${h} at ${fps} fps: ${cost}`;
}

// The size choices for this camera (the widths under its own, and "full"), each with its cost,
// and the cost of the one chosen; at most once a second.
function showStreamChoice(meta) {
  const now = performance.now();
  if (now - live.shownAt < 1000) return;
  live.shownAt = now;
  const W = meta.image.width;
  const def = (meta.encoding && meta.encoding.default_width) || meta.image.jpeg_width;
  const select = $('live-size');
  const options = [['', `default: ${costText(meta, def)}`]];
  for (const w of LIVE_WIDTHS) if (w < W) options.push([String(w), costText(meta, w)]);
  options.push(['full', `full ${costText(meta, W)}`]);
  const same = select.options.length === options.length && options.every(([v], i) => select.options[i].value === v);
  if (!same) select.replaceChildren(...options.map(([v, t]) => el('option', { value: v }, t)));
  else options.forEach(([, t], i) => { if (select.options[i].textContent !== t) select.options[i].textContent = t; });
  select.value = options.some(([v]) => v === live.choice.width) ? live.choice.width : '';
  const chosen = live.choice.width === 'full' ? W : (Number(live.choice.width) || def);
  const shared = meta.encoding && meta.encoding.max_encodings ? `; at most ${meta.encoding.max_encodings} sizes and regions per camera are encoded, viewers asking alike share one` : '';
  $('live-cost').textContent = `${live.choice.width === 'full' ? 'full ' : ''}${costText(meta, chosen)}${shared}`;
}

function setUpStreamChoice() {
  live.choice = loadStreamChoice();
  $('live-rate').value = live.choice.fps;
  for (const id of ['live-size', 'live-rate']) {
    $(id).addEventListener('change', () => {
      live.choice = { width: $('live-size').value, fps: $('live-rate').value };
      storeStreamChoice();
      live.shownAt = 0;
      if (current === 'live') openLiveSocket();
    });
  }
}

// ---- the readout ----

// Why a pose is not valid, in words (docs/pose.md "When a pose is valid").
const POSE_STATUS = {
  too_few_points: 'fewer than 4 corners', degenerate: 'the corners are degenerate', behind_camera: 'behind the camera',
  high_error: 'the corners do not fit a flat pattern', not_converged: 'no solution', uncertain: 'too uncertain (noisy corners)',
  few_corners: 'too few corners, or spanning too little of the pattern', ambiguous: 'two solutions fit alike',
  track_disagrees: 'disagrees with the track',
};

// What became of a frame, in words: read with a valid pose, or why not (nothing found, a pattern
// found but not read, read without a valid pose and why).
function frameOutcome(meta) {
  const d = (meta.detections || [])[0];
  const p = (meta.poses || [])[0];
  if (meta.state === 'valid_pose') return 'read, valid pose';
  if (meta.state === 'read') {
    const pose = p && p.pose;
    return pose && pose.status ? `read, no valid pose: ${POSE_STATUS[pose.status] || pose.status}` : 'read, no pose';
  }
  if (!d) return 'no read: no pattern found';
  const found = (d.found || []).length;
  return `no read: pattern found, not decoded (${found} of 4 parts)`;
}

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
  } else {
    for (const id of ['live-xyz', 'live-rpy', 'live-sd', 'live-dock', 'live-dock-sd']) $(id).textContent = '-';
  }
}

// ---- the last minute: docking plots, reads ----

// The frame's docking output into the plots' history (unless paused), valid or not (docs/pose.md §3).
function recordDocking(meta, now) {
  const p = (meta.poses || [])[0];
  const dk = p && p.docking;
  if (!live.paused && dk && typeof dk.x_mm === 'number') {
    live.history.push({
      t: now, wall: Date.now(), x: dk.x_mm, y: dk.y_mm, theta: dk.theta_deg,
      x_sd: dk.x_sd_mm, y_sd: dk.y_sd_mm, theta_sd: dk.theta_sd_deg, valid: !!(dk.valid && p.pose && p.pose.valid),
    });
  }
  if (!live.paused) {
    while (live.history.length && live.history[0].t < now - WINDOW_MS) live.history.shift();
  }
}

// One plot of the last minute: time along x (seconds before now, or before the pause), the values
// valid as a line and those not valid as grey dots, the range at least `span` (noise looks small).
function drawPlot(id, key, span) {
  const c = $(id), ctx = c.getContext('2d');
  const left = 44, bottom = 18, top = 6, W = c.width - left - 6, H = c.height - top - bottom;
  ctx.clearRect(0, 0, c.width, c.height);
  const end = live.paused ? live.pausedAt : performance.now();
  const h = live.history.filter((p) => typeof p[key] === 'number' && Number.isFinite(p[key]));
  let lo = Infinity, hi = -Infinity;
  for (const p of h) { lo = Math.min(lo, p[key]); hi = Math.max(hi, p[key]); }
  if (!h.length) { lo = -span / 2; hi = span / 2; }
  if (hi - lo < span) { const m = (hi + lo) / 2; lo = m - span / 2; hi = m + span / 2; }
  const X = (t) => left + W * (1 - (end - t) / WINDOW_MS);
  const Y = (v) => top + H * (1 - (v - lo) / (hi - lo));
  ctx.strokeStyle = '#d5dbe2';
  ctx.fillStyle = '#5b6775';
  ctx.font = '11px sans-serif';
  ctx.lineWidth = 1;
  ctx.beginPath();
  for (let s = 0; s <= 60; s += 15) { ctx.moveTo(X(end - s * 1000), top); ctx.lineTo(X(end - s * 1000), top + H); }
  for (const v of [lo, (lo + hi) / 2, hi]) { ctx.moveTo(left, Y(v)); ctx.lineTo(left + W, Y(v)); }
  ctx.stroke();
  ctx.textAlign = 'center';
  for (let s = 0; s <= 60; s += 15) ctx.fillText(s ? `-${s} s` : (live.paused ? 'paused' : 'now'), Math.min(X(end - s * 1000), left + W - 16), c.height - 4);
  ctx.textAlign = 'right';
  for (const v of [lo, (lo + hi) / 2, hi]) ctx.fillText((Math.abs(v) < 1e-9 ? 0 : v).toFixed(Math.abs(hi - lo) < 10 ? 1 : 0).replace(/^-(0\.?0*)$/, '$1'), left - 4, Y(v) + 4);
  ctx.textAlign = 'left';
  ctx.strokeStyle = '#0b6bcb';
  ctx.lineWidth = 1.5;
  ctx.beginPath();
  let pen = false;
  for (const p of h) {
    if (!p.valid) { pen = false; continue; }
    if (pen) ctx.lineTo(X(p.t), Y(p[key])); else ctx.moveTo(X(p.t), Y(p[key]));
    pen = true;
  }
  ctx.stroke();
  ctx.fillStyle = '#9aa4ae';
  for (const p of h) if (!p.valid) ctx.fillRect(X(p.t) - 1.5, Y(p[key]) - 1.5, 3, 3);
  c.dataset.points = String(h.length);
}

function drawPlots() {
  drawPlot('plot-dock-x', 'x', 5);
  drawPlot('plot-dock-y', 'y', 5);
  drawPlot('plot-dock-theta', 'theta', 1);
}

// What is plotted, as CSV: one row a frame (its time, x, y, theta, their sd, valid).
function dockingCsv() {
  const rows = ['time,x_mm,y_mm,theta_deg,x_sd_mm,y_sd_mm,theta_sd_deg,valid'];
  const n = (v) => (typeof v === 'number' && Number.isFinite(v) ? String(v) : '');
  for (const p of live.history) {
    rows.push([new Date(p.wall).toISOString(), n(p.x), n(p.y), n(p.theta), n(p.x_sd), n(p.y_sd), n(p.theta_sd), p.valid ? 1 : 0].join(','));
  }
  return rows.join('\r\n') + '\r\n';
}

// A download made in the page: a Blob's URL on a link with `download`, released after.
function downloadCsv() {
  const url = URL.createObjectURL(new Blob([dockingCsv()], { type: 'text/csv' }));
  const stamp = new Date().toISOString().replace(/[:.]/g, '-');
  const a = el('a', { href: url, download: `fima-docking-camera${live.camera}-${stamp}.csv` });
  a.hidden = true;
  document.body.append(a);
  a.click();
  a.remove();
  setTimeout(() => URL.revokeObjectURL(url), 10000);
}

function setPaused(paused) {
  live.paused = paused;
  live.pausedAt = performance.now();
  $('live-pause').textContent = paused ? 'Resume' : 'Pause';
  drawPlots();
}

// The outcomes of the frames shown in the last minute: the read rate and a row per outcome.
function showReads(now) {
  while (live.outcomes.length && live.outcomes[0].t < now - WINDOW_MS) live.outcomes.shift();
  const counts = new Map();
  for (const o of live.outcomes) counts.set(o.what, (counts.get(o.what) || 0) + 1);
  const total = live.outcomes.length;
  const read = live.outcomes.filter((o) => o.what.startsWith('read')).length;
  $('live-read-rate').textContent = total ? `${(100 * read / total).toFixed(1)} %` : '-';
  $('live-read-note').textContent = total ? `of the ${total} frames shown in the last minute (the stream's rate, not every frame the reader takes)` : '';
  const rows = [...counts.entries()].sort((a, b) => b[1] - a[1]).map(([what, k]) => {
    const bar = el('span', { class: what.startsWith('read, valid') ? 'bar good' : 'bar' });
    bar.style.width = `${(100 * k / total).toFixed(1)}%`; // CSSOM: allowed by the style-src policy
    return el('tr', {}, el('td', {}, what), el('td', { class: 'num' }, String(k)),
      el('td', { class: 'share' }, bar, ` ${(100 * k / total).toFixed(0)} %`));
  });
  $('live-reasons').tBodies[0].replaceChildren(...rows);
}

// ---- the socket ----

async function onLiveMessage(ev) {
  const buf = ev.data;
  const view = new DataView(buf);
  const n = view.getUint32(0);
  const meta = JSON.parse(new TextDecoder().decode(new Uint8Array(buf, 4, n)));
  if (meta.camera_number !== undefined && meta.camera_number !== live.camera) return; // a camera left
  $('live-camera-name').textContent = `${meta.camera_number ?? '-'} ${meta.camera_name ?? ''}`.trim();
  const jpeg = new Blob([new Uint8Array(buf, 4 + n)], { type: 'image/jpeg' });
  if (jpeg.size > 0) {
    const bitmap = await createImageBitmap(jpeg);
    if (live.bitmap) live.bitmap.close();
    live.bitmap = bitmap;
    live.meta = meta;
    render();
  }
  live.frames += 1;
  // The first frame since the page loaded, for the browser test's load time.
  if (!performance.getEntriesByName('fima-first-frame').length) performance.mark('fima-first-frame');
  document.body.dataset.liveFrames = String(live.frames);
  $('live-frames').textContent = String(live.frames);
  const now = performance.now();
  live.times.push(now);
  while (live.times.length && live.times[0] < now - 2000) live.times.shift();
  $('live-fps').textContent = (live.times.length / 2).toFixed(1);
  showReadout(meta);
  if (meta.image) showStreamChoice(meta);
  recordDocking(meta, now);
  live.outcomes.push({ t: now, what: frameOutcome(meta) });
  if (!live.paused) drawPlots();
  if (live.frames % 5 === 1) showReads(now);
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

// The camera `k`'s part of /api/status's service (its "cameras" list); the service's own fields
// (camera 1's) where it has no list.
function cameraStatus(service, k) {
  const v = service || {};
  return (Array.isArray(v.cameras) && v.cameras.find((c) => c.number === k)) || v;
}

async function pollStatus() {
  try {
    const s = await api('GET', '/api/status');
    const v = cameraStatus(s.service, live.camera);
    showPoseProblem($('live-pose-problem'), v);
    if (v.camera_state && v.camera_state !== 'reading') {
      for (const id of ['live-pose-status', 'live-xyz', 'live-rpy', 'live-sd', 'live-dock', 'live-dock-sd']) $(id).className = 'stale';
    }
    if (v.frame_size) $('live-image-size').textContent = `${v.frame_size.width} x ${v.frame_size.height}`;
    $('live-reader-fps').textContent = fixed(v.fps, 1);
    if (typeof v.latency_ms_p50 === 'number') $('live-latency').title = `p50 ${fixed(v.latency_ms_p50, 1)} ms, p99 ${fixed(v.latency_ms_p99, 1)} ms`;
  } catch (e) { /* shown by the next page load */ }
}

// The live view's socket path: the camera, and the size, rate and region asked for (each only
// when not the reader's default; docs/http-api.md "Live view").
function liveUrl() {
  const q = [`camera=${encodeURIComponent(live.camera)}`];
  if (live.choice.width) q.push(`width=${encodeURIComponent(live.choice.width)}`);
  if (live.choice.fps) q.push(`fps=${encodeURIComponent(live.choice.fps)}`);
  if (live.roi) q.push(`roi=${encodeURIComponent(live.roi)}`);
  return `/api/live?${q.join('&')}`;
}

// The live view's WebSocket. Each frame, once drawn, is acknowledged (docs/http-api.md): the server
// sends at most two unacknowledged frames, so a page that draws slowly gets fewer, newer frames
// rather than a backlog. One that closes while the page is on the live view is opened again a
// second later (the status timer goes on as it is); body data-live-last-close says the last
// close's code and reason. A new size, rate or region is a new socket.
function openLiveSocket() {
  if (live.ws) { const old = live.ws; live.ws = null; old.close(); } // another camera's, size's
  const proto = location.protocol === 'https:' ? 'wss:' : 'ws:';
  const ws = new WebSocket(`${proto}//${location.host}${liveUrl()}`);
  ws.binaryType = 'arraybuffer';
  let drawing = Promise.resolve();
  ws.onmessage = (ev) => {
    if (live.ws !== ws) return; // closed for another camera: its last frames are not drawn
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

// Shows camera k from now on: its own socket, its own plots, the whole image.
function selectCamera(k) {
  if (k === live.camera && live.ws) return;
  live.camera = k;
  live.history = [];
  live.outcomes = [];
  live.times = [];
  live.meta = null;
  live.view = { zoom: 1, cx: 0, cy: 0 };
  live.roi = '';
  $('live-camera').value = String(k);
  $('live-camera-name').textContent = '-';
  if (current === 'live') { openLiveSocket(); pollStatus(); }
}

// The camera selector (the shared one), with its camera's row in the readout.
async function showCameraChoice() {
  const k = await showCameraSelector('live');
  if (k === null) return;
  $('live-camera-row').hidden = cameras.list.length < 2;
  if (k !== live.camera) selectCamera(k); // no such camera any more: camera 1
}
onCameraSelected('live', selectCamera);
setUpZoom();
setUpStreamChoice();
$('live-pause').addEventListener('click', () => setPaused(!live.paused));
$('live-csv').addEventListener('click', downloadCsv);
$('live-overlay').addEventListener('change', render);

loaders.live = () => {
  live.camera = storedCamera();
  openLiveSocket();
  showCameraChoice();
  pollStatus();
  clearInterval(live.statusTimer);
  live.statusTimer = setInterval(pollStatus, 2000);
};
leavers.live = () => {
  clearInterval(live.statusTimer);
  clearTimeout(live.roiTimer);
  if (live.ws) { const ws = live.ws; live.ws = null; ws.close(); }
};
