"""The client of a jointlab server's REST API (``/api/v1``)."""

from __future__ import annotations

import json
import math
import os
from typing import Any, Dict, Iterable, List, Mapping, Optional, Sequence, Union

from . import _arrays
from ._http import Transport
from .datasets import Dataset, dataset_from_array_doc
from .jobs import Comparison, Job, Study, _quote, make_job

DEFAULT_URL = "http://127.0.0.1:8080"

PathLike = Union[str, "os.PathLike[str]"]


def _read_spec(spec: Any) -> Dict[str, Any]:
    if isinstance(spec, Mapping):
        return dict(spec)
    if isinstance(spec, (str, os.PathLike)):
        text = os.fspath(spec)
        if text.lstrip().startswith("{"):
            return json.loads(text)
        with open(text, encoding="utf-8") as f:
            return json.load(f)
    raise TypeError("spec must be a dict, a JSON file's path or JSON text, not %s"
                    % type(spec).__name__)


def _json_safe(value: Any) -> Any:
    """The spec with NaN/inf as null (not JSON) and NumPy scalars/arrays as Python numbers."""
    if isinstance(value, Mapping):
        return {str(k): _json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_safe(v) for v in value]
    np = _arrays.numpy
    if np is not None:
        if isinstance(value, np.ndarray):
            return _json_safe(value.tolist())
        if isinstance(value, np.generic):
            value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


class Client:
    """A client of one jointlab server.

    Args:
        url: the server, ``http://HOST:PORT`` (default: ``$JOINTLAB_URL``, else
            ``http://127.0.0.1:8080``).
        token: the bearer token of a server started with ``serve --token-file``; every write
            (POST, DELETE) needs it, reads do not. Default: ``$JOINTLAB_TOKEN``; "" for none.
        timeout: seconds to wait for one answer (not for a job: see ``Job.wait``).
        numpy: how numbers come back: None (default) as NumPy arrays when NumPy is
            importable, else lists; False always lists; True NumPy (ImportError without it).
        retries: how many times a read (GET) is tried again after a dropped connection or a
            502/503/504 answer; writes are never repeated.

    Errors of the server are raised as :class:`jointlab.ApiError` (``status``, ``code``,
    ``message``, ``field``); no answer at all as :class:`jointlab.TransportError`.

    Example::

        c = jointlab.Client("http://127.0.0.1:8080")
        job = c.submit({"type": "simulate", "reference": {"kind": "sine", "duration": 2.5}})
        job.wait(verbose=True)
        print(job.metrics["tracking_max_error_deg"])     # degrees
    """

    def __init__(self, url: Optional[str] = None, token: Optional[str] = None,
                 timeout: float = 30.0, numpy: Optional[bool] = None, retries: int = 2) -> None:
        from . import __version__

        url = url or os.environ.get("JOINTLAB_URL") or DEFAULT_URL
        if token is None:
            token = os.environ.get("JOINTLAB_TOKEN") or None
        self._t = Transport(url, token or None, float(timeout), retries,
                            "jointlab-python/" + __version__)
        self._np = _arrays.resolve_numpy(numpy)

    @property
    def url(self) -> str:
        """The server's base URL."""
        return self._t.base

    def __repr__(self) -> str:
        return "Client(url=%r, token=%s)" % (self.url, "set" if self._t.token else "None")

    # ---- the server -----------------------------------------------------------------------

    def health(self) -> Dict[str, Any]:
        """``GET /healthz``: ``{"status": "ok", "version": ...}``."""
        return self._t.json("GET", "/healthz")

    def openapi(self) -> Dict[str, Any]:
        """The server's OpenAPI document (``GET /api/v1/openapi.json``)."""
        return self._t.json("GET", "/api/v1/openapi.json")

    def spec_defaults(self, type: Optional[str] = None) -> Dict[str, Any]:
        """The filled-in default spec of every job type (``GET /api/v1/spec-defaults``),
        or of one (`type`: simulate, identify, train_controller, experiment): what can be
        set, with its defaults (angles in degrees where a name says ``_deg``, times in s)."""
        d = self._t.json("GET", "/api/v1/spec-defaults")
        return d[type] if type is not None else d

    # ---- datasets -------------------------------------------------------------------------

    def upload_dataset(
        self,
        t: Optional[Iterable[float]] = None,
        u: Optional[Iterable[float]] = None,
        y: Optional[Iterable[float]] = None,
        *,
        dt: Optional[float] = None,
        unit: str = "rad",
        name: Optional[str] = None,
        columns: Optional[Mapping[str, Iterable[float]]] = None,
    ) -> Dataset:
        """Uploads a measured record from lists or 1-D NumPy arrays (``POST
        /api/v1/datasets``, as JSON) and returns its :class:`Dataset`.

        Args:
            t: sample times, seconds, uniformly spaced (the server checks every stamp lies
                within 1 % of the mean grid); or None with `dt`.
            u: the input (the joint's commanded position), in `unit`.
            y: the output (the measured position), in `unit`.
            dt: the sample step, seconds; required without `t`.
            unit: the unit of u, y and every other column: ``rad``, ``deg``, ``m`` or
                ``mm``. Identify figures are then in degrees (angles) or millimetres
                (lengths), as their names say (``linear_validation_rmse_mm``).
            name: a name to find it by (at most 200 characters).
            columns: more columns by name (e.g. ``{"r": reference}``), same length.

        Raises:
            ApiError: 400 ``invalid_dataset`` with ``field`` naming the column or sample
                (``y``: a length that differs; ``u[3]``: a non-finite value; ``t[7]``: a
                stamp off the grid; ``dt``: no step given).
        """
        body: Dict[str, Any] = {"unit": unit}
        if name is not None:
            body["name"] = name
        if dt is not None:
            body["dt"] = float(dt)
        for key, values in (("t", t), ("u", u), ("y", y)):
            if values is not None:
                body[key] = _arrays.to_json_list(values, key)
        for key, values in (columns or {}).items():
            if key in body or key in ("name", "unit", "dt"):
                raise ValueError("column %r is given twice (or is a reserved name)" % key)
            body[key] = _arrays.to_json_list(values, key)
        if not any(k not in ("unit", "name", "dt") for k in body):
            raise ValueError("upload_dataset needs at least one column (u, y, t or columns)")
        doc = self._t.json("POST", "/api/v1/datasets", payload=body, ok=(201,))
        return Dataset(self, doc)

    def upload_dataset_file(
        self,
        path: PathLike,
        *,
        unit: Optional[str] = None,
        name: Optional[str] = None,
        dt: Optional[float] = None,
        t: Optional[str] = None,
        u: Optional[str] = None,
        y: Optional[str] = None,
        u_unit: Optional[str] = None,
        y_unit: Optional[str] = None,
        keep: Optional[Sequence[str]] = None,
    ) -> Dataset:
        """Uploads a CSV file (header ``t,u,y``, more columns allowed; ``#`` comment lines
        are skipped) as it is, a ``.json`` file in the dataset upload form, or a MATLAB
        ``.mat`` file (MAT 4, 5 or 7.3) whose signals ``t``, ``u`` and ``y`` name, and
        returns its :class:`Dataset`.

        Args:
            path: the file.
            unit: ``rad``, ``deg``, ``m`` or ``mm`` (of every column but t); None: the
                server's default ``rad`` (a JSON file's own ``unit`` for JSON).
            name: a name; default the file's name without its extension.
            dt: the sample step, seconds, when the file has no ``t`` column (signal).
            t, u, y: a MAT file's signals by path (``"qg"``, ``"rec.act_pos_se_deg"``, a row
                of a matrix ``"rec.ref_pos_deg[2,:]"``, zero-based); :meth:`mat_variables`
                lists them. ``t`` may be left out when ``dt`` is given.
            u_unit, y_unit: a MAT signal's unit in the file when it differs from ``unit``
                (converted on import).
            keep: more MAT signals to store beside u and y, as they are (at most 16).

        Raises:
            ApiError: 400 ``invalid_dataset``; for a CSV ``e.line`` and ``e.column`` (1-based)
                say where (``line 3, column 2: "x" is not a number``); for a MAT file
                ``e.field`` is ``t``, ``u``, ``y`` or ``keep`` and the message names the path,
                its class and shape and the file's variables.
            ValueError: MAT paths given for a file that is not a ``.mat``.
        """
        p = os.fspath(path)
        with open(p, "rb") as f:
            data = f.read()
        if name is None:
            name = os.path.splitext(os.path.basename(p))[0]
        is_mat = p.lower().endswith(".mat")
        mat_query = {"t": t, "u": u, "y": y, "u_unit": u_unit, "y_unit": y_unit,
                     "keep": ",".join(keep) if keep else None}
        if not is_mat and any(v is not None for v in mat_query.values()):
            raise ValueError("t, u, y, u_unit, y_unit and keep name a MAT file's signals: "
                             "%s is not a .mat file" % p)
        query: Dict[str, Any] = {"name": name, "unit": unit, "dt": dt}
        if is_mat:
            ctype = "application/x-matlab-data"
            query.update({"format": "mat", **mat_query})
        else:
            ctype = "application/json" if p.lower().endswith(".json") else "text/csv"
        _, _, out = self._t.request("POST", "/api/v1/datasets", query, data, ctype, ok=(201,))
        return Dataset(self, json.loads(out.decode("utf-8")))

    def mat_variables(self, path: PathLike) -> List[Dict[str, Any]]:
        """The variables of a MATLAB file, to pick ``t``, ``u`` and ``y`` from
        (``POST /api/v1/datasets/mat-variables``; nothing is stored): every top-level
        variable and the fields of 1x1 structs, in the file's order, each a dict with
        ``path``, ``class`` (``"double"``, ``"struct"``, ...), ``shape`` (rows first) and
        ``numeric`` (whether a signal can be read from it).

        Raises:
            ApiError: 400 ``invalid_dataset`` when it is not a MAT file or is damaged.
        """
        with open(os.fspath(path), "rb") as f:
            data = f.read()
        _, _, out = self._t.request("POST", "/api/v1/datasets/mat-variables", None, data,
                                    "application/x-matlab-data", ok=(200,))
        return json.loads(out.decode("utf-8"))["variables"]

    def datasets(self) -> List[Dataset]:
        """Every uploaded dataset, newest first, without data (``GET /api/v1/datasets``)."""
        doc = self._t.json("GET", "/api/v1/datasets")
        return [Dataset(self, d) for d in doc.get("datasets", [])]

    def get_dataset(self, dataset_id: Union[str, Dataset], data: bool = True) -> Dataset:
        """A dataset: its metadata and (`data` true) its samples, ``dataset.data`` =
        {column: array}, ``t`` in seconds and the others in ``dataset.unit``
        (``GET /api/v1/datasets/{id}?format=json``). Raises ApiError 404 ``not_found``."""
        did = dataset_id.id if isinstance(dataset_id, Dataset) else str(dataset_id)
        path = "/api/v1/datasets/" + _quote(did)
        if not data:
            return Dataset(self, self._t.json("GET", path))
        return dataset_from_array_doc(self, self._t.json("GET", path, {"format": "json"}),
                                      self._np)

    def delete_dataset(self, dataset_id: Union[str, Dataset], cascade: bool = False,
                       dry_run: bool = False) -> Dict[str, Any]:
        """Deletes a dataset (``DELETE /api/v1/datasets/{id}``).

        Args:
            cascade: also delete the jobs that refer to it (else ApiError 409 ``conflict``
                while any does).
            dry_run: delete nothing; return what would be deleted
                (``{"dry_run": true, "would_delete": {"jobs": [...], "datasets": [...]}}``).

        Returns:
            ``{"deleted": {"jobs": [ids], "datasets": [ids]}, "freed_bytes": n}``.
        """
        did = dataset_id.id if isinstance(dataset_id, Dataset) else str(dataset_id)
        return self._t.json("DELETE", "/api/v1/datasets/" + _quote(did),
                            {"cascade": cascade or None, "dry_run": dry_run or None})

    # ---- jobs -----------------------------------------------------------------------------

    def submit(self, spec: Union[Mapping[str, Any], PathLike], *, name: Optional[str] = None) -> Job:
        """Submits a job spec (``POST /api/v1/jobs``) and returns its :class:`Job` (a
        :class:`Study` for ``{"type": "study", ...}``), queued; ``job.wait()`` follows it.

        Args:
            spec: a dict, the path of a JSON spec file (``examples/identify.json``) or JSON
                text. Types: ``simulate`` (figures ``tracking_*_deg``), ``identify``
                (``rknn_*``, ``linear_*``, ``identity_*`` in ``_deg`` or ``_mm``),
                ``train_controller`` (``controller_predicted_*``), ``experiment`` (the
                paper's three phases), ``study``. Every field has a default; see
                ``spec_defaults()``. Angles are given in degrees where the field's name
                says ``_deg``, times in seconds.
            name: sets the spec's ``name``.

        Raises:
            ApiError: 400 ``invalid_spec`` with ``field`` the JSON path (``plant.J_A``,
                ``data[1]``, ``rknn.hidden.f``); 401 ``unauthorized`` without the token.
        """
        doc = _read_spec(spec)
        if name is not None:
            doc["name"] = name
        answer = self._t.json("POST", "/api/v1/jobs", payload=_json_safe(doc), ok=(202,))
        return make_job(self, answer)

    def get_job(self, job_id: Union[str, Job]) -> Job:
        """A job by id (``GET /api/v1/jobs/{id}``). Raises ApiError 404 ``not_found``."""
        jid = job_id.id if isinstance(job_id, Job) else str(job_id)
        return make_job(self, self._t.json("GET", "/api/v1/jobs/" + _quote(jid)))

    def jobs(
        self,
        *,
        status: Optional[str] = None,
        type: Optional[str] = None,
        name: Optional[str] = None,
        parent: Optional[str] = None,
        metrics: Optional[Sequence[str]] = None,
        limit: Optional[int] = 100,
    ) -> List[Job]:
        """Jobs, newest first (``GET /api/v1/jobs``, following its cursor).

        Args:
            status: queued, running, succeeded, failed or cancelled.
            type: simulate, identify, train_controller, experiment or study.
            name: a part of the name.
            parent: a study's id (its children), or ``"none"`` (no study's children).
            metrics: metric names to include in each summary (``job.doc["metrics"]``);
                the summary always has ``key_metrics``.
            limit: at most this many jobs (None: all).

        The Jobs hold summaries: their ``metrics``, ``result``... fetch the full document
        when first read.
        """
        out: List[Job] = []
        cursor: Optional[str] = None
        while limit is None or len(out) < limit:
            page = 1000 if limit is None else max(1, min(1000, limit - len(out)))
            q = {"status": status, "type": type, "name": name, "parent": parent,
                 "metrics": ",".join(metrics) if metrics else None, "limit": page,
                 "cursor": cursor}
            doc = self._t.json("GET", "/api/v1/jobs", q)
            out.extend(make_job(self, j, full=False) for j in doc.get("jobs", []))
            cursor = doc.get("next_cursor")
            if not cursor or not doc.get("jobs"):
                break
        return out if limit is None else out[:limit]

    def cancel(self, job_id: Union[str, Job]) -> Job:
        """Cancels a queued or running job (see :meth:`Job.cancel`)."""
        jid = job_id.id if isinstance(job_id, Job) else str(job_id)
        return make_job(self, make_job(self, {"id": jid}, full=False).cancel().doc)

    def delete_job(self, job_id: Union[str, Job], cascade: bool = False,
                   dry_run: bool = False) -> Dict[str, Any]:
        """Deletes a finished job with its trajectories, models and plots
        (``DELETE /api/v1/jobs/{id}``).

        Args:
            cascade: also delete the jobs that refer to it (a train_controller job that used
                its model...); else ApiError 409 ``conflict`` while any does. A queued or
                running job is refused with 409 too: cancel it first.
            dry_run: delete nothing, return what would be deleted.

        Returns:
            ``{"deleted": {"jobs": [ids], "datasets": [ids]}, "freed_bytes": n}``.
        """
        jid = job_id.id if isinstance(job_id, Job) else str(job_id)
        return self._t.json("DELETE", "/api/v1/jobs/" + _quote(jid),
                            {"cascade": cascade or None, "dry_run": dry_run or None})

    def compare(self, job_ids: Iterable[Union[str, Job]],
                metrics: Optional[Sequence[str]] = None) -> Comparison:
        """The metrics of several jobs side by side.

        The server has no compare endpoint: this fetches each job (``GET
        /api/v1/jobs/{id}``) and builds the table here. Units are in the metric names
        (``_deg``, ``_mm``, ``_s``...); a job without a metric (another type, not succeeded)
        shows NaN.

        Args:
            job_ids: ids or Job objects.
            metrics: the metric names to show, in that order; default every metric any of
                the jobs has, in order of first appearance.

        Returns:
            a :class:`Comparison`: ``str(c)`` is a text table, ``c["tracking_rmse_deg"]``
            one row, ``c.to_dict()`` {job id: {metric: value}}, ``c.to_csv()``.
        """
        jobs = [self.get_job(j) for j in job_ids]
        per_job = [j.metrics for j in jobs]
        if metrics is None:
            names: List[str] = []
            for m in per_job:
                names.extend(k for k in m if k not in names)
        else:
            names = list(metrics)
        values = {n: [m.get(n, math.nan) for m in per_job] for n in names}
        return Comparison(jobs, names, values)

    # ---- models ---------------------------------------------------------------------------

    def get_model(self, model_id: str) -> Dict[str, Any]:
        """A model (``GET /api/v1/models/{id}``): ``id``, ``job_id``, ``kind`` (rknn,
        linear_rknn, joint, controller), ``structure``, ``scaling``, ``weights``."""
        return self._t.json("GET", "/api/v1/models/" + _quote(model_id))

    def export_model(
        self,
        model_id: str,
        format: str = "c",
        *,
        precision: Optional[str] = None,
        period: Optional[float] = None,
        prefix: Optional[str] = None,
        file: Optional[str] = None,
        path: Optional[PathLike] = None,
    ) -> bytes:
        """A controller or RKNN model as deployable files (``GET
        /api/v1/models/{id}/export``): ``format`` ``c`` (C99) or ``onnx`` (opset 17);
        `precision` ``double`` or ``float``; `period` the control period, seconds;
        `prefix` the C identifiers' prefix; `file` one file of the export. Returns the bytes
        (a tar archive when the export has several files); writes them to `path` too when
        given."""
        q = {"format": format, "precision": precision, "period": period, "prefix": prefix,
             "file": file}
        _, _, data = self._t.request("GET", "/api/v1/models/%s/export" % _quote(model_id), q,
                                     accept="*/*")
        if path is not None:
            with open(os.fspath(path), "wb") as f:
                f.write(data)
        return data


__all__ = ["Client", "Dataset", "Job", "Study", "Comparison", "DEFAULT_URL"]
