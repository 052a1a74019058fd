"""The HTTP layer: one `httpx.Client`, the API key, errors, cursor pages and server-sent events.

Everything the resource modules (jobs, sweeps, evaluations, models) send goes through
`Http.request`, which is where two rules hold for every route:

- any status >= 400 raises `GageError` (see errors.py), so no caller checks statuses;
- with an API key, every request carries `Authorization: Bearer <key>`, the event stream
  included. The key is never put in a URL.

The list routes are cursor-paged: each page has `has_more` and `next_cursor`, and the
next page is asked for with `after=<next_cursor>`. `Http.pages` follows the cursor until
`has_more` is false, so a caller iterates over every item without seeing a page.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from typing import Any, Callable, Generic, TypeVar

import httpx

from .errors import GageError

T = TypeVar("T")


@dataclass
class Page(Generic[T]):
    """One page of a list: its items, whether more follow, and the cursor of the next."""

    items: list[T]
    has_more: bool
    next_cursor: str | None


@dataclass
class ServerEvent:
    """One server-sent event: its `id` (None when it has none), `event` name and `data`."""

    id: str | None
    event: str
    data: str


class Http:
    """The connection to one server, shared by every resource API of a `Client`."""

    def __init__(self, base_url: str, api_key: str | None = None, timeout: float = 30.0) -> None:
        headers = {"User-Agent": "gage-client-python"}
        if api_key:
            headers["Authorization"] = f"Bearer {api_key}"
        # The server limits a request to 30 s; the client waits as long by default.
        self._client = httpx.Client(base_url=base_url.rstrip("/"), headers=headers, timeout=timeout)

    def close(self) -> None:
        self._client.close()

    def request(
        self,
        method: str,
        path: str,
        *,
        params: Mapping[str, Any] | None = None,
        json: Any = None,
        content: bytes | None = None,
        files: Any = None,
        headers: Mapping[str, str] | None = None,
    ) -> httpx.Response:
        """Sends one request; the response, or `GageError` for a status >= 400."""
        response = self._client.request(
            method,
            path,
            params=_drop_none(params),
            json=json,
            content=content,
            files=files,
            headers=headers,
        )
        if response.status_code >= 400:
            raise GageError.from_response(response)
        return response

    def get_json(self, path: str, params: Mapping[str, Any] | None = None) -> Any:
        return self.request("GET", path, params=params).json()

    def page(
        self,
        path: str,
        key: str,
        make: Callable[[dict[str, Any]], T],
        params: Mapping[str, Any] | None = None,
    ) -> Page[T]:
        """One page of a list route whose items sit under `key`, each made into a `T`."""
        body = self.get_json(path, params)
        return Page(
            items=[make(item) for item in body[key]],
            has_more=bool(body["has_more"]),
            next_cursor=body.get("next_cursor"),
        )

    def pages(
        self,
        path: str,
        key: str,
        make: Callable[[dict[str, Any]], T],
        params: Mapping[str, Any] | None = None,
    ) -> Iterator[T]:
        """Every item of a list route, page after page (newest first, as the server lists)."""
        query = dict(params or {})
        while True:
            page = self.page(path, key, make, query)
            yield from page.items
            if not page.has_more or not page.next_cursor:
                return
            query["after"] = page.next_cursor

    def events(
        self,
        path: str,
        last_event_id: str | None = None,
        read_timeout: float | None = None,
    ) -> Iterator[ServerEvent]:
        """The server-sent events of `path` until the server closes the stream.

        `last_event_id` resumes after that event (the `Last-Event-ID` header). A read
        that waits longer than `read_timeout` seconds raises `httpx.ReadTimeout`; the
        server sends a keep-alive comment every 15 s, so silence past that means a lost
        connection.
        """
        headers = {"Accept": "text/event-stream"}
        if last_event_id is not None:
            headers["Last-Event-ID"] = last_event_id
        timeout = httpx.Timeout(self._client.timeout.connect, read=read_timeout)
        with self._client.stream("GET", path, headers=headers, timeout=timeout) as response:
            if response.status_code >= 400:
                response.read()
                raise GageError.from_response(response)
            yield from parse_events(response.iter_lines())


def parse_events(lines: Iterator[str]) -> Iterator[ServerEvent]:
    """Server-sent events from the lines of a `text/event-stream` body (the WHATWG rules:
    `field: value` lines, a blank line ends an event, `:` lines are comments, several
    `data` lines join with newlines, an event without `event` is a `message`)."""
    event_id: str | None = None
    name = ""
    data: list[str] = []
    for line in lines:
        line = line.rstrip("\r\n")
        if not line:
            if data or name:
                yield ServerEvent(id=event_id, event=name or "message", data="\n".join(data))
            event_id, name, data = None, "", []
            continue
        if line.startswith(":"):
            continue
        field, _, value = line.partition(":")
        value = value.removeprefix(" ")
        if field == "data":
            data.append(value)
        elif field == "event":
            name = value
        elif field == "id":
            event_id = value


def _drop_none(params: Mapping[str, Any] | None) -> dict[str, Any] | None:
    """The query without its unset parameters, so that the server applies its defaults."""
    if params is None:
        return None
    return {k: v for k, v in params.items() if v is not None}


def known_fields(cls: type, data: Mapping[str, Any]) -> dict[str, Any]:
    """The entries of `data` that name a field of the dataclass `cls`.

    Responses may gain fields in later server versions; a client built against this one
    keeps working and leaves the new ones out (each resource keeps its whole response as
    `raw` for them).
    """
    names = {f for f in cls.__dataclass_fields__}
    return {k: v for k, v in data.items() if k in names}
