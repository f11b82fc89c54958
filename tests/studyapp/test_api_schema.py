"""The API keeps its word: schemathesis against a real uvicorn on 127.0.0.1.

Every operation of the served OpenAPI document gets a bounded, seeded set of generated
requests, sent with an admin's login cookie and CSRF header (a study with a session and
participants exists, so ids can hit real rows). Each response must not be a 5xx and must
conform to the document: a declared status, content type, headers and body schema. Logout and
revoking a login are left out (they would end the login the other cases use). The cases and
failures are printed.
"""

from __future__ import annotations

import time

import hypothesis
import requests
import schemathesis
from hypothesis import HealthCheck, given
from schemathesis.checks import not_a_server_error
from schemathesis.core.failures import FailureGroup
from schemathesis.specs.openapi.checks import (
    content_type_conformance,
    response_headers_conformance,
    response_schema_conformance,
    status_code_conformance,
)

from studyapp.core.security import CSRF_HEADER
from studyapp.models import Experimenter
from tests.factories import PASSWORD, Seeded

CHECKS = [not_a_server_error, status_code_conformance, content_type_conformance,
          response_headers_conformance, response_schema_conformance]
EXAMPLES_PER_OPERATION = 25
SEED = 20261215
# logout / revoke end the test's own login; starting a matching-simulation job launches a real
# worker process that simulates for minutes (its routes are tested in test_simjobs*.py)
SKIPPED = {("POST", "/api/auth/logout"), ("POST", "/api/auth/sessions/{login_id}/revoke"),
           ("POST", "/api/studies/{study_id}/simjobs")}


def _login(base: str, admin: Experimenter) -> requests.Session:
    http = requests.Session()
    r = http.post(f"{base}/api/auth/login", json={"username": admin.username,
                                                  "password": PASSWORD}, timeout=10)
    assert r.status_code == 200, r.text
    http.headers[CSRF_HEADER] = r.json()["csrf_token"]
    return http


def _check_operation(op: schemathesis.APIOperation, base: str,
                     http: requests.Session) -> tuple[int, list[str]]:
    """Run the seeded examples of ``op``; returns (cases sent, failed checks)."""
    cases = 0
    failures: list[str] = []

    @hypothesis.seed(SEED)
    @hypothesis.settings(max_examples=EXAMPLES_PER_OPERATION, deadline=None, database=None,
                         suppress_health_check=list(HealthCheck),
                         phases=[hypothesis.Phase.explicit, hypothesis.Phase.generate])
    @given(case=op.as_strategy())
    def run(case: schemathesis.Case) -> None:
        nonlocal cases
        cases += 1
        # the login's cookie and CSRF header win over generated values of the schemes
        response = case.call(base_url=base, session=http, timeout=10,
                             headers=dict(http.headers), cookies=http.cookies.get_dict())
        try:
            case.validate_response(response, checks=CHECKS)
        except FailureGroup as group:  # every failed check of this response
            failures.extend(f"{op.method.upper()} {op.path}: {response.status_code} "
                            f"{failure.title}" for failure in group.exceptions)

    run()
    return cases, failures


def test_every_operation_conforms_to_the_schema(live_server: str, seeded: Seeded,
                                                admin: Experimenter) -> None:
    schema = schemathesis.openapi.from_url(f"{live_server}/openapi.json")
    http = _login(live_server, admin)
    tested = [op for op in (r.ok() for r in schema.get_all_operations())
              if (op.method.upper(), op.path) not in SKIPPED]
    started = time.monotonic()
    cases, failures = 0, []
    for op in tested:
        n, failed = _check_operation(op, live_server, http)
        cases, failures = cases + n, failures + failed
    print(f"schemathesis: {len(tested)} operations, {cases} cases, {len(failures)} failures, "
          f"{time.monotonic() - started:.1f} s")
    assert len(tested) >= 40 and cases >= 3 * len(tested)
    assert failures == [], "\n".join(sorted(set(failures)))
