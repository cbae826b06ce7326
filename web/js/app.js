// The single-page shell: hash routes, navigation, the token dialog, keyboard shortcuts.
//
//   #/jobs?status=&type=&q=&cursor=   the jobs table
//   #/job/ID                          one job
//   #/compare?ids=A,B,...             jobs side by side
//   #/new?from=ID | ?type=&model=&dataset=&controller=   the new-job form
//   #/datasets                        uploads
import { setToken, getToken, setTokenPrompt } from './api.js';
import { byId, labelTables } from './dom.js';
import { startLive } from './live.js';
import { currentRoute, go } from './nav.js';
import * as jobsPage from './pages/jobs.js';

const pages = {
  jobs: async () => jobsPage,
  job: () => import('./pages/job.js'),
  compare: () => import('./pages/compare.js'),
  new: () => import('./pages/newjob.js'),
  datasets: () => import('./pages/datasets.js'),
};

let cleanup = null;
let generation = 0;

async function route() {
  const my = ++generation;
  const r = currentRoute();
  const load = pages[r.page];
  const main = byId('main');
  for (const a of document.querySelectorAll('[data-nav]')) {
    if (a.dataset.nav === (r.page === 'job' ? 'jobs' : r.page)) a.setAttribute('aria-current', 'page');
    else a.removeAttribute('aria-current');
  }
  if (cleanup) {
    try {
      cleanup();
    } catch (e) {
      console.error(e);
    }
    cleanup = null;
  }
  if (!load) {
    main.replaceChildren();
    const p = document.createElement('p');
    p.textContent = `No page "${r.page}". `;
    const a = document.createElement('a');
    a.href = '#/jobs';
    a.textContent = 'Go to the jobs.';
    p.append(a);
    main.append(p);
    return;
  }
  try {
    const mod = await load();
    if (my !== generation) return;
    // Each route renders into a view of its own: a page still loading when the user moves on
    // (a slow server) finishes into a detached view, never over the page that replaced it.
    const view = document.createElement('div');
    view.className = 'view';
    main.replaceChildren(view);
    // Tables the page draws, now or later (sorting, live updates), get their phone labels.
    let pending = false;
    const label = () => {
      pending = false;
      labelTables(view);
    };
    new MutationObserver(() => {
      if (!pending) {
        pending = true;
        requestAnimationFrame(label);
      }
    }).observe(view, { childList: true, subtree: true });
    const c = await mod.render(view, r);
    labelTables(view);
    if (my !== generation) {
      if (typeof c === 'function') c();
      return;
    }
    cleanup = typeof c === 'function' ? c : null;
  } catch (e) {
    console.error(e);
    if (my !== generation) return;
    main.replaceChildren();
    const p = document.createElement('p');
    p.className = 'error-banner';
    p.setAttribute('role', 'alert');
    p.textContent = 'This page could not be shown: ' + (e && e.message ? e.message : e);
    main.append(p);
  }
}

/** Asks for the bearer token: after the server refused a write (`refused`), or from the Token
 * button, when nothing says one is needed. */
function tokenDialog(refused = false) {
  const dlg = byId('token-dialog');
  const input = byId('token-input');
  byId('token-why').textContent = refused
    ? 'This server refused the write without a valid token (it was started with --token-file). The token is kept in this browser\'s local storage only.'
    : 'Only a server started with --token-file needs a token (for writes: submit, cancel, delete, upload); this one has not asked for one yet. A token given here is kept in this browser\'s local storage only.';
  return new Promise((resolve) => {
    input.value = getToken();
    const done = () => {
      dlg.removeEventListener('close', done);
      if (dlg.returnValue === 'save' && input.value.trim()) {
        setToken(input.value.trim());
        resolve(true);
      } else {
        if (dlg.returnValue === 'clear') setToken('');
        resolve(false);
      }
    };
    dlg.addEventListener('close', done);
    dlg.returnValue = '';
    dlg.showModal();
    input.focus();
  });
}

function shortcuts(e) {
  if (e.defaultPrevented || e.ctrlKey || e.metaKey || e.altKey) return;
  const t = e.target;
  const typing = t && (t.isContentEditable || /^(INPUT|TEXTAREA|SELECT)$/.test(t.tagName));
  if (typing) {
    if (e.key === 'Escape' && t.blur) t.blur();
    return;
  }
  if (e.key === '/') {
    const search = document.querySelector('[data-shortcut="search"]');
    if (search) {
      e.preventDefault();
      search.focus();
      search.select && search.select();
    }
  } else if (e.key === 'n') {
    go('#/new');
  } else if (e.key === 'j' || e.key === 'k') {
    // Moves the focus along the rows of a table of jobs.
    const links = [...document.querySelectorAll('[data-row-link]')];
    if (!links.length) return;
    const i = links.indexOf(document.activeElement);
    const next = e.key === 'j' ? Math.min(links.length - 1, i + 1) : Math.max(0, i < 0 ? 0 : i - 1);
    e.preventDefault();
    links[next].focus();
  }
}

setTokenPrompt(() => tokenDialog(true));
byId('token-button').addEventListener('click', () => tokenDialog());
window.addEventListener('hashchange', route);
document.addEventListener('keydown', shortcuts);
if (!location.hash) history.replaceState(null, '', '#/jobs');
// The event stream starts once the first screen is up: it holds one of the browser's six
// connections to the server for good.
// Then, when the browser is idle, the other pages' modules load, so that the first visit to
// one (a click on "run again") does not wait for its files.
route().finally(() => {
  startLive(byId('live'));
  const warm = () => Object.values(pages).forEach((load) => load().catch(() => {}));
  if (window.requestIdleCallback) requestIdleCallback(warm, { timeout: 3000 });
  else setTimeout(warm, 1000);
});
