// The Calibration page as a plant engineer uses it (issue 25, docs/calibration.md "The page"), in
// a real browser against `fima serve` on the simulated camera: the wizard on simulated board views
// (fima_board_views, --board-views) shows each view's thumbnail in the order the views were taken,
// draws the coverage map (the grid from the computation, a dot per corner) and reads its verdict;
// "Store" keeps a calibration without making it the active one, "Store and activate" does; the
// docking geometry's form stores what GET /api/settings then returns, its diagram follows the
// values, an out-of-range value is refused, and a viewer reads the form without editing it.
import { spawnSync } from 'node:child_process';
import fs from 'node:fs';
import path from 'node:path';
import { args, firstStart, launchBrowser, Reader, Steps } from './harness.mjs';

const reader = await Reader.make('calibration');
const steps = new Steps('calibration');
const { step, expect } = { step: (n, b) => steps.step(n, b), expect: (c, m) => steps.expect(c, m) };
const VIEWS = 12;
// page.waitForFunction, its failure naming what was awaited.
async function until(page, what, fn, arg, timeout = 5000) {
  try { await page.waitForFunction(fn, arg, { timeout }); } catch (e) { throw new Error(`waiting for ${what}: ${e.message.split('\n')[0]}`); }
}
// JSON with every object's keys sorted: two values compared whatever order their keys came in.
const canonical = (v) => JSON.stringify(v, (k, x) => (x && typeof x === 'object' && !Array.isArray(x) ? Object.fromEntries(Object.entries(x).sort()) : x));
let browser;
try {
  await reader.start();
  let page;
  ({ browser, page } = await launchBrowser());
  await firstStart(page, reader);
  const api = (method, url, body) => page.evaluate(async ([m, u, b]) => {
    const r = await fetch(u, { method: m, headers: { 'Content-Type': 'application/json', 'X-CSRF-Token': session.csrf }, body: b === undefined ? undefined : JSON.stringify(b) });
    return { status: r.status, body: await r.json() };
  }, [method, url, body]);

  let files = [];
  await step('uploaded views are listed in the order taken, each with its thumbnail, and their corners are on the coverage map', async () => {
    const dir = path.join(reader.work, 'views');
    fs.mkdirSync(dir);
    const made = spawnSync(args['board-views'], [dir, String(VIEWS)], { encoding: 'utf8' });
    expect(made.status === 0, `fima_board_views: ${made.stderr}`);
    files = made.stdout.trim().split('\n');
    await page.goto(reader.base + '/#calibration');
    await page.waitForFunction(() => document.getElementById('wizard-board').value.startsWith('charuco:'), null, { timeout: 5000 });
    await page.click('#wizard-start');
    // Reversed: the page must list them as uploaded, not by name.
    const order = [...files].reverse();
    await page.setInputFiles('#wizard-upload', order);
    await page.waitForFunction((n) => document.querySelectorAll('#wizard-views tbody tr').length === n, VIEWS, { timeout: 40000 });
    const sources = await page.$$eval('#wizard-views tbody tr td:nth-child(2)', (tds) => tds.map((t) => t.textContent));
    expect(JSON.stringify(sources) === JSON.stringify(order.map((f) => path.basename(f))), `views listed as ${sources}`);
    // Every thumbnail loaded: a JPEG within 240 px, of the views' 16:9.
    await page.waitForFunction(() => [...document.querySelectorAll('#wizard-views img.thumb')].every((i) => i.complete && i.naturalWidth > 0), null, { timeout: 10000 });
    const sizes = await page.$$eval('#wizard-views img.thumb', (imgs) => imgs.map((i) => [i.naturalWidth, i.naturalHeight]));
    expect(sizes.length === VIEWS && sizes.every(([w, h]) => w === 240 && h === 135), `thumbnails ${JSON.stringify(sizes)}`);
    // The corners drawn in green on the thumbnail: read back from its pixels.
    const green = await page.evaluate(() => {
      const img = document.querySelector('#wizard-views img.thumb');
      const c = document.createElement('canvas');
      c.width = img.naturalWidth; c.height = img.naturalHeight;
      const g = c.getContext('2d');
      g.drawImage(img, 0, 0);
      const d = g.getImageData(0, 0, c.width, c.height).data;
      let n = 0;
      for (let i = 0; i < d.length; i += 4) if (d[i + 1] > 150 && d[i] < 90 && d[i + 2] < 90) ++n;
      return n;
    });
    expect(green > 40, `only ${green} green pixels on the first thumbnail`);
    const state = (await api('GET', '/api/calibration/wizard')).body;
    const corners = state.views.reduce((a, v) => a + v.points.length, 0);
    const dots = await page.$eval('#wizard-coverage-map', (s) => Number(s.dataset.dots));
    expect(dots === corners && dots > VIEWS * 8, `the map shows ${dots} dots, the views have ${corners} corners`);
    expect(await page.$$eval('#wizard-coverage-map rect.cov-cell', (r) => r.length) === 0, 'a coverage grid before any computation');
  });

  await step('a computation draws the coverage grid and reads a plain verdict', async () => {
    await page.click('#wizard-compute');
    await page.waitForSelector('#wizard-verdict', { timeout: 30000 });
    const state = (await api('GET', '/api/calibration/wizard')).body;
    const r = state.result;
    const verdict = await page.textContent('#wizard-verdict');
    const m = /^(good|usable|not good enough): RMS ([0-9.]+) px, coverage ([0-9]+)%/.exec(verdict);
    expect(m, `verdict '${verdict}'`);
    expect(m[1] === r.verdict.grade && Number(m[2]) === Number(r.rms_px.toFixed(2)) &&
      Number(m[3]) === Math.round(100 * r.coverage.fraction), `verdict '${verdict}' for ${JSON.stringify(r.verdict)}, RMS ${r.rms_px}`);
    expect(m[1] !== 'not good enough', `${VIEWS} simulated views: '${verdict}'`);
    const cls = await page.getAttribute('#wizard-verdict', 'class');
    expect(cls.includes(`verdict-${m[1].replace(/ /g, '-')}`), `verdict class '${cls}'`);
    const cells = await page.$$eval('#wizard-coverage-map rect.cov-cell', (rs) => rs.map((x) => x.classList.contains('cov-reached')));
    const want = r.coverage.corners_per_cell.flat();
    expect(cells.length === r.coverage.columns * r.coverage.rows, `${cells.length} cells drawn`);
    expect(cells.every((reached, i) => reached === (want[i] > 0)), 'the cells drawn differ from the coverage grid');
    // Drawn on the page: the shaded cells have the reached colour, the empty ones another.
    const fills = await page.$$eval('#wizard-coverage-map rect.cov-cell', (rs) => [...new Set(rs.map((x) => getComputedStyle(x).fill))]);
    expect(fills.length === (want.some((n) => n === 0) ? 2 : 1), `cell fills ${fills}`);
    await steps.shot(page, 'wizard');
  });

  await step('"Store" keeps the calibration without activating it; "Store and activate" activates', async () => {
    await page.fill('#wizard-name', 'first');
    await page.click('#wizard-accept');
    await page.waitForFunction(() => [...document.querySelectorAll('#calibrations tbody tr')].some((tr) => tr.cells[0].textContent === 'first' && tr.cells[4].textContent === 'active'), null, { timeout: 5000 });
    await page.fill('#wizard-name', 'spare');
    await page.click('#wizard-store');
    await page.waitForFunction(() => [...document.querySelectorAll('#calibrations tbody tr')].some((tr) => tr.cells[0].textContent === 'spare'), null, { timeout: 5000 });
    const list = (await api('GET', '/api/calibrations')).body.calibrations;
    const active = list.filter((c) => c.active).map((c) => c.name);
    expect(JSON.stringify(active) === '["first"]' && list.some((c) => c.name === 'spare' && !c.active), `calibrations ${JSON.stringify(list)}`);
    const message = await page.textContent('#message');
    expect(message.includes('not active'), `message '${message}'`);
  });

  await step('the docking geometry form stores what GET returns, and its diagram follows the values', async () => {
    await page.waitForSelector('#dock-target-z', { timeout: 5000 });
    // The message bar takes room at the top of the page while it shows and gives it back when it
    // hides (4 s after the step before's message): a click while it hides lands beside the button.
    // Cleared now, as leaving the page would, so that the page stays where it is.
    await page.evaluate(() => clearMessage());
    await until(page, 'the message bar to hide', () => document.getElementById('message').hidden, null);
    const before = await page.$eval('#docking-robot', (p) => p.getAttribute('points'));
    const camBefore = await page.$eval('#docking-camera', (p) => p.getAttribute('points'));
    await page.fill('#dock-cam-x', '220');
    await page.fill('#dock-cam-z', '310');
    await page.fill('#dock-cam-pitch', '5');
    await page.fill('#dock-cam-yaw', '10');
    await page.fill('#dock-target-y', '-300');
    await page.fill('#dock-target-z', '650');
    await page.fill('#dock-target-yaw', '15');
    await until(page, 'the diagram to follow the form', () => document.getElementById('docking-diagram').dataset.robot === '0,650,15.0', null, 5000);
    const after = await page.$eval('#docking-robot', (p) => p.getAttribute('points'));
    const camAfter = await page.$eval('#docking-camera', (p) => p.getAttribute('points'));
    expect(after !== before && camAfter !== camBefore, 'the diagram did not change');
    expect(await page.$('#docking-diagram path.dock-theta') !== null, 'no θ arc for a heading of 15°');
    await page.click('#docking-save');
    await until(page, "the docking geometry's message", () => { const m = document.getElementById('message'); return !m.hidden && (m.textContent.includes('docking geometry') || m.className === 'error'); }, null, 5000);
    const said = await page.textContent('#message');
    expect(said.includes('docking geometry stored'), `storing the docking geometry: '${said}'`);
    await steps.shot(page, 'docking'); // after the click: a full-page shot resizes the page for a moment
    const stored = (await api('GET', '/api/settings')).body.settings.find((s) => s.key === 'docking.geometry').value;
    const want = { camera: { position_mm: [220, 0, 310], orientation_deg: { roll: 0, pitch: 5, yaw: 10 } }, target: { offset_mm: [0, -300, 650], yaw_deg: 15 } };
    expect(canonical(stored) === canonical(want), `stored ${JSON.stringify(stored)}`);
    // Read back into the form after a reload.
    await page.reload();
    await until(page, 'the stored values in the form after a reload', () => document.getElementById('dock-target-z').value === '650' && document.getElementById('dock-cam-yaw').value === '10', null, 5000);
    // Out of its range: refused by name, nothing stored.
    await page.fill('#dock-cam-pitch', '120');
    await page.click('#docking-save');
    await until(page, 'the refusal of a pitch of 120°', () => document.getElementById('message').textContent.includes('pitch') && document.getElementById('message').className === 'error', null, 5000);
    const still = (await api('GET', '/api/settings')).body.settings.find((s) => s.key === 'docking.geometry').value;
    expect(still.camera.orientation_deg.pitch === 5, `a pitch of 120° was stored: ${JSON.stringify(still)}`);
  });

  await step('a viewer reads the form and the thumbnails but stores nothing', async () => {
    const added = await api('POST', '/api/users', { user: 'operator', password: 'viewer-pass-1', role: 'viewer' });
    expect(added.status === 201, `adding a viewer: ${JSON.stringify(added)}`);
    const v = await browser.newPage({ viewport: { width: 1280, height: 900 } });
    await v.goto(reader.base + '/#calibration');
    await v.waitForSelector('#page-login:not([hidden])', { timeout: 5000 });
    await v.fill('#login-user', 'operator');
    await v.fill('#login-password', 'viewer-pass-1');
    await v.click('#login-submit');
    await until(v, "the stored geometry in the viewer's form", () => document.getElementById('dock-target-z').value === '650', null, 5000);
    const editable = await v.$$eval('#docking-form input', (is) => is.filter((i) => !i.readOnly).map((i) => i.id));
    expect(editable.length === 0, `the viewer can edit ${editable}`);
    for (const id of ['#wizard-store', '#wizard-accept', '#docking-save']) expect(!(await v.isVisible(id)), `the viewer sees ${id}`);
    await until(v, "the viewer's thumbnails", (n) => [...document.querySelectorAll('#wizard-views img.thumb')].filter((i) => i.complete && i.naturalWidth > 0).length === n, VIEWS, 10000);
    await v.close();
  });
} catch (e) {
  steps.failed('setup', e);
}
await steps.finish([browser], [reader]);
