"""Typed Python client of the Fictus HTTP API.

:class:`FictusClient` wraps every endpoint of the service: uploads of finite-
element structures, matrices, GAF tables and modal bases; model definitions
and their background builds; per-variation frequency queries (Eqs. 16, 17,
23 of Karpel & Wieseman 1994); full-order validations; flutter, root loci
and the Eq. 14 state-space matrices; parameter sweeps (synchronous or as
jobs); closed-loop frequency and time responses; and the fitted Eq. 13
rational approximation.

The package: :mod:`~app.client.client` (the :class:`FictusClient` object),
one module per endpoint group (:mod:`~app.client.uploads`,
:mod:`~app.client.models`, :mod:`~app.client.stability`),
:mod:`~app.client.transport` (requests, retries with backoff and jitter,
pagination), :mod:`~app.client.bodies` (request bodies built with the
service's request models in :mod:`app.schemas`), :mod:`~app.client.results`
(what comes back, through one :func:`~app.client.results.parse`),
:mod:`~app.client.config` and :mod:`~app.client.errors`.

Connection settings, in order of precedence:

1. the ``base_url`` / ``api_key`` arguments;
2. the ``FICTUS_URL`` / ``FICTUS_API_KEY`` environment variables;
3. a TOML configuration file, ``$FICTUS_CONFIG`` or
   ``~/.config/fictus/config.toml``, with top-level ``url``, ``api_key`` and
   optionally ``timeout``::

       url = "http://127.0.0.1:8000"
       api_key = "fx_..."

4. ``http://127.0.0.1:8000`` (the embedded default of ``./scripts/serve``).

Every error the service reports as ``application/problem+json`` is raised as
:class:`FictusError` carrying ``status``, ``title``, ``detail`` and the
``field`` the service names as the culprit.

Examples
--------
>>> from app.client import FictusClient, matched
>>> with FictusClient() as fx:                                # doctest: +SKIP
...     model = fx.wait_for_model("md_...")
...     f = fx.frequencies(model.id, {"k_theta": 16.45})
...     print(f.frequency_hz[0, :4])
...     fl = fx.flutter(model.id, {"k_theta": 16.45}, matched(1.225, V_range=(1, 110)))
...     print(fl.flutter.velocity)
"""

from app.client.client import FictusClient
from app.client.config import CONFIG_ENV, DEFAULT_CONFIG, DEFAULT_TIMEOUT, DEFAULT_URL, load_config, resolve_settings
from app.client.errors import FictusConnectionError, FictusError, InvalidRequest, JobFailed, UnexpectedResponse
from app.client.models import ProgressCallback
from app.client.bodies import matched, nonmatched
from app.client.results import (
    Crossing,
    FlutterResult,
    Frequencies,
    FrequencyResponse,
    Job,
    Model,
    Page,
    RootLocus,
    StateSpace,
    Sweep,
    TimeResponse,
    Upload,
    parse,
)
from app.client.transport import FileInput

__all__ = [
    "CONFIG_ENV", "DEFAULT_CONFIG", "DEFAULT_TIMEOUT", "DEFAULT_URL", "Crossing", "FictusClient", "FictusConnectionError",
    "FictusError", "FileInput", "InvalidRequest", "FlutterResult", "Frequencies", "FrequencyResponse", "Job", "JobFailed", "Model", "Page",
    "ProgressCallback", "RootLocus", "StateSpace", "Sweep", "TimeResponse", "UnexpectedResponse", "Upload",
    "load_config", "matched", "nonmatched", "parse", "resolve_settings",
]
