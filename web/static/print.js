// The print view of one registered station (/print.html?payload=P, opened by the Markers page's
// "Print"): the marker at the reader's pattern size, its payload, station name and size under it.
// Its own page (not a part of index.html) so that the printout holds the marker and nothing else.
'use strict';

function printProblem(text) {
  const p = document.getElementById('print-problem');
  p.textContent = text;
  p.hidden = false;
}

async function showStation() {
  const payload = new URLSearchParams(location.search).get('payload');
  if (!payload) return printProblem('No station given: open the print view from the Markers page.');
  const res = await fetch('/api/markers', { credentials: 'same-origin' });
  if (res.status === 401) return printProblem('Not logged in: log in to the reader, then open the print view again.');
  if (!res.ok) return printProblem(`The reader refused the registry (${res.status}).`);
  const registry = await res.json();
  const station = registry.markers.find((m) => m.payload === payload);
  if (!station) return printProblem(`${payload} is not in the registry (deleted meanwhile?): only a registered station is printed here.`);
  const size = registry.size_mm;
  const img = document.getElementById('print-marker');
  img.addEventListener('load', () => {
    document.getElementById('print-sheet').hidden = false;
    document.body.dataset.ready = 'true';
  });
  img.addEventListener('error', () => printProblem('The reader could not make this marker: see the Markers page.'));
  img.src = `/api/generate/marker?payload=${encodeURIComponent(payload)}&size_mm=${size}&format=svg`;
  document.getElementById('print-payload').textContent = payload;
  document.getElementById('print-name').textContent = station.name || '(no name)';
  document.getElementById('print-size').textContent = `${size} mm`;
  document.title = `${payload}${station.name ? ' - ' + station.name : ''}: FiMa-Reader marker`;
}

document.getElementById('print-now').addEventListener('click', () => window.print());
showStation().catch((e) => printProblem(e.message));
