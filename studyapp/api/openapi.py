"""The OpenAPI document of the JSON API: FastAPI's, completed with what the server enforces.

- Security schemes: ``cookieAuth`` (the login cookie), ``csrfHeader`` (``X-CSRF-Token``,
  required with the cookie on POST/PUT/PATCH/DELETE) and ``robotBearer`` (the study's robot
  token, for the agent's telemetry); each operation names the ones it needs.
- Statuses: every operation lists what the shared layers can answer besides its own: 400 (a
  body that cannot be read as its content type), 401/403 (login, role, CSRF, membership), 404
  (an id in the path), 409 (writes), 413 (body over the limit), 422 (validation), 429 (login
  throttling), 502 (the robot's agent unreachable or failing, on the operations that ask it),
  503 (database busy). A 405 names in ``Allow`` the methods the document lists
  for the path (:func:`allowed_methods`), not only those of the route that matched first.
- Files: :func:`file_responses` declares the real content types of an export route's 200.
- Integer ids: ``minimum 0, maximum 2**63 - 1`` (:data:`studyapp.models.common.MAX_ID`; ids typed
  :data:`~studyapp.models.common.DbId` declare ``minimum 1``).
"""

from __future__ import annotations

import re
from typing import Any

from fastapi import FastAPI
from fastapi.openapi.utils import get_openapi
from pydantic import BaseModel

from studyapp.models.common import MAX_ID
from studyapp.models.robot import TelemetryBatchIn

_UNSAFE = {"post", "put", "patch", "delete"}
_ERROR = {"type": "object", "properties": {"detail": {}}, "required": ["detail"]}
_PUBLIC = ("/api/p/", "/api/codebook", "/api/auth/login")
_BEARER = ("/api/robot/telemetry",)
_TEXT = {
    400: "The body could not be read as the declared content type",
    401: "Not logged in (or the robot token is wrong)",
    403: "Not allowed: role, study membership or CSRF token",
    404: "Not found, or not visible to you",
    409: "Conflicts with the stored state",
    413: "Request body over the limit",
    422: "Validation error (the body names the field)",
    429: "Too many failed logins",
    502: "The robot's agent could not be reached or failed",
    503: "Database busy: retry",
}
#: operations that ask the robot's agent (its refusals come back as they are, 4xx; a failure
#: to reach it, or its 5xx, as 502)
#: operations that read their JSON body themselves (the telemetry route checks the token
#: before it reads a byte): the body FastAPI cannot see, declared from its model
_RAW_BODIES: dict[tuple[str, str], type[BaseModel]] = {
    ("post", "/api/robot/telemetry"): TelemetryBatchIn}
_AGENT = {("post", "/api/studies/{study_id}/robot/estop-reset"),
          ("post", "/api/trials/{trial_id}/runs"), ("post", "/api/runs/{run_pk}/interrupt"),
          ("post", "/api/runs/{run_pk}/{action}")}


def file_responses(*media_types: str) -> dict[int | str, dict[str, Any]]:
    """``responses=`` of a route answering a file: its 200 in each of ``media_types``."""
    binary = {"type": "string", "format": "binary"}
    return {200: {"description": "the file",
                  "content": {m: {"schema": binary} for m in media_types}}}


def _body_names_an_id(op: dict[str, Any], schemas: dict[str, Any]) -> bool:
    """Whether the JSON body has a field ``*_id`` (a row it refers to may not exist)."""
    body = op.get("requestBody", {}).get("content", {}).get("application/json", {})
    ref = str(body.get("schema", {}).get("$ref", ""))
    fields = schemas.get(ref.rsplit("/", 1)[-1], {}).get("properties", {})
    return any(name.endswith("_id") for name in fields)


def _statuses(path: str, method: str, op: dict[str, Any], schemas: dict[str, Any]) -> list[int]:
    codes = [422]
    if op.get("requestBody"):
        codes += [400]
    if not path.startswith(_PUBLIC):
        codes += [401, 403]
    if "{" in path or any(p.get("in") == "query" and p["name"].endswith("_id")
                          for p in op.get("parameters", [])) or _body_names_an_id(op, schemas):
        codes += [404]
    if method in _UNSAFE:
        codes += [409, 413, 503]
    if path == "/api/auth/login":
        codes += [401, 429]
    if (method, path) in _AGENT:
        codes += [502]
    return codes


def _declare_body(op: dict[str, Any], model: type[BaseModel], schemas: dict[str, Any]) -> None:
    """``op``'s ``requestBody``: ``model``'s JSON schema, its parts in ``components``."""
    schema = model.model_json_schema(ref_template="#/components/schemas/{model}")
    for name, part in schema.pop("$defs", {}).items():
        schemas.setdefault(name, part)
    schemas.setdefault(model.__name__, schema)
    op["requestBody"] = {"required": True, "content": {"application/json": {
        "schema": {"$ref": f"#/components/schemas/{model.__name__}"}}}}


def _bound_ints(op: dict[str, Any]) -> None:
    for param in op.get("parameters", []):
        schema = param.get("schema", {})
        for option in [schema, *schema.get("anyOf", [])]:
            if option.get("type") == "integer":
                option.setdefault("maximum", MAX_ID)
                if param.get("in") == "path":
                    option.setdefault("minimum", 0)


def _exact_int_bounds(node: object) -> None:
    """Integer bounds as integers: FastAPI's OpenAPI model holds ``minimum`` / ``maximum``
    as floats, and ``float(MAX_ID)`` is ``2**63``, one past the bound (a client generating
    ids from the document would send an id the server refuses)."""
    if isinstance(node, dict):
        if node.get("type") == "integer":
            for key in ("minimum", "maximum"):
                value = node.get(key)
                if isinstance(value, float):
                    node[key] = MAX_ID if value == float(MAX_ID) else int(value)
        for value in node.values():
            _exact_int_bounds(value)
    elif isinstance(node, list):
        for value in node:
            _exact_int_bounds(value)


def _path_regex(template: str, op: dict[str, Any]) -> re.Pattern[str]:
    """The concrete paths ``op`` serves at ``template``: a path parameter with an ``enum``
    matches only its values (``/api/runs/{run_pk}/{action}`` is not ``/api/runs/1/bag``)."""
    enums = {p["name"]: p["schema"]["enum"] for p in op.get("parameters", [])
             if p.get("in") == "path" and "enum" in p.get("schema", {})}

    def part_regex(part: str) -> str:
        if not part.startswith("{"):
            return re.escape(part)
        values = enums.get(part[1:-1])
        return "(?:" + "|".join(re.escape(str(v)) for v in values) + ")" if values else "[^/]+"

    return re.compile("".join(part_regex(p) for p in re.split(r"(\{[^}]+\})", template)))


def allowed_methods(app: FastAPI, path: str) -> list[str] | None:
    """The methods the OpenAPI document lists for ``path`` (a concrete request path), for a
    405's ``Allow`` header; ``None`` when no documented operation matches."""
    patterns: list[tuple[re.Pattern[str], str]] | None = getattr(
        app.state, "allow_patterns", None)
    if patterns is None:
        patterns = [(_path_regex(template, op), method.upper())
                    for template, item in app.openapi().get("paths", {}).items()
                    for method, op in item.items() if method in _UNSAFE | {"get"}]
        app.state.allow_patterns = patterns
    methods = sorted({method for compiled, method in patterns if compiled.fullmatch(path)})
    return methods or None


def build_openapi(app: FastAPI) -> dict[str, Any]:
    """The app's OpenAPI document (built once, then cached on ``app.openapi_schema``)."""
    if app.openapi_schema:
        return app.openapi_schema
    doc = get_openapi(title=app.title, version=app.version, summary=app.summary,
                      routes=app.routes)
    cookie = app.state.settings.session_cookie
    components = doc.setdefault("components", {})
    components["securitySchemes"] = {
        "cookieAuth": {"type": "apiKey", "in": "cookie", "name": cookie,
                       "description": "the login session (POST /api/auth/login)"},
        "csrfHeader": {"type": "apiKey", "in": "header", "name": "X-CSRF-Token",
                       "description": "the csrf_token of the login answer; writes only"},
        "robotBearer": {"type": "http", "scheme": "bearer",
                        "description": "the study's robot token (agent telemetry)"},
    }
    components.setdefault("schemas", {})["Error"] = _ERROR
    for path, item in doc.get("paths", {}).items():
        for method, op in item.items():
            if method not in _UNSAFE | {"get"}:
                continue
            if (method, path) in _RAW_BODIES:
                _declare_body(op, _RAW_BODIES[method, path], components["schemas"])
            if path.startswith(_BEARER):
                op["security"] = [{"robotBearer": []}]
            elif path.startswith(_PUBLIC):
                op["security"] = []
            elif method in _UNSAFE:
                op["security"] = [{"cookieAuth": [], "csrfHeader": []}]
            else:
                op["security"] = [{"cookieAuth": []}]
            responses = op.setdefault("responses", {})
            for code in _statuses(path, method, op, components["schemas"]):
                responses.setdefault(str(code), {
                    "description": _TEXT[code],
                    "content": {"application/json": {
                        "schema": {"$ref": "#/components/schemas/Error"}}}})
            if "422" in responses:  # FastAPI's own 422 schema lists "input": ours never does
                responses["422"]["content"] = {"application/json": {
                    "schema": {"$ref": "#/components/schemas/Error"}}}
            _bound_ints(op)
    _exact_int_bounds(doc)
    app.openapi_schema = doc
    return doc
