// Pieces several pages show: status badges, progress bars, error banners, a delete control.
import { h } from './dom.js';
import { progressText } from './format.js';

/** A status badge ("running", "succeeded", ...). */
export function statusBadge(status, extra = '') {
  return h('span', { class: `badge status-${status}`, dataset: { status } }, status + extra);
}

/** The fraction 0..1 of a job's progress, or null when it cannot be known. */
export function progressFraction(job) {
  if (job.status === 'succeeded') return 1;
  const p = job.progress;
  if (!p || typeof p.fraction !== 'number' || !Number.isFinite(p.fraction)) return null;
  return Math.min(1, Math.max(0, p.fraction));
}

/**
 * A progress bar with its text (phase, iteration, objective). Running jobs without a known
 * fraction get an indeterminate bar. Updated in place by updateProgress.
 */
export function progressBar(job) {
  const bar = h('div', { class: 'bar' });
  const label = h('span', { class: 'progress-text' });
  const el = h('div', { class: 'progress', role: 'progressbar', 'aria-valuemin': '0', 'aria-valuemax': '100' }, h('div', { class: 'track' }, bar), label);
  updateProgress(el, job);
  return el;
}

/** Updates a bar made by progressBar to the job's latest state. */
export function updateProgress(el, job) {
  const bar = el.querySelector('.bar');
  const label = el.querySelector('.progress-text');
  const f = progressFraction(job);
  el.dataset.status = job.status;
  const wasIndeterminate = el.classList.contains('indeterminate');
  el.classList.toggle('indeterminate', job.status === 'running' && f === null);
  // From the sliding bar to a known fraction: jump, do not shrink slowly from the slider's width.
  if (wasIndeterminate && f !== null) {
    bar.style.transition = 'none';
    requestAnimationFrame(() => requestAnimationFrame(() => (bar.style.transition = '')));
  }
  const pct = f === null ? 0 : Math.round(f * 1000) / 10;
  bar.style.width = (job.status === 'queued' ? 0 : f === null ? 100 : pct) + '%';
  if (f === null) el.removeAttribute('aria-valuenow');
  else el.setAttribute('aria-valuenow', String(pct));
  el.dataset.fraction = f === null ? '' : String(f);
  let text = '';
  if (job.status === 'running') text = progressText(job.progress) || 'starting';
  else if (job.status === 'queued') text = job.attempt > 0 ? `queued again (attempt ${job.attempt + 1})` : 'waiting for a worker';
  else if (job.status === 'succeeded') text = 'done';
  else text = job.status;
  if (job.cancel_requested && job.status === 'running') text = 'cancelling · ' + text;
  label.textContent = text;
  el.setAttribute('aria-valuetext', text);
}

/** A red banner with an error (an ApiError or any Error). */
export function errorBanner(err, prefix = '') {
  const text = err && err.field ? `${err.field}: ${err.message}` : err && err.message ? err.message : String(err);
  return h('p', { class: 'error-banner', role: 'alert' }, prefix ? prefix + ' ' : '', text);
}

/** A "working..." line. */
export function loading(what = 'Loading') {
  return h('p', { class: 'muted loading', role: 'status' }, what + '...');
}

/** A threshold verdict chip. */
export function verdict(passed) {
  if (passed === true) return h('span', { class: 'badge pass' }, 'passed');
  if (passed === false) return h('span', { class: 'badge fail' }, 'missed');
  return h('span', { class: 'badge' }, '–');
}

/**
 * A "Delete" button that asks first, in place: "Delete WHAT? [Delete] [Keep]". `del(cascade,
 * dryRun)` deletes (rejecting with the API's error); a 409 naming the jobs that refer to it asks
 * the server what a cascade would take (a dry run, which deletes nothing) and offers it with
 * every job and dataset listed by name, type and id. `done(result)` runs after a deletion.
 */
export function deleteControl(what, del, done, id = 'delete') {
  const box = h('span', { class: 'delete-control', id: `${id}-control` });
  const start = h('button', { type: 'button', class: 'danger', id }, 'Delete');
  const ask = (cascade, question, list = null) => {
    const yes = h('button', { type: 'button', class: 'danger', id: `${id}-confirm` }, cascade ? 'Delete them all' : 'Delete');
    const no = h('button', { type: 'button', id: `${id}-keep` }, 'Keep');
    const q = h('span', { class: 'delete-question', role: 'alert' }, question, ' ', list);
    box.replaceChildren(q, yes, no);
    no.addEventListener('click', () => box.replaceChildren(start));
    yes.addEventListener('click', async () => {
      yes.disabled = true;
      no.disabled = true;
      yes.textContent = 'Deleting...';
      try {
        done(await del(cascade));
      } catch (e) {
        if (e.status === 409 && e.field === 'cascade' && !cascade) {
          let plan;
          try {
            plan = (await del(true, true)).would_delete;
          } catch (e2) {
            box.replaceChildren(start, errorBanner(e2, 'Not deleted:'));
            return;
          }
          const items = [
            ...plan.jobs.map((j) => h('li', { class: 'would-delete', dataset: { id: j.id } }, h('strong', {}, j.name || '(no name)'), ` (${j.type}, ${j.status}) `, h('code', { title: j.id }, j.id))),
            ...plan.datasets.map((d) => h('li', { class: 'would-delete', dataset: { id: d.id } }, 'dataset ', h('strong', {}, d.name || '(no name)'), ' ', h('code', { title: d.id }, d.id))),
          ];
          const n = items.length;
          ask(true, `Other jobs refer to ${what}. Deleting it with them deletes these ${n}:`, h('ul', { class: 'would-delete-list', id: `${id}-list` }, items));
          return;
        }
        box.replaceChildren(start, errorBanner(e, 'Not deleted:'));
      }
    });
    yes.focus();
  };
  start.addEventListener('click', () => ask(false, `Delete ${what} and everything stored with it?`));
  box.append(start);
  return box;
}
