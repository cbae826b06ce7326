"""jointlab: a Python client of the jointlab experiment server's REST API.

Standard library only; NumPy arrays are returned when NumPy is importable.

    import jointlab
    c = jointlab.Client()                        # $JOINTLAB_URL, $JOINTLAB_TOKEN
    ds = c.upload_dataset(t=t, u=u, y=y, unit="rad", name="run 1")
    job = c.submit({"type": "identify", "data": ds.as_ref()}).wait(verbose=True)
    print(job.metrics["rknn_rmse_deg"])          # degrees

Errors of the server are :class:`ApiError` (status, code, message, field); a job that
failed is :class:`JobFailed` (code, message, field) when waited for.
"""

__version__ = "0.1.0"

from .client import DEFAULT_URL, Client
from .datasets import Dataset
from .errors import (
    ApiError,
    JobCancelled,
    JobFailed,
    JointlabError,
    TransportError,
    WaitTimeout,
)
from .jobs import Comparison, Job, ProgressPrinter, Study, Table

__all__ = [
    "Client",
    "DEFAULT_URL",
    "Dataset",
    "Job",
    "Study",
    "Table",
    "Comparison",
    "ProgressPrinter",
    "JointlabError",
    "ApiError",
    "TransportError",
    "JobFailed",
    "JobCancelled",
    "WaitTimeout",
    "__version__",
]
