// The jobs table: newest first, live progress, filters, search (ASCII case ignored), a search
// box in the server's filter syntax (metrics.X < 0.015 and params.rknn.seed = 3), cursor
// pagination, metric columns ranked by the server over every page on a click (the other
// columns sort the page shown) and metric columns of one's choice (remembered per job type).
import { listJobs } from '../api.js';
import { h, replace } from '../dom.js';
import { KEY_FIGURES, catalogueMetrics, duration, jobDuration, jobName, metricCatalogue, metricInfo, metricLabel, metricValue, when, ago } from '../format.js';
import { onJobEvent, onPoll } from '../live.js';
import { go, href } from '../nav.js';
import { errorBanner, progressBar, statusBadge, updateProgress, verdict } from '../widgets.js';

const PAGE_SIZE = 50;
const STATUSES = ['queued', 'running', 'succeeded', 'failed', 'cancelled'];
const TYPES = ['experiment', 'identify', 'train_controller', 'simulate', 'study'];

// Cursors of the pages before the current one, per filter, so that "Newer" goes back.
const trail = { key: '', stack: [] };
// Jobs ticked for comparison survive paging and filtering.
const selected = new Map();
// The column the page is sorted by ({key, dir: 1 ascending, -1 descending}; key '' = newest first).
// A metric column is ranked by the server (the URL's sort and order); the others sort the page.
const sort = { key: '', dir: -1 };
// Columns the page sorts itself; name, type and status, like the metrics, the server sorts over
// every page (byte order, ties by id).
const PAGE_COLUMNS = new Set(['created', 'duration']);
const FIELD_SORTS = new Set(['name', 'type', 'status']);
// The column chooser stays open across the re-render a tick causes, with its search text.
const chooserState = { open: false, query: '' };
const COLUMNS_KEY = 'jointlab.jobColumns';

/** The metric columns chosen for a job type ('' = any type), from this browser's storage. */
function chosenColumns(type) {
  try {
    const all = JSON.parse(localStorage.getItem(COLUMNS_KEY) || '{}');
    return Array.isArray(all[type]) ? all[type].filter((n) => /^[a-z0-9_]{1,64}$/.test(n)).slice(0, 32) : [];
  } catch {
    return [];
  }
}

function saveColumns(type, names) {
  try {
    const all = JSON.parse(localStorage.getItem(COLUMNS_KEY) || '{}');
    all[type] = names;
    localStorage.setItem(COLUMNS_KEY, JSON.stringify(all));
  } catch {
    /* private mode: the choice lasts for this page */
  }
}

/** The value a row is sorted by in column `key`. */
function sortValue(job, key) {
  if (key === 'name') return jobName(job).toLowerCase();
  if (key === 'type' || key === 'status') return job[key];
  if (key === 'created') return job.created_at || 0;
  if (key === 'duration') return jobDuration(job) ?? -1;
  const v = (job.metrics && job.metrics[key]) ?? (job.key_metrics && job.key_metrics[key]);
  return typeof v === 'number' ? v : null;
}

/** A key-figure cell; a simulation's whole-run tracking figures stand in for the settled ones,
 * except in the column the server ranks by (there a job without the metric is last, and its
 * cell stays empty so that the order reads true). */
function keyFigure(k, figures, ranked = false) {
  let metric = k.metric;
  if (!ranked && !(metric in figures) && k.fallback && k.fallback in figures) metric = k.fallback;
  if (!(metric in figures)) return h('td', { class: 'num muted empty-cell', dataset: { label: k.short } }, '');
  return h('td', { class: 'num', dataset: { metric, label: metric === k.metric ? k.short : metricLabel(metric) }, title: metric }, metricValue(metric, figures[metric]));
}

/** A marker on a model that loses to the linear baseline or to doing nothing (the server's
 * model_verdict, judged on validation where the job had it). */
function verdictMarker(job) {
  const v = job.model_verdict;
  const text = { worse_than_linear: 'worse than linear', worse_than_nothing: 'worse than y = u', not_finite: 'not finite' }[v];
  if (!text) return null;
  return h('span', { class: 'badge warn model-verdict', dataset: { verdict: v }, title: `this model's RMSE is ${text === 'not finite' ? 'not finite' : 'above that of ' + (v === 'worse_than_linear' ? 'the linear model' : 'y = u (doing nothing)')}` }, '⚠ ' + text);
}

/** What the status cell says under a failed or cancelled job's badge (null otherwise). */
function finishedNote(job) {
  if (job.status === 'queued' || job.status === 'running') return null;
  if (job.status === 'succeeded') return null;
  const msg = job.error && job.error.message ? job.error.message : job.status;
  return h('span', { class: 'small status-note note-' + job.status, title: msg }, msg.length > 60 ? msg.slice(0, 57) + '...' : msg);
}

export async function render(main, route) {
  await metricCatalogue;
  const p = route.params;
  // A study's children are listed on its page and under ?parent=ID; the list itself shows the
  // jobs that are nobody's children unless asked (children=1).
  const ofStudy = p.get('parent') || '';
  const withChildren = p.get('children') === '1';
  const filter = { status: p.get('status') || '', type: p.get('type') || '', name: p.get('q') || '', parent: ofStudy || (withChildren ? '' : 'none'), sort: p.get('sort') || '', order: p.get('order') === 'asc' ? 'asc' : p.get('sort') ? 'desc' : '', filter: p.get('filter') || '' };
  if (filter.sort) {
    sort.key = filter.sort;
    sort.dir = filter.order === 'asc' ? 1 : -1;
  } else if (!PAGE_COLUMNS.has(sort.key)) {
    sort.key = '';
  }
  const cursor = p.get('cursor') || '';
  const key = JSON.stringify(filter);
  if (trail.key !== key) {
    trail.key = key;
    trail.stack = [];
  }
  if (!cursor) trail.stack = [];

  const nav = (params, replaceEntry = false) => go(href('#/jobs', { status: filter.status, type: filter.type, q: filter.name, parent: ofStudy, children: withChildren ? '1' : '', sort: filter.sort, order: filter.sort ? filter.order : '', filter: filter.filter, ...params }), replaceEntry);

  // --- filters ---
  const statusSel = h('select', { id: 'filter-status', 'aria-label': 'Status' }, h('option', { value: '' }, 'any status'), STATUSES.map((s) => h('option', { value: s, selected: s === filter.status }, s)));
  const typeSel = h('select', { id: 'filter-type', 'aria-label': 'Type' }, h('option', { value: '' }, 'any type'), TYPES.map((t) => h('option', { value: t, selected: t === filter.type }, t)));
  const search = h('input', { id: 'filter-name', type: 'search', placeholder: 'Search by name  ( / )', value: filter.name, 'aria-label': 'Search by name', 'data-shortcut': 'search', autocomplete: 'off' });
  const childrenBox = h('input', { type: 'checkbox', id: 'filter-children', checked: withChildren || !!ofStudy, disabled: !!ofStudy });
  const childrenLabel = h('label', { class: 'inline-check', title: ofStudy ? `the children of study ${ofStudy}` : 'list the jobs studies queued too' }, childrenBox, ' study children');
  childrenBox.addEventListener('change', () => nav({ children: childrenBox.checked ? '1' : '', cursor: '' }));
  statusSel.addEventListener('change', () => nav({ status: statusSel.value, cursor: '' }));
  typeSel.addEventListener('change', () => nav({ type: typeSel.value, cursor: '' }));
  let searchTimer = 0;
  search.addEventListener('input', () => {
    clearTimeout(searchTimer);
    searchTimer = setTimeout(() => nav({ q: search.value.trim(), cursor: '' }, true), 250);
  });
  search.addEventListener('keydown', (e) => {
    if (e.key === 'Enter') {
      clearTimeout(searchTimer);
      nav({ q: search.value.trim(), cursor: '' }, true);
    }
  });
  // The server's search syntax, applied on Enter; its refusal (with the position) shows below.
  const query = h('input', { id: 'filter-query', type: 'search', class: 'filter-query', value: filter.filter, placeholder: 'metrics.tracking_settled_max_error_deg < 0.015 and params.rknn.seed = 3', 'aria-label': 'Filter by metrics, parameters and attributes', 'aria-describedby': 'filter-query-help', autocomplete: 'off', spellcheck: 'false' });
  query.addEventListener('keydown', (e) => {
    if (e.key === 'Enter') nav({ filter: query.value.trim(), cursor: '' });
  });
  const queryHelp = h('p', { class: 'small muted filter-help', id: 'filter-query-help' },
    'Filter: metrics.NAME, params.PATH or attributes.NAME (name, type, status, created_at ...) with < <= > >= = != LIKE, joined by and; Enter applies it.');

  const compareBtn = h('button', { type: 'button', id: 'compare-selected', disabled: selected.size < 2 }, compareLabel());
  compareBtn.addEventListener('click', () => go(href('#/compare', { ids: [...selected.keys()].join(',') })));
  const clearSel = h('button', { type: 'button', class: 'linkish', hidden: selected.size === 0 }, 'clear selection');
  clearSel.addEventListener('click', () => {
    selected.clear();
    for (const cb of tbody.querySelectorAll('input[type=checkbox]')) cb.checked = false;
    refreshSelection();
  });

  // --- columns: metrics of one's choice beside the key figures ---
  // A metric chosen in the URL's sort is shown as a column too.
  const extras = chosenColumns(filter.type);
  if (filter.sort && !FIELD_SORTS.has(filter.sort) && !KEY_FIGURES.some((k) => k.metric === filter.sort) && !extras.includes(filter.sort)) extras.push(filter.sort);
  const chooserSearch = h('input', { type: 'search', class: 'chooser-search', id: 'column-search', placeholder: 'Search metrics, units ...', value: chooserState.query, 'aria-label': 'Search the metrics', autocomplete: 'off' });
  const chooserItems = catalogueMetrics(filter.type).map((m) => {
    const cb = h('input', { type: 'checkbox', value: m.name, checked: extras.includes(m.name) });
    cb.addEventListener('change', () => {
      const names = [...chooser.querySelectorAll('.chooser-list input:checked')].map((x) => x.value).slice(0, 32);
      saveColumns(filter.type, names);
      chooserState.open = true;
      nav({}, true);
    });
    const unit = m.unit && m.unit !== '1' ? m.unit : '';
    const label = h('label', { title: m.definition || m.name, dataset: { text: `${m.name} ${metricLabel(m.name)} ${unit} ${m.definition || ''}`.toLowerCase() } },
      cb, ' ', h('span', { class: 'chooser-title' }, metricLabel(m.name)), unit ? h('span', { class: 'muted small' }, ` [${unit}]`) : null, ' ', h('code', { class: 'small' }, m.name));
    return label;
  });
  const applyChooserSearch = () => {
    const words = chooserSearch.value.trim().toLowerCase().split(/\s+/).filter(Boolean);
    for (const l of chooserItems) l.hidden = !words.every((w) => l.dataset.text.includes(w));
  };
  chooserSearch.addEventListener('input', () => {
    chooserState.query = chooserSearch.value;
    applyChooserSearch();
  });
  // Open again only for the re-render that a tick caused (not when the page is entered anew).
  const reopen = chooserState.open;
  chooserState.open = false;
  const chooser = h('details', { class: 'column-chooser', id: 'column-chooser', open: reopen },
    h('summary', null, `Columns${extras.length ? ' (' + extras.length + ')' : ''}`),
    h('div', { class: 'chooser-body' }, chooserSearch, h('div', { class: 'chooser-list' }, chooserItems)));
  applyChooserSearch();

  // --- sortable headers: a metric is ranked by the server over every page (smaller first for
  // an error, larger first where the catalogue says higher is better), and so are name, type
  // and status (A to Z first); created and duration sort the page ---
  const sortable = (key, label, attrs = {}) => {
    const active = sort.key === key;
    const server = !PAGE_COLUMNS.has(key);
    const btn = h('button', { type: 'button', class: 'sort', dataset: { sort: key, scope: server ? 'all' : 'page' }, title: server ? (FIELD_SORTS.has(key) ? 'sort every job by this field' : 'rank every job by this metric') : 'sort the jobs of this page' }, label, active ? (sort.dir > 0 ? ' ▲' : ' ▼') : '');
    btn.addEventListener('click', () => {
      if (server) {
        const info = metricInfo(key);
        const first = info && info.better === 'higher' ? 'desc' : 'asc';
        const order = filter.sort === key ? (filter.order === 'asc' ? 'desc' : 'asc') : first;
        nav({ sort: key, order, cursor: '' });
        return;
      }
      if (filter.sort) {
        sort.key = key;
        sort.dir = key === 'name' || key === 'type' || key === 'status' ? 1 : -1;
        nav({ sort: '', order: '', cursor: '' });
        return;
      }
      if (sort.key === key) sort.dir = -sort.dir;
      else {
        sort.key = key;
        sort.dir = key === 'name' || key === 'type' || key === 'status' ? 1 : -1;
      }
      renderPage();
      refreshHeads();
    });
    return h('th', { scope: 'col', 'aria-sort': active ? (sort.dir > 0 ? 'ascending' : 'descending') : 'none', ...attrs }, btn);
  };
  const headRow = h('tr');
  function refreshHeads() {
    replace(headRow,
      h('th', { scope: 'col', class: 'sel' }, h('span', { class: 'sr-only' }, 'Compare')),
      sortable('name', 'Name', { class: 'name' }),
      sortable('type', 'Type'),
      sortable('status', 'Status'),
      sortable('created', 'Created'),
      sortable('duration', 'Duration', { class: 'num' }),
      KEY_FIGURES.map((k) => sortable(k.metric, k.short, { class: 'num', title: k.title })),
      extras.map((n) => sortable(n, metricLabel(n), { class: 'num', title: n })),
      h('th', { scope: 'col' }, 'Thresholds'));
  }
  refreshHeads();
  const headerRow = h('div', { class: 'page-head' },
    h('h1', null, 'Jobs'),
    h('div', { class: 'filters', role: 'search' }, statusSel, typeSel, search, childrenLabel),
    h('span', { class: 'spacer' }),
    chooser, clearSel, compareBtn,
    h('a', { class: 'button primary', href: '#/new' }, 'New job'));
  const queryRow = h('div', { class: 'filter-row' }, query, queryHelp);

  const tbody = h('tbody');
  const table = h('table', { class: 'jobs', id: 'jobs-table' },
    h('caption', { class: 'sr-only' }, 'Jobs, newest first'),
    h('thead', null, headRow),
    tbody);
  const status = h('p', { class: 'muted', role: 'status', id: 'jobs-status' });
  const pager = h('nav', { class: 'pager', 'aria-label': 'Pages' });
  const errBox = h('div');
  replace(main, headerRow, queryRow, errBox, h('div', { class: 'table-wrap' }, table), h('div', { class: 'table-foot' }, status, pager));

  function compareLabel() {
    return selected.size < 2 ? 'Compare (tick 2+)' : `Compare ${selected.size}`;
  }
  function refreshSelection() {
    compareBtn.disabled = selected.size < 2;
    compareBtn.textContent = compareLabel();
    clearSel.hidden = selected.size === 0;
  }

  const rows = new Map(); // id -> {tr, job}
  let page = null;
  let abort = null;

  function rowOf(job) {
    const cb = h('input', { type: 'checkbox', 'aria-label': `Select ${jobName(job)} for comparison`, checked: selected.has(job.id) });
    cb.addEventListener('change', () => {
      if (cb.checked) selected.set(job.id, true);
      else selected.delete(job.id);
      refreshSelection();
    });
    const link = h('a', { href: `#/job/${job.id}`, 'data-row-link': '', title: `${jobName(job)} (${job.id})` }, jobName(job));
    const figures = job.key_metrics || {};
    const tr = h('tr', { dataset: { id: job.id, status: job.status } },
      h('td', { class: 'sel' }, cb),
      h('td', { class: 'name' }, link, verdictMarker(job)),
      h('td', { dataset: { label: 'type' } }, job.type),
      h('td', { class: 'status-col', dataset: { label: 'status' } }, statusBadge(job.status), finishedNote(job) || (job.status === 'queued' || job.status === 'running' ? progressBar(job) : null)),
      h('td', { title: ago(job.created_at), dataset: { label: 'created' } }, when(job.created_at)),
      h('td', { class: 'num duration', dataset: { label: 'duration' } }, duration(jobDuration(job))),
      KEY_FIGURES.map((k) => keyFigure(k, figures, filter.sort === k.metric)),
      extras.map((n) => {
        const v = job.metrics ? job.metrics[n] : undefined;
        return typeof v === 'number' ? h('td', { class: 'num', dataset: { metric: n, label: metricLabel(n) }, title: n }, metricValue(n, v)) : h('td', { class: 'num muted empty-cell', dataset: { label: metricLabel(n) } }, '');
      }),
      job.thresholds_passed === undefined || job.thresholds_passed === null
        ? h('td', { class: 'empty-cell', dataset: { label: 'thresholds' } }, '')
        : h('td', { dataset: { label: 'thresholds' } }, verdict(job.thresholds_passed)));
    return tr;
  }

  function updateRow(job) {
    const r = rows.get(job.id);
    if (!r) return false;
    const old = r.job;
    r.job = job;
    if (old.status === job.status && job.status === 'running' && r.tr.querySelector('.progress')) {
      // Only the progress moved: update in place (no flicker, focus kept).
      updateProgress(r.tr.querySelector('.progress'), job);
      r.tr.querySelector('.duration').textContent = duration(jobDuration(job));
      return true;
    }
    const tr = rowOf(job);
    const hadFocus = r.tr.contains(document.activeElement);
    r.tr.replaceWith(tr);
    r.tr = tr;
    if (hadFocus) tr.querySelector('[data-row-link]').focus();
    return true;
  }

  function matches(job) {
    const parentOk = filter.parent === 'none' ? !job.parent_id : !filter.parent || job.parent_id === filter.parent;
    return parentOk && (!filter.status || job.status === filter.status) && (!filter.type || job.type === filter.type) && (!filter.name || (job.name || '').toLowerCase().includes(filter.name.toLowerCase()));
  }

  function renderPage() {
    if (!page) return;
    rows.clear();
    const ordered = [...page.jobs];
    if (sort.key && !filter.sort) {
      // Missing values last either way; ties keep the server's order (newest first).
      ordered.sort((a, b) => {
        const x = sortValue(a, sort.key);
        const y = sortValue(b, sort.key);
        if (x === null || y === null) return x === null ? (y === null ? 0 : 1) : -1;
        return x < y ? -sort.dir : x > y ? sort.dir : 0;
      });
    }
    const trs = ordered.map((j) => {
      const tr = rowOf(j);
      rows.set(j.id, { tr, job: j });
      return tr;
    });
    replace(tbody, trs);
    if (!page.jobs.length) {
      replace(tbody, h('tr', null, h('td', { colspan: String(8 + KEY_FIGURES.length + extras.length), class: 'empty' },
        filter.status || filter.type || filter.name || filter.filter ? 'No job matches these filters.' : ['No jobs yet. ', h('a', { href: '#/new' }, 'Submit one'), '.'])));
    }
    const first = !cursor;
    const pageNo = first ? 1 : trail.stack.length + 1;
    const ranked = !filter.sort ? ''
      : FIELD_SORTS.has(filter.sort) ? ` · every job by ${filter.sort}, ${filter.order === 'asc' ? 'A to Z' : 'Z to A'}`
      : ` · ranked by ${metricLabel(filter.sort)}, ${filter.order === 'asc' ? 'smallest' : 'largest'} first (jobs without it last)`;
    status.textContent = page.jobs.length ? `Page ${pageNo} · ${page.jobs.length} job${page.jobs.length === 1 ? '' : 's'}${ranked}${page.next_cursor || filter.sort ? '' : ' · the oldest'}` : '';
    const newer = h('button', { type: 'button', disabled: first, id: 'page-newer' }, '← Newer');
    const older = h('button', { type: 'button', disabled: !page.next_cursor, id: 'page-older' }, 'Older →');
    newer.addEventListener('click', () => nav({ cursor: trail.stack.pop() || '' }));
    older.addEventListener('click', () => {
      trail.stack.push(cursor);
      nav({ cursor: page.next_cursor });
    });
    const firstBtn = h('button', { type: 'button', disabled: first, class: 'linkish' }, filter.sort ? 'First' : 'Newest');
    firstBtn.addEventListener('click', () => nav({ cursor: '' }));
    replace(pager, firstBtn, newer, older);
  }

  async function load() {
    if (abort) abort.abort();
    abort = new AbortController();
    try {
      const early = window.__jointlabFirstJobs;
      window.__jointlabFirstJobs = null;
      const plain = !cursor && !filter.status && !filter.type && !filter.name && filter.parent === 'none' && !extras.length && !filter.sort && !filter.filter;
      page = early && plain ? await early.catch(() => listJobs({ parent: 'none', limit: PAGE_SIZE }, abort.signal)) : await listJobs({ ...filter, limit: PAGE_SIZE, cursor, metrics: extras }, abort.signal);
      replace(errBox);
      renderPage();
      if (!window.__jointlabFirstScreen) {
        window.__jointlabFirstScreen = performance.now();
        document.documentElement.dataset.firstScreen = String(window.__jointlabFirstScreen);
      }
    } catch (e) {
      if (e.name === 'AbortError') return;
      if (e.field === 'filter' || e.field === 'sort' || e.field === 'order') {
        query.setAttribute('aria-invalid', 'true');
        replace(errBox, h('div', { class: 'banner error', role: 'alert', id: 'filter-error' }, `The filter was refused: ${e.message}`));
        page = { jobs: [], next_cursor: null };
        renderPage();
        return;
      }
      replace(errBox, errorBanner(e, 'The jobs could not be listed:'));
      if (e.field === 'cursor') nav({ cursor: '' }, true);
    }
  }
  await load();

  const offEvents = onJobEvent((kind, job) => {
    if (!page) return;
    // Events carry no chosen metrics: a job that just succeeded is listed again for them.
    if (extras.length && kind === 'job_finished' && job.status === 'succeeded' && rows.has(job.id)) {
      load();
      return;
    }
    if (updateRow(job)) return;
    if (kind === 'job_created' && !cursor && !filter.sort && !filter.filter && matches(job)) {
      page.jobs.unshift(job);
      const tr = rowOf(job);
      rows.set(job.id, { tr, job });
      if (page.jobs.length === 1) replace(tbody);
      tbody.prepend(tr);
      if (page.jobs.length > PAGE_SIZE) {
        const last = page.jobs.pop();
        const r = rows.get(last.id);
        if (r) r.tr.remove();
        rows.delete(last.id);
      }
    }
  });
  const offPoll = onPoll(async () => {
    // Fallback: the first page is fetched again; later pages only refresh their running rows.
    try {
      const fresh = await listJobs({ ...filter, limit: PAGE_SIZE, cursor, metrics: extras });
      if (!cursor && fresh.jobs.some((j) => !rows.has(j.id))) {
        page = fresh;
        renderPage();
      } else {
        for (const j of fresh.jobs) updateRow(j);
      }
    } catch {
      /* the next poll retries */
    }
  });
  const ticker = setInterval(() => {
    for (const r of rows.values())
      if (r.job.status === 'running') r.tr.querySelector('.duration').textContent = duration(jobDuration(r.job));
  }, 1000);

  return () => {
    offEvents();
    offPoll();
    clearInterval(ticker);
    clearTimeout(searchTimer);
    if (abort) abort.abort();
  };
}
