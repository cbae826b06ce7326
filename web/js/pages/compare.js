// Two or more jobs side by side: what their specs change, their metrics with differences to the
// first, thresholds, plots.
import { getJob, listJobs } from '../api.js';
import { h, replace } from '../dom.js';
import { PAPER_FIGURES, duration, higherIsBetter, metricCatalogue, metricInfo, jobDuration, jobName, metricLabel, metricValue, num } from '../format.js';
import { go, href } from '../nav.js';
import { differingParameters, isSeedPath, seedlessKey, showValue } from '../params.js';
import { column, displayOf, getTrajectory, minus, overlayChart, timeOf } from '../plot.js';
import { dataUnitOf } from './job.js';
import { errorBanner, loading, statusBadge } from '../widgets.js';

/** Seeds of the baseline's configuration it takes to colour a difference (issue: two say too little). */
const MIN_SEEDS = 3;
import { plotFigure } from './job.js';

const MAX_JOBS = 6;

export async function render(main, route) {
  await metricCatalogue; // which way each metric is better, from the server
  const ids = [...new Set((route.params.get('ids') || '').split(',').map((s) => s.trim()).filter(Boolean))].slice(0, MAX_JOBS);
  const setIds = (list) => go(href('#/compare', { ids: list.join(',') }));

  // --- picker: add a job by id or from the recent ones ---
  const input = h('input', { id: 'compare-add', list: 'recent-jobs', placeholder: 'job id or name', 'aria-label': 'Add a job to compare', autocomplete: 'off' });
  const datalist = h('datalist', { id: 'recent-jobs' });
  const addBtn = h('button', { type: 'submit' }, 'Add');
  const form = h('form', { class: 'filters', id: 'compare-form' }, input, datalist, addBtn);
  let recent = [];
  form.addEventListener('submit', (e) => {
    e.preventDefault();
    const v = input.value.trim();
    if (!v) return;
    const hit = recent.find((j) => j.id === v || j.name === v || `${jobName(j)} · ${j.id}` === v);
    const id = hit ? hit.id : v.split(' · ').pop();
    if (!ids.includes(id)) setIds([...ids, id]);
  });
  listJobs({ limit: 100 }).then((p) => {
    recent = p.jobs;
    replace(datalist, recent.map((j) => h('option', { value: j.id }, `${jobName(j)} · ${j.type} · ${j.status}`)));
  }).catch(() => {});

  const head = h('div', { class: 'page-head' }, h('h1', null, 'Compare'), h('span', { class: 'spacer' }), form);
  replace(main, head, ids.length ? loading('Loading ' + ids.length + ' jobs') : null);
  if (ids.length < 2) {
    main.append(h('p', { class: 'muted' }, ids.length === 1 ? 'Add at least one more job to compare with.' : 'Pick two or more jobs: tick them in the ', h('a', { href: '#/jobs' }, 'jobs table'), ', or add them here by id.'));
    if (ids.length !== 1) return;
  }

  const docs = await Promise.all(ids.map((id) => getJob(id).catch((e) => ({ id, __error: e }))));
  main.querySelector('.loading')?.remove();
  const ok = docs.filter((d) => !d.__error);
  for (const d of docs.filter((x) => x.__error)) main.append(errorBanner(d.__error, `Job ${d.id}:`));
  if (!ok.length) return;

  const remove = (id) => setIds(ids.filter((x) => x !== id));
  const base = ok[0];

  // --- header row: one column per job ---
  const cols = ok.map((d, i) => h('th', { scope: 'col', class: 'job-col' },
    h('a', { href: `#/job/${d.id}` }, jobName(d)), h('br'),
    h('span', { class: 'muted' }, d.type, ' · '), statusBadge(d.status), h('br'),
    h('span', { class: 'muted' }, duration(jobDuration(d))), ' ',
    i === 0 ? h('span', { class: 'badge' }, 'baseline') : h('button', { type: 'button', class: 'linkish', onclick: () => setIds([d.id, ...ids.filter((x) => x !== d.id)]) }, 'make baseline'),
    ' ', h('button', { type: 'button', class: 'linkish', 'aria-label': `Remove ${jobName(d)}`, onclick: () => remove(d.id) }, 'remove')));

  // --- metrics: the paper's figures first, then every other metric any of the jobs has ---
  const seen = new Set();
  const names = [];
  for (const f of PAPER_FIGURES) if (ok.some((d) => d.metrics && f.metric in d.metrics)) { names.push(f.metric); seen.add(f.metric); }
  const rest = new Set();
  for (const d of ok) for (const k of Object.keys(d.metrics || {})) if (!seen.has(k)) rest.add(k);
  names.push(...[...rest].sort());

  // The baseline's seed group: the compared runs whose specs equal the baseline's but for
  // seeds. With three or more, each metric's spread over them is known, and a difference is
  // coloured only outside it; with fewer, differences stay neutral (two seeds say too little
  // of the seed noise to tell it from an effect: their min..max is no interval).
  const key0 = seedlessKey(base.spec);
  const group = ok.filter((d) => seedlessKey(d.spec) === key0);
  // The spread is where another seed would land, 95 % of the time: mean ± t(n−1) · sd ·
  // √(1 + 1/n) over the n seeds (never narrower than their min..max). Two seeds say little, so
  // their interval is wide (t = 12.7).
  const spreadOf = (n) => {
    if (group.length < MIN_SEEDS) return null;
    const vs = group.map((d) => (d.metrics || {})[n]).filter((v) => typeof v === 'number' && Number.isFinite(v));
    if (vs.length < MIN_SEEDS) return null;
    const k = vs.length;
    const mean = vs.reduce((a, v) => a + v, 0) / k;
    const sd = Math.sqrt(vs.reduce((a, v) => a + (v - mean) * (v - mean), 0) / (k - 1));
    const half = studentT975(k - 1) * sd * Math.sqrt(1 + 1 / k);
    return [Math.min(mean - half, ...vs), Math.max(mean + half, ...vs)];
  };
  const rows = names.map((n) => {
    const b = base.metrics ? base.metrics[n] : undefined;
    const values = ok.map((d) => (d.metrics ? d.metrics[n] : undefined));
    const same = values.every((v) => v === values[0]);
    const spread = spreadOf(n);
    return h('tr', { dataset: { metric: n, same: same ? '1' : '0' }, class: seen.has(n) ? 'key' : '' },
      h('th', { scope: 'row', title: n }, metricLabel(n)),
      ok.map((d, i) => {
        const v = values[i];
        if (typeof v !== 'number') return h('td', { class: 'num muted' }, '–');
        if (i === 0 || typeof b !== 'number') return h('td', { class: 'num' }, metricValue(n, v));
        return h('td', { class: 'num' }, metricValue(n, v), h('br'), diff(n, v, b, spread));
      }));
  });
  const metricTable = h('table', { class: 'compare', id: 'compare-table' },
    h('thead', null, h('tr', null, h('th', { scope: 'col' }, 'metric'), cols)),
    h('tbody', null, rows));
  const onlyDiff = h('input', { type: 'checkbox', id: 'differences-only' });
  onlyDiff.addEventListener('change', () => metricTable.classList.toggle('differences-only', onlyDiff.checked));
  const tables = [h('p', null, h('label', null, onlyDiff, ' differences only')), metricTable];

  // --- thresholds ---
  const tnames = [...new Set(ok.flatMap((d) => Object.keys(d.thresholds || {})))];
  if (tnames.length) {
    tables.push(h('h2', null, 'Thresholds'), h('table', { class: 'compare' },
      h('thead', null, h('tr', null, h('th', { scope: 'col' }, 'threshold'), ok.map((d) => h('th', { scope: 'col' }, jobName(d))))),
      h('tbody', null, tnames.map((t) => h('tr', null, h('th', { scope: 'row' }, h('code', null, t)), ok.map((d) => {
        const x = d.thresholds && d.thresholds[t];
        if (!x) return h('td', { class: 'muted' }, '–');
        return h('td', { class: x.passed ? 'pass' : 'fail' }, `${x.kind === 'min' ? '≥' : '≤'} ${metricValue(t, x.limit)}: `, h('strong', null, x.passed ? 'passed' : 'missed'));
      }))))));
  }

  // --- plots: one row per plot name ---
  const plotNames = [...new Set(ok.flatMap((d) => (d.plots || []).map((p) => p.name)))];
  const plotRows = plotNames.map((name) => h('section', { class: 'plot-row', dataset: { plot: name } },
    h('h3', null, name),
    h('div', { class: 'plot-grid', style: { gridTemplateColumns: `repeat(${ok.length}, minmax(0, 1fr))` } },
      ok.map((d) => {
        const p = (d.plots || []).find((x) => x.name === name);
        return p ? h('div', null, h('p', { class: 'muted small' }, jobName(d)), plotFigure(d.id, p)) : h('p', { class: 'muted' }, `${jobName(d)} has no ${name} plot`);
      }))));

  main.append(parametersCard(ok));
  const legend = group.length >= MIN_SEEDS
    ? `Differences are to the baseline (first) job. ${group.length} of the runs differ from it only in their seeds: a difference inside the interval where another seed would land (95 %, from their mean and spread) is grey, outside it green (better) or red (worse).`
    : group.length === 2
      ? `Differences are to the baseline (first) job. They stay grey: only 2 of the runs differ from it only in their seeds, too few to know the seed noise (compare ${MIN_SEEDS} or more seeds of a run to colour what lies outside it).`
      : `Differences are to the baseline (first) job. They stay grey: no two of these runs differ only in their seeds, so the seed noise is not known (compare ${MIN_SEEDS} or more seeds of a run to colour what lies outside it).`;
  main.append(h('section', { class: 'card' }, h('h2', null, 'Metrics'), h('p', { class: 'muted', id: 'compare-legend' }, legend), h('div', { class: 'table-wrap' }, tables)));
  const overlays = overlaysCard(ok);
  if (overlays) main.append(overlays);
  if (plotRows.length) main.append(h('section', { class: 'card', id: 'compare-plots' }, h('h2', null, 'Plots'), plotRows));
}

// The quantities overlaid on Compare: from which trajectory, and how (a - b).
const OVERLAYS = [
  { id: 'tracking', title: 'Tracking error y − r', trajectory: 'run', a: 'y', b: 'r' },
  { id: 'model', title: 'Model error y − ŷ on the fitted window', trajectory: 'identification', a: 'y', b: 'yhat' },
  { id: 'identification', title: 'Identification: the model ŷ', trajectory: 'identification', a: 'yhat' },
];

/** One interactive chart per quantity with every run overlaid (runs that lack it are left out),
 * and the optimisers' objective per iteration. */
function overlaysCard(ok) {
  const boxes = [];
  const card = h('section', { class: 'card', id: 'compare-overlays' }, h('h2', null, 'Overlays'),
    h('p', { class: 'muted small' }, 'Every run on one axis: drag to zoom, double-click to reset, wheel to zoom, shift-drag to pan; click a legend entry to hide a run.'));
  for (const q of OVERLAYS) {
    const jobs = ok.filter((d) => (d.trajectories || []).some((t) => t.name === q.trajectory));
    if (jobs.length < 2) continue;
    const box = h('div', { class: 'uplot-box', dataset: { overlay: q.id } });
    boxes.push(box);
    card.append(box);
    Promise.all(jobs.map((d) => getTrajectory(d.id, q.trajectory).then((t) => ({ d, t })))).then((got) => {
      // Runs in different units never share an axis: one chart per unit, the first unit's in
      // this box, each other unit's in a box of its own after it.
      const byUnit = new Map();
      for (const { d, t } of got) {
        const a = column(t, q.a);
        const b = q.b ? column(t, q.b) : null;
        if (!a || (q.b && !b)) continue;
        const disp = displayOf(q.a, dataUnitOf(d));
        if (!byUnit.has(disp.unit)) byUnit.set(disp.unit, []);
        byUnit.get(disp.unit).push({ label: jobName(d), x: timeOf(t), unit: disp.unit, values: b ? minus(a, b, disp.factor) : a.map((v) => (v === null ? null : v * disp.factor)) });
      }
      const total = [...byUnit.values()].reduce((n, r) => n + r.length, 0);
      if (total < 2) {
        box.remove();
        return;
      }
      let at = box;
      [...byUnit.entries()].forEach(([unit, runs], i) => {
        const target = i === 0 ? box : h('div', { class: 'uplot-box', dataset: { overlay: `${q.id}-${unit}` } });
        if (i > 0) {
          at.after(target);
          at = target;
        }
        target.dataset.unit = unit;
        const note = byUnit.size > 1 ? ` (the runs in ${unit}; ${[...byUnit.keys()].filter((u) => u !== unit).join(', ')} on ${byUnit.size > 2 ? 'their own charts' : 'its own chart'})` : '';
        overlayChart(target, { title: `${q.title} [${unit}]${note}`, runs });
      });
    }).catch((e) => box.replaceChildren(errorBanner(e, `${q.title}:`)));
  }
  // The objective per iteration, from the optimisers' reports (identification and controller).
  for (const [key, title] of [['rknn', 'Identification objective per iteration'], ['controller', 'Controller objective per iteration']]) {
    const runs = ok.filter((d) => d.reports && d.reports[key] && Array.isArray(d.reports[key].objective_history) && d.reports[key].objective_history.length > 1)
      .map((d) => {
        const hist = d.reports[key].objective_history;
        return { label: jobName(d), x: hist.map((_, i) => i), values: hist.map((v) => (v > 0 ? Math.log10(v) : null)), unit: 'log10' };
      });
    if (runs.length < 2) continue;
    const box = h('div', { class: 'uplot-box', dataset: { overlay: 'objective-' + key } });
    boxes.push(box);
    card.append(box);
    overlayChart(box, { title: title + ' (log10)', runs, xLabel: 'iteration' });
  }
  return boxes.length ? card : null;
}

/** What the jobs' specs set differently, one row per field (only what differs), seeds last. */
function parametersCard(ok) {
  const rows = differingParameters(ok.map((d) => d.spec));
  rows.sort((a, b) => Number(isSeedPath(a.path)) - Number(isSeedPath(b.path)));
  const title = h('h2', null, 'Parameters that differ');
  if (!rows.length) return h('section', { class: 'card', id: 'compare-params' }, title, h('p', { class: 'muted' }, 'The specs are the same (but for their names): differences below are run to run.'));
  const table = h('table', { class: 'compare', id: 'compare-params-table' },
    h('thead', null, h('tr', null, h('th', { scope: 'col' }, 'parameter'), ok.map((d) => h('th', { scope: 'col', class: 'job-col' }, jobName(d))))),
    h('tbody', null, rows.map((r) => h('tr', { dataset: { path: r.path } },
      h('th', { scope: 'row' }, h('code', null, r.path)),
      r.values.map((v, i) => h('td', { class: i > 0 && JSON.stringify(v) !== JSON.stringify(r.values[0]) ? 'changed' : '' }, showValue(v)))))));
  return h('section', { class: 'card', id: 'compare-params' }, title, h('div', { class: 'table-wrap' }, table));
}

/** The 97.5 % quantile of Student's t with `df` degrees of freedom (a two-sided 95 % interval). */
function studentT975(df) {
  const table = [12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201, 2.179, 2.16, 2.145, 2.131, 2.12, 2.11, 2.101, 2.093, 2.086];
  if (df < 1) return Infinity;
  if (df <= table.length) return table[df - 1];
  return df <= 30 ? 2.042 : df <= 60 ? 2.0 : 1.96;
}

/** The difference of v to the baseline b: in pt for ratios and percentages, else absolute and
 * relative; coloured (better, worse) only when v lies outside the baseline's seed spread
 * [lo, hi], neutral when inside it or when the spread is not known. */
function diff(metric, v, b, spread) {
  const d = v - b;
  if (d === 0) return h('span', { class: 'delta same' }, '±0');
  const sign = d > 0 ? '+' : '';
  const info = metricInfo(metric);
  const unit = info ? info.unit : '';
  const ratio = unit === '1' || (!info && /accuracy|improvement/.test(metric) && !metric.endsWith('_percent'));
  const percent = unit === '%' || (!info && metric.endsWith('_percent'));
  let text;
  if (ratio) text = `${sign}${num(d * 100, 3)} pt`;
  else if (percent) text = `${sign}${num(d, 3)} pt`;
  else text = `${sign}${num(d)}` + (b !== 0 ? ` (${sign}${num((d / Math.abs(b)) * 100, 3)} %)` : '');
  if (!spread) return h('span', { class: 'delta neutral', title: 'the seed spread is not known: not coloured' }, text);
  if (v >= spread[0] && v <= spread[1]) return h('span', { class: 'delta neutral', title: 'within the 95 % interval of another seed of the baseline' }, text);
  const better = higherIsBetter(metric) ? d > 0 : d < 0;
  return h('span', { class: better ? 'delta good' : 'delta bad', title: (better ? 'better' : 'worse') + ' than the baseline, outside the 95 % interval of another seed of it' }, text);
}
