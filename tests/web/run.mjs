// Browser tests of the jointlab web UI: the real `jointlab serve` on a free loopback port with a
// temporary database, driven in Debian's headless Chromium by playwright-core (never a
// downloaded browser). A screenshot of every page goes to --out.
//
//   node tests/web/run.mjs --binary build/jointlab --web web --out build/test-output/web \
//        [--seed build/tests/seed_jobs] [--jobs 10000]
//
// No test fails on a time: the first-screen time with 10 000 jobs is measured and reported
// (first-screen.json in --out), never asserted.
import { test, before, after } from 'node:test';
import assert from 'node:assert/strict';
import { spawn, spawnSync } from 'node:child_process';
import fs from 'node:fs';
import os from 'node:os';
import path from 'node:path';
import { chromium } from 'playwright-core';

const args = Object.fromEntries(
  process.argv.slice(2).reduce((acc, a, i, all) => (a.startsWith('--') ? [...acc, [a.slice(2), all[i + 1]]] : acc), []),
);
const BINARY = path.resolve(args.binary || 'build/jointlab');
const WEB = path.resolve(args.web || 'web');
const OUT = path.resolve(args.out || 'build/test-output/web');
const SEED = args.seed ? path.resolve(args.seed) : '';
const SEED_JOBS = Number(args.jobs || 10000);
const CHROMIUM = process.env.JOINTLAB_CHROMIUM || '/usr/bin/chromium';
const WAIT_MS = 180_000; // generous: these wait for things to happen, they never assert how fast

fs.mkdirSync(OUT, { recursive: true });
const TMP = fs.mkdtempSync(path.join(os.tmpdir(), 'jointlab_web_'));

// --- the server -------------------------------------------------------------------------------

async function startServer(name, { workers = 2, dbDir = path.join(TMP, name), extra = [] } = {}) {
  fs.mkdirSync(dbDir, { recursive: true });
  const portFile = path.join(dbDir, 'port');
  fs.rmSync(portFile, { force: true });
  const log = fs.openSync(path.join(OUT, `server-${name}.log`), 'w');
  const proc = spawn(BINARY, ['serve', '--db', path.join(dbDir, 'jointlab.db'), '--listen', '127.0.0.1:0', '--port-file', portFile,
    '--workers', String(workers), '--web-dir', WEB, ...extra], { stdio: ['ignore', log, log] });
  let exited = false;
  proc.on('exit', () => { exited = true; });
  const t0 = Date.now();
  while (!fs.existsSync(portFile)) {
    if (exited) throw new Error(`jointlab serve exited; see ${OUT}/server-${name}.log`);
    if (Date.now() - t0 > 60_000) throw new Error('jointlab serve did not start');
    await sleep(50);
  }
  const base = `http://127.0.0.1:${fs.readFileSync(portFile, 'utf8').trim()}`;
  return {
    base,
    async stop() {
      if (exited) return;
      proc.kill('SIGTERM');
      const until = Date.now() + 20_000;
      while (!exited && Date.now() < until) await sleep(50);
      if (!exited) proc.kill('SIGKILL');
    },
  };
}

const sleep = (ms) => new Promise((r) => setTimeout(r, ms));

async function apiJson(base, p, init = {}) {
  const res = await fetch(base + p, { ...init, headers: { 'Content-Type': 'application/json', ...(init.headers || {}) } });
  const text = await res.text();
  let body = null;
  try {
    body = JSON.parse(text);
  } catch {
    body = text;
  }
  return { status: res.status, body };
}

async function submit(base, spec) {
  const r = await apiJson(base, '/api/v1/jobs', { method: 'POST', body: JSON.stringify(spec) });
  assert.equal(r.status, 202, JSON.stringify(r.body));
  return r.body.id;
}

async function waitJob(base, id, pred = (j) => ['succeeded', 'failed', 'cancelled'].includes(j.status)) {
  const until = Date.now() + WAIT_MS;
  for (;;) {
    const r = await apiJson(base, `/api/v1/jobs/${id}`);
    if (r.status === 200 && pred(r.body)) return r.body;
    if (Date.now() > until) throw new Error(`job ${id} is still ${r.body.status}`);
    await sleep(100);
  }
}

// --- the browser ------------------------------------------------------------------------------

let ctx;
let server;
const problems = [];

async function newPage() {
  const page = await ctx.newPage();
  page.on('pageerror', (e) => problems.push(`page error: ${e.message}`));
  page.on('console', (m) => {
    // A refused request is reported by the browser itself; the page handles those.
    if (m.type() === 'error' && !/Failed to load resource/.test(m.text())) problems.push(`console: ${m.text()}`);
  });
  return page;
}

async function shot(page, name) {
  // Every picture decoded first, so that a full-page screenshot shows them all.
  await page.evaluate(() => Promise.all([...document.images].map((i) => (i.complete ? i.decode().catch(() => {}) : null))));
  await page.screenshot({ path: path.join(OUT, `${name}.png`), fullPage: true });
}

/** Resolves when every <img> of the selector has loaded (a decoded, non-empty picture). */
async function imagesLoaded(page, selector) {
  await page.waitForFunction((sel) => {
    const imgs = [...document.querySelectorAll(sel)];
    return imgs.length > 0 && imgs.every((i) => i.complete && i.naturalWidth > 0);
  }, selector, { timeout: WAIT_MS });
  return page.$$eval(selector, (imgs) => imgs.map((i) => ({ name: i.dataset.plot, w: i.naturalWidth, h: i.naturalHeight })));
}

before(async () => {
  assert.ok(fs.existsSync(CHROMIUM), `${CHROMIUM} is missing (Debian package chromium; scripts/setup.sh installs it)`);
  server = await startServer('ui');
  const userDataDir = fs.mkdtempSync(path.join(TMP, 'chromium-'));
  ctx = await chromium.launchPersistentContext(userDataDir, {
    executablePath: CHROMIUM,
    headless: true,
    args: ['--headless', '--no-sandbox', '--disable-gpu', '--disable-quic', '--no-first-run', '--disable-background-networking',
      '--disable-component-update', '--disable-sync'],
    viewport: { width: 1440, height: 900 },
  });
  ctx.setDefaultTimeout(WAIT_MS);
});

after(async () => {
  if (ctx) await ctx.close();
  if (server) await server.stop();
  fs.rmSync(TMP, { recursive: true, force: true });
});

// Shared between the tests, in order.
const jobs = {};

test('the jobs page shows an empty server, live', async () => {
  const page = await newPage();
  await page.goto(server.base + '/');
  await page.waitForSelector('#jobs-table');
  await page.waitForSelector('#live[data-mode="live"]');
  assert.match(await page.textContent('#jobs-table tbody'), /No jobs yet/);
  await shot(page, '01-jobs-empty');
  await page.close();
});

test('the form offers the catalogue metrics, says which thresholds a type change removes, and shows a reference only where the job uses one', async () => {
  const page = await newPage();
  await page.goto(server.base + '/#/new');
  await page.waitForSelector('#new-job');
  await page.selectOption('#f-type', 'experiment');
  // The form starts from no spec of its own: the type and a name; every field shows the
  // server's default as its placeholder.
  await page.focus('#spec-json');
  assert.deepEqual(JSON.parse(await page.inputValue('#spec-json')), { type: 'experiment', name: '' });
  const defaults = (await apiJson(server.base, '/api/v1/spec-defaults')).body;
  assert.equal(await page.getAttribute('#f-rknn-iterations', 'placeholder'), String(defaults.experiment.rknn.iterations));
  await page.fill('#spec-json', JSON.stringify({ type: 'experiment', name: '', thresholds: { tracking_settled_max_error_deg: 0.025, rknn_accuracy: 0.96 } }));
  await page.waitForFunction(() => document.querySelectorAll('#thresholds-rows .threshold').length === 2);
  // The threshold metric list is the catalogue's for the type (GET /api/v1/openapi.json).
  const doc = (await apiJson(server.base, '/api/v1/openapi.json')).body;
  const want = doc['x-jointlab-metrics'].filter((m) => (m.job_types || []).includes('experiment')).map((m) => m.name).sort();
  const offered = await page.$$eval('#metric-names option', (os) => os.map((o) => o.value).sort());
  assert.deepEqual(offered, want);
  // Those thresholds (experiment) are not reported by a train_controller job: removed, and said.
  await page.selectOption('#f-type', 'train_controller');
  await page.waitForSelector('#type-note:has-text("Removed the thresholds on")');
  await page.focus('#spec-json');
  const spec = JSON.parse(await page.inputValue('#spec-json'));
  assert.deepEqual(Object.keys(spec.thresholds || {}), []);
  // An identification of a dataset has no reference card; of the plant it has.
  await page.selectOption('#f-type', 'identify');
  assert.equal(await page.isVisible('#sec-reference'), true);
  await page.selectOption('[data-path="data.kind"]', 'dataset');
  await page.waitForSelector('#sec-reference', { state: 'hidden' });
  await page.selectOption('[data-path="data.kind"]', 'plant');
  await page.waitForSelector('#sec-reference', { state: 'visible' });
  await page.close();
});

test('a job submitted from the form shows its progress bar moving, then finishes', async () => {
  const page = await newPage();
  await page.goto(server.base + '/#/new');
  await page.waitForSelector('#new-job');
  await page.selectOption('#f-type', 'experiment');
  await page.fill('#f-name', 'ui form experiment');
  await page.fill('#f-rknn-iterations', '2000');
  await page.fill('#f-controller-iterations', '150');
  // The JSON editor for what the form has no field for: a tolerance that never stops early.
  // (The editor follows the form a moment after typing stops, at once when it gets the focus.)
  await page.focus('#spec-json');
  const spec = JSON.parse(await page.inputValue('#spec-json'));
  assert.equal(spec.rknn.iterations, 2000);
  spec.rknn.tolerance = 1e-30;
  await page.fill('#spec-json', JSON.stringify(spec, null, 2));
  await page.waitForFunction(() => document.querySelector('#json-status').textContent === 'valid JSON');
  await shot(page, '02-new-job');
  await page.click('#submit-job');
  await page.waitForURL(/#\/job\/[0-9a-z]+$/);
  jobs.form = page.url().split('/').pop();

  // The jobs table: the row's progress bar moves while the job runs (server-sent events).
  await page.goto(server.base + '/#/jobs');
  const row = `#jobs-table tr[data-id="${jobs.form}"]`;
  await page.waitForSelector(row);
  const seen = new Set();
  let shotTaken = false;
  const until = Date.now() + WAIT_MS;
  for (;;) {
    const state = await page.$eval(row, (tr) => ({ status: tr.dataset.status, fraction: tr.querySelector('.progress')?.dataset.fraction ?? 'done', text: tr.querySelector('.progress-text')?.textContent || '' }));
    if (state.status === 'running' && state.fraction) {
      seen.add(state.fraction);
      if (!shotTaken && Number(state.fraction) > 0.1) {
        await shot(page, '03-jobs-running');
        shotTaken = true;
      }
    }
    if (state.status === 'succeeded') break;
    assert.ok(!['failed', 'cancelled'].includes(state.status), `the job ${state.status}`);
    assert.ok(Date.now() < until, 'the job did not finish');
    await sleep(50);
  }
  assert.ok(seen.size >= 3, `the progress bar took ${seen.size} positions: ${[...seen].join(', ')}`);
  const values = [...seen].map(Number);
  assert.ok(Math.max(...values) > Math.min(...values), 'the bar moved forward');
  // The finished row carries the key figures and the threshold verdict.
  await page.waitForSelector(`${row} td[data-metric="rknn_accuracy"]`);
  await shot(page, '04-jobs-finished');
  await page.close();
});

test('the job page shows the metrics beside the paper and every plot loads', async () => {
  const page = await newPage();
  await page.goto(`${server.base}/#/job/${jobs.form}`);
  await page.waitForSelector('#paper-table');
  const doc = (await apiJson(server.base, `/api/v1/jobs/${jobs.form}`)).body;
  assert.ok(doc.plots.length >= 4, 'an experiment has 4 standard plots');
  const loaded = await imagesLoaded(page, '#plots img[data-plot]');
  assert.deepEqual(loaded.map((p) => p.name).sort(), doc.plots.map((p) => p.name).sort());
  for (const p of loaded) assert.deepEqual([p.w, p.h], [1200, 600]);
  assert.match(await page.textContent('#paper-table'), /0\.016 deg/);
  // The RKNN beside the linear model, the one the controller went through and the guard's verdict.
  const used = { rknn: /RKNN \(used\)/, linear_rknn: /linear OE\(\d\) \(used\)/, joint: /grey-box joint \(used\)/ }[doc.reports.model.kind];
  assert.match(await page.textContent('#experiment-models thead'), used);
  assert.match(await page.textContent('#experiment-models tbody'), /hold-out RMSE/);
  assert.equal(await page.textContent('#model-statement'), doc.reports.model.statement);
  assert.match(await page.textContent('#guard-reason'), /^Guard: (applied|not applied)/);
  assert.ok(await page.$('#trajectories a[href$="format=csv"]'));
  assert.ok(await page.$('#models a[href^="/api/v1/models/"]'));
  // An identified model (the linear one too) trains a controller; only a controller drives the joint.
  const uses = await page.$$eval('#models tbody tr', (rows) => rows.map((r) => [r.querySelector('th').textContent, r.querySelector('td:last-child a').getAttribute('href')]));
  assert.deepEqual(uses.map(([k]) => k), ['rknn', 'controller', 'linear_rknn', 'joint']);
  for (const [kind, link] of uses) assert.match(link, kind === 'controller' ? /type=simulate/ : /type=train_controller/, kind);
  // Every model downloads as ONNX and C (the server names the file).
  const exports = await page.$$eval('#models tbody tr', (rows) => rows.map((r) => [...r.querySelectorAll('a.export')].map((a) => a.getAttribute('href'))));
  assert.deepEqual(exports.map((e) => e.length), [3, 3, 3, 3]);
  for (const [row, name] of [[1, 'controller'], [2, 'model'], [3, 'model']]) {
    for (const href of exports[row]) {
      const r = await fetch(server.base + href);
      assert.equal(r.status, 200, href);
      assert.match(r.headers.get('content-disposition'), new RegExp(`^attachment; filename="${name}-[0-9a-z]+(-c-(double|float)\\.tar|-onnx-double\\.tar|\\.onnx)"$`), href);
    }
  }
  assert.match(await page.getAttribute('#run-again', 'href'), /#\/new\?from=/);
  // Interactive charts from the trajectories' JSON: signals and errors in degrees, a hover
  // read-out with the unit, zoom by dragging.
  await page.waitForSelector('#chart-signals .uplot');
  await page.waitForSelector('#chart-error .uplot');
  assert.ok(Number(await page.getAttribute('#chart-signals', 'data-series')) >= 4);
  assert.ok(Number(await page.getAttribute('#chart-signals', 'data-points')) > 1000);
  const over = await page.$('#chart-signals .u-over');
  await over.scrollIntoViewIfNeeded();
  const box = await over.boundingBox();
  await page.mouse.move(box.x + box.width * 0.4, box.y + box.height * 0.5);
  await page.mouse.move(box.x + box.width * 0.5, box.y + box.height * 0.5, { steps: 3 });
  assert.match(await page.textContent('#chart-signals .u-legend'), /deg/);
  await page.mouse.down();
  await page.mouse.move(box.x + box.width * 0.6, box.y + box.height * 0.5, { steps: 4 });
  await page.mouse.up();
  // The two charts are linked: the zoom of one is the other's, and so is the hover.
  await page.waitForFunction(() => {
    const a = document.querySelector('#chart-signals'), b = document.querySelector('#chart-error');
    return a && b && a.dataset.xmin && a.dataset.xmin === b.dataset.xmin && a.dataset.xmax === b.dataset.xmax;
  });
  const span = await page.$eval('#chart-error', (e) => Number(e.dataset.xmax) - Number(e.dataset.xmin));
  const whole = await page.$eval('#chart-signals', (e) => Number(e.dataset.points));
  assert.ok(span > 0 && span < whole * 1e-3 * 0.5, `the error chart zoomed with the signals chart: ${span} s`);
  await page.mouse.move(box.x + box.width * 0.3, box.y + box.height * 0.5, { steps: 2 });
  await page.waitForFunction(() => {
    const c = document.querySelector('#chart-error .u-cursor-x');
    return c && !c.classList.contains('u-off') && getComputedStyle(c).display !== 'none';
  });
  await shot(page, '05b-job-charts');
  // The parameters the run changed, against the defaults of an experiment job.
  await page.waitForSelector('#parameters-table tr[data-path="rknn.iterations"]');
  const iters = await page.$$eval('#parameters-table tr[data-path="rknn.iterations"] td', (tds) => tds.map((t) => t.textContent));
  assert.deepEqual(iters, ['2000', '500']);
  const paths = await page.$$eval('#parameters-table tbody tr', (trs) => trs.map((t) => t.dataset.path));
  assert.ok(!paths.includes('name') && !paths.includes('plant.J_A'), `only changed fields: ${paths}`);
  await imagesLoaded(page, '#ci img.badge-img');
  await shot(page, '05-job');
  // "Run again with changes" opens the form with this job's spec.
  await page.click('#run-again');
  await page.waitForSelector('#new-job');
  assert.equal(await page.inputValue('#f-rknn-iterations'), '2000');
  assert.match(await page.inputValue('#f-name'), /ui form experiment \(again\)/);
  await page.close();
});

test('two jobs compared side by side', async () => {
  jobs.quick = await submit(server.base, { type: 'experiment', name: 'ui quick experiment', rknn: { iterations: 200 }, controller: { iterations: 40 }, thresholds: { rknn_accuracy: 0.99 } });
  await waitJob(server.base, jobs.quick);
  const page = await newPage();
  await page.goto(server.base + '/#/jobs');
  for (const id of [jobs.form, jobs.quick]) await page.check(`#jobs-table tr[data-id="${id}"] input[type=checkbox]`);
  await page.click('#compare-selected');
  await page.waitForSelector('#compare-table');
  const cols = await page.$$eval('#compare-table thead th.job-col', (ths) => ths.length);
  assert.equal(cols, 2);
  const deltas = await page.$$eval('#compare-table .delta', (els) => els.length);
  assert.ok(deltas > 5, `differences shown (${deltas})`);
  // What the specs change, first; no seed spread is known, so no difference is coloured.
  const changed = await page.$$eval('#compare-params-table tbody tr', (trs) => trs.map((t) => t.dataset.path));
  assert.ok(changed.includes('rknn.iterations') && changed.includes('controller.iterations'), `parameters: ${changed}`);
  assert.ok(!changed.includes('plant.J_A'), 'only what differs');
  assert.equal(await page.$$eval('#compare-table .delta.good, #compare-table .delta.bad', (els) => els.length), 0);
  // A ratio differs in percentage points.
  assert.match(await page.textContent('#compare-table tr[data-metric="rknn_accuracy"]'), / pt/);
  const visible = () => page.$$eval('#compare-table tbody tr', (trs) => trs.filter((t) => t.offsetParent !== null).length);
  const all = await visible();
  await page.check('#differences-only');
  const differing = await visible();
  assert.ok(differing > 0 && differing < all, `differences only: ${differing} of ${all} rows`);
  const loaded = await imagesLoaded(page, '#compare-plots img[data-plot]');
  assert.equal(loaded.length, 8);
  await shot(page, '06-compare');
  await page.close();
});

test('runs that differ only in their seeds colour what lies outside their spread', async () => {
  const seedRun = (seed) => submit(server.base, { type: 'experiment', name: `ui seed ${seed} experiment`, rknn: { iterations: 200, seed }, controller: { iterations: 40, seed }, thresholds: { rknn_accuracy: 0.99 } });
  jobs.quick2 = await seedRun(2);
  jobs.quick3 = await seedRun(3);
  await waitJob(server.base, jobs.quick2);
  await waitJob(server.base, jobs.quick3);
  const page = await newPage();
  // Two seeds say too little: every difference grey, and the legend says why.
  await page.goto(`${server.base}/#/compare?ids=${jobs.quick},${jobs.quick2},${jobs.form}`);
  await page.waitForSelector('#compare-table');
  assert.match(await page.textContent('#compare-legend'), /only 2 of the runs differ from it only in their seeds, too few/);
  assert.equal(await page.$$eval('#compare-table .delta.good, #compare-table .delta.bad', (els) => els.length), 0);
  await shot(page, '06a-compare-two-seeds');
  // Three: the spread is known and what lies outside it is coloured.
  await page.goto(`${server.base}/#/compare?ids=${jobs.quick},${jobs.quick2},${jobs.quick3},${jobs.form}`);
  await page.waitForFunction(() => /3 of the runs differ/.test((document.querySelector('#compare-legend') || {}).textContent || ''));
  const seedCol = await page.$$eval('#compare-table tbody tr', (trs) => trs.flatMap((t) => [t.children[2], t.children[3]].map((c) => c && c.querySelector('.delta'))).filter(Boolean).map((d) => d.className));
  assert.ok(seedCol.length > 5 && seedCol.every((c) => /neutral|same/.test(c)), `the seed runs' differences are grey: ${[...new Set(seedCol)]}`);
  const coloured = await page.$$eval('#compare-table tbody tr', (trs) => trs.map((t) => t.children[4].querySelector('.delta')).filter((d) => d && /good|bad/.test(d.className)).length);
  assert.ok(coloured > 0, 'the run with other parameters is coloured where outside the spread');
  const changed = await page.$$eval('#compare-params-table tbody tr', (trs) => trs.map((t) => t.dataset.path));
  assert.equal(changed[changed.length - 1].endsWith('seed'), true, `seeds last: ${changed}`);
  // Every run overlaid on one axis per quantity.
  for (const q of ['tracking', 'model', 'objective-rknn']) {
    await page.waitForSelector(`#compare-overlays [data-overlay="${q}"] .uplot`);
    assert.equal(await page.getAttribute(`#compare-overlays [data-overlay="${q}"]`, 'data-series'), '4', q);
  }
  // The overlay zooms: a drag across a third of it narrows the time shown.
  const ov = '#compare-overlays [data-overlay="tracking"]';
  const before = await page.$eval(ov, (e) => Number(e.dataset.xmax) - Number(e.dataset.xmin));
  const area = await page.$(`${ov} .u-over`);
  await area.scrollIntoViewIfNeeded();
  const b = await area.boundingBox();
  await page.mouse.move(b.x + b.width * 0.3, b.y + b.height / 2);
  await page.mouse.down();
  await page.mouse.move(b.x + b.width * 0.6, b.y + b.height / 2, { steps: 5 });
  await page.mouse.up();
  await page.waitForFunction((sel) => {
    const e = document.querySelector(sel);
    return e && Number(e.dataset.xmax) - Number(e.dataset.xmin) > 0;
  }, ov);
  const after = await page.$eval(ov, (e) => Number(e.dataset.xmax) - Number(e.dataset.xmin));
  assert.ok(after < before * 0.5, `zoomed from ${before} s to ${after} s`);
  await shot(page, '06b-compare-seeds');
  await page.close();
});

test('runs in other units are overlaid on charts of their own, never on one axis', async () => {
  // A linear axis in metres (shown in mm) beside the experiment's joint (deg).
  const rows = Array.from({ length: 600 }, (_, k) => {
    const t = k * 1e-3;
    const u = 0.002 * Math.sin(6 * t);
    return `${t.toFixed(3)},${u},${0.97 * u}`;
  });
  const up = await fetch(`${server.base}/api/v1/datasets?name=axis%20in%20metres&unit=m`, { method: 'POST', headers: { 'Content-Type': 'text/csv' }, body: `t,u,y\n${rows.join('\n')}\n` });
  assert.equal(up.status, 201);
  const ds = (await up.json()).id;
  const metres = await submit(server.base, { type: 'identify', name: 'ui identify in metres', data: { kind: 'dataset', id: ds }, rknn: { iterations: 5 } });
  assert.equal((await waitJob(server.base, metres)).status, 'succeeded');
  const page = await newPage();
  await page.goto(`${server.base}/#/compare?ids=${jobs.quick},${metres}`);
  const deg = '#compare-overlays [data-overlay="model"]';
  const mm = '#compare-overlays [data-overlay="model-mm"]';
  await page.waitForSelector(`${mm} .uplot`);
  await page.waitForSelector(`${deg} .uplot`);
  assert.equal(await page.getAttribute(deg, 'data-unit'), 'deg');
  assert.equal(await page.getAttribute(mm, 'data-unit'), 'mm');
  assert.equal(await page.getAttribute(deg, 'data-series'), '1');
  assert.equal(await page.getAttribute(mm, 'data-series'), '1');
  assert.match(await page.textContent(deg), /\[deg\]/);
  assert.match(await page.textContent(mm), /\[mm\]/);
  assert.doesNotMatch(await page.textContent(deg), /ui identify in metres/);
  // An accuracy just under 1 is never shown as 100 %.
  const shown = await page.evaluate(async () => {
    const f = await import('/js/format.js');
    return [0.99984, 1, 0.5].map((v) => f.metricValue('rknn_accuracy', v));
  });
  assert.deepEqual(shown, ['99.98 %', '100 %', '50 %']);
  await shot(page, '06b-compare-units');
  await page.close();
});

test('a parameter diff of two jobs that differ in one field shows exactly that field', async () => {
  const a = await submit(server.base, { type: 'simulate', name: 'ui one field a', reference: { duration: 1.0 } });
  const b = await submit(server.base, { type: 'simulate', name: 'ui one field b', reference: { duration: 1.5 } });
  await waitJob(server.base, a);
  await waitJob(server.base, b);
  const page = await newPage();
  await page.goto(`${server.base}/#/compare?ids=${a},${b}`);
  await page.waitForSelector('#compare-params-table');
  const rows = await page.$$eval('#compare-params-table tbody tr', (trs) => trs.map((t) => [t.dataset.path, ...[...t.querySelectorAll('td')].map((d) => d.textContent)]));
  assert.deepEqual(rows, [['reference.duration', '1', '1.5']]);
  await page.close();
});

test('every page fits a phone (390x844) and the jobs table its card at 1400x900', async () => {
  const page = await newPage();
  await page.setViewportSize({ width: 1400, height: 900 });
  await page.goto(server.base + '/#/jobs');
  await page.waitForSelector('#jobs-table tbody tr[data-id]');
  const fit = await page.evaluate(() => {
    const t = document.querySelector('#jobs-table');
    return { table: t.scrollWidth, card: t.closest('.table-wrap').clientWidth };
  });
  assert.ok(fit.table <= fit.card, `the jobs table (${fit.table} px) fits its card (${fit.card} px)`);
  await page.setViewportSize({ width: 390, height: 844 });
  const pages = [
    ['jobs', '/#/jobs', '#jobs-table tbody tr[data-id]'],
    ['job', `/#/job/${jobs.form}`, '#charts .uplot'],
    ['compare', `/#/compare?ids=${jobs.quick},${jobs.form}`, '#compare-overlays .uplot'],
    ['new', '/#/new', '#new-job'],
    ['datasets', '/#/datasets', '#datasets-table, table'],
  ];
  for (const [name, url, ready] of pages) {
    await page.goto(server.base + url);
    await page.waitForSelector(ready);
    await page.waitForTimeout(300);
    const width = await page.evaluate(() => document.documentElement.scrollWidth);
    const wide = await page.evaluate(() => [...document.querySelectorAll('body *')]
      .filter((e) => e.getBoundingClientRect().right > window.innerWidth + 1 && !e.closest('.table-wrap, .uplot-box, pre'))
      .slice(0, 5).map((e) => `${e.tagName.toLowerCase()}${e.id ? '#' + e.id : ''}.${e.className}`));
    assert.ok(width <= 390, `${name}: the page is ${width} px wide at 390: ${wide.join(', ')}`);
    if (name === 'jobs') {
      // Each job is a card: nothing scrolls sideways inside the table's card, every figure shown
      // lies on the screen with its label.
      const cards = await page.evaluate(() => {
        const wrap = document.querySelector('#jobs-table').closest('.table-wrap');
        const cells = [...document.querySelectorAll('#jobs-table tbody td[data-metric]')];
        return {
          scroll: wrap.scrollWidth - wrap.clientWidth,
          cells: cells.length,
          off: cells.filter((c) => c.getBoundingClientRect().right > window.innerWidth + 1).length,
          labelled: cells.filter((c) => getComputedStyle(c, '::before').content.includes(':')).length,
        };
      });
      assert.equal(cards.scroll, 0, 'the jobs table does not scroll sideways on a phone');
      assert.ok(cards.cells > 0 && cards.off === 0, `every figure on the screen: ${JSON.stringify(cards)}`);
      assert.equal(cards.labelled, cards.cells, 'every figure carries its label');
    }
    // Every other table is stacked cards too: none scrolls sideways inside its card, and every
    // cell with a value lies on the screen.
    const tables = await page.evaluate(() => [...document.querySelectorAll('.table-wrap')].filter((w) => w.offsetParent !== null).map((w) => ({
      id: (w.querySelector('table') || {}).id || (w.querySelector('table') || {}).className,
      scroll: w.scrollWidth - w.clientWidth,
      off: [...w.querySelectorAll('tbody td, tbody th')].filter((c) => c.textContent.trim() && c.getBoundingClientRect().right > window.innerWidth + 1).length,
    })));
    if (name !== 'new') assert.ok(tables.length > 0, `${name}: tables on the page`);
    for (const t of tables) assert.ok(t.scroll <= 1 && t.off === 0, `${name}: table ${t.id} fits the phone: ${JSON.stringify(t)}`);
    const first = await page.$('.table-wrap:not(:has(table.jobs))');
    if (first) await first.screenshot({ path: path.join(OUT, `phone-${name}-table.png`) });
    await shot(page, `phone-${name}`);
  }
  await page.close();
});

test('a job whose spec holds a 25 000-sample record opens "run again" (measured, not asserted)', async () => {
  const n = 25000;
  const u = Array.from({ length: n }, (_, k) => 0.01 * Math.sin(k * 0.002));
  const y = u.map((v, k) => (k ? u[k - 1] : 0));
  const id = await submit(server.base, { type: 'identify', name: 'ui big record', data: { kind: 'samples', dt: 0.001, u, y }, rknn: { structure: 'linear_rknn', iterations: 5 } });
  await waitJob(server.base, id);
  const page = await newPage();
  await page.goto(`${server.base}/#/job/${id}`);
  await page.waitForSelector('#run-again');
  await page.waitForSelector('#chart-signals .uplot'); // its charts drawn, as when a user clicks
  // Timed in the page: from the click to the first frame painted with the form filled in.
  await page.evaluate(() => {
    window.__clickAt = 0;
    document.addEventListener('click', () => { window.__clickAt = performance.now(); }, { capture: true, once: true });
  });
  await page.click('#run-again');
  await page.waitForSelector('#new-job');
  await page.waitForFunction(() => document.querySelector('#f-name') && document.querySelector('#f-name').value.length > 0);
  const open_ms = Math.round(await page.evaluate(() => new Promise((r) => requestAnimationFrame(() => setTimeout(() => r(performance.now() - window.__clickAt), 0)))));
  const kept = await page.evaluate(() => document.querySelector('#kept-note').hidden ? '' : document.querySelector('#kept-note').textContent);
  assert.match(kept, /data\.u \(25000 values\), data\.y \(25000 values\) are kept aside/);
  assert.ok((await page.inputValue('#spec-json')).length < 5000, 'the samples are not in the editor');
  await shot(page, '16-run-again-kept-samples');
  await page.click('#f-name');
  const t1 = Date.now();
  await page.keyboard.type(' edited', { delay: 0 });
  await page.waitForFunction(() => document.querySelector('#f-name').value.endsWith(' edited'));
  const type_ms = (Date.now() - t1) / 7;
  const out = { samples: n, run_again_open_ms: open_ms, per_keystroke_ms: Number(type_ms.toFixed(1)) };
  fs.writeFileSync(path.join(OUT, 'run-again.json'), JSON.stringify(out, null, 2) + '\n');
  console.log(`# run again with a ${n}-sample record: opened in ${open_ms} ms, ${type_ms.toFixed(1)} ms per keystroke`);
  // Submitted, the kept samples go with it, as they were.
  await page.click('#submit-job');
  await page.waitForFunction((old) => /^#\/job\//.test(location.hash) && !location.hash.includes(old), id);
  const again = (await apiJson(server.base, `/api/v1/jobs/${page.url().split('#/job/')[1]}`)).body;
  assert.equal(again.name, 'ui big record (again) edited');
  assert.deepEqual(again.spec.data.u, u);
  assert.deepEqual(again.spec.data.y, y);
  await page.close();
});

test('a study shows its ranked configurations, sorts them, and links the children and Compare', async () => {
  const id = await submit(server.base, {
    type: 'study', name: 'ui study', base: { type: 'identify', rknn: { structure: 'rknn', iterations: 20, restarts: 1 } },
    parameters: { 'rknn.hidden.f': [4, 8, 12] }, seeds: 2, objective: { metric: 'rknn_rmse_deg' },
    constraints: { rknn_accuracy: -100 },
  });
  const done = await waitJob(server.base, id);
  assert.equal(done.status, 'succeeded');
  for (const [w, hgt, name] of [[1400, 900, '17-study'], [390, 844, 'phone-study']]) {
    const page = await newPage();
    await page.setViewportSize({ width: w, height: hgt });
    await page.goto(`${server.base}/#/job/${id}`);
    await page.waitForSelector('#study-table tbody tr');
    assert.equal(await page.$$eval('#study-table tbody tr', (rs) => rs.length), 3);
    if (w === 1400) {
      // Its badge reports its own threshold (a constraint, judged on the best configuration).
      const src = await page.getAttribute('#ci img.badge-img', 'src');
      const svg = await (await fetch(new URL(src, server.base))).text();
      assert.doesNotMatch(svg, /not reported/, svg);
      assert.match(svg, /<title>rknn_accuracy: -?[\d.]+ %/, svg);
    }
    assert.equal(await page.$$eval('#study-table td.children a', (as) => as.length), 6);
    // Rank order first; a click on the objective's column sorts by it, a second click reverses.
    const ranks = () => page.$$eval('#study-table tbody tr', (rs) => rs.map((r) => r.cells[0].textContent));
    assert.deepEqual(await ranks(), ['1', '2', '3']);
    await page.click('#study-table button[data-sort="mean"]');
    await page.click('#study-table button[data-sort="mean"]');
    assert.deepEqual(await ranks(), ['3', '2', '1']);
    // Whether the best one's interval overlaps another's, from the intervals the study reports.
    const configs = done.study.configurations, order = done.study.ranking.map((i) => configs[i]);
    const ci = (c) => c.objective.ci95;
    const overlapping = order.slice(1).filter((c) => ci(c)[0] <= ci(order[0])[1] && ci(order[0])[0] <= ci(c)[1]).length;
    assert.equal(await page.getAttribute('#study-overlap', 'data-overlap'), String(overlapping));
    assert.match(await page.textContent('#study-overlap'), overlapping ? /do not settle/ : /overlaps no other/);
    const compare = await page.getAttribute('#compare-best', 'href');
    assert.match(compare, /^#\/compare\?ids=[0-9a-z]+%2C[0-9a-z]+%2C[0-9a-z]+$/);
    await page.waitForSelector('#study-progress-chart .uplot');
    await page.waitForSelector('#plots img[data-plot="study_parameters"]');
    // The objective against its parameter: a mean, an interval and two seeds per configuration.
    assert.equal(await page.$$eval('#study-params svg.study-panel', (p) => p.length), 1);
    assert.equal(await page.$$eval('#study-params g.config', (g) => g.length), 3);
    assert.equal(await page.$$eval('#study-params circle.seed', (c) => c.length), 6);
    // Parallel coordinates: a line per configuration; brushing the top of the parameter's axis
    // (rknn.hidden.f = 12) keeps one configuration in the table, a click on the axis clears it.
    assert.equal(await page.$$eval('#study-parallel polyline.line', (l) => l.length), 3);
    const axis = await page.$('#study-parallel rect.brush-hit[data-axis="rknn.hidden.f"]');
    await axis.scrollIntoViewIfNeeded();  // the mouse acts in the viewport only
    const box = await axis.boundingBox();
    await page.mouse.move(box.x + box.width / 2, box.y + 1);
    await page.mouse.down();
    await page.mouse.move(box.x + box.width / 2, box.y + box.height * 0.3, { steps: 5 });
    await page.mouse.up();
    await page.waitForFunction(() => document.querySelectorAll('#study-table tbody tr').length === 1);
    const kept = await page.$eval('#study-table tbody tr', (r) => r.dataset.configuration);
    assert.equal(done.study.configurations[Number(kept)].parameters['rknn.hidden.f'], 12);
    assert.match(await page.textContent('#study-shown'), /1 of 3 configurations/);
    assert.equal(await page.$$eval('#study-parallel polyline.faded', (l) => l.length), 2);
    if (w === 1400) await shot(page, '17b-study-brushed');
    else await (await page.$('#study-parallel')).screenshot({ path: path.join(OUT, 'phone-study-parallel.png') });
    await axis.scrollIntoViewIfNeeded();  // the table above it is shorter now
    const again = await axis.boundingBox();
    await page.mouse.click(again.x + again.width / 2, again.y + again.height / 2);
    await page.waitForFunction(() => document.querySelectorAll('#study-table tbody tr').length === 3);
    // Another metric beside the objective: its mean ± sd per configuration.
    const other = await page.$eval('#study-metric option:nth-child(2)', (o) => o.value);
    await page.selectOption('#study-metric', other);
    assert.equal(await page.$$eval('#study-table td[data-column="extra"]', (t) => t.length), 3);
    assert.match(await page.textContent('#study-table thead'), new RegExp(other));
    if (w === 390) {
      const width = await page.evaluate(() => document.documentElement.scrollWidth);
      assert.ok(width <= 390, `the study page is ${width} px wide at 390`);
    }
    await page.waitForTimeout(300);
    await shot(page, name);
    await page.close();
  }
  // A child's page names its study.
  const kids = (await apiJson(server.base, `/api/v1/jobs?parent=${id}`)).body.jobs;
  assert.equal(kids.length, 6);
  const page = await newPage();
  // The jobs list shows the study, not its children, unless asked.
  await page.goto(`${server.base}/#/jobs`);
  await page.waitForSelector(`#jobs-table tr[data-id="${id}"]`);
  for (const k of kids) assert.equal(await page.$(`#jobs-table tr[data-id="${k.id}"]`), null, 'a child is listed');
  await page.check('#filter-children');
  await page.waitForSelector(`#jobs-table tr[data-id="${kids[0].id}"]`);
  assert.match(page.url(), /children=1/);
  await page.goto(`${server.base}/#/jobs?parent=${id}`);
  await page.waitForSelector(`#jobs-table tr[data-id="${kids[5].id}"]`);
  assert.equal(await page.$$eval('#jobs-table tbody tr', (rs) => rs.length), 6);
  await page.goto(`${server.base}/#/job/${kids[0].id}`);
  await page.waitForSelector('#parent-study');
  assert.equal(await page.textContent('#parent-study'), id);
  // The best configuration opens in the form, ready to submit.
  await page.goto(`${server.base}/#/new?fromStudy=${id}`);
  await page.waitForFunction(() => document.querySelector('#spec-json') && document.querySelector('#spec-json').value.includes('"hidden"'));
  const spec = JSON.parse(await page.inputValue('#spec-json'));
  assert.equal(spec.type, 'identify');
  assert.equal(spec.rknn.hidden.f, done.study.configurations[done.study.ranking[0]].parameters['rknn.hidden.f']);
  await page.close();
});

test('a running job is cancelled from its page', async () => {
  const id = await submit(server.base, { type: 'identify', name: 'ui long identification', rknn: { iterations: 100000, tolerance: 1e-30 } });
  const page = await newPage();
  await page.goto(`${server.base}/#/job/${id}`);
  await page.waitForSelector('#job-title .badge[data-status="running"]');
  await page.waitForSelector('#progress-card .progress[aria-valuenow]');
  await shot(page, '07-job-running');
  await page.click('#cancel-job');
  await page.waitForSelector('#job-title .badge[data-status="cancelled"]');
  assert.equal((await apiJson(server.base, `/api/v1/jobs/${id}`)).body.status, 'cancelled');
  // A cancel someone asked for is a plain note, not a red error.
  await page.waitForSelector('#cancel-note');
  assert.equal(await page.$$eval('.error-banner', (els) => els.length), 0);
  // The objective curve it had reached is kept: in its document and drawn on its page.
  const done = (await apiJson(server.base, `/api/v1/jobs/${id}`)).body;
  assert.ok(Array.isArray(done.progress_history) && done.progress_history.length > 0, JSON.stringify(done).slice(0, 300));
  assert.ok(done.progress_history.some((s) => s.objective.length > 1));
  await page.waitForSelector('#history #chart-history .uplot');
  await shot(page, '08-job-cancelled');
  await page.close();
});

test('an API error is shown at the field it names', async () => {
  const page = await newPage();
  await page.goto(server.base + '/#/new');
  await page.waitForSelector('#new-job');
  await page.fill('#f-rknn-hidden-f', '0');
  await page.click('#submit-job');
  await page.waitForSelector('#f-rknn-hidden-f[aria-invalid="true"]');
  const msg = await page.textContent('#f-rknn-hidden-f-error');
  assert.match(msg, /must be/);
  assert.match(await page.textContent('#submit-error'), /rknn\.hidden\.f/);
  assert.equal(await page.evaluate(() => document.activeElement.id), 'f-rknn-hidden-f');
  await shot(page, '09-field-error');
  // A field the form has no input for: shown at the JSON editor.
  await page.fill('#f-rknn-hidden-f', '16');
  await page.focus('#spec-json');
  const spec = JSON.parse(await page.inputValue('#spec-json'));
  spec.plant = { J_A: -1 };
  await page.fill('#spec-json', JSON.stringify(spec, null, 2));
  await page.click('#submit-job');
  await page.waitForFunction(() => /plant\.J_A/.test(document.querySelector('#json-error').textContent));
  assert.equal(await page.getAttribute('#spec-json', 'aria-invalid'), 'true');
  await page.close();
});

test('a dataset is uploaded, its shape shown, and an identification started on it', async () => {
  // A measured log: the first second of the form job's run, as t,u,y.
  const csv = await (await fetch(`${server.base}/api/v1/jobs/${jobs.form}/trajectories/run?format=csv`)).text();
  const lines = csv.trim().split('\n');
  const head = lines[0].split(',');
  const [it, iu, iy] = ['t', 'u', 'y'].map((c) => head.indexOf(c));
  const body = ['t,u,y', ...lines.slice(1, 1001).map((l) => {
    const c = l.split(',');
    return `${c[it]},${c[iu]},${c[iy]}`;
  })].join('\n') + '\n';
  const page = await newPage();
  await page.goto(server.base + '/#/datasets');
  await page.waitForSelector('#dataset-form');
  await page.setInputFiles('#dataset-file', { name: 'bench-log.csv', mimeType: 'text/csv', buffer: Buffer.from(body) });
  await page.fill('#dataset-name', 'bench log');
  assert.equal(await page.inputValue('#dataset-unit'), 'rad');
  await page.click('#upload-dataset');
  await page.waitForSelector('#dataset-detail canvas');
  assert.match(await page.textContent('#dataset-detail'), /1000/);
  assert.match(await page.textContent('#dataset-stats'), /u/);
  assert.match(await page.textContent('#dataset-stats'), /y - u.*deg/s);
  await shot(page, '10-dataset');
  // The list says each dataset's unit, and its name is the dataset's own URL.
  const row = '#datasets-table tr:has-text("bench log")';
  await page.waitForSelector(row);
  assert.equal(await page.textContent(`${row} td:nth-child(2)`), 'rad');
  const link = await page.getAttribute(`${row} a[data-row-link]`, 'href');
  assert.match(link, /^#\/datasets\?id=[0-9a-z]+$/);
  const other = await newPage();
  await other.goto(server.base + '/' + link);
  await other.waitForSelector('#dataset-detail canvas');
  assert.match(await other.textContent('#dataset-detail'), /bench log|1000/);
  await other.close();
  await page.click('#identify-dataset');
  await page.waitForURL(/#\/job\/[0-9a-z]+$/);
  jobs.identify = page.url().split('/').pop();
  await page.waitForSelector('#job-title .badge[data-status="succeeded"]');
  await imagesLoaded(page, '#plots img[data-plot]');
  // The model beside the linear model and doing nothing, on the fitted records.
  const heads = await page.$$eval('#model-table thead th', (ths) => ths.map((t) => t.textContent));
  assert.deepEqual(heads.slice(1).map((t) => t.replace(/\(\d\)/, '(n)')), ['model', 'linear OE(n)', 'y = u']);
  assert.equal(await page.$$eval('#model-table tbody tr', (rs) => rs.length), 2);
  assert.match(await page.textContent('#selection'), /Structure kept: (linear \+ neural|the paper's RKNN|grey-box joint)/);
  // The structures it fitted and compared, by name, the kept one marked: the one the job returns.
  const doc = (await apiJson(server.base, `/api/v1/jobs/${jobs.identify}`)).body;
  const structs = await page.$$eval('#structures-table tbody tr', (rs) => rs.map((r) => [r.dataset.structure, r.classList.contains('kept'), r.textContent]));
  const fitted = Object.keys(doc.reports.selection.candidates).filter((k) => /^(linear|linear_rknn|rknn|joint)_rmse$/.test(k));
  assert.equal(structs.length, fitted.length, JSON.stringify(structs));
  assert.ok(structs.length >= 2, JSON.stringify(structs));
  assert.deepEqual(structs.filter(([, k]) => k).map(([s]) => s), [doc.reports.selection.structure]);
  assert.match(structs.find(([s]) => s === 'linear')[2], /linear OE model.*the bar/);
  await shot(page, '10b-identify-models');
  await page.close();
});

test('the form picks validation and test datasets for an identification', async () => {
  const ds = (await apiJson(server.base, '/api/v1/datasets')).body.datasets;
  const bench = ds.find((d) => d.name === 'bench log');
  assert.ok(bench, JSON.stringify(ds));
  const page = await newPage();
  await page.goto(`${server.base}/#/new?type=identify&dataset=${bench.id}&name=identify%20with%20validation`);
  await page.waitForSelector('#new-job');
  await page.waitForSelector('#f-validation', { state: 'visible' });
  await page.selectOption('#f-validation', [bench.id]);
  await page.selectOption('#f-test', [bench.id]);
  await page.focus('#spec-json');
  const spec = JSON.parse(await page.inputValue('#spec-json'));
  assert.deepEqual(spec.validation, [{ kind: 'dataset', id: bench.id }]);
  assert.deepEqual(spec.test, [{ kind: 'dataset', id: bench.id }]);
  // Edited in the editor, the pickers follow.
  spec.test = [];
  await page.fill('#spec-json', JSON.stringify(spec, null, 2));
  await page.waitForFunction(() => document.querySelector('#f-test').selectedOptions.length === 0);
  assert.deepEqual(await page.$$eval('#f-validation option:checked', (os) => os.map((o) => o.value)), [bench.id]);
  await shot(page, '10d-form-validation');
  await page.setViewportSize({ width: 390, height: 844 });
  const width = await page.evaluate(() => document.documentElement.scrollWidth);
  assert.ok(width <= 390, `the identify form is ${width} px wide on a phone`);
  await (await page.$('#sec-data')).screenshot({ path: path.join(OUT, 'phone-form-validation.png') });
  await page.setViewportSize({ width: 1400, height: 900 });
  // A plant source has no dataset pickers.
  await page.selectOption('[data-path="data.kind"]', 'plant');
  await page.waitForSelector('#f-validation', { state: 'hidden' });
  await page.close();
});

test('the form turns a job into a study of itself and back, and submits it', async () => {
  const page = await newPage();
  await page.goto(server.base + '/#/new');
  await page.waitForSelector('#new-job');
  await page.selectOption('#f-type', 'experiment');
  await page.fill('#f-name', 'form study');
  await page.fill('#f-rknn-iterations', '60');
  await page.selectOption('#f-type', 'study');
  await page.waitForSelector('#sec-study', { state: 'visible' });
  assert.equal(await page.isVisible('#sec-rknn'), false);
  // The objective offers the base type's metrics, from the catalogue.
  const doc = (await apiJson(server.base, '/api/v1/openapi.json')).body;
  const want = doc['x-jointlab-metrics'].filter((m) => (m.job_types || []).includes('experiment')).map((m) => m.name).sort();
  const offered = (await page.$$eval('#f-objective-metric option', (os) => os.map((o) => o.value))).filter((v) => v).sort();
  assert.deepEqual(offered, want);
  assert.equal(await page.inputValue('#f-objective-metric'), 'tracking_settled_max_error_deg');
  await page.fill('#f-parameters', 'controller.hidden = 4, 8');
  await page.fill('#f-seeds', '1');
  await page.focus('#spec-json');
  let spec = JSON.parse(await page.inputValue('#spec-json'));
  assert.equal(spec.type, 'study');
  assert.equal(spec.base.type, 'experiment');
  assert.equal(spec.base.rknn.iterations, 60);
  assert.deepEqual(spec.parameters, { 'controller.hidden': [4, 8] });
  assert.equal(spec.thresholds, undefined);
  // A line that does not read says which.
  await page.fill('#f-parameters', 'controller.hidden 4, 8');
  await page.waitForFunction(() => /line 1/.test(document.querySelector('#f-parameters-error').textContent));
  await page.fill('#f-parameters', 'controller.hidden = 4, 8\nrknn.lambda1 = 1e-6..1e-4 x 3 log');
  await page.focus('#spec-json');
  spec = JSON.parse(await page.inputValue('#spec-json'));
  assert.deepEqual(spec.parameters['rknn.lambda1'], { range: [1e-6, 1e-4], count: 3, log: true });
  await shot(page, '10e-form-study');
  await page.setViewportSize({ width: 390, height: 844 });
  const width = await page.evaluate(() => document.documentElement.scrollWidth);
  assert.ok(width <= 390, `the study form is ${width} px wide on a phone`);
  await shot(page, 'phone-form-study');
  await page.setViewportSize({ width: 1400, height: 900 });
  // Back to an experiment: the base comes back as the job.
  await page.selectOption('#f-type', 'experiment');
  await page.focus('#spec-json');
  spec = JSON.parse(await page.inputValue('#spec-json'));
  assert.equal(spec.type, 'experiment');
  assert.equal(spec.rknn.iterations, 60);
  assert.equal(spec.parameters, undefined);
  // ... and a study again, submitted: the server takes it.
  await page.selectOption('#f-type', 'study');
  await page.fill('#f-parameters', 'controller.hidden = 4, 8');
  await page.fill('#f-seeds', '1');
  await page.click('#submit-job');
  await page.waitForURL(/#\/job\/[0-9a-z]+$/);
  const id = page.url().split('/').pop();
  const job = (await apiJson(server.base, `/api/v1/jobs/${id}`)).body;
  assert.equal(job.type, 'study');
  assert.deepEqual(job.spec.parameters, { 'controller.hidden': [4, 8] });
  // Out of the way of the tests after this one: cancelled, then deleted with its children.
  await apiJson(server.base, `/api/v1/jobs/${id}/cancel`, { method: 'POST', body: '{}' });
  await waitJob(server.base, id);
  const del = await apiJson(server.base, `/api/v1/jobs/${id}?cascade=true`, { method: 'DELETE' });
  assert.ok(del.status === 200 || del.status === 204, JSON.stringify(del));
  await page.close();
});

test('a MAT file\'s variables are listed and its signals picked before it is stored, at desktop and phone sizes', async () => {
  const mat = new URL('../data/emps/DATA_EMPS.mat', import.meta.url).pathname;
  const page = await newPage();
  await page.goto(server.base + '/#/datasets');
  await page.waitForSelector('#dataset-form');
  // Not a MAT file, named as one: the server's refusal, nothing stored.
  const before = (await apiJson(server.base, '/api/v1/datasets')).body.datasets.length;
  await page.setInputFiles('#dataset-file', { name: 'notes.mat', mimeType: 'application/octet-stream', buffer: Buffer.from('t,u,y\n0,1,2\n') });
  await page.waitForSelector('#mat-picker .error-banner');
  assert.match(await page.textContent('#mat-picker'), /not a MAT file/);
  // The benchmark's own file: its variables with class and shape, t, u and y guessed.
  await page.setInputFiles('#dataset-file', mat);
  await page.waitForSelector('#mat-u');
  const listed = await page.$$eval('#mat-variables tbody tr', (trs) => trs.map((t) => [t.dataset.path, t.children[2].textContent]));
  assert.deepEqual(listed.map((r) => r[0]).sort(), ['gtau', 'kp', 'kv', 'qg', 'qm', 't', 'vir']);
  assert.deepEqual(listed.find((r) => r[0] === 'qm'), ['qm', '24841 x 1']);
  const options = await page.$$eval('#mat-u option', (os) => os.map((o) => o.value));
  assert.deepEqual(options, ['qg', 'qm', 't', 'vir'], 'the scalars (gains) are no signals');
  assert.deepEqual([await page.inputValue('#mat-t'), await page.inputValue('#mat-u'), await page.inputValue('#mat-y')], ['t', 'qg', 'qm']);
  await page.selectOption('#dataset-unit', 'm');
  await page.check('#mat-keep input[value="vir"]');
  await page.fill('#dataset-name', 'emps from its MAT file');
  await shot(page, '10e-dataset-mat-picker');
  await page.click('#upload-dataset');
  await page.waitForSelector('#dataset-detail canvas');
  assert.match(await page.textContent('#upload-result'), /24841 rows of t, u, y, vir .* in m\./);
  const all = (await apiJson(server.base, '/api/v1/datasets')).body.datasets;
  assert.equal(all.length, before + 1, 'the refused file stored nothing, the picked one a dataset');
  const stored = all.find((d) => d.name === 'emps from its MAT file');
  assert.deepEqual([stored.unit, stored.rows, stored.columns], ['m', 24841, ['t', 'u', 'y', 'vir']]);
  assert.equal(await page.isHidden('#mat-picker'), true, 'the picker closes once the file is stored');
  // On a phone the picker fits the screen.
  await page.setViewportSize({ width: 390, height: 844 });
  await page.setInputFiles('#dataset-file', mat);
  await page.waitForSelector('#mat-u');
  const overflow = await page.evaluate(() => document.documentElement.scrollWidth - window.innerWidth);
  assert.ok(overflow <= 1, `the dataset page is ${overflow} px wider than the phone with the MAT picker open`);
  await (await page.$('#dataset-form')).screenshot({ path: path.join(OUT, 'phone-dataset-mat-picker.png') });
  await page.close();
});

test('an identification worse than the linear model says so, at desktop and phone sizes', async () => {
  const ident = (await apiJson(server.base, `/api/v1/jobs/${jobs.identify}`)).body;
  // Three iterations of the paper's RKNN alone: far from the linear model.
  const id = await submit(server.base, { type: 'identify', name: 'a poor model', data: ident.spec.data, validation: ident.spec.data, rknn: { structure: 'rknn', iterations: 3, restarts: 1 } });
  const done = await waitJob(server.base, id);
  assert.equal(done.status, 'succeeded');
  assert.ok(done.warnings.length > 0, JSON.stringify(done.metrics));
  const page = await newPage();
  await page.goto(`${server.base}/#/job/${id}`);
  await page.waitForSelector('.warn-banner');
  assert.match(await page.textContent('.warn-banner'), /worse than the linear OE\(\d\) model/);
  // The lineage names the validation dataset as well as the fitted one, by name, id on hover.
  await page.waitForSelector('#lineage .node[data-role="validation"]');
  assert.match(await page.textContent('#lineage .node[data-role="validation"]'), /validation dataset "bench log"/);
  assert.match(await page.getAttribute('#lineage .node[data-role="validation"]', 'title'), /dataset [0-9a-z]+ \(validation\.id\)/);
  assert.match(await page.textContent('#lineage .node[data-role="data"]'), /^dataset "bench log"/);
  // Parameters name the datasets too, the id on hover.
  await page.waitForSelector('#parameters-table tr[data-path="validation.id"] .dataset-name');
  assert.equal(await page.textContent('#parameters-table tr[data-path="validation.id"] .dataset-name'), '"bench log"');
  assert.match(await page.getAttribute('#parameters-table tr[data-path="validation.id"] td.value', 'title'), /^dataset [0-9a-z]+$/);
  // The jobs list marks it.
  const listed = await newPage();
  await listed.goto(`${server.base}/#/jobs`);
  const marker = await listed.waitForSelector(`#jobs-table tr[data-id="${id}"] .model-verdict`);
  assert.match(await marker.getAttribute('data-verdict'), /^worse_than_(linear|nothing)$/);
  await listed.close();
  // A model with an accuracy below zero is flagged as collapsed.
  if (done.metrics.rknn_accuracy < 0) assert.match(await page.textContent('#collapse-note'), /collapsed \(fitted accuracy -/);
  await shot(page, '10c-identify-warning');
  await page.setViewportSize({ width: 390, height: 844 });
  await page.waitForSelector('#model-table');
  // On a phone the page itself never scrolls sideways (wide tables scroll in their card).
  const overflow = await page.evaluate(() => document.documentElement.scrollWidth - window.innerWidth);
  const wide = await page.evaluate(() => [...document.querySelectorAll('body *')]
    .filter((e) => e.getBoundingClientRect().right > window.innerWidth + 1 && !e.closest('.table-wrap'))
    .slice(0, 5).map((e) => `${e.tagName.toLowerCase()}${e.id ? '#' + e.id : ''}.${e.className}`));
  assert.ok(overflow <= 1, `the page is ${overflow} px wider than the phone: ${wide.join(', ')}`);
  await shot(page, '10d-identify-warning-phone');
  await page.close();
});

test('the lineage links data, model, controller and run', async () => {
  // The page's identification keeps whichever structure validates best (auto); a controller is
  // trained through the paper's RKNN alone, so the chain goes through an identification with it.
  const first = (await apiJson(server.base, `/api/v1/jobs/${jobs.identify}`)).body;
  assert.ok(first.models.find((m) => ['linear_rknn', 'rknn', 'joint'].includes(m.kind)), 'the page identified a model');
  assert.ok(['linear_rknn', 'rknn', 'joint'].includes(first.reports.selection.structure), JSON.stringify(first.reports.selection));
  jobs.identify = await submit(server.base, { type: 'identify', name: 'rknn of the bench log', data: first.spec.data, rknn: { structure: 'rknn', iterations: 30 } });
  const ident = await waitJob(server.base, jobs.identify);
  const rknn = ident.models.find((m) => m.kind === 'rknn');
  assert.ok(rknn, 'the identification made an RKNN');
  const train = await submit(server.base, { type: 'train_controller', name: 'ui controller', model: rknn.id, controller: { iterations: 30 } });
  const trained = await waitJob(server.base, train);
  assert.equal(trained.status, 'succeeded', JSON.stringify(trained.error));
  const ctl = trained.models.find((m) => m.kind === 'controller');
  // The training's page charts the model-predicted tracking error of its trajectory.
  const tpage = await newPage();
  await tpage.goto(`${server.base}/#/job/${train}`);
  await tpage.waitForSelector('#chart-error .uplot');
  assert.match(await tpage.textContent('#chart-error'), /model-predicted tracking error/);
  await shot(tpage, '11a-train-controller');
  await tpage.close();
  const run = await submit(server.base, { type: 'simulate', name: 'ui run with controller', controller: ctl.id, apply_from: 0.5 });
  assert.equal((await waitJob(server.base, run)).status, 'succeeded');
  const page = await newPage();
  await page.goto(`${server.base}/#/job/${run}`);
  await page.waitForSelector('#lineage li.chain .node');
  const chain = await page.$$eval('#lineage li.chain .node', (ns) => ns.map((n) => n.textContent));
  assert.equal(chain.length, 6, chain.join(' | '));
  assert.match(chain[0], /dataset "bench log"/);
  assert.match(chain[1], /identify/);
  assert.match(chain[2], /rknn model/);
  assert.match(chain[3], /train_controller/);
  assert.match(chain[4], /controller model/);
  assert.match(chain[5], /this job/);
  await page.click('#lineage li.chain a.node >> nth=1');
  await page.waitForURL(new RegExp(`#/job/${jobs.identify}$`));
  await page.goto(`${server.base}/#/job/${run}`);
  await page.waitForSelector('#lineage li.chain');
  await shot(page, '11-lineage');
  await page.close();
});

test('a job and a dataset are deleted from their pages, what refers to them only when asked', async () => {
  // A dataset, an identification on it, a controller trained through its model.
  const rows = Array.from({ length: 600 }, (_, k) => {
    const t = k * 1e-3;
    const u = 0.01 * Math.sin(6 * t);
    return `${t.toFixed(3)},${u},${0.98 * u}`;
  });
  const up = await fetch(`${server.base}/api/v1/datasets?name=to%20delete`, { method: 'POST', headers: { 'Content-Type': 'text/csv' }, body: `t,u,y\n${rows.join('\n')}\n` });
  assert.equal(up.status, 201);
  const ds = (await up.json()).id;
  const ident = await submit(server.base, { type: 'identify', name: 'ui delete identify', data: { kind: 'dataset', id: ds }, rknn: { iterations: 5 } });
  const idoc = await waitJob(server.base, ident);
  assert.equal(idoc.status, 'succeeded');
  const train = await submit(server.base, { type: 'train_controller', name: 'ui delete train', model: idoc.models[0].id, controller: { iterations: 2 } });
  assert.equal((await waitJob(server.base, train)).status, 'succeeded');
  const page = await newPage();
  // The identification: "Keep" keeps it; deleting is refused because the training refers to
  // its model, and offered with that training; then both go.
  await page.goto(`${server.base}/#/job/${ident}`);
  await page.click('#delete-job');
  await page.click('#delete-job-keep');
  await page.waitForSelector('#delete-job');
  assert.equal((await apiJson(server.base, `/api/v1/jobs/${ident}`)).status, 200);
  await page.click('#delete-job');
  await page.click('#delete-job-confirm');
  await page.waitForSelector('#delete-job-confirm:has-text("Delete them all")');
  // The prompt lists, by name, exactly what the server's dry run says the cascade takes.
  const plan = await (await fetch(`${server.base}/api/v1/jobs/${ident}?cascade=true&dry_run=true`, { method: 'DELETE' })).json();
  const listed = await page.$$eval('#delete-job-list li', (lis) => lis.map((li) => li.dataset.id));
  assert.deepEqual(listed.sort(), plan.would_delete.jobs.map((j) => j.id).sort());
  assert.ok(listed.includes(train) && listed.includes(ident));
  const prompt = await page.textContent('#delete-job-control');
  assert.match(prompt, /ui delete train/);
  assert.match(prompt, /ui delete identify/);
  await shot(page, '13-delete-cascade');
  await page.click('#delete-job-confirm');
  await page.waitForURL(/#\/jobs$/);
  for (const j of plan.would_delete.jobs) assert.equal((await apiJson(server.base, `/api/v1/jobs/${j.id}`)).status, 404);
  // The dataset, referred to by nothing now, goes from its page at once.
  await page.goto(`${server.base}/#/datasets?id=${ds}`);
  await page.click('#delete-dataset');
  await page.click('#delete-dataset-confirm');
  await page.waitForFunction(() => !document.querySelector('#delete-dataset-confirm'));
  assert.equal((await apiJson(server.base, `/api/v1/datasets/${ds}`)).status, 404);
  await page.close();
});

test('the jobs page is usable from the keyboard', async () => {
  const page = await newPage();
  await page.goto(server.base + '/#/jobs');
  await page.waitForSelector('#jobs-table tbody tr[data-id]');
  await page.keyboard.press('/');
  assert.equal(await page.evaluate(() => document.activeElement.id), 'filter-name');
  await page.keyboard.type('quick');
  await page.waitForFunction(() => document.querySelectorAll('#jobs-table tbody tr[data-id]').length === 1);
  await page.keyboard.press('Escape');
  await page.keyboard.press('j');
  assert.match(await page.evaluate(() => document.activeElement.textContent), /ui quick experiment/);
  await page.keyboard.press('Enter');
  await page.waitForURL(new RegExp(`#/job/${jobs.quick}$`));
  await page.waitForSelector('#thresholds');
  assert.match(await page.textContent('#thresholds'), /missed/);
  await page.close();
});

test('the jobs table sorts on a click, shows the metric columns one chooses, and fits 1280 px', async () => {
  const page = await newPage();
  await page.setViewportSize({ width: 1280, height: 800 });
  await page.goto(server.base + '/#/jobs?q=UI%20QUICK');  // the search ignores case
  await page.waitForSelector('#jobs-table tbody tr[data-id]');
  assert.equal(await page.$$eval('#jobs-table tbody tr[data-id]', (trs) => trs.length), 1);
  await page.goto(server.base + '/#/jobs');
  await page.waitForSelector('#jobs-table tbody tr[data-id]');
  // The shipped columns fit the table's card at 1280 px, every kind of job listed: nothing cut.
  const fit = await page.evaluate(() => {
    const t = document.querySelector('#jobs-table');
    return { table: t.scrollWidth, card: t.closest('.table-wrap').clientWidth };
  });
  assert.ok(fit.table <= fit.card, `the jobs table (${fit.table} px) fits its card (${fit.card} px) at 1280 px`);
  const accuracies = async () => page.$$eval('#jobs-table tbody td[data-metric="rknn_accuracy"]', (tds) => tds.map((t) => parseFloat(t.textContent)));
  // A metric column ranks every job through the server: wait for the ranked list.
  await page.click('#jobs-table button.sort[data-sort="rknn_accuracy"]');
  await page.waitForURL(/sort=rknn_accuracy&order=desc/);
  await page.waitForSelector('#jobs-status:has-text("largest first")');
  const down = await accuracies();
  assert.ok(down.length >= 3, `accuracies: ${down}`);
  assert.deepEqual(down, [...down].sort((a, b) => b - a), 'descending after one click');
  assert.equal(await page.getAttribute('#jobs-table th:has(button[data-sort="rknn_accuracy"])', 'aria-sort'), 'descending');
  await page.click('#jobs-table button.sort[data-sort="rknn_accuracy"]');
  await page.waitForURL(/sort=rknn_accuracy&order=asc/);
  await page.waitForSelector('#jobs-status:has-text("smallest first")');
  const up = await accuracies();
  assert.deepEqual(up, [...down].reverse(), 'ascending after a second click');
  // Name sorts every job through the server too (byte order), A to Z first, then Z to A.
  const names = async () => page.$$eval('#jobs-table tbody tr[data-id] td.name a', (as) => as.map((a) => a.textContent));
  await page.click('#jobs-table button.sort[data-sort="name"]');
  await page.waitForURL(/sort=name&order=asc/);
  await page.waitForSelector('#jobs-status:has-text("by name, A to Z")');
  const az = await names();
  assert.ok(az.length >= 3, `names: ${az}`);
  assert.deepEqual(az, [...az].sort(), 'names A to Z (byte order) after one click');
  assert.equal(await page.getAttribute('#jobs-table th:has(button[data-sort="name"])', 'aria-sort'), 'ascending');
  await shot(page, '12h-jobs-by-name');
  await page.click('#jobs-table button.sort[data-sort="name"]');
  await page.waitForURL(/sort=name&order=desc/);
  await page.waitForSelector('#jobs-status:has-text("by name, Z to A")');
  assert.deepEqual(await names(), [...az].reverse(), 'Z to A after a second click');
  await page.click('#jobs-table button.sort[data-sort="rknn_accuracy"]');
  await page.waitForURL(/sort=rknn_accuracy&order=desc/);
  // A metric column of one's choice, remembered over a reload.
  await page.click('#column-chooser summary');
  await page.check('#column-chooser input[value="rknn_fit_percent"]');
  await page.waitForSelector('#jobs-table button.sort[data-sort="rknn_fit_percent"]');
  await page.waitForSelector('#jobs-table tbody td[data-metric="rknn_fit_percent"]');
  await page.reload();
  await page.waitForSelector('#jobs-table tbody td[data-metric="rknn_fit_percent"]');
  const width = await page.evaluate(() => document.scrollingElement.scrollWidth);
  assert.ok(width <= 1280, `no sideways scroll at 1280 px (page ${width} px wide)`);
  // (More chosen columns than fit scroll inside the table's card, never the page.)
  await shot(page, '12b-jobs-columns');
  await page.close();
});

test('the jobs list ranks every job by a metric on the server, takes a filter in the search syntax, and the column chooser searches and stays open', async () => {
  const page = await newPage();
  await page.setViewportSize({ width: 1400, height: 900 });
  // A metric column ranks through the server: the URL says so, the rows are the API's order.
  await page.goto(server.base + '/#/jobs');
  await page.waitForSelector('#jobs-table tbody tr[data-id]');
  await page.click('#jobs-table button.sort[data-sort="rknn_accuracy"]');
  await page.waitForURL(/sort=rknn_accuracy&order=desc/);
  await page.waitForSelector('#jobs-status:has-text("ranked by")');
  const shown = await page.$$eval('#jobs-table tbody tr[data-id]', (trs) => trs.map((t) => t.dataset.id));
  const api = (await apiJson(server.base, '/api/v1/jobs?parent=none&limit=50&sort=rknn_accuracy&order=desc')).body;
  assert.deepEqual(shown, api.jobs.map((j) => j.id), 'the table is the server ranking');
  assert.match(await page.textContent('#jobs-status'), /ranked by rknn accuracy, largest first/);
  // A filter in the server's syntax; its refusal says where.
  await page.fill('#filter-query', 'attributes.type = "identify"');
  await page.press('#filter-query', 'Enter');
  await page.waitForURL(/filter=/);
  await page.waitForFunction(() => document.querySelectorAll('#jobs-table tbody tr[data-id]').length > 0);
  const types = await page.$$eval('#jobs-table tbody tr[data-id] td:nth-child(3)', (tds) => tds.map((t) => t.textContent));
  assert.ok(types.length > 0 && types.every((t) => t === 'identify'), `only identify jobs: ${types}`);
  await shot(page, '12c-jobs-filter');
  await page.fill('#filter-query', 'metrics.rknn_accuracy > high');
  await page.press('#filter-query', 'Enter');
  await page.waitForSelector('#filter-error');
  assert.match(await page.textContent('#filter-error'), /at position 25: expected a value/);
  assert.equal(await page.getAttribute('#filter-query', 'aria-invalid'), 'true');
  await shot(page, '12d-jobs-filter-refused');
  // The column chooser: a search over titles and units; it stays open after a tick.
  await page.goto(server.base + '/#/jobs');
  await page.waitForSelector('#jobs-table tbody tr[data-id]');
  await page.click('#column-chooser summary');
  await page.fill('#column-search', 'linear rmse');
  // Every word is found in a metric's name, title, unit or definition; the others are hidden.
  const seen = await page.$$eval('#column-chooser .chooser-list label', (ls) => ls.map((l) => ({ name: l.querySelector('input').value, text: l.dataset.text, hidden: l.hidden })));
  const visible = seen.filter((l) => !l.hidden).map((l) => l.name).sort((a, b) => (b === 'linear_rmse_deg') - (a === 'linear_rmse_deg'));
  assert.ok(visible.includes('linear_rmse_deg'), `searched: ${visible}`);
  assert.ok(seen.every((l) => l.hidden === !(l.text.includes('linear') && l.text.includes('rmse'))), 'hidden exactly when a word is missing');
  assert.ok(visible.length < seen.length / 3, `the search narrows the list: ${visible.length} of ${seen.length}`);
  await page.check(`#column-chooser input[value="${visible[0]}"]`);
  await page.waitForSelector(`#jobs-table button.sort[data-sort="${visible[0]}"]`);
  assert.equal(await page.getAttribute('#column-chooser', 'open'), '', 'still open after the tick');
  assert.equal(await page.inputValue('#column-search'), 'linear rmse', 'its search kept');
  await shot(page, '12e-jobs-chooser-search');
  await page.uncheck(`#column-chooser input[value="${visible[0]}"]`);
  await page.waitForFunction((n) => !document.querySelector(`#jobs-table button.sort[data-sort="${n}"]`), visible[0]);
  // On a phone the filter box fits the screen.
  await page.setViewportSize({ width: 390, height: 844 });
  await page.goto(server.base + '/#/jobs?sort=rknn_accuracy&order=asc');
  await page.waitForSelector('#jobs-table tbody tr[data-id]');
  const phone = await page.evaluate(() => ({ page: document.scrollingElement.scrollWidth, box: document.querySelector('#filter-query').getBoundingClientRect().right }));
  assert.ok(phone.page <= 390 && phone.box <= 390, `no sideways scroll on a phone: ${JSON.stringify(phone)}`);
  assert.equal(await page.getAttribute('#column-chooser', 'open'), null, 'the chooser is closed on a page entered anew');
  await shot(page, '12f-jobs-ranked-phone');
  await page.click('#column-chooser summary');
  const panel = await page.evaluate(() => {
    const r = document.querySelector('#column-chooser .chooser-body').getBoundingClientRect();
    return { left: r.left, right: r.right };
  });
  assert.ok(panel.left >= 0 && panel.right <= 390, `the chooser fits a phone's screen: ${JSON.stringify(panel)}`);
  await shot(page, '12g-jobs-chooser-phone');
  await page.close();
});

test('a server with a token asks for it once, then submits', async () => {
  const tokenFile = path.join(TMP, 'token.txt');
  fs.writeFileSync(tokenFile, 'ui-test-token-0123456789\n', { mode: 0o600 });
  const guarded = await startServer('token', { workers: 1, extra: ['--token-file', tokenFile] });
  try {
    const page = await newPage();
    await page.goto(guarded.base + '/#/new');
    await page.waitForSelector('#new-job');
    await page.selectOption('#f-type', 'simulate');
    await page.fill('#f-name', 'ui with a token');
    await page.click('#submit-job');
    await page.waitForSelector('#token-dialog[open]');
    assert.match(await page.textContent('#token-why'), /refused the write/);
    await shot(page, '12-token');
    await page.fill('#token-input', 'ui-test-token-0123456789');
    await page.click('#token-dialog button[value="save"]');
    await page.waitForURL(/#\/job\/[0-9a-z]+$/);
    await page.waitForSelector('#job-title .badge[data-status="succeeded"]');
    await page.close();
  } finally {
    await guarded.stop();
  }
});

test('with 10 000 jobs the first screen of the jobs page loads fast (measured, not asserted)', { skip: !SEED && 'no --seed tool given' }, async () => {
  // The database on tmpfs when there is one: seeding commits 20 000 transactions.
  const shm = fs.existsSync('/dev/shm') ? fs.mkdtempSync('/dev/shm/jointlab_web_') : path.join(TMP, 'big');
  try {
    fs.mkdirSync(shm, { recursive: true });
    const seeded = spawnSync(SEED, [path.join(shm, 'jointlab.db'), String(SEED_JOBS)], { encoding: 'utf8' });
    assert.equal(seeded.status, 0, seeded.stderr);
    const big = await startServer('10k', { workers: 1, dbDir: shm });
    try {
      const page = await newPage();
      const times = [];
      for (let i = 0; i < 7; ++i) {
        await page.goto("about:blank");
        await page.goto(`${big.base}/#/jobs`, { waitUntil: "commit" });
        await page.waitForFunction(() => document.documentElement.dataset.firstScreen);
        times.push(Number(await page.evaluate(() => document.documentElement.dataset.firstScreen)));
      }
      const rows = await page.$$eval('#jobs-table tbody tr[data-id]', (trs) => trs.length);
      assert.equal(rows, 50);
      await shot(page, '13-jobs-10k');
      // Paging through the keyset cursor, and a filter, on the big table.
      await page.click('#page-older');
      await page.waitForFunction(() => /Page 2/.test(document.querySelector('#jobs-status').textContent));
      await page.click('#page-older');
      await page.waitForFunction(() => /Page 3/.test(document.querySelector('#jobs-status').textContent));
      await page.click('#page-newer');
      await page.waitForFunction(() => /Page 2/.test(document.querySelector('#jobs-status').textContent));
      await page.selectOption('#filter-status', 'failed');
      await page.waitForFunction(() => [...document.querySelectorAll('#jobs-table tbody tr[data-id]')].every((tr) => tr.dataset.status === 'failed'));
      // The API call alone, from node.
      const api = [];
      for (let i = 0; i < 20; ++i) {
        const t0 = performance.now();
        await (await fetch(`${big.base}/api/v1/jobs?limit=50`)).text();
        api.push(performance.now() - t0);
      }
      const median = (xs) => [...xs].sort((a, b) => a - b)[Math.floor(xs.length / 2)];
      const report = {
        jobs: SEED_JOBS,
        first_screen_ms: { cold: times[0], median_of_warm: median(times.slice(1)), all: times },
        api_list_50_ms: { median: median(api), max: Math.max(...api) },
        measured: 'performance.now() at the moment the first page of 50 rows is in the DOM, from navigation start, headless Chromium on this machine',
      };
      fs.writeFileSync(path.join(OUT, 'first-screen.json'), JSON.stringify(report, null, 2) + '\n');
      console.log(`# first screen with ${SEED_JOBS} jobs: cold ${times[0].toFixed(0)} ms, warm median ${median(times.slice(1)).toFixed(0)} ms; GET /api/v1/jobs?limit=50 median ${median(api).toFixed(1)} ms`);
      await page.close();
    } finally {
      await big.stop();
    }
  } finally {
    fs.rmSync(shm, { recursive: true, force: true });
  }
});

test('no page raised an error', () => {
  assert.deepEqual(problems, []);
});
