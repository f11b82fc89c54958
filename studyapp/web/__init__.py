"""HTML side of the study app: the experimenter console and the participant rating form.

``create_app`` mounts it with::

    from studyapp.web import mount_static, router as web_router
    app.include_router(web_router)
    mount_static(app)

Routes: ``/login``, ``/logout``, ``/console/...`` (experimenter, login required, every POST
checks the CSRF token), ``/r/{token}`` (participant rating form, phone-sized). Templates live
in the repository's ``templates/`` folder, static files in ``studyapp/static``.
See docs/console.md.
"""

from __future__ import annotations

from fastapi import APIRouter, FastAPI
from fastapi.staticfiles import StaticFiles

from studyapp.web.bags import router as bags_router
from studyapp.web.console import router as console_router
from studyapp.web.planning import router as planning_router
from studyapp.web.rate import router as rate_router
from studyapp.web.render import STATIC_DIR, TEMPLATES_DIR
from studyapp.web.robot import router as robot_router
from studyapp.web.simjobs import router as simjobs_router

__all__ = ["STATIC_DIR", "TEMPLATES_DIR", "mount_static", "router"]

router = APIRouter(include_in_schema=False)
router.include_router(console_router)
router.include_router(rate_router)
router.include_router(robot_router)
router.include_router(planning_router)
router.include_router(simjobs_router)
router.include_router(bags_router)


def mount_static(app: FastAPI) -> None:
    """Serve ``studyapp/static`` at ``/static`` (idempotent)."""
    if any(getattr(r, "path", None) == "/static" for r in app.routes):
        return
    app.mount("/static", StaticFiles(directory=STATIC_DIR), name="static")
