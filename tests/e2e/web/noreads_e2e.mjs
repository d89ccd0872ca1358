// The No-reads page (docs/http-api.md "No-read images", web/static/noreads.js) in a real browser:
// `fima serve` on a replay of the simulated camera with its fill light off (dark frames: nothing
// read) and a recordings folder. The filmstrip fills (the first of the run, then one a second,
// not 60), and refreshes itself; a click shows the frame large with its reason; the downloads give
// a PNG of the frame's size and its JSON; the frames are also in the recordings folder.
import { spawnSync } from 'node:child_process';
import fs from 'node:fs';
import path from 'node:path';
import { args, firstStart, launchBrowser, Reader, Steps } from './harness.mjs';

const reader = await Reader.make('noreads');
const steps = new Steps('noreads');
const { expect } = steps;
let browser;

try {
  // Two seconds of the approach with the fill light off, played over and over at 60 fps.
  const replay = path.join(reader.work, 'dark');
  const sim = spawnSync(args.fima, ['simulate', '--out-dir', replay, '--frames', '120', '--light', '0'], { encoding: 'utf8' });
  if (sim.status !== 0) throw new Error(`fima simulate failed: ${sim.stderr}`);
  const records = path.join(reader.work, 'recordings');
  await reader.start(['--camera', replay, '--loop', '--record-dir', records]);
  let page, context;
  ({ browser, context, page } = await launchBrowser());
  await firstStart(page, reader);

  await steps.step('the filmstrip fills with the dark frames, one a second, and refreshes itself', async () => {
    await page.goto(reader.base + '/#noreads');
    await page.waitForSelector('#page-noreads:not([hidden])', { timeout: 5000 });
    await page.waitForFunction(() => document.querySelectorAll('#noreads-strip button').length >= 1, null, { timeout: 10000 });
    const first = await page.$$eval('#noreads-strip button', (b) => b.length);
    // No reload: the page's own refresh brings the next frame of the run.
    await page.waitForFunction((n) => document.querySelectorAll('#noreads-strip button').length > n, first, { timeout: 10000 });
    const strip = await page.$$eval('#noreads-strip button', (buttons) => buttons.map((b) => ({
      id: Number(b.dataset.id), text: b.textContent, loaded: b.querySelector('img').complete && b.querySelector('img').naturalWidth > 0,
    })));
    expect(strip.every((s) => s.text.includes('nothing marker-like')), `a reason is not shown: ${JSON.stringify(strip)}`);
    expect(strip.every((s, i) => i === 0 || s.id < strip[i - 1].id), 'not newest first');
    await page.waitForFunction(() => [...document.querySelectorAll('#noreads-strip img')].every((i) => i.complete && i.naturalWidth > 0), null, { timeout: 5000 });
    // The run rule: a dark replay at 60 fps for some seconds, a handful kept, not hundreds.
    const list = await page.evaluate(async () => (await fetch('/api/noreads')).json());
    const s = list.stats;
    expect(s.failures > 3 * list.frames.length, `kept ${list.frames.length} of ${s.failures} failures: the run rule did not thin them`);
    expect(list.recorded === true, 'the frames are not said to be written to the recordings folder');
    await steps.shot(page, '01-filmstrip');
  });

  await steps.step('a click shows the frame large with its reason and overlay', async () => {
    const id = await page.$eval('#noreads-strip button', (b) => b.dataset.id);
    await page.click(`#noreads-strip button[data-id="${id}"]`);
    await page.waitForFunction((i) => document.body.dataset.noreadsShown === i, id, { timeout: 5000 });
    expect(await page.isVisible('#noreads-view'), 'the large view is hidden');
    const size = await page.$eval('#noreads-canvas', (c) => [c.width, c.height]);
    expect(size[0] === 960 && size[1] === 540, `the canvas is ${size}, not the 1280x720 frame at 960 wide`);
    const reason = await page.textContent('#noreads-reason');
    expect(reason.includes('nothing marker-like'), `the reason shown: ${reason}`);
    expect(await page.$eval(`#noreads-strip button[data-id="${id}"]`, (b) => b.classList.contains('current')), 'the thumbnail clicked is not marked');
    // The reason's band is drawn over the image: the top-left pixels are the overlay's, not the frame's.
    const band = await page.$eval('#noreads-canvas', (c) => Array.from(c.getContext('2d').getImageData(0, 0, c.width, 22).data).some((v, i) => i % 4 !== 3 && v > 200));
    expect(band, 'no reason drawn on the image');
    await steps.shot(page, '02-large');
  });

  await steps.step('the downloads give the PNG of the frame and its JSON', async () => {
    const [png] = await Promise.all([page.waitForEvent('download', { timeout: 5000 }), page.click('#noreads-download-png')]);
    const bytes = fs.readFileSync(await png.path());
    expect(bytes.subarray(1, 4).toString() === 'PNG', 'the download is not a PNG');
    expect(bytes.readUInt32BE(16) === 1280 && bytes.readUInt32BE(20) === 720, `the PNG is ${bytes.readUInt32BE(16)}x${bytes.readUInt32BE(20)}`);
    expect(png.suggestedFilename().endsWith('.png'), `named ${png.suggestedFilename()}`);
    const [overlay] = await Promise.all([page.waitForEvent('download', { timeout: 5000 }), page.click('#noreads-download-overlay')]);
    const drawn = fs.readFileSync(await overlay.path());
    expect(drawn[25] === 2, 'the PNG with the overlay is not in colour'); // IHDR colour type 2: RGB
    const [json] = await Promise.all([page.waitForEvent('download', { timeout: 5000 }), page.click('#noreads-download-json')]);
    const meta = JSON.parse(fs.readFileSync(await json.path(), 'utf8'));
    expect(meta.reason === 'no_marker' && meta.state === 'no_read', `the JSON says ${meta.reason}, ${meta.state}`);
  });

  await steps.step('the frames kept are in the recordings folder, as many as listed', async () => {
    const list = await page.evaluate(async () => (await fetch('/api/noreads')).json());
    const folder = path.join(records, 'no-reads');
    const pngs = fs.readdirSync(folder).filter((f) => f.endsWith('.png'));
    // The buffer may take one more frame between the two looks: the folder holds what it holds.
    expect(Math.abs(pngs.length - list.frames.length) <= 1, `${pngs.length} PNGs for ${list.frames.length} frames`);
    const oldest = `${String(list.frames[list.frames.length - 1].id).padStart(8, '0')}.json`;
    expect(fs.existsSync(path.join(folder, oldest)), `${oldest} is not in the folder`);
  });
  void context;
} catch (e) {
  steps.failed('the reader or the browser', e);
}
await steps.finish([browser], [reader]);
