// The web UI's Logs and counters page (#logs): the event log, the read counters, each camera's
// status.
// A classic script: it shares app.js's globals (index.html loads app.js first, main.js last).
'use strict';

// A datetime-local field's value (the browser's own time zone) as UTC ms, or null when empty.
function localTimeMs(id) {
  const v = $(id).value;
  if (!v) return null;
  const ms = new Date(v).getTime();
  if (Number.isNaN(ms)) throw new Error(`${id === 'log-from' ? 'From' : 'To'}: not a date and time`);
  return ms;
}

// The filters (level, text, range) of every page and of the downloads. The range's end is
// inclusive to its second: "to 12:00:00" keeps the events of 12:00:00.999.
function logQuery() {
  const q = new URLSearchParams({ level: $('log-level').value });
  if ($('log-search').value) q.set('q', $('log-search').value);
  const from = localTimeMs('log-from');
  let to = localTimeMs('log-to');
  if (to !== null && to % 1000 === 0) to += 999;
  if (from !== null && to !== null && from > to) throw new Error('From is after To: the range is empty');
  if (from !== null) q.set('from_ms', String(from));
  if (to !== null) q.set('to_ms', String(to));
  return q;
}

// Where the log is read: the newest page (no cursor; the one auto-refresh reads), or the page
// older than `before` or newer than `after` (keyset cursors from the answers: a page stays the
// same while new events arrive). `older`/`newer` are the last answer's cursors.
const logPage = { before: null, after: null, older: null, newer: null, first: 1 };

let logRequests = 0;
async function loadLogs() {
  const mine = ++logRequests; // a slower, older answer must not overwrite a newer one
  const q = logQuery();
  $('log-csv').href = `/api/events/export?format=csv&${q.toString()}`;
  $('log-jsonl').href = `/api/events/export?format=jsonl&${q.toString()}`;
  const size = Number($('log-page-size').value);
  q.set('limit', String(size));
  if (logPage.before) q.set('before', logPage.before);
  if (logPage.after) q.set('after', logPage.after);
  const r = await api('GET', '/api/events?' + q.toString());
  if (mine !== logRequests) return;
  if (logPage.after && !r.newer) {
    // Back at the newest events: the first page again (full, and auto-refreshed).
    logPage.after = null;
    logPage.first = 1;
    return loadLogs();
  }
  const events = r.events;
  logPage.older = r.older;
  logPage.newer = r.newer;
  const onFirst = !logPage.before && !logPage.after;
  if (onFirst) logPage.first = 1;
  $('log-newest').disabled = onFirst;
  $('log-newer').disabled = onFirst || !r.newer;
  $('log-older').disabled = !r.older;
  const last = logPage.first + events.length - 1;
  $('log-position').textContent = events.length
    ? `events ${logPage.first}-${last} of ${r.total}${onFirst ? '' : ' (not refreshed: not the newest page)'}`
    : `no events of ${r.total}`;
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
  const cameras = Array.isArray(v.cameras) ? v.cameras : [];
  const several = cameras.length > 1;
  const rows = [['Reads (stored)', reads], ['No-reads (stored)', noReads], ['Read rate', rate], ['Valid poses', c.valid_poses || 0],
    ['Frames', c.frames || 0], ['Dropped frames', c.dropped_frames || 0]];
  // One camera: its figures here, as they always were; several: a row each in the table below.
  if (!several) {
    rows.push(['Since start: reads / no-reads', `${v.reads ?? '-'} / ${v.no_reads ?? '-'}`],
      ['Reader fps', fixed(v.fps, 1)], ['Latency p50 / p99', `${fixed(v.latency_ms_p50, 1)} / ${fixed(v.latency_ms_p99, 1)} ms`],
      ['Camera', `${v.camera_state ?? '-'}${v.camera_problem ? ': ' + v.camera_problem : ''}`],
      ['Since start: frames skipped (corrupt)', `${v.skipped_frames ?? '-'}${v.last_skipped ? ', the last: ' + v.last_skipped.what : ''}`]);
  }
  rows.push(...mqttRows(v.mqtt));
  const cb = $('counters').tBodies[0];
  cb.replaceChildren();
  for (const [k, val] of rows) cb.append(el('tr', {}, el('th', {}, k), el('td', { class: 'num' }, val)));
  showFleetRegistry(s.fleet_registry || v.fleet_registry);
  showCamerasStatus(several ? cameras : []);
}

// The MQTT publisher (docs/fleet.md "MQTT"): its connection, what it sent and lost; one row while off.
function mqttRows(m) {
  if (!m || m.state === 'off') return [['MQTT', m && m.last_error ? `off: ${m.last_error}` : 'off']];
  const d = m.dropped || {};
  return [['MQTT', `${m.state}, ${m.mode} to ${m.broker}${m.tls ? ' (TLS)' : ''}, node ${m.node_id}`],
    ['MQTT: messages sent / dropped (queue full, broker away)', `${m.messages_sent} / ${d.queue_full ?? 0}, ${d.disconnected ?? 0}`],
    ['MQTT: reconnects / births', `${m.reconnects} / ${m.births}`],
    ...(m.last_error ? [['MQTT: last error', m.last_error]] : [])];
}

// The fleet's registry (docs/fleet.md "Fleet registry"), when the reader takes it from one: the
// version it holds, where from, since when, its stations and the last document's problem.
function showFleetRegistry(f) {
  $('fleet-registry-box').hidden = !f;
  const body = $('fleet-registry').tBodies[0];
  body.replaceChildren();
  if (!f) return;
  const d = f.documents || {};
  const when = (t) => (t ? `${new Date(t).toLocaleString(undefined, { hour12: false })}` : '-');
  const rows = [['Version', f.version ?? 'none applied yet'], ['Source', f.source ?? '-'],
    ['Applied at', f.applied_at ? when(f.applied_at) : '-'], ['Stations', f.markers ?? '-'],
    ['Documents: received / applied / unchanged / refused', `${d.received ?? 0} / ${d.applied ?? 0} / ${d.unchanged ?? 0} / ${d.refused ?? 0}`],
    ['Last error', f.last_error ? `${f.last_error} (${when(f.last_error_at)})` : 'none']];
  if (f.applied_from) rows.splice(2, 0, ['Applied from', f.applied_from]);
  for (const [k, val] of rows) {
    body.append(el('tr', { class: k === 'Last error' && f.last_error ? 'level-warning' : '' }, el('th', {}, k), el('td', {}, String(val))));
  }
}

// What is wrong with a camera, each in words: the camera lost, no pose, a degraded image, the light.
function cameraProblems(c) {
  const out = [];
  if (c.camera_problem) out.push(`camera: ${c.camera_problem}`);
  if (c.pose_problem) out.push(`pose: ${c.pose_problem}`);
  if (c.image_problem) out.push(`image: ${c.image_problem}`);
  if (c.light && c.light.problem) out.push(`light: ${c.light.problem}`);
  return out;
}

// One row per camera (shown with more than one): its rates, counts, state and problems.
function showCamerasStatus(cameras) {
  $('cameras-status-box').hidden = cameras.length === 0;
  const body = $('cameras-status').tBodies[0];
  body.replaceChildren();
  for (const k of cameras) {
    const problems = cameraProblems(k);
    const state = `${k.camera_state ?? '-'}${k.fault ? ', fault' : (k.ready ? ', ready' : '')}`;
    body.append(el('tr', { 'data-camera': String(k.number), class: k.fault || problems.length ? 'fault' : '' },
      el('td', {}, `${k.number}: ${k.name}`), el('td', {}, k.camera ?? '-'), el('td', {}, state),
      el('td', { class: 'num' }, fixed(k.fps, 1)), el('td', { class: 'num' }, `${fixed(k.latency_ms_p50, 1)} / ${fixed(k.latency_ms_p99, 1)} ms`),
      el('td', { class: 'num' }, `${k.reads ?? '-'} / ${k.no_reads ?? '-'}`), el('td', { class: 'num' }, k.dropped_frames ?? '-'),
      el('td', { class: 'num', title: k.last_skipped ? `the last: ${k.last_skipped.what}` : '' }, k.skipped_frames ?? '-'),
      el('td', { class: 'problems' }, ...(problems.length ? problems.map((p) => el('div', {}, p)) : ['none']))));
  }
}
// A new filter, range or page size: the newest page of what it selects.
function logsFromTop() {
  logPage.before = null;
  logPage.after = null;
  logPage.first = 1;
  return attempt(loadLogs);
}
$('log-level').addEventListener('change', logsFromTop);
$('log-search').addEventListener('input', () => { clearTimeout(loadLogs.timer); loadLogs.timer = setTimeout(logsFromTop, 250); });
for (const id of ['log-from', 'log-to', 'log-page-size']) $(id).addEventListener('change', logsFromTop);
$('log-refresh').addEventListener('click', () => attempt(loadLogs));
$('log-newest').addEventListener('click', logsFromTop);
$('log-older').addEventListener('click', () => {
  if (!logPage.older) return;
  logPage.first += $('log-table').tBodies[0].rows.length;
  logPage.before = logPage.older;
  logPage.after = null;
  attempt(loadLogs);
});
$('log-newer').addEventListener('click', () => {
  if (!logPage.newer) return;
  // Back to the first page: the newest events, with those logged since it was read (a cursor
  // would give the page as it was, "1-50" then no longer the newest).
  if (logPage.first - Number($('log-page-size').value) <= 1) return logsFromTop();
  logPage.first = logPage.first - Number($('log-page-size').value);
  logPage.after = logPage.newer;
  logPage.before = null;
  attempt(loadLogs);
});
loaders.logs = () => { attempt(loadLogs); logAutoRefresh(); };
// With "auto-refresh" ticked, the page reads the log again every 5 s while it is shown.
function logAutoRefresh() {
  clearInterval(logAutoRefresh.timer);
  if (!$('log-auto').checked) return;
  // Only the newest page: an older one stays as it is while read (its cursor keeps it anyway).
  logAutoRefresh.timer = setInterval(() => {
    if (current !== 'logs') return clearInterval(logAutoRefresh.timer);
    if (!logPage.before && !logPage.after) attempt(loadLogs);
  }, 5000);
}
$('log-auto').addEventListener('change', logAutoRefresh);
