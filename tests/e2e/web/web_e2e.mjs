// FiMa-Reader's web UI in a real browser: Debian's chromium, driven by playwright-core, against
// `fima serve` on the simulated camera. Each step is one check a person would make:
// first-run password, login, the live view showing frames and the simulated pattern's payload,
// an exposure change that survives a restart, a resolution change applied live (frames of the new
// size, the status, a restart), the calibration wizard on simulated board views (and a calibration
// of another size than the camera's: no pose, said so), the event log's filter, user
// management (a viewer added sees but cannot change settings), and, restarted with two simulated
// cameras, the live view's camera selector and the status of each camera, then the camera page's
// and the calibration page's selector (the same choice): an exposure set for camera 2 alone, camera
// 2's calibrations. The other browser tests are the *_e2e.mjs files beside it (harness.mjs: the
// shared parts). Screenshots go to --artifacts. Exit code 0 only when every step passed.
import { spawnSync } from 'node:child_process';
import fs from 'node:fs';
import path from 'node:path';
import { args, launchBrowser, PASSWORD, Reader, Steps } from './harness.mjs';

const reader = await Reader.make('main');
const { work, base } = reader;
const startServer = (extra) => reader.start(extra);
const stopServer = () => reader.stop();
const setupCode = () => reader.setupCode();
const steps = new Steps();
const step = (name, body) => steps.step(name, body);
const expect = (cond, message) => steps.expect(cond, message);
const shot = (page, name) => steps.shot(page, name);
let browser;
try {
  await startServer();
  let context, page;
  ({ browser, context, page } = await launchBrowser());

  await step('first start asks for the admin password and logs in', async () => {
    await page.goto(base + '/');
    await page.waitForSelector('#page-setup:not([hidden])', { timeout: 5000 });
    await shot(page, '01-first-run');
    const code = await setupCode();
    if (code !== null) await page.fill('#setup-code', code);
    await page.fill('#setup-user', 'admin');
    await page.fill('#setup-password', PASSWORD);
    await page.fill('#setup-password2', PASSWORD);
    await page.click('#setup-submit');
    await page.waitForSelector('#nav:not([hidden])', { timeout: 5000 });
    const who = await page.textContent('#who-name');
    expect(who.includes('admin'), `logged in as '${who}'`);
    const cookies = await context.cookies();
    const s = cookies.find((c) => c.name === 'fima_session');
    expect(s && s.httpOnly && s.sameSite === 'Strict', `session cookie ${JSON.stringify(s)}`);
  });

  await step('the live view shows frames and the simulated pattern\'s payload', async () => {
    await page.goto(base + '/#live');
    await page.waitForFunction(() => Number(document.body.dataset.liveFrames || 0) >= 5, null, { timeout: 15000 });
    await page.waitForFunction(() => document.getElementById('live-payload').textContent === 'DAH-pattern', null, { timeout: 10000 });
    // The canvas holds a picture: not all one colour.
    const spread = await page.evaluate(() => {
      const c = document.getElementById('live-canvas');
      const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
      let lo = 255, hi = 0;
      for (let i = 0; i < d.length; i += 4 * 97) { lo = Math.min(lo, d[i]); hi = Math.max(hi, d[i]); }
      return hi - lo;
    });
    expect(spread > 50, `the live image has a grey spread of ${spread} only`);
    expect(await page.isHidden('#live-camera-choice'), 'one camera, yet a camera selector');
    await page.waitForFunction(() => document.getElementById('live-xyz').textContent.includes('mm'), null, { timeout: 10000 });
    await shot(page, '02-live-view');
  });

  await step('the live view draws the pose axes on the pattern', async () => {
    // The intrinsics the pose was computed with come with each frame (the simulated camera's own
    // model: no calibration is stored yet), and so do the axes projected through them.
    await page.waitForFunction(() => live.meta && live.meta.camera && live.axes.length === 3, null, { timeout: 10000 });
    // Read back the canvas along the x and y axes drawn: their colours must be there (a check
    // of the pixels, not of the code's intentions), and the origin must lie on the pattern.
    const found = await page.evaluate(() => {
      const c = document.getElementById('live-canvas');
      const ctx = c.getContext('2d');
      const want = { x: ([r, g, b]) => r > 180 && g < 120 && b < 120, y: ([r, g, b]) => g > 180 && r < 120 && b < 120 };
      const out = { camera: live.meta.camera, axes: live.axes, hits: {} };
      for (const seg of live.axes.filter((a) => a.axis !== 'z')) {
        let hits = 0, n = 0;
        for (let f = 0.55; f <= 0.96; f += 0.05, ++n) {
          const x = Math.round(seg.from[0] + f * (seg.to[0] - seg.from[0]));
          const y = Math.round(seg.from[1] + f * (seg.to[1] - seg.from[1]));
          if (want[seg.axis](ctx.getImageData(x, y, 1, 1).data)) ++hits;
        }
        out.hits[seg.axis] = [hits, n, Math.hypot(seg.to[0] - seg.from[0], seg.to[1] - seg.from[1])];
      }
      const s = live.meta.image.jpeg_width / live.meta.image.width;
      const corners = live.meta.detections[0].corners.map(([u, v]) => [u * s, v * s]);
      const o = live.axes[0].from;
      const xs = corners.map((p) => p[0]), ys = corners.map((p) => p[1]);
      out.origin_on_pattern = o[0] > Math.min(...xs) && o[0] < Math.max(...xs) && o[1] > Math.min(...ys) && o[1] < Math.max(...ys);
      return out;
    });
    expect(found.camera.camera_matrix && found.camera.camera_matrix.length === 3, `the frame's camera: ${JSON.stringify(found.camera)}`);
    for (const axis of ['x', 'y']) {
      const [hits, n, length] = found.hits[axis] || [0, 0, 0];
      expect(length > 8, `the ${axis} axis is ${length} px long`);
      expect(hits >= 0.7 * n, `the ${axis} axis colour at ${hits} of ${n} points along it: ${JSON.stringify(found.axes)}`);
    }
    expect(found.origin_on_pattern, `the axes' origin lies off the pattern: ${JSON.stringify(found.axes)}`);
    await shot(page, '02b-live-axes');
  });

  // The exposure the capture thread uses, once it has run `frames` more frames.
  const exposureInUse = async (frames) => {
    const status = async () => (await page.evaluate(async () => (await fetch('/api/status')).json())).service;
    const start = await status();
    const until = Date.now() + 10000;
    for (;;) {
      const s = await status();
      if (s.reads + s.no_reads >= start.reads + start.no_reads + frames || Date.now() > until) return s.exposure_us;
      await new Promise((r) => setTimeout(r, 100));
    }
  };

  await step('an exposure set in manual mode is stored, applied, kept by the loop and survives a restart', async () => {
    await page.goto(base + '/#camera');
    await page.waitForSelector('#set-camera-exposure_us');
    await page.selectOption('#set-camera-exposure_mode', 'manual');
    await page.fill('#set-camera-exposure_us', '1234');
    await page.click('#camera-save');
    await page.waitForFunction(() => /Applied now: .*Exposure mode.*Exposure time/.test(document.getElementById('message').textContent), null, { timeout: 5000 });
    const kept = await exposureInUse(30);
    expect(kept === 1234, `30 frames after the change the exposure in use is ${kept}`);
    await shot(page, '03-camera-saved');
    await stopServer();
    await startServer();
    await context.close();
    context = await browser.newContext({ viewport: { width: 1280, height: 900 } });
    page = await context.newPage();
    await page.goto(base + '/#camera');
    await page.waitForSelector('#page-login:not([hidden])', { timeout: 5000 });
    // A wrong password first: refused with the server's message.
    await page.fill('#login-user', 'admin');
    await page.fill('#login-password', 'not the password');
    await page.click('#login-submit');
    await page.waitForFunction(() => document.getElementById('message').textContent.includes('wrong user name or password'), null, { timeout: 5000 });
    await page.fill('#login-password', PASSWORD);
    await page.click('#login-submit');
    await page.waitForSelector('#set-camera-exposure_us', { timeout: 5000 });
    expect(await page.evaluate(() => document.getElementById('message').hidden), 'the refused login\'s message is still shown after the login');
    const value = await page.inputValue('#set-camera-exposure_us');
    expect(value === '1234', `after the restart camera.exposure_us is ${value}`);
    const mode = await page.inputValue('#set-camera-exposure_mode');
    expect(mode === 'manual', `after the restart camera.exposure_mode is ${mode}`);
    const used = await exposureInUse(30);
    expect(used === 1234, `after the restart, 30 frames on, the exposure in use is ${used}`);
    await shot(page, '04-after-restart');
  });

  const status = async () => (await page.evaluate(async () => (await fetch('/api/status')).json())).service;
  // The live view's frames until one of `width` x `height` arrives (the size the server says it
  // encoded them from: the camera's frame).
  const liveFrameOfSize = async (width, height) => {
    await page.goto(base + '/#live');
    await page.waitForFunction(([w, h]) => live.meta && live.meta.image.width === w && live.meta.image.height === h,
      [width, height], { timeout: 15000 });
    return page.evaluate(() => live.meta.image);
  };


  await step('a resolution set on the camera page applies live, is reported and survives a restart', async () => {
    // The live view's JPEGs at full size (web.stream_width is their widest), so that the picture
    // itself changes size with the camera's frames.
    // Auto exposure again (the step before left it manual at 1234 us, too dark at 640x360 for more
    // than one ArUco: read, but too few corners for a valid pose, docs/pose.md §5).
    const wide = await page.evaluate(async () => (await fetch('/api/settings', { method: 'PUT', headers: { 'Content-Type': 'application/json', 'X-CSRF-Token': session.csrf }, body: JSON.stringify({ 'web.stream_width': 1280, 'camera.exposure_mode': 'auto' }) })).status);
    expect(wide === 200, `PUT web.stream_width: ${wide}`);
    await page.goto(base + '/#live');
    await page.waitForFunction(() => live.meta && live.meta.image.jpeg_width === 1280, null, { timeout: 15000 });
    const before = await liveFrameOfSize(1280, 720);
    expect(before.jpeg_height === 720, `the live JPEG of a 1280x720 frame: ${JSON.stringify(before)}`);
    await page.goto(base + '/#camera');
    await page.waitForSelector('#set-camera-width');
    await page.waitForFunction(() => document.getElementById('camera-format').textContent.startsWith('1280 x 720'), null, { timeout: 5000 });
    await page.fill('#set-camera-width', '640');
    await page.fill('#set-camera-height', '360');
    await page.click('#camera-save');
    await page.waitForFunction(() => /Applied now: .*Image height.*Image width/.test(document.getElementById('message').textContent), null, { timeout: 10000 });
    await page.waitForFunction(() => document.getElementById('camera-format').textContent.startsWith('640 x 360'), null, { timeout: 5000 });
    await shot(page, '04b-camera-resolution');
    const after = await liveFrameOfSize(640, 360);
    expect(after.jpeg_width === 640 && after.jpeg_height === 360, `the live JPEG of a 640x360 frame: ${JSON.stringify(after)}`);
    const canvas = await page.evaluate(() => [document.getElementById('live-canvas').width, document.getElementById('live-canvas').height]);
    expect(canvas[0] === 640 && canvas[1] === 360, `the live canvas is ${canvas}`);
    // The simulated camera derives its intrinsics for the new size: the pose goes on.
    await page.waitForFunction(() => document.getElementById('live-xyz').textContent.includes('mm'), null, { timeout: 10000 });
    let s = await status();
    expect(s.camera_format.width === 640 && s.camera_format.height === 360, `status camera_format ${JSON.stringify(s.camera_format)}`);
    expect(s.frame_size.width === 640 && s.frame_size.height === 360, `status frame_size ${JSON.stringify(s.frame_size)}`);
    expect(s.pose_ok === true, `status pose ${s.pose_ok} ${s.pose_problem}`);
    await stopServer();
    await startServer();
    // The session is kept in the store: the browser stays logged in across the restart.
    await page.goto(base + '/#camera');
    await page.waitForFunction(() => document.getElementById('camera-format').textContent.startsWith('640 x 360'), null, { timeout: 10000 });
    await liveFrameOfSize(640, 360);
    s = await status();
    expect(s.camera_format.width === 640 && s.frame_size.height === 360, `after the restart: ${JSON.stringify(s)}`);
  });

  await step('the calibration wizard calibrates from simulated board views', async () => {
    const views = path.join(work, 'views');
    fs.mkdirSync(views);
    const made = spawnSync(args['board-views'], [views, '8'], { encoding: 'utf8' });
    expect(made.status === 0, `fima_board_views: ${made.stderr}`);
    const files = made.stdout.trim().split('\n');
    await page.goto(base + '/#calibration');
    await page.waitForSelector('#wizard-board');
    await page.waitForFunction(() => document.getElementById('wizard-board').value.startsWith('charuco:'));
    await page.click('#wizard-start');
    await page.setInputFiles('#wizard-upload', files);
    await page.waitForFunction((n) => document.querySelectorAll('#wizard-views tbody tr').length === n, files.length, { timeout: 20000 });
    await page.click('#wizard-compute');
    await page.waitForSelector('#wizard-rms', { timeout: 30000 });
    const text = await page.textContent('#wizard-rms');
    const rms = Number(/RMS ([0-9.]+)/.exec(text)[1]);
    expect(rms > 0 && rms < 1, `RMS ${rms}`);
    const errors = await page.$$eval('#wizard-views tbody tr td:nth-child(5)', (tds) => tds.map((t) => t.textContent));
    expect(errors.every((e) => e !== ''), `per-view errors: ${errors}`);
    await shot(page, '05-calibration-wizard');
    await page.click('#wizard-accept');
    await page.waitForFunction(() => [...document.querySelectorAll('#calibrations tbody td')].some((td) => td.textContent === 'active'), null, { timeout: 5000 });
  });

  await step('a calibration made for another size than the camera\'s gives no pose, and says why', async () => {
    // The wizard's views are 1280x720; the camera delivers 640x360 since the step before.
    await page.goto(base + '/#camera');
    await page.waitForFunction(() => document.getElementById('camera-pose').textContent.includes('was made for 1280x720'), null, { timeout: 10000 });
    const s = await status();
    expect(s.pose_ok === false && s.calibration_mismatch === true && /640x360/.test(s.pose_problem), `status: ${JSON.stringify(s)}`);
    await page.goto(base + '/#live');
    await page.waitForFunction(() => !document.getElementById('live-pose-problem').hidden && document.getElementById('live-pose-problem').textContent.includes('1280x720'), null, { timeout: 10000 });
    await page.waitForFunction(() => live.meta && live.meta.state !== 'valid_pose' && document.getElementById('live-xyz').textContent === '-', null, { timeout: 10000 });
    await shot(page, '05b-calibration-mismatch');
    // Back to the calibration's size: poses again.
    await page.goto(base + '/#camera');
    await page.waitForSelector('#set-camera-width');
    await page.fill('#set-camera-width', '1280');
    await page.fill('#set-camera-height', '720');
    await page.click('#camera-save');
    await page.waitForFunction(() => document.getElementById('camera-pose').textContent === 'computed', null, { timeout: 10000 });
    await liveFrameOfSize(1280, 720);
    await page.waitForFunction(() => document.getElementById('live-pose-problem').hidden, null, { timeout: 10000 });
    const again = await status();
    expect(again.pose_ok === true && again.calibration_mismatch === false, `status: ${JSON.stringify(again)}`);
  });

  await step('the event log filters by level and text', async () => {
    await page.goto(base + '/#logs');
    await page.selectOption('#log-level', 'info');
    await page.waitForFunction(() => document.querySelectorAll('#log-table tbody tr').length > 2, null, { timeout: 5000 });
    await page.fill('#log-search', 'applied live');
    await page.waitForFunction(() => {
      const rows = [...document.querySelectorAll('#log-table tbody tr')];
      return rows.length >= 1 && rows.every((r) => r.textContent.includes('applied live'));
    }, null, { timeout: 5000 });
    await page.fill('#log-search', '');
    await page.selectOption('#log-level', 'error');
    await page.waitForFunction(() => [...document.querySelectorAll('#log-table tbody tr td:nth-child(2)')].every((td) => td.textContent === 'error'), null, { timeout: 5000 });
    await page.selectOption('#log-level', 'info');
    await page.waitForFunction(() => document.querySelectorAll('#log-table tbody tr').length > 2, null, { timeout: 5000 });
    const reads = await page.textContent('#counters');
    expect(reads.includes('Read rate') && reads.includes('Reader fps'), 'no read statistics');
    expect(await page.isHidden('#cameras-status-box'), 'one camera, yet a table of cameras');
    // Times in the browser's own time zone, the UTC stamp on hover.
    const time = await page.evaluate(() => { const td = document.querySelector('#log-table tbody tr td'); return [td.textContent, td.title]; });
    expect(/ UTC$/.test(time[1]) && !time[0].includes('UTC') && time[0].length > 8, `the time cell: ${time}`);
    // Auto-refresh: a new event shows without a click.
    await page.check('#log-auto');
    const before = await page.evaluate(() => document.querySelectorAll('#log-table tbody tr').length);
    await page.evaluate(async () => { await fetch('/api/settings', { method: 'PUT', headers: { 'Content-Type': 'application/json', 'X-CSRF-Token': session.csrf }, body: JSON.stringify({ 'log.retention_days': 31 }) }); });
    await page.waitForFunction((n) => document.querySelectorAll('#log-table tbody tr').length > n || document.querySelector('#log-table tbody').textContent.includes('log.retention_days'), before, { timeout: 12000 });
    await page.uncheck('#log-auto');
    await shot(page, '06-logs');
  });

  await step('settings: every setting with its label, help and an input of its type; strings without quotes', async () => {
    await page.goto(base + '/#camera');
    await page.waitForSelector('#settings-table tr[data-key="log.level"]', { timeout: 5000 });
    const kinds = await page.evaluate(() => {
      const input = (key) => document.querySelector(`#settings-table tr[data-key="${key}"] td:nth-child(2) > *`);
      return { bool: input('detector.identify_by_aruco_pair').type, enumTag: input('log.level').tagName,
        number: input('camera.fps').type, text: input('camera.device').value,
        help: document.querySelector('#settings-table tr[data-key="camera.fps"] td:first-child').textContent };
    });
    expect(kinds.bool === 'checkbox' && kinds.enumTag === 'SELECT' && kinds.number === 'number', `inputs: ${JSON.stringify(kinds)}`);
    expect(!kinds.text.includes('"'), `a string shown with quotes: ${kinds.text}`);
    expect(/Frame rate|rate/i.test(kinds.help) && kinds.help.includes('camera.fps'), `the label and help: ${kinds.help}`);
    await page.selectOption('#settings-table tr[data-key="log.level"] select', 'warning');
    await page.click('#settings-table tr[data-key="log.level"] button:text("Store")');
    await page.waitForFunction(() => document.getElementById('message').textContent.includes('stored'), null, { timeout: 5000 });
    const stored = await page.evaluate(async () => (await (await fetch('/api/settings')).json()).settings.find((x) => x.key === 'log.level').value);
    expect(stored === 'warning', `log.level stored as ${stored}`);
    await page.click('#settings-table tr[data-key="log.level"] button:text("Default")');
    await page.waitForFunction(() => document.getElementById('message').textContent.includes('back to its default'), null, { timeout: 5000 });
  });

  await step('markers: a payload previews and downloads', async () => {
    await page.goto(base + '/#markers');
    await page.fill('#marker-payload', 'ST-042');
    await page.click('#marker-form button[type=submit]');
    await page.waitForFunction(() => document.getElementById('marker-img').src.startsWith('blob:'), null, { timeout: 5000 });
    const href = await page.getAttribute('#marker-pdf', 'href');
    const pdf = await page.evaluate(async (h) => (await (await fetch(h)).text()).slice(0, 4), href);
    expect(pdf === '%PDF', `the PDF link gave '${pdf}'`);
    // A preview that fails leaves nothing of the previous one to download or register, and its
    // error speaks of the form, not of command-line options.
    await page.fill('#marker-payload', 'ST-' + 'X'.repeat(40));
    await page.fill('#marker-size', '20');
    await page.click('#marker-form button[type=submit]');
    await page.waitForFunction(() => document.getElementById('message').textContent.includes('size'), null, { timeout: 5000 });
    const error = await page.textContent('#message');
    expect(!error.includes('--'), `a web user is told of command-line options: ${error}`);
    expect(await page.getAttribute('#marker-pdf', 'href') === null, 'the PDF link still points at the previous marker');
    expect(await page.isDisabled('#marker-register'), 'the previous marker can still be registered');
    expect(!(await page.getAttribute('#marker-img', 'src')), 'the previous marker is still shown');
    // The message stays in view when the page scrolls, and goes with the page.
    await page.evaluate(() => window.scrollTo(0, document.body.scrollHeight));
    const inView = await page.evaluate(() => { const r = document.getElementById('message').getBoundingClientRect(); return r.top >= 0 && r.bottom <= window.innerHeight; });
    expect(inView, 'the message scrolled out of view');
    await page.click('nav a[data-page="logs"]');
    await page.waitForFunction(() => document.getElementById('message').hidden, null, { timeout: 5000 });
    await page.click('nav a[data-page="markers"]');
    await page.waitForSelector('#marker-form');
    // Editing the form after a preview also takes the downloads away until the next preview.
    await page.fill('#marker-size', '50');
    await page.fill('#marker-payload', 'ST-042');
    await page.click('#marker-form button[type=submit]');
    await page.waitForFunction(() => document.getElementById('marker-img').src.startsWith('blob:'), null, { timeout: 5000 });
    await page.fill('#marker-payload', 'ST-043');
    expect(await page.isDisabled('#marker-register'), 'a changed payload can be registered unseen');
    await page.fill('#marker-payload', 'ST-042');
    await page.click('#marker-form button[type=submit]');
    await page.waitForFunction(() => !document.getElementById('marker-register').disabled, null, { timeout: 5000 });
    await page.click('#marker-register');
    await page.waitForFunction(() => document.querySelector('#marker-table tbody').textContent.includes('ST-042'), null, { timeout: 5000 });
    await shot(page, '07-markers');
  });

  await step('backup: a restore says what it replaces and asks first; cancelled, nothing happens', async () => {
    const backup = path.join(work, 'backup.json');
    const text = await page.evaluate(async () => (await fetch('/api/config/backup')).text());
    fs.writeFileSync(backup, text);
    const doc = JSON.parse(text);
    await page.goto(base + '/#backup');
    await page.waitForSelector('#restore-file', { state: 'attached' });
    let asked = '';
    page.once('dialog', (d) => { asked = d.message(); d.dismiss(); });
    await page.setInputFiles('#restore-file', backup);
    await page.waitForFunction(() => document.getElementById('message').textContent.includes('restore cancelled'), null, { timeout: 5000 });
    const markers = doc.markers.length;
    expect(asked.includes(`${markers} markers from the file (${markers} stored now)`) && asked.includes('calibrations from the file') &&
      asked.includes('at its next start'), `the question: ${asked}`);
    page.once('dialog', (d) => d.accept());
    await page.setInputFiles('#restore-file', backup);
    await page.waitForFunction(() => document.getElementById('message').textContent.includes('configuration restored'), null, { timeout: 5000 });
  });

  await step('users: an admin adds a viewer and changes a password; the viewer cannot change settings', async () => {
    page.on('dialog', (d) => d.accept());
    await page.goto(base + '/#users');
    await page.waitForSelector('#users-table tbody tr[data-user="admin"]', { timeout: 5000 });
    expect(await page.isDisabled('#user-delete-admin'), 'the last admin can be deleted');
    await page.fill('#user-add-name', 'operator');
    await page.fill('#user-add-password', 'viewer-pass-1');
    await page.selectOption('#user-add-role', 'viewer');
    await page.click('#user-add-submit');
    await page.waitForSelector('#users-table tbody tr[data-user="operator"]', { timeout: 5000 });
    const role = await page.inputValue('#user-role-operator');
    expect(role === 'viewer', `operator's role is ${role}`);
    await page.fill('#user-password-operator', 'viewer-pass-2');
    await page.click('#user-password-set-operator');
    await page.waitForFunction(() => document.getElementById('message').textContent.includes('password of operator changed'), null, { timeout: 5000 });
    await shot(page, '08-users');

    const viewerContext = await browser.newContext({ viewport: { width: 1280, height: 900 } });
    const v = await viewerContext.newPage();
    await v.goto(base + '/#camera');
    await v.waitForSelector('#page-login:not([hidden])', { timeout: 5000 });
    await v.fill('#login-user', 'operator');
    await v.fill('#login-password', 'viewer-pass-1'); // the old one: refused
    await v.click('#login-submit');
    await v.waitForFunction(() => document.getElementById('message').textContent.includes('wrong user name or password'), null, { timeout: 5000 });
    await v.fill('#login-password', 'viewer-pass-2');
    await v.click('#login-submit');
    await v.waitForSelector('#set-camera-width', { timeout: 5000 });
    expect(await v.isVisible('#camera-viewer-hint'), 'the viewer is not told that only an admin changes settings');
    expect(!(await v.isVisible('#camera-save')), 'the viewer sees the store button');
    expect(!(await v.isVisible('nav a[data-page="users"]')), 'the viewer sees the users page link');
    const refused = await v.evaluate(async () => {
      const r = await fetch('/api/settings', { method: 'PUT', headers: { 'Content-Type': 'application/json', 'X-CSRF-Token': session.csrf }, body: JSON.stringify({ 'camera.exposure_us': 999 }) });
      return [r.status, (await r.json()).error];
    });
    expect(refused[0] === 403, `a viewer's PUT /api/settings: ${refused}`);
    const users = await v.evaluate(async () => (await fetch('/api/users')).status);
    expect(users === 403, `a viewer's GET /api/users: ${users}`);
    await shot(v, '09-viewer-camera');
    // Calibration, markers, backup: what only an admin may do is not shown to a viewer, and the
    // page says so; what a viewer may do (read, download) is there.
    await v.goto(base + '/#calibration');
    await v.waitForSelector('#calibration-viewer-hint', { state: 'visible', timeout: 5000 });
    for (const id of ['#wizard-start', '#wizard-capture', '#wizard-upload', '#wizard-compute', '#wizard-accept',
      '#calibration-file', '#docking-save']) {
      expect(!(await v.isVisible(id)), `the viewer sees ${id} on the calibration page`);
    }
    expect(await v.isVisible('#calibrations'), 'the viewer does not see the stored calibrations');
    expect(await v.evaluate(() => document.getElementById('docking-geometry').readOnly), 'the viewer can edit the docking geometry');
    await v.goto(base + '/#markers');
    await v.waitForSelector('#markers-viewer-hint', { state: 'visible', timeout: 5000 });
    for (const id of ['#marker-register', '#marker-add-form', '#marker-csv']) {
      expect(!(await v.isVisible(id)), `the viewer sees ${id} on the markers page`);
    }
    expect(await v.isVisible('#marker-svg'), 'the viewer cannot download a marker');
    expect(!(await v.isVisible('nav a[data-page="backup"]')), 'the viewer sees the backup page link (backup and restore are admin only)');
    await shot(v, '09b-viewer-markers');
    // A viewer changes their own password, proving the current one.
    await v.click('#my-password-open');
    await v.fill('#my-password-current', 'not-the-password');
    await v.fill('#my-password-new', 'viewer-pass-3');
    await v.fill('#my-password-new2', 'viewer-pass-3');
    await v.click('#my-password-submit');
    await v.waitForFunction(() => document.getElementById('message').textContent.includes('the current password is wrong'), null, { timeout: 5000 });
    await v.fill('#my-password-current', 'viewer-pass-2');
    await v.click('#my-password-submit');
    await v.waitForFunction(() => document.getElementById('message').textContent.includes('your password is changed'), null, { timeout: 5000 });
    expect(await v.isHidden('#my-password-form'), 'the form stays open after the change');
    await v.waitForSelector('#page-login:not([hidden])', { timeout: 5000 }); // its sessions ended with the change
    const relogin = await v.evaluate(async () => (await fetch('/api/auth/login', { method: 'POST', headers: { 'Content-Type': 'application/json' }, body: JSON.stringify({ user: 'operator', password: 'viewer-pass-3' }) })).status);
    expect(relogin === 200, `a login with the new password: ${relogin}`);
    await viewerContext.close();

    // The last admin stays; the viewer goes.
    const last = await page.evaluate(async () => {
      const r = await fetch('/api/users/admin', { method: 'DELETE', headers: { 'X-CSRF-Token': session.csrf } });
      return r.status;
    });
    expect(last === 400, `deleting the last admin: ${last}`);
    await page.click('#user-delete-operator');
    await page.waitForFunction(() => !document.querySelector('#users-table tbody tr[data-user="operator"]'), null, { timeout: 5000 });
  });

  await step('two cameras: the live view switches to camera 2 (a reload keeps it), the status lists both', async () => {
    // The same store (the session stays), two simulated cameras.
    await stopServer();
    await startServer(['--camera', 'front=sim', '--camera', 'rear=sim']);
    await page.goto(base + '/#live');
    await page.waitForSelector('#live-camera-choice:not([hidden])', { timeout: 10000 });
    const options = await page.$$eval('#live-camera option', (os) => os.map((o) => `${o.value}=${o.textContent}`));
    expect(options.join(',') === '1=1: front,2=2: rear', `the camera selector: ${options}`);
    await page.waitForFunction(() => live.meta && live.meta.camera_number === 1 && live.meta.camera_name === 'front', null, { timeout: 10000 });
    await page.selectOption('#live-camera', '2');
    await page.waitForFunction(() => live.meta && live.meta.camera_number === 2 && live.meta.camera_name === 'rear' &&
      document.getElementById('live-camera-name').textContent === '2 rear', null, { timeout: 10000 });
    // Camera 2's frames keep coming, and no frame of camera 1 among them.
    const start = await page.evaluate(() => live.frames);
    const seen = await page.evaluate((n) => new Promise((resolve) => {
      const cameras = new Set();
      const t = setInterval(() => {
        if (live.meta) cameras.add(live.meta.camera_number);
        if (live.frames >= n + 3) { clearInterval(t); resolve([...cameras]); }
      }, 20);
    }), start);
    expect(seen.length === 1 && seen[0] === 2, `cameras shown after the switch: ${seen}`);
    await page.waitForFunction(() => document.getElementById('live-payload').textContent === 'DAH-pattern', null, { timeout: 10000 });
    await shot(page, '10-live-camera-2');
    await page.reload();
    await page.waitForFunction(() => live.meta && live.meta.camera_number === 2 && document.getElementById('live-camera').value === '2', null, { timeout: 10000 });
    // A camera the reader does not run: no WebSocket (400 before the upgrade).
    const third = await page.evaluate(() => new Promise((resolve) => {
      const w = new WebSocket(`ws://${location.host}/api/live?camera=3`);
      w.onopen = () => { w.close(); resolve('opened'); };
      w.onclose = () => resolve('refused');
    }));
    expect(third === 'refused', `a live view of camera 3: ${third}`);
    await page.goto(base + '/#logs');
    await page.waitForSelector('#cameras-status tbody tr[data-camera="2"]', { timeout: 5000 });
    const rows = await page.$$eval('#cameras-status tbody tr', (trs) => trs.map((tr) => [...tr.cells].map((td) => td.textContent)));
    expect(rows.length === 2 && rows[0][0] === '1: front' && rows[1][0] === '2: rear', `the cameras' rows: ${JSON.stringify(rows)}`);
    for (const r of rows) {
      expect(r[2].startsWith('reading') && Number(r[3]) > 0 && /ms$/.test(r[4]) && r[8] === 'none', `a camera's row: ${JSON.stringify(r)}`);
    }
    expect(!(await page.textContent('#counters')).includes('Reader fps'), 'camera 1\'s figures are still shown as the reader\'s');
    await shot(page, '11-status-two-cameras');
  });

  await step('two cameras: the camera page sets camera 2\'s exposure alone; the calibration page is camera 2\'s', async () => {
    const settingOf = (k, key) => page.evaluate(async ([k, key]) =>
      (await (await fetch(`/api/settings?camera=${k}`)).json()).settings.find((x) => x.key === key).value, [k, key]);
    const front = await settingOf(1, 'camera.exposure_us');
    await page.goto(base + '/#camera');
    await page.waitForSelector('#settings-camera-choice:not([hidden])', { timeout: 5000 });
    // The live view's choice (camera 2, the step before) is this page's too.
    await page.waitForFunction(() => document.getElementById('settings-camera').value === '2' &&
      document.getElementById('settings-camera-note').textContent.startsWith('camera 2 (rear)\'s own'), null, { timeout: 5000 });
    const options = await page.$$eval('#settings-camera option', (os) => os.map((o) => o.textContent));
    expect(options.join(',') === '1: front,2: rear', `the camera page's selector: ${options}`);
    await page.selectOption('#settings-camera', '1');
    await page.waitForFunction(() => document.getElementById('settings-camera-note').textContent.startsWith('camera 1 (front)') &&
      document.getElementById('set-web-stream_fps'), null, { timeout: 5000 });
    await page.selectOption('#settings-camera', '2');
    await page.waitForFunction(() => document.getElementById('settings-camera-note').textContent.startsWith('camera 2 (rear)') &&
      document.getElementById('set-camera-exposure_us') && !document.getElementById('set-web-stream_fps'), null, { timeout: 5000 });
    await page.selectOption('#set-camera-exposure_mode', 'manual');
    await page.fill('#set-camera-exposure_us', '2345');
    await page.click('#camera-save');
    await page.waitForFunction(() => /Stored for camera 2 \(rear\)\. Applied now: .*Exposure time/.test(document.getElementById('message').textContent), null, { timeout: 5000 });
    const rear = await settingOf(2, 'camera.exposure_us');
    const frontAfter = await settingOf(1, 'camera.exposure_us');
    expect(rear === 2345 && frontAfter === front && front !== 2345, `camera.exposure_us: camera 2 ${rear}, camera 1 ${frontAfter} (was ${front})`);
    // Applied to camera 2's capture (manual: the loop keeps it), not to camera 1's.
    await page.waitForFunction(async () => {
      const c = (await (await fetch('/api/status')).json()).service.cameras;
      return c[1].exposure_us === 2345 && c[0].exposure_us !== 2345;
    }, null, { timeout: 5000, polling: 200 });
    await shot(page, '12-camera-2-settings');
    // The calibration page: the same selector and choice; camera 2 has no calibration, camera 1
    // the wizard's of the steps before.
    await page.goto(base + '/#calibration');
    await page.waitForSelector('#calibration-camera-choice:not([hidden])', { timeout: 5000 });
    await page.waitForFunction(() => document.getElementById('calibration-camera').value === '2' &&
      document.getElementById('calibrations-heading').textContent === 'Stored calibrations of camera 2 (rear)' &&
      document.getElementById('wizard-capture').textContent === 'Capture from camera 2 (rear)', null, { timeout: 5000 });
    expect(await page.$$eval('#calibrations tbody tr', (trs) => trs.length) === 0, 'camera 2 lists calibrations of its own');
    await shot(page, '13-calibration-camera-2');
    await page.selectOption('#calibration-camera', '1');
    await page.waitForFunction(() => [...document.querySelectorAll('#calibrations tbody tr')].some((tr) =>
      tr.dataset.camera === '1' && tr.textContent.includes('active')), null, { timeout: 5000 });
  });
} catch (e) {
  steps.failed('setup', e);
}
await steps.finish([browser], [reader]);
