// The web UI's Backup page (#backup, admin only): export and restore.
// A classic script: it shares app.js's globals (index.html loads app.js first, main.js last).
'use strict';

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
