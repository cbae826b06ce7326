// Charts of a study's configurations, drawn as SVG from the study document (doc.study):
//   - the objective against each parameter: each configuration's mean with its 95 % interval,
//     its seeds as a strip of points beside it, log axes where the study samples a parameter so;
//   - parallel coordinates of the parameters and the objective: one line per configuration;
//     dragging along an axis brushes a range of it, and only the configurations inside every
//     brushed range stay lit (the caller filters its table by them); a click clears an axis.
import { append } from './dom.js';

const add = (el, ...kids) => append(el, kids);
import { metricValue, num } from './format.js';

const NS = 'http://www.w3.org/2000/svg';

function svg(tag, attrs = {}, ...children) {
  const el = document.createElementNS(NS, tag);
  for (const [k, v] of Object.entries(attrs)) if (v !== undefined && v !== null && v !== false) el.setAttribute(k, String(v));
  append(el, children);  // children: the rest parameters, an array
  return el;
}

/** Whether the study's spec samples parameter `path` on a log scale. */
function sampledLog(spec, path) {
  const d = spec && spec.parameters && spec.parameters[path];
  if (!d || typeof d !== 'object' || Array.isArray(d)) return false;
  return d.log === true || Array.isArray(d.log_uniform);
}

/** A scale from values to 0..1: numeric (log when asked and every value > 0) or by category. */
export function scaleOf(values, log = false) {
  const finite = values.filter((v) => typeof v === 'number' && Number.isFinite(v));
  if (finite.length && finite.length === values.filter((v) => v !== null && v !== undefined).length) {
    const isLog = log && finite.every((v) => v > 0);
    const f = isLog ? Math.log10 : (v) => v;
    let lo = Math.min(...finite.map(f));
    let hi = Math.max(...finite.map(f));
    if (lo === hi) {
      lo -= 0.5;
      hi += 0.5;
    }
    const distinct = [...new Set(finite)].sort((a, b) => a - b);
    const ticks = distinct.length <= 6 ? distinct : [distinct[0], distinct[Math.floor(distinct.length / 2)], distinct[distinct.length - 1]];
    return { kind: isLog ? 'log' : 'linear', at: (v) => (typeof v === 'number' && Number.isFinite(v) ? (f(v) - lo) / (hi - lo) : null), ticks };
  }
  const cats = [...new Set(values.map((v) => JSON.stringify(v)))];
  return {
    kind: 'category',
    at: (v) => (cats.length === 1 ? 0.5 : cats.indexOf(JSON.stringify(v)) / (cats.length - 1)),
    ticks: cats.map((c) => JSON.parse(c)),
  };
}

const tickText = (v) => (typeof v === 'number' ? num(v, 3) : typeof v === 'string' ? v : JSON.stringify(v));

/** Every y of a configuration's objective (mean, interval, seeds), for the axis. */
function objectiveValues(c) {
  const o = c.objective;
  if (!o) return [];
  return [o.mean, ...(o.ci95 || []), ...(o.values || [])].filter((v) => typeof v === 'number' && Number.isFinite(v));
}

/** The objective's scale over every configuration: log when all are > 0 and span 30x or more. */
function objectiveScale(configs) {
  const all = configs.flatMap(objectiveValues);
  const pos = all.length && all.every((v) => v > 0) && Math.max(...all) / Math.min(...all) >= 30;
  return scaleOf(all, pos);
}

/** The scale of the configurations' means (log when all are > 0 and span 30x or more). */
function meanScale(configs) {
  const means = configs.map((c) => (c.objective ? c.objective.mean : null)).filter((v) => typeof v === 'number' && Number.isFinite(v));
  return scaleOf(means, means.length > 0 && means.every((v) => v > 0) && Math.max(...means) / Math.min(...means) >= 30);
}

/** One panel per parameter: the objective against it (section #study-params). */
export function parameterCharts(study, spec) {
  const metric = study.objective.metric;
  const configs = study.configurations.filter((c) => c.objective);
  const ys = objectiveScale(configs);
  const W = 340, H = 230, L = 64, R = 12, T = 24, B = 40;
  const panels = study.parameters.map((p) => {
    const xs = scaleOf(configs.map((c) => c.parameters[p]), sampledLog(spec, p));
    const X = (v) => L + (R0(xs.at(v)) * (W - L - R));
    const Y = (v) => T + (1 - R0(ys.at(v))) * (H - T - B);
    const g = svg('svg', { viewBox: `0 0 ${W} ${H}`, class: 'study-panel', role: 'img', 'aria-label': `${metric} against ${p}`, 'data-parameter': p });
    add(g, svg('text', { x: L, y: 14, class: 'panel-title' }, `${metric} against ${p}${xs.kind === 'log' ? ' (log)' : ''}`));
    add(g, svg('line', { x1: L, y1: H - B, x2: W - R, y2: H - B, class: 'axis' }), svg('line', { x1: L, y1: T, x2: L, y2: H - B, class: 'axis' }));
    for (const t of xs.ticks) add(g, svg('text', { x: X(t), y: H - B + 16, class: 'tick', 'text-anchor': 'middle' }, tickText(t)));
    for (const t of ys.ticks) add(g, svg('text', { x: L - 6, y: Y(t) + 4, class: 'tick', 'text-anchor': 'end' }, metricValue(metric, t)));
    add(g, svg('text', { x: (L + W - R) / 2, y: H - 6, class: 'axis-label', 'text-anchor': 'middle' }, p));
    for (const c of configs) {
      const x = X(c.parameters[p]);
      const o = c.objective;
      const dot = svg('g', { class: 'config', 'data-configuration': c.index });
      if (Array.isArray(o.ci95) && o.ci95[0] !== null && o.ci95[1] !== null)
        add(dot, svg('line', { x1: x, x2: x, y1: Y(o.ci95[0]), y2: Y(o.ci95[1]), class: 'interval' }));
      (o.values || []).forEach((v, k) => {
        if (typeof v === 'number' && Number.isFinite(v))
          add(dot, svg('circle', { cx: x + 7, cy: Y(v), r: 2.2, class: 'seed' }, svg('title', {}, `seed ${c.seeds[k]}: ${metricValue(metric, v)}`)));
      });
      if (o.mean !== null)
        add(dot, svg('circle', { cx: x, cy: Y(o.mean), r: 4, class: 'mean' }, svg('title', {}, `${p} = ${tickText(c.parameters[p])}: mean ${metricValue(metric, o.mean)} over ${o.n} seed${o.n === 1 ? '' : 's'}`)));
      add(g, dot);
    }
    return g;
  });
  return panels;
}

function R0(v) {
  return v === null || v === undefined || !Number.isFinite(v) ? 0 : Math.min(1, Math.max(0, v));
}

/**
 * Parallel coordinates of the parameters and the objective's mean; `onBrush(set | null)` gets
 * the indices of the configurations inside every brushed range (null: no brush).
 */
export function parallelCoordinates(study, spec, onBrush) {
  const metric = study.objective.metric;
  const configs = study.configurations;
  const axes = [
    ...study.parameters.map((p) => ({ key: p, label: p, value: (c) => c.parameters[p], scale: scaleOf(configs.map((c) => c.parameters[p]), sampledLog(spec, p)) })),
    { key: 'objective', label: `${metric} (mean)`, value: (c) => (c.objective ? c.objective.mean : null), scale: meanScale(configs), metric },
  ];
  // As wide (in svg units) as the window allows, so that its text keeps its size on a phone.
  const W = Math.round(Math.min(900, Math.max(340, (window.innerWidth || 900) - 64))), H = 300, L = 70, R = 90, T = 30, B = 34;
  const step = axes.length > 1 ? (W - L - R) / (axes.length - 1) : 0;
  const AX = (i) => L + i * step;
  const Y = (a, v) => T + (1 - R0(a.scale.at(v))) * (H - T - B);
  const root = svg('svg', { viewBox: `0 0 ${W} ${H}`, class: 'parallel', role: 'img', 'aria-label': 'parallel coordinates of the configurations' });
  const rankOf = new Map(study.ranking.map((c, i) => [c, i]));
  const lines = configs.map((c) => {
    const pts = axes.map((a, i) => {
      const v = a.value(c);
      return v === null || v === undefined ? null : `${AX(i)},${Y(a, v)}`;
    });
    const rank = rankOf.has(c.index) ? rankOf.get(c.index) : configs.length;
    const best = rank === 0;
    const line = svg('polyline', { points: pts.filter(Boolean).join(' '), class: best ? 'line best' : 'line', 'data-configuration': c.index, style: `--rank:${configs.length > 1 ? rank / (configs.length - 1) : 0}` },
      svg('title', {}, `configuration ${c.index + 1}${rankOf.has(c.index) ? ', rank ' + (rank + 1) : ''}: ` + axes.map((a) => `${a.label} = ${a.metric ? metricValue(a.metric, a.value(c)) : tickText(a.value(c))}`).join(', ')));
    add(root, line);
    return { c, line };
  });
  const brushes = new Map();  // axis index -> [y0, y1] in svg units
  function apply() {
    let inside = null;
    if (brushes.size) {
      inside = new Set();
      for (const { c } of lines) {
        let ok = true;
        for (const [i, [y0, y1]] of brushes) {
          const v = axes[i].value(c);
          const y = v === null || v === undefined ? null : Y(axes[i], v);
          if (y === null || y < y0 || y > y1) ok = false;
        }
        if (ok) inside.add(c.index);
      }
    }
    for (const { c, line } of lines) line.classList.toggle('faded', Boolean(inside) && !inside.has(c.index));
    root.dataset.brushed = String(brushes.size);
    onBrush(inside);
  }
  axes.forEach((a, i) => {
    const x = AX(i);
    const g = svg('g', { class: 'pc-axis', 'data-axis': a.key });
    add(g, svg('line', { x1: x, x2: x, y1: T, y2: H - B, class: 'axis' }));
    add(g, svg('text', { x, y: T - 12, class: 'axis-label', 'text-anchor': 'middle' }, a.label + (a.scale.kind === 'log' ? ' (log)' : '')));
    for (const t of a.scale.ticks) add(g, svg('text', { x: x - 6, y: Y(a, t) + 4, class: 'tick', 'text-anchor': 'end' }, a.metric ? metricValue(a.metric, t) : tickText(t)));
    const band = svg('rect', { x: x - 8, width: 16, y: T, height: 0, class: 'brush', visibility: 'hidden' });
    const hit = svg('rect', { x: x - 14, width: 28, y: T - 4, height: H - T - B + 8, class: 'brush-hit', 'data-axis': a.key });
    add(g, band, hit);
    const yOf = (ev) => {
      const m = root.getScreenCTM();
      if (!m) return T;
      const p = new DOMPoint(ev.clientX, ev.clientY).matrixTransform(m.inverse());
      return Math.min(H - B, Math.max(T, p.y));
    };
    let start = null;
    hit.addEventListener('pointerdown', (ev) => {
      ev.preventDefault();
      start = yOf(ev);
      hit.setPointerCapture(ev.pointerId);
    });
    hit.addEventListener('pointermove', (ev) => {
      if (start === null) return;
      const y = yOf(ev);
      const y0 = Math.min(start, y), y1 = Math.max(start, y);
      band.setAttribute('y', y0);
      band.setAttribute('height', y1 - y0);
      band.setAttribute('visibility', 'visible');
    });
    hit.addEventListener('pointerup', (ev) => {
      if (start === null) return;
      const y = yOf(ev);
      const y0 = Math.min(start, y), y1 = Math.max(start, y);
      start = null;
      if (y1 - y0 < 3) {
        brushes.delete(i);  // a click clears this axis
        band.setAttribute('visibility', 'hidden');
      } else {
        brushes.set(i, [y0, y1]);
      }
      apply();
    });
    add(root, g);
  });
  return root;
}
