// Hash routes: reading the current one and going to another (pages import this, not app.js).

/** The current route: {page, id, params: URLSearchParams}. */
export function currentRoute() {
  const hash = location.hash.replace(/^#\/?/, '');
  const [path, query = ''] = hash.split('?');
  const parts = path.split('/').filter(Boolean);
  return { page: parts[0] || 'jobs', id: parts[1] ? decodeURIComponent(parts[1]) : '', params: new URLSearchParams(query) };
}

/** Navigates to a hash route ("#/job/ID"); `replace` keeps the history entry. */
export function go(hash, replace = false) {
  if (replace) {
    history.replaceState(null, '', hash);
    window.dispatchEvent(new HashChangeEvent('hashchange'));
  } else if (location.hash === hash) {
    window.dispatchEvent(new HashChangeEvent('hashchange'));
  } else {
    location.hash = hash;
  }
}

/** A hash with query parameters, empty values left out: href('#/jobs', {status: 'running'}). */
export function href(base, params = {}) {
  const q = new URLSearchParams();
  for (const [k, v] of Object.entries(params)) if (v !== undefined && v !== null && v !== '') q.set(k, String(v));
  const s = q.toString();
  return s ? `${base}?${s}` : base;
}
