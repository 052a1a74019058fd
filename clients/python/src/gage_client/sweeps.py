"""Sweeps: a base spec, a grid of values and seeds, run as one resource and summarized.

The server expands every child (configuration x seed), validates each and holds it to
its limits before storing anything, then creates the sweep and all its children in one
transaction: a `create` either returns the whole sweep or raises `GageError` (422 naming
`grid.<path>` or `base.<field>`, 429 past the tenant's cap) and creates nothing.

A sweep's status is derived from its children's, and its summary covers the children
that succeeded. Sweeps have no event stream: `Sweep.wait` polls.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from tqdm.auto import tqdm

from .http import Http, Page, known_fields
from .jobs import FINAL_STATUSES, Progress

if TYPE_CHECKING:
    from .jobs import Job, JobsApi


@dataclass(frozen=True)
class ChildCounts:
    """The sweep's children per state."""

    total: int
    queued: int
    running: int
    cancelling: int
    succeeded: int
    failed: int
    cancelled: int

    @property
    def ended(self) -> int:
        return self.succeeded + self.failed + self.cancelled


@dataclass(frozen=True)
class GridValue:
    """One grid entry's value in a configuration: the dotted path and the value there."""

    path: str
    value: Any


@dataclass(frozen=True)
class MetricSummary:
    """One metric over a configuration's finished seeds (mean, sd, bootstrap 95 % CI, and
    the Mann-Whitney U and p-value against configuration 0)."""

    metric: str
    seeds: int
    mean: float | None = None
    sd: float | None = None
    ci_low: float | None = None
    ci_high: float | None = None
    u_vs_c0: float | None = None
    p_vs_c0: float | None = None


@dataclass(frozen=True)
class StepsToSummary:
    """Env steps to reach a threshold of a metric, per configuration (median and CI)."""

    metric: str
    seeds: int
    reached: int
    threshold: float | None = None
    median: float | None = None
    ci_low: float | None = None
    ci_high: float | None = None
    u_vs_c0: float | None = None
    p_vs_c0: float | None = None


@dataclass(frozen=True)
class SweepChild:
    """One child job of a configuration: its id, seed, status and progress."""

    id: str
    seed: int
    status: str
    progress: Progress | None = None


@dataclass(frozen=True)
class Configuration:
    """One grid point: its values, its children, and the summary over those that succeeded."""

    configuration: int
    values: list[GridValue]
    finished: int
    metrics: list[MetricSummary]
    steps_to: list[StepsToSummary]
    jobs: list[SweepChild]
    success_fraction: float | None = None
    policy_success_fraction: float | None = None

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> Configuration:
        fields = known_fields(cls, data)
        fields["values"] = [GridValue(path=v["path"], value=v.get("value")) for v in data["values"]]
        fields["metrics"] = [MetricSummary(**known_fields(MetricSummary, m)) for m in data["metrics"]]
        fields["steps_to"] = [StepsToSummary(**known_fields(StepsToSummary, s)) for s in data["steps_to"]]
        fields["jobs"] = [
            SweepChild(id=j["id"], seed=j["seed"], status=j["status"], progress=Progress.from_json(j.get("progress")))
            for j in data["jobs"]
        ]
        return cls(**fields)

    def metric(self, name: str) -> MetricSummary | None:
        """The summary of metric `name`, or None when the configuration has none."""
        return next((m for m in self.metrics if m.metric == name), None)


@dataclass
class SweepItem:
    """A sweep as the list shows it: no configurations (`get` reads the whole sweep)."""

    id: str
    name: str
    status: str
    created_at: int
    children: ChildCounts
    _api: SweepsApi | None = field(default=None, repr=False, compare=False)

    def get(self) -> Sweep:
        if self._api is None:
            raise RuntimeError("this SweepItem was not read through a Client")
        return self._api.get(self.id)


@dataclass
class Sweep:
    """A sweep as `GET /v1/sweeps/{id}` reports it."""

    id: str
    name: str
    status: str
    created_at: int
    children: ChildCounts
    definitions: str
    configurations: list[Configuration]
    spec: dict[str, Any]
    raw: dict[str, Any] = field(default_factory=dict, repr=False, compare=False)
    _api: SweepsApi | None = field(default=None, repr=False, compare=False)

    @classmethod
    def from_json(cls, data: dict[str, Any], api: SweepsApi | None = None) -> Sweep:
        fields = known_fields(cls, data)
        fields["children"] = ChildCounts(**known_fields(ChildCounts, data["children"]))
        fields["configurations"] = [Configuration.from_json(c) for c in data["configurations"]]
        return cls(**fields, raw=data, _api=api)

    @property
    def done(self) -> bool:
        """Whether every child has ended."""
        return self.status in FINAL_STATUSES

    def _sweeps(self) -> SweepsApi:
        if self._api is None:
            raise RuntimeError("this Sweep was not read through a Client")
        return self._api

    def refresh(self) -> Sweep:
        return self._sweeps().get(self.id)

    def cancel(self) -> Sweep:
        """Cancels every child not yet ended (a 409 `GageError` once all have)."""
        return self._sweeps().cancel(self.id)

    def wait(self, timeout: float | None = None, progress: bool = True, poll: float = 1.0) -> Sweep:
        """Blocks until every child has ended and returns the sweep then, polling every
        `poll` seconds; a tqdm bar counts ended children. `TimeoutError` past `timeout`."""
        return self._sweeps().wait(self.id, timeout=timeout, progress=progress, poll=poll)

    def summary_csv(self) -> str:
        """The summary as CSV, one row per configuration and metric (as `gage sweep` writes)."""
        return self._sweeps().summary_csv(self.id)

    def curves_svg(self, metric: str = "goal_achievement") -> str:
        return self._sweeps().curves_svg(self.id, metric)

    def jobs(self) -> list[Job]:
        """Every child job, read now, configuration by configuration."""
        jobs = self._sweeps().jobs_api
        return [jobs.get(child.id) for c in self.configurations for child in c.jobs]


class SweepsApi:
    """The routes under `/v1/sweeps`."""

    def __init__(self, http: Http, jobs_api: JobsApi) -> None:
        self._http = http
        self.jobs_api = jobs_api

    def _sweep(self, data: dict[str, Any]) -> Sweep:
        return Sweep.from_json(data, self)

    def _item(self, data: dict[str, Any]) -> SweepItem:
        counts = ChildCounts(**known_fields(ChildCounts, data["children"]))
        return SweepItem(
            id=data["id"],
            name=data["name"],
            status=data["status"],
            created_at=data["created_at"],
            children=counts,
            _api=self,
        )

    def create(self, spec: dict[str, Any], idempotency_key: str | None = None) -> Sweep:
        """Submits a sweep file (`name`, `base`, `grid`, `seeds`, ...; every field in docs/spec.md)."""
        headers = {"Idempotency-Key": idempotency_key} if idempotency_key else None
        return self._sweep(self._http.request("POST", "/v1/sweeps", json=spec, headers=headers).json())

    def get(self, sweep_id: str) -> Sweep:
        return self._sweep(self._http.get_json(f"/v1/sweeps/{sweep_id}"))

    def list(self, page_size: int = 100) -> Iterator[SweepItem]:
        """Every sweep, newest first, across as many pages as there are."""
        return self._http.pages("/v1/sweeps", "sweeps", self._item, {"limit": page_size})

    def page(self, after: str | None = None, limit: int | None = None) -> Page[SweepItem]:
        return self._http.page("/v1/sweeps", "sweeps", self._item, {"after": after, "limit": limit})

    def cancel(self, sweep_id: str) -> Sweep:
        return self._sweep(self._http.request("POST", f"/v1/sweeps/{sweep_id}/cancel").json())

    def wait(self, sweep_id: str, timeout: float | None = None, progress: bool = True, poll: float = 1.0) -> Sweep:
        deadline = None if timeout is None else time.monotonic() + timeout
        sweep = self.get(sweep_id)
        bar = tqdm(total=sweep.children.total, unit="job", desc=f"sweep {sweep_id[:8]}", disable=not progress)
        try:
            while True:
                bar.set_description(f"sweep {sweep_id[:8]} {sweep.status}", refresh=False)
                bar.update(sweep.children.ended - bar.n)
                if sweep.done:
                    return sweep
                if deadline is not None and time.monotonic() >= deadline:
                    raise TimeoutError(f"sweep {sweep_id} has not finished within the timeout")
                time.sleep(poll)
                sweep = self.get(sweep_id)
        finally:
            bar.close()

    def summary_csv(self, sweep_id: str) -> str:
        return self._http.request("GET", f"/v1/sweeps/{sweep_id}/summary.csv").text

    def curves_svg(self, sweep_id: str, metric: str = "goal_achievement") -> str:
        return self._http.request("GET", f"/v1/sweeps/{sweep_id}/curves.svg", params={"metric": metric}).text
