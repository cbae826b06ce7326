// Live updates: the server-sent event stream GET /api/v1/events, and polling only when the
// stream cannot be had (an old proxy, the server's stream limit reached).
//
// Every event's data is a job summary (the form of GET /api/v1/jobs); the event names are
// job_created, job_progress, job_updated (started, requeued, cancel requested) and job_finished.

const EVENT_NAMES = ['job_created', 'job_progress', 'job_updated', 'job_finished'];
const POLL_MS = 2000;
const RETRY_STREAM_MS = 30000;

const listeners = new Set();
const pollers = new Set();
let source = null;
let mode = 'off'; // 'connecting' | 'live' | 'polling'
let pollTimer = 0;
let retryTimer = 0;
let indicator = null;

/** Calls fn(kind, job) for every job event; returns the function that unsubscribes. */
export function onJobEvent(fn) {
  listeners.add(fn);
  return () => listeners.delete(fn);
}

/**
 * Registers fn() to be called every 2 s while the stream is down (and once when it comes back,
 * to catch up on what was missed); returns the function that unregisters it.
 */
export function onPoll(fn) {
  pollers.add(fn);
  return () => pollers.delete(fn);
}

/** 'live', 'polling' or 'connecting'. */
export function liveMode() {
  return mode;
}

function setMode(m) {
  mode = m;
  if (indicator) {
    indicator.textContent = m === 'live' ? 'live' : m === 'polling' ? 'polling' : 'connecting';
    indicator.dataset.mode = m;
    indicator.title =
      m === 'live'
        ? 'Updates arrive as they happen (server-sent events)'
        : m === 'polling'
          ? 'The event stream is unavailable; the page asks the server every 2 s'
          : 'Connecting to the event stream';
  }
  document.documentElement.dataset.live = m;
}

function dispatch(kind, e) {
  let job;
  try {
    job = JSON.parse(e.data);
  } catch {
    return;
  }
  for (const fn of listeners) {
    try {
      fn(kind, job);
    } catch (err) {
      console.error(err);
    }
  }
}

function poll() {
  for (const fn of pollers) {
    try {
      fn();
    } catch (err) {
      console.error(err);
    }
  }
}

function startPolling() {
  if (pollTimer) return;
  setMode('polling');
  pollTimer = setInterval(poll, POLL_MS);
  clearTimeout(retryTimer);
  retryTimer = setTimeout(connect, RETRY_STREAM_MS);
}

function stopPolling() {
  clearInterval(pollTimer);
  pollTimer = 0;
}

function connect() {
  if (source) source.close();
  if (typeof EventSource === 'undefined') {
    startPolling();
    return;
  }
  if (mode !== 'polling') setMode('connecting');
  const es = new EventSource('/api/v1/events');
  source = es;
  es.addEventListener('open', () => {
    const wasPolling = pollTimer !== 0;
    stopPolling();
    setMode('live');
    if (wasPolling) poll(); // catch up once
  });
  for (const name of EVENT_NAMES) es.addEventListener(name, (e) => dispatch(name, e));
  es.addEventListener('resync', poll); // events were missed: every page fetches afresh
  es.addEventListener('error', () => {
    // CLOSED: the server refused the stream (503: too many streams) and the browser gave up;
    // CONNECTING: it retries by itself, and we poll meanwhile so nothing is missed.
    if (es.readyState === EventSource.CLOSED) {
      source = null;
      startPolling();
    } else if (mode === 'live') {
      setMode('connecting');
      if (!pollTimer) {
        pollTimer = setInterval(poll, POLL_MS);
      }
    }
  });
}

/** Starts the stream (once), showing its state in `el`. */
export function startLive(el) {
  indicator = el;
  if (mode !== 'off') return;
  connect();
  window.addEventListener('beforeunload', () => source && source.close());
}
