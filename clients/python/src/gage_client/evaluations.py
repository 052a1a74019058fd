"""Evaluations: a policy module run on fresh episodes of a task by a worker, in its sandbox.

Two kinds, one resource: a job's policy (`create`, a JSON body naming the job) or a module
the caller has (`upload`, the module as the body and the parameters in the query string).
The server checks the module when it is submitted (a 422 `GageError` naming `module` or
`task` when the sandbox refuses it or it does not fit the task), so a created evaluation
fails later only for what running it shows (`sandbox`, `wall_time_limit`, ...).

Each episode runs in its own instance of the module with its sampler seeded `seed + i`;
the first `record` episodes are recorded step by step (`Evaluation.recording`).
Evaluations have no event stream: `Evaluation.wait` polls.
"""

from __future__ import annotations

import json
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from .http import Http, Page, known_fields

if TYPE_CHECKING:
    from .policy import Policy

EVALUATION_FINAL_STATUSES = frozenset({"succeeded", "failed"})


@dataclass(frozen=True)
class EpisodeResult:
    """One episode: its return, goal achievement, length, whether it ended by failure
    (not time-out), and the task's episode metrics (e.g. `gym_return`)."""

    return_: float
    goal_achievement: float
    length: int
    terminated: bool
    metrics: dict[str, float]

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> EpisodeResult:
        # `return` is a Python keyword: the field is `return_`.
        return cls(
            return_=data["return"],
            goal_achievement=data["goal_achievement"],
            length=data["length"],
            terminated=data["terminated"],
            metrics=dict(data.get("metrics") or {}),
        )


@dataclass(frozen=True)
class EvaluationResult:
    mean_return: float
    mean_goal_achievement: float
    episodes: list[EpisodeResult]


@dataclass(frozen=True)
class EvaluationError:
    """Why an evaluation failed: `sandbox`, `wall_time_limit`, `worker_lost`, ..., and a message."""

    code: str
    message: str


@dataclass
class Evaluation:
    """An evaluation as the server last reported it."""

    id: str
    status: str
    task: str
    episodes: int
    record: int
    mode: str
    seed: int
    task_params: dict[str, Any]
    source: str
    wall_seconds: int
    sha256: str
    attempt: int
    created_at: int
    recorded: bool
    goal_achievement: float | None = None
    job_id: str | None = None
    model_id: str | None = None
    started_at: int | None = None
    finished_at: int | None = None
    result: EvaluationResult | None = None
    error: EvaluationError | None = None
    raw: dict[str, Any] = field(default_factory=dict, repr=False, compare=False)
    _api: EvaluationsApi | None = field(default=None, repr=False, compare=False)

    @classmethod
    def from_json(cls, data: dict[str, Any], api: EvaluationsApi | None = None) -> Evaluation:
        fields = known_fields(cls, data)
        result = data.get("result")
        fields["result"] = (
            EvaluationResult(
                mean_return=result["mean_return"],
                mean_goal_achievement=result["mean_goal_achievement"],
                episodes=[EpisodeResult.from_json(e) for e in result["episodes"]],
            )
            if result
            else None
        )
        error = data.get("error")
        fields["error"] = EvaluationError(**known_fields(EvaluationError, error)) if error else None
        return cls(**fields, raw=data, _api=api)

    @property
    def done(self) -> bool:
        """Whether the evaluation has finished (succeeded or failed)."""
        return self.status in EVALUATION_FINAL_STATUSES

    def _evaluations(self) -> EvaluationsApi:
        if self._api is None:
            raise RuntimeError("this Evaluation was not read through a Client")
        return self._api

    def refresh(self) -> Evaluation:
        return self._evaluations().get(self.id)

    def wait(self, timeout: float | None = None, poll: float = 0.5) -> Evaluation:
        """Blocks until the evaluation has finished and returns it (a failed one too: its
        `error` says why), polling every `poll` seconds. `TimeoutError` past `timeout`."""
        return self._evaluations().wait(self.id, timeout=timeout, poll=poll)

    def recording(self) -> dict[str, Any]:
        """The recorded episodes, step by step (observation, action, reward, terms, poses)."""
        return self._evaluations().recording(self.id)

    def module(self) -> bytes:
        """The policy module the evaluation runs."""
        return self._evaluations().module(self.id)


class EvaluationsApi:
    """The routes under `/v1/evaluations`."""

    def __init__(self, http: Http) -> None:
        self._http = http

    def _evaluation(self, data: dict[str, Any]) -> Evaluation:
        return Evaluation.from_json(data, self)

    def create(
        self,
        job_id: str,
        *,
        source: str | None = None,
        task: str | None = None,
        episodes: int | None = None,
        seed: int | None = None,
        mode: str | None = None,
        goal_achievement: float | None = None,
        task_params: dict[str, Any] | None = None,
        record: int | None = None,
    ) -> Evaluation:
        """Evaluates a job's policy (`source` final, the default, or checkpoint); the
        parameters left out take the server's defaults (10 episodes, seed 0, deterministic)."""
        body = {
            "job_id": job_id,
            "source": source,
            "task": task,
            "episodes": episodes,
            "seed": seed,
            "mode": mode,
            "goal_achievement": goal_achievement,
            "task_params": task_params,
            "record": record,
        }
        body = {k: v for k, v in body.items() if v is not None}
        return self._evaluation(self._http.request("POST", "/v1/evaluations", json=body).json())

    def upload(
        self,
        module: bytes | Path | str | Policy,
        *,
        task: str | None = None,
        episodes: int | None = None,
        seed: int | None = None,
        mode: str | None = None,
        goal_achievement: float | None = None,
        task_params: dict[str, Any] | None = None,
        record: int | None = None,
    ) -> Evaluation:
        """Evaluates a module the caller has: its bytes, a file path, or a `Policy`.
        `task` defaults to the one the module's metadata names."""
        if isinstance(module, (str, Path)):
            wasm = Path(module).read_bytes()
        elif isinstance(module, (bytes, bytearray)):
            wasm = bytes(module)
        else:
            wasm = module.wasm
        params = {
            "task": task,
            "episodes": episodes,
            "seed": seed,
            "mode": mode,
            "goal_achievement": goal_achievement,
            # The query string carries task parameters as JSON text.
            "task_params": None if task_params is None else json.dumps(task_params),
            "record": record,
        }
        response = self._http.request(
            "POST",
            "/v1/evaluations",
            params=params,
            content=wasm,
            headers={"Content-Type": "application/wasm"},
        )
        return self._evaluation(response.json())

    def get(self, evaluation_id: str) -> Evaluation:
        return self._evaluation(self._http.get_json(f"/v1/evaluations/{evaluation_id}"))

    def list(self, page_size: int = 100) -> Iterator[Evaluation]:
        """Every evaluation, newest first, across as many pages as there are."""
        return self._http.pages("/v1/evaluations", "evaluations", self._evaluation, {"limit": page_size})

    def page(self, after: str | None = None, limit: int | None = None) -> Page[Evaluation]:
        return self._http.page("/v1/evaluations", "evaluations", self._evaluation, {"after": after, "limit": limit})

    def wait(self, evaluation_id: str, timeout: float | None = None, poll: float = 0.5) -> Evaluation:
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            evaluation = self.get(evaluation_id)
            if evaluation.done:
                return evaluation
            if deadline is not None and time.monotonic() >= deadline:
                raise TimeoutError(f"evaluation {evaluation_id} has not finished within the timeout")
            time.sleep(poll)

    def recording(self, evaluation_id: str) -> dict[str, Any]:
        return self._http.get_json(f"/v1/evaluations/{evaluation_id}/recording")

    def module(self, evaluation_id: str) -> bytes:
        return self._http.request("GET", f"/v1/evaluations/{evaluation_id}/module.wasm").content
