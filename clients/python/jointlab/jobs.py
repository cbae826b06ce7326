"""Jobs and studies: following them, and reading what they produced."""

from __future__ import annotations

import json
import math
import os
import sys
import time
from typing import TYPE_CHECKING, Any, Callable, Dict, List, Optional, Sequence, TextIO

from . import _arrays
from .errors import ApiError, JobCancelled, JobFailed, JointlabError, TransportError, WaitTimeout

if TYPE_CHECKING:  # pragma: no cover
    from .client import Client

TERMINAL = ("succeeded", "failed", "cancelled")


def _quote(s: str) -> str:
    import urllib.parse

    return urllib.parse.quote(str(s), safe="")


class ProgressPrinter:
    """The default progress callback of ``Job.wait(verbose=True)``: one line per job.

    On a terminal the line is rewritten in place; elsewhere (a log file, CI) a line is written
    when the status, phase or stage changes and at most every `interval` seconds otherwise.
    Example of a line::

        job 01makvy3 identify running: identify (grey-box) 11877/100000 12% objective 5.8e-04

    Args:
        stream: where to write; default ``sys.stderr``.
        interval: seconds between two lines that only move the iteration (not on a terminal).
    """

    def __init__(self, stream: Optional[TextIO] = None, interval: float = 5.0) -> None:
        self.stream = stream
        self.interval = interval
        self._last_key: Any = None
        self._last_time = 0.0
        self._open_line = False
        self._width = 0

    def _out(self) -> TextIO:
        return self.stream if self.stream is not None else sys.stderr

    def __call__(self, job: "Job") -> None:
        line = describe(job)
        p = job.progress or {}
        key = (job.status, p.get("phase"), p.get("stage"))
        out = self._out()
        tty = bool(getattr(out, "isatty", lambda: False)())
        now = time.monotonic()
        if tty:
            pad = max(0, self._width - len(line))
            out.write("\r" + line + " " * pad)
            self._width = len(line)
            self._open_line = True
            if job.status in TERMINAL:
                out.write("\n")
                self._open_line = False
        elif key != self._last_key or now - self._last_time >= self.interval or \
                job.status in TERMINAL:
            out.write(line + "\n")
            self._last_time = now
        self._last_key = key
        out.flush()

    def close(self) -> None:
        """Ends a line left open (a wait that raised)."""
        if self._open_line:
            self._out().write("\n")
            self._out().flush()
            self._open_line = False


def describe(job: "Job") -> str:
    """One line about a job: id, type, status and its progress (phase, stage, iteration of
    total, percent done, objective) or, once ended, its run time or error."""
    head = "job %s %s %s" % (job.id[:8] if job.id else "?", job.type or "", job.status)
    doc = job.doc
    if job.status == "succeeded":
        took = _elapsed(doc)
        return head + (" in %.3g s" % took if took is not None else "")
    if job.status in ("failed", "cancelled"):
        err = doc.get("error") or {}
        return head + ": %s" % (err.get("message") or err.get("code") or "")
    p = job.progress
    if not p:
        return head
    parts: List[str] = []
    if p.get("phase"):
        parts.append(str(p["phase"]) + (" (%s)" % p["stage"] if p.get("stage") else ""))
    it, total = p.get("iteration"), p.get("total")
    if it is not None:
        parts.append("%s/%s" % (it, total) if total else str(it))
    if p.get("fraction") is not None:
        parts.append("%d%%" % round(100 * float(p["fraction"])))
    if p.get("objective") is not None:
        parts.append("objective %.3g" % float(p["objective"]))
    return head + (": " + " ".join(parts) if parts else "")


def _elapsed(doc: Dict[str, Any]) -> Optional[float]:
    a, b = doc.get("started_at"), doc.get("finished_at")
    return b - a if isinstance(a, (int, float)) and isinstance(b, (int, float)) else None


def _floats(d: Any) -> Dict[str, float]:
    """{name: float} with the server's null (a non-finite figure) as NaN."""
    if not isinstance(d, dict):
        return {}
    return {k: (math.nan if v is None else float(v)) for k, v in d.items()}


class Job:
    """A job of the server (``/api/v1/jobs/{id}``): ``submit`` returns one, ``get_job`` and
    ``jobs`` too.

    The job is a view of the server's job document as last fetched (``doc``); ``refresh()``
    fetches it again and ``wait()`` follows it to its end. Figures are read once it has
    succeeded: ``metrics`` (units in their names: ``_deg`` degrees, ``_mm`` millimetres,
    ``_s`` seconds, ``_percent``; ``rknn_accuracy`` and ``improvement`` are fractions 0..1),
    ``result`` (the whole result document), ``trajectory(name)``, ``models``, ``plot(name)``.

    Attributes:
        id, name, type, status: the job's own fields (status: queued, running, succeeded,
            failed, cancelled).
        doc: the last job document (a dict; a listing's summary until refreshed).
    """

    def __init__(self, client: "Client", doc: Dict[str, Any], full: bool = True) -> None:
        self._client = client
        self.doc = doc
        self._full = full  # False: a list's summary (no result fields, no spec)

    # ---- own fields ---------------------------------------------------------------------

    id = property(lambda self: self.doc.get("id"), doc="The job id.")
    name = property(lambda self: self.doc.get("name", ""), doc="The job's name.")
    type = property(lambda self: self.doc.get("type"),
                    doc="simulate, identify, train_controller, experiment or study.")
    status = property(lambda self: self.doc.get("status"),
                      doc="queued, running, succeeded, failed or cancelled (as last fetched).")

    @property
    def progress(self) -> Optional[Dict[str, Any]]:
        """The worker's last report (as last fetched), or None: ``phase`` (identify,
        controller, study...), ``stage``, ``iteration``, ``total`` (iterations of the phase),
        ``fraction`` (0..1 of the whole job, None when unknown), ``objective`` (the
        optimiser's cost), ``updated_at`` (unix seconds)."""
        return self.doc.get("progress")

    @property
    def error(self) -> Optional[Dict[str, Any]]:
        """``{"code", "message", "field"?}`` of a failed or cancelled job, else None."""
        return self.doc.get("error")

    @property
    def done(self) -> bool:
        """True once the job has ended (succeeded, failed or cancelled), as last fetched."""
        return self.status in TERMINAL

    @property
    def succeeded(self) -> bool:
        """True when the job has succeeded (as last fetched)."""
        return self.status == "succeeded"

    @property
    def created_at(self) -> Optional[float]:
        """When the job was submitted, unix seconds."""
        return self.doc.get("created_at")

    @property
    def started_at(self) -> Optional[float]:
        """When its current (or last) attempt started, unix seconds; None while queued."""
        return self.doc.get("started_at")

    @property
    def finished_at(self) -> Optional[float]:
        """When it ended, unix seconds; None until then."""
        return self.doc.get("finished_at")

    # ---- following ----------------------------------------------------------------------

    def refresh(self) -> "Job":
        """Fetches the job document again (``GET /api/v1/jobs/{id}``); returns self."""
        self.doc = self._client._t.json("GET", "/api/v1/jobs/" + _quote(self.id))
        self._full = True
        return self

    def wait(
        self,
        timeout: Optional[float] = None,
        poll: float = 0.5,
        progress: Optional[Callable[["Job"], None]] = None,
        verbose: bool = False,
        raise_on_failure: bool = True,
    ) -> "Job":
        """Follows the job until it ends, and returns it.

        It polls ``GET /api/v1/jobs/{id}``: first every 50 ms, doubling up to every `poll`
        seconds, so a job of a second is seen to end at once and a long one costs a request
        every `poll` seconds. A brief outage of the server (a restart, 503) is waited out.

        Args:
            timeout: seconds to wait at most (None: as long as it takes); past it,
                :class:`WaitTimeout` is raised and the job goes on.
            poll: the longest pause between two looks, seconds.
            progress: called with this Job each time its status or progress changed (read
                ``job.status``, ``job.progress``); default None, or a
                :class:`ProgressPrinter` (one line on stderr) when `verbose` is true.
            verbose: print progress with the default one-line printer.
            raise_on_failure: raise :class:`JobFailed` (:class:`JobCancelled` for a
                cancelled job) with the server's error; False returns the job whatever its end.

        Raises:
            JobFailed: the job failed (``e.code``, ``e.message``, ``e.field`` are the
                job's error).
            JobCancelled: the job was cancelled.
            WaitTimeout: `timeout` passed first.
        """
        if progress is None and verbose:
            progress = ProgressPrinter()
        start = time.monotonic()
        deadline = None if timeout is None else start + float(timeout)
        interval = min(0.05, poll)
        last_seen: Any = None
        failing_since: Optional[float] = None
        try:
            while True:
                try:
                    self.refresh()
                    failing_since = None
                except (TransportError, ApiError) as e:
                    # A restarting or busy server is waited out; anything else is an error.
                    if isinstance(e, ApiError) and e.status not in (502, 503, 504):
                        raise
                    now = time.monotonic()
                    failing_since = failing_since or now
                    if now - failing_since > max(30.0, 10 * poll):
                        raise
                else:
                    seen = (self.status, json.dumps(self.progress, sort_keys=True))
                    if progress is not None and seen != last_seen:
                        progress(self)
                    last_seen = seen
                    if self.done:
                        break
                now = time.monotonic()
                if deadline is not None and now >= deadline:
                    raise WaitTimeout(self, float(timeout))  # type: ignore[arg-type]
                pause = interval if deadline is None else min(interval, deadline - now)
                time.sleep(max(pause, 0.0))
                interval = min(poll, interval * 2)
        finally:
            close = getattr(progress, "close", None)
            if callable(close):
                close()
        if raise_on_failure:
            self.raise_for_status()
        return self

    def raise_for_status(self) -> "Job":
        """Raises :class:`JobFailed` / :class:`JobCancelled` if the job (as last fetched)
        failed or was cancelled; returns self otherwise."""
        if self.status in ("failed", "cancelled"):
            err = self.error or {}
            cls = JobCancelled if self.status == "cancelled" else JobFailed
            raise cls(self, err.get("code"), err.get("message", ""), err.get("field"))
        return self

    def cancel(self) -> "Job":
        """Asks the server to cancel the job (``POST /api/v1/jobs/{id}/cancel``): a queued
        job is cancelled at once, a running one stops at its next safe point (``wait()``
        then raises :class:`JobCancelled`). Raises ApiError 409 ``conflict`` when the job has
        already ended. Returns self with the answered document."""
        self.doc = self._client._t.json("POST", "/api/v1/jobs/%s/cancel" % _quote(self.id),
                                        payload=None, ok=(200, 202))
        self._full = True
        return self

    def delete(self, cascade: bool = False, dry_run: bool = False) -> Dict[str, Any]:
        """Deletes the job and everything it stored (see :meth:`Client.delete_job`)."""
        return self._client.delete_job(self.id, cascade=cascade, dry_run=dry_run)

    # ---- what it produced ---------------------------------------------------------------

    def _finished_doc(self) -> Dict[str, Any]:
        """The full document, fetched again if the one held is a summary or not final."""
        if not self._full or not self.done:
            self.refresh()
        return self.doc

    @property
    def metrics(self) -> Dict[str, float]:
        """The job's figures, {name: float}, once it has succeeded ({} before, or when it
        failed). Units are in the names: ``_deg`` degrees, ``_mm`` millimetres, ``_s``
        seconds, ``_percent`` percent; ``rknn_accuracy``, ``improvement`` are fractions 0..1;
        counts (``rknn_iterations``) are plain numbers. A figure the server could not compute
        (non-finite, sent as null) is NaN."""
        return _floats(self._finished_doc().get("metrics"))

    @property
    def result(self) -> Dict[str, Any]:
        """The result document of a succeeded job, as the server returns it: the job's own
        fields plus ``metrics``, ``thresholds``, ``timing`` (seconds), ``models``,
        ``trajectories``, ``plots``, ``reports``, ``warnings``, ``spec`` (every field filled
        in)... Raises JobFailed/JobCancelled for a job that did not succeed and
        JointlabError for one that has not ended (``wait()`` first)."""
        doc = self._finished_doc()
        self.raise_for_status()
        if self.status != "succeeded":
            raise JointlabError("job %s is %s: it has no result yet (wait() first)"
                                % (self.id, self.status))
        return doc

    @property
    def spec(self) -> Dict[str, Any]:
        """The job's spec with every field filled in (as the server validated it)."""
        if not self._full:
            self.refresh()
        return self.doc.get("spec") or {}

    @property
    def models(self) -> List[Dict[str, Any]]:
        """The models the job trained: ``[{"id", "kind"}]``, kind one of ``rknn``,
        ``linear_rknn``, ``joint`` (identify: the structure kept) or ``controller``
        (train_controller). An id goes into a spec: ``{"type": "train_controller",
        "model": id}``, ``{"type": "simulate", "controller": id}``."""
        return list(self._finished_doc().get("models") or [])

    def model(self, kind: Optional[str] = None) -> Dict[str, Any]:
        """One model of the job: the first of `kind` (rknn, linear_rknn, joint, controller),
        or the first of all when kind is None. The model document (``GET
        /api/v1/models/{id}``): ``id``, ``kind``, ``structure``, ``scaling``, ``weights``.
        Raises LookupError when the job has none."""
        for m in self.models:
            if kind is None or m.get("kind") == kind:
                return self._client.get_model(m["id"])
        kinds = [m.get("kind") for m in self.models]
        raise LookupError("job %s has no %smodel (it has: %s)"
                          % (self.id, kind + " " if kind else "", ", ".join(kinds) or "none"))

    def trajectories(self) -> List[Dict[str, Any]]:
        """The job's trajectories without data (``GET /api/v1/jobs/{id}/trajectories``):
        ``[{"name", "dt" (s), "columns", "samples", "links"}]``."""
        doc = self._client._t.json("GET", "/api/v1/jobs/%s/trajectories" % _quote(self.id))
        return list(doc.get("trajectories", []))

    def trajectory_csv(self, name: str = "run") -> str:
        """A trajectory as the server's CSV text (header row, then one row per sample)."""
        _, _, data = self._client._t.request(
            "GET", "/api/v1/jobs/%s/trajectories/%s" % (_quote(self.id), _quote(name)),
            {"format": "csv"}, accept="text/csv")
        return data.decode("utf-8")

    def trajectory(self, name: str = "run") -> "Table":
        """A trajectory, {column: values}, read from the CSV the server serves.

        Values are NumPy arrays when NumPy is importable (see ``Client(numpy=...)``), else
        lists of floats; non-finite samples are NaN/inf. Units: ``t`` seconds; angles (``r``,
        ``u``, ``y``, ``yhat``, ``phi_M``...) radians and ``w_*`` rad/s, torques (``tau_*``)
        N m, for a plant run; a measured record's columns are in its dataset's unit.
        Names: ``run`` (simulate, experiment), ``identification`` (identify),
        ``controller_training`` (train_controller); ``trajectories()`` lists a job's.
        The returned dict also has ``.name``, ``.columns`` and ``.dt`` (seconds).
        """
        cols = _arrays.parse_csv(self.trajectory_csv(name), self._client._np)
        dt = None
        for t in self.doc.get("trajectories") or []:
            if t.get("name") == name:
                dt = t.get("dt")
        if dt is None and "t" in cols and len(cols["t"]) >= 2:
            dt = float(cols["t"][1] - cols["t"][0])
        return Table(cols, name=name, dt=dt)

    def save_trajectory(self, name: str, path: str, columns: Optional[Sequence[str]] = None) -> str:
        """Writes a trajectory to a CSV file (all columns, or those of `columns` in that
        order, e.g. ``["t", "u", "y"]``, which ``upload_dataset_file`` takes back); returns
        the path."""
        text = self.trajectory_csv(name)
        if columns:
            import csv
            import io

            rows = list(csv.reader(io.StringIO(text)))
            header = rows[0]
            missing = [c for c in columns if c not in header]
            if missing:
                raise KeyError("trajectory %r has no column %s (it has %s)"
                               % (name, ", ".join(missing), ", ".join(header)))
            idx = [header.index(c) for c in columns]
            text = "\n".join(",".join(r[i] for i in idx) for r in rows if r) + "\n"
        with open(os.fspath(path), "w", encoding="utf-8", newline="") as f:
            f.write(text)
        return os.fspath(path)

    def plot(self, name: str, width: Optional[int] = None, height: Optional[int] = None) -> bytes:
        """A standard plot of the succeeded job as PNG bytes (``result["plots"]`` names
        them: ``tracking``, ``error``, ``identification``, ``objective``...); `width` and
        `height` in pixels draw it at another size."""
        _, _, data = self._client._t.request(
            "GET", "/api/v1/jobs/%s/plots/%s.png" % (_quote(self.id), _quote(name)),
            {"width": width, "height": height}, accept="image/png")
        return data

    def __repr__(self) -> str:
        return "Job(id=%r, type=%r, status=%r, name=%r)" % (self.id, self.type, self.status,
                                                              self.name)


class Study(Job):
    """A study (``{"type": "study", "base": {...}, "parameters": {...}}``): a sweep whose
    configurations run as child jobs. Submitted and waited for as any job; its progress is
    ``iteration`` children ended of ``total``.

    ``metrics`` has ``study_best_objective`` (in the objective metric's unit),
    ``study_configurations``, ``study_children_failed``...; ``table()`` the results per
    configuration; ``children()`` the child jobs.
    """

    def table(self) -> Dict[str, Any]:
        """The finished study's results (``GET /api/v1/jobs/{id}/study``): ``configurations``
        (each with ``parameters``, ``metrics`` {name: {mean, std, min, max, n}},
        ``objective``, ``jobs``), ``ranking`` (configuration indices, best first), ``best``
        (``configuration`` and its ``spec``)... Raises ApiError 409 until it has ended."""
        return self._client._t.json("GET", "/api/v1/jobs/%s/study" % _quote(self.id))

    def table_csv(self) -> str:
        """The same as CSV text: one row per configuration (its parameters, then each
        metric's mean, std, min and max)."""
        _, _, data = self._client._t.request("GET", "/api/v1/jobs/%s/study" % _quote(self.id),
                                             {"format": "csv"}, accept="text/csv")
        return data.decode("utf-8")

    def rows(self) -> List[Dict[str, Any]]:
        """``table_csv()`` as a list of dicts, best first (numbers as floats, "" as None)."""
        import csv
        import io

        out: List[Dict[str, Any]] = []
        for row in csv.DictReader(io.StringIO(self.table_csv())):
            out.append({k: _number(v) for k, v in row.items()})
        return sorted(out, key=lambda r: (r.get("rank") is None, r.get("rank") or 0))

    @property
    def best(self) -> Optional[Dict[str, Any]]:
        """The best configuration of the finished study: its ``parameters``, ``metrics``,
        ``objective`` and the ``spec`` to run it again, or None when none was feasible."""
        t = self.table()
        b = t.get("best")
        if not b:
            return None
        conf = next((c for c in t.get("configurations", [])
                     if c.get("index") == b.get("configuration")), {})
        return dict(conf, spec=b.get("spec"), configuration=b.get("configuration"))

    def children(self, status: Optional[str] = None, limit: int = 1000) -> List[Job]:
        """The study's child jobs (``GET /api/v1/jobs?parent=ID``), newest first."""
        return self._client.jobs(parent=self.id, status=status, limit=limit)


def _number(v: Optional[str]) -> Any:
    if v is None or v == "":
        return None
    try:
        f = float(v)
    except ValueError:
        return v
    return int(f) if f.is_integer() and "." not in v and "e" not in v.lower() else f


def make_job(client: "Client", doc: Dict[str, Any], full: bool = True) -> Job:
    """A Job, or a Study for a study's document."""
    return (Study if doc.get("type") == "study" else Job)(client, doc, full)


class Table(dict):
    """{column: values} with the trajectory's ``name``, ``columns`` and ``dt`` (s)."""

    def __init__(self, data: Dict[str, Any], name: str = "", dt: Optional[float] = None):
        super().__init__(data)
        self.name = name
        self.dt = dt

    @property
    def columns(self) -> List[str]:
        """The column names, in the server's order."""
        return list(self.keys())

    @property
    def rows(self) -> int:
        """The number of samples."""
        return len(next(iter(self.values()))) if self else 0


class Comparison:
    """Metrics of several jobs side by side (``Client.compare``).

    Attributes:
        jobs: the Job objects, in the order asked.
        metrics: the metric names (rows), in order.
        values: {metric: [value of each job, NaN where a job lacks it]}.
    """

    def __init__(self, jobs: List[Job], metrics: List[str], values: Dict[str, List[float]]):
        self.jobs = jobs
        self.metrics = metrics
        self.values = values

    def __getitem__(self, metric: str) -> List[float]:
        """One metric's values, one per job."""
        return self.values[metric]

    def to_dict(self) -> Dict[str, Dict[str, float]]:
        """{job id: {metric: value}}."""
        return {j.id: {m: self.values[m][i] for m in self.metrics}
                for i, j in enumerate(self.jobs)}

    def to_csv(self) -> str:
        """CSV text: a ``metric`` column, then one column per job (its id)."""
        lines = ["metric," + ",".join(j.id for j in self.jobs)]
        for m in self.metrics:
            lines.append(m + "," + ",".join(repr(v) if not math.isnan(v) else ""
                                            for v in self.values[m]))
        return "\n".join(lines) + "\n"

    def __str__(self) -> str:
        heads = [j.name[:24] if j.name else j.id for j in self.jobs]
        width = max([len("metric")] + [len(m) for m in self.metrics])
        cells = [[("%.6g" % v if not math.isnan(v) else "-") for v in self.values[m]]
                 for m in self.metrics]
        colw = [max([len(h)] + [len(r[i]) for r in cells]) for i, h in enumerate(heads)]
        out = ["metric".ljust(width) + "  " + "  ".join(h.rjust(w) for h, w in zip(heads, colw))]
        for m, r in zip(self.metrics, cells):
            out.append(m.ljust(width) + "  " + "  ".join(c.rjust(w) for c, w in zip(r, colw)))
        return "\n".join(out)

    def __repr__(self) -> str:
        return "Comparison(jobs=%r, metrics=%d)" % ([j.id for j in self.jobs], len(self.metrics))
