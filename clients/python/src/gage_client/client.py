"""`Client`: one server, its API key, and the resource APIs on it.

    client = Client("http://127.0.0.1:8080", api_key=None)
    job = client.jobs.create({"task": "pendulum", "total_steps": 20000})
    job = job.wait()                      # a progress bar, fed by the job's event stream
    rows = job.metrics()                  # or job.metrics_frame() with pandas
    policy = job.policy()                 # policy.wasm, run locally with wasmtime
    action = policy.act(rows_obs, mode="deterministic")

Without API keys on the server (one open tenant, loopback only) `api_key` stays None;
with keys, every request carries it as a Bearer header and a tenant sees only its own
jobs, sweeps, evaluations and models (another tenant's is a 404). Every error response
raises `GageError`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from .evaluations import EvaluationsApi
from .http import Http
from .jobs import JobsApi
from .models import ModelsApi
from .sweeps import SweepsApi

if TYPE_CHECKING:
    # For type checkers only (Python 3.11 has it in typing): not a dependency.
    from typing_extensions import Self


class Client:
    """The service at `base_url`; `jobs`, `sweeps`, `evaluations` and `models` hold its routes."""

    def __init__(self, base_url: str, api_key: str | None = None, timeout: float = 30.0) -> None:
        self._http = Http(base_url, api_key=api_key, timeout=timeout)
        self.jobs = JobsApi(self._http)
        self.sweeps = SweepsApi(self._http, self.jobs)
        self.evaluations = EvaluationsApi(self._http)
        self.models = ModelsApi(self._http)

    def limits(self) -> dict[str, Any]:
        """What this server admits of one request (`GET /v1/limits`)."""
        return self._http.get_json("/v1/limits")

    def usage(self) -> dict[str, Any]:
        """The tenant's quotas in force and what it uses of each (`GET /v1/usage`)."""
        return self._http.get_json("/v1/usage")

    def tasks(self) -> list[dict[str, Any]]:
        """The task catalog: each task's observations, actions and reward terms."""
        return self._http.get_json("/v1/tasks")["tasks"]

    def close(self) -> None:
        self._http.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
