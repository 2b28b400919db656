"""The client object: settings, the transport, and every endpoint group of the API."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import httpx

from app.client.config import resolve_settings
from app.client.models import Models
from app.client.results import Page, parse
from app.client.stability import Stability
from app.client.transport import FilePart, Transport
from app.client.uploads import Uploads


class FictusClient(Uploads, Models, Stability):
    """Synchronous client of the Fictus API (httpx).

    Parameters
    ----------
    base_url : str, optional
        Service root, e.g. ``http://127.0.0.1:8000``; else ``FICTUS_URL``,
        the config file, or the embedded default.
    api_key : str, optional
        Sent as ``X-API-Key``; else ``FICTUS_API_KEY`` or the config file.
    timeout : float, optional
        Per-request timeout in seconds (default 60, or ``timeout`` in the
        config file).
    transport : httpx.BaseTransport, optional
        Custom transport, e.g. ``httpx.MockTransport`` in tests.
    retries : int
        Retries of a request answered 429 (rate limited) or 503 (database
        briefly unavailable), honouring Retry-After, at most 10 s each.
    connect_retries : int
        Retries of a request that could not reach the service or whose
        connection dropped, with exponential backoff and full jitter.
    backoff, backoff_max : float
        First and largest backoff interval in seconds (the n-th wait is
        uniform in ``[0, min(backoff_max, backoff * 2**n)]``).

    Notes
    -----
    Request bodies are built with the service's own request models
    (:mod:`app.schemas`), so a malformed query is refused locally as a
    ``ValueError`` naming the field; answers pass through
    :func:`app.client.results.parse`.  See :mod:`app.client.transport` for
    why the retries never repeat work.

    Examples
    --------
    >>> fx = FictusClient("http://127.0.0.1:8000", "fx_...")      # doctest: +SKIP
    >>> [m.id for m in fx.list_models(status="ready")]             # doctest: +SKIP
    ['md_...']
    """

    def __init__(self, base_url: str | None = None, api_key: str | None = None, *, timeout: float | None = None,
                 transport: httpx.BaseTransport | None = None, retries: int = 3, connect_retries: int = 4,
                 backoff: float = 0.25, backoff_max: float = 8.0) -> None:
        self.base_url, self.api_key, self.timeout = resolve_settings(base_url, api_key, timeout)
        self._t = Transport(self.base_url, self.api_key, self.timeout, retries=retries,
                            connect_retries=connect_retries, backoff=backoff, backoff_max=backoff_max,
                            transport=transport)
        self.retries, self.connect_retries = self._t.retries, self._t.connect_retries

    def close(self) -> None:
        """Close the underlying connection pool."""
        self._t.close()

    def __enter__(self) -> "FictusClient":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"FictusClient({self.base_url!r})"

    def request(self, method: str, path: str, *, json_body: Any = None, params: Mapping[str, Any] | None = None,
                data: Mapping[str, Any] | None = None, files: list[FilePart] | None = None) -> httpx.Response:
        """Send one request and return the 2xx response, raising :class:`FictusError` otherwise.

        Examples
        --------
        >>> fx.request("GET", "/healthz").json()["status"]          # doctest: +SKIP
        'ok'
        """
        return self._t.request(method, path, json_body=json_body, params=params, data=data, files=files)

    def page(self, path: str, *, limit: int = 50, offset: int = 0, **params: Any) -> Page:
        """One page of a listing endpoint (``/v1/structures``, ``/v1/models``, ...)."""
        d = self._get(path, limit=limit, offset=offset, **params)
        return Page(items=list(d["items"]), total=int(d["total"]), limit=int(d["limit"]), offset=int(d["offset"]),
                    next_offset=d.get("next_offset"))

    def health(self) -> dict[str, Any]:
        """``GET /healthz``: liveness and the service version."""
        return parse("health", self._get("/healthz"))

    def ready(self) -> dict[str, Any]:
        """``GET /readyz``: database and blob store checks (raises 503 as FictusError)."""
        return parse("ready", self._get("/readyz"))

    def metrics(self) -> str:
        """``GET /metrics``: the Prometheus exposition text (tenant-spanning series need the metrics token)."""
        return self._t.request("GET", "/metrics").text
