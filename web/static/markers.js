// The web UI's Markers page (#markers): preview, downloads, the registry (each station's files,
// print view and edit).
// A classic script: it shares app.js's globals (index.html loads app.js first, main.js last).
'use strict';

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

// A registered station's file at the reader's pattern size (the size the pose assumes): every
// station's marker is printed at it, so the registry offers no other.
function stationFileUrl(payload, sizeMm, format) {
  const p = encodeURIComponent(payload);
  return `/api/generate/marker?payload=${p}&size_mm=${sizeMm}&format=${format}${format === 'png' ? '&dpi=600' : ''}`;
}

function stationFiles(m, sizeMm) {
  const link = (format, text) => el('a', { href: stationFileUrl(m.payload, sizeMm, format), download: '', 'data-format': format }, text);
  const print = el('a', { href: `/print.html?payload=${encodeURIComponent(m.payload)}`, target: '_blank', rel: 'noopener', 'data-format': 'print' }, 'Print');
  return el('td', { class: 'marker-files' }, link('svg', 'SVG'), ' · ', link('pdf', 'PDF'), ' · ', link('png', 'PNG'), ' · ', print);
}

// Name and note of one station edited in its row; the payload stays (it is the station).
function editStation(row, m) {
  const name = el('input', { value: m.name, maxlength: '200', 'aria-label': `name of ${m.payload}`, class: 'marker-edit-name' });
  const note = el('input', { value: m.note, maxlength: '2000', 'aria-label': `note of ${m.payload}`, class: 'marker-edit-note' });
  const save = el('button', { type: 'button', class: 'marker-save', onclick: async () => {
    const done = await attempt(() => api('PUT', '/api/markers/' + encodeURIComponent(m.payload), { name: name.value, note: note.value }), `${m.payload} changed`);
    if (done) loadMarkers();
  } }, 'Save');
  const cancel = el('button', { type: 'button', onclick: () => attempt(loadMarkers) }, 'Cancel');
  row.cells[1].replaceChildren(name);
  row.cells[2].replaceChildren(note);
  row.cells[5].replaceChildren(save, ' ', cancel);
  name.focus();
}

async function loadMarkers() {
  const r = await api('GET', '/api/markers');
  const body = $('marker-table').tBodies[0];
  body.replaceChildren();
  for (const m of r.markers) {
    const row = el('tr', { 'data-payload': m.payload }, el('td', {}, m.payload), el('td', {}, m.name), el('td', {}, m.note),
      el('td', {}, m.ids ? m.ids.join(' / ') : ''), stationFiles(m, r.size_mm));
    row.append(el('td', { 'data-admin': '' },
      el('button', { type: 'button', class: 'marker-edit', onclick: () => editStation(row, m) }, 'Edit'), ' ',
      el('button', { type: 'button', class: 'marker-delete', onclick: async () => {
        if (!window.confirm(`Delete the station ${m.payload}${m.name ? ' (' + m.name + ')' : ''}?`)) return;
        if (await attempt(() => api('DELETE', '/api/markers/' + encodeURIComponent(m.payload)), `${m.payload} removed`)) loadMarkers();
      } }, 'Delete')));
    body.append(row);
  }
  // Managed by the fleet (fleet.registry_topic): the line says whose list it is, and the edit
  // controls (add, edit, delete, import) are hidden as a viewer's are.
  document.body.classList.toggle('fleet-managed', !!r.fleet);
  $('marker-fleet').hidden = !r.fleet;
  $('marker-fleet').textContent = r.fleet ? `${r.fleet.message.charAt(0).toUpperCase()}${r.fleet.message.slice(1)}.` : '';
  $('marker-size-hint').textContent = `The stations' files and print views are at the pattern size the pose assumes: ${r.size_mm} mm (the setting "Pattern size").`;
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
