"""Models: a robot description (MJCF) and the files it names, stored for the tenant.

One upload is one multipart request: the part named `model` is the description, each part
named `file` a file it names (included XML, STL or OBJ meshes), every part's filename its
path relative to the description. The server loads the model to check it (a 422
`GageError` naming `model` or `file`, with the file, line and element where there is
one) and stores it under its content id, the sha256 over the files' paths and contents:
uploading the same files again returns the stored model. A job trains on a model through
a template task (`forward`, `velocity_tracking`) and `"model": {"id": ...}` in its spec.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .http import Http, Page, known_fields


@dataclass(frozen=True)
class Body:
    name: str | None
    parent: str | None
    mass: float


@dataclass(frozen=True)
class Joint:
    """A joint: `kind` free, ball, hinge or slide; `range` None when unlimited."""

    name: str | None
    body: str | None
    kind: str
    axis: list[float]
    range: list[float] | None = None


@dataclass(frozen=True)
class Actuator:
    """An actuator: `kind` motor, position or general, acting through `transmission`
    (`joint` or `tendon`) named `joint`."""

    name: str
    kind: str
    joint: str
    ctrl_range: list[float]
    gear: float
    transmission: str = "joint"


@dataclass(frozen=True)
class ModelSummary:
    """What loading the model found: its bodies, joints and actuators, degrees of freedom
    (MuJoCo's nv), total mass (kg), physics time step (s) and gravity."""

    id: str
    name: str | None
    format: str
    timestep: float
    gravity: list[float]
    total_mass: float
    dof: int
    bodies: list[Body]
    joints: list[Joint]
    actuators: list[Actuator]

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> ModelSummary:
        fields = known_fields(cls, data)
        fields["bodies"] = [Body(**known_fields(Body, b)) for b in data["bodies"]]
        fields["joints"] = [Joint(**known_fields(Joint, j)) for j in data["joints"]]
        fields["actuators"] = [Actuator(**known_fields(Actuator, a)) for a in data["actuators"]]
        return cls(**fields)


@dataclass
class Model:
    """A stored model: content id, name, the description's path, its files and size."""

    id: str
    name: str | None
    main: str
    files: list[str]
    bytes: int
    created_at: int
    summary: ModelSummary
    raw: dict[str, Any] = field(default_factory=dict, repr=False, compare=False)
    _api: ModelsApi | None = field(default=None, repr=False, compare=False)

    @classmethod
    def from_json(cls, data: dict[str, Any], api: ModelsApi | None = None) -> Model:
        fields = known_fields(cls, data)
        fields["summary"] = ModelSummary.from_json(data["summary"])
        return cls(**fields, raw=data, _api=api)

    def _models(self) -> ModelsApi:
        if self._api is None:
            raise RuntimeError("this Model was not read through a Client")
        return self._api

    def delete(self) -> None:
        """Deletes the model (a 409 `GageError` while a job trains on it)."""
        self._models().delete(self.id)

    def scene(self) -> dict[str, Any]:
        """The model's bodies as a replay draws them (z up)."""
        return self._models().scene(self.id)


class ModelsApi:
    """The routes under `/v1/models`."""

    def __init__(self, http: Http) -> None:
        self._http = http

    def _model(self, data: dict[str, Any]) -> Model:
        return Model.from_json(data, self)

    def upload(self, description: Path | str, files: Iterable[Path | str] = ()) -> Model:
        """Uploads the description file and the files it names.

        Each of `files` is a path relative to the description's directory, as the
        description names it (`meshes/leg.stl`); that relative path is the part's filename.
        Returns the model, new (201) or the one stored already for the same files (200).
        """
        description = Path(description)
        root = description.parent
        parts = [("model", (description.name, description.read_bytes(), "application/xml"))]
        for f in files:
            relative = Path(f).as_posix()
            parts.append(("file", (relative, (root / relative).read_bytes(), "application/octet-stream")))
        return self._model(self._http.request("POST", "/v1/models", files=parts).json())

    def upload_bytes(self, name: str, description: bytes, files: dict[str, bytes] | None = None) -> Model:
        """The same as `upload`, from memory: `name` is the description's filename and
        `files` maps each named file's relative path to its contents."""
        parts = [("model", (name, description, "application/xml"))]
        for relative, content in (files or {}).items():
            parts.append(("file", (relative, content, "application/octet-stream")))
        return self._model(self._http.request("POST", "/v1/models", files=parts).json())

    def get(self, model_id: str) -> Model:
        return self._model(self._http.get_json(f"/v1/models/{model_id}"))

    def list(self, page_size: int = 100) -> Iterator[Model]:
        """Every model of the tenant, newest first, across as many pages as there are."""
        return self._http.pages("/v1/models", "models", self._model, {"limit": page_size})

    def page(self, after: str | None = None, limit: int | None = None) -> Page[Model]:
        return self._http.page("/v1/models", "models", self._model, {"after": after, "limit": limit})

    def delete(self, model_id: str) -> None:
        self._http.request("DELETE", f"/v1/models/{model_id}")

    def scene(self, model_id: str) -> dict[str, Any]:
        return self._http.get_json(f"/v1/models/{model_id}/scene")
