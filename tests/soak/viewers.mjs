// The soak's browser viewers: N pages of the web UI's live view in one headless chromium
// (Debian's, driven by playwright-core as tests/e2e/web does), each logged in through the login
// page. Prints one JSON line a second: {"frames": [frames each page drew], "ready": true once all
// pages are on the live view}; {"error": "..."} for a page error or a live view WebSocket that
// closed (when, in seconds since it started, and the close's code and reason). Ends (exit 0) when
// its stdin closes.
//   node viewers.mjs --base URL --count N --user U --password P --chromium PATH --modules DIR
import { createRequire } from 'node:module';
import path from 'node:path';

const args = Object.fromEntries(process.argv.slice(2).reduce((acc, a, i, all) => {
  if (a.startsWith('--')) acc.push([a.slice(2), all[i + 1]]);
  return acc;
}, []));
for (const required of ['base', 'count', 'user', 'password', 'chromium', 'modules']) {
  if (!args[required]) { console.error(`viewers.mjs: --${required} is missing`); process.exit(2); }
}
const { chromium } = createRequire(path.resolve(args.modules, '..', 'package.json'))('playwright-core');
const say = (o) => process.stdout.write(JSON.stringify(o) + '\n');

const t0 = Date.now();
const browser = await chromium.launch({ executablePath: args.chromium, headless: true, args: ['--no-sandbox'] });
const pages = [];
let stopping = false;
let ready = false;
try {
  for (let k = 0; k < Number(args.count); ++k) {
    const context = await browser.newContext({ viewport: { width: 1280, height: 900 } });
    const page = await context.newPage();
    page.on('pageerror', (e) => say({ error: `page ${k + 1}: ${e.message}` }));
    // A close counts once the page is on the live view (moving there closes the first one) and
    // only for its newest WebSocket (the page opens a new one after a close).
    let armed = false;
    let newest = null;
    page.on('websocket', (ws) => {
      newest = ws;
      ws.on('close', () => {
        if (!armed || ws !== newest || stopping) return;
        const at = ((Date.now() - t0) / 1000).toFixed(1);
        // The page's own record of the close (app.js: its code and reason), once it has run.
        setTimeout(async () => {
          const why = await page.evaluate(() => document.body.dataset.liveLastClose || '').catch(() => '?');
          say({ error: `page ${k + 1}: the live view WebSocket closed at ${at} s (code and reason: ${why || 'none yet'})` });
        }, 200);
      });
    });
    await page.goto(args.base + '/');
    await page.waitForSelector('#login-form', { state: 'visible', timeout: 30000 });
    await page.fill('#login-user', args.user);
    await page.fill('#login-password', args.password);
    await page.click('#login-submit');
    await page.waitForSelector('#nav:not([hidden])', { timeout: 30000 });
    await page.goto(args.base + '/#live');
    await page.waitForFunction(() => Number(document.body.dataset.liveFrames || 0) > 0, null, { timeout: 60000 });
    armed = true;
    pages.push(page);
  }
  ready = true;
} catch (e) {
  say({ error: `setting up the viewers: ${e.message}` });
  await browser.close();
  process.exit(1);
}

const counts = async () => Promise.all(pages.map((p) => p.evaluate(() => Number(document.body.dataset.liveFrames || 0))
  .catch(() => -1)));
const timer = setInterval(async () => say({ frames: await counts(), ready }), 1000);
say({ frames: await counts(), ready });
process.stdin.resume();
process.stdin.on('end', async () => {
  clearInterval(timer);
  say({ frames: await counts(), ready });
  stopping = true;
  await browser.close();
  process.exit(0);
});
