// The web UI's Camera and light page (#camera) and its All settings table: an input per setting
// from the settings schema.
// A classic script: it shares app.js's globals (index.html loads app.js first, main.js last).
'use strict';

// The camera page's form: the settings of these groups that apply live (the schema says which).
const CAMERA_GROUPS = ['camera', 'light', 'web'];
const inputId = (key) => 'set-' + key.replace(/\./g, '-');

// The camera the Camera and light page shows (the shared choice): its settings, its state.
const settingsPage = { camera: 1, stateTimer: 0 };

async function loadCameraState() {
  const k = settingsPage.camera;
  const v = cameraStatus((await api('GET', '/api/status')).service, k);
  if (k !== settingsPage.camera) return; // another camera chosen meanwhile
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
  const k = settingsPage.camera;
  const q = cameraQuery(k);
  attempt(loadCameraState);
  const { settings } = await api('GET', '/api/settings' + q);
  if (k !== settingsPage.camera) return; // another camera chosen meanwhile: its answer is drawn
  // Camera 2's page lists its own keys; the reader's (the same for every camera) are camera 1's.
  const several = cameras.list.length > 1;
  $('settings-camera-note').textContent = !several ? ''
    : (k === 1 ? `${cameraLabel(1)}'s values, and the reader's (the same for every camera)`
      : `${cameraLabel(k)}'s own values: its format, exposure, gain, light and docking geometry; the reader's settings are on camera 1's page`);
  $('settings-heading').textContent = several && k > 1 ? `All settings of ${cameraLabel(k)}` : 'All settings';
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
    const r = await attempt(() => api('PUT', '/api/settings' + q, change), (res) => {
      const labelOf = (key) => (settings.find((x) => x.key === key) || { label: key }).label;
      const liveKeys = Object.entries(res.applies).filter(([, a]) => a === 'live').map(([key]) => labelOf(key));
      const later = Object.entries(res.applies).filter(([, a]) => a !== 'live').map(([key]) => labelOf(key));
      const whose = several ? ` for ${cameraLabel(k)}` : '';
      return `Stored${whose}. ${liveKeys.length ? 'Applied now: ' + liveKeys.join(', ') + '. ' : ''}${later.length ? 'At the next start: ' + later.join(', ') + '.' : ''}${res.note ? ' Note: ' + res.note + '.' : ''}`;
    });
    if (r) { warnStored(r); loadSettings(); }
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
      const r = await attempt(() => api('PUT', '/api/settings' + q, { [s.key]: value }), `${s.label} stored`);
      if (r) { warnStored(r); loadSettings(); }
    } }, 'Store');
    const reset = el('button', { type: 'button', 'data-admin': '', onclick: async () => {
      if (await attempt(() => api('DELETE', '/api/settings/' + encodeURIComponent(s.key) + q), `${s.label} back to its default`)) { showSettingsBanner(); loadSettings(); }
    } }, 'Default');
    // With several cameras, which values are each camera's own (docs/store.md "Several cameras").
    const whose = several && k === 1 ? (s.per_camera ? ' (camera 1\'s own; each camera has its own)' : ' (the reader\'s, every camera\'s)') : '';
    body.append(el('tr', { 'data-key': s.key },
      el('td', {}, el('strong', {}, s.label), el('br'), el('span', { class: 'hint' }, s.description + whose), el('br'), el('code', { class: 'hint' }, s.key)),
      el('td', {}, input, s.unit ? ` ${s.unit}` : '', ...effectiveNote(s)),
      el('td', {}, s.rule + (s.is_default ? '' : ` (default ${formatSetting(s, s.default)})`) +
        (s.problem ? ` (stored value refused: ${s.problem})` : '')),
      el('td', {}, s.applies === 'live' ? 'at once' : 'at the next start'),
      el('td', {}, save, ' ', reset)));
  }
}
loaders.camera = async () => {
  settingsPage.camera = storedCamera();
  const k = await showCameraSelector('camera');
  if (k === null) return;
  settingsPage.camera = k;
  attempt(loadSettings);
  // The camera's state (its format, frame size, pose) follows the reader: a setting applied live
  // or a calibration activated shows without a reload. A failed poll is left to the next one.
  clearInterval(settingsPage.stateTimer);
  if (current === 'camera') settingsPage.stateTimer = setInterval(() => { loadCameraState().catch(() => {}); }, 2000);
};
leavers.camera = () => clearInterval(settingsPage.stateTimer);
onCameraSelected('camera', (k) => {
  settingsPage.camera = k;
  clearMessage();
  attempt(loadSettings);
});

// Where the service runs another value than the stored one: that value and why (a command-line
// option, a restart it waits for: GET /api/settings's `effective`).
function effectiveNote(s) {
  if (!('effective' in s)) return [];
  return [el('div', { class: 'effective', 'data-effective': s.key }, `in effect: ${formatSetting(s, s.effective)} (${s.effective_why})`)];
}

// A PUT's answer: its warnings (a change that costs poses) follow the success message, which then
// stays as an error would; the banner shows what now waits for a restart.
function warnStored(res) {
  showSettingsBanner();
  // A camera change's read rate is compared ~10 s after it (GET /api/read-rate): shown then, not at the next poll.
  if (Object.keys(res.applies || {}).some((k) => k.startsWith('camera.'))) setTimeout(showSettingsBanner, 11500);
  if (res.warnings && res.warnings.length) say(`${$('message').textContent} Warning: ${res.warnings.join('; ')}.`, true);
}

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
  if (s.secret) { // a credential: the API never sends it; type a new one to replace it
    const input = el('input', { type: 'password', id, size: '28', autocomplete: 'new-password',
      placeholder: s.is_set ? 'set (type a new one to replace it)' : 'not set' });
    return { input, read: () => {
      if (input.value === '' && s.is_set) throw new Error('type the new value ("Default" clears it)');
      return input.value;
    } };
  }
  const input = el('input', { id, size: '28', value: s.value });
  return { input, read: () => input.value };
}
