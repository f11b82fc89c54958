"""Ratings: participants submit with their token (no login); experimenters list them.

``POST /api/p/{token}/ratings`` (the hot path) answers 200 with the stored rating, also for a
repeat of the same ``client_submission_id`` (nothing is stored twice).
"""

from __future__ import annotations

from fastapi import APIRouter

from studyapp.api.deps import Reader, SessionDep
from studyapp.models import RatingCreate, RatingPublic
from studyapp.services import ratings as svc

router = APIRouter(tags=["ratings"])


@router.post("/api/p/{token}/ratings")
async def submit_rating(token: str, body: RatingCreate, db: SessionDep) -> RatingPublic:
    # async on purpose: the write (a few ms, one writer at a time anyway) runs on the event
    # loop, which saves the thread hops that dominated the load benchmark
    rating, _created = svc.submit_rating(db=db, token=token, data=body)
    return rating


@router.get("/api/ratings")
def list_ratings(db: SessionDep, _user: Reader,
                 session_id: int | None = None) -> list[RatingPublic]:
    return svc.list_ratings(db=db, session_id=session_id)
