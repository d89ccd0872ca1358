// Settings a plant engineer can trust, in a real browser against `fima serve` on the simulated
// camera (docs/http-api.md "Settings", docs/deploy.md "Restart from the web UI"): the command
// line's ports shown as the values in effect beside the stored ones; a stored "restart" setting
// listed by the banner on every page, Restart now, the same process coming back on the same ports
// (not under systemd: it starts itself again) with the session still valid and the banner gone;
// 640x360 against a 1280x720 calibration warned about with the PUT's answer; a camera change that
// makes the read rate fall shown by the banner ~10 s later, and its Revert storing the values
// before it. Ctest e2e.WebBrowser.Settings.
import { firstStart, launchBrowser, Reader, Steps } from './harness.mjs';

const reader = await Reader.make('settings');
const steps = new Steps('settings');
let browser;
try {
  await reader.start(['--camera', 'sim']);
  let page;
  ({ browser, page } = await launchBrowser());
  await firstStart(page, reader);
  const api = (method, path, body) => page.evaluate(async ([m, p, b]) => {
    const headers = { 'Content-Type': 'application/json', 'X-CSRF-Token': session.csrf };
    const r = await fetch(p, { method: m, headers, body: b === undefined ? undefined : JSON.stringify(b) });
    return { status: r.status, body: await r.json() };
  }, [method, path, body]);
  const stored = async (key) => (await api('GET', '/api/settings')).body.settings.find((s) => s.key === key);

  await steps.step('a command-line port shows as the value in effect, with why', async () => {
    await page.goto(reader.base + '/#camera');
    const note = page.locator('[data-effective="web.port"]');
    await note.waitFor({ timeout: 5000 });
    const text = await note.textContent();
    steps.expect(text.includes(`in effect: ${reader.ports.web}`) && text.includes(`--web-port ${reader.ports.web} on the command line`), `the note says ${text}`);
    const port = await stored('web.port');
    steps.expect(port.value === 8080 && port.effective === reader.ports.web && port.pending === false, JSON.stringify(port));
  });

  await steps.step('a stored restart setting is listed by the banner on every page', async () => {
    const row = page.locator('#settings-table tr[data-key="detector.max_hamming"]');
    await row.locator('input').fill('2');
    await row.locator('button', { hasText: 'Store' }).click();
    await page.waitForFunction(() => /1 setting waits for a restart: ArUco bit corrections \(2 stored, 4 in effect\)/.test(document.getElementById('restart-banner')?.textContent || ''), null, { timeout: 5000 });
    await page.goto(reader.base + '/#logs');
    await page.waitForSelector('#page-logs:not([hidden])');
    steps.expect(await page.isVisible('#restart-now'), 'the banner and its button on the Logs page too');
    await steps.shot(page, '01-restart-banner');
  });

  await steps.step('Restart now: the reader comes back on the same ports, the session valid, the banner gone', async () => {
    const pid = reader.process.pid;
    const reloaded = page.waitForEvent('load', { timeout: 20000 });
    await page.click('#restart-now');
    await reloaded;
    await page.waitForSelector('#nav:not([hidden])', { timeout: 5000 }); // logged in, not the login page
    await page.waitForFunction(() => document.getElementById('settings-banner').hidden, null, { timeout: 5000 });
    steps.expect(reader.process.exitCode === null && reader.process.pid === pid, 'the same process runs on');
    steps.expect(reader.log.includes('service: starting again'), 'the log says it started again');
    const restart = await api('GET', '/api/restart');
    steps.expect(restart.status === 200 && restart.body.pending.length === 0, JSON.stringify(restart));
    const hamming = await stored('detector.max_hamming');
    steps.expect(hamming.value === 2 && !('effective' in hamming), `in effect as stored: ${JSON.stringify(hamming)}`);
    const events = await page.evaluate(async () => (await (await fetch('/api/events?q=restarts%20the%20reader')).json()));
    steps.expect(JSON.stringify(events).includes("'admin' restarts the reader"), 'the restart is in the audit trail');
  });

  await steps.step('640x360 against a 1280x720 calibration is warned about with the answer', async () => {
    const calibration = {
      format: 'fima-calibration/1', image_size: { width: 1280, height: 720 },
      camera_matrix: [[1000, 0, 640], [0, 1000, 360], [0, 0, 1]], distortion: [-0.1, 0.05, 0, 0, 0], rms_px: 0.21,
    };
    const up = await api('POST', '/api/calibrations', { name: 'bench', calibration, activate: true });
    steps.expect(up.status === 201, JSON.stringify(up));
    // The read-rate watch (the next step) compares with the seconds before the first change: the
    // restarted service has been reading for a few of them.
    for (const until = Date.now() + 10000; ;) {
      const up = (await api('GET', '/api/status')).body.service.uptime_s;
      if (up >= 4) break;
      if (Date.now() > until) throw new Error(`the restarted reader's uptime stays at ${up} s`);
      await page.waitForTimeout(250);
    }
    await page.goto(reader.base + '/#camera');
    await page.waitForSelector('#set-camera-width');
    await page.fill('#set-camera-width', '640');
    await page.fill('#set-camera-height', '360');
    await page.click('#camera-save');
    await page.waitForFunction(() => /Stored\. Applied now: .*Warning: an image of 640x360 gives no pose at all: the active calibration 'bench' was made for 1280x720/.test(document.getElementById('message').textContent), null, { timeout: 5000 });
    await steps.shot(page, '02-size-warning');
  });

  await steps.step('a camera change that makes the read rate fall: the banner ~10 s later, Revert stores the values before it', async () => {
    await page.waitForSelector('#set-camera-exposure_us');
    await page.selectOption('#set-camera-exposure_mode', 'manual');
    await page.fill('#set-camera-exposure_us', '10');
    await page.click('#camera-save');
    await page.waitForFunction(() => /read rate fell from \d+% to \d+% after .*camera\.exposure_us 10/.test(document.querySelector('#settings-banner .rate-warning')?.textContent || ''), null, { timeout: 20000 });
    await steps.shot(page, '03-read-rate-banner');
    await page.click('#settings-banner .rate-revert');
    await page.waitForFunction(() => !document.querySelector('#settings-banner .rate-warning'), null, { timeout: 5000 });
    const back = Object.fromEntries(await Promise.all(['camera.exposure_mode', 'camera.exposure_us', 'camera.width', 'camera.height'].map(async (k) => [k, (await stored(k)).value])));
    steps.expect(back['camera.exposure_mode'] === 'auto' && back['camera.exposure_us'] === 2000 && back['camera.width'] === 1280 && back['camera.height'] === 720, `reverted: ${JSON.stringify(back)}`);
  });
} catch (e) {
  steps.failed('the settings browser test', e);
}
await steps.finish([browser], [reader]);
