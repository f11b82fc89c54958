"""Exports: ratings/trials tables as CSV or Parquet, the codebook, the study bundle zip."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Response

from studyapp import exports as svc
from studyapp.api.deps import Reader, SessionDep
from studyapp.api.openapi import file_responses
from studyapp.codebook import Format
from studyapp.models import DbId

router = APIRouter(prefix="/api", tags=["exports"])

_MEDIA = {"csv": "text/csv; charset=utf-8", "parquet": "application/vnd.apache.parquet"}


@router.get("/codebook")
def codebook() -> dict[str, list[dict[str, Any]]]:
    return svc.codebook_dict()


@router.get("/studies/{study_id}/export/{table}.{fmt}", response_class=Response,
            responses=file_responses(*_MEDIA.values()))
def export_table(study_id: DbId, table: svc.TableName, fmt: Format, session: SessionDep,
                 _user: Reader) -> Response:
    data = svc.to_bytes(svc.table_frame(session=session, study_id=study_id, table=table), fmt)
    return Response(data, media_type=_MEDIA[fmt], headers={
        "Content-Disposition": f'attachment; filename="study{study_id}-{table}.{fmt}"'})


@router.get("/studies/{study_id}/bundle.zip", response_class=Response,
            responses=file_responses("application/zip"))
def export_bundle(study_id: DbId, session: SessionDep, _user: Reader) -> Response:
    return Response(svc.study_bundle(session=session, study_id=study_id),
                    media_type="application/zip",
                    headers={"Content-Disposition":
                             f'attachment; filename="study{study_id}-bundle.zip"'})
