// A classic script (not a module), run first: the jobs table's first page is fetched while
// the modules load. Kept out of index.html so that the page's CSP allows scripts from files only.
(function () {
  var h = location.hash;
  if (h === '' || h === '#' || h === '#/' || h === '#/jobs') {
    window.__jointlabFirstJobs = fetch('/api/v1/jobs?parent=none&limit=50', { headers: { Accept: 'application/json' }, cache: 'no-store' })
      .then(function (r) { return r.ok ? r.json() : Promise.reject(new Error('HTTP ' + r.status)); });
    window.__jointlabFirstJobs.catch(function () {});
  }
})();
