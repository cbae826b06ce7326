// The jobs table: newest first, live progress, filters, search, cursor pagination.
import { listJobs } from '../api.js';
import { h, replace } from '../dom.js';
import { KEY_FIGURES, duration, jobDuration, jobName, metricValue, when, ago } from '../format.js';
import { onJobEvent, onPoll } from '../live.js';
import { go, href } from '../nav.js';
import { errorBanner, progressBar, statusBadge, updateProgress, verdict } from '../widgets.js';

const PAGE_SIZE = 50;
const STATUSES = ['queued', 'running', 'succeeded', 'failed', 'cancelled'];
const TYPES = ['experiment', 'identify', 'train_controller', 'simulate'];

// Cursors of the pages before the current one, per filter, so that "Newer" goes back.
const trail = { key: '', stack: [] };
// Jobs ticked for comparison survive paging and filtering.
const selected = new Map();

/** A key-figure cell; a simulation's whole-run tracking figures stand in for the settled ones. */
function keyFigure(k, figures) {
  let metric = k.metric;
  if (!(metric in figures) && k.fallback && k.fallback in figures) metric = k.fallback;
  if (!(metric in figures)) return h('td', { class: 'num muted' }, '');
  return h('td', { class: 'num', dataset: { metric }, title: metric }, metricValue(metric, figures[metric]));
}

/** What the progress column says about a finished job (null while it is queued or running). */
function finishedNote(job) {
  if (job.status === 'queued' || job.status === 'running') return null;
  if (job.status === 'succeeded') return h('span', { class: 'muted small' }, 'done');
  const msg = job.error && job.error.message ? job.error.message : job.status;
  return h('span', { class: 'small note-' + job.status, title: msg }, msg.length > 60 ? msg.slice(0, 57) + '...' : msg);
}

export async function render(main, route) {
  const p = route.params;
  const filter = { status: p.get('status') || '', type: p.get('type') || '', name: p.get('q') || '' };
  const cursor = p.get('cursor') || '';
  const key = JSON.stringify(filter);
  if (trail.key !== key) {
    trail.key = key;
    trail.stack = [];
  }
  if (!cursor) trail.stack = [];

  const nav = (params, replaceEntry = false) => go(href('#/jobs', { status: filter.status, type: filter.type, q: filter.name, ...params }), replaceEntry);

  // --- filters ---
  const statusSel = h('select', { id: 'filter-status', 'aria-label': 'Status' }, h('option', { value: '' }, 'any status'), STATUSES.map((s) => h('option', { value: s, selected: s === filter.status }, s)));
  const typeSel = h('select', { id: 'filter-type', 'aria-label': 'Type' }, h('option', { value: '' }, 'any type'), TYPES.map((t) => h('option', { value: t, selected: t === filter.type }, t)));
  const search = h('input', { id: 'filter-name', type: 'search', placeholder: 'Search by name  ( / )', value: filter.name, 'aria-label': 'Search by name', 'data-shortcut': 'search', autocomplete: 'off' });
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

  const compareBtn = h('button', { type: 'button', id: 'compare-selected', disabled: selected.size < 2 }, compareLabel());
  compareBtn.addEventListener('click', () => go(href('#/compare', { ids: [...selected.keys()].join(',') })));
  const clearSel = h('button', { type: 'button', class: 'linkish', hidden: selected.size === 0 }, 'clear selection');
  clearSel.addEventListener('click', () => {
    selected.clear();
    for (const cb of tbody.querySelectorAll('input[type=checkbox]')) cb.checked = false;
    refreshSelection();
  });

  const headerRow = h('div', { class: 'page-head' },
    h('h1', null, 'Jobs'),
    h('div', { class: 'filters', role: 'search' }, statusSel, typeSel, search),
    h('span', { class: 'spacer' }),
    clearSel, compareBtn,
    h('a', { class: 'button primary', href: '#/new' }, 'New job'));

  const tbody = h('tbody');
  const table = h('table', { class: 'jobs', id: 'jobs-table' },
    h('caption', { class: 'sr-only' }, 'Jobs, newest first'),
    h('thead', null, h('tr', null,
      h('th', { scope: 'col', class: 'sel' }, h('span', { class: 'sr-only' }, 'Compare')),
      h('th', { scope: 'col' }, 'Name'),
      h('th', { scope: 'col' }, 'Type'),
      h('th', { scope: 'col' }, 'Status'),
      h('th', { scope: 'col', class: 'progress-col' }, 'Progress'),
      h('th', { scope: 'col' }, 'Created'),
      h('th', { scope: 'col', class: 'num' }, 'Duration'),
      KEY_FIGURES.map((k) => h('th', { scope: 'col', class: 'num', title: k.title }, k.short)),
      h('th', { scope: 'col' }, 'Thresholds'))),
    tbody);
  const status = h('p', { class: 'muted', role: 'status', id: 'jobs-status' });
  const pager = h('nav', { class: 'pager', 'aria-label': 'Pages' });
  const errBox = h('div');
  replace(main, headerRow, errBox, h('div', { class: 'table-wrap' }, table), h('div', { class: 'table-foot' }, status, pager));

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
    const link = h('a', { href: `#/job/${job.id}`, 'data-row-link': '', title: job.id }, jobName(job));
    const figures = job.key_metrics || {};
    const tr = h('tr', { dataset: { id: job.id, status: job.status } },
      h('td', { class: 'sel' }, cb),
      h('td', { class: 'name' }, link),
      h('td', null, job.type),
      h('td', null, statusBadge(job.status)),
      h('td', { class: 'progress-col' }, finishedNote(job) || progressBar(job)),
      h('td', { title: ago(job.created_at) }, when(job.created_at)),
      h('td', { class: 'num duration' }, duration(jobDuration(job))),
      KEY_FIGURES.map((k) => keyFigure(k, figures)),
      h('td', null, job.thresholds_passed === undefined || job.thresholds_passed === null ? '' : verdict(job.thresholds_passed)));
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
    return (!filter.status || job.status === filter.status) && (!filter.type || job.type === filter.type) && (!filter.name || (job.name || '').includes(filter.name));
  }

  function renderPage() {
    rows.clear();
    const trs = page.jobs.map((j) => {
      const tr = rowOf(j);
      rows.set(j.id, { tr, job: j });
      return tr;
    });
    replace(tbody, trs);
    if (!page.jobs.length) {
      replace(tbody, h('tr', null, h('td', { colspan: String(9 + KEY_FIGURES.length), class: 'empty' },
        filter.status || filter.type || filter.name ? 'No job matches these filters.' : ['No jobs yet. ', h('a', { href: '#/new' }, 'Submit one'), '.'])));
    }
    const first = !cursor;
    const pageNo = first ? 1 : trail.stack.length + 1;
    status.textContent = page.jobs.length ? `Page ${pageNo} · ${page.jobs.length} job${page.jobs.length === 1 ? '' : 's'}${page.next_cursor ? '' : ' · the oldest'}` : '';
    const newer = h('button', { type: 'button', disabled: first, id: 'page-newer' }, '← Newer');
    const older = h('button', { type: 'button', disabled: !page.next_cursor, id: 'page-older' }, 'Older →');
    newer.addEventListener('click', () => nav({ cursor: trail.stack.pop() || '' }));
    older.addEventListener('click', () => {
      trail.stack.push(cursor);
      nav({ cursor: page.next_cursor });
    });
    const firstBtn = h('button', { type: 'button', disabled: first, class: 'linkish' }, 'Newest');
    firstBtn.addEventListener('click', () => nav({ cursor: '' }));
    replace(pager, firstBtn, newer, older);
  }

  async function load() {
    if (abort) abort.abort();
    abort = new AbortController();
    try {
      const early = window.__jointlabFirstJobs;
      window.__jointlabFirstJobs = null;
      const plain = !cursor && !filter.status && !filter.type && !filter.name;
      page = early && plain ? await early.catch(() => listJobs({ limit: PAGE_SIZE }, abort.signal)) : await listJobs({ ...filter, limit: PAGE_SIZE, cursor }, abort.signal);
      replace(errBox);
      renderPage();
      if (!window.__jointlabFirstScreen) {
        window.__jointlabFirstScreen = performance.now();
        document.documentElement.dataset.firstScreen = String(window.__jointlabFirstScreen);
      }
    } catch (e) {
      if (e.name === 'AbortError') return;
      replace(errBox, errorBanner(e, 'The jobs could not be listed:'));
      if (e.field === 'cursor') nav({ cursor: '' }, true);
    }
  }
  await load();

  const offEvents = onJobEvent((kind, job) => {
    if (!page) return;
    if (updateRow(job)) return;
    if (kind === 'job_created' && !cursor && matches(job)) {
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
      const fresh = await listJobs({ ...filter, limit: PAGE_SIZE, cursor });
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
