// HTTPS on the web port (issue 25, docs/security.md "HTTPS"), in a real browser: `fima serve
// --https` with the self-signed certificate it makes at that first start, Chromium taking it as a
// user who accepted the warning does; the first start's setup and login over https (cookies
// Secure, HSTS), the live view's frames over wss, and http:// on the same port redirected to https.
import fs from 'node:fs';
import net from 'node:net';
import path from 'node:path';
import { firstStart, launchBrowser, Reader, Steps } from './harness.mjs';

const reader = await Reader.make('https', { scheme: 'https' });
const steps = new Steps('https');
const { expect } = steps;
let browser;

try {
  await reader.start(['--camera', 'sim', '--https']);
  let context;
  let page;
  ({ browser, context, page } = await launchBrowser({ ignoreHTTPSErrors: true }));

  await steps.step('the self-signed pair is made beside the store, its fingerprint in the log', async () => {
    const tls = path.join(reader.work, 'tls');
    expect(fs.existsSync(path.join(tls, 'cert.pem')), 'no tls/cert.pem beside the store');
    expect((fs.statSync(path.join(tls, 'key.pem')).mode & 0o777) === 0o600, 'tls/key.pem is not mode 0600');
    expect(/SHA-256 fingerprint ([0-9A-F]{2}:){31}[0-9A-F]{2}/.test(reader.log), 'no fingerprint in the log');
    expect(reader.log.includes(`web https://127.0.0.1:${reader.ports.web}`), 'the serving line does not say https');
  });

  await steps.step('setup and login over https: Secure cookies, HSTS', async () => {
    const first = await page.goto(reader.base + '/');
    expect(first.headers()['strict-transport-security'] === 'max-age=31536000',
      `Strict-Transport-Security: ${first.headers()['strict-transport-security']}`);
    await firstStart(page, reader);
    const cookies = await context.cookies(reader.base);
    const session = cookies.find((c) => c.name === 'fima_session');
    const csrf = cookies.find((c) => c.name === 'fima_csrf');
    expect(session && session.secure && session.httpOnly, `fima_session: ${JSON.stringify(session)}`);
    expect(csrf && csrf.secure, `fima_csrf: ${JSON.stringify(csrf)}`);
    const state = await page.evaluate(async () => (await fetch('/api/auth/state')).json());
    expect(JSON.stringify(state).includes('admin'), `auth state: ${JSON.stringify(state)}`);
    await steps.shot(page, '01-logged-in');
  });

  await steps.step('the live view shows frames over wss', async () => {
    await page.goto(reader.base + '/#live');
    await page.waitForFunction(() => Number(document.body.dataset.liveFrames || 0) >= 3, null, { timeout: 15000 });
    const url = await page.evaluate(() => live.ws && live.ws.url);
    expect(typeof url === 'string' && url.startsWith(`wss://127.0.0.1:${reader.ports.web}/`), `the live view's socket is ${url}`);
    await steps.shot(page, '02-live-over-wss');
  });

  await steps.step('http:// on the same port is redirected to https://', async () => {
    // Node's fetch, not the browser: the browser now keeps to HTTPS by itself (HSTS).
    const r = await fetch(`http://127.0.0.1:${reader.ports.web}/api/status`, { redirect: 'manual' });
    expect(r.status === 308, `plain HTTP answered ${r.status}`);
    expect(r.headers.get('location') === `${reader.base}/api/status`, `Location: ${r.headers.get('location')}`);
    // A hostile Host is refused, not echoed.
    const hostile = await new Promise((resolve, reject) => {
      const s = net.connect(reader.ports.web, '127.0.0.1', () => s.write('GET / HTTP/1.1\r\nHost: reader.attacker.example\r\n\r\n'));
      let text = '';
      s.on('data', (d) => { text += d; });
      s.on('end', () => resolve(text));
      s.on('error', reject);
      s.setTimeout(5000, () => { s.destroy(); resolve(text); });
    });
    expect(hostile.startsWith('HTTP/1.1 400') && !hostile.includes('attacker'), `hostile Host answered: ${hostile.slice(0, 80)}`);
    // And the browser, sent to http://, ends on https:// with the page.
    const page2 = await context.newPage();
    await page2.goto(`http://127.0.0.1:${reader.ports.web}/`);
    expect(page2.url().startsWith(`${reader.base}/`), `the browser ended on ${page2.url()}`);
    await page2.waitForSelector('#nav:not([hidden])', { timeout: 5000 });
    await page2.close();
  });
} catch (e) {
  steps.failed('https browser test', e);
}
await steps.finish([browser], [reader]);
