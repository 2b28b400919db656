"""Add the examples to every operation of the OpenAPI document.

The routers declare what they accept and answer; the examples are data beside
the schemas (:mod:`app.schemas.examples`).  :func:`install_examples` wraps
``app.openapi`` so that the generated document is post-processed once: each
operation gets named request-body examples, an example of its success
response and ``application/problem+json`` examples of its typical errors
(401, 404, 413, 422, 429, 503 ...), replacing FastAPI's default 422 entry,
which describes a body the service never sends.

Operations are keyed by ``(METHOD, path template)``; an operation without an
entry still gets generic problem examples, and :func:`missing_examples` lists it.

Examples
--------
>>> from fastapi import FastAPI
>>> app = FastAPI()
>>> @app.get("/healthz")
... def healthz() -> dict[str, str]:
...     return {"status": "ok"}
>>> install_examples(app)
>>> app.openapi()["paths"]["/healthz"]["get"]["responses"]["200"]["content"]["application/json"]["example"]["status"]
'ok'
"""

from __future__ import annotations

import copy
import json
from typing import Any

from fastapi import FastAPI

from app.api.openapi_docs import rename_schemas
from app.schemas.examples import EXAMPLE_IDS, PATH_PARAMETERS, OperationExamples, load_examples

PROBLEM = "application/problem+json"
PROBLEM_BASE = "https://fictus.dev/problems/"
EXAMPLES = load_examples()
"""Examples of every known operation, by (METHOD, path template)."""
__all__ = ["EXAMPLES", "EXAMPLE_IDS", "PATH_PARAMETERS", "add_examples", "example_path", "install_examples",
           "missing_examples", "problem_example"]

_NOT_FOUND = {
    "structure_id": ("structure_id", "structure {} not found"),
    "aero_id": ("aero_id", "aero dataset {} not found"),
    "matrix_id": ("matrix_id", "matrix {} not found"),
    "basis_id": ("modal_basis_id", "modal basis {} not found"),
    "model_id": ("model_id", "model {} not found"),
    "job_id": ("job_id", "job {} not found"),
}
"""Path parameter → (field, detail) of the service's 404."""

_TITLES = {400: ("bad-request", "Bad request"), 401: ("unauthorized", "Unauthorized"), 404: ("not-found", "Not found"),
           409: ("conflict", "Conflict"), 413: ("payload-too-large", "Payload too large"),
           415: ("unsupported-media-type", "Unsupported media type"), 422: ("invalid-input", "Invalid input"),
           429: ("rate-limited", "Too many requests"), 503: ("unavailable", "Service unavailable")}

PROBLEM_SCHEMA = {
    "title": "Problem",
    "description": "RFC 9457 problem details; `field` names the offending input, `errors` lists every one.",
    "type": "object",
    "properties": {
        "type": {"type": "string", "format": "uri"},
        "title": {"type": "string"},
        "status": {"type": "integer"},
        "detail": {"type": "string"},
        "field": {"type": ["string", "null"]},
        "errors": {"type": "array", "items": {"type": "object", "properties": {
            "field": {"type": ["string", "null"]}, "message": {"type": "string"}}}},
        "instance": {"type": "string"},
        "retry_after_seconds": {"type": "number", "description": "429: seconds until the next request is accepted."},
        "limit": {"description": "413: the limit that was exceeded."},
    },
    "required": ["type", "title", "status", "detail"],
    "additionalProperties": True,
}


def problem_example(status: int, detail: str, field_: str | None, instance: str) -> dict[str, Any]:
    """A problem+json body as the service renders it (``app.errors.FictusError.problem``).

    Examples
    --------
    >>> problem_example(404, "model md_x not found", "model_id", "/v1/models/md_x")["title"]
    'Not found'
    """
    suffix, title = _TITLES.get(status, ("about:blank", "Error"))
    body: dict[str, Any] = {"type": PROBLEM_BASE + suffix, "title": title, "status": status, "detail": detail}
    if field_ is not None:
        body["field"] = field_
        body["errors"] = [{"field": field_, "message": detail.split(": ", 1)[-1] if detail.startswith(field_ + ": ") else detail}]
    body["instance"] = instance
    return body


def example_path(path: str, method: str | None = None) -> str:
    """The path template with the example identifiers of the operation filled in.

    Examples
    --------
    >>> example_path("/v1/models/{model_id}/flutter") == f"/v1/models/{EXAMPLE_IDS['model']}/flutter"
    True
    """
    spec = EXAMPLES.get((method.upper(), path)) if method else None
    params = {**PATH_PARAMETERS, **(spec.path_params if spec else {})}
    for name, value in params.items():
        path = path.replace("{" + name + "}", value)
    return path


def unknown_id(value: str) -> str:
    """An identifier shaped like ``value`` that no tenant has (all zeros).

    Examples
    --------
    >>> unknown_id("md_8f2c")
    'md_0000'
    """
    prefix, _, rest = value.partition("_")
    return f"{prefix}_{'0' * len(rest)}"


def unknown_path(path: str, method: str | None = None) -> str:
    """:func:`example_path` with identifiers that do not exist: the path of the 404 examples."""
    out = example_path(path, method)
    spec = EXAMPLES.get((method.upper(), path)) if method else None
    for value in {**PATH_PARAMETERS, **(spec.path_params if spec else {})}.values():
        out = out.replace(value, unknown_id(value))
    return out


def _problems(method: str, path: str, op: dict[str, Any], spec: OperationExamples | None) -> dict[int, tuple[str, dict]]:
    """Status → (description, problem example) of the operation's typical errors."""
    instance = example_path(path, method)
    params = op.get("parameters", [])
    out: dict[int, tuple[str, dict]] = {}
    if op.get("security"):
        out[401] = ("Missing, invalid or revoked API key.",
                    problem_example(401, "invalid or revoked API key", "X-API-Key", instance))
    path_params = [p["name"] for p in params if p.get("in") == "path"]
    if path_params:
        name = path_params[0]
        fld, message = _NOT_FOUND.get(name, (name, name + " {} not found"))
        value = unknown_id((spec.path_params if spec else {}).get(name, PATH_PARAMETERS.get(name, "...")))
        out[404] = ("No such resource for this API key's tenant.",
                    problem_example(404, message.format(value), fld, unknown_path(path, method)))
    if params or "requestBody" in op:
        if spec is not None and spec.invalid is not None:
            fld, detail = spec.invalid
        elif "requestBody" in op:
            fld, detail = "body", "body: Field required"
        else:
            fld = params[0]["name"]
            detail = f"{fld}: Input should be a valid value"
        out[422] = ("Invalid input: `field` names it, `errors` lists every problem.",
                    problem_example(422, detail, fld, instance))
    if "requestBody" in op:
        # The default limits of app.settings.Settings.
        multipart = "multipart/form-data" in op["requestBody"].get("content", {})
        setting, limit = ("FICTUS_MAX_UPLOAD_BYTES", 2 * 1024**3) if multipart else ("FICTUS_MAX_JSON_BYTES", 16 * 1024**2)
        out[413] = (f"The request body is larger than the server accepts ({setting}).",
                    problem_example(413, f"request body of {limit + 1} bytes exceeds the limit of {limit}", None, instance))
    if op.get("security"):
        out[429] = ("This API key's rate limit is exhausted: retry after `Retry-After` seconds.",
                    {**problem_example(429, "rate limit of 200 requests/s (burst 400) exceeded; retry in 0.01 s",
                                       "X-API-Key", instance), "retry_after_seconds": 0.005})
        out[503] = ("The database is unreachable: retry after `Retry-After` seconds.",
                    problem_example(503, "the database is unavailable; retry shortly", None, instance))
    for status, (description, detail, fld) in (spec.errors if spec else {}).items():
        out[status] = (description, problem_example(status, detail, fld, instance))
    return out


def _success_status(op: dict[str, Any]) -> str | None:
    """The route's own 2xx status: FastAPI lists it before any added response."""
    return next((c for c in op.get("responses", {}) if c.startswith("2")), None)


def _apply(method: str, path: str, op: dict[str, Any], spec: OperationExamples | None) -> None:
    responses = op.setdefault("responses", {})
    ids = {**PATH_PARAMETERS, **(spec.path_params if spec else {})}
    for param in op.get("parameters", []):
        if param.get("in") == "path" and param["name"] in ids:
            param["example"] = ids[param["name"]]
    if spec is not None:
        body = op.get("requestBody", {}).get("content", {})
        if spec.request and "application/json" in body:
            body["application/json"]["examples"] = copy.deepcopy(spec.request)
        if spec.form is not None and "multipart/form-data" in body:
            media = body["multipart/form-data"]
            media["example"] = copy.deepcopy(spec.form)
            if spec.files:
                media["encoding"] = {name: {"contentType": ctype} for name, ctype in spec.files.items()}
        status = _success_status(op)
        if status is not None:
            content = responses[status].setdefault("content", {})
            for media_type in spec.drop_media:
                content.pop(media_type, None)
            for media_type, value in spec.success.items():
                content.setdefault(media_type, {})["example"] = copy.deepcopy(value)
        for code, (description, value) in spec.extra.items():
            entry = responses.setdefault(str(code), {"description": description})
            entry.setdefault("content", {}).setdefault("application/json", {})["example"] = copy.deepcopy(value)
    for code, (description, value) in _problems(method, path, op, spec).items():
        entry = responses.setdefault(str(code), {"description": description})
        if code == 422:
            # FastAPI's default entry documents a JSON body the problem handler never sends.
            entry["description"] = description
            entry["content"] = {}
        content = entry.setdefault("content", {})
        content[PROBLEM] = {"schema": {"$ref": "#/components/schemas/Problem"}, "example": value}


def _drop_unreferenced(schema: dict[str, Any], names: tuple[str, ...]) -> None:
    components = schema.get("components", {}).get("schemas", {})
    for name in names:
        if name not in components:
            continue
        others = {k: v for k, v in schema.items() if k != "components"}
        others["components"] = {"schemas": {k: v for k, v in components.items() if k != name}}
        if f"#/components/schemas/{name}" not in json.dumps(others):
            del components[name]


def add_examples(schema: dict[str, Any]) -> dict[str, Any]:
    """Add the examples to an OpenAPI document in place, and return it.

    Examples
    --------
    >>> doc = {"paths": {"/healthz": {"get": {"responses": {"200": {"content": {"application/json": {}}}}}}}}
    >>> add_examples(doc)["paths"]["/healthz"]["get"]["responses"]["200"]["content"]["application/json"]["example"]
    {'status': 'ok', 'version': '0.1.0'}
    """
    for path, item in schema.get("paths", {}).items():
        for method, op in item.items():
            if not isinstance(op, dict) or "responses" not in op:
                continue
            _apply(method.upper(), path, op, EXAMPLES.get((method.upper(), path)))
    schema.setdefault("components", {}).setdefault("schemas", {}).setdefault("Problem", copy.deepcopy(PROBLEM_SCHEMA))
    # After the 422 entries are replaced, FastAPI's validation-error schemas describe nothing.
    _drop_unreferenced(schema, ("HTTPValidationError", "ValidationError"))
    return schema


def missing_examples(schema: dict[str, Any]) -> list[str]:
    """Operations of an OpenAPI document that lack a request or a success example.

    Examples
    --------
    >>> missing_examples({"paths": {"/x": {"get": {"responses": {"200": {"content": {"application/json": {}}}}}}}})
    ['GET /x: no success-response example']
    """
    problems = []
    for path, item in schema.get("paths", {}).items():
        for method, op in item.items():
            if not isinstance(op, dict) or "responses" not in op:
                continue
            name = f"{method.upper()} {path}"
            for media_type, media in op.get("requestBody", {}).get("content", {}).items():
                if not (media.get("examples") or "example" in media):
                    problems.append(f"{name}: no {media_type} request example")
            status = _success_status(op)
            content = op["responses"].get(status, {}).get("content", {}) if status else {}
            if not any("example" in (m or {}) or (m or {}).get("examples") for m in content.values()):
                problems.append(f"{name}: no success-response example")
    return problems


def install_examples(app: FastAPI) -> None:
    """Make ``app.openapi()`` return the generated document with the examples added.

    FastAPI's generator runs once; the post-processed document is cached in
    ``app.openapi_schema`` as FastAPI itself does, so /docs and /openapi.json
    serve it without further work.

    Examples
    --------
    >>> from fastapi import FastAPI

from app.api.openapi_docs import rename_schemas
    >>> app = FastAPI()
    >>> install_examples(app)
    >>> "Problem" in app.openapi()["components"]["schemas"]
    True
    """
    original = app.openapi
    done: dict[str, Any] = {}

    def openapi() -> dict[str, Any]:
        if app.openapi_schema is None or app.openapi_schema is not done.get("schema"):
            app.openapi_schema = add_examples(rename_schemas(original()))
            done["schema"] = app.openapi_schema
        return app.openapi_schema

    app.openapi = openapi  # type: ignore[method-assign]
