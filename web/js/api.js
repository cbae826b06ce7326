// The public HTTP API of jointlab (GET /api/v1/openapi.json), and nothing else.

const TOKEN_KEY = 'jointlab.token';

/** An error answer of the API: {"error": {"code", "message", "field"}} with its HTTP status. */
export class ApiError extends Error {
  constructor(status, code, message, field, extra = {}) {
    super(message);
    this.status = status;
    this.code = code;
    this.field = field || '';
    this.line = extra.line || 0;
    this.column = extra.column || 0;
  }
  /** "field: message", or the message alone. */
  toString() {
    return this.field ? `${this.field}: ${this.message}` : this.message;
  }
}

let askToken = async () => false;

/** Installs the function asked for a token after a 401 (resolves true when one was given). */
export function setTokenPrompt(fn) {
  askToken = fn;
}

export function getToken() {
  try {
    return localStorage.getItem(TOKEN_KEY) || '';
  } catch {
    return '';
  }
}

export function setToken(t) {
  try {
    if (t) localStorage.setItem(TOKEN_KEY, t);
    else localStorage.removeItem(TOKEN_KEY);
  } catch {
    /* private mode: the token lives for this page only */
  }
}

async function errorOf(res) {
  const text = await res.text();
  try {
    const e = JSON.parse(text).error;
    if (e && e.code) return new ApiError(res.status, e.code, e.message || e.code, e.field, e);
  } catch {
    /* not our JSON: a proxy's page, say */
  }
  return new ApiError(res.status, 'http_' + res.status, text.slice(0, 200) || res.statusText);
}

/**
 * Calls the API. `body` (an object) is sent as JSON, a string as `contentType`. Resolves to the
 * parsed JSON (or the Response when `raw`); rejects with ApiError on a 4xx/5xx answer, and
 * with ApiError code "network" when the server cannot be reached.
 */
export async function api(path, { method = 'GET', body, contentType, raw = false, signal, retried = false } = {}) {
  const headers = { Accept: 'application/json' };
  let payload;
  if (body !== undefined) {
    if (typeof body === 'string' || body instanceof Blob) {
      payload = body;
      headers['Content-Type'] = contentType || 'application/json';
    } else {
      payload = JSON.stringify(body);
      headers['Content-Type'] = 'application/json';
    }
  }
  const token = getToken();
  if (method !== 'GET' && token) headers.Authorization = 'Bearer ' + token;
  let res;
  try {
    res = await fetch(path, { method, headers, body: payload, signal, cache: 'no-store' });
  } catch (e) {
    if (e.name === 'AbortError') throw e;
    throw new ApiError(0, 'network', 'the server cannot be reached (' + e.message + ')');
  }
  if (res.status === 401 && !retried && (await askToken())) {
    return api(path, { method, body, contentType, raw, signal, retried: true });
  }
  if (!res.ok) throw await errorOf(res);
  if (raw) return res;
  return res.json();
}

/** URL helpers for links (downloads, images). */
export const urls = {
  job: (id) => `/api/v1/jobs/${encodeURIComponent(id)}`,
  plot: (id, name, w, hgt) =>
    `/api/v1/jobs/${encodeURIComponent(id)}/plots/${encodeURIComponent(name)}.png` + (w ? `?width=${w}&height=${hgt}` : ''),
  trajectory: (id, name, format) =>
    `/api/v1/jobs/${encodeURIComponent(id)}/trajectories/${encodeURIComponent(name)}?format=${format}`,
  model: (id) => `/api/v1/models/${encodeURIComponent(id)}`,
  modelExport: (id, format, precision = 'double') =>
    `/api/v1/models/${encodeURIComponent(id)}/export?format=${format}&precision=${precision}`,
  junit: (id) => `/api/v1/jobs/${encodeURIComponent(id)}/junit.xml`,
  badge: (id, metric) => `/api/v1/jobs/${encodeURIComponent(id)}/badge.svg` + (metric ? `?metric=${encodeURIComponent(metric)}` : ''),
  dataset: (id, format) => `/api/v1/datasets/${encodeURIComponent(id)}` + (format ? `?format=${format}` : ''),
};

/** GET /api/v1/jobs with filters (and `metrics`: names each summary should carry); resolves to
 * {jobs, next_cursor}. */
export function listJobs({ status, type, name, parent, limit = 50, cursor, metrics, sort, order, filter } = {}, signal) {
  const q = new URLSearchParams();
  if (sort) q.set('sort', sort);
  if (order) q.set('order', order);
  if (filter) q.set('filter', filter);
  if (metrics && metrics.length) q.set('metrics', metrics.join(','));
  if (status) q.set('status', status);
  if (type) q.set('type', type);
  if (name) q.set('name', name);
  if (parent) q.set('parent', parent);
  if (limit) q.set('limit', String(limit));
  if (cursor) q.set('cursor', cursor);
  return api('/api/v1/jobs?' + q.toString(), { signal });
}

// The last few job documents fetched: a job's spec and name never change once it is
// created, so "run again" starts from the one its page just loaded (with an inline record it
// is a megabyte) instead of fetching it again.
const recentJobs = new Map();

/** GET /api/v1/jobs/ID. */
export async function getJob(id, signal) {
  const doc = await api(urls.job(id), { signal });
  recentJobs.delete(id);
  recentJobs.set(id, doc);
  while (recentJobs.size > 4) recentJobs.delete(recentJobs.keys().next().value);
  return doc;
}

/** A job's spec and name ({id, name, type, spec}), from a document fetched before when there is one. */
export async function getJobSpec(id) {
  const doc = recentJobs.get(id) || (await getJob(id));
  return { id: doc.id, name: doc.name, type: doc.type, spec: doc.spec };
}
export const cancelJob = (id) => api(urls.job(id) + '/cancel', { method: 'POST' });
/** `?cascade=true` with `cascade`; with `dryRun` too, nothing is deleted and the answer's
 * `would_delete` names every job and dataset that would go. */
const deletion = (cascade, dryRun) => (cascade ? '?cascade=true' + (dryRun ? '&dry_run=true' : '') : (dryRun ? '?dry_run=true' : ''));
export const deleteJob = (id, cascade = false, dryRun = false) => api(urls.job(id) + deletion(cascade, dryRun), { method: 'DELETE' });
export const deleteDataset = (id, cascade = false, dryRun = false) => api(urls.dataset(id) + deletion(cascade, dryRun), { method: 'DELETE' });
export const submitJob = (spec) => api('/api/v1/jobs', { method: 'POST', body: spec });
export const getModel = (id) => api(urls.model(id));
export const listDatasets = () => api('/api/v1/datasets');
export const getDataset = (id, format) => api(urls.dataset(id, format));

/** A GET of `path` made once and shared; a failed one is tried again at the next call. */
function fetchedOnce(path) {
  let pending = null;
  return () => {
    if (!pending) pending = api(path).catch((e) => {
      pending = null;
      throw e;
    });
    return pending;
  };
}

/** The OpenAPI document, fetched once. */
export const getOpenApi = fetchedOnce('/api/v1/openapi.json');

/** The filled-in default spec of every job type ({simulate, identify, ...}), fetched once. */
export const getSpecDefaults = fetchedOnce('/api/v1/spec-defaults');
