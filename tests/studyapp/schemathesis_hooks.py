"""schemathesis CLI hooks (``SCHEMATHESIS_HOOKS=tests.studyapp.schemathesis_hooks``): every
request carries an admin's login the way a browser does, the session cookie and the CSRF
header, through schemathesis' auth provider (so ``ignored_auth`` can take them away again).
The login: ``CROWDNAV_ST_USER`` / ``CROWDNAV_ST_PASSWORD`` at the schema's base URL."""

from __future__ import annotations

import os
from typing import Any

import requests
import schemathesis


@schemathesis.auth(refresh_interval=None, retry_on=[])
class AdminLogin:
    def get(self, case: Any, context: Any) -> dict[str, str]:
        base = case.operation.base_url or os.environ["CROWDNAV_ST_BASE"]
        r = requests.post(f"{base}/api/auth/login", timeout=30, json={
            "username": os.environ["CROWDNAV_ST_USER"],
            "password": os.environ["CROWDNAV_ST_PASSWORD"]})
        r.raise_for_status()
        return {"cookies": r.cookies.get_dict(), "csrf": r.json()["csrf_token"]}

    def set(self, case: Any, data: dict[str, Any], context: Any) -> None:
        for name, value in data["cookies"].items():
            case.cookies[name] = value
        case.headers["X-CSRF-Token"] = data["csrf"]
