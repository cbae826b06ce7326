// One job: live status and progress, cancel, the metrics beside the paper's figures, thresholds,
// plots, downloads, lineage (data -> model -> controller -> run), the spec, "run again", delete.
import { ApiError, cancelJob, deleteJob, getDataset, getJob, getModel, urls } from '../api.js';
import { childrenCard, studyCard } from './study.js';
import { dl, h, replace, section } from '../dom.js';
import { PAPER_FIGURES, duration, higherIsBetter, metricCatalogue, metricInfo, jobDuration, jobName, metricLabel, metricValue, num, when } from '../format.js';
import { onJobEvent, onPoll } from '../live.js';
import { go, href } from '../nav.js';
import { changedParameters, showValue } from '../params.js';
import { column, displayOf, getTrajectory, lineChart, linkGroup, minus, overlayChart, timeOf } from '../plot.js';
import { deleteControl, errorBanner, loading, progressBar, statusBadge, updateProgress, verdict } from '../widgets.js';

const TERMINAL = new Set(['succeeded', 'failed', 'cancelled']);

export async function render(main, route) {
  await metricCatalogue; // which way each metric is better, from the server
  const id = route.id;
  if (!id) {
    go('#/jobs', true);
    return;
  }
  replace(main, loading('Loading job ' + id));
  let doc;
  try {
    doc = await getJob(id);
  } catch (e) {
    replace(main, h('h1', null, 'Job ' + id), errorBanner(e), h('p', null, h('a', { href: '#/jobs' }, '← all jobs')));
    return;
  }

  let progressEl = null;
  let durationEl = null;
  let cancelBtn = null;
  let statusEl = null;

  function draw() {
    progressEl = null;
    const running = !TERMINAL.has(doc.status);
    statusEl = statusBadge(doc.status);
    durationEl = h('span', { class: 'duration' }, duration(jobDuration(doc)));
    cancelBtn = running ? h('button', { type: 'button', id: 'cancel-job', class: 'danger', disabled: doc.cancel_requested }, doc.cancel_requested ? 'Cancelling...' : 'Cancel') : null;
    if (cancelBtn) cancelBtn.addEventListener('click', onCancel);
    const again = h('a', { class: 'button', href: href('#/new', { from: doc.id }), id: 'run-again' }, 'Run again with changes');
    const compare = h('a', { class: 'button', href: href('#/compare', { ids: doc.id }) }, 'Compare with...');

    const head = h('div', { class: 'page-head' },
      h('div', null,
        h('p', { class: 'crumbs' }, h('a', { href: '#/jobs' }, 'Jobs'), ' / ', h('code', null, doc.id)),
        h('h1', { id: 'job-title' }, jobName(doc), ' ', statusEl)),
      h('span', { class: 'spacer' }),
      cancelBtn, again, compare,
      running ? null : deleteControl('this job', (cascade, dryRun) => deleteJob(doc.id, cascade, dryRun), () => go('#/jobs'), 'delete-job'));

    const facts = dl([
      ['type', doc.type],
      ['created', when(doc.created_at)],
      ['started', when(doc.started_at)],
      ['finished', when(doc.finished_at)],
      ['duration', durationEl],
      ['attempt', `${doc.attempt} of ${doc.max_attempts}`],
      doc.worker ? ['worker', doc.worker] : null,
      doc.parent_id ? ['study', h('a', { href: `#/job/${doc.parent_id}`, id: 'parent-study' }, doc.parent_id)] : null,
    ]);

    const parts = [head, facts];
    if (running) {
      progressEl = progressBar(doc);
      parts.push(h('section', { class: 'card', id: 'progress-card' }, h('h2', null, 'Progress'), progressEl, doc.note ? h('p', { class: 'muted' }, doc.note) : null));
    }
    if (doc.error && doc.error.message) {
      // A cancel someone asked for is no failure: said plainly, not in red.
      if (doc.status === 'cancelled' && doc.error.code === 'cancelled') parts.push(h('p', { class: 'note-banner', role: 'status', id: 'cancel-note' }, 'Cancelled: ', doc.error.message));
      else parts.push(errorBanner(new ApiError(0, doc.error.code, doc.error.message, doc.error.field), doc.status === 'cancelled' ? 'Cancelled:' : 'Failed:'));
    }
    for (const w of doc.warnings || []) parts.push(h('p', { class: 'warn-banner', role: 'note' }, 'Warning: ', w));
    const sofar = Array.isArray(doc.progress_history) && doc.progress_history.length ? historyCard(doc) : null;
    if (sofar) parts.push(sofar);
    const collapsed = collapseNote(doc);
    if (collapsed) parts.push(collapsed);
    if (doc.metrics && Object.keys(doc.metrics).length) parts.push(metricsCard(doc));
    if (doc.thresholds && Object.keys(doc.thresholds).length) parts.push(thresholdsCard(doc));
    const study = doc.type === 'study' ? studyCard(doc) : null;
    if (study) parts.push(study);
    if (doc.type === 'study' && running) parts.push(childrenCard(doc));
    const charts = TERMINAL.has(doc.status) && doc.trajectories && doc.trajectories.length ? chartsCard(doc) : null;
    if (charts) parts.push(charts);
    if (TERMINAL.has(doc.status)) parts.push(plotsCard(doc));
    if ((doc.trajectories && doc.trajectories.length) || (doc.models && doc.models.length)) parts.push(dataCard(doc));
    const lineage = h('section', { class: 'card', id: 'lineage' }, h('h2', null, 'Lineage'), loading('Following the lineage'));
    parts.push(lineage);
    const params = h('section', { class: 'card', id: 'parameters' }, h('h2', null, 'Parameters'), loading('Comparing with the defaults'));
    if (doc.type !== 'study') parts.push(params);
    parts.push(specCard(doc));
    if (TERMINAL.has(doc.status)) parts.push(ciCard(doc));
    if (doc.timing || doc.versions) parts.push(timingCard(doc));
    replace(main, parts);
    fillLineage(lineage, doc);
    if (doc.type !== 'study') fillParameters(params, doc);
  }

  async function onCancel() {
    cancelBtn.disabled = true;
    cancelBtn.textContent = 'Cancelling...';
    try {
      doc = await cancelJob(doc.id);
      draw();
    } catch (e) {
      cancelBtn.disabled = false;
      cancelBtn.textContent = 'Cancel';
      cancelBtn.after(errorBanner(e, 'Not cancelled:'));
    }
  }

  async function reload() {
    try {
      const fresh = await getJob(id);
      // A finished job's page is drawn again only when the document changed: an event replayed
      // for it must not throw away the lineage and parameters cards it is still filling.
      const changed = signature(fresh) !== signature(doc);
      doc = fresh;
      if (changed) draw();
      else if (progressEl) updateProgress(progressEl, doc);
    } catch {
      /* the next event or poll retries */
    }
  }

  draw();

  const offEvents = onJobEvent((kind, job) => {
    if (job.id !== id) return;
    if (kind === 'job_progress' && progressEl && job.status === doc.status) {
      doc.progress = job.progress;
      updateProgress(progressEl, job);
      return;
    }
    reload();
  });
  const offPoll = onPoll(() => {
    if (!TERMINAL.has(doc.status)) reload();
  });
  const ticker = setInterval(() => {
    if (doc.status === 'running' && durationEl) durationEl.textContent = duration(jobDuration(doc));
  }, 1000);
  return () => {
    offEvents();
    offPoll();
    clearInterval(ticker);
  };
}

function metricsCard(doc) {
  const m = doc.metrics;
  const children = [];
  if (doc.type === 'experiment') {
    const rows = PAPER_FIGURES.filter((f) => f.metric in m).map((f) => {
      const v = m[f.metric];
      return h('tr', { dataset: { metric: f.metric } },
        h('th', { scope: 'row' }, f.label),
        h('td', { class: 'num' }, metricValue(f.metric, f.paper)),
        h('td', { class: 'num ours' }, metricValue(f.metric, v)),
        h('td', { class: 'num' }, versusPaper(f, v)),
        h('td', { class: 'muted' }, f.where, ' · ', h('code', null, f.metric)));
    });
    children.push(h('h3', null, 'Beside the paper'), h('div', { class: 'table-wrap' }, h('table', { class: 'paper', id: 'paper-table' },
      h('thead', null, h('tr', null, h('th', { scope: 'col' }, 'figure'), h('th', { scope: 'col', class: 'num' }, 'paper'), h('th', { scope: 'col', class: 'num' }, 'this job'), h('th', { scope: 'col', class: 'num' }, 'vs paper'), h('th', { scope: 'col' }, 'measured on'))),
      h('tbody', null, rows))));
  }
  if (doc.type === 'experiment') children.push(...experimentModels(doc));
  if (doc.type === 'identify') children.push(...modelComparison(doc));
  const names = Object.keys(m).sort();
  const all = h('table', { class: 'metrics', id: 'metrics-table' },
    h('thead', null, h('tr', null, h('th', { scope: 'col' }, 'metric'), h('th', { scope: 'col', class: 'num' }, 'value'), h('th', { scope: 'col' }, 'name'))),
    h('tbody', null, names.map((n) => h('tr', { dataset: { metric: n } }, h('th', { scope: 'row', title: (metricInfo(n) || {}).definition || '' }, metricLabel(n)), h('td', { class: 'num' }, metricValue(n, m[n])), h('td', null, h('code', null, n))))));
  const details = h('details', { open: doc.type !== 'experiment' }, h('summary', null, `All ${names.length} metrics`), h('div', { class: 'table-wrap' }, all));
  children.push(details);
  return h('section', { class: 'card', id: 'metrics' }, h('h2', null, 'Metrics'), children);
}

/** An identification's model beside the linear model and doing nothing (y = u), on the fitted,
 * validation and test records, then per record; the structure kept and why. */
function modelComparison(doc) {
  const m = doc.metrics;
  const unit = 'rknn_rmse_mm' in m ? 'mm' : 'deg';
  const models = [['rknn', 'model'], ['linear', `linear OE(${m.linear_order ?? '?'})`], ['identity', 'y = u']];
  const roles = [['', 'fitted'], ['validation_', 'validation'], ['test_', 'test']].filter(([p]) => `rknn_${p}rmse_${unit}` in m);
  const cell = (v, best) => h('td', { class: best ? 'num best' : 'num' }, typeof v === 'number' ? `${num(v)} ${unit}` : '–');
  const rows = [];
  for (const [p, label] of roles) {
    for (const [what, name] of [['rmse', 'RMSE'], ['max_error', 'max error']]) {
      const vals = models.map(([k]) => m[`${k}_${p}${what}_${unit}`]);
      const best = Math.min(...vals.filter((v) => typeof v === 'number'));
      rows.push(h('tr', { dataset: { role: label, what } }, h('th', { scope: 'row' }, `${label} ${name}`), vals.map((v) => cell(v, v === best))));
    }
  }
  const out = [h('h3', null, 'Model, linear model, doing nothing'),
    h('div', { class: 'table-wrap' }, h('table', { class: 'paper', id: 'model-table' },
      h('thead', null, h('tr', null, h('th', { scope: 'col' }, 'records'), models.map(([, label]) => h('th', { scope: 'col', class: 'num' }, label)))),
      h('tbody', null, rows)))];
  const sel = doc.reports && doc.reports.selection;
  if (sel) out.push(h('p', { class: 'muted', id: 'selection' }, `Structure kept: ${structureName(sel.structure)}`, sel.statement ? ` — ${sel.statement}` : ''));
  const compared = structuresCompared(sel);
  if (compared) out.push(compared);
  if (doc.records && doc.records.length > 1) {
    out.push(h('div', { class: 'table-wrap' }, h('table', { class: 'metrics', id: 'records-table' },
      h('thead', null, h('tr', null, ['record', 'role', 'samples', 'model RMSE', 'linear RMSE', 'y = u RMSE'].map((t) => h('th', { scope: 'col' }, t)))),
      h('tbody', null, doc.records.map((r) => h('tr', null, h('td', null, h('code', null, r.name)), h('td', null, r.role), h('td', { class: 'num' }, String(r.samples)),
        [r.rknn_rmse, r.linear_rmse, r.identity_rmse].map((v) => h('td', { class: 'num' }, `${num(v)} ${r.unit}`))))))));
  }
  return out;
}

const STRUCTURES = [
  ['linear', 'linear OE model'],
  ['linear_rknn', 'linear + neural correction'],
  ['joint', 'grey-box joint model'],
  ['rknn', "the paper's RKNN"],
];

function structureName(key) {
  const f = STRUCTURES.find(([k]) => k === key);
  return f ? f[1] : key;
}

/** The structures an identify job fitted and compared (reports.selection.candidates), as a
 * table: each one's RMSE on the records it was chosen on, the checks it passed, the kept one
 * marked; null when the job compared none. */
function structuresCompared(sel) {
  const c = sel && sel.candidates;
  if (!c || typeof c !== 'object') return null;
  const fitted = STRUCTURES.filter(([k]) => typeof c[`${k}_rmse`] === 'number');
  if (fitted.length < 2) return null;
  const unit = c.unit || '';
  const best = Math.min(...fitted.map(([k]) => c[`${k}_rmse`]));
  const verdict = (k) => {
    if (k === 'linear') return 'the bar the others must clear';
    const says = [];
    if (c[`${k}_gains_min_gain`] === false) says.push(`does not beat the linear model by ${Math.round((c.min_gain ?? 0) * 100)} %`);
    if (c[`${k}_no_worse_than_linear_on_each_record`] === false) says.push('worse than the linear model on a record');
    if (c[`${k}_refused_on_a_record`]) says.push('refused on a record');
    if (c[`${k}_stopped_early`]) says.push('stopped early (it could not reach the bar)');
    return says.length ? says.join('; ') : 'passes every check';
  };
  const rows = fitted.map(([k, name]) => {
    const kept = c.kept === k || (!c.kept && sel.structure === k);
    const v = c[`${k}_rmse`];
    return h('tr', { class: kept ? 'kept' : null, dataset: { structure: k } },
      h('th', { scope: 'row' }, name, kept ? h('span', { class: 'badge ok', title: 'the model this job returns' }, ' kept') : null),
      h('td', { class: v === best ? 'num best' : 'num' }, `${num(v)} ${unit}`),
      h('td', null, verdict(k)));
  });
  return h('div', { class: 'table-wrap', id: 'structures' },
    h('table', { class: 'metrics', id: 'structures-table' },
      h('caption', null, `Structures fitted and compared, by RMSE on the ${c.on || 'validation'} records`),
      h('thead', null, h('tr', null, ['structure', 'RMSE', 'checks'].map((t) => h('th', { scope: 'col' }, t)))),
      h('tbody', null, rows)));
}

/** An experiment's models (the RKNN, the linear OE model and, where fitted, the grey-box joint
 * model) on the window and the hold-out, which one the controller was trained through and why,
 * and the guard's decision. */
function experimentModels(doc) {
  const m = doc.metrics;
  if (!('linear_holdout_rmse_deg' in m)) return [];
  const through = m.controller_through_joint === 1 ? 'joint' : m.controller_through_linear === 1 ? 'linear' : 'rknn';
  const cols = [['rknn', 'RKNN'], ['linear', `linear OE(${m.linear_order ?? '?'})`]];
  if ('joint_holdout_rmse_deg' in m) cols.push(['joint', 'grey-box joint']);
  const figures = [['window RMSE', (k) => m[`${k}_rmse_deg`]], ['window max error', (k) => m[`${k}_max_error_deg`]],
    ['hold-out RMSE', (k) => m[`${k}_holdout_rmse_deg`]], ['hold-out max error', (k) => m[`${k}_holdout_max_error_deg`]]];
  const rows = figures.map(([label, get]) => {
    const vals = cols.map(([k]) => get(k));
    const best = Math.min(...vals.filter((v) => typeof v === 'number'));
    return h('tr', null, h('th', { scope: 'row' }, label), vals.map((v) => h('td', { class: v === best ? 'num best' : 'num' }, typeof v === 'number' ? `${num(v)} deg` : '–')));
  });
  const out = [h('h3', null, 'The model the controller went through'),
    h('div', { class: 'table-wrap' }, h('table', { class: 'paper', id: 'experiment-models' },
      h('thead', null, h('tr', null, h('th', { scope: 'col' }, 'figure'), cols.map(([k, label]) => h('th', { scope: 'col', class: k === through ? 'num ours' : 'num' }, k === through ? `${label} (used)` : label)))),
      h('tbody', null, rows)))];
  const model = doc.reports && doc.reports.model;
  if (model && model.statement) out.push(h('p', { class: 'muted', id: 'model-statement' }, model.statement));
  const guard = doc.reports && doc.reports.guard;
  if (guard && guard.reason) out.push(h('p', { class: guard.controller_applied ? 'muted' : 'warn-banner', id: 'guard-reason' }, `Guard: ${guard.reason}`));
  return out;
}

/** How far a figure is from the paper's: relative, coloured when it is a goal (not the
 * uncontrolled plant's baseline, which only shows that the plant matches the paper's). */
function versusPaper(f, v) {
  if (typeof v !== 'number' || !f.paper) return '';
  const rel = (v - f.paper) / Math.abs(f.paper);
  const text = `${rel >= 0 ? '+' : '−'}${num(Math.abs(rel) * 100, 3)} %`;
  if (f.metric.startsWith('baseline_')) return h('span', { class: 'delta same', title: 'the plant without controller: should match the paper' }, text);
  const better = higherIsBetter(f.metric) ? v >= f.paper : v <= f.paper;
  return h('span', { class: better ? 'delta good' : 'delta bad', title: better ? 'as good as the paper or better' : 'worse than the paper' }, text);
}

function thresholdsCard(doc) {
  const rows = Object.entries(doc.thresholds).map(([metric, t]) =>
    h('tr', { dataset: { metric }, class: t.passed ? 'pass' : 'fail' },
      h('th', { scope: 'row' }, h('code', null, metric)),
      h('td', null, t.kind === 'min' ? '≥' : '≤'),
      h('td', { class: 'num' }, metricValue(metric, t.limit)),
      h('td', { class: 'num' }, metricValue(metric, t.value)),
      h('td', null, verdict(t.passed))));
  const passed = Object.values(doc.thresholds).filter((t) => t.passed).length;
  const total = Object.keys(doc.thresholds).length;
  return h('section', { class: 'card', id: 'thresholds' },
    h('h2', null, `Thresholds: ${passed} of ${total} met`),
    h('div', { class: 'table-wrap' }, h('table', { class: 'thresholds' },
      h('thead', null, h('tr', null, h('th', { scope: 'col' }, 'metric'), h('th', { scope: 'col' }, ''), h('th', { scope: 'col', class: 'num' }, 'limit'), h('th', { scope: 'col', class: 'num' }, 'value'), h('th', { scope: 'col' }, 'verdict'))),
      h('tbody', null, rows))));
}

function plotsCard(doc) {
  const plots = doc.plots || [];
  if (!plots.length) return section('Plots', h('p', { class: 'muted' }, doc.status === 'succeeded' ? 'This job has no plots.' : 'No plots: the job did not finish.'));
  return h('section', { class: 'card', id: 'plots' }, h('h2', null, 'Plots'),
    h('div', { class: 'plots' }, plots.map((p) => plotFigure(doc.id, p))));
}

/** A plot of a job as a figure with its title and links to larger renderings. */
export function plotFigure(jobId, p) {
  const src = urls.plot(jobId, p.name);
  const img = h('img', { src, alt: p.title || p.name, width: '1200', height: '600', dataset: { plot: p.name } });
  img.addEventListener('error', () => img.replaceWith(h('p', { class: 'error-banner' }, `The plot ${p.name} could not be loaded.`)));
  return h('figure', { class: 'plot' },
    h('a', { href: src, target: '_blank', rel: 'noopener', title: 'Open the PNG' }, img),
    h('figcaption', null, p.title || p.name, ' · ',
      h('a', { href: src, download: `${jobId}-${p.name}.png` }, 'PNG'), ' · ',
      h('a', { href: urls.plot(jobId, p.name, 2400, 1200), target: '_blank', rel: 'noopener' }, '2400×1200')));
}

/** What a stored model is for: an identified model (rknn, linear_rknn) trains a controller, a
 * controller drives the joint. */
function useModel(m, controllerLabel) {
  return m.kind === 'controller'
    ? h('a', { href: href('#/new', { type: 'simulate', controller: m.id }) }, controllerLabel)
    : h('a', { href: href('#/new', { type: 'train_controller', model: m.id }) }, 'train a controller through it');
}

/** A model's deployable files (ONNX, C; the server names the download). */
function exportLinks(m) {
  if (m.kind !== 'controller' && m.kind !== 'rknn' && m.kind !== 'linear_rknn' && m.kind !== 'joint') return null;
  const what = { controller: 'controller', rknn: 'RKNN twin', linear_rknn: 'linear + neural twin', joint: 'grey-box joint twin' }[m.kind];
  const a = (format, precision, label) => h('a', { href: urls.modelExport(m.id, format, precision), download: '', class: 'export', title: `${what} as ${format === 'c' ? 'C99 (a tar of .h and .c)' : 'ONNX, opset 17'} in ${precision}` }, label);
  return [' · ', a('onnx', 'double', 'ONNX'), ' · ', a('c', 'double', 'C'), ' · ', a('c', 'float', 'C float')];
}

function dataCard(doc) {
  const parts = [];
  if (doc.trajectories && doc.trajectories.length) {
    parts.push(h('h3', null, 'Trajectories'), h('table', { class: 'downloads', id: 'trajectories' },
      h('thead', null, h('tr', null, h('th', { scope: 'col' }, 'name'), h('th', { scope: 'col', class: 'num' }, 'samples'), h('th', { scope: 'col', class: 'num' }, 'dt'), h('th', { scope: 'col' }, 'columns'), h('th', { scope: 'col' }, 'download'))),
      h('tbody', null, doc.trajectories.map((t) => h('tr', null,
        h('th', { scope: 'row' }, t.name),
        h('td', { class: 'num' }, String(t.samples)),
        h('td', { class: 'num' }, num(t.dt) + ' s'),
        h('td', null, h('code', null, (t.columns || []).join(', '))),
        h('td', null,
          h('a', { href: urls.trajectory(doc.id, t.name, 'csv'), download: `${doc.id}-${t.name}.csv` }, 'CSV'), ' · ',
          h('a', { href: urls.trajectory(doc.id, t.name, 'json'), download: `${doc.id}-${t.name}.json` }, 'JSON')))))));
  }
  if (doc.models && doc.models.length) {
    parts.push(h('h3', null, 'Models'), h('table', { class: 'downloads', id: 'models' },
      h('thead', null, h('tr', null, h('th', { scope: 'col' }, 'kind'), h('th', { scope: 'col' }, 'id'), h('th', { scope: 'col' }, 'download'), h('th', { scope: 'col' }, 'use it'))),
      h('tbody', null, doc.models.map((m) => h('tr', null,
        h('th', { scope: 'row' }, m.kind),
        h('td', null, h('code', null, m.id)),
        h('td', null, h('a', { href: urls.model(m.id), download: `model-${m.id}.json` }, 'JSON'),
          exportLinks(m)),
        h('td', null, useModel(m, 'simulate with this controller')))))));
  }
  // Wide tables scroll in their card on a phone, never the page.
  const wrapped = parts.map((p) => (p.tagName === 'TABLE' ? h('div', { class: 'table-wrap' }, p) : p));
  return h('section', { class: 'card', id: 'downloads' }, h('h2', null, 'Data and models'), wrapped);
}

// Columns shown on the signal chart (angles or positions), and what each error chart subtracts.
const SIGNALS = ['r', 'u', 'y', 'y_baseline', 'y_predicted', 'yhat', 'ylin'];
const LABELS = { r: 'r (reference)', u: 'u (command)', y: 'y (measured)', y_baseline: 'y with u = r', y_predicted: 'y predicted', yhat: 'ŷ (model)', ylin: 'ŷ linear' };

/** A warning when an accuracy is below zero: the model's largest error exceeds half the
 * signal's range there, so it predicts worse than a constant would (a collapsed model). */
function collapseNote(doc) {
  const m = doc.metrics || {};
  const bad = ['rknn_accuracy', 'rknn_validation_accuracy'].filter((k) => typeof m[k] === 'number' && m[k] < 0);
  if (!bad.length) return null;
  const where = bad.map((k) => `${k === 'rknn_accuracy' ? 'fitted' : 'validation'} accuracy ${metricValue(k, m[k])}`).join(', ');
  return h('p', { class: 'warn-banner', role: 'note', id: 'collapse-note' }, `Warning: the model has collapsed (${where}): its largest error exceeds half the signal's range, so it predicts worse than a constant. Do not train a controller through it; identify again (more iterations, another seed, or the linear model).`);
}

/** The unit the job's data are in ('rad' for a simulated joint). */
export function dataUnitOf(doc) {
  return (doc.reports && doc.reports.unit && doc.reports.unit.data) || 'rad';
}

/** A job that was cancelled or failed keeps the objectives its fits had reached: one series per
 * phase and stage, log10 of the objective against the iteration. */
function historyCard(doc) {
  const runs = doc.progress_history.filter((s) => Array.isArray(s.objective) && s.objective.length).map((s) => ({
    label: s.stage ? `${s.phase}: ${s.stage}` : s.phase,
    x: s.iteration,
    values: s.objective.map((v) => (v > 0 ? Math.log10(v) : null)),
    unit: 'log10',
  }));
  if (!runs.length) return null;
  const box = h('div', { class: 'uplot-box', id: 'chart-history' });
  const what = doc.status === 'cancelled' ? 'cancelled' : 'stopped';
  const card = h('section', { class: 'card', id: 'history' }, h('h2', null, 'Objective until it ' + (what === 'cancelled' ? 'was cancelled' : 'failed')),
    h('p', { class: 'muted' }, `What the job's optimisers had reached (${runs.map((r) => `${r.label}: ${r.x.length} reports, last at iteration ${r.x[r.x.length - 1]}`).join('; ')}).`), box);
  overlayChart(box, { title: 'Objective per iteration (log10)', runs, xLabel: "iteration (the job's progress count)" });
  return card;
}

/** Interactive charts of one trajectory at a time: its signals and its error, in the data's
 * unit (zoom, pan, hover read-out, series toggles). */
function chartsCard(doc) {
  const names = doc.trajectories.map((t) => t.name);
  const first = names.includes('run') ? 'run' : names[0];
  const select = h('select', { id: 'chart-trajectory', 'aria-label': 'Trajectory to chart' }, names.map((n) => h('option', { value: n, selected: n === first }, n)));
  const signals = h('div', { class: 'uplot-box', id: 'chart-signals' });
  const errors = h('div', { class: 'uplot-box', id: 'chart-error' });
  const status = h('p', { class: 'muted small' }, 'Drag to zoom, double-click to reset, wheel to zoom time, shift-drag to pan; click a legend entry to hide it.');
  const draw = async () => {
    replace(signals, loading('Loading ' + select.value));
    errors.replaceChildren();
    try {
      const traj = await getTrajectory(doc.id, select.value);
      drawTrajectory(traj, select.value, dataUnitOf(doc), signals, errors);
    } catch (e) {
      replace(signals, errorBanner(e, 'Cannot chart it:'));
    }
  };
  select.addEventListener('change', draw);
  const card = h('section', { class: 'card', id: 'charts' }, h('h2', null, 'Charts'), h('p', null, h('label', null, 'trajectory ', select)), status, signals, errors);
  requestAnimationFrame(draw);
  return card;
}

function drawTrajectory(traj, name, unit, signals, errors) {
  const t = timeOf(traj);
  const shown = SIGNALS.filter((c) => column(traj, c));
  const series = shown.map((c) => {
    const d = displayOf(c, unit);
    return { label: LABELS[c] || c, unit: d.unit, values: column(traj, c).map((v) => (v === null ? null : v * d.factor)) };
  });
  // Signals and errors share the time axis: hover and zoom on one move the other.
  const link = linkGroup();
  lineChart(signals, { title: `${name}: signals [${series[0] ? series[0].unit : ''}]`, x: t, series, link });
  const d = displayOf('y', unit);
  const errs = [];
  if (column(traj, 'y') && column(traj, 'r')) errs.push({ label: 'y − r (tracking error)', unit: d.unit, values: minus(column(traj, 'y'), column(traj, 'r'), d.factor) });
  if (column(traj, 'y') && column(traj, 'yhat')) errs.push({ label: 'y − ŷ (model error)', unit: d.unit, values: minus(column(traj, 'y'), column(traj, 'yhat'), d.factor) });
  if (column(traj, 'y') && column(traj, 'ylin')) errs.push({ label: 'y − ŷ linear', unit: d.unit, values: minus(column(traj, 'y'), column(traj, 'ylin'), d.factor) });
  // A controller's training trajectory has no measurement: its error is the model's prediction.
  if (!column(traj, 'y') && column(traj, 'yhat') && column(traj, 'r')) errs.push({ label: 'ŷ − r (model-predicted tracking error)', unit: d.unit, values: minus(column(traj, 'yhat'), column(traj, 'r'), d.factor) });
  if (column(traj, 'y_baseline') && column(traj, 'r')) errs.push({ label: 'y − r with u = r', unit: d.unit, values: minus(column(traj, 'y_baseline'), column(traj, 'r'), d.factor) });
  if (errs.length) lineChart(errors, { title: `${name}: error [${d.unit}]`, x: t, series: errs, height: 240, link });
}

/** The spec's fields that differ from its type's defaults, as a table of flat paths. */
async function fillParameters(card, doc) {
  const changed = doc.spec ? await changedParameters(doc.spec) : null;
  const title = h('h2', null, 'Parameters');
  if (!changed) {
    replace(card, title, h('p', { class: 'muted' }, 'The defaults could not be loaded: see the full spec below.'));
    return;
  }
  if (!changed.length) {
    replace(card, title, h('p', { class: 'muted' }, `Every field at the default of a ${doc.type} job.`));
    return;
  }
  // A stored dataset is shown by its name, its id on hover (data.id, validation[1].id, ...).
  const names = new Map();
  await Promise.all(changed.filter((c) => /^(data|validation|test)(\[\d+\])?\.id$/.test(c.path) && typeof c.value === 'string').map(async (c) => {
    try {
      const d = await getDataset(c.value);
      if (d && d.name) names.set(c.path, d.name);
    } catch {
      /* gone: the id alone */
    }
  }));
  const valueCell = (c) => names.has(c.path)
    ? h('td', { class: 'value', title: `dataset ${c.value}` }, h('a', { href: `#/datasets?id=${encodeURIComponent(c.value)}`, class: 'dataset-name' }, `"${names.get(c.path)}"`), ' ', h('code', { class: 'muted' }, c.value.slice(-8)))
    : h('td', { class: 'value' }, showValue(c.value));
  const table = h('table', { class: 'params', id: 'parameters-table' },
    h('thead', null, h('tr', null, h('th', { scope: 'col' }, 'parameter'), h('th', { scope: 'col' }, 'value'), h('th', { scope: 'col' }, 'default'))),
    h('tbody', null, changed.map((c) => h('tr', { dataset: { path: c.path } },
      h('th', { scope: 'row' }, h('code', null, c.path)),
      valueCell(c),
      h('td', { class: 'muted' }, c.def === undefined ? '(none)' : showValue(c.def))))));
  replace(card, title, h('p', { class: 'muted' }, `${changed.length} field${changed.length === 1 ? '' : 's'} of the spec differ from the defaults of a ${doc.type} job; the full spec is below.`), h('div', { class: 'table-wrap' }, table));
}

function specCard(doc) {
  const text = JSON.stringify(doc.spec, null, 2);
  const copy = h('button', { type: 'button', class: 'linkish' }, 'copy');
  copy.addEventListener('click', async () => {
    try {
      await navigator.clipboard.writeText(text);
      copy.textContent = 'copied';
    } catch {
      copy.textContent = 'select the text to copy';
    }
  });
  return h('section', { class: 'card', id: 'spec' },
    h('details', null, h('summary', null, h('h2', { class: 'inline' }, 'Spec'), ' (every default filled in) '),
      h('p', null, copy, ' · ', h('a', { href: href('#/new', { from: doc.id }) }, 'run again with changes')),
      h('pre', { class: 'json', tabindex: '0' }, text)));
}

function ciCard(doc) {
  const metric = doc.thresholds && Object.keys(doc.thresholds)[0] ? Object.keys(doc.thresholds)[0] : doc.metrics && 'rknn_accuracy' in doc.metrics ? 'rknn_accuracy' : '';
  const badge = urls.badge(doc.id, metric);
  const abs = new URL(badge, location.href).href;
  return h('section', { class: 'card', id: 'ci' }, h('h2', null, 'CI'),
    h('p', null, h('img', { src: badge, alt: `badge: ${doc.status}${metric ? ', ' + metric : ''}`, class: 'badge-img' })),
    h('p', null, h('a', { href: urls.junit(doc.id) }, 'JUnit report (junit.xml)'), ' · markdown: ', h('code', null, `![jointlab](${abs})`)));
}

function timingCard(doc) {
  const t = doc.timing || {};
  const v = doc.versions || {};
  return h('section', { class: 'card small' }, h('h2', null, 'Timing and versions'),
    dl([...Object.entries(t).map(([k, x]) => [k.replace(/_s$/, ''), typeof x === 'number' ? num(x) + ' s' : String(x)]), ...Object.entries(v).map(([k, x]) => [k, String(x)])]));
}

// --- Lineage -------------------------------------------------------------------------------

/** What decides whether a job's page is drawn again (progress is updated in place). */
function signature(doc) {
  return JSON.stringify([doc.status, doc.cancel_requested, doc.attempt, doc.finished_at, doc.note || '',
    Object.keys(doc.metrics || {}).length, (doc.models || []).length, (doc.trajectories || []).length, (doc.plots || []).length]);
}

/** What a spec was made from: [{kind: 'dataset'|'trajectory'|'model', id, field}]. */
function inputsOf(spec) {
  const out = [];
  if (!spec) return out;
  // data, validation and test: one record or a list of them, each a dataset by id where stored.
  for (const role of ['data', 'validation', 'test']) {
    const v = spec[role];
    const list = Array.isArray(v) ? v : v ? [v] : [];
    list.forEach((r, i) => {
      if (r && r.kind === 'dataset' && r.id) out.push({ ref: r.id, field: Array.isArray(v) ? `${role}[${i}].id` : `${role}.id`, role: role === 'data' ? '' : role });
    });
  }
  if (spec.reference && spec.reference.kind === 'dataset' && spec.reference.id) out.push({ ref: spec.reference.id, field: 'reference.id' });
  if (spec.type === 'train_controller' && typeof spec.model === 'string' && spec.model) out.push({ model: spec.model, field: 'model' });
  if (spec.type === 'simulate' && typeof spec.controller === 'string' && spec.controller) out.push({ model: spec.controller, field: 'controller' });
  return out;
}

async function upstream(doc, depth = 0) {
  // Returns a list of chains (arrays of nodes, oldest first) ending at `doc`.
  const self = { kind: 'job', job: doc };
  const inputs = inputsOf(doc.spec);
  if (!inputs.length || depth > 6) return [[self]];
  const chains = [];
  for (const inp of inputs) {
    try {
      if (inp.model) {
        const m = await getModel(inp.model);
        const node = { kind: 'model', model: m, field: inp.field };
        let parent = null;
        try {
          parent = await getJob(m.job_id);
        } catch {
          /* the producing job is gone */
        }
        const before = parent ? await upstream(parent, depth + 1) : [[]];
        for (const c of before) chains.push([...c, node, self]);
      } else if (inp.ref.includes('/')) {
        const [jobId, traj] = inp.ref.split('/');
        let parent = null;
        try {
          parent = await getJob(jobId);
        } catch {
          /* gone */
        }
        const node = { kind: 'trajectory', job: jobId, name: traj, field: inp.field };
        const before = parent ? await upstream(parent, depth + 1) : [[]];
        for (const c of before) chains.push([...c, node, self]);
      } else {
        let d = null;
        try {
          d = await getDataset(inp.ref);
        } catch {
          /* gone */
        }
        chains.push([{ kind: 'dataset', id: inp.ref, dataset: d, field: inp.field, role: inp.role || '' }, self]);
      }
    } catch {
      chains.push([{ kind: 'missing', id: inp.model || inp.ref, field: inp.field }, self]);
    }
  }
  return chains;
}

function nodeView(n, current) {
  switch (n.kind) {
    case 'job':
      return n.job.id === current
        ? h('span', { class: 'node current', 'aria-current': 'page' }, h('strong', null, jobName(n.job)), ' ', h('span', { class: 'muted' }, n.job.type), ' (this job)')
        : h('a', { class: 'node', href: `#/job/${n.job.id}` }, jobName(n.job), ' ', h('span', { class: 'muted' }, n.job.type), ' ', statusBadge(n.job.status));
    case 'model':
      return h('a', { class: 'node model', href: urls.model(n.model.id), title: `model ${n.model.id} (used as ${n.field})` }, `${n.model.kind} model `, h('code', null, n.model.id.slice(-8)));
    case 'dataset':
      return h('a', { class: 'node data', href: `#/datasets?id=${encodeURIComponent(n.id)}`, title: `dataset ${n.id} (${n.field})`, dataset: { role: n.role || 'data' } },
        n.role ? `${n.role} dataset ` : 'dataset ', n.dataset && n.dataset.name ? `"${n.dataset.name}"` : h('code', null, n.id.slice(-8)), n.dataset ? ` (${n.dataset.rows} rows)` : '');
    case 'trajectory':
      return h('a', { class: 'node data', href: `#/job/${n.job}` }, 'trajectory ', h('code', null, n.name), ' of a job');
    default:
      return h('span', { class: 'node missing' }, `${n.field}: ${n.id} (not found)`);
  }
}

async function fillLineage(el, doc) {
  let chains;
  try {
    chains = await upstream(doc);
  } catch (e) {
    replace(el, h('h2', null, 'Lineage'), errorBanner(e));
    return;
  }
  const made = [];
  for (const m of doc.models || []) made.push(h('li', null, `made a ${m.kind} model `, h('code', null, m.id.slice(-8)), ' → ',
    useModel(m, 'run the joint with it')));
  const lines = chains.map((c) => h('li', { class: 'chain' }, c.map((n, i) => [i ? h('span', { class: 'arrow', 'aria-hidden': 'true' }, ' → ') : null, i ? h('span', { class: 'sr-only' }, ' then ') : null, nodeView(n, doc.id)])));
  const only = chains.length === 1 && chains[0].length === 1;
  replace(el, h('h2', null, 'Lineage'),
    only ? h('p', { class: 'muted' }, doc.type === 'experiment' ? 'An experiment measures, identifies, trains and applies in one run: it needs no stored input.' : 'Made from the spec alone (no stored data, model or controller).') : h('ul', { class: 'lineage' }, lines),
    made.length ? h('ul', { class: 'lineage made' }, made) : null);
}
