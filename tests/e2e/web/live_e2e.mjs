// The live view a plant engineer watches (docs/http-api.md "Live view", web/static/live.js), in a
// real browser against `fima serve` on the simulated camera (1280x720): the page's weight and load
// time (printed), frames at full size with their cost shown, a zoomed region sent at native
// pixels, full screen, the overlay's labels not overlapping (checked from the page, and the label
// placer on a crowded case), the docking plots with points, their CSV downloaded with rows, pause
// stopping the plots, the reads of the last minute; a bad size refused before the upgrade.
import fs from 'node:fs';
import { firstStart, launchBrowser, Reader, Steps } from './harness.mjs';

const reader = await Reader.make('live');
const steps = new Steps('live');
const { expect } = steps;
let browser;

// Whether any two of `rects` ({x, y, w, h}) overlap.
const anyOverlap = (rects) => rects.some((a, i) => rects.some((b, j) => j > i &&
  a.x < b.x + b.w && b.x < a.x + a.w && a.y < b.y + b.h && b.y < a.y + a.h));

try {
  await reader.start(['--camera', 'sim']);
  let page;
  ({ browser, page } = await launchBrowser());
  await firstStart(page, reader);

  await steps.step('the live page\'s weight and load time, measured', async () => {
    // A fresh load of the page (the session's cookie kept, the browser's cache off), its
    // resources' transferred bytes summed.
    await page.goto(reader.base + '/#live');
    const cdp = await page.context().newCDPSession(page);
    await cdp.send('Network.setCacheDisabled', { cacheDisabled: true });
    await page.reload({ waitUntil: 'load' });
    await page.waitForFunction(() => Number(document.body.dataset.liveFrames || 0) >= 1, null, { timeout: 15000 });
    const m = await page.evaluate(() => {
      const nav = performance.getEntriesByType('navigation')[0];
      const res = performance.getEntriesByType('resource');
      const bytes = (e) => e.transferSize || e.encodedBodySize || 0;
      const first = performance.getEntriesByName('fima-first-frame')[0];
      return {
        bytes: bytes(nav) + res.reduce((s, e) => s + bytes(e), 0), resources: res.length + 1,
        load_ms: nav.loadEventEnd - nav.startTime, dom_ms: nav.domContentLoadedEventEnd - nav.startTime,
        first_frame_ms: first ? first.startTime : performance.now(),
      };
    });
    console.log(`page weight: ${m.bytes} bytes in ${m.resources} resources; load ${m.load_ms.toFixed(0)} ms ` +
      `(DOM ${m.dom_ms.toFixed(0)} ms); first frame by ${m.first_frame_ms.toFixed(0)} ms`);
    expect(m.bytes > 10000 && m.bytes < 1000000, `page weight ${m.bytes} bytes`);
    expect(m.load_ms > 0 && m.load_ms < 5000, `load time ${m.load_ms} ms`);
  });

  await steps.step('full size: frames of the camera\'s own 1280x720, their cost shown next to the choice', async () => {
    await page.waitForFunction(() => live.meta && live.meta.image.jpeg_width === 640, null, { timeout: 10000 }); // the default
    await page.waitForFunction(() => [...document.getElementById('live-size').options].some((o) => o.value === 'full'), null, { timeout: 10000 });
    await page.selectOption('#live-size', 'full');
    await page.waitForFunction(() => live.meta && live.meta.image.jpeg_width === 1280 && live.meta.image.jpeg_height === 720, null, { timeout: 10000 });
    const canvas = await page.evaluate(() => [document.getElementById('live-canvas').width, document.getElementById('live-canvas').height]);
    expect(canvas[0] === 1280 && canvas[1] === 720, `the canvas is ${canvas}`);
    // The cost, from the server's own measures of this size (not an estimate once measured).
    await page.waitForFunction(() => /^full 1280x720 at \d+ fps: ~\d+ ms CPU\/s, ~\d+ kB\/s(;|$)/.test(document.getElementById('live-cost').textContent), null, { timeout: 10000 });
    const cost = await page.textContent('#live-cost');
    const option = await page.$eval('#live-size option[value="640"]', (o) => o.textContent);
    console.log(`cost shown: ${cost} | 640: ${option}`);
    expect(/^640x360 at \d+ fps: ~\d+ ms CPU\/s/.test(option), `the 640 option says ${option}`);
    // A rate chosen: at most web.stream_fps (10 by default), said in the cost.
    await page.selectOption('#live-rate', '5');
    await page.waitForFunction(() => document.getElementById('live-cost').textContent.includes('at 5 fps'), null, { timeout: 10000 });
    await page.waitForFunction(() => live.ws && live.ws.url.includes('fps=5') && live.ws.url.includes('width=full'), null, { timeout: 5000 });
    await steps.shot(page, '01-full-size');
  });

  await steps.step('zoomed: the server sends the region at native pixels, the overlay follows', async () => {
    await page.selectOption('#live-rate', '');
    await page.selectOption('#live-size', '640');
    await page.waitForFunction(() => live.meta && live.meta.image.jpeg_width === 640 && live.meta.detections.length > 0, null, { timeout: 10000 });
    // Zoomed twice (4x) about the pattern's centre: the region asked holds the view, sent unscaled.
    await page.evaluate(() => {
      const c = live.meta.detections[0].corners;
      live.view = { zoom: 1, cx: 0, cy: 0 };
      zoomBy(4, c.reduce((s, p) => s + p[0], 0) / c.length / live.meta.image.width, c.reduce((s, p) => s + p[1], 0) / c.length / live.meta.image.height);
    });
    await page.click('#live-zoom-in');
    await page.click('#live-zoom-out'); // back to 4x by the buttons
    await page.waitForFunction(() => live.ws.url.includes('roi=') && live.meta.image.roi[2] < live.meta.image.width &&
      roiCovers(live.meta.image.roi.join(','), viewRegion(live.meta)), null, { timeout: 10000 });
    await page.waitForFunction(() => live.meta.image.jpeg_width === live.meta.image.roi[2] && live.meta.image.jpeg_height === live.meta.image.roi[3], null, { timeout: 10000 });
    const z = await page.evaluate(() => ({ roi: live.meta.image.roi, jpeg: [live.meta.image.jpeg_width, live.meta.image.jpeg_height], zoom: live.view.zoom, text: document.getElementById('live-zoom').textContent, canvas: document.getElementById('live-canvas').width }));
    expect(z.zoom === 4 && z.canvas === 640, `zoom ${JSON.stringify(z)}`);
    expect(z.roi[2] <= 1280 / 4 * 1.5 && z.roi[2] >= 1280 / 4, `the region asked ${z.roi}`);
    expect(z.text.includes('native pixels'), `the zoom says ${z.text}`);
    // The overlay drawn in the zoomed view: the pattern's corners mapped through it, on the canvas.
    await page.waitForFunction(() => window.fimaOverlay && window.fimaOverlay.labels.some((l) => l.text === 'DAH-pattern'), null, { timeout: 10000 });
    // Panned by a drag: the view moves, the region follows once it leaves the one held.
    const box = await page.locator('#live-canvas').boundingBox();
    const before = await page.evaluate(() => live.view.cx);
    await page.mouse.move(box.x + 300, box.y + 150);
    await page.mouse.down();
    await page.mouse.move(box.x + 100, box.y + 150, { steps: 5 });
    await page.mouse.up();
    const after = await page.evaluate(() => live.view.cx);
    expect(after > before + 50, `a drag of 200 px left moved the view's centre from ${before} to ${after}`);
    await page.waitForFunction(() => roiCovers(live.meta.image.roi.join(','), viewRegion(live.meta)), null, { timeout: 10000 });
    await steps.shot(page, '02-zoomed');
    await page.click('#live-zoom-reset');
    await page.waitForFunction(() => !live.ws.url.includes('roi=') && live.meta.image.roi[2] === live.meta.image.width, null, { timeout: 10000 });
  });

  await steps.step('full screen shows the picture alone, in proportion', async () => {
    await page.click('#live-fullscreen');
    await page.waitForFunction(() => document.fullscreenElement && document.fullscreenElement.id === 'live-image', null, { timeout: 5000 });
    const r = await page.evaluate(() => { const b = document.getElementById('live-canvas').getBoundingClientRect(); return [b.width, b.height, innerWidth, innerHeight]; });
    expect(r[0] >= r[2] - 2 && r[1] >= r[3] - 2, `the canvas in full screen is ${r}`);
    await steps.shot(page, '03-full-screen');
    await page.evaluate(() => document.exitFullscreen());
    await page.waitForFunction(() => !document.fullscreenElement, null, { timeout: 5000 });
  });

  await steps.step('the overlay\'s labels do not overlap, the payload shown once', async () => {
    // Frames of the whole image, each checked as drawn, for 12 frames.
    const checked = await page.evaluate(() => new Promise((resolve) => {
      const bad = [];
      let n = 0;
      const start = live.frames;
      const t = setInterval(() => {
        if (live.frames === start + n) return;
        n = live.frames - start;
        const ls = window.fimaOverlay.labels;
        for (let i = 0; i < ls.length; i++) {
          for (let j = i + 1; j < ls.length; j++) {
            const a = ls[i], b = ls[j];
            if (a.x < b.x + b.w && b.x < a.x + a.w && a.y < b.y + b.h && b.y < a.y + a.h) bad.push([a, b]);
          }
        }
        if (n >= 12) { clearInterval(t); resolve({ bad, labels: ls, payloads: ls.filter((l) => l.text === 'DAH-pattern').length, dropped: window.fimaOverlay.dropped }); }
      }, 20);
    }));
    console.log(`labels: ${checked.labels.map((l) => `${l.text}@${l.x},${l.y}`).join(' ')}`);
    expect(checked.bad.length === 0, `overlapping labels: ${JSON.stringify(checked.bad.slice(0, 2))}`);
    expect(checked.payloads === 1, `the payload labelled ${checked.payloads} times`);
    expect(checked.labels.length >= 3 && checked.dropped === 0, `labels ${checked.labels.length}, ${checked.dropped} not drawn`);
    // The placer alone, on a crowd: ten regions on one spot, on a small canvas.
    const crowd = await page.evaluate(() => {
      const items = Array.from({ length: 10 }, (_, i) => ({ w: 60, h: 18, box: { x: 100 + i * 3, y: 80 + i * 2, w: 40, h: 40 } }));
      return placeLabels(items, { x: 0, y: 0, w: 320, h: 240 });
    });
    const placed = crowd.filter(Boolean);
    expect(!anyOverlap(placed), `the placer overlapped labels: ${JSON.stringify(placed)}`);
    expect(placed.length === 10 && placed.every((r) => r.x >= 0 && r.y >= 0 && r.x + r.w <= 320 && r.y + r.h <= 240), `placed ${JSON.stringify(crowd)}`);
    await steps.shot(page, '04-labels');
  });

  await steps.step('the docking plots have points, their CSV downloads with rows', async () => {
    await page.waitForFunction(() => Number(document.getElementById('plot-dock-x').dataset.points || 0) >= 10 &&
      Number(document.getElementById('plot-dock-theta').dataset.points || 0) >= 10, null, { timeout: 15000 });
    const [download] = await Promise.all([page.waitForEvent('download', { timeout: 5000 }), page.click('#live-csv')]);
    const file = await download.path();
    const lines = fs.readFileSync(file, 'utf8').trim().split(/\r?\n/);
    expect(lines[0] === 'time,x_mm,y_mm,theta_deg,x_sd_mm,y_sd_mm,theta_sd_deg,valid', `the CSV's header: ${lines[0]}`);
    expect(lines.length >= 11, `the CSV has ${lines.length - 1} rows`);
    const row = lines[1].split(',');
    expect(row.length === 8 && !Number.isNaN(Date.parse(row[0])) && Number.isFinite(Number(row[1])) && ['0', '1'].includes(row[7]), `a row: ${lines[1]}`);
    expect(download.suggestedFilename().startsWith('fima-docking-camera1-'), `named ${download.suggestedFilename()}`);
  });

  await steps.step('pause stops the plots, resume goes on', async () => {
    await page.click('#live-pause');
    const held = await page.evaluate(() => ({ n: live.history.length, last: live.history.at(-1).t, frames: live.frames, text: document.getElementById('live-pause').textContent }));
    expect(held.text === 'Resume', `the button says ${held.text}`);
    await page.waitForFunction((f) => live.frames >= f + 6, held.frames, { timeout: 10000 });
    const still = await page.evaluate(() => ({ n: live.history.length, last: live.history.at(-1).t, points: document.getElementById('plot-dock-x').dataset.points }));
    expect(still.n === held.n && still.last === held.last, `paused, yet the plot went from ${JSON.stringify(held)} to ${JSON.stringify(still)}`);
    await steps.shot(page, '05-paused');
    await page.click('#live-pause');
    await page.waitForFunction((last) => live.history.at(-1).t > last, held.last, { timeout: 10000 });
  });

  await steps.step('the read rate and the outcomes of the last minute', async () => {
    await page.waitForFunction(() => /%$/.test(document.getElementById('live-read-rate').textContent) &&
      document.querySelectorAll('#live-reasons tbody tr').length >= 1, null, { timeout: 10000 });
    const r = await page.evaluate(() => ({ rate: document.getElementById('live-read-rate').textContent,
      rows: [...document.querySelectorAll('#live-reasons tbody tr')].map((tr) => tr.cells[0].textContent + '=' + tr.cells[1].textContent) }));
    console.log(`read rate ${r.rate}: ${r.rows.join('; ')}`);
    expect(Number.parseFloat(r.rate) > 50, `the simulated pattern read at ${r.rate}`);
    expect(r.rows.some((x) => x.startsWith('read, valid pose=')), `outcomes ${r.rows}`);
    await page.locator('#live-reasons').scrollIntoViewIfNeeded();
    await steps.shot(page, '06-reads');
  });

  await steps.step('a bad size, rate or region is refused before the upgrade', async () => {
    const closes = await page.evaluate(async () => {
      const out = {};
      for (const q of ['width=700', 'fps=0', 'roi=1,2,3', 'zoom=2']) {
        out[q] = await new Promise((resolve) => {
          const ws = new WebSocket(`ws://${location.host}/api/live?${q}`);
          ws.onopen = () => { resolve('opened'); ws.close(); };
          ws.onerror = () => resolve('refused');
        });
      }
      return out;
    });
    expect(Object.values(closes).every((v) => v === 'refused'), `the bad queries: ${JSON.stringify(closes)}`);
  });
} catch (e) {
  steps.failed('the live view', e);
}
await steps.finish([browser], [reader]);
