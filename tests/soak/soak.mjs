// Soak: mixed load against the real `jointlab serve --workers 2` for SECONDS, sampling the RSS
// of the server and of each worker every 10 s. Node's own fetch; no dependencies.
//
//   node tests/soak/soak.mjs --binary build/jointlab --seconds 3600 [--out DIR]
//
// The load, from four loops running at once:
//   - submit: short simulate jobs (0.3 s of a sine), one a second, and an experiment
//     (the paper's, defaults) every 120 s;
//   - read: a random known job's document, a list page (following the cursor), a finished
//     job's trajectory list, a plot (PNG), its JUnit report and badge, /metrics, /healthz;
//   - stream: the event stream of every job, 15 s at a time (reconnecting), which must carry
//     the submitted jobs' job_finished events;
//   - a second reader like the first.
// At the end every submitted job must have finished (succeeded), no request may have failed
// (an HTTP status other than the one expected, a reset, a timeout), and no process's RSS may
// have grown by more than 5 % from the sample at 10 minutes (at half the run, for a run shorter
// than 20 minutes) to the end. Prints one line per figure and `soak: PASS` or `soak: FAIL`;
// exits 0 only on PASS.
import { spawn } from 'node:child_process';
import fs from 'node:fs';
import os from 'node:os';
import path from 'node:path';

const args = Object.fromEntries(
  process.argv.slice(2).reduce((acc, a, i, all) => (a.startsWith('--') ? [...acc, [a.slice(2), all[i + 1]]] : acc), []),
);
const BINARY = path.resolve(args.binary || 'build/jointlab');
const SECONDS = Number(args.seconds || 60);
const OUT = path.resolve(args.out || fs.mkdtempSync(path.join(os.tmpdir(), 'jointlab_soak_')));
const SAMPLE_MS = 10_000;
const GROWTH_LIMIT = 0.05;
const BASELINE_S = SECONDS >= 1200 ? 600 : SECONDS / 2;

if (!Number.isFinite(SECONDS) || SECONDS < 10) {
  console.error('soak: --seconds must be a number >= 10');
  process.exit(2);
}
if (!fs.existsSync(BINARY)) {
  console.error(`soak: ${BINARY} does not exist (build first: ./scripts/build.sh)`);
  process.exit(2);
}
fs.mkdirSync(OUT, { recursive: true });

const sleep = (ms) => new Promise((r) => setTimeout(r, ms));
const stats = { requests: 0, errors: 0, errorSamples: [], submitted: 0, experiments: 0, streams: 0, streamEvents: 0, streamFinished: 0 };
const jobs = new Map(); // id -> type
const finished = []; // ids of succeeded jobs seen by readers
let stopping = false;

function fail(what) {
  stats.errors += 1;
  if (stats.errorSamples.length < 20) stats.errorSamples.push(`${new Date().toISOString()} ${what}`);
}

// One request; counts it, and counts an error unless the status is one of `ok`.
async function call(base, method, url, { body, ok = [200], timeoutMs = 60_000 } = {}) {
  stats.requests += 1;
  const ctl = new AbortController();
  const timer = setTimeout(() => ctl.abort(), timeoutMs);
  try {
    const res = await fetch(base + url, {
      method,
      body: body === undefined ? undefined : JSON.stringify(body),
      headers: body === undefined ? {} : { 'Content-Type': 'application/json' },
      signal: ctl.signal,
    });
    const buf = Buffer.from(await res.arrayBuffer());
    if (!ok.includes(res.status)) fail(`${method} ${url}: ${res.status} ${buf.toString('utf8', 0, 200)}`);
    return { status: res.status, buf, json: () => JSON.parse(buf.toString('utf8')) };
  } catch (e) {
    fail(`${method} ${url}: ${e.name === 'AbortError' ? 'timed out' : e.message}`);
    return { status: 0, buf: Buffer.alloc(0), json: () => ({}) };
  } finally {
    clearTimeout(timer);
  }
}

// --- the server and its workers ----------------------------------------------------------------

function startServer() {
  const portFile = path.join(OUT, 'port');
  fs.rmSync(portFile, { force: true });
  const log = fs.openSync(path.join(OUT, 'server.log'), 'w');
  const proc = spawn(BINARY, ['serve', '--db', path.join(OUT, 'jointlab.db'), '--listen', '127.0.0.1:0', '--port-file', portFile, '--workers', '2'],
    { stdio: ['ignore', log, log] });
  return { proc, portFile };
}

async function waitForPort(portFile) {
  for (let i = 0; i < 300; i += 1) {
    if (fs.existsSync(portFile)) {
      const port = fs.readFileSync(portFile, 'utf8').trim();
      if (port) return `http://127.0.0.1:${port}`;
    }
    await sleep(100);
  }
  throw new Error('the server did not write its port file within 30 s');
}

function rssKb(pid, field = 'VmRSS') {
  try {
    const m = new RegExp(`${field}:\\s+(\\d+)`).exec(fs.readFileSync(`/proc/${pid}/status`, 'utf8'));
    return m ? Number(m[1]) : null;
  } catch {
    return null;
  }
}

function childrenOf(pid) {
  const out = [];
  for (const d of fs.readdirSync('/proc')) {
    if (!/^\d+$/.test(d)) continue;
    try {
      const stat = fs.readFileSync(`/proc/${d}/stat`, 'utf8');
      const ppid = Number(stat.slice(stat.lastIndexOf(')') + 2).split(' ')[1]);
      if (ppid === pid) out.push(Number(d));
    } catch {
      // gone between readdir and read
    }
  }
  return out.sort((a, b) => a - b);
}

// --- the loops ---------------------------------------------------------------------------------

const SIMULATE = { type: 'simulate', name: 'soak simulate', reference: { kind: 'sine', duration: 0.3 } };
const EXPERIMENT = { type: 'experiment', name: 'soak experiment' };

async function submitLoop(base, t0) {
  let nextExperiment = 5_000;
  while (!stopping) {
    const now = Date.now() - t0;
    const experiment = now >= nextExperiment;
    if (experiment) nextExperiment += 120_000;
    const r = await call(base, 'POST', '/api/v1/jobs', { body: experiment ? EXPERIMENT : SIMULATE, ok: [201, 202] });
    if (r.status === 201 || r.status === 202) {
      const id = r.json().id;
      jobs.set(id, experiment ? 'experiment' : 'simulate');
      stats.submitted += 1;
      if (experiment) stats.experiments += 1;
    }
    await sleep(1000);
  }
}

function pick(list) {
  return list[Math.floor(Math.random() * list.length)];
}

async function readLoop(base) {
  let cursor = null;
  while (!stopping) {
    const ids = [...jobs.keys()];
    if (ids.length) {
      const r = await call(base, 'GET', `/api/v1/jobs/${pick(ids)}`);
      if (r.status === 200 && r.json().status === 'succeeded') finished.push(r.json().id);
    }
    const page = await call(base, 'GET', `/api/v1/jobs?limit=20${cursor ? `&cursor=${encodeURIComponent(cursor)}` : ''}`);
    if (page.status === 200) cursor = page.json().next_cursor || null;
    if (finished.length) {
      const id = pick(finished);
      const doc = await call(base, 'GET', `/api/v1/jobs/${id}`);
      if (doc.status === 200) {
        const d = doc.json();
        await call(base, 'GET', `/api/v1/jobs/${id}/trajectories`);
        if (d.plots && d.plots.length) await call(base, 'GET', `/api/v1/jobs/${id}/plots/${pick(d.plots).name}.png`);
        await call(base, 'GET', `/api/v1/jobs/${id}/junit.xml`);
        await call(base, 'GET', `/api/v1/jobs/${id}/badge.svg`);
      }
      if (finished.length > 5000) finished.splice(0, 2500);
    }
    await call(base, 'GET', '/metrics');
    await call(base, 'GET', '/healthz');
    await sleep(50);
  }
}

// The event stream of every job, read for 15 s at a time (a client that reconnects): the
// submit loop's jobs must show up in it as they are created and finish.
async function streamLoop(base) {
  while (!stopping) {
    stats.requests += 1;
    stats.streams += 1;
    const ctl = new AbortController();
    const timer = setTimeout(() => ctl.abort(), 15_000);
    let text = '';
    try {
      const res = await fetch(`${base}/api/v1/events`, { signal: ctl.signal });
      if (res.status !== 200) {
        fail(`GET /api/v1/events: ${res.status}`);
      } else {
        const reader = res.body.getReader();
        for (;;) {
          const { done, value } = await reader.read();
          if (done) break;
          text += Buffer.from(value).toString('utf8');
          if (stopping) ctl.abort();
        }
        fail('GET /api/v1/events: the stream ended before the client closed it');
      }
    } catch (e) {
      if (e.name !== 'AbortError') fail(`GET /api/v1/events: ${e.message}`);
    } finally {
      clearTimeout(timer);
    }
    stats.streamEvents += (text.match(/^event: /gm) || []).length;
    stats.streamFinished += (text.match(/^event: job_finished/gm) || []).length;
  }
}

// --- the run -----------------------------------------------------------------------------------

const { proc, portFile } = startServer();
let serverExit = null;
proc.on('exit', (code, signal) => { serverExit = { code, signal }; });
const base = await waitForPort(portFile);
const t0 = Date.now();
const samples = []; // { t, pids: { pid: kb } }
let workerPids = childrenOf(proc.pid);
const sample = () => {
  const kids = childrenOf(proc.pid);
  const pids = { [proc.pid]: rssKb(proc.pid) };
  for (const k of kids) pids[k] = rssKb(k);
  // The server's resident memory split into heap and anonymous maps vs mapped files.
  const server = { anon: rssKb(proc.pid, 'RssAnon'), file: rssKb(proc.pid, 'RssFile') };
  samples.push({ t: (Date.now() - t0) / 1000, pids, server });
  for (const k of kids) if (!workerPids.includes(k)) fail(`a new worker process ${k} appeared (a worker died)`);
  workerPids = kids;
};
// The server's allocator, from its own /metrics: in use vs freed-but-kept (fragmentation).
const heap = []; // { t, in_use, free, mmapped, arenas } bytes
const sampleHeap = async () => {
  const r = await call(base, 'GET', '/metrics');
  if (r.status !== 200) return;
  const text = r.buf.toString('utf8');
  const get = (name) => {
    const m = new RegExp(`^${name} (\\d+)$`, 'm').exec(text);
    return m ? Number(m[1]) : null;
  };
  heap.push({ t: (Date.now() - t0) / 1000, in_use: get('jointlab_heap_in_use_bytes'),
    free: get('jointlab_heap_free_bytes'), mmapped: get('jointlab_heap_mmapped_bytes'),
    arenas: get('jointlab_heap_arenas') });
};
sample();
await sampleHeap();
const sampler = setInterval(() => { sample(); sampleHeap(); }, SAMPLE_MS);
const loops = [submitLoop(base, t0), readLoop(base), readLoop(base), streamLoop(base)];
await sleep(SECONDS * 1000);
stopping = true;
await Promise.all(loops);
clearInterval(sampler);
sample();
await sampleHeap();

// Every job finishes.
const deadline = Date.now() + 300_000;
let unfinished = [...jobs.keys()];
let failedJobs = [];
while (unfinished.length && Date.now() < deadline) {
  const still = [];
  for (const id of unfinished) {
    const r = await call(base, 'GET', `/api/v1/jobs/${id}`);
    const status = r.status === 200 ? r.json().status : 'unknown';
    if (status === 'queued' || status === 'running') still.push(id);
    else if (status !== 'succeeded') failedJobs.push(`${id} ${status}`);
  }
  unfinished = still;
  if (unfinished.length) await sleep(1000);
}
// Jobs finish about once a second: streams that saw none of them are broken.
if (stats.streamFinished === 0) fail('the event streams saw no job_finished event');
proc.kill('SIGTERM');
await new Promise((r) => (serverExit ? r() : proc.on('exit', r)));

// Memory: each process's RSS at the baseline sample and at the end.
const base_ = samples.find((s) => s.t >= BASELINE_S) || samples[0];
const last = samples[samples.length - 1];
const first = samples[0];
const lines = [];
let growthOk = true;
for (const pid of Object.keys(last.pids)) {
  const role = Number(pid) === proc.pid ? 'server' : 'worker';
  const a = first.pids[pid], b = base_.pids[pid], c = last.pids[pid];
  if (b == null || c == null) continue;
  const growth = (c - b) / b;
  if (growth > GROWTH_LIMIT) growthOk = false;
  lines.push(`soak rss ${role} ${pid}: start ${a ?? '-'} KiB, at ${Math.round(base_.t)} s ${b} KiB, end ${c} KiB (${(100 * growth).toFixed(1)} %)`);
}
if (last.server && base_.server)
  lines.push(`soak rss server anon/file: at ${Math.round(base_.t)} s ${base_.server.anon}/${base_.server.file} KiB, end ${last.server.anon}/${last.server.file} KiB`);
const heapBase = heap.find((h) => h.t >= BASELINE_S) || heap[0];
const heapLast = heap[heap.length - 1];
const mib = (v) => (v == null ? '-' : (v / 1048576).toFixed(1));
if (heapBase && heapLast)
  lines.push(`soak heap server in use/free/mmapped MiB, arenas: at ${Math.round(heapBase.t)} s ` +
    `${mib(heapBase.in_use)}/${mib(heapBase.free)}/${mib(heapBase.mmapped)}, ${heapBase.arenas}; ` +
    `end ${mib(heapLast.in_use)}/${mib(heapLast.free)}/${mib(heapLast.mmapped)}, ${heapLast.arenas}`);
fs.writeFileSync(path.join(OUT, 'rss.json'), JSON.stringify(samples));
fs.writeFileSync(path.join(OUT, 'heap.json'), JSON.stringify(heap));
console.log(`soak: ${SECONDS} s against serve --workers 2 (${os.cpus().length} cores); files in ${OUT}`);
console.log(`soak requests: ${stats.requests}, errors: ${stats.errors}`);
console.log(`soak jobs: ${stats.submitted} submitted (${stats.experiments} experiments), ${stats.submitted - unfinished.length - failedJobs.length} succeeded, ${failedJobs.length} failed, ${unfinished.length} unfinished`);
console.log(`soak event streams: ${stats.streams}, ${stats.streamEvents} events (${stats.streamFinished} job_finished)`);
for (const l of lines) console.log(l);
for (const e of stats.errorSamples) console.log(`soak error: ${e}`);
for (const f of failedJobs.slice(0, 10)) console.log(`soak failed job: ${f}`);
const pass = stats.errors === 0 && failedJobs.length === 0 && unfinished.length === 0 && growthOk && stats.submitted > 0;
console.log(`soak: ${pass ? 'PASS' : 'FAIL'}${growthOk ? '' : ` (memory grew more than ${100 * GROWTH_LIMIT} %)`}`);
process.exit(pass ? 0 : 1);
