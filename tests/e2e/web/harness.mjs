// The browser tests' shared parts: the command line, a `fima serve` with its own store and ports,
// the first start's setup and login, and the steps with their results and screenshots. Each test
// file (web_e2e.mjs, *_e2e.mjs) is one ctest (tests/CMakeLists.txt): it starts its own reader and
// browser, runs its steps in order and exits 0 only when every step passed.
//
//   import { args, Reader, Steps, launchBrowser, firstStart } from './harness.mjs';
//   const reader = await Reader.make('live');      // a store in a temporary folder, free ports
//   const steps = new Steps('live');               // screenshots: --artifacts/live-<name>.png
//   await reader.start(['--camera', 'sim']);
//   const { browser, context, page } = await launchBrowser();
//   await steps.step('...', async () => { ... steps.expect(cond, 'why'); await steps.shot(page, 'x'); });
//   await steps.finish([browser], [reader]);      // closes, keeps the server's log, exits
import { spawn } from 'node:child_process';
import fs from 'node:fs';
import net from 'node:net';
import os from 'node:os';
import path from 'node:path';
import { chromium } from 'playwright-core';

// --fima, --board-views, --chromium, --artifacts (every test file takes the same four).
export const args = Object.fromEntries(process.argv.slice(2).reduce((acc, a, i, all) => {
  if (a.startsWith('--')) acc.push([a.slice(2), all[i + 1]]);
  return acc;
}, []));
for (const required of ['fima', 'board-views', 'chromium', 'artifacts']) {
  if (!args[required]) {
    console.error(`usage: ${path.basename(process.argv[1])} --fima F --board-views B --chromium C --artifacts DIR (missing --${required})`);
    process.exit(2);
  }
}
if (!fs.existsSync(args.chromium)) { console.error(`chromium not found at ${args.chromium}: run packaging/install-deps.sh`); process.exit(1); }
fs.mkdirSync(args.artifacts, { recursive: true });

export const PASSWORD = 'e2e-admin-pass';

export function freePort() {
  return new Promise((resolve, reject) => {
    const s = net.createServer();
    s.unref();
    s.on('error', reject);
    s.listen(0, '127.0.0.1', () => { const { port } = s.address(); s.close(() => resolve(port)); });
  });
}

// One `fima serve`: its store in its own temporary folder (`work`, removed by finish), its ports
// chosen free once and kept across restarts (the browser's origin stays the same).
// `scheme`: 'https' for a reader started with --https (its `base` https://, its readiness the
// port's redirect of plain HTTP, since Node would refuse the self-signed certificate).
export class Reader {
  static async make(name, { scheme = 'http' } = {}) {
    return new Reader(name, { web: await freePort(), modbus: await freePort(), stream: await freePort() }, scheme);
  }

  constructor(name, ports, scheme = 'http') {
    this.name = name;
    this.ports = ports;
    this.scheme = scheme;
    this.base = `${scheme}://127.0.0.1:${ports.web}`;
    this.work = fs.mkdtempSync(path.join(os.tmpdir(), `fima-web-e2e-${name}-`));
    this.db = path.join(this.work, 'fima.db');
    this.process = null;
    this.log = '';
  }

  // `extra`: more options (the cameras: `--camera front=sim --camera rear=sim`).
  async start(extra = []) {
    const p = spawn(args.fima, ['serve', '--db', this.db, '--web-port', String(this.ports.web), '--modbus-port',
      String(this.ports.modbus), '--stream-port', String(this.ports.stream), '--run-for', '150', ...extra],
    { stdio: ['ignore', 'pipe', 'pipe'] });
    this.process = p;
    p.stdout.on('data', (d) => { this.log += d; });
    p.stderr.on('data', (d) => { this.log += d; });
    const until = Date.now() + 15000;
    while (Date.now() < until) {
      try {
        if (this.scheme === 'https') {
          const r = await fetch(`http://127.0.0.1:${this.ports.web}/api/auth/state`, { redirect: 'manual' });
          if (r.status === 308) return;
        } else {
          const r = await fetch(`${this.base}/api/auth/state`);
          if (r.ok) return;
        }
      } catch { /* not listening yet */ }
      if (p.exitCode !== null) throw new Error(`fima serve exited with ${p.exitCode}:\n${this.log}`);
      await new Promise((r) => setTimeout(r, 100));
    }
    throw new Error(`fima serve did not answer on ${this.base}:\n${this.log}`);
  }

  async stop() {
    const p = this.process;
    if (!p || p.exitCode !== null) return;
    const exited = new Promise((r) => p.once('exit', r));
    p.kill('SIGTERM');
    await exited;
  }

  // The first start's one-time setup code (docs/http-api.md, "First start"): the server's log line
  // `setup code: XXXX-XXXX`, or the file `setup-code` beside its store. null when neither has one
  // within 5 s (a server that asks for none: the field is then left as it is).
  async setupCode() {
    const until = Date.now() + 5000;
    while (true) {
      const m = /setup code: ([A-Z2-9]{4}-[A-Z2-9]{4})/.exec(this.log);
      if (m) return m[1];
      try {
        const f = /[A-Z2-9]{4}-[A-Z2-9]{4}/.exec(fs.readFileSync(path.join(this.work, 'setup-code'), 'utf8'));
        if (f) return f[0];
      } catch { /* not written (yet) */ }
      if (Date.now() > until) return null;
      await new Promise((r) => setTimeout(r, 100));
    }
  }
}

// Headless Chromium with one page of 1280x900; page errors are printed. `ignoreHTTPSErrors`: take
// a reader's self-signed certificate (as a user who accepted the browser's warning).
export async function launchBrowser({ ignoreHTTPSErrors = false } = {}) {
  const browser = await chromium.launch({ executablePath: args.chromium, headless: true, args: ['--no-sandbox'] });
  const context = await browser.newContext({ viewport: { width: 1280, height: 900 }, ignoreHTTPSErrors });
  const page = await context.newPage();
  page.on('pageerror', (e) => console.log(`page error: ${e.message}`));
  return { browser, context, page };
}

// The first start in the browser: the setup page, an admin `admin` with PASSWORD, logged in.
export async function firstStart(page, reader) {
  await page.goto(reader.base + '/');
  await page.waitForSelector('#page-setup:not([hidden])', { timeout: 5000 });
  const code = await reader.setupCode();
  if (code !== null) await page.fill('#setup-code', code);
  await page.fill('#setup-user', 'admin');
  await page.fill('#setup-password', PASSWORD);
  await page.fill('#setup-password2', PASSWORD);
  await page.click('#setup-submit');
  await page.waitForSelector('#nav:not([hidden])', { timeout: 5000 });
}

// The service's part of GET /api/status, as the page's session sees it.
export async function serviceStatus(page) {
  return (await page.evaluate(async () => (await fetch('/api/status')).json())).service;
}

// The steps of one test file: each is run, timed and reported; a failed one does not stop the next.
export class Steps {
  constructor(prefix = '') {
    this.prefix = prefix;
    this.results = [];
  }

  async step(name, body) {
    const t0 = Date.now();
    try {
      await body();
      this.results.push([name, true]);
      console.log(`ok   ${name} (${Date.now() - t0} ms)`);
    } catch (e) {
      this.results.push([name, false]);
      console.log(`FAIL ${name}: ${e.message}`);
    }
  }

  expect(cond, message) { if (!cond) throw new Error(message); }

  shot(page, name) {
    const file = this.prefix ? `${this.prefix}-${name}.png` : `${name}.png`;
    return page.screenshot({ path: path.join(args.artifacts, file), fullPage: true });
  }

  // A failure outside any step (the reader or the browser did not start).
  failed(what, e) {
    this.results.push([what, false]);
    console.log(`FAIL ${what}: ${e.message}`);
  }

  // Closes the browsers, stops the readers (their logs kept in --artifacts), removes their
  // folders, prints the tally and exits: 0 only when at least one step ran and every one passed.
  async finish(browsers, readers) {
    for (const b of browsers) if (b) await b.close();
    for (const r of readers) {
      await r.stop();
      fs.writeFileSync(path.join(args.artifacts, `fima-serve${r.name === 'main' ? '' : '-' + r.name}.log`), r.log);
      fs.rmSync(r.work, { recursive: true, force: true });
    }
    const passed = this.results.filter(([, ok]) => ok).length;
    const failed = this.results.length - passed;
    console.log(`screenshots: ${args.artifacts}`);
    console.log(`${passed} passed, ${failed} failed`);
    process.exit(failed === 0 && passed > 0 ? 0 : 1);
  }
}
