// Interactive charts drawn in the browser from trajectories' JSON, with uPlot (npm, pinned in
// web/package-lock.json, served from web/node_modules): drag to zoom, double-click to reset,
// the wheel zooms time at the pointer, shift-drag pans, the legend reads values under the
// pointer (with units) and toggles a series on click. The server's PNG plots stay for reports.
import { api, urls } from './api.js';
import { h } from './dom.js';
import { num } from './format.js';

const LIB = '/node_modules/uplot/dist/uPlot.esm.js';
const CSS = '/node_modules/uplot/dist/uPlot.min.css';
export const COLORS = ['#1f77b4', '#d62728', '#2ca02c', '#ff7f0e', '#9467bd', '#8c564b', '#e377c2', '#17becf'];

let lib = null;
/** uPlot, loaded once (with its stylesheet); rejects when the library is not installed. */
export function loadUplot() {
  if (!lib) {
    if (!document.querySelector(`link[href="${CSS}"]`)) document.head.append(h('link', { rel: 'stylesheet', href: CSS }));
    lib = import(LIB).then((m) => m.default).catch((e) => {
      lib = null;
      throw e;
    });
  }
  return lib;
}

const RAD_TO_DEG = 180 / Math.PI;

/** How a column of a trajectory is shown: {factor, unit} from the data's unit ('rad', 'deg',
 * 'm', 'mm'): angles in deg, lengths in mm, rates per s, torques in Nm, time in s. */
export function displayOf(column, dataUnit = 'rad') {
  if (column === 't') return { factor: 1, unit: 's' };
  if (column === 'tau_M') return { factor: 1, unit: 'Nm' };
  const rate = column === 'w_M' || column === 'w_A';
  const [factor, unit] = dataUnit === 'm' ? [1000, 'mm'] : dataUnit === 'mm' ? [1, 'mm'] : dataUnit === 'deg' ? [1, 'deg'] : [RAD_TO_DEG, 'deg'];
  return { factor, unit: rate ? unit + '/s' : unit };
}

const trajCache = new Map();
/** A stored trajectory as {columns, data, dt} (column-major), fetched once per job and name. */
export function getTrajectory(jobId, name) {
  const key = jobId + '/' + name;
  if (!trajCache.has(key)) {
    const p = api(urls.trajectory(jobId, name, 'json')).catch((e) => {
      trajCache.delete(key);
      throw e;
    });
    trajCache.set(key, p);
  }
  return trajCache.get(key);
}

/** A column of a trajectory by name, or null. */
export function column(traj, name) {
  const i = traj.columns.indexOf(name);
  return i < 0 ? null : traj.data[i];
}

/** a - b, element by element (nulls stay null), times `factor`. */
export function minus(a, b, factor = 1) {
  const n = Math.min(a.length, b.length);
  const out = new Array(n);
  for (let i = 0; i < n; i++) out[i] = a[i] === null || b[i] === null ? null : (a[i] - b[i]) * factor;
  return out;
}

/** Wheel zoom on x at the pointer, shift-drag pan on x, for a uPlot chart. */
function zoomPan() {
  return {
    hooks: {
      ready(u) {
        const over = u.over;
        over.addEventListener('wheel', (e) => {
          e.preventDefault();
          const { left } = u.cursor;
          const x = u.posToVal(left, 'x');
          const lo = u.scales.x.min;
          const hi = u.scales.x.max;
          const k = e.deltaY < 0 ? 0.8 : 1.25;
          u.setScale('x', { min: x - (x - lo) * k, max: x + (hi - x) * k });
        }, { passive: false });
        over.addEventListener('mousedown', (e) => {
          if (!e.shiftKey) return;
          e.preventDefault();
          e.stopPropagation();
          const x0 = e.clientX;
          const lo = u.scales.x.min;
          const hi = u.scales.x.max;
          const perPx = (hi - lo) / over.clientWidth;
          const move = (m) => {
            const d = (m.clientX - x0) * perPx;
            u.setScale('x', { min: lo - d, max: hi - d });
          };
          const up = () => {
            window.removeEventListener('mousemove', move);
            window.removeEventListener('mouseup', up);
          };
          window.addEventListener('mousemove', move);
          window.addEventListener('mouseup', up);
        }, true);
      },
    },
  };
}

let linkCount = 0;
/** A group of charts on one x axis: hover and zoom on one move every other (pass it as `link`). */
export function linkGroup() {
  return { key: `jl-link-${++linkCount}`, charts: [], busy: false };
}

/** Tick labels with the fewest significant digits (3 to 8) that keep them distinct. */
function distinctTicks(vals) {
  let labels = vals.map((v) => num(v, 3));
  for (let d = 4; d <= 8 && new Set(labels).size < labels.length; ++d) labels = vals.map((v) => num(v, d));
  return labels;
}

/**
 * An interactive chart into `el` (emptied): x values `x` (s) and `series` [{label, values,
 * unit}] on one y axis (the first series' unit, or `yUnit`). `xLabel` names the x axis; `link`
 * (from linkGroup) ties its cursor and its x zoom to the group's other charts.
 * Resolves to the uPlot instance, or null after writing why into `el`.
 */
export async function lineChart(el, { title, x, series, xLabel = 'time [s]', yUnit, height = 300, link = null, xInteger = false }) {
  let U;
  try {
    U = await loadUplot();
  } catch {
    el.replaceChildren(h('p', { class: 'muted' }, 'The charting library is not installed on this server (run scripts/setup.sh): the PNG plots below show the same.'));
    return null;
  }
  const unit = yUnit || (series[0] && series[0].unit) || '';
  const width = Math.max(280, Math.min(1200, el.clientWidth || el.parentElement?.clientWidth || 800));
  const value = (u) => (_, v) => (v === null || v === undefined ? '–' : `${num(v)}${u ? ' ' + u : ''}`);
  const opts = {
    title,
    width,
    height,
    cursor: { drag: { x: true, y: false, setScale: true }, ...(link ? { sync: { key: link.key, setSeries: false } } : {}) },
    scales: { x: { time: false } },
    // Ticks with as many digits as tell them apart (a narrow range repeated "0.058" before);
    // an x of counts (configurations, seeds) has whole-number ticks only.
    axes: [xInteger ? { label: xLabel, incrs: [1, 2, 5, 10, 20, 50, 100, 200, 500, 1000, 2000, 5000, 10000], values: (u, vals) => vals.map((v) => String(Math.round(v))) } : { label: xLabel },
      { label: unit, size: 70, values: (u, vals) => distinctTicks(vals) }],
    series: [{ label: xLabel.replace(/ \[.*\]$/, ''), value: value(xLabel.includes('[s]') ? 's' : '') },
      ...series.map((s, i) => ({ label: s.label, stroke: s.color || COLORS[i % COLORS.length], width: 1.25, value: value(s.unit || unit), spanGaps: false }))],
    plugins: [zoomPan()],
    hooks: {
      // The shown time span, for tests and for whoever reads the DOM.
      setScale: [(u, key) => {
        if (key !== 'x') return;
        el.dataset.xmin = String(u.scales.x.min);
        el.dataset.xmax = String(u.scales.x.max);
        // The group follows (once: the others' own hooks see `busy`).
        if (!link || link.busy) return;
        link.busy = true;
        try {
          for (const c of link.charts) if (c !== u) c.setScale('x', { min: u.scales.x.min, max: u.scales.x.max });
        } finally {
          link.busy = false;
        }
      }],
    },
  };
  el.replaceChildren();
  const chart = new U(opts, [x, ...series.map((s) => s.values)], el);
  if (link) {
    link.charts.push(chart);
    el.dataset.linked = link.key;
  }
  el.dataset.series = String(series.length);
  el.dataset.points = String(x.length);
  el.addEventListener('dblclick', () => chart.setScale('x', { min: x[0], max: x[x.length - 1] }));
  // Follow the container's width (a phone turned, a window resized).
  if (typeof ResizeObserver === 'function') {
    const ro = new ResizeObserver(() => {
      const w = Math.max(280, Math.min(1200, el.clientWidth));
      if (Math.abs(w - chart.width) > 8) chart.setSize({ width: w, height });
    });
    ro.observe(el);
  }
  return chart;
}

/** A time axis for n samples of spacing dt from t0, or the trajectory's own t column. */
export function timeOf(traj) {
  const t = column(traj, 't');
  if (t) return t;
  const n = traj.data.length ? traj.data[0].length : 0;
  return Array.from({ length: n }, (_, i) => i * traj.dt);
}

/**
 * One chart with several runs overlaid: `runs` [{label, x, values, unit}] on their own x values,
 * joined on the union of them (a run without a sample at some x shows a gap there).
 */
export async function overlayChart(el, { title, runs, xLabel = 'time [s]', height = 280 }) {
  let U;
  try {
    U = await loadUplot();
  } catch {
    el.replaceChildren(h('p', { class: 'muted' }, 'The charting library is not installed on this server (run scripts/setup.sh).'));
    return null;
  }
  const joined = U.join(runs.map((r) => [r.x, r.values]));
  return lineChart(el, {
    title,
    x: joined[0],
    series: runs.map((r, i) => ({ label: r.label, unit: r.unit, values: joined[i + 1] })),
    xLabel,
    height,
  });
}
