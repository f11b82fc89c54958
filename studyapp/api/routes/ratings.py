"""Ratings: participants submit with their token (no login); experimenters list them.

``POST /api/p/{token}/ratings`` (one item; the load benchmark's hot path) answers 200 with the
stored rating, also for a repeat of the same ``client_submission_id`` (nothing is stored
twice). ``POST /api/p/{token}/blocks/{block_id}/ratings`` stores one rating screen (every item
of the block) all or nothing: what the participant form sends.
"""

from __future__ import annotations

from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from typing import Annotated

from fastapi import APIRouter, Depends, Request
from sqlmodel import Session

from studyapp.api.deps import Reader, SessionDep, get_db, off_loop
from studyapp.models import BlockRatingsCreate, DbId, RatingCreate, RatingPublic
from studyapp.services import ratings as svc

router = APIRouter(tags=["ratings"])
_request_session = asynccontextmanager(get_db)


async def _hot_session(request: Request) -> AsyncIterator[Session]:
    """:data:`SessionDep` (the same :func:`get_db`) without its sync ``get_database``
    sub-dependency, which FastAPI runs in a worker thread: one thread hop less per rating."""
    async with _request_session(request, request.app.state.database) as session:
        yield session


HotSessionDep = Annotated[Session, Depends(_hot_session, scope="function")]


@router.post("/api/p/{token}/ratings")
async def submit_rating(token: str, body: RatingCreate, session: HotSessionDep) -> RatingPublic:
    # async, so the write queue and the write lock are waited for on the event loop (no
    # worker thread held while queued); the database work itself runs in one worker thread
    # (off_loop): a query on the loop would stall every other request, on PostgreSQL most
    rating, _created = await off_loop(
        session, lambda: svc.submit_rating(session=session, token=token, data=body))
    return rating


@router.post("/api/p/{token}/blocks/{block_id}/ratings")
async def submit_block_ratings(token: str, block_id: DbId, body: BlockRatingsCreate,
                               session: HotSessionDep) -> list[RatingPublic]:
    """One rating screen (the participant form): every item of the block, all or nothing
    (a 4xx stores none of them); a repeat of the same ``client_submission_id`` answers the
    stored rows."""
    return await off_loop(session, lambda: svc.submit_block_ratings(
        session=session, token=token, block_id=block_id, values=body.values,
        client_submission_id=body.client_submission_id))


@router.get("/api/ratings")
def list_ratings(session: SessionDep, _user: Reader,
                 session_id: DbId | None = None) -> list[RatingPublic]:
    return svc.list_ratings(session=session, session_id=session_id)
