"""HTTP transport of the client (urllib only): one request, its errors, GET retries."""

from __future__ import annotations

import http.client
import json
import socket
import time
import urllib.error
import urllib.parse
import urllib.request
from typing import Any, Dict, Iterable, Mapping, Optional, Tuple

from .errors import ApiError, TransportError

# Answers worth another try for a read: the server says so (503: the database is busy or the
# server is stopping), or a proxy in front of it does (502, 504).
_RETRY_STATUS = (502, 503, 504)


def _is_loopback(host: str) -> bool:
    host = (host or "").strip("[]").lower()
    return host in ("localhost", "::1") or host.startswith("127.")


def _query_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (list, tuple)):
        return ",".join(str(x) for x in v)
    return str(v)


class Transport:
    """Requests to one server: base URL, bearer token, timeout, retries of reads."""

    def __init__(self, url: str, token: Optional[str], timeout: float, retries: int,
                 user_agent: str) -> None:
        parsed = urllib.parse.urlsplit(url)
        if parsed.scheme not in ("http", "https") or not parsed.netloc:
            raise ValueError("url must be http://HOST:PORT or https://HOST:PORT, not %r" % url)
        self.base = url.rstrip("/")
        self.token = token or None
        self.timeout = timeout
        self.retries = max(0, int(retries))
        self.user_agent = user_agent
        handlers = []
        if _is_loopback(parsed.hostname or ""):
            # A server on this machine is never reached through an http_proxy of the
            # environment (which would answer for it, or refuse).
            handlers.append(urllib.request.ProxyHandler({}))
        self._opener = urllib.request.build_opener(*handlers)

    def url(self, path: str, query: Optional[Mapping[str, Any]] = None) -> str:
        q = {k: _query_value(v) for k, v in (query or {}).items() if v is not None}
        return self.base + path + ("?" + urllib.parse.urlencode(q) if q else "")

    def request(
        self,
        method: str,
        path: str,
        query: Optional[Mapping[str, Any]] = None,
        body: Optional[bytes] = None,
        content_type: Optional[str] = None,
        accept: str = "application/json",
        timeout: Optional[float] = None,
        ok: Iterable[int] = (200, 201, 202),
    ) -> Tuple[int, Dict[str, str], bytes]:
        """(status, headers, body) of the answer; raises ApiError for an error status and
        TransportError when nothing was answered. GET requests are tried again on 502/503/504
        and on a dropped connection (``retries`` times, 0.25 s then 0.5 s... apart)."""
        url = self.url(path, query)
        headers = {"Accept": accept, "User-Agent": self.user_agent}
        if self.token:
            headers["Authorization"] = "Bearer " + self.token
        if body is not None:
            headers["Content-Type"] = content_type or "application/json"
        attempts = 1 + (self.retries if method == "GET" else 0)
        delay = 0.25
        for attempt in range(attempts):
            last = attempt == attempts - 1
            req = urllib.request.Request(url, data=body, headers=headers, method=method)
            try:
                with self._opener.open(req, timeout=timeout or self.timeout) as resp:
                    data = resp.read()
                    status = resp.status
                    hdrs = {k.lower(): v for k, v in resp.headers.items()}
            except urllib.error.HTTPError as e:
                data = e.read() if e.fp is not None else b""
                e.close()
                if e.code in _RETRY_STATUS and not last:
                    time.sleep(delay)
                    delay *= 2
                    continue
                raise ApiError.from_response(e.code, data, method, url, str(e.reason)) from None
            except (urllib.error.URLError, http.client.HTTPException, socket.timeout,
                    ConnectionError, TimeoutError) as e:
                reason = getattr(e, "reason", None) or e
                timed_out = isinstance(reason, (socket.timeout, TimeoutError))
                if timed_out:
                    reason = "no answer within %g s (Client(timeout=...))" % (timeout or self.timeout)
                if not last and not timed_out:
                    time.sleep(delay)
                    delay *= 2
                    continue
                raise TransportError(method, url, str(reason) or type(e).__name__) from None
            if status not in ok:
                raise ApiError.from_response(status, data, method, url)
            return status, hdrs, data
        raise AssertionError("unreachable")

    def json(self, method: str, path: str, query: Optional[Mapping[str, Any]] = None,
             payload: Any = None, **kw: Any) -> Any:
        """The answer's JSON document; `payload` (when given) is sent as JSON."""
        body = None
        if payload is not None:
            # NaN and infinities are not JSON; the caller has turned them into null.
            body = json.dumps(payload, allow_nan=False, separators=(",", ":")).encode("utf-8")
        _, _, data = self.request(method, path, query, body, "application/json", **kw)
        return json.loads(data.decode("utf-8")) if data else None
