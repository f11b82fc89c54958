"""The schemathesis run's rule for which generated cases end its own login, apart from the hook
module (:mod:`tests.studyapp.schemathesis_hooks` registers schemathesis hooks when imported, which
would then apply to every schemathesis test of the importing pytest worker)."""

from __future__ import annotations

import os
from typing import Any

from studyapp.models.common import Role

_SELF = "/api/experimenters/{experimenter_id}"


def ends_the_login(method: str, path: str, path_parameters: dict[str, Any] | None,
                   body: object) -> bool:
    """Whether a case demotes or deactivates the run's own admin account."""
    if method.upper() != "PATCH" or path != _SELF or not isinstance(body, dict):
        return False
    if (path_parameters or {}).get("experimenter_id") != int(os.environ["CROWDNAV_ST_ADMIN_ID"]):
        return False
    demotes = body.get("role") in {r.value for r in Role} - {Role.admin.value}
    return demotes or body.get("active") is False
