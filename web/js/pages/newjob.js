// The new-job form: the common choices as fields, everything else in a JSON editor; both edit
// one spec. The API's errors ({"error": {"field": "rknn.hidden.f", ...}}) are shown at the
// field they name, or in the editor when the form has no such field.
import { ApiError, getJob, getJobSpec, getOpenApi, listDatasets, submitJob } from '../api.js';
import { h, replace } from '../dom.js';
import { catalogueMetrics, jobName, metricCatalogue } from '../format.js';
import { go } from '../nav.js';
import { errorBanner, loading } from '../widgets.js';

const TYPES = [
  ['experiment', 'experiment', 'identify, train and apply in one run (the paper)'],
  ['identify', 'identify', 'fit an RKNN to measured (u, y)'],
  ['train_controller', 'train_controller', 'train a feed-forward controller through a stored RKNN'],
  ['simulate', 'simulate', 'the plant on a reference, optionally with a trained controller'],
  ['study', 'study', 'one job spec over a grid, random or Bayesian choice of its fields, and over seeds'],
];

/** The job types a study's base may have. */
const BASE_TYPES = ['experiment', 'identify', 'train_controller', 'simulate'];

/** Fields of a study spec (the others belong to its base job). */
const STUDY_KEYS = new Set(['type', 'name', 'base', 'parameters', 'seeds', 'method', 'budget', 'initial', 'objective', 'constraints', 'thresholds', 'max_jobs', 'seed']);

/** A study's parameters as lines "path = v1, v2, ..." (numbers where they parse); a range
 * ({"range": [lo, hi], "count": n, "log": true}) as "path = lo..hi x n log". */
export function parametersText(params) {
  if (!params || typeof params !== 'object') return '';
  return Object.entries(params).map(([k, v]) => {
    if (Array.isArray(v)) return `${k} = ${v.map((x) => (typeof x === 'string' ? x : JSON.stringify(x))).join(', ')}`;
    if (v && Array.isArray(v.range)) return `${k} = ${v.range[0]}..${v.range[1]}${v.count ? ` x ${v.count}` : ''}${v.log ? ' log' : ''}`;
    return `${k} = ${JSON.stringify(v)}`;
  }).join('\n');
}

/** The inverse of parametersText; throws naming the line that does not read. */
export function parseParameters(text) {
  const out = {};
  text.split('\n').forEach((raw, i) => {
    const line = raw.trim();
    if (!line) return;
    const eq = line.indexOf('=');
    if (eq <= 0) throw new Error(`line ${i + 1}: write "path = value, value, ..." (e.g. rknn.hidden.f = 8, 16)`);
    const key = line.slice(0, eq).trim();
    const rest = line.slice(eq + 1).trim();
    const range = /^(-?[\d.eE+-]+)\s*\.\.\s*(-?[\d.eE+-]+)(?:\s*x\s*(\d+))?(\s+log)?$/.exec(rest);
    if (range) {
      const r = { range: [Number(range[1]), Number(range[2])] };
      if (range[3]) r.count = Number(range[3]);
      if (range[4]) r.log = true;
      out[key] = r;
      return;
    }
    const values = rest.split(',').map((x) => x.trim()).filter((x) => x !== '');
    if (!values.length) throw new Error(`line ${i + 1}: ${key} has no values`);
    out[key] = values.map((x) => {
      if (x === 'true' || x === 'false') return x === 'true';
      const n = Number(x);
      return Number.isFinite(n) && /^[-+\d.]/.test(x) ? n : x.replace(/^"(.*)"$/, '$1');
    });
  });
  return out;
}

/** The spec turned into a study of itself (type study), or a study's base back into a job of
 * type `t`. */
function convertType(spec, t) {
  if (t === 'study' && spec.type !== 'study') {
    const base = {};
    for (const [k, v] of Object.entries(spec)) if (k !== 'name' && k !== 'thresholds') base[k] = v;
    const objective = { experiment: 'tracking_settled_max_error_deg', identify: 'rknn_rmse_deg', train_controller: 'controller_predicted_max_error_deg', simulate: 'tracking_max_error_deg' }[base.type] || 'tracking_settled_max_error_deg';
    return { type: 'study', name: spec.name ? `${spec.name}, study` : '', base, seeds: 3, objective: { metric: objective, goal: 'min' } };
  }
  if (t !== 'study' && spec.type === 'study') {
    const base = spec.base && typeof spec.base === 'object' ? structuredClone(spec.base) : {};
    return { ...base, type: t, name: spec.name || base.name || '' };
  }
  return { ...spec, type: t };
}

/** The metrics a job type reports, offered for thresholds: the server's catalogue's (the
 * OpenAPI document's x-jointlab-metrics), never a list of the UI's own. */
const metricsOf = (type) => catalogueMetrics(type).map((m) => m.name);

/** A new job starts from nothing of the UI's own: its type and name, and the server's defaults
 * for everything else (shown as the fields' placeholders, from the OpenAPI document). */
const startSpec = (type = 'experiment') => ({ type, name: '' });

// --- paths into a spec ------------------------------------------------------------------------

function getPath(obj, path) {
  let o = obj;
  for (const k of path.split('.')) {
    if (o === null || typeof o !== 'object' || !(k in o)) return undefined;
    o = o[k];
  }
  return o;
}

function setPath(obj, path, value) {
  const keys = path.split('.');
  let o = obj;
  for (let i = 0; i < keys.length - 1; ++i) {
    if (o[keys[i]] === null || typeof o[keys[i]] !== 'object' || Array.isArray(o[keys[i]])) o[keys[i]] = {};
    o = o[keys[i]];
  }
  const last = keys[keys.length - 1];
  if (value === undefined) {
    delete o[last];
    // Drops sections left empty by the deletion (but keeps the top level).
    for (let n = keys.length - 1; n > 0; --n) {
      const parent = getPath(obj, keys.slice(0, n).join('.'));
      if (parent && typeof parent === 'object' && !Array.isArray(parent) && Object.keys(parent).length === 0) {
        const gp = n > 1 ? getPath(obj, keys.slice(0, n - 1).join('.')) : obj;
        delete gp[keys[n - 1]];
      } else break;
    }
  } else {
    o[last] = value;
  }
}

/** Keeps only what makes sense for the spec's type (switching type must not leave a
 * train_controller's `model` in an experiment). */
function fitToType(spec) {
  const t = spec.type;
  if (t === 'study') {
    for (const k of Object.keys(spec)) if (!STUDY_KEYS.has(k)) delete spec[k];
  }
  if (t !== 'identify' && t !== 'experiment') delete spec.rknn;
  if (t !== 'identify') {
    delete spec.data;
    delete spec.validation;
    delete spec.test;
  }
  if (t !== 'train_controller') delete spec.model;
  if (t !== 'simulate') delete spec.apply_from;
  if (t === 'simulate' && spec.controller && typeof spec.controller === 'object') delete spec.controller;
  if (t !== 'simulate' && typeof spec.controller === 'string') delete spec.controller;
  if (t === 'identify') delete spec.controller;
  if (t !== 'experiment') delete spec.phases;
  const dropped = [];
  if (spec.thresholds) {
    const known = new Set(metricsOf(t));
    for (const m of Object.keys(spec.thresholds))
      if (!known.has(m)) {
        dropped.push(m);
        delete spec.thresholds[m];
      }
  }
  return dropped;
}

// --- the form's fields ------------------------------------------------------------------------

/** One field: label, path, kind (int, number, text, select), sections it belongs to. */
function field(label, path, kind = 'number', opts = {}) {
  return { label, path, kind, ...opts };
}

const SECTIONS = [
  {
    title: 'Reference',
    id: 'sec-reference',
    types: ['experiment', 'identify', 'train_controller', 'simulate'],
    hint: 'The reference r(t) for the arm angle.',
    fields: [
      field('kind', 'reference.kind', 'select', { options: ['sine', 'multisine', 'chirp', 'random'] }),
      field('amplitude', 'reference.amplitude_deg', 'number', { unit: 'deg' }),
      field('frequency', 'reference.frequency_hz', 'number', { unit: 'Hz', kinds: ['sine'] }),
      field('start frequency', 'reference.f0_hz', 'number', { unit: 'Hz', kinds: ['chirp'] }),
      field('end frequency', 'reference.f1_hz', 'number', { unit: 'Hz', kinds: ['chirp'] }),
      field('bandwidth', 'reference.bandwidth_hz', 'number', { unit: 'Hz', kinds: ['random'] }),
      field('seed', 'reference.seed', 'int', { kinds: ['random'] }),
      field('duration', 'reference.duration', 'number', { unit: 's' }),
    ],
  },
  {
    title: 'Measured data',
    id: 'sec-data',
    types: ['identify'],
    hint: 'Where (u, y) come from: a window of the plant run on the reference, an uploaded dataset, or samples written in the spec (data.u, data.y).',
    fields: [
      field('source', 'data.kind', 'select', { options: ['plant', 'dataset', 'samples'] }),
      field('from', 'data.from', 'number', { unit: 's', dataKinds: ['plant'] }),
      field('to', 'data.to', 'number', { unit: 's', dataKinds: ['plant'] }),
      field('dataset', 'data.id', 'dataset', { dataKinds: ['dataset'] }),
      field('validation datasets', 'validation', 'datasets', { dataKinds: ['dataset'], hint: 'choose the structure and the model on these (Ctrl/Cmd for several)' }),
      field('test datasets', 'test', 'datasets', { dataKinds: ['dataset'], hint: 'reported only, never used for a choice' }),
    ],
  },
  {
    title: 'Study',
    id: 'sec-study',
    types: ['study'],
    hint: 'The base job is the spec under "base" (edit it in the editor); each configuration sets the fields listed below on it, once per seed.',
    fields: [
      field('base job type', 'base.type', 'select', { options: BASE_TYPES }),
      field('parameters', 'parameters', 'params', { hint: 'one per line: path = v1, v2, ... or path = lo..hi x count [log]' }),
      field('seeds', 'seeds', 'int'),
      field('method', 'method', 'select', { options: ['grid', 'random', 'bayesian'] }),
      field('budget', 'budget', 'int', { unit: 'configurations', hint: 'random and Bayesian searches' }),
      field('objective', 'objective.metric', 'metric', { wide: true }),
      field('goal', 'objective.goal', 'select', { options: ['min', 'max'] }),
    ],
  },
  {
    title: 'RKNN (identification)',
    id: 'sec-rknn',
    types: ['experiment', 'identify'],
    hint: 'The Runge-Kutta neural network: states, hidden sizes of f, h and i, and the fit.',
    fields: [
      field('states', 'rknn.states', 'int'),
      field('hidden f', 'rknn.hidden.f', 'int'),
      field('hidden h', 'rknn.hidden.h', 'int'),
      field('hidden i', 'rknn.hidden.i', 'int'),
      field('iterations', 'rknn.iterations', 'int'),
      field('restarts', 'rknn.restarts', 'int'),
      field('seed', 'rknn.seed', 'int'),
    ],
  },
  {
    title: 'Controller (training)',
    id: 'sec-controller',
    types: ['experiment', 'train_controller'],
    hint: 'The feed-forward network u = r + c(r_k .. r_k+N4).',
    fields: [
      field('hidden', 'controller.hidden', 'int'),
      field('preview N4', 'controller.preview', 'int', { unit: 'samples' }),
      field('iterations', 'controller.iterations', 'int'),
      field('seed', 'controller.seed', 'int'),
    ],
  },
  {
    title: 'Model',
    id: 'sec-model',
    types: ['train_controller'],
    hint: 'The id of a trained RKNN model (see a job\'s "Data and models").',
    fields: [field('RKNN model id', 'model', 'text')],
  },
  {
    title: 'Controller to apply',
    id: 'sec-apply',
    types: ['simulate'],
    hint: 'Optional: a trained controller model id, switched on at apply_from.',
    fields: [field('controller model id', 'controller', 'text'), field('apply from', 'apply_from', 'number', { unit: 's' })],
  },
];

function defaultsFrom(openapi) {
  try {
    return openapi.components.schemas.JobSpec;
  } catch {
    return null;
  }
}

function schemaDefault(schema, path) {
  let s = schema;
  for (const k of path.split('.')) {
    if (!s || !s.properties || !s.properties[k]) return undefined;
    s = s.properties[k];
  }
  return s.default;
}

/** Arrays longer than this are kept aside, not written into the editor: a textarea takes half a
 * second to lay out a megabyte (a record of 25 000 samples), and nobody edits it sample by sample. */
export const KEEP_OVER = 2000;
const KEPT = /^<kept: ([A-Za-z0-9_.\[\]]+), (\d+) values>$/;

/** A spec as JSON text: objects indented, arrays of numbers or strings on one line. With `kept`
 * (a Map), an array of more than KEEP_OVER plain values is written as the string
 * "<kept: PATH, N values>" and the array goes into `kept` under PATH. */
export function specText(v, indent = '', kept = null, path = '') {
  if (Array.isArray(v)) {
    if (v.every((x) => x === null || typeof x !== 'object')) {
      if (kept && v.length > KEEP_OVER) {
        kept.set(path, v);
        return JSON.stringify(`<kept: ${path}, ${v.length} values>`);
      }
      return JSON.stringify(v);
    }
    const inner = indent + '  ';
    return v.length ? '[\n' + v.map((x, i) => inner + specText(x, inner, kept, `${path}[${i}]`)).join(',\n') + '\n' + indent + ']' : '[]';
  }
  if (v && typeof v === 'object') {
    const keys = Object.keys(v);
    const inner = indent + '  ';
    return keys.length ? '{\n' + keys.map((k) => inner + JSON.stringify(k) + ': ' + specText(v[k], inner, kept, path ? `${path}.${k}` : k)).join(',\n') + '\n' + indent + '}' : '{}';
  }
  return JSON.stringify(v);
}

/** Puts the kept arrays back in place of their "<kept: ...>" strings (in place; returns `v`).
 * Throws naming the path of a placeholder that names no kept array. */
export function restoreKept(v, kept, path = '') {
  if (Array.isArray(v)) {
    v.forEach((x, i) => {
      v[i] = restoreKept(x, kept, `${path}[${i}]`);
    });
    return v;
  }
  if (v && typeof v === 'object') {
    for (const k of Object.keys(v)) v[k] = restoreKept(v[k], kept, path ? `${path}.${k}` : k);
    return v;
  }
  if (typeof v === 'string') {
    const m = KEPT.exec(v);
    if (m) {
      if (!kept.has(m[1])) throw new Error(`${path || 'the spec'}: "${v}" names no array kept by this form (paste the values instead)`);
      return kept.get(m[1]);
    }
  }
  return v;
}

export async function render(main, route) {
  await metricCatalogue;
  replace(main, loading('Preparing the form'));
  const p = route.params;
  let spec;
  let origin = null;
  try {
    if (p.get('from')) {
      origin = await getJobSpec(p.get('from'));
      spec = structuredClone(origin.spec || {});
      spec.name = (origin.name || jobName(origin)) + ' (again)';
    } else if (p.get('fromStudy')) {
      // The best configuration of a finished study, ready to submit.
      const study = await getJob(p.get('fromStudy'));
      origin = study;
      spec = structuredClone(study.study && study.study.best ? study.study.best.spec : {});
    }
  } catch (e) {
    main.append(errorBanner(e, 'The job to start from could not be loaded:'));
  }
  if (!spec) {
    const t = p.get('type');
    spec = startSpec(t && TYPES.some((x) => x[0] === t) ? t : 'experiment');
    if (spec.type === 'study') spec = { ...convertType(startSpec(), 'study'), name: '' };
    if (p.get('model')) spec.model = p.get('model');
    if (p.get('controller')) spec.controller = p.get('controller');
    if (p.get('dataset')) {
      spec.data = { kind: 'dataset', id: p.get('dataset') };
      spec.name = p.get('name') || 'identify from dataset';
    }
  }
  const [openapi, datasets] = await Promise.all([getOpenApi().catch(() => null), listDatasets().then((d) => d.datasets).catch(() => [])]);
  const schema = openapi ? defaultsFrom(openapi) : null;

  // --- the widgets ---
  const inputs = new Map(); // path -> element
  const banner = h('div', { id: 'form-errors', 'aria-live': 'assertive' });

  function inputFor(f) {
    const id = 'f-' + f.path.replace(/\./g, '-');
    let el;
    if (f.kind === 'select') {
      el = h('select', { id, dataset: { path: f.path } }, f.options.map((o) => h('option', { value: o }, o)));
    } else if (f.kind === 'dataset') {
      el = h('select', { id, dataset: { path: f.path } }, h('option', { value: '' }, datasets.length ? 'choose a dataset' : 'no dataset uploaded yet'),
        datasets.map((d) => h('option', { value: d.id }, `${d.name || d.id} (${d.rows} rows, ${d.columns.join(',')})`)));
    } else if (f.kind === 'datasets') {
      el = h('select', { id, multiple: true, size: String(Math.min(4, Math.max(2, datasets.length))), dataset: { path: f.path } },
        datasets.map((d) => h('option', { value: d.id }, `${d.name || d.id} (${d.rows} rows)`)));
    } else if (f.kind === 'params') {
      el = h('textarea', { id, rows: '3', spellcheck: 'false', autocomplete: 'off', placeholder: 'rknn.hidden.f = 8, 16, 32', dataset: { path: f.path } });
    } else if (f.kind === 'metric') {
      el = h('select', { id, dataset: { path: f.path } });
    } else {
      const def = schema ? schemaDefault(schema, f.path) : undefined;
      el = h('input', { id, type: f.kind === 'text' ? 'text' : 'number', step: f.kind === 'int' ? '1' : 'any', inputmode: f.kind === 'text' ? 'text' : 'decimal', placeholder: def !== undefined ? String(def) : '', dataset: { path: f.path }, autocomplete: 'off', spellcheck: 'false' });
    }
    inputs.set(f.path, el);
    el.addEventListener('change', () => fromField(f, el));
    if (el.tagName === 'INPUT' || el.tagName === 'TEXTAREA') el.addEventListener('input', () => fromField(f, el));
    const err = h('span', { class: 'field-error', id: id + '-error', role: 'alert' });
    el.setAttribute('aria-describedby', id + '-error');
    return h('div', { class: f.kind === 'params' || f.wide ? 'field wide' : 'field', dataset: { field: f.path, kinds: (f.kinds || []).join(' '), dataKinds: (f.dataKinds || []).join(' ') } },
      h('label', { for: id }, f.label, f.unit ? h('span', { class: 'unit' }, ` [${f.unit}]`) : null), el,
      f.hint ? h('span', { class: 'hint' }, f.hint) : null, err);
  }

  const typeSel = h('select', { id: 'f-type', dataset: { path: 'type' } }, TYPES.map(([v, label, what]) => h('option', { value: v, title: what }, label)));
  const typeHint = h('span', { class: 'hint', id: 'type-hint' });
  inputs.set('type', typeSel);
  typeSel.addEventListener('change', () => {
    spec = convertType(spec, typeSel.value);
    const dropped = fitToType(spec);
    syncAll();
    // Thresholds on metrics the new type does not report go, and the form says which.
    typeNote.textContent = dropped.length ? `Removed the threshold${dropped.length === 1 ? '' : 's'} on ${dropped.join(', ')}: a ${spec.type} job does not report ${dropped.length === 1 ? 'it' : 'them'}.` : '';
  });
  const typeNote = h('p', { class: 'hint', id: 'type-note', role: 'status' });
  const nameIn = h('input', { id: 'f-name', type: 'text', dataset: { path: 'name' }, placeholder: 'e.g. paper baseline, 8 hidden', autocomplete: 'off' });
  inputs.set('name', nameIn);
  nameIn.addEventListener('input', () => {
    setPath(spec, 'name', nameIn.value);
    syncJson();
  });
  const fieldOf = (el, path, extra = null) => h('div', { class: 'field', dataset: { field: path } }, h('label', { for: el.id }, path), el, extra, h('span', { class: 'field-error', id: el.id + '-error', role: 'alert' }));
  typeSel.setAttribute('aria-describedby', 'f-type-error');
  nameIn.setAttribute('aria-describedby', 'f-name-error');

  const sectionEls = SECTIONS.map((s) => h('fieldset', { id: s.id, dataset: { types: s.types.join(' ') } }, h('legend', null, s.title), h('p', { class: 'hint' }, s.hint), h('div', { class: 'grid' }, s.fields.map(inputFor))));

  // thresholds: rows of metric + limit
  const thrList = h('div', { id: 'thresholds-rows', class: 'stack' });
  const metricList = h('datalist', { id: 'metric-names' });
  const addThr = h('button', { type: 'button', id: 'add-threshold' }, 'Add a threshold');
  addThr.addEventListener('click', () => {
    const used = new Set(Object.keys(spec.thresholds || {}));
    const next = metricsOf(spec.type).find((m) => !used.has(m)) || '';
    if (!next) return;
    spec.thresholds = spec.thresholds || {};
    spec.thresholds[next] = '';
    syncAll();
    const row = thrList.querySelector(`[data-metric="${next}"] input.limit`);
    if (row) row.focus();
  });
  const thrSection = h('fieldset', { id: 'sec-thresholds' }, h('legend', null, 'Thresholds'),
    h('p', { class: 'hint' }, 'The job passes when every threshold holds: errors are maxima (≤), accuracy, fit and improvement minima (≥). ', h('code', null, 'jointlab submit'), ' exits 1 when one is missed.'),
    thrList, metricList, addThr);

  function thresholdRows() {
    replace(metricList, metricsOf(spec.type).map((m) => h('option', { value: m })));
    const t = spec.thresholds || {};
    replace(thrList, Object.keys(t).map((metric) => {
      const mIn = h('input', { type: 'text', class: 'metric', value: metric, list: 'metric-names', 'aria-label': 'metric', spellcheck: 'false' });
      const lIn = h('input', { type: 'number', step: 'any', class: 'limit', value: t[metric] === '' || t[metric] === null ? '' : String(t[metric]), 'aria-label': `limit of ${metric}`, dataset: { path: 'thresholds.' + metric } });
      const err = h('span', { class: 'field-error', role: 'alert', id: 'thr-' + metric + '-error' });
      lIn.setAttribute('aria-describedby', err.id);
      const del = h('button', { type: 'button', class: 'linkish', 'aria-label': `remove the threshold on ${metric}` }, 'remove');
      const rebuild = () => {
        const out = {};
        for (const row of thrList.querySelectorAll('.threshold')) {
          const m = row.querySelector('.metric').value.trim();
          const v = row.querySelector('.limit').value;
          if (m) out[m] = v === '' ? '' : Number(v);
        }
        spec.thresholds = out;
        syncJson();
      };
      mIn.addEventListener('change', () => {
        rebuild();
        thresholdRows();
      });
      lIn.addEventListener('input', rebuild);
      del.addEventListener('click', () => {
        delete spec.thresholds[metric];
        syncAll();
      });
      inputs.set('thresholds.' + metric, lIn);
      return h('div', { class: 'threshold row', dataset: { metric, field: 'thresholds.' + metric } },
        mIn, h('span', { class: 'op' }, /accuracy|percent|improvement/.test(metric) ? '≥' : '≤'), lIn, del, err);
    }));
  }

  // JSON editor
  const editor = h('textarea', { id: 'spec-json', spellcheck: 'false', rows: '24', 'aria-label': 'The spec as JSON', 'aria-describedby': 'json-status', autocomplete: 'off' });
  const jsonStatus = h('p', { id: 'json-status', class: 'muted', role: 'status' });
  const jsonError = h('p', { id: 'json-error', class: 'field-error', role: 'alert' });
  let parseTimer = 0;
  // What waits for the pause after a keystroke is done at once before it matters: on submit,
  // and when the editor gets the focus (it then shows the form's latest values).
  function flushPending() {
    if (parseTimer) {
      clearTimeout(parseTimer);
      parseTimer = 0;
      parseEditor();
    }
    if (jsonTimer) syncJson(true);
  }
  editor.addEventListener('focus', () => {
    if (jsonTimer) syncJson(true);
  });
  editor.addEventListener('input', () => {
    clearTimeout(parseTimer);
    parseTimer = setTimeout(parseEditor, 150);
  });
  function parseEditor() {
    parseTimer = 0;
    try {
      const parsed = JSON.parse(editor.value);
      if (!parsed || typeof parsed !== 'object' || Array.isArray(parsed)) throw new Error('the spec must be a JSON object');
      spec = restoreKept(parsed, kept);
      jsonStatus.textContent = 'valid JSON';
      jsonStatus.classList.remove('bad');
      syncForm();
    } catch (e) {
      jsonStatus.textContent = 'not valid JSON yet: ' + e.message;
      jsonStatus.classList.add('bad');
    }
  }
  const formatBtn = h('button', { type: 'button', class: 'linkish' }, 'format');
  formatBtn.addEventListener('click', () => syncJson(true));
  // Long arrays (a record's samples) stay out of the editor unless asked for.
  const kept = new Map(); // path -> array
  let showAll = false;
  const showAllBtn = h('button', { type: 'button', class: 'linkish', id: 'show-kept' }, 'show every value in the editor');
  const keptNote = h('p', { class: 'hint', id: 'kept-note', hidden: true }, h('span'), showAllBtn);
  showAllBtn.addEventListener('click', () => {
    flushPending();
    showAll = true;
    syncJson(true);
  });

  // submit
  const submitBtn = h('button', { type: 'submit', class: 'primary', id: 'submit-job' }, 'Submit job');
  const form = h('form', { id: 'new-job', novalidate: true, class: 'new-job' },
    h('div', { class: 'form-side' },
      h('fieldset', { id: 'sec-job' }, h('legend', null, 'Job'), h('div', { class: 'grid' }, fieldOf(typeSel, 'type', typeHint), fieldOf(nameIn, 'name')), typeNote),
      sectionEls, thrSection,
      h('div', { class: 'row actions' }, submitBtn, h('span', { class: 'muted' }, 'or Ctrl+Enter'))),
    h('div', { class: 'json-side' },
      h('div', { class: 'row' }, h('label', { for: 'spec-json' }, h('strong', null, 'Spec (JSON)')), h('span', { class: 'spacer' }), formatBtn),
      h('p', { class: 'hint' }, 'The form writes into this spec; edit it for everything else (plant parameters, phases, validation...). Defaults fill what is left out.'),
      keptNote, editor, jsonStatus, jsonError));
  form.addEventListener('submit', (e) => {
    e.preventDefault();
    submit();
  });
  form.addEventListener('keydown', (e) => {
    if (e.key === 'Enter' && (e.ctrlKey || e.metaKey)) {
      e.preventDefault();
      submit();
    }
  });

  replace(main,
    h('div', { class: 'page-head' }, h('h1', null, 'New job'), h('span', { class: 'spacer' }),
      origin ? h('p', { class: 'muted' }, 'Starting from ', h('a', { href: `#/job/${origin.id}` }, jobName(origin)), '.') : null),
    banner, form);

  // --- syncing ---
  function fromField(f, el) {
    let v;
    if (f.kind === 'datasets') {
      // The chosen datasets as records; records of other kinds (written in the editor) stay.
      const others = [].concat(getPath(spec, f.path) || []).filter((r) => !r || r.kind !== 'dataset');
      const chosen = [...el.selectedOptions].map((o) => ({ kind: 'dataset', id: o.value }));
      v = others.length + chosen.length ? [...others, ...chosen] : undefined;
      setPath(spec, f.path, v);
      clearError(f.path);
      syncJson();
      return;
    }
    if (f.kind === 'params') {
      try {
        v = parseParameters(el.value);
      } catch (e) {
        showFieldError(f.path, e.message);
        return;
      }
      setPath(spec, f.path, Object.keys(v).length ? v : undefined);
      clearError(f.path);
      syncJson();
      return;
    }
    if (el.value === '') v = undefined;
    else if (f.kind === 'int' || f.kind === 'number') v = Number(el.value);
    else v = el.value;
    if (typeof v === 'number' && Number.isNaN(v)) v = el.value; // the server names it
    setPath(spec, f.path, v);
    if (f.path === 'base.type') objectiveOptions();
    if (f.path === 'reference.kind' || f.path === 'data.kind') visibility();
    clearError(f.path);
    syncJson();
  }

  // The editor follows the form a moment after the last keystroke, not at each one: a spec
  // holding a record of 25 000 samples is half a megabyte of text.
  let jsonTimer = 0;
  function syncJson(force = false) {
    if (document.activeElement === editor && !force) return;
    clearTimeout(jsonTimer);
    const write = () => {
      jsonTimer = 0;
      kept.clear();
      editor.value = specText(spec, '', showAll ? null : kept);
      keptNote.hidden = kept.size === 0;
      keptNote.firstChild.textContent = kept.size
        ? `${[...kept].map(([k, a]) => `${k} (${a.length} values)`).join(', ')} ${kept.size > 1 ? 'are' : 'is'} kept aside as "<kept: ...>" and sent as loaded. `
        : '';
      jsonStatus.textContent = 'valid JSON';
      jsonStatus.classList.remove('bad');
    };
    if (force) write();
    else jsonTimer = setTimeout(write, 150);
  }

  function syncForm() {
    typeSel.value = TYPES.some((x) => x[0] === spec.type) ? spec.type : 'experiment';
    nameIn.value = spec.name || '';
    for (const s of SECTIONS)
      for (const f of s.fields) {
        const el = inputs.get(f.path);
        const v = getPath(spec, f.path);
        if (f.kind === 'datasets') {
          const ids = new Set([].concat(v || []).filter((r) => r && r.kind === 'dataset').map((r) => r.id));
          for (const id of ids) if (![...el.options].some((o) => o.value === id)) el.append(h('option', { value: id }, id));
          for (const o of el.options) o.selected = ids.has(o.value);
          continue;
        }
        if (f.kind === 'params') {
          if (document.activeElement !== el) el.value = parametersText(v);
          continue;
        }
        if (f.kind === 'metric') {
          objectiveOptions();
          el.value = v === undefined ? '' : String(v);
          continue;
        }
        if (f.kind === 'select' || f.kind === 'dataset') {
          const fallback = f.kind === 'dataset' ? '' : f.path === 'data.kind' ? 'plant' : schema ? schemaDefault(schema, f.path) || f.options[0] : f.options[0];
          el.value = v === undefined ? fallback : String(v);
          if (f.kind === 'dataset' && v && el.value !== v) el.append(h('option', { value: v, selected: true }, v));
        } else {
          el.value = v === undefined || v === null || typeof v === 'object' ? '' : String(v);
        }
      }
    thresholdRows();
    visibility();
  }

  function syncAll() {
    syncForm();
    syncJson(true);
  }

  function visibility() {
    const t = spec.type;
    const info = TYPES.find((x) => x[0] === t);
    typeHint.textContent = info ? info[2] : '';
    for (const el of sectionEls) el.hidden = !el.dataset.types.split(' ').includes(t);
    const kind = getPath(spec, 'reference.kind') || 'sine';
    const dkind = getPath(spec, 'data.kind') || 'plant';
    // An identification of a dataset or of samples has no reference (only the plant source does).
    const ref = sectionEls.find((el) => el.id === 'sec-reference');
    if (ref && t === 'identify' && dkind !== 'plant') ref.hidden = true;
    for (const el of form.querySelectorAll('.field[data-kinds]')) {
      const ks = el.dataset.kinds ? el.dataset.kinds.split(' ') : [];
      const dks = el.dataset.dataKinds ? el.dataset.dataKinds.split(' ') : [];
      el.hidden = (ks.length > 0 && !ks.includes(kind)) || (dks.length > 0 && !dks.includes(dkind));
    }
  }

  // --- errors at their field ---
  /** The form's input for an error's field, or for the nearest section of it that has one
   * ("validation[0].id" -> validation, "parameters.rknn.hidden.f" -> parameters). */
  function inputForField(path) {
    let p = path;
    while (p) {
      if (inputs.has(p)) return inputs.get(p);
      const cut = Math.max(p.lastIndexOf('.'), p.lastIndexOf('['));
      if (cut <= 0) break;
      p = p.slice(0, cut);
    }
    return null;
  }

  function showFieldError(path, message) {
    const el = inputs.get(path);
    if (!el) return;
    el.setAttribute('aria-invalid', 'true');
    const msg = document.getElementById(el.getAttribute('aria-describedby'));
    if (msg) msg.textContent = message;
  }

  /** The objective's choices: the metrics the study's base job type reports. */
  function objectiveOptions() {
    const el = inputs.get('objective.metric');
    if (!el) return;
    const base = getPath(spec, 'base.type') || 'experiment';
    const current = getPath(spec, 'objective.metric');
    const names = metricsOf(base);
    if (current && !names.includes(current)) names.unshift(current);
    replace(el, h('option', { value: '' }, 'choose a metric'), names.map((m) => h('option', { value: m }, m)));
    el.value = current || '';
  }

  function clearError(path) {
    const el = inputs.get(path);
    if (el) {
      el.removeAttribute('aria-invalid');
      const msg = document.getElementById(el.getAttribute('aria-describedby'));
      if (msg) msg.textContent = '';
    }
  }

  function clearErrors() {
    replace(banner);
    jsonError.textContent = '';
    for (const el of form.querySelectorAll('[aria-invalid]')) el.removeAttribute('aria-invalid');
    for (const el of form.querySelectorAll('.field-error')) el.textContent = '';
    for (const el of form.querySelectorAll('.has-error')) el.classList.remove('has-error');
  }

  function showError(err) {
    clearErrors();
    const fieldPath = err.field || '';
    const el = fieldPath ? inputForField(fieldPath) : null;
    const visible = el && el.offsetParent !== null;
    const goto = h('button', { type: 'button', class: 'linkish' }, 'show me');
    banner.append(h('div', { class: 'error-banner', role: 'alert', id: 'submit-error' },
      h('strong', null, err.status ? `The server refused this spec (${err.status} ${err.code}): ` : 'Not submitted: '),
      fieldPath ? [h('code', null, fieldPath), ': '] : null, err.message, ' ', fieldPath ? goto : null));
    if (visible) {
      el.setAttribute('aria-invalid', 'true');
      el.closest('.field, .threshold')?.classList.add('has-error');
      const msg = document.getElementById(el.getAttribute('aria-describedby'));
      if (msg) msg.textContent = err.message;
      goto.addEventListener('click', () => el.focus());
      el.focus();
      el.scrollIntoView({ block: 'center' });
      return;
    }
    // No form field: point at it in the JSON editor.
    jsonError.textContent = fieldPath ? `${fieldPath}: ${err.message}` : err.message;
    editor.setAttribute('aria-invalid', 'true');
    const select = () => selectInEditor(editor, fieldPath);
    goto.addEventListener('click', select);
    select();
  }

  async function submit() {
    flushPending();
    let body;
    try {
      body = JSON.parse(editor.value);
    } catch (e) {
      showError(new ApiError(0, 'invalid_json', 'the JSON editor does not hold valid JSON: ' + e.message, ''));
      return;
    }
    try {
      body = restoreKept(body, kept);
    } catch (e) {
      showError(new ApiError(0, 'invalid_spec', e.message, ''));
      return;
    }
    submitBtn.disabled = true;
    submitBtn.textContent = 'Submitting...';
    try {
      const job = await submitJob(body);
      go(`#/job/${job.id}`);
    } catch (e) {
      showError(e instanceof ApiError ? e : new ApiError(0, 'error', String(e.message || e), ''));
    } finally {
      submitBtn.disabled = false;
      submitBtn.textContent = 'Submit job';
    }
  }

  syncAll();
}

/** Selects the key of a dotted path ("rknn.hidden.f") in the JSON text, roughly. */
function selectInEditor(editor, path) {
  editor.focus();
  if (!path) return;
  const keys = path.replace(/\[\d+\]/g, '').split('.');
  const text = editor.value;
  let from = 0;
  let at = -1;
  for (const k of keys) {
    const i = text.indexOf(`"${k}"`, from);
    if (i < 0) break;
    at = i;
    from = i + k.length + 2;
  }
  if (at >= 0) {
    const end = text.indexOf('\n', at);
    editor.setSelectionRange(at, end < 0 ? text.length : end);
    // Scrolls the selection into view: the line's share of the text's height.
    const line = text.slice(0, at).split('\n').length;
    const lines = text.split('\n').length;
    editor.scrollTop = Math.max(0, (line / lines) * editor.scrollHeight - editor.clientHeight / 2);
  }
}
