// Datasets: upload a measured CSV (t,u,y) or MAT file (its signals picked from its variables), see
// its shape, start an identification on it, delete it.
import { api, deleteDataset, getDataset, listDatasets, submitJob, urls } from '../api.js';
import { dl, h, replace } from '../dom.js';
import { num, when } from '../format.js';
import { stripChart } from '../chart.js';
import { go, href } from '../nav.js';
import { deleteControl, errorBanner, loading } from '../widgets.js';
import { matPicker } from '../matpick.js';

const PREVIEW_MAX_ROWS = 2_000_000;

export async function render(main, route) {
  const file = h('input', { type: 'file', id: 'dataset-file', accept: '.csv,text/csv,.mat,application/x-matlab-data', required: true });
  const matBox = h('div', { id: 'mat-picker', hidden: true, 'aria-live': 'polite' });
  let picker = null; // the MAT picker of the chosen file, once its variables are read
  const name = h('input', { type: 'text', id: 'dataset-name', placeholder: 'e.g. bench log 2024-05-01', autocomplete: 'off' });
  const dt = h('input', { type: 'number', id: 'dataset-dt', step: 'any', placeholder: 'from the t column', inputmode: 'decimal' });
  const unit = h('select', { id: 'dataset-unit' },
    [['rad', 'rad (angle)'], ['deg', 'deg (angle)'], ['m', 'm (length)'], ['mm', 'mm (length)']].map(([v, t]) => h('option', { value: v }, t)));
  const upBtn = h('button', { type: 'submit', class: 'primary', id: 'upload-dataset' }, 'Upload');
  const result = h('div', { id: 'upload-result', 'aria-live': 'polite' });
  const form = h('form', { id: 'dataset-form', class: 'stack', novalidate: true },
    h('p', { class: 'hint' }, 'A CSV with a header row ', h('code', null, 't,u,y'), ' (more columns are kept) and one row per sample: t in seconds, u and y in the unit chosen below; or a MATLAB file (MAT 4, 5 or 7.3), whose variables are listed to pick t, u and y from. The time step is the spacing of t; every t must lie within 1 % of that grid.'),
    h('div', { class: 'grid wide-fields' },
      h('div', { class: 'field' }, h('label', { for: 'dataset-file' }, 'CSV or MAT file'), file),
      h('div', { class: 'field' }, h('label', { for: 'dataset-name' }, 'name'), name),
      h('div', { class: 'field' }, h('label', { for: 'dataset-unit' }, 'unit of u and y'), unit),
      h('div', { class: 'field' }, h('label', { for: 'dataset-dt' }, 'time step ', h('span', { class: 'unit' }, '[s], only without a t column')), dt)),
    matBox,
    h('div', { class: 'row' }, upBtn));
  const isMat = (f) => /\.mat$/i.test(f.name);
  file.addEventListener('change', async () => {
    picker = null;
    replace(result);
    const f = file.files && file.files[0];
    if (!f || !isMat(f)) {
      matBox.hidden = true;
      replace(matBox);
      return;
    }
    matBox.hidden = false;
    replace(matBox, loading('Reading the file\'s variables'));
    try {
      const p = await matPicker(matBox, f);
      if (file.files && file.files[0] === f) picker = p;
    } catch (err) {
      replace(matBox, errorBanner(err, 'Not a MAT file jointlab reads:'));
    }
  });
  form.addEventListener('submit', async (e) => {
    e.preventDefault();
    replace(result);
    const f = file.files && file.files[0];
    if (!f) {
      result.append(errorBanner(new Error('choose a CSV file first')));
      file.focus();
      return;
    }
    const mat = isMat(f);
    if (mat && !picker) {
      result.append(errorBanner(new Error('the MAT file\'s variables are not read yet (or it is not one)')));
      return;
    }
    if (mat && picker.needsDt() && !dt.value) {
      result.append(errorBanner(new Error('without a t signal the time step is needed')));
      dt.focus();
      return;
    }
    const q = new URLSearchParams();
    q.set('name', name.value.trim() || f.name.replace(/\.(csv|mat)$/i, ''));
    if (dt.value) q.set('dt', dt.value);
    q.set('unit', unit.value);
    try {
      if (mat) for (const [k, v] of picker.query()) q.set(k, v);
    } catch (err) {
      result.append(errorBanner(err));
      return;
    }
    upBtn.disabled = true;
    upBtn.textContent = 'Uploading...';
    try {
      const d = await api('/api/v1/datasets?' + q.toString(), { method: 'POST', body: f, contentType: mat ? 'application/x-matlab-data' : 'text/csv' });
      form.reset();
      picker = null;
      matBox.hidden = true;
      replace(matBox);
      replace(result, h('p', { class: 'ok-banner', role: 'status' }, `Stored "${d.name}": ${d.rows} rows of ${d.columns.join(', ')} every ${num(d.dt)} s, in ${d.unit}.`));
      await refresh();
      show(d.id);
    } catch (err) {
      // The server's message names the line and column already ("line 3, column 2: ..."), or
      // the MAT variable, its class and shape.
      replace(result, errorBanner(err, 'Not stored:'));
    } finally {
      upBtn.disabled = false;
      upBtn.textContent = 'Upload';
    }
  });

  const tbody = h('tbody');
  const table = h('table', { id: 'datasets-table', class: 'jobs' },
    h('thead', null, h('tr', null, ['name', 'unit', 'columns', 'rows', 'dt', 'duration', 'uploaded', ''].map((c, i) => h('th', { scope: 'col', class: i >= 3 && i <= 5 ? 'num' : '' }, c)))),
    tbody);
  const detail = h('section', { class: 'card', id: 'dataset-detail', hidden: true });

  replace(main,
    h('div', { class: 'page-head' }, h('h1', null, 'Datasets')),
    h('section', { class: 'card' }, h('h2', null, 'Upload a measured trajectory'), form, result),
    detail,
    h('section', { class: 'card' }, h('h2', null, 'Stored datasets'), h('div', { class: 'table-wrap' }, table)));

  let all = [];
  async function refresh() {
    try {
      all = (await listDatasets()).datasets;
    } catch (e) {
      replace(tbody, h('tr', null, h('td', { colspan: '8' }, errorBanner(e))));
      return;
    }
    if (!all.length) {
      replace(tbody, h('tr', null, h('td', { colspan: '8', class: 'empty' }, 'No dataset yet: upload a CSV or MAT file above.')));
      return;
    }
    replace(tbody, all.map((d) => {
      // A link of its own (the dataset's URL: #/datasets?id=...), opened in place.
      const view = h('a', { href: href('#/datasets', { id: d.id }), 'data-row-link': '' }, d.name || d.id);
      view.addEventListener('click', (e) => {
        if (e.ctrlKey || e.metaKey || e.shiftKey || e.button !== 0) return;
        e.preventDefault();
        history.replaceState(null, '', view.getAttribute('href'));
        show(d.id);
      });
      const ident = h('button', { type: 'button', class: 'small' }, 'Identify');
      ident.addEventListener('click', () => identify(d, ident));
      return h('tr', { dataset: { id: d.id } },
        h('td', null, view),
        h('td', null, d.unit || 'rad'),
        h('td', null, h('code', null, d.columns.join(', '))),
        h('td', { class: 'num' }, String(d.rows)),
        h('td', { class: 'num' }, num(d.dt) + ' s'),
        h('td', { class: 'num' }, num(d.rows * d.dt) + ' s'),
        h('td', null, when(d.created_at)),
        h('td', null, ident, ' ', h('a', { href: href('#/new', { type: 'identify', dataset: d.id, name: `identify ${d.name || d.id}` }) }, 'customise')));
    }));
  }

  async function identify(d, btn) {
    btn.disabled = true;
    try {
      const job = await submitJob({ type: 'identify', name: `identify ${d.name || d.id}`, data: { kind: 'dataset', id: d.id } });
      go(`#/job/${job.id}`);
    } catch (e) {
      btn.disabled = false;
      btn.after(errorBanner(e, 'Not submitted:'));
    }
  }

  async function show(id) {
    detail.hidden = false;
    replace(detail, h('h2', null, 'Dataset'), loading('Loading its shape'));
    try {
      const meta = await getDataset(id);
      const ident = h('button', { type: 'button', class: 'primary', id: 'identify-dataset' }, 'Identify a model from it');
      ident.addEventListener('click', () => identify(meta, ident));
      const cols = [];
      const facts = dl([
        ['id', h('code', null, meta.id)],
        ['unit', meta.unit || 'rad'],
        ['columns', meta.columns.join(', ')],
        ['rows', String(meta.rows)],
        ['time step', num(meta.dt) + ' s'],
        ['duration', num(meta.rows * meta.dt) + ' s'],
        ['uploaded', when(meta.created_at)],
        ['download', [h('a', { href: urls.dataset(meta.id, 'csv'), download: `${meta.id}.csv` }, 'CSV'), ' · ', h('a', { href: urls.dataset(meta.id, 'json'), download: `${meta.id}.json` }, 'JSON')]],
      ]);
      replace(detail, h('div', { class: 'row' }, h('h2', null, `Dataset "${meta.name || meta.id}"`), h('span', { class: 'spacer' }), ident,
        h('a', { class: 'button', href: href('#/new', { type: 'identify', dataset: meta.id, name: `identify ${meta.name || meta.id}` }) }, 'Customise the identification'),
        deleteControl('this dataset', (cascade, dryRun) => deleteDataset(meta.id, cascade, dryRun), () => go('#/datasets', true), 'delete-dataset')), facts, cols);
      if (meta.rows <= PREVIEW_MAX_ROWS) {
        const full = await getDataset(id, 'json');
        // Signals shown in degrees (angles) or millimetres (lengths); a position loop's y - u
        // (the part of y a model has to explain) beside them.
        const unit = meta.unit || 'rad';
        const shown = { rad: ['deg', 180 / Math.PI], deg: ['deg', 1], m: ['mm', 1000], mm: ['mm', 1] }[unit] || [unit, 1];
        const columns = [...full.columns];
        const data = [...full.data];
        const iu = columns.indexOf('u');
        const iy = columns.indexOf('y');
        if (iu >= 0 && iy >= 0) {
          columns.push('y - u');
          data.push(data[iy].map((v, k) => v - data[iu][k]));
        }
        const signal = (c) => c !== 't';
        const stats = h('table', { class: 'metrics', id: 'dataset-stats' },
          h('thead', null, h('tr', null, ['column', 'min', 'max', 'mean'].map((c, i) => h('th', { scope: 'col', class: i ? 'num' : '' }, c)))),
          h('tbody', null, columns.map((c, i) => {
            const col = data[i];
            let lo = Infinity;
            let hi = -Infinity;
            let sum = 0;
            for (const v of col) {
              if (v < lo) lo = v;
              if (v > hi) hi = v;
              sum += v;
            }
            const f = signal(c) ? shown[1] : 1;
            const u = signal(c) ? ` ${shown[0]}` : ' s';
            return h('tr', null, h('th', { scope: 'row' }, c), h('td', { class: 'num' }, num(lo * f) + u), h('td', { class: 'num' }, num(hi * f) + u), h('td', { class: 'num' }, num((sum / col.length) * f) + u));
          })));
        detail.append(h('h3', null, `Shape (signals in ${shown[0]})`), stripChart({
          columns, data, dt: full.dt, width: Math.min(1100, detail.clientWidth - 40 || 900), title: meta.name,
          unitOf: (c) => (signal(c) ? shown[0] : ''), scale: (c) => (signal(c) ? shown[1] : 1),
        }), h('div', { class: 'table-wrap' }, stats));
      } else {
        detail.append(h('p', { class: 'muted' }, `${meta.rows} rows: too many to preview in the browser.`));
      }
      detail.scrollIntoView({ block: 'start' });
    } catch (e) {
      replace(detail, h('h2', null, 'Dataset'), errorBanner(e));
    }
  }

  replace(tbody, h('tr', null, h('td', { colspan: '8' }, loading())));
  await refresh();
  const want = route.params.get('id');
  if (want) show(want);
}
