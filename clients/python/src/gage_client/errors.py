"""The one exception the client raises for an error response: `GageError`.

The server answers every 4xx and 5xx with an RFC 9457 problem document
(`application/problem+json`): a stable `type` such as `/problems/invalid-request`, a
`title`, the `status`, a `detail`, and for a bad spec or query `errors`, one
`{field, message}` per refused field (`exploration.sigma0`, `grid.<path>`,
`observations[0]`, ...). `GageError` carries all of them, so a caller catches one type and
reads the fields it needs. A response that is not a problem document (a proxy's error
page) becomes a `GageError` too, with the reason phrase as title and the body as detail,
so that no error response escapes as something else.
"""

from __future__ import annotations

import json
from dataclasses import dataclass

import httpx


@dataclass(frozen=True)
class FieldError:
    """One refused field: its dotted path in the request, and why."""

    field: str
    message: str


class GageError(Exception):
    """An error response from the service (any status >= 400)."""

    def __init__(
        self,
        status: int,
        title: str,
        detail: str,
        type: str = "about:blank",
        errors: list[FieldError] | None = None,
        retry_after: int | None = None,
    ) -> None:
        self.status = status
        self.title = title
        self.detail = detail
        self.type = type
        self.errors: list[FieldError] = list(errors or [])
        # Seconds the server asks a client to wait (429 and 503 set it).
        self.retry_after = retry_after
        super().__init__(str(self))

    def __str__(self) -> str:
        return f"{self.status} {self.title}: {self.detail}"

    def field(self, name: str) -> FieldError | None:
        """The error naming `name`, or None when no error names it."""
        return next((e for e in self.errors if e.field == name), None)

    @classmethod
    def from_response(cls, response: httpx.Response) -> GageError:
        """The error a response says, from its problem document when it has one."""
        retry_after = response.headers.get("retry-after")
        retry = int(retry_after) if retry_after and retry_after.isdigit() else None
        try:
            body = response.json()
        except (json.JSONDecodeError, UnicodeDecodeError):
            body = None
        if not isinstance(body, dict) or "title" not in body:
            return cls(
                status=response.status_code,
                title=response.reason_phrase or "HTTP error",
                detail=response.text,
                retry_after=retry,
            )
        errors = [
            FieldError(field=str(e.get("field", "")), message=str(e.get("message", "")))
            for e in body.get("errors") or []
            if isinstance(e, dict)
        ]
        return cls(
            status=int(body.get("status", response.status_code)),
            title=str(body["title"]),
            detail=str(body.get("detail", "")),
            type=str(body.get("type", "about:blank")),
            errors=errors,
            retry_after=retry,
        )
