// Formatting of numbers, times and metrics, and what the UI knows about metric names.

/** The key figures shown in the jobs table, in column order. */
export const KEY_FIGURES = [
  { metric: 'rknn_accuracy', short: 'accuracy', title: 'RKNN accuracy on the fitted window' },
  { metric: 'tracking_settled_max_error_deg', fallback: 'tracking_max_error_deg', short: 'settled max', title: 'tracking max error, settled window (a simulation: its whole run)' },
  { metric: 'tracking_settled_rmse_deg', fallback: 'tracking_rmse_deg', short: 'settled RMS', title: 'tracking RMS error, settled window (a simulation: its whole run)' },
  { metric: 'improvement', short: 'improvement', title: 'improvement of the settled max error over u = r' },
];

/** The paper's figures (section 6) beside the metric that measures the same thing. */
export const PAPER_FIGURES = [
  { label: 'RKNN max error', metric: 'rknn_max_error_deg', paper: 0.016, where: 'fitted window' },
  { label: 'RKNN accuracy', metric: 'rknn_accuracy', paper: 0.96, where: 'fitted window' },
  { label: 'max error without the algorithm', metric: 'baseline_max_error_whole_deg', paper: 0.121, where: 'u = r, whole run' },
  { label: 'tracking max error with controller', metric: 'tracking_settled_max_error_deg', paper: 0.012, where: 'settled window' },
  { label: 'tracking RMSE with controller', metric: 'tracking_settled_rmse_deg', paper: 0.0026, where: 'settled window' },
  { label: 'improvement (settled max)', metric: 'improvement', paper: 0.9, where: 'vs u = r, same window' },
  { label: 'improvement vs whole-run baseline', metric: 'improvement_vs_whole', paper: 0.9, where: 'as the paper divides' },
];

// The server's metric catalogue (GET /api/v1/openapi.json, `x-jointlab-metrics`): name, unit,
// which way is better, job types, definition. Loaded once; pages that colour differences await it.
const catalogue = new Map();
export const metricCatalogue = fetch('/api/v1/openapi.json', { headers: { Accept: 'application/json' } })
  .then((r) => (r.ok ? r.json() : null))
  .then((doc) => {
    for (const m of (doc && doc['x-jointlab-metrics']) || []) catalogue.set(m.name, m);
  })
  .catch(() => {});

/** Every metric of the catalogue, or those of one job type, by name. */
export function catalogueMetrics(type = '') {
  return [...catalogue.values()].filter((m) => !type || (m.job_types || []).includes(type)).sort((a, b) => a.name.localeCompare(b.name));
}

/** The catalogue entry of a metric ({name, unit, better, job_types, definition}), or null. */
export function metricInfo(metric) {
  return catalogue.get(metric) || null;
}

/** Metrics where larger is better (the others are errors or costs: smaller is better), as the
 * server's catalogue says; by name only for a metric it does not list (or before it loaded). */
export function higherIsBetter(metric) {
  const m = catalogue.get(metric);
  if (m) return m.better === 'higher';
  return /(accuracy|fit_percent|improvement|controller_applied)/.test(metric);
}

/** The unit a metric is shown in: the server's catalogue's (a ratio, unit "1", is shown as a
 * percentage; counts and flags have none), from its name only for a metric the catalogue does
 * not list. */
export function unitOf(metric) {
  const info = catalogue.get(metric);
  if (info && typeof info.unit === 'string') {
    if (info.unit === '1') return '%';
    if (info.unit === 'count' || info.unit === 'flag') return '';
    return info.unit;
  }
  if (metric.endsWith('_deg')) return 'deg';
  if (metric.endsWith('_mm')) return 'mm';
  if (metric.endsWith('_s')) return 's';
  if (metric.endsWith('_percent')) return '%';
  if (/accuracy|improvement/.test(metric)) return '%';
  return '';
}

/** A number with about 4 significant digits ("0.01472", "97.1", "1.2e-7"). */
export function num(v, digits = 4) {
  if (v === null || v === undefined || v === '') return '–';
  if (typeof v !== 'number') return String(v);
  if (!Number.isFinite(v)) return Number.isNaN(v) ? 'NaN' : v > 0 ? '∞' : '−∞';
  if (v === 0) return '0';
  const a = Math.abs(v);
  if (a >= 1e6 || a < 1e-4) return v.toExponential(digits - 1).replace('e', 'e');
  const s = v.toPrecision(digits);
  return s.includes('e') ? String(Number(s)) : s.replace(/(\.\d*?)0+$/, '$1').replace(/\.$/, '');
}

/** A percentage to 3 significant digits, or as many more as keep a value that is not 100 from
 * showing as 100 (an accuracy of 0.99984 is 99.984 %, never 100 %). */
function percent(p) {
  let d = 3;
  let s = num(p, d);
  while (d < 10 && p !== 100 && Math.abs(p) < 1e6 && Math.abs(Number(s)) === 100) s = num(p, ++d);
  return s;
}

/** A metric's value with its unit: accuracies and improvements as percentages. */
export function metricValue(metric, v) {
  if (typeof v !== 'number') return num(v);
  const info = catalogue.get(metric);
  if (info && typeof info.unit === 'string') {
    if (info.unit === 'flag') return v ? 'yes' : 'no';
    if (info.unit === 'count') return String(Math.round(v));
    if (info.unit === '1') return percent(v * 100) + ' %';
    if (info.unit === '%') return percent(v) + ' %';
    return info.unit ? `${num(v)} ${info.unit}` : num(v);
  }
  if (metric === 'controller_applied') return v ? 'yes' : 'no';
  if (/iterations$/.test(metric)) return String(Math.round(v));
  const unit = unitOf(metric);
  if (unit === '%' && !metric.endsWith('_percent')) return percent(v * 100) + ' %';
  if (unit === '%') return percent(v) + ' %';
  return unit ? `${num(v)} ${unit}` : num(v);
}

/** A readable name of a metric ("tracking settled max error"). */
export function metricLabel(metric) {
  return metric.replace(/_(deg|mm)$/, '').replace(/_s$/, ' time').replace(/_/g, ' ');
}

/** Seconds as "0.42 s", "12.3 s", "4 min 05 s", "2 h 03 min". */
export function duration(s) {
  if (s === null || s === undefined || !Number.isFinite(s) || s < 0) return '–';
  if (s < 10) return s.toFixed(2) + ' s';
  if (s < 60) return s.toFixed(1) + ' s';
  if (s < 3600) return `${Math.floor(s / 60)} min ${String(Math.floor(s % 60)).padStart(2, '0')} s`;
  return `${Math.floor(s / 3600)} h ${String(Math.floor((s % 3600) / 60)).padStart(2, '0')} min`;
}

/** A job's run time: finished - started, or now - started while it runs. */
export function jobDuration(job, now = Date.now() / 1000) {
  if (!job.started_at) return null;
  const end = job.finished_at || (job.status === 'running' ? now : null);
  return end ? Math.max(0, end - job.started_at) : null;
}

/** Unix seconds as local "2024-05-01 14:03:22" (today: "14:03:22"). */
export function when(t) {
  if (!t) return '–';
  const d = new Date(t * 1000);
  const pad = (x) => String(x).padStart(2, '0');
  const time = `${pad(d.getHours())}:${pad(d.getMinutes())}:${pad(d.getSeconds())}`;
  const today = new Date();
  if (d.toDateString() === today.toDateString()) return time;
  return `${d.getFullYear()}-${pad(d.getMonth() + 1)}-${pad(d.getDate())} ${time}`;
}

/** "3 s ago", "5 min ago", for titles. */
export function ago(t) {
  if (!t) return '';
  const s = Date.now() / 1000 - t;
  if (s < 60) return `${Math.max(0, Math.round(s))} s ago`;
  if (s < 3600) return `${Math.round(s / 60)} min ago`;
  if (s < 86400) return `${Math.round(s / 3600)} h ago`;
  return `${Math.round(s / 86400)} d ago`;
}

/** A job's display name: its name, or its type and the id's tail. */
export function jobName(job) {
  return job.name || `${job.type} ${String(job.id).slice(-6)}`;
}

/** The progress of a running job as text: "identify · iteration 120/500 · objective 3.1e-4". */
export function progressText(p) {
  if (!p) return '';
  const parts = [p.phase || 'running'];
  if (p.stage) parts.push(p.stage);
  if (Number.isFinite(p.iteration) && p.iteration >= 0) {
    parts.push(`iteration ${p.iteration}` + (p.total ? `/${p.total}` : ''));
  } else if (p.iteration < 0) {
    parts.push('initialising');
  }
  if (Number.isFinite(p.objective) && p.objective !== 0) parts.push(`objective ${num(p.objective, 3)}`);
  return parts.join(' · ');
}
