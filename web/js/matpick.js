// The dataset page's MAT picker: a MAT file's variables (POST /api/v1/datasets/mat-variables),
// the signals they hold (vectors whole, small matrices by row and by column), and the choice of
// t, u, y, their units and the signals to keep beside them, as the upload's query.
import { api } from './api.js';
import { h, replace } from './dom.js';

const MAX_SPLIT = 64; // a matrix with at most this many rows (columns) offers each as a signal

const shapeText = (v) => `${v.class} ${v.shape.join('x')}`;

/** The signals a listing offers: {path, label, length}, vectors first in the file's order. */
export function signalOptions(listing) {
  const out = [];
  for (const v of listing.variables) {
    if (!v.numeric || v.shape.length !== 2) continue;
    const [rows, cols] = v.shape;
    if (rows * cols <= 1) continue; // a scalar (a gain, a setting) is no signal
    if (rows === 1 || cols === 1) {
      out.push({ path: v.path, label: `${v.path} (${shapeText(v)})`, length: rows * cols });
      continue;
    }
    if (rows <= MAX_SPLIT)
      for (let i = 0; i < rows; i++) out.push({ path: `${v.path}[${i},:]`, label: `${v.path}[${i},:] (row ${i} of ${shapeText(v)})`, length: cols });
    if (cols <= MAX_SPLIT)
      for (let j = 0; j < cols; j++) out.push({ path: `${v.path}[:,${j}]`, label: `${v.path}[:,${j}] (column ${j} of ${shapeText(v)})`, length: rows });
  }
  return out;
}

// The guesses a user most often keeps: t the variable named like a time, u and y the first two
// other signals of its length.
function guess(options) {
  const last = (p) => p.split('.').pop().toLowerCase();
  const t = options.find((o) => ['t', 'time', 'tout', 'timestamp'].includes(last(o.path))) || null;
  const rest = options.filter((o) => o !== t && (!t || o.length === t.length));
  return { t, u: rest[0] || null, y: rest[1] || rest[0] || null };
}

/**
 * Reads `file`'s variables through the server and fills `box` with the picker. Returns
 * {query(unit) -> URLSearchParams entries for the upload, or throws naming what is missing}.
 */
export async function matPicker(box, file) {
  const listing = await api('/api/v1/datasets/mat-variables', { method: 'POST', body: file, contentType: 'application/x-matlab-data' });
  const options = signalOptions(listing);
  const table = h('table', { class: 'metrics', id: 'mat-variables' },
    h('thead', null, h('tr', null, ['variable', 'class', 'shape'].map((c) => h('th', { scope: 'col' }, c)))),
    h('tbody', null, listing.variables.map((v) => h('tr', { dataset: { path: v.path, numeric: String(v.numeric) } },
      h('td', null, h('code', null, v.path)), h('td', null, v.class), h('td', null, v.shape.join(' x '))))));
  if (!options.length) {
    replace(box, h('p', { class: 'error-banner', role: 'alert' }, `This ${listing.format} file holds no real numeric vector or matrix to read a signal from.`),
      h('div', { class: 'table-wrap' }, table));
    return { query() { throw new Error('the MAT file holds no signal'); } };
  }
  const g = guess(options);
  const select = (id, chosen, none) => h('select', { id },
    [...(none ? [h('option', { value: '' }, none)] : []),
      ...options.map((o) => h('option', { value: o.path, selected: chosen && o.path === chosen.path }, o.label))]);
  const t = select('mat-t', g.t, 'none: the time step below');
  const u = select('mat-u', g.u);
  const y = select('mat-y', g.y);
  const unitSel = (id) => h('select', { id },
    [['', 'the dataset\'s'], ['rad', 'rad'], ['deg', 'deg'], ['m', 'm'], ['mm', 'mm']].map(([v, s]) => h('option', { value: v }, s)));
  const uUnit = unitSel('mat-u-unit');
  const yUnit = unitSel('mat-y-unit');
  const keep = h('div', { class: 'checks', id: 'mat-keep' });
  const fillKeep = () => {
    const taken = new Set([t.value, u.value, y.value]);
    const len = (options.find((o) => o.path === u.value) || {}).length;
    const was = new Set([...keep.querySelectorAll('input:checked')].map((c) => c.value));
    replace(keep, options.filter((o) => !taken.has(o.path) && o.length === len).slice(0, 16).map((o) =>
      h('label', { class: 'check' }, h('input', { type: 'checkbox', value: o.path, checked: was.has(o.path) }), ' ', h('code', null, o.path))));
    if (!keep.childNodes.length) keep.append(h('span', { class: 'muted' }, 'no other signal of u\'s length'));
  };
  for (const s of [t, u, y]) s.addEventListener('change', fillKeep);
  fillKeep();
  const field = (label, el) => h('div', { class: 'field' }, h('label', { for: el.id }, label), el);
  replace(box,
    h('p', { class: 'hint' }, `${listing.format} file, ${listing.total} variable${listing.total === 1 ? '' : 's'}${listing.truncated ? ` (the first ${listing.variables.length} listed)` : ''}. Pick the signals; a row or column of a matrix is named by its zero-based index.`),
    h('div', { class: 'grid wide-fields' },
      field('t (s)', t), field('u', u), field('unit of u in the file', uUnit), field('y', y), field('unit of y in the file', yUnit)),
    h('div', { class: 'field' }, h('span', { class: 'label' }, 'keep beside u and y (stored as they are)'), keep),
    h('details', null, h('summary', null, 'every variable in the file'), h('div', { class: 'table-wrap' }, table)));
  return {
    query() {
      const q = [['format', 'mat'], ['u', u.value], ['y', y.value]];
      if (t.value) q.push(['t', t.value]);
      if (uUnit.value) q.push(['u_unit', uUnit.value]);
      if (yUnit.value) q.push(['y_unit', yUnit.value]);
      const kept = [...keep.querySelectorAll('input:checked')].map((c) => c.value);
      if (kept.length) q.push(['keep', kept.join(',')]);
      return q;
    },
    needsDt: () => !t.value,
  };
}
