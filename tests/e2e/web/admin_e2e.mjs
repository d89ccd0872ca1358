// The web UI's parts for a plant engineer in a real browser (docs/http-api.md, "Pages"): a station
// edited in its row and its files downloaded from it, its print view at the marker's true size,
// the event log's pages (older, newer) and a date range, a viewer promoted to admin and demoted
// (its open session follows at once), and a session listed and ended (that browser is logged out).
import { firstStart, launchBrowser, PASSWORD, Reader, Steps } from './harness.mjs';

const reader = await Reader.make('admin');
const { base } = reader;
const steps = new Steps('admin');
const step = (name, body) => steps.step(name, body);
const expect = (cond, message) => steps.expect(cond, message);
let browser;
try {
  await reader.start();
  let context, page;
  ({ browser, context, page } = await launchBrowser());
  page.on('dialog', (d) => d.accept());
  await firstStart(page, reader);
  const csrf = async () => (await context.cookies()).find((c) => c.name === 'fima_csrf').value;

  await step('a station is edited in its row and its files downloaded from it', async () => {
    await page.goto(base + '/#markers');
    await page.fill('#reg-payload', 'ST-101');
    await page.fill('#reg-name', 'Bay 1');
    await page.click('#marker-add-form button[type=submit]');
    const row = '#marker-table tr[data-payload="ST-101"]';
    await page.waitForSelector(row, { timeout: 5000 });
    await page.click(`${row} .marker-edit`);
    await page.fill(`${row} .marker-edit-name`, 'Press line 3, bay 1');
    await page.fill(`${row} .marker-edit-note`, 'left of the door');
    await page.click(`${row} .marker-save`);
    await page.waitForFunction((sel) => {
      const r = document.querySelector(sel);
      return r && r.cells[1].textContent === 'Press line 3, bay 1' && r.cells[2].textContent === 'left of the door';
    }, row, { timeout: 5000 });
    for (const [format, magic] of [['pdf', '%PDF'], ['svg', '<?xml'], ['png', '\x89PNG']]) {
      const [download] = await Promise.all([page.waitForEvent('download', { timeout: 10000 }), page.click(`${row} a[data-format="${format}"]`)]);
      expect(download.suggestedFilename() === `ST-101.${format}`, `the ${format} is named ${download.suggestedFilename()}`);
      const file = await download.path();
      const head = (await import('node:fs')).readFileSync(file).subarray(0, 5).toString('latin1');
      expect(head.startsWith(magic), `the ${format} starts with ${JSON.stringify(head)}`);
    }
    await steps.shot(page, '01-markers');
  });

  await step('the print view shows the marker at its printed size with payload, station and size', async () => {
    const row = '#marker-table tr[data-payload="ST-101"]';
    const [print] = await Promise.all([context.waitForEvent('page', { timeout: 5000 }), page.click(`${row} a[data-format="print"]`)]);
    print.on('pageerror', (e) => console.log(`print page error: ${e.message}`));
    await print.waitForFunction(() => document.body.dataset.ready === 'true', null, { timeout: 10000 });
    const svg = await print.evaluate(async () => (await fetch(document.getElementById('print-marker').src)).text());
    const mm = Number(/width="([0-9.]+)mm"/.exec(svg)[1]);
    const px = await print.evaluate(() => document.getElementById('print-marker').getBoundingClientRect().width);
    const want = mm * 96 / 25.4; // CSS: 96 px to the inch, on screen as on paper
    expect(Math.abs(px - want) < 1, `the marker is ${px} px wide, its ${mm} mm are ${want} px`);
    const caption = await print.textContent('#print-sheet figcaption');
    expect(caption.includes('ST-101') && caption.includes('Press line 3, bay 1') && caption.includes('50 mm'), `the caption: ${caption}`);
    await print.emulateMedia({ media: 'print' });
    expect(!(await print.isVisible('.print-controls')), 'the Print button is printed');
    await steps.shot(print, '02-print-view');
    await print.close();
  });

  // Waits for the log page's state; on a timeout, says what the page showed instead.
  const logState = async (what, test, arg) => {
    try {
      await page.waitForFunction(test, arg, { timeout: 10000 }); // a loaded CI machine: 120 events just written
    } catch {
      throw new Error(`${what}: the page shows "${await page.textContent('#log-position')}", "${await page.textContent('#message')}"`);
    }
  };

  await step('the event log pages older and newer, and a date range selects', async () => {
    // 120 audited changes: events enough for three pages of 50.
    const token = await csrf();
    await page.evaluate(async (t) => {
      for (let i = 0; i < 120; ++i) {
        await fetch('/api/markers', { method: 'POST', headers: { 'Content-Type': 'application/json', 'X-CSRF-Token': t },
          body: JSON.stringify({ payload: `PG-${i}` }) });
      }
    }, token);
    await page.goto(base + '/#logs');
    await page.selectOption('#log-page-size', '50');
    await logState('log step 1', () => /^events 1-50 of \d+/.test(document.getElementById('log-position').textContent), null);
    const firstRow = await page.textContent('#log-table tbody tr:first-child td:last-child');
    expect(await page.isDisabled('#log-newer'), 'the newest page offers newer events');
    await page.click('#log-older');
    await logState('log step 2', () => document.getElementById('log-position').textContent.startsWith('events 51-100 of'), null);
    const olderRow = await page.textContent('#log-table tbody tr:first-child td:last-child');
    expect(olderRow !== firstRow, 'the older page shows the same events');
    await page.click('#log-older');
    await logState('log step 3', () => document.getElementById('log-position').textContent.startsWith('events 101-'), null);
    await page.click('#log-newer');
    await logState('log step 4', (r) => document.getElementById('log-position').textContent.startsWith('events 51-100 of') &&
      document.querySelector('#log-table tbody tr:first-child td:last-child').textContent === r, olderRow);
    await page.click('#log-newer');
    await logState('log step 5', () => document.getElementById('log-position').textContent.startsWith('events 1-50 of') &&
      document.getElementById('log-newer').disabled, null);
    // A range in the browser's local time: all of today's events, then a day before them all.
    // To the minute: Chromium writes a time with :00 seconds back without them, and fill() then
    // calls the value malformed (it failed once a minute's first second in 60).
    const local = (d) => new Date(d.getTime() - d.getTimezoneOffset() * 60000).toISOString().slice(0, 16);
    const now = new Date();
    const total = Number(/of (\d+)/.exec(await page.textContent('#log-position'))[1]);
    await page.fill('#log-from', local(new Date(now.getTime() - 3600e3)));
    await page.fill('#log-to', local(new Date(now.getTime() + 3600e3)));
    await page.dispatchEvent('#log-to', 'change');
    await logState('log step 6', (n) => new RegExp(`of (${n}|${n + 1}|${n + 2})$`).test(document.getElementById('log-position').textContent), total);
    await page.fill('#log-from', local(new Date(now.getTime() - 2 * 86400e3)));
    await page.fill('#log-to', local(new Date(now.getTime() - 86400e3)));
    await page.dispatchEvent('#log-to', 'change');
    await logState('log step 7', () => document.getElementById('log-position').textContent === 'no events of 0', null);
    expect(await page.$$eval('#log-table tbody tr', (r) => r.length) === 0, 'events outside the range are shown');
    await page.fill('#log-from', local(new Date(now.getTime() + 86400e3)));
    await page.dispatchEvent('#log-from', 'change');
    await logState('log step 8', () => document.getElementById('message').textContent.includes('From is after To'), null);
    await steps.shot(page, '03-logs');
  });

  const viewer = await browser.newContext({ viewport: { width: 1280, height: 900 } });
  const op = await viewer.newPage();
  const opCan = (path) => op.evaluate(async (p) => (await fetch(p)).status, path);

  await step('a viewer is promoted to admin and demoted, its open session following at once', async () => {
    await page.goto(base + '/#users');
    await page.fill('#user-add-name', 'op');
    await page.fill('#user-add-password', 'viewer-pass');
    await page.click('#user-add-submit');
    await page.waitForSelector('#user-role-op', { timeout: 5000 });
    await op.goto(base + '/');
    await op.waitForSelector('#page-login:not([hidden])', { timeout: 5000 });
    await op.fill('#login-user', 'op');
    await op.fill('#login-password', 'viewer-pass');
    await op.click('#login-form button[type=submit]');
    await op.waitForSelector('#nav:not([hidden])', { timeout: 5000 });
    expect(await opCan('/api/users') === 403, 'a viewer lists users');
    await page.selectOption('#user-role-op', 'admin');
    await page.waitForFunction(() => document.getElementById('message').textContent === 'op is now admin', null, { timeout: 5000 });
    expect(await opCan('/api/users') === 200, 'the promoted session is no admin');
    await page.waitForSelector('#user-role-admin:not([disabled])', { timeout: 5000 }); // two admins now
    await page.selectOption('#user-role-op', 'viewer');
    await page.waitForFunction(() => document.getElementById('message').textContent === 'op is now viewer', null, { timeout: 5000 });
    expect(await opCan('/api/users') === 403, 'the demoted session is still admin');
    expect(await page.isDisabled('#user-role-admin'), 'the last admin can be made a viewer');
  });

  await step('a session is listed and ended, and that browser is logged out', async () => {
    await page.goto(base + '/#logs');
    await page.goto(base + '/#users');
    const opRow = '#sessions-table tr[data-user="op"]';
    await page.waitForSelector(opRow, { timeout: 5000 });
    const text = await page.textContent(opRow);
    expect(text.includes('127.0.0.1') && text.includes('Chrome'), `the session row: ${text}`);
    const rows = await page.$$eval('#sessions-table tbody tr', (r) => r.length);
    expect(rows === 2, `${rows} sessions listed, not admin's and op's`);
    await steps.shot(page, '04-sessions');
    await page.click(`${opRow} .session-end`);
    await page.waitForFunction(() => !document.querySelector('#sessions-table tr[data-user="op"]'), null, { timeout: 5000 });
    expect(await opCan('/api/markers') === 401, 'the ended session still reads');
    await op.reload();
    await op.waitForSelector('#page-login:not([hidden])', { timeout: 5000 });
    // The admin's own list: this one session, marked.
    await page.click('#my-sessions-open');
    await page.waitForFunction(() => document.querySelectorAll('#my-sessions-table tbody tr').length === 1 &&
      document.querySelector('#my-sessions-table .session-end').textContent === 'End (this one)', null, { timeout: 5000 });
  });
  await viewer.close();
} catch (e) {
  steps.failed('setup', e);
}
await steps.finish([browser], [reader]);
