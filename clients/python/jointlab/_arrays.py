"""Numbers in and out: lists always, NumPy arrays when NumPy is importable (never required)."""

from __future__ import annotations

import csv
import io
import math
from typing import Any, Dict, List, Optional, Sequence

try:  # optional
    import numpy as _numpy
except ImportError:  # pragma: no cover - depends on the machine
    _numpy = None

numpy = _numpy


def resolve_numpy(choice: Optional[bool]):
    """The numpy module to return arrays with, or None for lists.

    choice None: NumPy when importable; True: NumPy (ImportError without it); False: lists.
    """
    if choice is False:
        return None
    if choice is True and _numpy is None:
        raise ImportError("numpy=True, but NumPy is not importable; install python3-numpy "
                          "(or pip install numpy), or pass numpy=None/False")
    return _numpy


def to_json_list(values: Any, name: str) -> List[Optional[float]]:
    """A column for a JSON upload: a 1-D list of floats, non-finite values as null (the
    server then answers 400 naming the element, e.g. ``u[3]``).

    Accepts lists, tuples, ranges, 1-D NumPy arrays and any iterable of numbers.
    """
    if _numpy is not None and isinstance(values, _numpy.ndarray):
        if values.ndim != 1:
            raise ValueError("%s must be one-dimensional; it has shape %s" % (name, values.shape))
        values = values.astype(float).tolist()
    elif isinstance(values, (str, bytes)):
        raise TypeError("%s must be a sequence of numbers, not %s" % (name, type(values).__name__))
    out: List[Optional[float]] = []
    for i, v in enumerate(values):
        try:
            f = float(v)
        except (TypeError, ValueError):
            raise TypeError("%s[%d] = %r is not a number" % (name, i, v)) from None
        out.append(f if math.isfinite(f) else None)
    return out


def column(values: Sequence[Any], np: Any):
    """A column as returned to the caller: floats (NaN for the server's null), as a NumPy
    array when `np` is the numpy module, else a list."""
    floats = [math.nan if v is None else float(v) for v in values]
    return np.asarray(floats, dtype=float) if np is not None else floats


def parse_csv(text: str, np: Any) -> Dict[str, Any]:
    """A CSV with a header row into {column: values} in column order (NaN, inf, -inf as the
    server writes non-finite numbers)."""
    reader = csv.reader(io.StringIO(text))
    header: Optional[List[str]] = None
    cols: List[List[float]] = []
    for row in reader:
        if not row or (len(row) == 1 and not row[0].strip()):
            continue
        if header is None:
            header = [h.strip() for h in row]
            cols = [[] for _ in header]
            continue
        for c, v in zip(cols, row):
            v = v.strip()
            c.append(float(v) if v else math.nan)
    if header is None:
        return {}
    return {h: (np.asarray(c, dtype=float) if np is not None else c) for h, c in zip(header, cols)}
