// Checks the OpenAPI document the real server serves (GET /api/v1/openapi.json) with a real
// validator, @redocly/cli (pinned in package.json), and that it describes every route the
// server answers, the new ones included.
//
//   node tests/web/lint_openapi.mjs --binary build/jointlab --out build/test-output/openapi
import { test, before, after } from 'node:test';
import assert from 'node:assert/strict';
import { spawn, spawnSync } from 'node:child_process';
import fs from 'node:fs';
import os from 'node:os';
import path from 'node:path';
import { fileURLToPath } from 'node:url';

const here = path.dirname(fileURLToPath(import.meta.url));
const args = Object.fromEntries(
  process.argv.slice(2).reduce((acc, a, i, all) => (a.startsWith('--') ? [...acc, [a.slice(2), all[i + 1]]] : acc), []),
);
const BINARY = path.resolve(args.binary || 'build/jointlab');
const OUT = path.resolve(args.out || 'build/test-output/openapi');
fs.mkdirSync(OUT, { recursive: true });
const TMP = fs.mkdtempSync(path.join(os.tmpdir(), 'jointlab_openapi_'));

let proc;
let base;

// GET with one retry: Node.js 18's fetch reuses a pooled connection the server has since closed
// (its keep-alive timeout passes while redocly runs) and fails with "fetch failed" instead of
// reconnecting, as Node.js 20 does.
async function get(url) {
  try {
    return await fetch(url);
  } catch (e) {
    if (!(e instanceof TypeError)) throw e;
    return await fetch(url);
  }
}
let doc;

before(async () => {
  const portFile = path.join(TMP, 'port');
  proc = spawn(BINARY, ['serve', '--db', path.join(TMP, 'jointlab.db'), '--listen', '127.0.0.1:0', '--port-file', portFile, '--workers', '1'], { stdio: 'ignore' });
  const t0 = Date.now();
  while (!fs.existsSync(portFile)) {
    assert.ok(Date.now() - t0 < 60_000, 'jointlab serve did not start');
    await new Promise((r) => setTimeout(r, 50));
  }
  base = `http://127.0.0.1:${fs.readFileSync(portFile, 'utf8').trim()}`;
  doc = await (await get(base + '/api/v1/openapi.json')).json();
  fs.writeFileSync(path.join(OUT, 'openapi.json'), JSON.stringify(doc, null, 2) + '\n');
});

after(() => {
  if (proc) proc.kill('SIGTERM');
  fs.rmSync(TMP, { recursive: true, force: true });
});

test('redocly lint passes (no errors, no warnings)', () => {
  const cli = path.join(here, 'node_modules', '@redocly', 'cli', 'bin', 'cli.js');
  assert.ok(fs.existsSync(cli), 'npm packages missing: run scripts/setup.sh (npm ci in tests/web)');
  const r = spawnSync(process.execPath, [cli, 'lint', '--config', path.join(here, 'redocly.yaml'), '--format', 'stylish', path.join(OUT, 'openapi.json')], {
    encoding: 'utf8',
    env: { ...process.env, REDOCLY_TELEMETRY: 'off', REDOCLY_SUPPRESS_UPDATE_NOTICE: 'true', NO_COLOR: '1' },
  });
  fs.writeFileSync(path.join(OUT, 'redocly-lint.txt'), r.stdout + r.stderr);
  assert.equal(r.status, 0, r.stdout + r.stderr);
  // Findings are lines "LINE:COL  error|warning  rule  message".
  assert.doesNotMatch(r.stdout + r.stderr, /^\s*\d+:\d+\s+(error|warning)\b/m, r.stdout + r.stderr);
});

test('every route of the issue is described', () => {
  const want = {
    '/api/v1/jobs': ['get', 'post'],
    '/api/v1/jobs/{id}': ['get'],
    '/api/v1/jobs/{id}/cancel': ['post'],
    '/api/v1/jobs/{id}/trajectories/{name}': ['get'],
    '/api/v1/jobs/{id}/plots/{name}.png': ['get'],
    '/api/v1/jobs/{id}/junit.xml': ['get'],
    '/api/v1/jobs/{id}/badge.svg': ['get'],
    '/api/v1/events': ['get'],
    '/api/v1/models/{id}': ['get'],
    '/api/v1/datasets': ['get', 'post'],
    '/metrics': ['get'],
    '/healthz': ['get'],
    '/api/v1/openapi.json': ['get'],
    '/': ['get'],
  };
  for (const [p, methods] of Object.entries(want)) {
    assert.ok(doc.paths[p], `${p} is missing`);
    for (const m of methods) assert.ok(doc.paths[p][m], `${m.toUpperCase()} ${p} is missing`);
  }
  assert.ok(doc.paths['/api/v1/events'].get.responses['200'].content['text/event-stream']);
  assert.ok(doc.components.schemas.JobSummary.properties.key_metrics);
});

test('every described GET route without parameters answers as described', async () => {
  for (const [p, ops] of Object.entries(doc.paths)) {
    if (!ops.get || p.includes('{') || p === '/api/v1/events') continue;
    const res = await get(base + p);
    assert.ok(ops.get.responses[String(res.status)], `GET ${p} answered ${res.status}, not described`);
    const type = (res.headers.get('content-type') || '').split(';')[0];
    const content = ops.get.responses[String(res.status)].content || {};
    assert.ok(Object.keys(content).length === 0 || content[type], `GET ${p}: ${type} is not among ${Object.keys(content)}`);
    await res.arrayBuffer();
  }
});
