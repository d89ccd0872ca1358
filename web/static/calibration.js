// The web UI's Calibration page (#calibration): the wizard, the stored calibrations, the docking
// geometry.
// A classic script: it shares app.js's globals (index.html loads app.js first, main.js last).
'use strict';

// The camera the Calibration page shows (the shared choice): its wizard (one per camera), its
// calibrations, its docking geometry. An answer about another camera (the choice changed while it
// was on its way) is not drawn.
const calibrationPage = { camera: 1 };
const wizardPath = (path) => `/api/calibration/wizard${path}${cameraQuery(calibrationPage.camera)}`;

const SVG_NS = 'http://www.w3.org/2000/svg';
// An SVG element with attributes (presentation attributes and classes only: the CSP allows no
// inline style).
function svgEl(tag, attrs, ...children) {
  const e = document.createElementNS(SVG_NS, tag);
  for (const [k, v] of Object.entries(attrs || {})) e.setAttribute(k, String(v));
  for (const c of children) e.append(c instanceof Node ? c : document.createTextNode(String(c)));
  return e;
}
const round1 = (v) => Math.round(v * 10) / 10;

function wizardShow(w) {
  if (w.camera !== undefined && w.camera !== calibrationPage.camera) return;
  $('wizard-board').value = w.board;
  const spec = encodeURIComponent(w.board);
  $('board-pdf').href = `/api/generate/board?format=pdf&spec=${spec}`;
  $('board-svg').href = `/api/generate/board?format=svg&spec=${spec}`;
  $('board-png').href = `/api/generate/board?format=png&spec=${spec}`;
  $('wizard-download').href = wizardPath('/result');
  const body = $('wizard-views').tBodies[0];
  body.replaceChildren();
  // In the order they were taken (the state's order: ids ascend), whatever order they came in.
  const views = [...w.views].sort((a, b) => a.id - b.id);
  for (const v of views) {
    const error = v.rms_px !== undefined ? (v.used ? fixed(v.rms_px, 3) : `not used: ${v.problem || ''}`) : '';
    const thumb = el('img', { class: 'thumb', src: wizardPath(`/views/${v.id}/thumbnail`), alt: `view ${v.id}: ${v.corners} corners found` });
    body.append(el('tr', { 'data-view': String(v.id) }, el('td', { class: 'view-cell' }, el('span', { class: 'view-id' }, v.id), thumb), el('td', {}, v.source), el('td', { class: 'num' }, v.markers),
      el('td', { class: 'num' }, v.corners), el('td', { class: 'num' }, error),
      el('td', {}, el('button', { type: 'button', 'data-admin': '', onclick: async () => {
        const r = await attempt(() => api('DELETE', wizardPath(`/views/${v.id}`)));
        if (r) wizardShow(r);
      } }, 'Delete'))));
  }
  drawCoverage(views, w.result);
  const out = $('wizard-result');
  out.replaceChildren();
  $('wizard-accept').disabled = !w.result;
  $('wizard-store').disabled = !w.result;
  $('wizard-download').hidden = !w.result;
  if (w.result) {
    const r = w.result;
    const verdict = r.verdict || { grade: '', text: '' };
    out.append(el('p', { id: 'wizard-verdict', class: `verdict verdict-${verdict.grade.replace(/ /g, '-')}` }, verdict.text));
    out.append(el('p', { id: 'wizard-rms' }, `RMS ${fixed(r.rms_px, 3)} px; fx ${fixed(r.fx, 1)}, fy ${fixed(r.fy, 1)}, cx ${fixed(r.cx, 1)}, cy ${fixed(r.cy, 1)}; coverage ${(100 * r.coverage.fraction).toFixed(0)} % of the image; ${r.views_used} of ${views.length} views used`));
  } else {
    out.append(el('p', { class: 'hint' }, `${w.views.length} views; at least ${w.min_views} with the board are needed.`));
  }
}

// The coverage map: the image's outline, the corners of every view as dots, and after a
// computation the coverage grid, each cell shaded when corners of the views used reach it
// (docs/calibration.md "The page").
function drawCoverage(views, result) {
  const figure = $('wizard-coverage');
  figure.querySelector('svg')?.remove();
  const size = result ? result.image_size : views.length ? { width: views[0].width, height: views[0].height } : null;
  figure.hidden = !size;
  if (!size) return;
  const { width: W, height: H } = size;
  const svg = svgEl('svg', { id: 'wizard-coverage-map', viewBox: `0 0 ${W} ${H}`, role: 'img', 'aria-label': 'coverage map' });
  let reached = 0;
  if (result && result.coverage.corners_per_cell) {
    const { columns, rows, corners_per_cell: cells } = result.coverage;
    for (let r = 0; r < rows; ++r) {
      for (let c = 0; c < columns; ++c) {
        const n = cells[r][c];
        if (n > 0) ++reached;
        svg.append(svgEl('rect', { class: `cov-cell ${n > 0 ? 'cov-reached' : 'cov-empty'}`, x: round1(c * W / columns), y: round1(r * H / rows),
          width: round1(W / columns), height: round1(H / rows), 'data-corners': n }, svgEl('title', {}, `${n} corners`)));
      }
    }
  }
  // Every dot in one path (a zero-length segment each, drawn as a round cap): thousands of
  // corners stay one element.
  let d = '';
  let dots = 0;
  for (const v of views) {
    for (const [x, y] of v.points || []) { d += `M${x} ${y}h0`; ++dots; }
  }
  if (d) svg.append(svgEl('path', { class: 'cov-dots', d, 'stroke-width': Math.max(W, H) / 150 }));
  svg.append(svgEl('rect', { class: 'cov-outline', x: 0, y: 0, width: W, height: H }));
  svg.dataset.dots = String(dots);
  svg.dataset.reached = String(reached);
  figure.prepend(svg);
}

// The chosen camera's stored calibrations and docking geometry.
async function loadCalibrations() {
  const k = calibrationPage.camera;
  const q = cameraQuery(k);
  const { calibrations } = await api('GET', '/api/calibrations' + q);
  if (k !== calibrationPage.camera) return;
  const body = $('calibrations').tBodies[0];
  body.replaceChildren();
  for (const c of calibrations) {
    body.append(el('tr', { 'data-camera': String(c.camera) }, el('td', {}, c.name), el('td', { class: 'num' }, fixed(c.fx, 1)), el('td', { class: 'num' }, fixed(c.fy, 1)),
      el('td', { class: 'num' }, fixed(c.rms_px, 3)), el('td', {}, c.active ? 'active' : ''),
      el('td', {}, el('a', { href: `/api/calibrations/${c.id}` }, 'Download'), ' ',
        el('button', { type: 'button', 'data-admin': '', onclick: async () => {
          if (await attempt(() => api('POST', `/api/calibrations/${c.id}/activate`, {}), `${c.name} is active`)) loadCalibrations();
        } }, 'Activate'), ' ',
        el('button', { type: 'button', 'data-admin': '', onclick: async () => {
          if (await attempt(() => api('DELETE', `/api/calibrations/${c.id}`), `${c.name} deleted`)) loadCalibrations();
        } }, 'Delete'))));
  }
  const geometry = (await api('GET', '/api/settings' + q)).settings.find((s) => s.key === 'docking.geometry');
  if (k !== calibrationPage.camera) return;
  if (geometry) dockingShow(geometry.value);
  dockingReadOnly();
}

// The page's headings name the camera when the reader has several.
function showCalibrationCamera() {
  const k = calibrationPage.camera;
  const several = cameras.list.length > 1;
  const of = several ? ` of ${cameraLabel(k)}` : '';
  $('calibration-camera-note').textContent = several
    ? `the wizard's views and calibration, the stored calibrations and the docking geometry below are ${cameraLabel(k)}'s` : '';
  $('calibrations-heading').textContent = `Stored calibrations${of}`;
  $('docking-heading').textContent = `Camera mounting and docking offset${of}`;
  $('wizard-capture').textContent = several ? `Capture from ${cameraLabel(k)}` : 'Capture from the camera';
}

async function loadCalibrationPage() {
  showCalibrationCamera();
  const w = await attempt(() => api('GET', wizardPath('')));
  if (w) wizardShow(w);
  attempt(loadCalibrations);
}

loaders.calibration = async () => {
  dockingReadOnly(); // at once: a viewer never edits it, not even before it loads
  calibrationPage.camera = storedCamera();
  const k = await showCameraSelector('calibration');
  if (k === null) return;
  calibrationPage.camera = k;
  loadCalibrationPage();
};
onCameraSelected('calibration', (k) => {
  calibrationPage.camera = k;
  clearMessage();
  loadCalibrationPage();
});

$('wizard-start').addEventListener('click', async () => {
  const w = await attempt(() => api('POST', wizardPath('/start'), { board: $('wizard-board').value }), 'wizard started over');
  if (w) wizardShow(w);
});
$('wizard-capture').addEventListener('click', async () => {
  const w = await attempt(() => api('POST', wizardPath('/capture'), {}), (r) => `view captured: ${r.views[r.views.length - 1].corners} corners`);
  if (w) wizardShow(w);
});
$('wizard-upload').addEventListener('change', async (ev) => {
  let w;
  for (const file of ev.target.files) {
    const path = `/api/calibration/wizard/upload?name=${encodeURIComponent(file.name)}${cameraQuery(calibrationPage.camera, '&')}`;
    w = await attempt(() => api('POST', path, file, file.type || 'application/octet-stream'));
    if (!w) break;
  }
  ev.target.value = '';
  if (w) { wizardShow(w); say(`${w.views.length} views`, false); }
});
$('wizard-compute').addEventListener('click', async () => {
  say('computing...', false);
  const w = await attempt(() => api('POST', wizardPath('/compute'), {}), (r) => `calibrated: RMS ${fixed(r.result.rms_px, 3)} px`);
  if (w) wizardShow(w);
});
// Stored alone, or stored and made the active one: "store" leaves the active calibration as it
// was (activate it later in the list).
async function wizardAccept(activate) {
  const whose = cameras.list.length > 1 ? ` for ${cameraLabel(calibrationPage.camera)}` : '';
  const done = activate ? `stored and active${whose}` : `stored${whose}, not active: activate it in the list when wanted`;
  if (await attempt(() => api('POST', wizardPath('/accept'), { name: $('wizard-name').value, activate }), done)) loadCalibrations();
}
$('wizard-accept').addEventListener('click', () => wizardAccept(true));
$('wizard-store').addEventListener('click', () => wizardAccept(false));
$('calibration-file').addEventListener('change', async (ev) => {
  const file = ev.target.files[0];
  if (!file) return;
  let calibration;
  try { calibration = JSON.parse(await file.text()); } catch (e) { ev.target.value = ''; return say(`${file.name}: not JSON`, true); }
  const name = file.name.replace(/\.json$/, '');
  const whose = cameras.list.length > 1 ? ` for ${cameraLabel(calibrationPage.camera)}` : '';
  if (await attempt(() => api('POST', '/api/calibrations' + cameraQuery(calibrationPage.camera), { name, calibration }), `${name} stored${whose}`)) loadCalibrations();
  ev.target.value = '';
});
// ---- the docking geometry: a form with a top-view diagram ----

// One input per field of the docking geometry (core/pose/docking.hpp, docs/pose.md §3), with the
// ranges the reader validates: positions within 100 m, roll and yaw within 180°, pitch within 90°.
const dockingFields = [
  { group: 'Camera on the robot: its optical centre in the robot frame (x forward, y left, z up from the floor under the robot\'s centre)' },
  { id: 'dock-cam-x', path: ['camera', 'position_mm', 0], label: 'x, forward', unit: 'mm', range: 100000 },
  { id: 'dock-cam-y', path: ['camera', 'position_mm', 1], label: 'y, left', unit: 'mm', range: 100000 },
  { id: 'dock-cam-z', path: ['camera', 'position_mm', 2], label: 'z, height', unit: 'mm', range: 100000 },
  { group: 'Camera orientation, from looking straight ahead (optical axis along the robot\'s x)' },
  { id: 'dock-cam-roll', path: ['camera', 'orientation_deg', 'roll'], label: 'roll', unit: '°', range: 180 },
  { id: 'dock-cam-pitch', path: ['camera', 'orientation_deg', 'pitch'], label: 'pitch, + looks down', unit: '°', range: 90 },
  { id: 'dock-cam-yaw', path: ['camera', 'orientation_deg', 'yaw'], label: 'yaw, + looks left', unit: '°', range: 180 },
  { group: 'Docked: the robot\'s base origin from the pattern\'s centre (pattern frame: x right as printed, y up, z out of its face)' },
  { id: 'dock-target-x', path: ['target', 'offset_mm', 0], label: 'x, right', unit: 'mm', range: 100000 },
  { id: 'dock-target-y', path: ['target', 'offset_mm', 1], label: 'y, up (the floor below the pattern: negative)', unit: 'mm', range: 100000 },
  { id: 'dock-target-z', path: ['target', 'offset_mm', 2], label: 'z, in front of the pattern', unit: 'mm', range: 100000 },
  { id: 'dock-target-yaw', path: ['target', 'yaw_deg'], label: 'θ, docked heading, + turned left', unit: '°', range: 180 },
];
const docking = { stored: {} }; // the value last read: fields the form does not know are kept

function dockingBuildForm() {
  const form = $('docking-form');
  let group = null;
  for (const f of dockingFields) {
    if (f.group) {
      group = el('fieldset', {}, el('legend', {}, f.group));
      form.append(group);
      continue;
    }
    const input = el('input', { id: f.id, type: 'number', min: -f.range, max: f.range, step: 'any', required: '', value: '0' });
    input.addEventListener('input', () => dockingDraw(dockingRead(false)));
    group.append(el('label', { for: f.id }, `${f.label} `, input, ` ${f.unit}`, el('span', { class: 'rule' }, ` (${-f.range} to ${f.range})`)));
  }
}

const pathGet = (o, path) => path.reduce((a, k) => (a && typeof a === 'object' ? a[k] : undefined), o);
function pathSet(o, path, v) {
  let a = o;
  for (let i = 0; i < path.length - 1; ++i) {
    if (!a[path[i]] || typeof a[path[i]] !== 'object') a[path[i]] = typeof path[i + 1] === 'number' ? [0, 0, 0] : {};
    a = a[path[i]];
  }
  a[path[path.length - 1]] = v;
}

function dockingShow(value) {
  docking.stored = value && typeof value === 'object' ? value : {};
  $('docking-geometry').value = JSON.stringify(docking.stored, null, 2);
  for (const f of dockingFields) {
    if (!f.id) continue;
    const v = pathGet(docking.stored, f.path);
    $(f.id).value = typeof v === 'number' ? String(v) : '0';
  }
  dockingDraw(dockingRead(false));
}

// The geometry the form holds, on the stored value (its other fields kept). strict: null, with the
// field named in the message bar, when a field is empty or out of its range; else such a field
// reads as 0 (for the diagram while one types).
function dockingRead(strict) {
  const value = JSON.parse(JSON.stringify(docking.stored || {}));
  for (const f of dockingFields) {
    if (!f.id) continue;
    const text = $(f.id).value.trim();
    const n = Number(text);
    const ok = text !== '' && Number.isFinite(n) && Math.abs(n) <= f.range;
    if (!ok && strict) {
      say(`${f.label}: a number from ${-f.range} to ${f.range} ${f.unit}`, true);
      $(f.id).focus();
      return null;
    }
    pathSet(value, f.path, ok ? n : 0);
  }
  return value;
}

function dockingReadOnly() {
  const viewer = session.role !== 'admin'; // a viewer reads the geometry, an admin edits it
  for (const f of dockingFields) if (f.id) $(f.id).readOnly = viewer;
}

// The top view, docked (docs/pose.md §3), in millimetres on the page (x right, y down): the pattern
// at the origin with its face down the page, the robot's base at the target offset (pattern x right,
// z out of the face), turned by θ from facing the pattern; the camera on the robot where its
// position puts it, looking where its yaw turns it.
function dockingDraw(g) {
  const svg = $('docking-diagram');
  svg.replaceChildren();
  const num = (v) => (typeof v === 'number' && Number.isFinite(v) ? v : 0);
  const rad = Math.PI / 180;
  const cam = g.camera || {};
  const [cx, cy] = (cam.position_mm || [0, 0, 0]).map(num);
  const camYaw = num((cam.orientation_deg || {}).yaw) * rad;
  const t = g.target || {};
  const [ox, , oz] = (t.offset_mm || [0, 0, 0]).map(num);
  const theta = num(t.yaw_deg) * rad;
  const base = [ox, oz];
  const heading = [-Math.sin(theta), -Math.cos(theta)]; // robot x: facing the pattern when θ = 0
  const left = [-Math.cos(theta), Math.sin(theta)]; // robot y
  const at = (px, py) => [base[0] + px * heading[0] + py * left[0], base[1] + px * heading[1] + py * left[1]];
  const s = Math.max(150, Math.abs(cx) + 40, Math.abs(cy) + 40); // the robot's notional half-size
  const robot = [at(s, s), at(s, -s), at(-s, -s), at(-s, s)];
  const camAt = at(cx, cy);
  const look = (a, r) => at(cx + r * Math.cos(camYaw + a), cy + r * Math.sin(camYaw + a));
  const fov = [camAt, look(0.4, 0.6 * s), look(-0.4, 0.6 * s)];
  const patternHalf = Math.max(40, 0.15 * s);
  const points = [[-patternHalf, -20], [patternHalf, 20], ...robot, ...fov];
  const xs = points.map((p) => p[0]), ys = points.map((p) => p[1]);
  const extent = Math.max(Math.max(...xs) - Math.min(...xs), Math.max(...ys) - Math.min(...ys), 200);
  const margin = 0.12 * extent;
  const x0 = Math.min(...xs) - margin, y0 = Math.min(...ys) - margin;
  const w = Math.max(...xs) - Math.min(...xs) + 2 * margin, h = Math.max(...ys) - Math.min(...ys) + 2 * margin;
  svg.setAttribute('viewBox', `${round1(x0)} ${round1(y0)} ${round1(w)} ${round1(h)}`);
  const font = extent / 22;
  const pts = (list) => list.map((p) => `${round1(p[0])},${round1(p[1])}`).join(' ');
  const text = (p, words, cls) => svgEl('text', { x: round1(p[0]), y: round1(p[1]), 'font-size': round1(font), class: cls || 'dock-label' }, words);
  const arrow = (from, to, cls, label) => {
    const d = [to[0] - from[0], to[1] - from[1]];
    const len = Math.hypot(d[0], d[1]) || 1;
    const u = [d[0] / len, d[1] / len], n = [-u[1], u[0]], k = 0.12 * len;
    const head = [to, [to[0] - k * u[0] + 0.5 * k * n[0], to[1] - k * u[1] + 0.5 * k * n[1]], [to[0] - k * u[0] - 0.5 * k * n[0], to[1] - k * u[1] - 0.5 * k * n[1]]];
    return svgEl('g', { class: cls }, svgEl('line', { x1: round1(from[0]), y1: round1(from[1]), x2: round1(to[0]), y2: round1(to[1]) }),
      svgEl('polygon', { points: pts(head) }), text([to[0] + 0.6 * k * u[0], to[1] + 0.6 * k * u[1] + font / 3], label, 'dock-axis-label'));
  };
  svg.append(svgEl('line', { class: 'dock-pattern', x1: -patternHalf, y1: 0, x2: patternHalf, y2: 0 }));
  svg.append(text([patternHalf + font / 2, font / 3], 'pattern'));
  svg.append(svgEl('polygon', { id: 'docking-robot', class: 'dock-robot', points: pts(robot) }));
  svg.append(svgEl('polygon', { id: 'docking-camera', class: 'dock-camera', points: pts(fov) }));
  svg.append(svgEl('circle', { class: 'dock-camera-centre', cx: round1(camAt[0]), cy: round1(camAt[1]), r: round1(font / 4) }));
  svg.append(text([camAt[0] + font / 2, camAt[1] - font / 2], 'camera'));
  // θ: from facing the pattern squarely (straight up the page) to the docked heading.
  const r = 0.75 * s;
  const from = [base[0], base[1] - r], to = [base[0] + r * heading[0], base[1] + r * heading[1]];
  if (Math.abs(theta) > 1e-6) {
    svg.append(svgEl('path', { class: 'dock-theta', d: `M${round1(from[0])} ${round1(from[1])}A${round1(r)} ${round1(r)} 0 0 ${theta > 0 ? 0 : 1} ${round1(to[0])} ${round1(to[1])}` }));
  }
  svg.append(svgEl('line', { class: 'dock-square', x1: round1(base[0]), y1: round1(base[1]), x2: round1(from[0]), y2: round1(from[1]) }));
  // Its label beyond the arc's middle, on the side it turns to.
  const mid = [-Math.sin(theta / 2), -Math.cos(theta / 2)];
  const labelAt = [base[0] + (r + font) * mid[0] - (theta > 0 ? 3 * font : 0), base[1] + (r + font) * mid[1]];
  svg.append(text(labelAt, `θ ${fixed(theta / rad, 1)}°`, 'dock-axis-label'));
  svg.append(arrow(base, at(0.6 * s, 0), 'dock-axis-x', 'x'));
  svg.append(arrow(base, at(0, 0.6 * s), 'dock-axis-y', 'y'));
  svg.dataset.robot = `${round1(base[0])},${round1(base[1])},${fixed(theta / rad, 1)}`;
}

dockingBuildForm();
dockingDraw({});
$('docking-save').addEventListener('click', async () => {
  const value = dockingRead(true);
  if (!value) return;
  const whose = cameras.list.length > 1 ? ` for ${cameraLabel(calibrationPage.camera)}` : '';
  if (await attempt(() => api('PUT', '/api/settings' + cameraQuery(calibrationPage.camera), { 'docking.geometry': value }), `docking geometry stored${whose} (applied live, from the next frame)`)) loadCalibrations();
});
