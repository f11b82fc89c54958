"""schemathesis CLI hooks (``SCHEMATHESIS_HOOKS=tests.studyapp.schemathesis_hooks``): every
request carries an admin's login the way a browser does, the session cookie and the CSRF
header, through schemathesis' auth provider (so ``ignored_auth`` can take them away again).
The login: ``CROWDNAV_ST_USER`` / ``CROWDNAV_ST_PASSWORD`` at ``CROWDNAV_ST_BASE``, once per
process before any case runs: the generated ``POST /api/auth/login`` cases fail logins from
127.0.0.1, and the throttle (429) would refuse a later login."""

from __future__ import annotations

import os
import threading
from typing import Any

import requests
import schemathesis

_LOCK = threading.Lock()
_LOGIN: dict[str, Any] = {}


def _login() -> dict[str, Any]:
    with _LOCK:
        if not _LOGIN:
            r = requests.post(f"{os.environ['CROWDNAV_ST_BASE']}/api/auth/login", timeout=30,
                              json={"username": os.environ["CROWDNAV_ST_USER"],
                                    "password": os.environ["CROWDNAV_ST_PASSWORD"]})
            r.raise_for_status()
            _LOGIN.update(cookies=r.cookies.get_dict(), csrf=r.json()["csrf_token"])
        return _LOGIN


@schemathesis.hook
def before_load_schema(context: Any, raw_schema: Any) -> None:
    _login()  # before the first generated case


@schemathesis.auth(refresh_interval=None, retry_on=[])
class AdminLogin:
    def get(self, case: Any, context: Any) -> dict[str, Any]:
        return _login()

    def set(self, case: Any, data: dict[str, Any], context: Any) -> None:
        for name, value in data["cookies"].items():
            case.cookies[name] = value
        case.headers["X-CSRF-Token"] = data["csrf"]
