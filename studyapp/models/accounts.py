"""Experimenter accounts and login attempts."""

import datetime as dt

from pydantic import StrictBool
from sqlalchemy import Index
from sqlmodel import Field, SQLModel

from studyapp.models.common import Role, _time_field


# --------------------------------------------------------------------------- experimenter
class ExperimenterBase(SQLModel):
    username: str = Field(min_length=2, max_length=64,
                          schema_extra={"pattern": r"^[A-Za-z0-9_.@-]+$"})
    role: Role = Role.experimenter


class ExperimenterCreate(ExperimenterBase):
    password: str = Field(min_length=8, max_length=256)


class ExperimenterUpdate(SQLModel):
    role: Role | None = None
    password: str | None = Field(default=None, min_length=8, max_length=256)
    active: StrictBool | None = None  # JSON true/false only, as the OpenAPI says (not 0/1)


class Experimenter(ExperimenterBase, table=True):
    id: int | None = Field(default=None, primary_key=True)
    username: str = Field(unique=True, index=True, max_length=64)
    password_hash: str
    active: bool = True
    created_at: dt.datetime = _time_field()


class ExperimenterPublic(ExperimenterBase):
    id: int
    active: bool
    created_at: dt.datetime


class LoginAttempt(SQLModel, table=True):
    """A failed login (for throttling); deleted on success or once outside the window."""

    __tablename__ = "login_attempt"
    __table_args__ = (Index("ix_login_attempt_user_ip", "username", "client_ip"),)

    id: int | None = Field(default=None, primary_key=True)
    username: str = Field(max_length=64)
    client_ip: str = Field(max_length=64)
    at: dt.datetime = _time_field()
