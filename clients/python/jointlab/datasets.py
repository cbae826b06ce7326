"""Datasets: measured records uploaded once and referred to by id in job specs."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Dict, List, Optional

from . import _arrays

if TYPE_CHECKING:  # pragma: no cover
    from .client import Client


class Dataset:
    """An uploaded record (``/api/v1/datasets/{id}``).

    Attributes:
        id: the dataset id; a job spec refers to it as ``{"kind": "dataset", "id": id}``.
        name: the name given at upload ("" when none).
        unit: the unit of every column but ``t``: ``rad``, ``deg``, ``m`` or ``mm``.
        dt: the sample step, seconds.
        columns: the column names (``t``, ``u``, ``y``, ...).
        rows: the number of samples.
        created_at: when it was uploaded, unix seconds.
        doc: the server's metadata document.

    ``dataset.data`` is {column: values} (NumPy arrays when NumPy is importable, else lists
    of floats), ``t`` in seconds and the others in ``unit``; it is fetched on first use
    (``client.get_dataset(id)`` fetches it at once). ``dataset["u"]`` is one column.
    """

    def __init__(self, client: "Client", doc: Dict[str, Any], data: Optional[Dict[str, Any]] = None):
        self._client = client
        self.doc = doc
        self._data = data

    id = property(lambda self: self.doc.get("id"), doc="The dataset id.")
    name = property(lambda self: self.doc.get("name", ""), doc="The dataset's name.")
    unit = property(lambda self: self.doc.get("unit"), doc="rad, deg, m or mm (of all but t).")
    dt = property(lambda self: self.doc.get("dt"), doc="The sample step, seconds.")
    columns = property(lambda self: list(self.doc.get("columns", [])), doc="Column names.")
    rows = property(lambda self: self.doc.get("rows"), doc="The number of samples.")
    created_at = property(lambda self: self.doc.get("created_at"), doc="Unix seconds.")

    @property
    def data(self) -> Dict[str, Any]:
        """{column: values}: ``t`` in seconds, the others in ``unit`` (fetched once)."""
        if self._data is None:
            self._data = self._client.get_dataset(self.id, data=True)._data
        return self._data  # type: ignore[return-value]

    def __getitem__(self, column: str):
        """One column's values (``t`` in seconds, the others in ``unit``)."""
        return self.data[column]

    def __contains__(self, column: str) -> bool:
        return column in self.columns

    def as_ref(self) -> Dict[str, str]:
        """The record for a job spec: ``{"kind": "dataset", "id": ...}`` (``data``,
        ``validation``, ``test`` of an identify job; ``reference`` of train_controller)."""
        return {"kind": "dataset", "id": self.id}

    def delete(self, cascade: bool = False, dry_run: bool = False) -> Dict[str, Any]:
        """Deletes the dataset (see :meth:`Client.delete_dataset`)."""
        return self._client.delete_dataset(self.id, cascade=cascade, dry_run=dry_run)

    def __repr__(self) -> str:
        return "Dataset(id=%r, name=%r, unit=%r, dt=%r, rows=%r, columns=%r)" % (
            self.id, self.name, self.unit, self.dt, self.rows, self.columns)


def dataset_from_array_doc(client: "Client", doc: Dict[str, Any], np: Any) -> Dataset:
    """A Dataset from the ``?format=json`` document (column-major ``data``)."""
    cols: List[str] = list(doc.get("columns", []))
    data = {c: _arrays.column(v, np) for c, v in zip(cols, doc.get("data", []))}
    meta = {k: v for k, v in doc.items() if k != "data"}
    return Dataset(client, meta, data)
