"""schemathesis CLI hooks (``SCHEMATHESIS_HOOKS=tests.studyapp.schemathesis_hooks``): every
request carries an admin's login the way a browser does, the session cookie and the CSRF
header, through schemathesis' auth provider (so ``ignored_auth`` can take them away again).

The login is opened by :mod:`tests.studyapp.schemathesis_cli` before the CLI starts (the
generated ``POST /api/auth/login`` cases fail logins from 127.0.0.1, and the throttle, 429,
would refuse a later one) and handed over as ``CROWDNAV_ST_COOKIES`` (JSON) and
``CROWDNAV_ST_CSRF``; the agent's telemetry gets the study's robot token
(``CROWDNAV_ST_ROBOT_TOKEN``) as its bearer. ``CROWDNAV_ST_ADMIN_ID`` is that admin's id: the
cases that would demote or deactivate that very account (``PATCH /api/experimenters/{id}``)
are filtered out, as logout is left out, because they end the login every later case sends
(the run would then test nothing but 401s). The same change on any other account is
generated and checked."""

from __future__ import annotations

import json
import os
from typing import Any

import schemathesis

from tests.studyapp.schemathesis_rules import ends_the_login

_TELEMETRY = "/api/robot/telemetry"


def _login() -> dict[str, Any]:
    return {"cookies": json.loads(os.environ["CROWDNAV_ST_COOKIES"]),
            "csrf": os.environ["CROWDNAV_ST_CSRF"],
            "robot": os.environ["CROWDNAV_ST_ROBOT_TOKEN"]}


@schemathesis.hook
def filter_case(context: Any, case: Any) -> bool:
    return not ends_the_login(case.method, case.path, case.path_parameters, case.body)


@schemathesis.auth(refresh_interval=None, retry_on=[])
class AdminLogin:
    def get(self, case: Any, context: Any) -> dict[str, Any]:
        return _login()

    def set(self, case: Any, data: dict[str, Any], context: Any) -> None:
        for name, value in data["cookies"].items():
            case.cookies[name] = value
        case.headers["X-CSRF-Token"] = data["csrf"]
        if case.operation.path == _TELEMETRY:
            case.headers["Authorization"] = f"Bearer {data['robot']}"
