"""HTTP plumbing of the client: one request with its retries, multipart files, page-by-page listings.

Retries, and why they are safe:

* **Connection failures** (refused, reset, DNS, connect timeout, a dropped
  connection) are retried up to ``connect_retries`` times with exponential
  backoff and full jitter: the n-th wait is uniform in
  ``[0, min(backoff_max, backoff * 2**n)]``, so many clients that lost the
  same server do not come back in step.  A request whose answer is merely
  slow (read timeout) is not repeated: the service is working on it.
* **429** (rate limited) and **503** (database briefly unavailable) are
  retried up to ``retries`` times, honouring ``Retry-After`` (at most 10 s).

Repeating a request never repeats work: queries are read-only, uploads and
model definitions are content-addressed, and the job-creating POSTs carry an
``Idempotency-Key`` that stays the same across the retries of one call.
"""

from __future__ import annotations

import io
import json
import os
import random
import time
import uuid
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path
from typing import Any, BinaryIO

import httpx

from app import __version__
from app.client.errors import FictusConnectionError, FictusError

FileInput = str | os.PathLike | bytes | BinaryIO
"""A path, the file's bytes, or an open binary file."""

FilePart = tuple[str, tuple[str, BinaryIO, str]]

RETRY_STATUS = (429, 503)
# Failures before the service saw the request, or connections it dropped: safe to send again.
RETRY_TRANSPORT = (httpx.ConnectError, httpx.ConnectTimeout, httpx.PoolTimeout, httpx.ReadError, httpx.WriteError,
                   httpx.RemoteProtocolError)


def backoff_delay(attempt: int, base: float, cap: float, rng: random.Random | None = None) -> float:
    """Full-jitter exponential backoff: uniform in ``[0, min(cap, base * 2**attempt)]``.

    Examples
    --------
    >>> 0.0 <= backoff_delay(3, 0.25, 8.0) <= 2.0
    True
    """
    return (rng or random).uniform(0.0, min(cap, base * 2.0 ** attempt))


class Transport:
    """One httpx connection pool with the client's headers, retries and error mapping."""

    def __init__(self, base_url: str, api_key: str | None, timeout: float, *, retries: int = 3,
                 connect_retries: int = 4, backoff: float = 0.25, backoff_max: float = 8.0,
                 transport: httpx.BaseTransport | None = None, sleep: Callable[[float], None] = time.sleep) -> None:
        for name, v in (("retries", retries), ("connect_retries", connect_retries)):
            if v < 0:
                raise ValueError(f"{name}: must be >= 0")
        if not (backoff > 0 and backoff_max >= backoff):
            raise ValueError("backoff: must be > 0 and <= backoff_max")
        self.base_url = base_url
        self.retries, self.connect_retries = int(retries), int(connect_retries)
        self.backoff, self.backoff_max = float(backoff), float(backoff_max)
        self.sleep = sleep
        headers = {"User-Agent": f"fictus-client/{__version__}", "Accept": "application/json"}
        if api_key:
            headers["X-API-Key"] = api_key
        self.http = httpx.Client(base_url=base_url, headers=headers, timeout=timeout, transport=transport)

    def close(self) -> None:
        self.http.close()

    def request(self, method: str, path: str, *, json_body: Any = None, params: Mapping[str, Any] | None = None,
                data: Mapping[str, Any] | None = None, files: list[FilePart] | None = None,
                idempotent_job: bool = False) -> httpx.Response:
        """Send one request and return the 2xx response, raising :class:`FictusError` otherwise.

        ``idempotent_job`` adds one ``Idempotency-Key`` for every attempt of a
        job-creating POST, so a retried submission is the same job.
        """
        headers = {"Idempotency-Key": uuid.uuid4().hex} if idempotent_job else None
        busy = dropped = 0
        while True:
            for _name, (_fn, fh, _ct) in files or []:
                fh.seek(0)
            try:
                r = self.http.request(method, path, json=json_body, params=params, data=data, files=files,
                                      headers=headers)
            except RETRY_TRANSPORT as exc:
                if dropped >= self.connect_retries:
                    raise FictusConnectionError(self.base_url, exc) from None
                self.sleep(backoff_delay(dropped, self.backoff, self.backoff_max))
                dropped += 1
                continue
            except httpx.TimeoutException as exc:
                raise FictusConnectionError(self.base_url + path, exc) from None
            except httpx.TransportError as exc:
                raise FictusConnectionError(self.base_url, exc) from None
            if r.status_code in RETRY_STATUS and busy < self.retries:
                busy += 1
                try:
                    wait = float(r.headers.get("Retry-After", "1"))
                except ValueError:
                    wait = 1.0
                self.sleep(min(max(wait, 0.1), 10.0))
                continue
            if r.is_success:
                return r
            raise FictusError.from_response(r)

    def get_json(self, path: str, **params: Any) -> Any:
        return self.request("GET", path, params={k: v for k, v in params.items() if v is not None}).json()

    def pages(self, path: str, page_size: int, limit: int | None, **params: Any) -> Iterator[dict[str, Any]]:
        """The items of a paginated listing, fetched ``page_size`` at a time, at most ``limit`` of them."""
        if not 1 <= page_size <= 500:
            raise ValueError("page_size: must be between 1 and 500")
        offset: int | None = 0
        seen = 0
        while offset is not None:
            page = self.get_json(path, limit=page_size, offset=offset, **params)
            for item in page["items"]:
                if limit is not None and seen >= limit:
                    return
                seen += 1
                yield item
            offset = page.get("next_offset")

    def upload(self, path: str, files: dict[str, FileInput | None], form: Mapping[str, Any]) -> httpx.Response:
        """A multipart POST: files by field name, form values as text (dicts and lists as JSON)."""
        parts = [(name, file_part(obj, name)) for name, obj in files.items() if obj is not None]
        opened = [fh for name, (_f, fh, _c) in parts if isinstance(files[name], (str, os.PathLike))]
        try:
            data = {k: (v if isinstance(v, str) else json.dumps(v) if isinstance(v, (dict, list)) else str(v))
                    for k, v in form.items() if v is not None}
            return self.request("POST", path, data=data, files=parts)
        finally:
            for fh in opened:
                fh.close()


def file_part(obj: FileInput, default_name: str) -> tuple[str, BinaryIO, str]:
    """(file name, open binary file, content type) of a path, bytes or binary file."""
    if isinstance(obj, (bytes, bytearray)):
        return default_name, io.BytesIO(bytes(obj)), "application/octet-stream"
    if isinstance(obj, (str, os.PathLike)):
        p = Path(obj)
        if not p.is_file():
            raise ValueError(f"{default_name}: {p} is not a file")
        return p.name, p.open("rb"), "application/octet-stream"
    if hasattr(obj, "read") and hasattr(obj, "seek"):
        return Path(getattr(obj, "name", default_name)).name, obj, "application/octet-stream"
    raise ValueError(f"{default_name}: expected a path, bytes or a binary file object")


class Resources:
    """What the endpoint groups of :class:`app.client.FictusClient` share: the transport and the answer parsing."""

    _t: Transport

    def _get(self, path: str, **params: Any) -> Any:
        return self._t.get_json(path, **params)

    def _post(self, path: str, body: Mapping[str, Any], *, job: bool = False) -> httpx.Response:
        return self._t.request("POST", path, json_body=body, idempotent_job=job)

    def _iterate(self, path: str, page_size: int, limit: int | None, **params: Any) -> Iterator[dict[str, Any]]:
        return self._t.pages(path, page_size, limit, **params)

    def _upload(self, path: str, files: dict[str, FileInput | None], form: Mapping[str, Any]) -> Any:
        from app.client.results import parse

        return parse("upload", self._t.upload(path, files, form).json())

    @staticmethod
    def _bytes_or(r: httpx.Response, fmt: str, operation: str) -> Any:
        """The parsed JSON answer of ``operation``, or the file's bytes for the other formats."""
        from app.client.results import parse

        return parse(operation, r.json()) if fmt == "json" else r.content
