"""Jobs: submit a training spec, follow it to the end, read its metrics, get its policy.

A `Job` is a snapshot of `GET /v1/jobs/{id}` at the time it was read; its methods ask the
server again (`refresh`, `wait`, `metrics`, ...) and never change the snapshot in place,
so a `Job` a caller holds says what the server said when it was read.

`wait` follows the job's event stream (`GET /v1/jobs/{id}/events/stream`): each state
change (`queued`, `running`, `requeued`, `resumed`, `succeeded`, ...) carries its event
number as the SSE id, `progress` events carry the job's progress, and a final `done`
ends the stream. A stream cut short (a server restart, a lost connection) is resumed
with `Last-Event-ID`, so no state change is missed or seen twice.
"""

from __future__ import annotations

import builtins
import json
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import httpx
from tqdm.auto import tqdm

from .http import Http, Page, known_fields
from .policy import Policy, f32_from_decimal, to_f32

if TYPE_CHECKING:
    import pandas

FINAL_STATUSES = frozenset({"succeeded", "failed", "cancelled"})

# The longest silence on the event stream before it is taken as lost and resumed. The
# server sends a keep-alive comment every 15 s.
STREAM_SILENCE_SECONDS = 30.0
# Connections in a row that may end or fail without an event while `wait` resumes a
# stream (a restarting server is back within a few), one second apart.
STREAM_RETRIES = 10


@dataclass(frozen=True)
class Progress:
    """Training progress: env steps done of total, the latest logged values, and the ETA."""

    env_steps: int = 0
    total_steps: int = 0
    episode_return: float | None = None
    goal_achievement: float | None = None
    g: float | None = None
    sigma: float | None = None
    steps_per_second: float | None = None
    eta_seconds: float | None = None

    @classmethod
    def from_json(cls, data: dict[str, Any] | None) -> Progress | None:
        return None if data is None else cls(**known_fields(cls, data))


@dataclass(frozen=True)
class JobError:
    """Why a job failed: a stable `code` (`lease_expired`, `resource_limit`, ...) and a message."""

    code: str
    message: str


@dataclass(frozen=True)
class Event:
    """One stored event of a job: its number, time (Unix ms), kind and detail."""

    seq: int
    at: int
    kind: str
    detail: dict[str, Any]


@dataclass(frozen=True)
class ActResult:
    """Actions the server's sandbox computed (`POST /v1/jobs/{id}/act`), and the module's sha256."""

    actions: list[list[float]]
    sha256: str


@dataclass
class Job:
    """A training job as the server last reported it."""

    id: str
    status: str
    task: str
    attempt: int
    max_attempts: int
    stalled_attempts: int
    created_at: int
    spec: dict[str, Any]
    started_at: int | None = None
    finished_at: int | None = None
    sweep_id: str | None = None
    configuration: int | None = None
    progress: Progress | None = None
    error: JobError | None = None
    raw: dict[str, Any] = field(default_factory=dict, repr=False, compare=False)
    _api: JobsApi | None = field(default=None, repr=False, compare=False)

    @classmethod
    def from_json(cls, data: dict[str, Any], api: JobsApi | None = None) -> Job:
        fields = known_fields(cls, data)
        fields["progress"] = Progress.from_json(data.get("progress"))
        error = data.get("error")
        fields["error"] = JobError(**known_fields(JobError, error)) if error else None
        return cls(**fields, raw=data, _api=api)

    @property
    def done(self) -> bool:
        """Whether the job has finished (succeeded, failed or cancelled)."""
        return self.status in FINAL_STATUSES

    def _jobs(self) -> JobsApi:
        if self._api is None:
            raise RuntimeError("this Job was not read through a Client")
        return self._api

    def refresh(self) -> Job:
        """The job as the server has it now."""
        return self._jobs().get(self.id)

    def cancel(self) -> Job:
        """Asks the server to cancel the job (a 409 `GageError` once it has finished)."""
        return self._jobs().cancel(self.id)

    def wait(self, timeout: float | None = None, progress: bool = True) -> Job:
        """Blocks until the job has finished and returns it, as the server has it then.

        A failed or cancelled job is returned too: its `status` and `error` say so.
        With `progress`, a tqdm bar shows env steps against the spec's total, with the
        latest return, goal achievement and g, fed by the event stream. Raises
        `TimeoutError` when the job has not finished within `timeout` seconds.
        """
        return self._jobs().wait(self.id, timeout=timeout, progress=progress, total=self.spec.get("total_steps"))

    def events(self) -> list[Event]:
        """Every stored event of the job (state changes, retries and errors), oldest first."""
        return self._jobs().events(self.id)

    def metrics(self, as_frame: bool = False) -> Any:
        """Every metric row, oldest first: a list of dicts (column name to value, None
        where a value was not finite), or a pandas DataFrame with `as_frame`."""
        rows = self._jobs().metrics(self.id)
        return metrics_frame(rows) if as_frame else rows

    def metrics_frame(self) -> pandas.DataFrame:
        """Every metric row as a pandas DataFrame (ImportError, saying how to install
        pandas, when it is missing)."""
        return metrics_frame(self._jobs().metrics(self.id))

    def policy(self, source: str = "final") -> Policy:
        """The trained policy module, downloaded, ready to run locally (see policy.py).

        `final` is the policy stored when the job succeeded (a 409 `GageError` before);
        `checkpoint` compiles the latest checkpoint now, for a running job.
        """
        return self._jobs().policy(self.id, source=source)

    def policy_info(self, source: str = "final") -> dict[str, Any]:
        """The policy's sha256, size, metadata, and the worker's evaluation of it."""
        return self._jobs().policy_info(self.id, source=source)

    def act(
        self,
        observations: Sequence[Sequence[float]],
        mode: str = "deterministic",
        seed: int = 0,
        goal_achievement: float | None = None,
    ) -> ActResult:
        """Actions for a batch of raw observations, computed on the server.

        The server runs a fresh instance of the final module: it seeds it with `seed`,
        moves its floor to `goal_achievement` when given, and acts on the rows in order.
        `Policy.act_batch` does exactly that locally, with the same bits.
        """
        return self._jobs().act(self.id, observations, mode=mode, seed=seed, goal_achievement=goal_achievement)

    def curves_svg(self) -> str:
        """The job's learning curves as an SVG document."""
        return self._jobs().curves_svg(self.id)


class JobsApi:
    """The routes under `/v1/jobs`."""

    def __init__(self, http: Http) -> None:
        self._http = http

    def _job(self, data: dict[str, Any]) -> Job:
        return Job.from_json(data, self)

    def create(self, spec: dict[str, Any], idempotency_key: str | None = None) -> Job:
        """Submits a job spec (every field in docs/spec.md) and returns the queued job.

        A spec the server refuses raises `GageError` (422) with one field error per bad
        field; the same `idempotency_key` and spec return the job first created.
        """
        headers = {"Idempotency-Key": idempotency_key} if idempotency_key else None
        return self._job(self._http.request("POST", "/v1/jobs", json=spec, headers=headers).json())

    def defaults(self, task: str, algorithm: str = "ppo", model: str | None = None) -> dict[str, Any]:
        """The spec a new job of `task` (a template over `model`, given its id) trained by
        `algorithm` starts from: every field at its default, `total_steps` a placeholder.
        Edit it and pass it to `create`."""
        params = {"task": task, "algorithm": algorithm}
        if model is not None:
            params["model"] = model
        return self._http.get_json("/v1/jobs/defaults", params=params)

    def get(self, job_id: str) -> Job:
        return self._job(self._http.get_json(f"/v1/jobs/{job_id}"))

    def list(
        self,
        status: str | None = None,
        task: str | None = None,
        page_size: int = 100,
    ) -> Iterator[Job]:
        """Every job (of this tenant), newest first, across as many pages as there are."""
        params = {"status": status, "task": task, "limit": page_size}
        return self._http.pages("/v1/jobs", "jobs", self._job, params)

    def page(
        self,
        after: str | None = None,
        limit: int | None = None,
        status: str | None = None,
        task: str | None = None,
    ) -> Page[Job]:
        """One page of jobs; `after` is the previous page's `next_cursor`."""
        params = {"after": after, "limit": limit, "status": status, "task": task}
        return self._http.page("/v1/jobs", "jobs", self._job, params)

    def cancel(self, job_id: str) -> Job:
        return self._job(self._http.request("POST", f"/v1/jobs/{job_id}/cancel").json())

    def events(self, job_id: str) -> builtins.list[Event]:
        """Every stored event of the job, oldest first, over as many pages as there are."""
        out: list[Event] = []
        after = 0
        while True:
            body = self._http.get_json(f"/v1/jobs/{job_id}/events", {"after": after, "limit": 1000})
            batch = [Event(**known_fields(Event, e)) for e in body["events"]]
            out.extend(batch)
            if len(batch) < 1000:
                return out
            after = batch[-1].seq

    def metrics(self, job_id: str) -> builtins.list[dict[str, float | None]]:
        """Every metric row of the job, oldest first. Rows are paged by env step
        (`after_step`): each page starts after the last row's `env_steps`."""
        limit = 10_000
        rows: list[dict[str, float | None]] = []
        after_step = -1
        while True:
            body = self._http.get_json(f"/v1/jobs/{job_id}/metrics", {"after_step": after_step, "limit": limit})
            batch = body["metrics"]
            rows.extend(batch)
            if len(batch) < limit:
                return rows
            after_step = int(batch[-1]["env_steps"])

    def wait(
        self,
        job_id: str,
        timeout: float | None = None,
        progress: bool = True,
        total: int | None = None,
    ) -> Job:
        """See `Job.wait`."""
        deadline = None if timeout is None else time.monotonic() + timeout
        path = f"/v1/jobs/{job_id}/events/stream"
        last_id: str | None = None
        failures = 0
        bar = tqdm(total=total, unit="step", unit_scale=True, desc=f"job {job_id[:8]}", disable=not progress)
        try:
            while True:
                silence = STREAM_SILENCE_SECONDS
                if deadline is not None:
                    silence = min(silence, max(deadline - time.monotonic(), 0.1))
                heard = False
                lost: httpx.TransportError | None = None
                try:
                    for event in self._http.events(path, last_event_id=last_id, read_timeout=silence):
                        heard = True
                        if event.id is not None:
                            last_id = event.id
                        if event.event == "progress":
                            _show_progress(bar, json.loads(event.data))
                        elif event.event == "done":
                            job = self.get(job_id)
                            bar.set_description(f"job {job_id[:8]} {job.status}")
                            if job.progress is not None:
                                _show_progress(bar, _progress_dict(job.progress))
                            return job
                        else:
                            bar.set_description(f"job {job_id[:8]} {event.event}")
                        _check_deadline(deadline, job_id)
                except httpx.TransportError as e:
                    # Silence past the keep-alives, a cut connection, or a server that is
                    # restarting: resumed below after the last event seen.
                    lost = e
                _check_deadline(deadline, job_id)
                # A stream that ended before `done` is resumed at once if it said
                # anything; one that said nothing again after a pause, a few times.
                failures = 0 if heard else failures + 1
                if failures > STREAM_RETRIES:
                    if lost is not None:
                        raise lost
                    raise ConnectionError(f"the event stream of job {job_id} ended {failures} times without an event")
                if failures:
                    time.sleep(1.0)
        finally:
            bar.close()

    def policy(self, job_id: str, source: str = "final") -> Policy:
        response = self._http.request("GET", f"/v1/jobs/{job_id}/policy.wasm", params={"source": source})
        policy = Policy(response.content)
        etag = response.headers.get("etag", "").strip('"')
        if etag and etag != policy.sha256:
            raise ValueError(f"the module downloaded has sha256 {policy.sha256}, the server's ETag says {etag}")
        return policy

    def policy_info(self, job_id: str, source: str = "final") -> dict[str, Any]:
        return self._http.get_json(f"/v1/jobs/{job_id}/policy", {"source": source})

    def act(
        self,
        job_id: str,
        observations: Sequence[Sequence[float]],
        mode: str = "deterministic",
        seed: int = 0,
        goal_achievement: float | None = None,
    ) -> ActResult:
        # Rounded to f32 here, as `Policy` rounds them, so that the server reads exactly
        # these f32s (see policy.py on why its own rounding of a decimal may differ).
        body: dict[str, Any] = {
            "observations": [[to_f32(x) for x in row] for row in observations],
            "mode": mode,
            "seed": seed,
        }
        if goal_achievement is not None:
            body["goal_achievement"] = to_f32(goal_achievement)
        response = self._http.request("POST", f"/v1/jobs/{job_id}/act", json=body)
        reply = response.json(parse_float=f32_from_decimal)
        actions = [[float(a) for a in row] for row in reply["actions"]]
        return ActResult(actions=actions, sha256=reply["sha256"])

    def curves_svg(self, job_id: str) -> str:
        return self._http.request("GET", f"/v1/jobs/{job_id}/curves.svg").text


def _check_deadline(deadline: float | None, job_id: str) -> None:
    if deadline is not None and time.monotonic() >= deadline:
        raise TimeoutError(f"job {job_id} has not finished within the timeout")


def _progress_dict(p: Progress) -> dict[str, Any]:
    return {k: getattr(p, k) for k in Progress.__dataclass_fields__}


def _show_progress(bar: Any, p: dict[str, Any]) -> None:
    """Moves the bar to the job's env steps and shows its latest values."""
    steps = p.get("env_steps") or 0
    # PPO counts whole rollouts, so a job may end a little past its total_steps.
    total = max(p.get("total_steps") or 0, steps)
    if total and bar.total != total:
        bar.total = total
    if steps > bar.n:
        bar.update(steps - bar.n)
    shown = {k: p.get(k) for k in ("episode_return", "goal_achievement", "g")}
    bar.set_postfix({k: f"{v:.3g}" for k, v in shown.items() if v is not None}, refresh=True)


def metrics_frame(rows: list[dict[str, float | None]]) -> pandas.DataFrame:
    """Metric rows as a DataFrame, one column per metric (NaN where a row has none)."""
    try:
        import pandas
    except ImportError as e:
        raise ImportError(
            "metrics as a DataFrame need pandas: pip install 'gage-client[pandas]' "
            "(or pass as_frame=False for a list of dicts)"
        ) from e
    return pandas.DataFrame.from_records(rows)
