"""Python client for the GAGE training service.

`Client` holds one server; its `jobs`, `sweeps`, `evaluations` and `models` hold the
routes under `/v1/jobs`, `/v1/sweeps`, `/v1/evaluations` and `/v1/models`. Results are
dataclasses; lists follow the server's cursor pages; every error response raises
`GageError`. `Job.policy()` gives a `Policy`, the trained module run locally under
wasmtime, whose actions equal the server's `POST /v1/jobs/{id}/act` bit for bit.
"""

from .client import Client
from .errors import FieldError, GageError
from .evaluations import EpisodeResult, Evaluation, EvaluationError, EvaluationResult
from .http import Page
from .jobs import ActResult, Event, Job, JobError, Progress
from .models import Model, ModelSummary
from .policy import Policy
from .sweeps import ChildCounts, Configuration, MetricSummary, Sweep, SweepItem

__version__ = "0.1.0"

__all__ = [
    "ActResult",
    "ChildCounts",
    "Client",
    "Configuration",
    "EpisodeResult",
    "Evaluation",
    "EvaluationError",
    "EvaluationResult",
    "Event",
    "FieldError",
    "GageError",
    "Job",
    "JobError",
    "MetricSummary",
    "Model",
    "ModelSummary",
    "Page",
    "Policy",
    "Progress",
    "Sweep",
    "SweepItem",
]
