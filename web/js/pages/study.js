// A study on its job page: the configurations ranked by the objective (a sortable table with
// mean +- sd, the 95 % interval and the children of each), an interactive chart of the study's
// progress, links to Compare for the best few; while it runs, its children as they end.
import { listJobs, urls } from '../api.js';
import { h, replace } from '../dom.js';
import { jobName, metricInfo, metricValue, num } from '../format.js';
import { href } from '../nav.js';
import { lineChart } from '../plot.js';
import { parallelCoordinates, parameterCharts } from '../studyviz.js';
import { statusBadge } from '../widgets.js';

/** The unit the catalogue gives a metric's raw values in ('' for a ratio or a count). */
function plainUnit(metric) {
  const m = metricInfo(metric);
  return m && m.unit && m.unit !== '1' ? m.unit : '';
}

function show(v) {
  if (typeof v === 'number') return num(v, 4);
  return typeof v === 'string' ? v : JSON.stringify(v);
}

/** Whether the best configuration's 95 % interval overlaps the next ones' (their order is then
 * not settled by these seeds), in words; null with fewer than two ranked or no intervals. */
function overlapNote(s, metric) {
  const ranked = s.ranking.map((i) => s.configurations[i]).filter((c) => c && c.objective);
  if (ranked.length < 2) return null;
  const ci = (c) => c.objective.ci95;
  const known = (c) => Array.isArray(ci(c)) && ci(c)[0] !== null && ci(c)[1] !== null;
  const best = ranked[0];
  if (!known(best)) return h('p', { class: 'muted', id: 'study-overlap' }, 'One seed per configuration: no interval, so the ranking may be seed noise.');
  const over = ranked.slice(1).filter((c) => known(c) && ci(c)[0] <= ci(best)[1] && ci(best)[0] <= ci(c)[1]);
  const iv = (c) => `${metricValue(metric, ci(c)[0])} … ${metricValue(metric, ci(c)[1])}`;
  if (!over.length)
    return h('p', { class: 'ok-banner', id: 'study-overlap', dataset: { overlap: '0' } }, `The best configuration's 95 % interval (${iv(best)}) overlaps no other's: its lead holds over these seeds.`);
  return h('p', { class: 'warn-banner', id: 'study-overlap', dataset: { overlap: String(over.length) } },
    `The best configuration's 95 % interval (${iv(best)}) overlaps ${over.length === 1 ? 'that of the configuration ranked ' + (s.ranking.indexOf(over[0].index) + 1) + ' (' + iv(over[0]) + ')' : over.length + ' others\' (ranks ' + over.map((c) => s.ranking.indexOf(c.index) + 1).slice(0, 8).join(', ') + ')'}: these seeds do not settle which is better.`);
}

/** The card of a finished study's results (doc.study), or null. */
export function studyCard(doc) {
  const s = doc.study;
  if (!s || !Array.isArray(s.configurations)) return null;
  const metric = s.objective.metric;
  const rankOf = new Map(s.ranking.map((c, i) => [c, i + 1]));
  const rows = s.configurations.map((c) => ({ c, rank: rankOf.get(c.index) || Infinity, mean: c.objective ? c.objective.mean : null }));
  // A second metric of one's choice beside the objective: mean ± sd (n) over the seeds.
  const metricNames = [...new Set(s.configurations.flatMap((c) => Object.keys(c.metrics || {})))].filter((m) => m !== metric).sort();
  let extra = '';
  const summary = (m, r) => {
    const x = r.c.metrics && r.c.metrics[m];
    if (!x || x.n === 0 || x.mean === null) return '–';
    return `${metricValue(m, x.mean)} ± ${x.std === null ? '–' : metricValue(m, x.std)} (${x.n})`;
  };
  const cols = [
    { key: 'rank', label: 'rank', value: (r) => r.rank, cell: (r) => (Number.isFinite(r.rank) ? String(r.rank) : '–') },
    ...s.parameters.map((p) => ({ key: 'p:' + p, label: p, code: true, value: (r) => r.c.parameters[p], cell: (r) => show(r.c.parameters[p]) })),
    { key: 'mean', label: `${metric} mean ± sd (n)`, value: (r) => r.mean, cell: (r) => (r.c.objective ? `${metricValue(metric, r.c.objective.mean)} ± ${r.c.objective.std === null ? '–' : metricValue(metric, r.c.objective.std)} (${r.c.objective.n})` : 'no result') },
    { key: 'ci', label: '95 % interval', value: (r) => (r.c.objective ? r.c.objective.ci95[0] : null), cell: (r) => (r.c.objective && r.c.objective.ci95[0] !== null ? `${metricValue(metric, r.c.objective.ci95[0])} … ${metricValue(metric, r.c.objective.ci95[1])}` : '–') },
    { key: 'extra', label: '', hidden: true, value: (r) => { const x = extra && r.c.metrics && r.c.metrics[extra]; return x ? x.mean : null; }, cell: (r) => summary(extra, r) },
    { key: 'failed', label: 'failed', value: (r) => r.c.failed, cell: (r) => String(r.c.failed) },
  ];
  let visible = null;  // configurations inside the parallel coordinates' brushes (null: all)
  let sortKey = 'rank';
  let ascending = true;
  const tbody = h('tbody');
  const heads = cols.map((col) => {
    const btn = h('button', { type: 'button', class: 'sort linkish', dataset: { sort: col.key } }, col.label);
    col.button = btn;
    btn.addEventListener('click', () => {
      ascending = sortKey === col.key ? !ascending : true;
      sortKey = col.key;
      fill();
    });
    return h('th', { scope: 'col', 'aria-sort': 'none' }, btn);
  });
  const shown = h('p', { class: 'muted', id: 'study-shown' });
  function fill() {
    const col = cols.find((c) => c.key === sortKey);
    const extraCol = cols.find((c) => c.key === 'extra');
    extraCol.button.textContent = extra ? `${extra} mean ± sd (n)` : '';
    heads[cols.indexOf(extraCol)].hidden = !extra;
    const sorted = [...rows].filter((r) => !visible || visible.has(r.c.index)).sort((a, b) => {
      const x = col.value(a), y = col.value(b);
      if (x === y) return a.rank - b.rank;
      if (x === null || x === undefined) return 1;
      if (y === null || y === undefined) return -1;
      return (x < y ? -1 : 1) * (ascending ? 1 : -1);
    });
    heads.forEach((th, i) => th.setAttribute('aria-sort', cols[i].key === sortKey ? (ascending ? 'ascending' : 'descending') : 'none'));
    shown.textContent = visible ? `${sorted.length} of ${rows.length} configurations inside the brushed ranges (click an axis to clear it).` : '';
    replace(tbody, sorted.map((r) => h('tr', { dataset: { configuration: String(r.c.index) }, class: r.c.feasible ? '' : 'infeasible' },
      cols.filter((col) => col.key !== 'extra' || extra).map((col) => h('td', { class: col.code ? 'code' : 'num', dataset: { column: col.key } }, col.cell(r))),
      h('td', { class: 'children' }, r.c.jobs.map((id, k) => [k ? ' ' : '', h('a', { href: `#/job/${id}`, title: `seed ${r.c.seeds[k]}` }, `s${r.c.seeds[k]}`)])))));
  }
  fill();
  const table = h('table', { class: 'study-table', id: 'study-table' },
    h('thead', null, h('tr', null, heads, h('th', { scope: 'col' }, 'children (by seed)'))), tbody);
  const picker = h('select', { id: 'study-metric', 'aria-label': 'a metric beside the objective' },
    h('option', { value: '' }, 'another metric beside it ...'), metricNames.map((m) => h('option', { value: m }, m)));
  picker.addEventListener('change', () => {
    extra = picker.value;
    fill();
  });
  const parallel = s.parameters.length && s.configurations.some((c) => c.objective)
    ? h('div', { class: 'chart-box', id: 'study-parallel' },
      h('h3', null, 'Configurations in parallel coordinates'),
      h('p', { class: 'muted' }, 'One line per configuration, the best in bold; drag along an axis to keep the configurations in that range (the table follows), click the axis to clear it.'),
      parallelCoordinates(s, doc.spec, (inside) => {
        visible = inside;
        fill();
      }))
    : null;
  const panels = s.parameters.length ? parameterCharts(s, doc.spec) : [];
  const perParameter = panels.length
    ? h('div', { class: 'chart-box', id: 'study-params' },
      h('h3', null, `${metric} against each parameter`),
      h('p', { class: 'muted' }, 'Each configuration\'s mean (large point) with its 95 % interval (bar) and its seeds (small points beside it).'),
      h('div', { class: 'panel-grid' }, panels))
    : null;
  const best = s.ranking.slice(0, 3).map((i) => s.configurations[i].jobs[0]).filter(Boolean);
  const counts = s.counts;
  const chart = h('div', { class: 'uplot-box', id: 'study-progress-chart' });
  const card = h('section', { class: 'card', id: 'study' },
    h('h2', null, 'Study'),
    h('p', null, `${counts.configurations} configurations × ${s.seeds.length || 1} seed${(s.seeds.length || 1) === 1 ? '' : 's'} (${s.method}); `,
      `${counts.succeeded} children succeeded, ${counts.failed} failed, ${counts.cancelled} cancelled; ranked by ${metric} (${s.objective.goal}). `,
      best.length > 1 ? h('a', { href: href('#/compare', { ids: best.join(',') }), id: 'compare-best' }, `Compare the best ${best.length}`) : null,
      ' · ', h('a', { href: `/api/v1/jobs/${doc.id}/study?format=csv`, download: `study-${doc.id}.csv` }, 'table as CSV'),
      ' · ', h('a', { href: `/api/v1/jobs/${doc.id}/study` }, 'JSON'),
      ' · ', h('a', { href: href('#/jobs', { parent: doc.id }) }, 'every child')),
    metricNames.length ? h('p', { class: 'table-tools' }, picker) : null,
    h('div', { class: 'table-wrap' }, table),
    shown,
    overlapNote(s, metric),
    parallel,
    perParameter,
    s.best ? h('p', { class: 'muted' }, 'The best configuration\'s spec is ready to submit: ',
      h('a', { href: href('#/new', { fromStudy: doc.id }), id: 'submit-best' }, 'open it in the form'), '.') : null,
    chart);
  // The objective over the study's progress: each configuration's mean and the best so far.
  const x = [], each = [], bestSoFar = [];
  let so = null;
  s.configurations.forEach((c, i) => {
    const m = c.objective ? c.objective.mean : null;
    if (m !== null && (so === null || (s.objective.goal === 'max' ? m > so : m < so))) so = m;
    x.push(i + 1);
    each.push(m);
    bestSoFar.push(so);
  });
  if (x.length >= 2) {
    requestAnimationFrame(() => lineChart(chart, { title: 'the study\'s progress', x, xLabel: 'configuration (in the order queued)', xInteger: true, series: [{ label: 'mean over seeds', values: each }, { label: 'best so far', values: bestSoFar }], yUnit: plainUnit(metric), height: 260 }));
  } else {
    chart.remove();
  }
  return card;
}

/** While a study runs: its children so far, refreshed by the caller. */
export function childrenCard(doc) {
  const card = h('section', { class: 'card', id: 'study-children' }, h('h2', null, 'Children'), h('p', { class: 'muted' }, 'Loading the children...'));
  (async () => {
    try {
      const page = await listJobs({ parent: doc.id, limit: 200 });
      const jobs = page.jobs;
      const ended = jobs.filter((j) => ['succeeded', 'failed', 'cancelled'].includes(j.status)).length;
      replace(card, h('h2', null, 'Children'),
        h('p', { class: 'muted' }, `${jobs.length} queued so far, ${ended} ended; the table is written when every child has ended.`),
        h('div', { class: 'table-wrap' }, h('table', { class: 'children-table' },
          h('tbody', null, jobs.map((j) => h('tr', null, h('td', null, h('a', { href: `#/job/${j.id}` }, jobName(j))), h('td', null, statusBadge(j.status))))))));
    } catch (e) {
      replace(card, h('h2', null, 'Children'), h('p', { class: 'muted' }, 'The children could not be listed: ' + e.message));
    }
  })();
  return card;
}

/** The link of a study's plot images (the job page's plot card shows them). */
export const studyPlot = (id, name) => urls.plot(id, name);
