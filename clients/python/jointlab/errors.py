"""The exceptions of the jointlab client.

Every exception the client raises on purpose derives from :class:`JointlabError`:

- :class:`ApiError`: the server answered with an error status (4xx/5xx). It carries the HTTP
  status and the server's error document ``{"error": {"code", "message", "field"}}``
  (``line``/``column`` too for a CSV upload).
- :class:`TransportError`: no answer at all (connection refused, reset, timed out).
- :class:`JobFailed`: a job the client waited for ended ``failed``; :class:`JobCancelled`
  (a subclass) when it ended ``cancelled``. Both carry the job's ``error`` document.
- :class:`WaitTimeout`: ``Job.wait(timeout=...)`` ran out of time (the job goes on).
"""

from __future__ import annotations

from typing import Any, Dict, Optional


class JointlabError(Exception):
    """Base class of every error of the jointlab client."""


class ApiError(JointlabError):
    """An error answer of the server.

    Attributes:
        status: the HTTP status (400, 401, 404, 409, 503...).
        code: the server's stable error code (``invalid_spec``, ``invalid_dataset``,
            ``unauthorized``, ``not_found``, ``conflict``...; see the ``Error`` schema of
            ``GET /api/v1/openapi.json``), or None when the answer was not the server's JSON.
        message: the server's message, meant for people.
        field: the JSON path or query parameter the error is about (``plant.J_A``,
            ``u[3]``, ``unit``), or None.
        line, column: for a CSV upload, the 1-based line and column of the error (else None).
        method, url: the request that was answered.
        body: the error document as a dict (``{"error": {...}}``), or the raw text.
    """

    def __init__(
        self,
        status: int,
        code: Optional[str],
        message: str,
        field: Optional[str] = None,
        *,
        line: Optional[int] = None,
        column: Optional[int] = None,
        method: str = "",
        url: str = "",
        body: Any = None,
    ) -> None:
        self.status = status
        self.code = code
        self.message = message
        self.field = field
        self.line = line
        self.column = column
        self.method = method
        self.url = url
        self.body = body
        super().__init__(str(self))

    def __str__(self) -> str:
        where = " (field %s)" % self.field if self.field else ""
        code = " %s" % self.code if self.code else ""
        req = " on %s %s" % (self.method, self.url) if self.method else ""
        return "HTTP %d%s: %s%s%s" % (self.status, code, self.message, where, req)

    @classmethod
    def from_response(cls, status: int, body: bytes, method: str, url: str, reason: str = ""):
        """The error of an answer: the server's JSON error document when it is one."""
        import json

        text = body.decode("utf-8", "replace") if body else ""
        doc: Any = None
        try:
            doc = json.loads(text) if text else None
        except ValueError:
            doc = None
        if isinstance(doc, dict) and isinstance(doc.get("error"), dict):
            e: Dict[str, Any] = doc["error"]
            return cls(
                status,
                e.get("code"),
                str(e.get("message", "")),
                e.get("field"),
                line=e.get("line"),
                column=e.get("column"),
                method=method,
                url=url,
                body=doc,
            )
        message = text.strip()[:500] or reason or "no message"
        return cls(status, None, message, None, method=method, url=url, body=text)


class TransportError(JointlabError, OSError):
    """The server could not be reached or did not answer in time (nothing was answered).

    Attributes:
        method, url: the request.
        reason: what the operating system or urllib said.
    """

    def __init__(self, method: str, url: str, reason: str) -> None:
        self.method = method
        self.url = url
        self.reason = reason
        super().__init__("%s %s: %s" % (method, url, reason))

    def __str__(self) -> str:
        return "%s %s: %s" % (self.method, self.url, self.reason)


class JobFailed(JointlabError):
    """A job ended ``failed`` (or ``cancelled``, see :class:`JobCancelled`).

    Attributes:
        job: the :class:`jointlab.Job` (its last document is ``job.doc``).
        code: the job's error code (``invalid_argument``, ``worker_lost``,
            ``deadline_exceeded``, ``cancelled``, ``internal``...).
        message: the job's error message.
        field: the spec path the error is about (``data``, ``data[1]``...), or None.
    """

    def __init__(self, job: Any, code: Optional[str], message: str, field: Optional[str] = None):
        self.job = job
        self.code = code
        self.message = message
        self.field = field
        super().__init__(str(self))

    def __str__(self) -> str:
        where = " (field %s)" % self.field if self.field else ""
        status = getattr(self.job, "status", "failed")
        return "job %s %s (%s): %s%s" % (getattr(self.job, "id", "?"), status, self.code,
                                          self.message, where)


class JobCancelled(JobFailed):
    """A job ended ``cancelled`` (by a cancel request, yours or someone else's)."""


class WaitTimeout(JointlabError, TimeoutError):
    """``Job.wait(timeout=...)`` gave up; the job itself goes on (cancel it if need be).

    Attributes:
        job: the :class:`jointlab.Job` as last seen.
        timeout: the timeout, seconds.
    """

    def __init__(self, job: Any, timeout: float) -> None:
        self.job = job
        self.timeout = timeout
        super().__init__(
            "job %s is still %s after %.3g s" % (getattr(job, "id", "?"),
                                                  getattr(job, "status", "?"), timeout)
        )
