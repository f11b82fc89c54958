"""Participant rating form: ``GET /r/{token}`` (no login; the unguessable token is the key).

The page lists the participant's rating screens (one per block of their session, opened once
the block's trials are marked). ``studyapp/static/rating.js`` posts each screen (every item of
the block, all or nothing) to the backend's ``POST /api/p/{token}/blocks/{block_id}/ratings``
with a client-generated id and queues it in localStorage while offline. A token opens only its
own participant's forms: an unknown, replaced or withdrawn token answers 404.
"""

from __future__ import annotations

from fastapi import APIRouter, Request
from fastapi.responses import HTMLResponse

from studyapp.errors import NotFound
from studyapp.services import participants as participants_svc
from studyapp.services import sessions as sessions_svc
from studyapp.services import studies as studies_svc
from studyapp.web import views
from studyapp.web.deps import DatabaseDep
from studyapp.web.pages import RatingPage
from studyapp.web.render import render, templates

router = APIRouter()


def rating_endpoint(token: str) -> str:
    """The prefix the form posts a screen to (``<prefix>/<block_id>/ratings``)."""
    return f"/api/p/{token}/blocks"


@router.get("/r/{token}", response_class=HTMLResponse)
def rating_form(request: Request, token: str, database: DatabaseDep) -> HTMLResponse:
    with database.read() as session:
        try:
            p = participants_svc.participant_by_token(session=session, token=token)
        except NotFound:
            missing = templates.TemplateResponse(request, "rate/not_found.html", {},
                                                 status_code=404)
            missing.headers["Cache-Control"] = "no-store"
            return missing
        study = studies_svc.get_study(session=session, study_id=p.study_id)
        joined = sessions_svc.participant_session(session=session, participant_id=p.id or 0)
        detail = (
            sessions_svc.session_detail(session=session,
                                        session_id=joined.id or 0) if joined else None
        )
        blocks = views.rating_blocks(
            session=session, participant_id=p.id or 0, detail=detail,
            item_keys=study.get_protocol().item_keys,
        )
        scales = views.rating_scales(study)
    page = RatingPage(code=p.code, token=token, endpoint=rating_endpoint(token),
                      scales=scales, blocks=blocks)
    resp = render(request, page)
    resp.headers["Referrer-Policy"] = "no-referrer"
    return resp
